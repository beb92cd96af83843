//! Large platoons stepped with their robots stored in the sorted order of w.
//!
//! A robot's repulsion sum reads only its nearest neighbours in w. With the state kept in
//! robot order, every step gathers w through the sorted order (and the sums back through the
//! rank table); with the robots themselves stored by position in the sorted order, the
//! neighbours are the next entries in memory, and one pass per step computes each robot's
//! sum, field and Euler update from contiguous loads and checks the new order on the way.
//! Robots that change places (rare once a platoon forms) are swapped in storage; their
//! indices travel with them, for ties and for the way back to robot order.
//!
//! On several threads, a run's steps go on a team of threads that stays together for the
//! whole run ([`SortedPlatoon::steps_team`]) rather than a fork-join per step.
//!
//! Every number is computed as by [`crate::field::Field::velocities`] and
//! [`crate::integrate::euler_step`] (the same sums in the same order, the same law and update),
//! so the steps are bit-identical to the general loop's, for any thread count.

use crate::bucket::{self, Keyed};
use crate::field::{Field, PAR_CHUNK};
use crate::integrate::euler_update;
use crate::math::{lanes_of, Real, Vector, LANES};
use crate::neighbors::{before, descents, fix, sorted_by_w, walk, Idx};
use crate::path::Path;
use crate::sim::record::Slots;
use crate::team::{self, Cursor, Exclusive, Shared, SpinBarrier};
use rayon::prelude::*;

mod rk4;
pub use rk4::general as rk4_general;
#[cfg(feature = "python")]
pub use rk4::set_general as set_rk4_general;

/// The robots of a platoon by position in their sorted order (circular from `start` on a
/// closed path), for unrecorded Euler steps.
#[derive(Debug, Clone, Default)]
pub(crate) struct SortedPlatoon<const D: usize> {
    x: Vec<Vector<D>>,
    w: Vec<Real>,
    /// The next w of a step (x moves in place: no robot's field reads another's x).
    next: Vec<Real>,
    /// The robot (index in robot order) at each position.
    id: Vec<Idx>,
    /// Position of the smallest w (0 on open paths).
    start: usize,
    /// The counting sort's second storage (it moves the robots from one to the other; its w
    /// is `next`, free between steps) and buckets, allocated on its first use.
    spare: Spare<D>,
    /// RK4's stages, allocated on first use.
    stages: rk4::Stages<D>,
}

/// See [`SortedPlatoon::spare`].
#[derive(Debug, Clone, Default)]
struct Spare<const D: usize> {
    x: Vec<Vector<D>>,
    id: Vec<Idx>,
    counts: Vec<u32>,
    /// Orders repaired in a row since the last counting sort.
    repairs: u32,
}

/// Orders repaired in a row after which the counting sort's spare storage is freed: a
/// platoon past its transient, whose order the repair keeps, does not hold the 24 bytes per
/// robot (2-D) it no longer uses; a later counting sort allocates them again.
const SPARE_KEEP: u32 = 64;

impl<const D: usize> Spare<D> {
    /// After an order the repair kept: frees the arrays once [`SPARE_KEEP`] such orders have
    /// followed the last counting sort.
    fn repaired(&mut self) {
        if self.counts.capacity() == 0 {
            return;
        }
        self.repairs += 1;
        if self.repairs >= SPARE_KEEP {
            *self = Spare::default();
        }
    }
}

/// The three arrays that move together when robots change places: w, the robots and their x.
type Storage<'a, const D: usize> = Keyed<'a, Vector<D>>;

impl<const D: usize> SortedPlatoon<D> {
    fn storage(&mut self) -> Storage<'_, D> {
        Keyed { w: &mut self.w, id: &mut self.id, with: &mut self.x }
    }

    /// Takes the robots in from their state in robot order, sorted: in the order of the last
    /// run, repaired, or sorted from scratch when that is too scrambled (or the first time).
    pub fn load(&mut self, x: &[Vector<D>], w: &[Real], circular: bool, parallel: bool) {
        let n = w.len();
        if self.id.len() != n {
            self.id = (0..n as Idx).collect();
            self.start = 0;
        }
        self.gather(x, w, parallel);
        let bad = descents(&self.storage(), n, circular, parallel);
        self.reorder(bad, circular, parallel);
    }

    /// Sorts the storage given its descents `bad` (see [`fix`]): by the repair when few robots
    /// changed places, else (or when the repair finds them too far from their places) by the
    /// counting sort ([`Self::counting_sort`]); both leave the one order of [`before`].
    fn reorder(&mut self, bad: Vec<usize>, circular: bool, parallel: bool) {
        if self.repaired(bad, circular) {
            return;
        }
        if bucket::strategy() == bucket::Strategy::Repair {
            self.comparison_sort(parallel);
        } else {
            self.counting_sort(parallel);
        }
    }

    /// A comparison sort of the storage ([`bucket::Strategy::Repair`]'s when the repair gives
    /// up: O(N log N), each comparison a gather).
    fn comparison_sort(&mut self, parallel: bool) {
        let (w, id) = (&self.w, &self.id);
        let from = sorted_by_w(w.len(), |p| (w[p], id[p]), parallel);
        self.x = from.iter().map(|&p| self.x[p as usize]).collect();
        self.w = from.iter().map(|&p| self.w[p as usize]).collect();
        self.id = from.iter().map(|&p| self.id[p as usize]).collect();
        self.start = 0;
    }

    /// The repair of [`Self::reorder`] when it is the strategy and succeeds; false when the
    /// counting sort must follow.
    fn repaired(&mut self, bad: Vec<usize>, circular: bool) -> bool {
        let (n, start) = (self.w.len(), self.start);
        if bucket::repairs(bad.len(), n) {
            if let Some(start) = fix(&mut self.storage(), n, start, circular, bad) {
                self.start = start;
                self.spare.repaired();
                return true;
            }
        }
        false
    }

    /// Sorts the storage by counting into buckets ([`bucket`]), on the current rayon pool's
    /// threads with `parallel` (the same order either way).
    fn counting_sort(&mut self, parallel: bool) {
        let job = self.sort_job();
        let parts = if parallel { rayon::current_num_threads() } else { 1 };
        if parts == 1 {
            // SAFETY: one part has every bucket (`sort_job`'s arrays, nothing else meanwhile).
            unsafe { job.part(0, 1) };
        } else {
            // SAFETY: parts 0..parts, each once, disjoint as `SortJob::part` says.
            (0..parts).into_par_iter().for_each(|v| unsafe { job.part(v, parts) });
        }
        self.sorted();
    }

    /// Readies the counting sort from the storage into the spare one: the arrays and the
    /// buckets over the span of w.
    fn sort_job(&mut self) -> SortJob<D> {
        let n = self.w.len();
        let w = &self.w;
        let sort = bucket::Counting::new(n, self.start, |p| w[p]);
        let spare = &mut self.spare;
        spare.repairs = 0;
        spare.x.resize(n, Vector::<D>::zeros());
        spare.id.resize(n, 0);
        spare.counts.resize(sort.counters(), 0);
        self.next.resize(n, 0.0);
        SortJob {
            x: Shared::new(self.x.as_mut_ptr()),
            w: Shared::new(self.w.as_mut_ptr()),
            id: Shared::new(self.id.as_mut_ptr()),
            to_x: Shared::new(spare.x.as_mut_ptr()),
            to_w: Shared::new(self.next.as_mut_ptr()),
            to_id: Shared::new(spare.id.as_mut_ptr()),
            counts: Shared::new(spare.counts.as_mut_ptr()),
            n,
            sort,
        }
    }

    /// Makes the spare storage, which the counting sort filled, the storage.
    fn sorted(&mut self) {
        std::mem::swap(&mut self.x, &mut self.spare.x);
        std::mem::swap(&mut self.w, &mut self.next);
        std::mem::swap(&mut self.id, &mut self.spare.id);
        self.start = 0;
    }

    /// Copies the robots of `x` and `w` (robot order) into storage, in the order of `id`.
    fn gather(&mut self, x: &[Vector<D>], w: &[Real], parallel: bool) {
        let n = w.len();
        self.x.resize(n, Vector::<D>::zeros());
        self.w.resize(n, 0.0);
        let id = &self.id;
        if parallel {
            self.x.par_iter_mut().zip(&mut self.w).zip(id).with_min_len(PAR_CHUNK).for_each(
                |((xp, wp), &i)| {
                    (*xp, *wp) = (x[i as usize], w[i as usize]);
                },
            );
        } else {
            for ((xp, wp), &i) in self.x.iter_mut().zip(&mut self.w).zip(id) {
                (*xp, *wp) = (x[i as usize], w[i as usize]);
            }
        }
    }

    /// Writes the robots back into `x` and `w`, in robot order (on the current rayon pool with
    /// `parallel`).
    pub fn store(&self, x: &mut [Vector<D>], w: &mut [Real], parallel: bool) {
        let n = self.w.len();
        assert!(x.len() == n && w.len() == n);
        if !parallel {
            for ((xp, &wp), &i) in self.x.iter().zip(&self.w).zip(&self.id) {
                (x[i as usize], w[i as usize]) = (*xp, wp);
            }
            return;
        }
        let (xs, ws) = (Shared::new(x.as_mut_ptr()), Shared::new(w.as_mut_ptr()));
        self.x
            .par_chunks(PAR_CHUNK)
            .zip(self.w.par_chunks(PAR_CHUNK))
            .zip(self.id.par_chunks(PAR_CHUNK))
            .for_each(|((xp, wp), ids)| {
                for ((xp, &wp), &i) in xp.iter().zip(wp).zip(ids) {
                    // SAFETY: `id` is a permutation of 0..n (each robot written once, by one
                    // chunk), and x and w hold n robots.
                    unsafe {
                        xs.write(i as usize, *xp);
                        ws.write(i as usize, wp);
                    }
                }
            });
    }

    /// The robots by position, and the position of the smallest w.
    pub fn order(&self) -> (&[Idx], usize) {
        (&self.id, self.start)
    }

    /// Robots in storage (0 once [`Self::release`]d).
    pub fn len(&self) -> usize {
        self.w.len()
    }

    /// Frees what only stepping needs: the next w, the counting sort's spare storage and
    /// buckets, RK4's stages (each allocated again on its next use).
    pub fn release_transient(&mut self) {
        self.next = Vec::new();
        self.spare = Spare::default();
        self.stages = rk4::Stages::default();
    }

    /// Frees the storage but for the order (robots by position, and the start), which the
    /// next [`Self::load`] starts from.
    pub fn release(&mut self) {
        self.release_transient();
        (self.x, self.w) = (Vec::new(), Vec::new());
    }

    /// The largest distance of a robot from the path and that robot, `|x - f(w)|`, as
    /// [`crate::sim::PointSim`] finds it in robot order: the first robot (smallest index) of
    /// the largest error, robot 0 when no error is above 0.
    pub fn largest_path_error(&self, path: &dyn Path<D>) -> (usize, Real) {
        let mut worst = (0, 0.0);
        for ((x, &w), &i) in self.x.iter().zip(&self.w).zip(&self.id) {
            let e = (x - path.position(w)).norm();
            if e > worst.1 || (e == worst.1 && e > 0.0 && (i as usize) < worst.0) {
                worst = (i as usize, e);
            }
        }
        worst
    }

    /// Writes the row of the stored state into `out` (every robot's x, w, repulsion term
    /// and path error, at its index): the terms from the same pass as a step's
    /// ([`step_chunk`] with its row), its update into a chunk's copy and dropped, so the
    /// row has the bits of a step's (and of the general loop's). On the current rayon pool
    /// with `parallel`.
    ///
    /// # Safety
    /// `out`'s arrays hold every robot, and nothing else accesses them meanwhile.
    pub unsafe fn record<P: Path<D> + ?Sized>(
        &self,
        field: &Field<D>,
        path: &P,
        w_star: Real,
        dt: Real,
        parallel: bool,
        out: Scatter<D>,
    ) {
        let n = self.w.len();
        let from = From { field, path, w: &self.w, id: &self.id, start: self.start, w_star, dt };
        let chunk = |first: usize| {
            let len = PAR_CHUNK.min(n - first);
            let mut xs = self.x[first..first + len].to_vec();
            let mut wn = vec![0.0; len];
            // SAFETY: `out` holds every robot (the caller's word), and each robot is at one
            // position only, handled by one chunk only.
            unsafe { step_chunk::<D, P, true>(&from, first, &mut xs, &mut wn, out) };
        };
        if parallel {
            (0..n.div_ceil(PAR_CHUNK)).into_par_iter().for_each(|c| chunk(c * PAR_CHUNK));
        } else {
            (0..n.div_ceil(PAR_CHUNK)).for_each(|c| chunk(c * PAR_CHUNK));
        }
    }

    /// [`Self::record`]'s row, the storage handed over to it: the row's terms are written
    /// first, at the robots' positions in storage; then x and w are moved from the storage
    /// into the row, the storage freed a block at a time from its end as they go; then the
    /// row is put in robot order in place ([`to_robot_order`]). The row never stands beside
    /// a whole copy of the state: the most held at once is the storage and the row's terms.
    /// The same bits as [`Self::record`]'s row; the storage is empty after (order included).
    ///
    /// # Safety
    /// `out`'s arrays hold a row of every robot, which nothing else accesses meanwhile.
    pub unsafe fn record_last<P: Path<D> + ?Sized>(
        &mut self,
        field: &Field<D>,
        path: &P,
        w_star: Real,
        dt: Real,
        parallel: bool,
        out: Scatter<D>,
    ) {
        let n = self.len();
        self.release_transient();
        let terms = out.by_position().terms_only();
        // SAFETY: the arrays hold every robot's row, this pass's alone (the caller's word).
        unsafe { self.record(field, path, w_star, dt, parallel, terms) };
        // SAFETY: the arrays hold n * D positions and path errors and n of each other value
        // (the caller's word): four arrays that do not overlap, this call's alone.
        let (x, w, repulsion, phi) = unsafe {
            (
                out.x.slice_mut(0, n * D),
                out.w.slice_mut(0, n),
                out.repulsion.slice_mut(0, n),
                out.phi.slice_mut(0, n * D),
            )
        };
        move_out(&mut self.x, x, |to, from| to.copy_from_slice(from.as_slice()));
        move_out(&mut self.w, w, |to, &from| to[0] = from);
        let mut id = std::mem::take(&mut self.id);
        self.start = 0;
        to_robot_order::<D>(&mut id, x, w, repulsion, phi);
    }

    /// Steps one at a time (on several threads with `parallel`, a fork-join each), with
    /// `between` as for [`Self::steps_team`].
    ///
    /// # Safety
    /// As for [`Self::steps_team`].
    pub unsafe fn steps_each<P, F>(
        &mut self,
        field: &Field<D>,
        path: &P,
        dt: Real,
        parallel: bool,
        mut between: F,
    ) where
        P: Path<D> + ?Sized,
        F: FnMut(Option<bool>) -> Option<(Real, Option<Scatter<D>>)>,
    {
        let mut next = between(None);
        while let Some((w_star, out)) = next {
            // SAFETY: `out`'s arrays hold every robot, untouched meanwhile (the caller's word).
            let finite = unsafe { self.step(field, path, w_star, dt, parallel, out) };
            next = between(Some(finite));
        }
    }

    /// One Euler step of every robot (`path` is `field.path` as its concrete type), the
    /// sorted order then repaired; returns whether every new value is finite (if not, the
    /// order is left as it was). The state stepped from and its terms go to `out` (every
    /// robot's).
    ///
    /// # Safety
    /// `out`'s arrays hold every robot, and nothing else accesses them during the step.
    unsafe fn step<P: Path<D> + ?Sized>(
        &mut self,
        field: &Field<D>,
        path: &P,
        w_star: Real,
        dt: Real,
        parallel: bool,
        out: Option<Scatter<D>>,
    ) -> bool {
        let n = self.w.len();
        self.next.resize(n, 0.0);
        let from = From { field, path, w: &self.w, id: &self.id, start: self.start, w_star, dt };
        let chunk = |first: usize, xs: &mut [Vector<D>], wn: &mut [Real]| {
            // SAFETY: `out` holds arrays of n robots (the caller's word), and each robot is at
            // one position only (`id` is a permutation), handled by one chunk only.
            unsafe { pass(&from, first, xs, wn, out) }
        };
        let (finite, bad, len) = if parallel {
            let (finite, bad) = self
                .x
                .par_chunks_mut(PAR_CHUNK)
                .zip(self.next.par_chunks_mut(PAR_CHUNK))
                .enumerate()
                .map(|(c, (xs, wn))| chunk(c * PAR_CHUNK, xs, wn))
                .reduce(
                    || (true, Vec::new()),
                    |(fa, mut a), (fb, b)| {
                        a.extend(b);
                        (fa & fb, a)
                    },
                );
            (finite, bad, PAR_CHUNK)
        } else {
            let (finite, bad) = chunk(0, &mut self.x, &mut self.next);
            (finite, bad, n)
        };
        self.finish(finite, bad, len, field.period().is_some(), parallel)
    }

    /// A step's end once every chunk's pass is done: the new w in place and, if every value
    /// is `finite`, the order repaired from the descents `bad` found within the chunks of
    /// `len` positions and those across them (or counted, on the rayon pool with `parallel`);
    /// returns `finite`.
    fn finish(&mut self, finite: bool, bad: Vec<usize>, len: usize, circular: bool, parallel: bool) -> bool {
        let (finite, count) = self.end_step(finite, bad, len, circular);
        if count {
            self.counting_sort(parallel);
        }
        finite
    }

    /// [`Self::finish`] but for the counting sort, which it says is to follow.
    fn end_step(&mut self, finite: bool, mut bad: Vec<usize>, len: usize, circular: bool) -> (bool, bool) {
        let n = self.w.len();
        std::mem::swap(&mut self.w, &mut self.next);
        if !finite {
            return (false, false);
        }
        let (wn, id) = (&self.w, &self.id);
        let descends = |p: usize, q: usize| before(wn[p], wn[q], id[p], id[q]);
        bad.extend((len..n).step_by(len).filter(|&p| descends(p, p - 1)));
        if circular && n > 1 && descends(0, n - 1) {
            bad.push(0);
        }
        if self.repaired(bad, circular) {
            return (true, false);
        }
        if bucket::strategy() == bucket::Strategy::Repair {
            self.comparison_sort(false);
            return (true, false);
        }
        (true, true)
    }

    /// Steps on a team of the current rayon pool's threads that stays together for the whole
    /// run: each thread steps its share of a step's chunks of positions, then helps with what
    /// is left of the others' (chunked as by [`Self::step`]: the same numbers whichever
    /// thread takes which), and the threads meet at a barrier after each step's pass and after its
    /// end, which one thread (the leader) does alone: the repair, and `between`. A fork-join
    /// per step (`step` with `parallel`) has the pool's idle threads fall asleep between
    /// steps, and every step then waits for them to wake up (tens of microseconds on a
    /// virtual machine: some 15% of a step of 10^5 robots on two threads).
    ///
    /// `between(None)` is called before the first step, `between(Some(finite))` after each:
    /// it returns the next step's virtual target and where its row goes, or `None` to stop
    /// (it must stop after a step that was not finite). The same bits as `step`'s.
    ///
    /// # Safety
    /// The arrays of a [`Scatter`] that `between` returns hold every robot and are not
    /// accessed by anything else until `between` is next called.
    pub unsafe fn steps_team<P, F>(&mut self, field: &Field<D>, path: &P, dt: Real, between: F)
    where
        P: Path<D> + ?Sized,
        F: FnMut(Option<bool>) -> Option<(Real, Option<Scatter<D>>)> + Send,
    {
        let circular = field.period().is_some();
        let threads = rayon::current_num_threads();
        let chunks = self.w.len().div_ceil(PAR_CHUNK);
        // Thread v's share of a step's chunks: share(v)..share(v + 1).
        let share = |v: usize| v * chunks / threads;
        self.next.resize(self.w.len(), 0.0);
        let team = Team {
            barrier: SpinBarrier::new(threads),
            lead: Exclusive::new(Lead { sorted: self, between }),
            plan: Exclusive::new(None),
            sort: Exclusive::new(None),
            done: (0..threads).map(|_| std::sync::Mutex::new((true, Vec::new(), 0))).collect(),
            cursors: (0..threads).map(|v| Cursor::new(share(v))).collect(),
        };
        // The leader's start of the next step: the chunks' cursors back, and the next plan.
        // Called by the leader alone, between two barriers.
        let next_step = |team: &Team<'_, D, F>, finite: bool| {
            for (v, cursor) in team.cursors.iter().enumerate() {
                cursor.reset(share(v));
            }
            // SAFETY: the leader alone between two barriers (every call's place) has the lead
            // and writes the plan.
            let lead = unsafe { team.lead.get() };
            // SAFETY: as above.
            let plan = unsafe { team.plan.get() };
            *plan = (lead.between)(Some(finite)).map(|(w_star, out)| lead.sorted.plan(w_star, out));
        };
        // SAFETY: each phase's accesses are exclusive as `Team` documents: the leader alone
        // between the barriers, every thread its own chunks (and reads) during a pass, its
        // own part of a sort.
        let work = |k: usize| unsafe {
            if k == 0 {
                let lead = team.lead.get();
                *team.plan.get() = (lead.between)(None).map(|(w_star, out)| lead.sorted.plan(w_star, out));
            }
            team.barrier.wait();
            while let Some(plan) = *team.plan.read() {
                let (w, id) = (plan.w.slice(plan.n), plan.id.slice(plan.n));
                let from = From { field, path, w, id, start: plan.start, w_star: plan.w_star, dt };
                let mut done = (true, Vec::new(), 0);
                // Each thread's own share of the chunks first (the same every step, so it stays
                // in that core's cache), then what is left of the others' (so that a thread
                // slowed down, by a neighbour on its core say, does not hold the others up).
                for v in (k..threads).chain(0..k) {
                    loop {
                        let c = team.cursors[v].take();
                        if c >= share(v + 1) {
                            break;
                        }
                        let first = c * PAR_CHUNK;
                        let len = PAR_CHUNK.min(plan.n - first);
                        let xs = plan.x.slice_mut(first, len);
                        let wn = plan.next.slice_mut(first, len);
                        let (finite, bad) = pass(&from, first, xs, wn, plan.out);
                        done.0 &= finite;
                        done.1.extend(bad);
                        done.2 += 1;
                    }
                }
                *team.done[k].lock().unwrap_or_else(|e| e.into_inner()) = done;
                team.barrier.wait();
                // The step's end: the leader alone, then (when the order needs the counting
                // sort) every thread its part of the sort, then the leader again.
                let mut finite = true;
                if k == 0 {
                    let lead = team.lead.get();
                    let (mut all_finite, mut bad, mut passed) = (true, Vec::new(), 0);
                    for d in &team.done {
                        let mut d = d.lock().unwrap_or_else(|e| e.into_inner());
                        all_finite &= d.0;
                        bad.append(&mut d.1);
                        passed += d.2;
                    }
                    assert_eq!(passed, chunks, "every chunk of a step taken once");
                    let count;
                    (finite, count) = lead.sorted.end_step(all_finite, bad, PAR_CHUNK, circular);
                    *team.sort.get() = count.then(|| lead.sorted.sort_job());
                    if !count {
                        next_step(&team, finite);
                    }
                }
                team.barrier.wait();
                if let Some(job) = *team.sort.read() {
                    job.part(k, threads);
                    team.barrier.wait();
                    if k == 0 {
                        team.lead.get().sorted.sorted();
                        next_step(&team, finite);
                    }
                    team.barrier.wait();
                }
            }
        };
        team::broadcast(&team.barrier, work);
    }

    /// A team step's pointers into the storage (valid until the storage next changes).
    fn plan(&mut self, w_star: Real, out: Option<Scatter<D>>) -> Plan<D> {
        Plan {
            x: Shared::new(self.x.as_mut_ptr()),
            next: Shared::new(self.next.as_mut_ptr()),
            w: Shared::new(self.w.as_mut_ptr()),
            id: Shared::new(self.id.as_mut_ptr()),
            n: self.w.len(),
            start: self.start,
            w_star,
            out,
        }
    }
}

/// A counting sort of the storage into the spare one, in parts that threads take
/// ([`SortJob::part`]); pointers valid until either storage next changes.
#[derive(Clone, Copy)]
struct SortJob<const D: usize> {
    x: Shared<Vector<D>>,
    w: Shared<Real>,
    id: Shared<Idx>,
    to_x: Shared<Vector<D>>,
    to_w: Shared<Real>,
    to_id: Shared<Idx>,
    counts: Shared<u32>,
    n: usize,
    sort: bucket::Counting,
}

impl<const D: usize> SortJob<D> {
    /// Part `v` of `parts`: the robots of the part's buckets, moved to their places in the
    /// spare storage and sorted within their buckets. The parts' buckets, and so their
    /// robots' places, are disjoint ranges: parts may run at once, on any threads.
    ///
    /// # Safety
    /// The arrays are as [`SortedPlatoon::sort_job`] made them, no part runs twice, and
    /// nothing else accesses the arrays until every part is done.
    unsafe fn part(&self, v: usize, parts: usize) {
        let n = self.n;
        let range = self.sort.share(v, parts);
        // SAFETY: the storage is only read while the parts run; `counts` has a bucket per
        // robot and each part its own range of them.
        let (w, id, x) = unsafe { (self.w.slice(n), self.id.slice(n), self.x.slice(n)) };
        // SAFETY: buckets `range` are this part's alone (parts have disjoint ranges).
        let counts = unsafe { self.counts.slice_mut(range.start, range.len()) };
        self.sort.part(
            v,
            parts,
            |p| w[p],
            counts,
            |below, mine| {
                // SAFETY: the part's robots go to positions below..below + mine of the spare
                // arrays (the buckets before the part's hold `below` robots): its own range of them.
                let (to_x, to_w, to_id) = unsafe {
                    (
                        self.to_x.slice_mut(below, mine),
                        self.to_w.slice_mut(below, mine),
                        self.to_id.slice_mut(below, mine),
                    )
                };
                let to = Keyed { w: to_w, id: to_id, with: to_x };
                bucket::Moved { w, id, with: |p: usize| x[p], to }
            },
        );
    }
}

/// What every thread of a team steps from: the storage's arrays, the virtual target and where
/// the row goes.
#[derive(Clone, Copy)]
struct Plan<const D: usize> {
    x: Shared<Vector<D>>,
    next: Shared<Real>,
    w: Shared<Real>,
    id: Shared<Idx>,
    n: usize,
    start: usize,
    w_star: Real,
    out: Option<Scatter<D>>,
}

/// What the leader of a team has alone.
struct Lead<'a, const D: usize, F> {
    sorted: &'a mut SortedPlatoon<D>,
    between: F,
}

/// A team of threads stepping together ([`SortedPlatoon::steps_team`]). Between two
/// barriers, either the leader alone touches `lead` and writes `plan`, or every thread reads
/// `plan` and the storage through it, writes the chunks of `x` and `next` it took from
/// `cursors` and its entry of `done`, and writes `out` at its robots' indices.
struct Team<'a, const D: usize, F> {
    barrier: SpinBarrier,
    lead: Exclusive<Lead<'a, D, F>>,
    plan: Exclusive<Option<Plan<D>>>,
    /// A step's counting sort, when its order needs one.
    sort: Exclusive<Option<SortJob<D>>>,
    /// Each thread's pass: whether its values were finite, its descents, its chunks.
    done: Vec<std::sync::Mutex<(bool, Vec<usize>, usize)>>,
    /// The next chunk of each thread's share that no thread has taken.
    cursors: Vec<Cursor>,
}

/// What every chunk of a step steps from: the field, the path as its concrete type (`path` is
/// `field.path`), the storage's w and robot indices, the position of the smallest w, the
/// virtual target and the time step.
struct From<'a, const D: usize, P: ?Sized> {
    field: &'a Field<D>,
    path: &'a P,
    w: &'a [Real],
    id: &'a [Idx],
    start: usize,
    w_star: Real,
    dt: Real,
}

impl<const D: usize, P: ?Sized> Clone for From<'_, D, P> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<const D: usize, P: ?Sized> Copy for From<'_, D, P> {}

/// A step's pass over the robots at positions `first..first + xs.len()` (their new x in
/// place, their new w into `wn`, their rows into `out`), and the descents of their new w
/// within these positions: whether every value is finite, and the descents.
///
/// # Safety
/// As for [`step_chunk`] with `out`.
#[inline(always)]
unsafe fn pass<const D: usize, P: Path<D> + ?Sized>(
    from: &From<'_, D, P>,
    first: usize,
    xs: &mut [Vector<D>],
    wn: &mut [Real],
    out: Option<Scatter<D>>,
) -> (bool, Vec<usize>) {
    let id = from.id;
    let finite = match out {
        // SAFETY: `out` as the caller guarantees.
        Some(out) => unsafe { step_chunk::<D, P, true>(from, first, xs, wn, out) },
        // SAFETY: nothing is written without RECORD.
        None => unsafe { step_chunk::<D, P, false>(from, first, xs, wn, Scatter::NONE) },
    };
    let mut bad = Vec::new();
    // Blocks of 8 pairs tested at once (branch-free, so vectorised) for a robot not after its
    // predecessor (NaN aside), then each pair of such a block exactly.
    let descends = |j: usize| before(wn[j], wn[j - 1], id[first + j], id[first + j - 1]);
    let mut j = 1;
    while j + 8 <= wn.len() {
        if (j..j + 8).fold(false, |any, k| any | (wn[k] <= wn[k - 1])) {
            bad.extend((j..j + 8).filter(|&k| descends(k)).map(|k| first + k));
        }
        j += 8;
    }
    bad.extend((j..wn.len()).filter(|&k| descends(k)).map(|k| first + k));
    (finite, bad)
}

/// Where a step writes the row of the state it steps from, in robot order: the state, the
/// repulsion term Kw D mu and the path error of every robot.
pub(crate) enum Sink<'a, const D: usize> {
    /// A recorder's slots.
    Flat(Slots),
    /// Arrays of every robot.
    Arrays { x: &'a mut [Vector<D>], w: &'a mut [Real], repulsion: &'a mut [Real], phi: &'a mut [Vector<D>] },
}

/// A [`Sink`]'s arrays, which every chunk of a parallel step writes at the indices of its
/// robots (x and phi flat: robot i's coordinates at `i * D..`).
#[derive(Clone, Copy)]
pub(crate) struct Scatter<const D: usize> {
    x: Shared<Real>,
    w: Shared<Real>,
    repulsion: Shared<Real>,
    phi: Shared<Real>,
    /// Whether x and w are written (not for a row whose state is written afterwards:
    /// [`Scatter::terms_only`]).
    state: bool,
    /// Rows at the robots' positions in storage instead of their indices
    /// ([`Scatter::by_position`]).
    by_position: bool,
}

impl<const D: usize> Scatter<D> {
    /// The sink's arrays of `n` robots.
    pub(crate) fn new(sink: Sink<'_, D>, n: usize) -> Self {
        // A nalgebra vector of D reals is laid out as `[Real; D]` (`repr(C)` over a
        // `repr(transparent)` array), so a slice of them is a flat array of reals.
        const { assert!(std::mem::size_of::<Vector<D>>() == D * std::mem::size_of::<Real>()) };
        const { assert!(std::mem::align_of::<Vector<D>>() == std::mem::align_of::<Real>()) };
        let (x, w, repulsion, phi) = match sink {
            Sink::Flat(s) => (s.x, s.w, s.repulsion, s.phi),
            Sink::Arrays { x, w, repulsion, phi } => {
                assert!(x.len() == n && w.len() == n && repulsion.len() == n && phi.len() == n);
                (x.as_mut_ptr().cast(), w.as_mut_ptr(), repulsion.as_mut_ptr(), phi.as_mut_ptr().cast())
            }
        };
        Scatter {
            x: Shared::new(x),
            w: Shared::new(w),
            repulsion: Shared::new(repulsion),
            phi: Shared::new(phi),
            state: true,
            by_position: false,
        }
    }

    /// No arrays (steps that record nothing never write).
    const NONE: Self = Scatter {
        x: Shared::NONE,
        w: Shared::NONE,
        repulsion: Shared::NONE,
        phi: Shared::NONE,
        state: false,
        by_position: false,
    };

    /// The same arrays, of which only the terms (repulsion and path error) are written: the
    /// row's x and w are left as they are, for the caller to write.
    pub(crate) fn terms_only(self) -> Self {
        Scatter { state: false, ..self }
    }

    /// The same arrays, written at the robots' positions in the sorted storage instead of at
    /// their indices (sequentially, by a pass in storage order).
    fn by_position(self) -> Self {
        Scatter { by_position: true, ..self }
    }

    /// Writes the row of robot `i`, at position `p` in storage.
    ///
    /// # Safety
    /// `i` (or `p`, [`Scatter::by_position`]) is within the arrays, and no other thread
    /// writes that entry meanwhile.
    #[inline(always)]
    unsafe fn put(self, p: usize, i: usize, x: Vector<D>, w: Real, repulsion: Real, phi: Vector<D>) {
        let i = if self.by_position { p } else { i };
        // SAFETY: entry i (i * D + d of x and phi, i of w and repulsion) is within the
        // arrays of every robot and this thread's alone (the caller's word).
        unsafe {
            for d in 0..D {
                self.phi.write(i * D + d, phi[d]);
            }
            self.repulsion.write(i, repulsion);
            if self.state {
                for d in 0..D {
                    self.x.write(i * D + d, x[d]);
                }
                self.w.write(i, w);
            }
        }
    }
}

/// [`SortedPlatoon::step`]'s work on the robots at positions `first..first + xs.len()`; with
/// `RECORD`, their rows into `out` at their indices.
///
/// # Safety
/// With `RECORD`, `out` holds arrays of every robot (`id` indexes them) that no other thread
/// writes at these robots' indices meanwhile.
#[inline(always)]
unsafe fn step_chunk<const D: usize, P: Path<D> + ?Sized, const RECORD: bool>(
    from: &From<'_, D, P>,
    first: usize,
    xs: &mut [Vector<D>],
    wn: &mut [Real],
    out: Scatter<D>,
) -> bool {
    let From { field, path, w, id, start, w_star, dt } = *from;
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::available() {
        // SAFETY: the CPU has AVX2 (checked just above); `out` as the caller guarantees.
        return unsafe { step_chunk_avx2::<D, P, RECORD>(from, first, xs, wn, out) };
    }
    let period = field.period();
    let mut finite = true;
    for (b, (xs, wn)) in xs.chunks_mut(LANES).zip(wn.chunks_mut(LANES)).enumerate() {
        let p0 = first + b * LANES;
        let (f, df) = path.eval_lanes(&lanes_of(w, p0));
        for j in 0..xs.len() {
            let p = p0 + j;
            let mu = walk_at(w, id, start, p, field);
            let (ux, uw, rep, phi) = field.terms(xs[j], w[p], f[j], df[j], w_star, period, mu);
            if RECORD {
                // SAFETY: robot id[p]'s row (position p's, by position) is this chunk's alone (the
                // caller's word).
                unsafe { out.put(p, id[p] as usize, xs[j], w[p], rep, phi) };
            }
            (xs[j], wn[j]) = euler_update(xs[j], w[p], ux, uw, dt, period);
            finite &= xs[j].iter().fold(wn[j].is_finite(), |ok, c| ok & c.is_finite());
        }
    }
    finite
}

/// Robots moved at a time by [`move_out`] before the storage gives their room back.
const MOVE_BLOCK: usize = 1 << 15;

/// Moves `from` into `to` (each element into its `to.len() / from.len()` values by `put`),
/// from the end a block at a time, `from` shortened and its room given back after each
/// block: the two never both hold the whole array. `from` is empty after.
fn move_out<T>(from: &mut Vec<T>, to: &mut [Real], put: impl Fn(&mut [Real], &T)) {
    let n = from.len();
    if n == 0 {
        *from = Vec::new();
        return;
    }
    let k = to.len() / n;
    assert_eq!(to.len(), n * k);
    let mut hi = n;
    while hi > 0 {
        let lo = hi.saturating_sub(MOVE_BLOCK);
        for (to, from) in to[lo * k..hi * k].chunks_exact_mut(k).zip(&from[lo..hi]) {
            put(to, from);
        }
        from.truncate(lo);
        from.shrink_to_fit();
        hi = lo;
    }
}

/// Puts a row written in storage order (position p's values at p) in robot order, in place:
/// the values at p belong to robot `id[p]`. The arrays are first rotated so that position 0
/// lands at its robot (a platoon in order, stored from its `start`, is then in place but for
/// the robots that changed places), then every cycle of what is left is followed, one swap
/// per robot out of place; `id` is used up as the record of what is placed.
fn to_robot_order<const D: usize>(
    id: &mut [Idx],
    x: &mut [Real],
    w: &mut [Real],
    repulsion: &mut [Real],
    phi: &mut [Real],
) {
    let n = id.len();
    if n == 0 {
        return;
    }
    let c = id[0] as usize;
    id.rotate_right(c);
    w.rotate_right(c);
    repulsion.rotate_right(c);
    x.rotate_right(c * D);
    phi.rotate_right(c * D);
    for p in 0..n {
        loop {
            let j = id[p] as usize;
            if j == p {
                break;
            }
            // The values at p go to their robot j; j's go to p, to be placed in turn.
            for d in 0..D {
                x.swap(p * D + d, j * D + d);
                phi.swap(p * D + d, j * D + d);
            }
            w.swap(p, j);
            repulsion.swap(p, j);
            id[p] = id[j];
            id[j] = j as Idx;
        }
    }
}

/// The repulsion sum of the robot at position `p`, by the walk.
#[inline(always)]
fn walk_at<const D: usize>(w: &[Real], id: &[Idx], start: usize, p: usize, field: &Field<D>) -> Real {
    walk(p, start, w.len(), |q| (id[q] as usize, w[q]), field.period(), &field.repulsion)
}

/// [`step_chunk`] four robots per AVX2 vector: the sums of four positions at once where their
/// neighbours within R are contiguous in storage (not across the seam or the array's ends,
/// [`crate::neighbors::sums_lanes`]), the walk elsewhere; then the law and the update.
///
/// # Safety
/// The CPU must support AVX2; `out` as for [`step_chunk`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn step_chunk_avx2<const D: usize, P: Path<D> + ?Sized, const RECORD: bool>(
    from: &From<'_, D, P>,
    first: usize,
    xs: &mut [Vector<D>],
    wn: &mut [Real],
    out: Scatter<D>,
) -> bool {
    let From { field, path, w, id, start, w_star, dt } = *from;
    use crate::lane::{Avx2, Lane, WIDTH};
    use crate::law;
    use crate::neighbors::sums_lanes;
    let v = Avx2::here();
    let (n, period, g) = (w.len(), path.period(), field.gains);
    let mut bad = v.mask([false; WIDTH]);
    for b in (0..wn.len()).step_by(LANES) {
        let (f, df) = path.eval_lanes_inline(&lanes_of(w, first + b));
        for h in (0..LANES).step_by(WIDTH) {
            let (j0, p0) = (b + h, first + b + h);
            if j0 >= wn.len() {
                break;
            }
            let m = (wn.len() - j0).min(WIDTH);
            // The sorted stretch of storage the four are in (the order runs from `start` to
            // the end, then from 0 to `start`): their vectorised sums read within it.
            let stretch = if p0 >= start { (start, n) } else { (0, start) };
            let mu =
                if m == WIDTH && p0 + WIDTH <= stretch.1 {
                    let (sum, walks) = sums_lanes(w, p0, stretch.0, stretch.1, &field.repulsion);
                    if walks == 0 {
                        sum
                    } else {
                        let sums = sum.to_array();
                        v.array(std::array::from_fn(|l| {
                            if walks & (1 << l) != 0 {
                                walk_at(w, id, start, p0 + l, field)
                            } else {
                                sums[l]
                            }
                        }))
                    }
                } else {
                    v.array(std::array::from_fn(|l| {
                        if l < m {
                            walk_at(w, id, start, p0 + l, field)
                        } else {
                            0.0
                        }
                    }))
                };
            let wv = v.padded(&w[p0..p0 + m]);
            let xv = v.coordinates(&xs[j0..j0 + m]);
            let (fv, dfv) = (v.coordinates(&f[h..h + m]), v.coordinates(&df[h..h + m]));
            let law = law::terms(&g.lanes(wv), &xv, wv, &fv, &dfv, wv.splat(w_star), period, mu);
            if RECORD {
                let (rep, phi) = (law.repulsion.to_array(), law.phi.map(|c| c.to_array()));
                for l in 0..m {
                    let (p, j) = (p0 + l, j0 + l);
                    let phi = Vector::<D>::from_fn(|d, _| phi[d][l]);
                    // SAFETY: robot id[p]'s row (position p's, by position) is this chunk's alone (the
                    // caller's word).
                    unsafe { out.put(p, id[p] as usize, xs[j], w[p], rep[l], phi) };
                }
            }
            let (xv, wv, probe) = law::euler_update(&xv, wv, &law.ux, law.uw, wv.splat(dt), period);
            let valid = v.mask(std::array::from_fn(|l| l < m));
            bad = bad.or(law::non_finite(probe).and(valid));
            let (wa, xa) = (wv.to_array(), xv.map(|c| c.to_array()));
            for l in 0..m {
                wn[j0 + l] = wa[l];
                xs[j0 + l] = Vector::<D>::from_fn(|d, _| xa[d][l]);
            }
        }
    }
    bad.bits() == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neighbors::Neighborhood;
    use crate::repulsion::{Repulsion, RepulsionKind};
    use std::f64::consts::TAU;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn rows_in_storage_order_go_to_robot_order_in_place() {
        // Random orders, a platoon in order stored from its start (a rotation), the same
        // with a few robots that changed places, the identity; 2-D and 3-D (x and phi of
        // D values a robot), against the row put in place out of place.
        let mut seed = 11u64;
        for n in [1usize, 2, 7, 1000, 40_000] {
            let mut orders: Vec<Vec<Idx>> = Vec::new();
            let mut random: Vec<Idx> = (0..n as Idx).collect();
            for i in (1..n).rev() {
                random.swap(i, (lcg(&mut seed) * (i + 1) as f64) as usize);
            }
            orders.push(random);
            let c = n / 3;
            let rotated: Vec<Idx> = (0..n).map(|p| ((p + c) % n) as Idx).collect();
            let mut swapped = rotated.clone();
            for _ in 0..n / 50 {
                let p = (lcg(&mut seed) * (n - 1) as f64) as usize;
                swapped.swap(p, p + 1);
            }
            orders.extend([rotated, swapped, (0..n as Idx).collect()]);
            for id in orders {
                for d in [2usize, 3] {
                    let value = |k: usize| (k as f64 + 0.25).sqrt();
                    let (x, w, r, phi): (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) = (
                        (0..n * d).map(value).collect(),
                        (0..n).map(|k| -value(k)).collect(),
                        (0..n).map(|k| value(k) * 3.0).collect(),
                        (0..n * d).map(|k| -value(k) * 5.0).collect(),
                    );
                    let mut want = (vec![0.0; n * d], vec![0.0; n], vec![0.0; n], vec![0.0; n * d]);
                    for (p, &i) in id.iter().enumerate() {
                        let i = i as usize;
                        want.0[i * d..(i + 1) * d].copy_from_slice(&x[p * d..(p + 1) * d]);
                        want.3[i * d..(i + 1) * d].copy_from_slice(&phi[p * d..(p + 1) * d]);
                        (want.1[i], want.2[i]) = (w[p], r[p]);
                    }
                    let (mut x, mut w, mut r, mut phi, mut id) = (x, w, r, phi, id.clone());
                    if d == 2 {
                        to_robot_order::<2>(&mut id, &mut x, &mut w, &mut r, &mut phi);
                    } else {
                        to_robot_order::<3>(&mut id, &mut x, &mut w, &mut r, &mut phi);
                    }
                    assert!((x, w, r, phi) == want, "n {n} d {d}");
                    assert!(id.iter().enumerate().all(|(p, &i)| i as usize == p));
                }
            }
        }
    }

    #[test]
    fn moving_out_a_storage_array_moves_every_value_and_frees_it() {
        for n in [0usize, 1, MOVE_BLOCK - 1, MOVE_BLOCK, 2 * MOVE_BLOCK + 5] {
            let mut from: Vec<Vector<2>> = (0..n).map(|i| Vector::<2>::new(i as f64, -(i as f64))).collect();
            let mut to = vec![f64::NAN; 2 * n];
            move_out(&mut from, &mut to, |to, from| to.copy_from_slice(from.as_slice()));
            assert!(from.is_empty() && from.capacity() == 0);
            assert!(to.chunks_exact(2).enumerate().all(|(i, v)| v == [i as f64, -(i as f64)]), "n {n}");
        }
    }

    #[test]
    fn storage_sorts_like_the_index_order_and_robots_keep_their_state() {
        let mut seed = 5u64;
        let rep = Repulsion::new(RepulsionKind::Bounded, 0.001, 0.0005, 0.002, 10.0).unwrap();
        for (n, period) in [(50usize, Some(TAU)), (300, None), (5000, Some(TAU)), (777, Some(3.0))] {
            let span = period.unwrap_or(5.0);
            let mut w: Vec<f64> = (0..n).map(|_| (lcg(&mut seed) - 0.5) * span).collect();
            // Ties, -0 against +0, a robot at -period/2.
            (w[3], w[7], w[8], w[9]) = (w[2], w[2], -0.0, 0.0);
            if let Some(p) = period {
                w[10] = -p / 2.0;
            }
            let x: Vec<Vector<2>> = (0..n).map(|i| Vector::<2>::new(i as f64, -(i as f64))).collect();
            let circular = period.is_some();
            for parallel in [false, true] {
                let mut s = SortedPlatoon::<2>::default();
                // From scratch (robots far out of order: the full sort), then from a stale
                // order (small moves: the repair), then from storage turned backwards.
                s.load(&x, &w, circular, parallel);
                let mut w2 = w.clone();
                for v in w2.iter_mut() {
                    *v += (lcg(&mut seed) - 0.5) * span * 2e-3;
                    if let Some(p) = period {
                        *v = crate::law::wrap(*v, p);
                    }
                }
                // Ties still, and the zeros' signs turned (a tie either way: robot 8 first).
                (w2[3], w2[7], w2[8], w2[9]) = (w2[2], w2[2], 0.0, -0.0);
                for (case, wc) in [(0, &w), (1, &w2), (2, &w2)].into_iter() {
                    if case == 1 {
                        s.load(&x, wc, circular, parallel);
                    } else if case == 2 {
                        s.x.reverse();
                        s.w.reverse();
                        s.id.reverse();
                        let bad = descents(&s.storage(), n, circular, parallel);
                        s.reorder(bad, circular, parallel);
                    }
                    let mut hood = Neighborhood::default();
                    hood.prepare(wc, period, &rep, false);
                    let logical: Vec<usize> = (0..n).map(|l| s.id[(s.start + l) % n] as usize).collect();
                    assert_eq!(logical, hood.logical_order(), "n {n} case {case} parallel {parallel}");
                    for p in 0..n {
                        let i = s.id[p] as usize;
                        assert_eq!((s.x[p], s.w[p].to_bits()), (x[i], wc[i].to_bits()));
                    }
                    let (mut xb, mut wb) = (vec![Vector::<2>::zeros(); n], vec![f64::NAN; n]);
                    s.store(&mut xb, &mut wb, parallel);
                    assert!(xb == x && wb.iter().zip(wc.iter()).all(|(a, b)| a.to_bits() == b.to_bits()));
                }
            }
        }
    }
}
