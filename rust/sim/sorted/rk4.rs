//! RK4 steps of large platoons on the sorted storage.
//!
//! A step's base state (x, w and the robot indices, sorted by w at the step's start) stays in
//! the storage of [`SortedPlatoon`]; the stages' states, the accumulated velocities and the
//! next stage's w live beside it, at the same positions. Each of the four stages is one pass
//! over the positions: a robot's repulsion sum, its law (four robots per AVX2 vector where
//! the CPU has it), the accumulators, and the next stage's state. A stage's robots are
//! usually in the base order still (robots rarely overtake within a step), so its sums read
//! adjacent entries as the Euler step's do; a stage whose order changed is sorted apart
//! ([`Stages::sorted`]) and its sums written at the robots' positions first.
//!
//! Every number is computed as by [`crate::integrate::rk4_step`] through the velocity arrays
//! (the sums of each stage's unwrapped w over the same order, the same law, the same
//! accumulation and update), so the steps are bit-identical to the general loop's, for any
//! thread count (tested).

use super::{walk_at, Lead, Scatter, SortJob, SortedPlatoon};
use crate::bucket::{self, Keyed, Moved};
use crate::field::{Field, PAR_CHUNK};
use crate::integrate::wrap_opt;
use crate::math::{lanes_of, Real, Vector, LANES};
use crate::neighbors::{before, fix, sorted_by_w, Idx};
use crate::path::Path;
use crate::target::SharedTarget;
use crate::team::{self, Cursor, Exclusive, Shared, SpinBarrier};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

static GENERAL: AtomicBool = AtomicBool::new(false);

/// Sends RK4 steps of large platoons through the general loop (the velocity arrays) instead
/// of the sorted storage, for tests that compare the two; returns the previous setting.
#[cfg(feature = "python")]
pub fn set_general(general: bool) -> bool {
    GENERAL.swap(general, Ordering::Relaxed)
}

/// Whether RK4 steps go through the general loop ([`set_general`]).
pub fn general() -> bool {
    GENERAL.load(Ordering::Relaxed)
}

/// The stages of an RK4 step beside the sorted storage, by position (allocated on first use).
#[derive(Debug, Clone, Default)]
pub(crate) struct Stages<const D: usize> {
    /// A stage's x (x moves in place: no robot's law reads another's x).
    xs: Vec<Vector<D>>,
    /// A stage's w and the next one's (neighbours read w).
    ws: [Vec<Real>; 2],
    /// k1, then k1 + 2 (k2 + k3).
    k1: Vec<Vector<D>>,
    k1w: Vec<Real>,
    /// k2.
    k2: Vec<Vector<D>>,
    k2w: Vec<Real>,
    /// A stage whose order is not the base order: its sums by base position.
    mu: Vec<Real>,
    /// That stage's w and robots in their sorted order, and each one's base position.
    sw: Vec<Real>,
    sid: Vec<Idx>,
    home: Vec<Idx>,
    /// The counting sort's counters.
    counts: Vec<u32>,
}

impl<const D: usize> Stages<D> {
    fn sized(&mut self, n: usize) {
        if self.xs.len() != n {
            self.xs.resize(n, Vector::<D>::zeros());
            self.k1.resize(n, Vector::<D>::zeros());
            self.k2.resize(n, Vector::<D>::zeros());
            let [a, b] = &mut self.ws;
            for v in [a, b, &mut self.k1w, &mut self.k2w] {
                v.resize(n, 0.0);
            }
        }
    }
}

/// Where a stage's sums come from.
#[derive(Clone, Copy)]
enum Sums {
    /// The stage's w, sorted from this position in the base order (circular on a closed path).
    Storage(usize),
    /// Computed already, by base position.
    Given(Shared<Real>),
}

/// One stage's pass: the arrays (every robot's, by base position) and what it steps from.
#[derive(Clone, Copy)]
struct Pass<const D: usize> {
    n: usize,
    /// 1 to 4.
    stage: usize,
    /// The stage's w (read by every chunk).
    w: Shared<Real>,
    sums: Sums,
    id: Shared<Idx>,
    /// The base state: x (the new x written in place by the last stage) and w (read only).
    x0: Shared<Vector<D>>,
    w0: Shared<Real>,
    xs: Shared<Vector<D>>,
    /// The next stage's w (the step's new w after the last).
    to: Shared<Real>,
    k1: Shared<Vector<D>>,
    k1w: Shared<Real>,
    k2: Shared<Vector<D>>,
    k2w: Shared<Real>,
    /// The stage's virtual target, and the step to the next stage (dt/6 for the last).
    w_star: Real,
    h: Real,
    out: Option<Scatter<D>>,
}

/// The stages' virtual targets and steps from a step's w*: h = dt/2, dt/2, dt, then the
/// final dt/6, as `rk4_step` takes them.
fn schedule<const D: usize>(field: &Field<D>, w_star: Real, dt: Real) -> [(Real, Real); 4] {
    let t = SharedTarget { w_star, speed: field.gains.speed, period: field.period() };
    let half = t.advanced(0.5 * dt);
    [(w_star, 0.5 * dt), (half, 0.5 * dt), (half, dt), (t.advanced(dt), dt / 6.0)]
}

impl<const D: usize> SortedPlatoon<D> {
    /// Stage `stage`'s pass (see [`Pass`]).
    fn rk4_pass(
        &mut self,
        stage: usize,
        sums: Sums,
        (w_star, h): (Real, Real),
        out: Option<Scatter<D>>,
    ) -> Pass<D> {
        let n = self.w.len();
        let s = &mut self.stages;
        let [a, b] = &mut s.ws;
        let (w, to) = match stage {
            1 => (self.w.as_mut_ptr(), a.as_mut_ptr()),
            2 => (a.as_mut_ptr(), b.as_mut_ptr()),
            3 => (b.as_mut_ptr(), a.as_mut_ptr()),
            _ => (a.as_mut_ptr(), self.next.as_mut_ptr()),
        };
        Pass {
            n,
            stage,
            w: Shared::new(w),
            sums,
            id: Shared::new(self.id.as_mut_ptr()),
            x0: Shared::new(self.x.as_mut_ptr()),
            w0: Shared::new(self.w.as_mut_ptr()),
            xs: Shared::new(s.xs.as_mut_ptr()),
            to: Shared::new(to),
            k1: Shared::new(s.k1.as_mut_ptr()),
            k1w: Shared::new(s.k1w.as_mut_ptr()),
            k2: Shared::new(s.k2.as_mut_ptr()),
            k2w: Shared::new(s.k2w.as_mut_ptr()),
            w_star,
            h,
            out,
        }
    }

    /// The arrays of a step, sized.
    fn rk4_ready(&mut self) {
        let n = self.w.len();
        self.next.resize(n, 0.0);
        self.stages.sized(n);
    }

    /// Where the sums of stage `stage` come from, once the pass before wrote its w: the
    /// descents `bad` found within chunks of `len` positions, and those across them, say
    /// whether the base order is that stage's order (one descent, at its smallest, on a closed
    /// path; none on an open one); if not, the stage is sorted apart (on the current rayon pool
    /// with `parallel`), and the job that computes its sums comes too.
    fn stage_sums(
        &mut self,
        stage: usize,
        mut bad: Vec<usize>,
        len: usize,
        field: &Field<D>,
        parallel: bool,
    ) -> (Sums, Option<SumsJob>) {
        let n = self.w.len();
        let circular = field.period().is_some();
        let w = if stage == 3 { &self.stages.ws[1] } else { &self.stages.ws[0] };
        let id = &self.id;
        let descends = |p: usize, q: usize| before(w[p], w[q], id[p], id[q]);
        bad.extend((len..n).step_by(len).filter(|&p| descends(p, p - 1)));
        if circular && n > 1 && descends(0, n - 1) {
            bad.push(0);
        }
        match (circular, bad.len()) {
            (true, 1) => return (Sums::Storage(bad[0]), None),
            (false, 0) => return (Sums::Storage(0), None),
            _ => {}
        }
        let (start, s) = (self.start, &mut self.stages);
        let b = if stage == 3 { 1 } else { 0 };
        let w = std::mem::take(&mut s.ws[b]);
        let job = s.sorted(&w, id, start, bad, field, parallel);
        s.ws[b] = w;
        (Sums::Given(job.mu), Some(job))
    }
}

impl<const D: usize> Stages<D> {
    /// Sorts a stage whose w (`w`, by base position; `id` the robots there, `start` where the
    /// base order begins, `bad` its descents) is not in the base order, as the general loop's
    /// neighbourhood sorts it (the one order by w and index); returns the job that writes every
    /// robot's sum into `mu` at its base position.
    fn sorted<const E: usize>(
        &mut self,
        w: &[Real],
        id: &[Idx],
        start: usize,
        bad: Vec<usize>,
        field: &Field<E>,
        parallel: bool,
    ) -> SumsJob {
        let n = w.len();
        let circular = field.period().is_some();
        self.sw.clear();
        self.sw.extend_from_slice(w);
        self.sid.clear();
        self.sid.extend_from_slice(id);
        self.home.clear();
        self.home.extend(0..n as Idx);
        // The stage's robots in their own sorted order, each with its base position.
        let mut seq = Keyed { w: &mut self.sw, id: &mut self.sid, with: &mut self.home };
        let strategy = bucket::strategy();
        let fixed = if bucket::repairs(bad.len(), n) { fix(&mut seq, n, start, circular, bad) } else { None };
        let start = match fixed {
            Some(start) => start,
            None => {
                if strategy != bucket::Strategy::Repair && seq.w.iter().all(|w| w.is_finite()) {
                    // From the stage's storage itself (robots at their base positions).
                    let with = |p: usize| p as Idx;
                    bucket::sort_into(n, start, |p| w[p], &mut self.counts, Moved { w, id, with, to: seq });
                } else {
                    let (w, id) = (&*seq.w, &*seq.id);
                    let from = sorted_by_w(n, |p| (w[p], id[p]), parallel);
                    let (w, id, home) = (&*seq.w, &*seq.id, &*seq.with);
                    let moved: Vec<(Real, Idx, Idx)> =
                        from.iter().map(|&p| (w[p as usize], id[p as usize], home[p as usize])).collect();
                    for (p, (w, i, h)) in moved.into_iter().enumerate() {
                        (seq.w[p], seq.id[p], seq.with[p]) = (w, i, h);
                    }
                }
                0
            }
        };
        self.mu.resize(n, 0.0);
        SumsJob {
            w: Shared::new(self.sw.as_mut_ptr()),
            id: Shared::new(self.sid.as_mut_ptr()),
            home: Shared::new(self.home.as_mut_ptr()),
            mu: Shared::new(self.mu.as_mut_ptr()),
            n,
            start,
        }
    }
}

/// The sums of a stage sorted apart ([`Stages::sorted`]), in parts that threads take: each
/// part's positions, written into `mu` at their robots' base positions. Pointers valid until
/// the stages' arrays next change.
#[derive(Clone, Copy)]
struct SumsJob {
    w: Shared<Real>,
    id: Shared<Idx>,
    home: Shared<Idx>,
    mu: Shared<Real>,
    n: usize,
    start: usize,
}

impl SumsJob {
    /// The sums of positions `p0..p0 + len` (within 0..n).
    ///
    /// # Safety
    /// The arrays are as [`Stages::sorted`] left them, nothing writes them but the parts, and
    /// parts running at once have disjoint positions (`home` is a permutation: their writes
    /// to `mu` are disjoint too).
    unsafe fn part<const D: usize>(&self, p0: usize, len: usize, field: &Field<D>) {
        let n = self.n;
        // SAFETY: the sorted stage is only read while the parts run (the caller's word).
        let (w, id, home) = unsafe { (self.w.slice(n), self.id.slice(n), self.home.slice(n)) };
        let mut sums = [0.0; PAR_CHUNK];
        for c in (p0..p0 + len).step_by(PAR_CHUNK) {
            let m = PAR_CHUNK.min(p0 + len - c);
            sums_by_position(w, id, self.start, c, &mut sums[..m], field);
            for (j, &sum) in sums[..m].iter().enumerate() {
                // SAFETY: home[c + j] < n, and no other part has position c + j, so no other
                // writes that robot's entry (`home` is a permutation).
                unsafe { self.mu.write(home[c + j] as usize, sum) };
            }
        }
    }
}

/// The sums of positions `p0..p0 + out.len()` of a sorted order (`w`, `id`, circular from
/// `start`): the walk's, four positions per AVX2 vector where their neighbours are contiguous.
fn sums_by_position<const D: usize>(
    w: &[Real],
    id: &[Idx],
    start: usize,
    p0: usize,
    out: &mut [Real],
    field: &Field<D>,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::available() {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { sums_by_position_avx2(w, id, start, p0, out, field) };
    }
    for (j, o) in out.iter_mut().enumerate() {
        *o = walk_at(w, id, start, p0 + j, field);
    }
}

/// [`sums_by_position`] with AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sums_by_position_avx2<const D: usize>(
    w: &[Real],
    id: &[Idx],
    start: usize,
    p0: usize,
    out: &mut [Real],
    field: &Field<D>,
) {
    use crate::lane::WIDTH;
    use crate::neighbors::sums_lanes;
    let n = w.len();
    let mut j = 0;
    while j < out.len() {
        let p = p0 + j;
        let stretch = if p >= start { (start, n) } else { (0, start) };
        if j + WIDTH > out.len() || p + WIDTH > stretch.1 {
            out[j] = walk_at(w, id, start, p, field);
            j += 1;
            continue;
        }
        let (sum, walks) = sums_lanes(w, p, stretch.0, stretch.1, &field.repulsion);
        let sums = sum.to_array();
        for l in 0..WIDTH {
            out[j + l] = if walks & (1 << l) != 0 { walk_at(w, id, start, p + l, field) } else { sums[l] };
        }
        j += WIDTH;
    }
}

/// A chunk's own entries of the per-robot arrays (positions `first..first + len`).
struct Own<'a, const D: usize> {
    x0: &'a mut [Vector<D>],
    xs: &'a mut [Vector<D>],
    to: &'a mut [Real],
    k1: &'a mut [Vector<D>],
    k1w: &'a mut [Real],
    k2: &'a mut [Vector<D>],
    k2w: &'a mut [Real],
}

/// Robot `j` of a chunk after its stage's law gave (ux, uw): the accumulators and the next
/// stage's state, or (stage 4) the step's new state; `w0` its base w. Returns, for stage 4,
/// whether the new state is finite. The operations of `rk4_step`, in its order.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn update<const D: usize, const S: usize>(
    own: &mut Own<'_, D>,
    j: usize,
    w0: Real,
    ux: Vector<D>,
    uw: Real,
    h: Real,
    period: Option<Real>,
) -> bool {
    let x0 = own.x0[j];
    match S {
        1 => {
            (own.k1[j], own.k1w[j]) = (ux, uw);
        }
        2 => {
            (own.k2[j], own.k2w[j]) = (ux, uw);
        }
        3 => {
            own.k1[j] += (own.k2[j] + ux) * 2.0;
            own.k1w[j] += 2.0 * (own.k2w[j] + uw);
        }
        _ => {
            let x = x0 + (own.k1[j] + ux) * h;
            let dw = (own.k1w[j] + uw) * h;
            let w = wrap_opt(w0 + wrap_opt(dw, period), period);
            own.x0[j] = x;
            own.to[j] = w;
            return x.iter().fold(w.is_finite(), |ok, c| ok & c.is_finite());
        }
    }
    own.xs[j] = x0 + ux * h;
    own.to[j] = w0 + uw * h;
    true
}

/// A stage's pass over the chunk at positions `first..first + len`, and the descents of the
/// w it wrote within them: whether every value is finite (the step's new state, at the last
/// stage), and the descents.
///
/// # Safety
/// The pass's arrays hold `n` robots each (`id` a permutation); no other thread accesses
/// positions `first..first + len` of the per-robot arrays meanwhile, nor writes the stage's
/// w, the indices, the base w or given sums; with a row (`out`), no other thread writes these
/// robots' entries of it.
unsafe fn stage_chunk<const D: usize, P: Path<D> + ?Sized>(
    field: &Field<D>,
    path: &P,
    pass: &Pass<D>,
    first: usize,
    len: usize,
) -> (bool, Vec<usize>) {
    // SAFETY: as the caller guarantees, for each stage and row.
    let finite = unsafe {
        match (pass.stage, pass.out) {
            (1, Some(out)) => chunk_law::<D, P, 1, true>(field, path, pass, first, len, out),
            (1, None) => chunk_law::<D, P, 1, false>(field, path, pass, first, len, Scatter::NONE),
            (2, _) => chunk_law::<D, P, 2, false>(field, path, pass, first, len, Scatter::NONE),
            (3, _) => chunk_law::<D, P, 3, false>(field, path, pass, first, len, Scatter::NONE),
            _ => chunk_law::<D, P, 4, false>(field, path, pass, first, len, Scatter::NONE),
        }
    };
    // SAFETY: the indices are read only, and these positions of `to` are this chunk's alone.
    let (id, to) = unsafe { (pass.id.slice(pass.n), pass.to.slice_mut(first, len)) };
    let descends = |j: usize| before(to[j], to[j - 1], id[first + j], id[first + j - 1]);
    let mut bad = Vec::new();
    let mut j = 1;
    while j + 8 <= len {
        if (j..j + 8).fold(false, |any, k| any | (to[k] <= to[k - 1])) {
            bad.extend((j..j + 8).filter(|&k| descends(k)).map(|k| first + k));
        }
        j += 8;
    }
    bad.extend((j..len).filter(|&k| descends(k)).map(|k| first + k));
    (finite, bad)
}

/// [`stage_chunk`]'s law and update, for stage `S` (with `RECORD`, the row into `out`).
///
/// # Safety
/// As for [`stage_chunk`].
#[inline(always)]
unsafe fn chunk_law<const D: usize, P: Path<D> + ?Sized, const S: usize, const RECORD: bool>(
    field: &Field<D>,
    path: &P,
    pass: &Pass<D>,
    first: usize,
    len: usize,
    out: Scatter<D>,
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::available() {
        // SAFETY: the CPU has AVX2 (checked just above); the arrays as the caller guarantees.
        return unsafe { chunk_law_avx2::<D, P, S, RECORD>(field, path, pass, first, len, out) };
    }
    let n = pass.n;
    // SAFETY: the stage's w, the indices, the base w and given sums are only read during a
    // pass; the chunk's positions of the other arrays are its own (the caller's word).
    let (w, id, w0, mut own) =
        unsafe { (pass.w.slice(n), pass.id.slice(n), pass.w0.slice(n), own(pass, first, len)) };
    let period = field.period();
    let mut finite = true;
    for b in (0..len).step_by(LANES) {
        let p0 = first + b;
        let (f, df) = path.eval_lanes(&lanes_of(w, p0));
        for l in 0..LANES.min(len - b) {
            let (p, j) = (p0 + l, b + l);
            let mu = match pass.sums {
                Sums::Storage(start) => walk_at(w, id, start, p, field),
                // SAFETY: given sums are only read during a pass, n of them.
                Sums::Given(mu) => unsafe { mu.slice(n)[p] },
            };
            let x = if S == 1 { own.x0[j] } else { own.xs[j] };
            let (ux, uw, rep, phi) = field.terms(x, w[p], f[l], df[l], pass.w_star, period, mu);
            if RECORD {
                // SAFETY: robot id[p]'s row (position p's, by position) is this chunk's alone (the
                // caller's word).
                unsafe { out.put(p, id[p] as usize, x, w[p], rep, phi) };
            }
            finite &= update::<D, S>(&mut own, j, w0[p], ux, uw, pass.h, period);
        }
    }
    finite
}

/// The chunk's own entries of the pass's per-robot arrays.
///
/// # Safety
/// As for [`stage_chunk`].
#[inline(always)]
unsafe fn own<'a, const D: usize>(pass: &Pass<D>, first: usize, len: usize) -> Own<'a, D> {
    // SAFETY: positions first..first + len of these arrays of n robots are the chunk's alone.
    unsafe {
        Own {
            x0: pass.x0.slice_mut(first, len),
            xs: pass.xs.slice_mut(first, len),
            to: pass.to.slice_mut(first, len),
            k1: pass.k1.slice_mut(first, len),
            k1w: pass.k1w.slice_mut(first, len),
            k2: pass.k2.slice_mut(first, len),
            k2w: pass.k2w.slice_mut(first, len),
        }
    }
}

/// [`chunk_law`] four robots per AVX2 vector: their sums as the Euler pass computes them, and
/// their law.
///
/// # Safety
/// The CPU must support AVX2; the arrays as for [`stage_chunk`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn chunk_law_avx2<const D: usize, P: Path<D> + ?Sized, const S: usize, const RECORD: bool>(
    field: &Field<D>,
    path: &P,
    pass: &Pass<D>,
    first: usize,
    len: usize,
    out: Scatter<D>,
) -> bool {
    use crate::lane::{Avx2, Lane, WIDTH};
    use crate::law;
    use crate::neighbors::sums_lanes;
    let v = Avx2::here();
    let n = pass.n;
    // SAFETY: as in `chunk_law`.
    let (w, id, w0, mut own) =
        unsafe { (pass.w.slice(n), pass.id.slice(n), pass.w0.slice(n), own(pass, first, len)) };
    let (period, g) = (path.period(), field.gains);
    let mut finite = true;
    for b in (0..len).step_by(LANES) {
        let (f, df) = path.eval_lanes_inline(&lanes_of(w, first + b));
        for h in (0..LANES).step_by(WIDTH) {
            let (j0, p0) = (b + h, first + b + h);
            if j0 >= len {
                break;
            }
            let m = (len - j0).min(WIDTH);
            let mu = match pass.sums {
                Sums::Storage(start) => {
                    let stretch = if p0 >= start { (start, n) } else { (0, start) };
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
                    }
                }
                // SAFETY: given sums are only read during a pass, n of them.
                Sums::Given(mu) => v.padded(unsafe { &mu.slice(n)[p0..p0 + m] }),
            };
            let wv = v.padded(&w[p0..p0 + m]);
            let xv =
                if S == 1 { v.coordinates(&own.x0[j0..j0 + m]) } else { v.coordinates(&own.xs[j0..j0 + m]) };
            let (fv, dfv) = (v.coordinates(&f[h..h + m]), v.coordinates(&df[h..h + m]));
            let law = law::terms(&g.lanes(wv), &xv, wv, &fv, &dfv, wv.splat(pass.w_star), period, mu);
            let (ux, uw) = (law.ux.map(|c| c.to_array()), law.uw.to_array());
            let (rep, phi) = if RECORD {
                (law.repulsion.to_array(), law.phi.map(|c| c.to_array()))
            } else {
                ([0.0; 4], [[0.0; 4]; D])
            };
            for l in 0..m {
                let (p, j) = (p0 + l, j0 + l);
                if RECORD {
                    let x = own.x0[j];
                    let phi = Vector::<D>::from_fn(|d, _| phi[d][l]);
                    // SAFETY: robot id[p]'s row (position p's, by position) is this chunk's alone (the
                    // caller's word).
                    unsafe { out.put(p, id[p] as usize, x, w[p], rep[l], phi) };
                }
                let ux = Vector::<D>::from_fn(|d, _| ux[d][l]);
                finite &= update::<D, S>(&mut own, j, w0[p], ux, uw[l], pass.h, period);
            }
        }
    }
    finite
}

impl<const D: usize> SortedPlatoon<D> {
    /// RK4 steps one at a time, each stage's pass a fork-join on several threads with
    /// `parallel`; `between` as for [`SortedPlatoon::steps_team`] (the row is the state
    /// stepped from and its terms, k1's).
    ///
    /// # Safety
    /// As for [`SortedPlatoon::steps_team`].
    pub unsafe fn steps_rk4_each<P, F>(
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
        let (n, circular) = (self.w.len(), field.period().is_some());
        let mut next = between(None);
        while let Some((w_star, out)) = next {
            self.rk4_ready();
            let plan = schedule(field, w_star, dt);
            let mut sums = Sums::Storage(self.start);
            let mut finite = true;
            for stage in 1..=4 {
                let pass = self.rk4_pass(stage, sums, plan[stage - 1], if stage == 1 { out } else { None });
                // SAFETY: the pass's arrays hold n robots (`rk4_ready`, `id` a permutation),
                // each chunk's positions its own, the row's arrays every robot's (the
                // caller's word).
                let chunk = |c: usize| unsafe {
                    stage_chunk(field, path, &pass, c * PAR_CHUNK, PAR_CHUNK.min(n - c * PAR_CHUNK))
                };
                let chunks = n.div_ceil(PAR_CHUNK);
                let (ok, bad) = if parallel {
                    (0..chunks).into_par_iter().map(chunk).reduce(
                        || (true, Vec::new()),
                        |(fa, mut a), (fb, b)| {
                            a.extend(b);
                            (fa & fb, a)
                        },
                    )
                } else {
                    (0..chunks).map(chunk).fold((true, Vec::new()), |(fa, mut a), (fb, b)| {
                        a.extend(b);
                        (fa & fb, a)
                    })
                };
                if stage < 4 {
                    let job;
                    (sums, job) = self.stage_sums(stage + 1, bad, PAR_CHUNK, field, parallel);
                    if let Some(job) = job {
                        let part = |c: usize| {
                            // SAFETY: the parts are the chunks of 0..n, each once, and nothing
                            // else touches the stage's arrays meanwhile.
                            unsafe { job.part(c * PAR_CHUNK, PAR_CHUNK.min(n - c * PAR_CHUNK), field) }
                        };
                        if parallel {
                            (0..n.div_ceil(PAR_CHUNK)).into_par_iter().for_each(part);
                        } else {
                            (0..n.div_ceil(PAR_CHUNK)).for_each(part);
                        }
                    }
                } else {
                    finite = self.finish(ok, bad, PAR_CHUNK, circular, parallel);
                }
            }
            next = between(Some(finite));
        }
    }

    /// RK4 steps on a team of the current rayon pool's threads that stays together for the
    /// whole run, as [`SortedPlatoon::steps_team`] steps Euler's: every thread steps its share
    /// of a stage's chunks (then helps with the others'), the leader alone finds the next
    /// stage's order (and sorts it apart when it changed) and ends the step; barriers between.
    ///
    /// # Safety
    /// As for [`SortedPlatoon::steps_team`].
    pub unsafe fn steps_rk4_team<P, F>(&mut self, field: &Field<D>, path: &P, dt: Real, between: F)
    where
        P: Path<D> + ?Sized,
        F: FnMut(Option<bool>) -> Option<(Real, Option<Scatter<D>>)> + Send,
    {
        let circular = field.period().is_some();
        let threads = rayon::current_num_threads();
        let n = self.w.len();
        let chunks = n.div_ceil(PAR_CHUNK);
        let share = |v: usize| v * chunks / threads;
        self.rk4_ready();
        let team = Team {
            barrier: SpinBarrier::new(threads),
            lead: Exclusive::new(Rk4Lead { lead: Lead { sorted: self, between }, plan: [(0.0, 0.0); 4] }),
            pass: Exclusive::new(None),
            sums: Exclusive::new(None),
            sort: Exclusive::new(None),
            done: (0..threads).map(|_| std::sync::Mutex::new((true, Vec::new(), 0))).collect(),
            cursors: (0..threads).map(|v| Cursor::new(share(v))).collect(),
        };
        // The leader's start of a step (after `finite`, or the first): the next pass, or none.
        // Called by the leader alone, between two barriers.
        let next_step = |team: &Team<'_, D, F>, finite: Option<bool>| {
            for (v, cursor) in team.cursors.iter().enumerate() {
                cursor.reset(share(v));
            }
            // SAFETY: the leader alone between two barriers (every call's place) has the lead
            // and writes the pass.
            let (lead, pass) = unsafe { (team.lead.get(), team.pass.get()) };
            *pass = (lead.lead.between)(finite).map(|(w_star, out)| {
                lead.plan = schedule(field, w_star, dt);
                let sorted = &mut *lead.lead.sorted;
                let start = sorted.start;
                sorted.rk4_pass(1, Sums::Storage(start), lead.plan[0], out)
            });
        };
        // SAFETY: each phase's accesses are exclusive as `Team` documents: the leader alone
        // between the barriers, every thread its own chunks (and reads) during a pass, its
        // own part of a sort.
        let work = |k: usize| unsafe {
            if k == 0 {
                next_step(&team, None);
            }
            team.barrier.wait();
            while let Some(pass) = *team.pass.read() {
                let mut done = (true, Vec::new(), 0);
                for v in (k..threads).chain(0..k) {
                    loop {
                        let c = team.cursors[v].take();
                        if c >= share(v + 1) {
                            break;
                        }
                        let first = c * PAR_CHUNK;
                        let (finite, bad) = stage_chunk(field, path, &pass, first, PAR_CHUNK.min(n - first));
                        done.0 &= finite;
                        done.1.extend(bad);
                        done.2 += 1;
                    }
                }
                *team.done[k].lock().unwrap_or_else(|e| e.into_inner()) = done;
                team.barrier.wait();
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
                    assert_eq!(passed, chunks, "every chunk of a stage taken once");
                    let sorted = &mut *lead.lead.sorted;
                    if pass.stage < 4 {
                        let (sums, job) = sorted.stage_sums(pass.stage + 1, bad, PAR_CHUNK, field, false);
                        *team.pass.get() =
                            Some(sorted.rk4_pass(pass.stage + 1, sums, lead.plan[pass.stage], None));
                        *team.sums.get() = job;
                        *team.sort.get() = None;
                        for (v, cursor) in team.cursors.iter().enumerate() {
                            cursor.reset(share(v));
                        }
                    } else {
                        let count;
                        (finite, count) = sorted.end_step(all_finite, bad, PAR_CHUNK, circular);
                        *team.sums.get() = None;
                        *team.sort.get() = count.then(|| sorted.sort_job());
                        if !count {
                            next_step(&team, Some(finite));
                        }
                    }
                }
                team.barrier.wait();
                if let Some(job) = *team.sums.read() {
                    // The next stage's sums, sorted apart: every thread its share of them.
                    let (a, e) = (k * n / threads, (k + 1) * n / threads);
                    job.part(a, e - a, field);
                    team.barrier.wait();
                }
                if let Some(job) = *team.sort.read() {
                    job.part(k, threads);
                    team.barrier.wait();
                    if k == 0 {
                        let lead = team.lead.get();
                        lead.lead.sorted.sorted();
                        next_step(&team, Some(finite));
                    }
                    team.barrier.wait();
                }
            }
        };
        team::broadcast(&team.barrier, work);
    }
}

/// What the leader of an RK4 team has alone: the Euler team's, and the step's schedule.
struct Rk4Lead<'a, const D: usize, F> {
    lead: Lead<'a, D, F>,
    plan: [(Real, Real); 4],
}

/// A team of threads stepping RK4 together ([`SortedPlatoon::steps_rk4_team`]). Between two
/// barriers, either the leader alone touches `lead` and writes `pass`, `sums` and `sort`, or
/// every thread reads `pass` and the arrays through it, writes the chunks it took from
/// `cursors` (and their robots' row) and its entry of `done`, or its part of the sums or a
/// sort.
struct Team<'a, const D: usize, F> {
    barrier: SpinBarrier,
    lead: Exclusive<Rk4Lead<'a, D, F>>,
    pass: Exclusive<Option<Pass<D>>>,
    /// The next stage's sums, when it is sorted apart.
    sums: Exclusive<Option<SumsJob>>,
    sort: Exclusive<Option<SortJob<D>>>,
    done: Vec<std::sync::Mutex<(bool, Vec<usize>, usize)>>,
    cursors: Vec<Cursor>,
}
