//! Point robots (single integrators, the paper's model and the reference's numeric mode).

use super::lanes;
use super::sorted::{Scatter, Sink, SortedPlatoon};
use crate::error::{check_size, finite, non_negative, positive, try_reserve, CoreError, CoreResult};
use crate::field::{Field, Gains, Velocities};
use crate::integrate::{euler_step, euler_update, rk4_step, Integrator, Rk4Scratch, State};
use crate::math::{wrap, Real, Vector};
use crate::neighbors::{pair_sums, BRUTE_FORCE_MAX};
use crate::path::{AnyPath, Builtin, Dispatch, Path, PathVisitor};
use crate::pool::Pool;
use crate::repulsion::{Repulsion, RepulsionKind};
use crate::target::SharedTarget;
use std::sync::Arc;

/// Everything a point-robot simulation needs, dimension-agnostic (flat arrays), as it arrives
/// from a scenario. [`PointSimSpec::build`] validates it.
#[derive(Debug, Clone)]
pub struct PointSimSpec {
    /// The desired path.
    pub path: AnyPath,
    /// Initial positions, row-major (N, dim).
    pub x0: Vec<Real>,
    /// Initial virtual coordinates (N).
    pub w0: Vec<Real>,
    /// Initial target w*.
    pub w_star0: Real,
    /// Step length T, s.
    pub dt: Real,
    /// The integrator.
    pub integrator: Integrator,
    /// Path gains k_j: one for all dimensions or one per dimension.
    pub k: Vec<Real>,
    /// Rate s of w*, rad/s.
    pub speed: Real,
    /// Kw.
    pub kw: Real,
    /// D.
    pub d: Real,
    /// C, or `None` for the thesis relation at `d_opt`.
    pub c: Option<Real>,
    /// Desired spacing d_opt, rad (used for the automatic C).
    pub d_opt: Real,
    /// The repulsion function.
    pub repulsion: RepulsionKind,
    /// r, rad.
    pub r: Real,
    /// r_top, rad.
    pub r_top: Real,
    /// R, rad.
    pub big_r: Real,
    /// Cap of the paper form.
    pub alpha_max: Real,
    /// Worker threads: `None` for rayon's global pool, `Some(1)` for serial. Results are
    /// bit-identical whatever the count.
    pub threads: Option<usize>,
}

/// Platoons smaller than this step serially: below it, splitting costs more than it saves.
pub const PARALLEL_MIN_ROBOTS: usize = 4096;

/// Recorded rows of a run, flat and row-major, ready to become numpy arrays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frames {
    /// Robots per row.
    pub robots: usize,
    /// Dimension of the path's space.
    pub dim: usize,
    /// Time of each row, s.
    pub t: Vec<Real>,
    /// Positions (rows, N, dim).
    pub x: Vec<Real>,
    /// Virtual coordinates (rows, N).
    pub w: Vec<Real>,
    /// Target (rows).
    pub w_star: Vec<Real>,
    /// Repulsion term Kw D mu (rows, N).
    pub repulsion: Vec<Real>,
    /// Path error x - f(w) (rows, N, dim).
    pub path_error: Vec<Real>,
}

impl Frames {
    /// Empty frames for `robots` robots in `dim` dimensions, with room for `rows` (and for
    /// the small-platoon loop's full-width writes past the last row).
    pub fn with_capacity(robots: usize, dim: usize, rows: usize) -> Self {
        Self::try_with_capacity(robots, dim, rows as u128).expect("frames within this machine's memory")
    }

    /// [`Frames::with_capacity`] for a number of rows that comes from input: checked against
    /// this machine's memory and allocated fallibly (an error naming `steps`, not an abort).
    pub fn try_with_capacity(robots: usize, dim: usize, rows: u128) -> CoreResult<Self> {
        let slack = (LANE_ROW * dim) as u128;
        let (n, d) = (robots as u128, dim as u128);
        let what = format!("recording {rows} rows of {robots} robots in {dim}-D");
        let per_row = 2 + n * (2 * d + 2);
        check_size("steps", &what, rows.saturating_mul(per_row), 8)?;
        let mut f = Frames { robots, dim, ..Frames::default() };
        try_reserve(&mut f.t, rows, "steps", &what)?;
        try_reserve(&mut f.w_star, rows, "steps", &what)?;
        try_reserve(&mut f.x, rows * n * d + slack, "steps", &what)?;
        try_reserve(&mut f.w, rows * n + slack, "steps", &what)?;
        try_reserve(&mut f.repulsion, rows * n + slack, "steps", &what)?;
        try_reserve(&mut f.path_error, rows * n * d + slack, "steps", &what)?;
        Ok(f)
    }

    /// Number of rows recorded.
    pub fn rows(&self) -> usize {
        self.t.len()
    }
}

/// One recorded state: time, state and the terms evaluated there.
#[derive(Debug, Clone, Copy)]
pub struct Row<'a, const D: usize> {
    /// Time, s.
    pub t: Real,
    /// Positions.
    pub x: &'a [Vector<D>],
    /// Virtual coordinates.
    pub w: &'a [Real],
    /// The target.
    pub w_star: Real,
    /// Repulsion terms Kw D mu.
    pub repulsion: &'a [Real],
    /// Path errors x - f(w).
    pub phi: &'a [Vector<D>],
}

/// Receives the recorded states of a run (full frames, or running summaries).
pub trait Recorder {
    /// One recorded state.
    fn record<const D: usize>(&mut self, row: &Row<'_, D>);

    /// One recorded state of up to 4 robots held by lanes, as the small-platoon loop holds it.
    #[inline(always)]
    fn record_lanes<const D: usize>(&mut self, row: &LaneRow<'_, D>) {
        let xs: [Vector<D>; LANE_ROW] = std::array::from_fn(|l| Vector::<D>::from_fn(|d, _| row.x[d][l]));
        let ps: [Vector<D>; LANE_ROW] = std::array::from_fn(|l| Vector::<D>::from_fn(|d, _| row.phi[d][l]));
        let n = row.n;
        self.record(&Row {
            t: row.t,
            x: &xs[..n],
            w: &row.w[..n],
            w_star: row.w_star,
            repulsion: &row.repulsion[..n],
            phi: &ps[..n],
        });
    }

    /// Room for one more row of `n` robots of `dim` coordinates, written in place by the
    /// caller (every value) and then committed by [`Recorder::commit`]; `None` when this
    /// recorder takes rows by [`Recorder::record`] only.
    fn slots(&mut self, n: usize, dim: usize) -> Option<Slots> {
        let _ = (n, dim);
        None
    }

    /// Appends the row written into the last [`Recorder::slots`], with its time and target.
    ///
    /// # Safety
    /// Every value of those slots has been written since, and nothing else was recorded.
    unsafe fn commit(&mut self, t: Real, w_star: Real) {
        let _ = (t, w_star);
        unreachable!("commit without slots");
    }
}

/// A recorder that keeps nothing: for steps whose rows nobody reads (the robot mode's planner,
/// whose state is read back after each step).
#[derive(Debug, Clone, Copy, Default)]
pub struct Discard;

impl Recorder for Discard {
    #[inline(always)]
    fn record<const D: usize>(&mut self, _row: &Row<'_, D>) {}
}

/// One row's per-robot arrays in a recorder's spare capacity, for a step to write in place
/// (see [`Recorder::slots`]): `x` and `phi` hold `n * dim` values (robot i's at `i * dim..`),
/// `w` and `repulsion` `n`.
#[derive(Debug, Clone, Copy)]
pub struct Slots {
    /// Positions.
    pub x: *mut Real,
    /// Virtual coordinates.
    pub w: *mut Real,
    /// Repulsion terms Kw D mu.
    pub repulsion: *mut Real,
    /// Path errors.
    pub phi: *mut Real,
}

/// A [`Row`] of `n <= LANE_ROW` robots by lanes, coordinates first (`x[d][i]`, `phi[d][i]`); lanes
/// from `n` on are padding.
#[derive(Debug, Clone, Copy)]
pub struct LaneRow<'a, const D: usize> {
    /// Robots.
    pub n: usize,
    /// Time, s.
    pub t: Real,
    /// Positions by coordinate.
    pub x: &'a [[Real; LANE_ROW]; D],
    /// Virtual coordinates.
    pub w: &'a [Real; LANE_ROW],
    /// The target.
    pub w_star: Real,
    /// Repulsion terms Kw D mu.
    pub repulsion: &'a [Real; LANE_ROW],
    /// Path errors by coordinate.
    pub phi: &'a [[Real; LANE_ROW]; D],
}

impl Recorder for Frames {
    #[inline(always)]
    fn record<const D: usize>(&mut self, row: &Row<'_, D>) {
        // `extend` with exact-length iterators: one capacity check and one length update per
        // array and row (pushes update the length per value, `extend_from_slice` calls memcpy).
        self.t.push(row.t);
        self.w_star.push(row.w_star);
        self.w.extend(row.w.iter().copied());
        self.repulsion.extend(row.repulsion.iter().copied());
        let n = row.x.len();
        self.x.extend((0..n * D).map(|k| row.x[k / D][k % D]));
        self.path_error.extend((0..n * D).map(|k| row.phi[k / D][k % D]));
    }

    fn slots(&mut self, n: usize, dim: usize) -> Option<Slots> {
        assert!(n == self.robots && dim == self.dim);
        let room = |v: &mut Vec<Real>, k: usize| {
            v.reserve(k);
            // SAFETY: `reserve` made room for k values past the length.
            unsafe { v.as_mut_ptr().add(v.len()) }
        };
        Some(Slots {
            x: room(&mut self.x, n * dim),
            w: room(&mut self.w, n),
            repulsion: room(&mut self.repulsion, n),
            phi: room(&mut self.path_error, n * dim),
        })
    }

    unsafe fn commit(&mut self, t: Real, w_star: Real) {
        let (n, dim) = (self.robots, self.dim);
        self.t.push(t);
        self.w_star.push(w_star);
        // SAFETY: `slots` reserved these values and the caller wrote every one of them.
        unsafe {
            self.x.set_len(self.x.len() + n * dim);
            self.w.set_len(self.w.len() + n);
            self.repulsion.set_len(self.repulsion.len() + n);
            self.path_error.set_len(self.path_error.len() + n * dim);
        }
    }

    #[inline(always)]
    fn record_lanes<const D: usize>(&mut self, row: &LaneRow<'_, D>) {
        let n = row.n;
        self.t.push(row.t);
        self.w_star.push(row.w_star);
        push_lanes::<1>(&mut self.w, &[*row.w], n);
        push_lanes::<1>(&mut self.repulsion, &[*row.repulsion], n);
        push_lanes(&mut self.x, row.x, n);
        push_lanes(&mut self.path_error, row.phi, n);
    }
}

/// Robots per [`Recorder::record_lanes`] row: the lane loop's width.
pub const LANE_ROW: usize = 4;

/// Appends the first `n` robots of `lanes` (coordinates first) to `v` robot by robot, writing
/// all [`LANE_ROW`] robots' values (a few fixed-size stores instead of a loop of `n`) but
/// keeping `n`: the rest is spare capacity, overwritten by the next row.
#[inline(always)]
fn push_lanes<const D: usize>(v: &mut Vec<Real>, lanes: &[[Real; LANE_ROW]; D], n: usize) {
    // The row buffer below holds up to 3 coordinates per robot (paths are 2-D or 3-D).
    const { assert!(D <= 3) };
    assert!(n <= LANE_ROW);
    v.reserve(LANE_ROW * D);
    let row: [Real; LANE_ROW * 3] =
        std::array::from_fn(|k| if k < LANE_ROW * D { lanes[k % D][k / D] } else { 0.0 });
    let len = v.len();
    // SAFETY: `reserve` made room for LANE_ROW * D values past `len`, all written here; the
    // length then covers the first n * D of them, which are initialised.
    unsafe {
        std::ptr::copy_nonoverlapping(row.as_ptr(), v.as_mut_ptr().add(len), LANE_ROW * D);
        v.set_len(len + n * D);
    }
}

/// A running point-robot simulation in D dimensions.
#[derive(Debug, Clone)]
pub struct PointSim<const D: usize> {
    field: Field<D>,
    state: State<D>,
    integrator: Integrator,
    dt: Real,
    step: u64,
    vel: Velocities<D>,
    vel_valid: bool,
    rk4: Rk4Scratch<D>,
    /// Large platoons' unrecorded Euler steps: the robots in sorted order, and whether they
    /// hold the current state (instead of `state`).
    sorted: SortedPlatoon<D>,
    sorted_in: bool,
    /// Whether the sorted storage's order is newer than the velocity arrays' neighbourhood.
    hood_stale: bool,
    parallel: bool,
    /// Whether this `advance` call may step on a team of its pool's threads.
    team: bool,
    /// Where parallel steps run (the shared pool unless a thread count was asked for).
    pool: Pool,
    /// A path error past which the run has diverged: 10^6 times the start's scale (its
    /// largest path error or position, at least 1 m).
    diverge_limit: Real,
}

impl<const D: usize> PointSim<D>
where
    Builtin: Dispatch<D>,
{
    fn new(path: Arc<dyn Path<D>>, spec: &PointSimSpec) -> CoreResult<Self> {
        let n = spec.w0.len();
        // State, velocity arrays, neighbourhood and sorted storage: about (6 D + 8) f64 per
        // robot (more with RK4's stages), checked before any of it is allocated.
        let per_robot =
            (6 * D + 8 + if spec.integrator == Integrator::Rk4 { 3 * (2 * D + 2) + D + 1 } else { 0 }) * 8;
        check_size("robots", &format!("a platoon of {n} robots in {D}-D"), n as u128, per_robot)?;
        let k = match spec.k.len() {
            1 => Vector::<D>::repeat(spec.k[0]),
            l if l == D => Vector::<D>::from_column_slice(&spec.k),
            l => {
                return Err(CoreError::invalid(
                    "control.k",
                    format!("needs 1 or {D} gains (the path's dimension), got {l}"),
                ))
            }
        };
        for &kj in k.iter() {
            positive("control.k", kj)?;
        }
        let repulsion = Repulsion::new(spec.repulsion, spec.r, spec.r_top, spec.big_r, spec.alpha_max)?;
        let d = non_negative("control.D", spec.d)?;
        let c = match spec.c {
            Some(c) => non_negative("control.C", c)?,
            None => repulsion.auto_coordination_gain(spec.d_opt, d, n)?,
        };
        let gains = Gains {
            k,
            speed: finite("control.speed", spec.speed)?,
            kw: non_negative("control.kw", spec.kw)?,
            d,
            c,
        };
        let period = path.period();
        let mut x = Vec::with_capacity(n);
        for row in spec.x0.chunks_exact(D) {
            for &v in row {
                finite("robots.x", v)?;
            }
            x.push(Vector::<D>::from_column_slice(row));
        }
        let w = spec
            .w0
            .iter()
            .map(|&wi| finite("robots.w", wi).map(|wi| period.map_or(wi, |p| wrap(wi, p))))
            .collect::<CoreResult<Vec<_>>>()?;
        let w_star = finite("target.w0", spec.w_star0)?;
        let target =
            SharedTarget { w_star: period.map_or(w_star, |p| wrap(w_star, p)), speed: gains.speed, period };
        let mut sim = PointSim {
            field: Field { path, gains, repulsion },
            state: State { x, w, target },
            integrator: spec.integrator,
            dt: spec.dt,
            step: 0,
            // Allocated on first use (`sized`): sorted Euler steps, and rows recorded into a
            // recorder's slots, never need them.
            vel: Velocities::default(),
            vel_valid: false,
            rk4: if spec.integrator == Integrator::Rk4 { Rk4Scratch::new(n) } else { Rk4Scratch::default() },
            sorted: SortedPlatoon::default(),
            sorted_in: false,
            hood_stale: false,
            parallel: n >= PARALLEL_MIN_ROBOTS && spec.threads != Some(1),
            team: false,
            pool: Pool::new(spec.threads)?,
            diverge_limit: 0.0,
        };
        let scale = sim.state.x.iter().map(|x| x.norm()).fold(sim.largest_path_error().1.max(1.0), Real::max);
        sim.diverge_limit = 1e6 * scale;
        Ok(sim)
    }

    /// The field (path, gains with the resolved C, repulsion).
    pub fn field(&self) -> &Field<D> {
        &self.field
    }

    /// The current state.
    pub fn state(&self) -> &State<D> {
        &self.state
    }

    /// Steps taken so far.
    pub fn steps_done(&self) -> u64 {
        self.step
    }

    /// Replaces the robots' positions (the measured poses fed back into the DGVF).
    pub fn set_positions(&mut self, x: &[Vector<D>]) {
        self.state.x.copy_from_slice(x);
        self.vel_valid = false;
    }

    /// Follows robots that move by themselves: takes their positions `x` as the state,
    /// evaluates the field there (the velocities returned: what the robots should track), then
    /// advances only w and w* over `dt` in `substeps` Euler steps at those positions.
    ///
    /// Substeps because robots far from the path (or slower than the field) keep a large path
    /// error, which makes the w dynamics stiff: dt k (|f'|^2 - phi . f'') can exceed 2.
    pub fn follow(&mut self, x: &[Vector<D>], dt: Real, substeps: u32) -> CoreResult<Vec<Vector<D>>> {
        self.set_positions(x);
        self.ensure_velocities();
        let ux = self.vel.ux.clone();
        let period = self.state.target.period;
        let h = dt / substeps.max(1) as Real;
        let mut ok = true;
        for sub in 0..substeps.max(1) {
            if sub > 0 {
                self.vel_valid = false;
                self.ensure_velocities();
            }
            for (w, uw) in self.state.w.iter_mut().zip(&self.vel.uw) {
                let next = *w + h * uw;
                *w = period.map_or(next, |p| wrap(next, p));
                ok &= w.is_finite();
            }
            self.state.target.w_star = self.state.target.advanced(h);
        }
        self.step += 1;
        if !ok {
            return Err(CoreError::NonFinite {
                step: self.step,
                robot: self.state.w.iter().position(|w| !w.is_finite()).unwrap_or(0),
                hint: "the field at the robots' poses is not finite".into(),
            });
        }
        self.vel_valid = false;
        Ok(ux)
    }

    /// The velocities at the current state (evaluated if needed).
    pub fn velocities(&mut self) -> &Velocities<D> {
        self.ensure_velocities();
        &self.vel
    }

    fn ensure_velocities(&mut self) {
        if self.hood_stale {
            // The velocity arrays' neighbourhood starts from the sorted storage's order.
            let (order, start) = self.sorted.order();
            self.vel.hood.adopt(order, start);
            self.hood_stale = false;
        }
        if !self.vel_valid {
            let (s, field, vel) = (&self.state, &self.field, &mut self.vel);
            sized(vel, s.w.len());
            self.pool
                .run(self.parallel, |parallel| field.velocities(&s.x, &s.w, s.target.w_star, vel, parallel));
            self.vel_valid = true;
        }
    }

    fn record<R: Recorder>(&self, rec: &mut R) {
        let (s, v) = (&self.state, &self.vel);
        rec.record(&Row {
            t: self.step as Real * self.dt,
            x: &s.x,
            w: &s.w,
            w_star: s.target.w_star,
            repulsion: &v.repulsion,
            phi: &v.phi,
        });
    }

    /// Advances `steps` steps, recording into `frames` every state whose step index is a
    /// multiple of `record_every`, before stepping from it (so the state after the last step is
    /// left for the next call or [`PointSim::snapshot`]).
    pub fn advance<R: Recorder + Send>(
        &mut self,
        steps: u64,
        record_every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        // Steps may go on a team of the pool's threads (`SortedPlatoon::steps_team`) only
        // when this call owns its pool's threads: called from outside any rayon pool (a batch
        // runs rollouts on its pool, whose threads are busy with others), with threads that
        // each have a core to spin on.
        let outside = rayon::current_thread_index().is_none();
        self.team = self.parallel && outside && {
            let threads = self.pool.current_num_threads();
            threads > 1 && threads <= crate::pool::cores()
        };
        // Parallel steps run in this simulation's pool (fork-safe, see `crate::pool`), or in
        // the pool of the caller that already runs on one (a batch's rollouts).
        let result = if self.parallel && outside {
            let pool = self.pool.get()?;
            pool.install(|| self.advance_here(steps, record_every, frames))
        } else {
            self.advance_here(steps, record_every, frames)
        };
        self.team = false;
        result?;
        self.check_scale()
    }

    /// The largest distance of a robot from the path, and that robot: `|x - f(w)|`.
    fn largest_path_error(&self) -> (usize, Real) {
        let path = &self.field.path;
        let mut worst = (0, 0.0);
        for (i, (x, &w)) in self.state.x.iter().zip(&self.state.w).enumerate() {
            let e = (x - path.position(w)).norm();
            if e > worst.1 {
                worst = (i, e);
            }
        }
        worst
    }

    /// A state that stayed finite but whose path error grew past `diverge_limit`, as an error.
    fn check_scale(&self) -> CoreResult<()> {
        let (robot, error) = self.largest_path_error();
        if error > self.diverge_limit {
            return Err(CoreError::Diverged {
                rollout: None,
                step: self.step,
                robot,
                error,
                limit: self.diverge_limit,
            });
        }
        Ok(())
    }

    fn advance_here<R: Recorder + Send>(
        &mut self,
        steps: u64,
        record_every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        struct Visit<'a, const D: usize, R> {
            sim: &'a mut PointSim<D>,
            steps: u64,
            every: u64,
            frames: &'a mut R,
        }
        impl<const D: usize, R: Recorder + Send> PathVisitor<D> for Visit<'_, D, R>
        where
            Builtin: Dispatch<D>,
        {
            type Output = CoreResult<()>;
            fn visit<P: Path<D> + ?Sized>(self, path: &P) -> CoreResult<()> {
                self.sim.advance_with(path, self.steps, self.every, self.frames)
            }
        }
        let path = self.field.path.clone();
        Builtin::dispatch(&*path, Visit { sim: self, steps, every: record_every.max(1), frames })
    }

    /// The stepping loop, compiled for the path's concrete type (`path` is `self.field.path`).
    fn advance_with<P: Path<D> + ?Sized, R: Recorder + Send>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        if self.integrator == Integrator::Euler && self.state.w.len() <= BRUTE_FORCE_MAX && !self.parallel {
            return self.advance_small(path, steps, every, frames);
        }
        // Euler steps of a platoon the sorted walk serves go through the sorted storage (see
        // `SortedPlatoon`), recorded or not; RK4 and the others through the velocity arrays,
        // with the same bits.
        let period = self.field.period();
        let sortable = self.integrator == Integrator::Euler
            && self.state.w.len() > BRUTE_FORCE_MAX
            && period.is_none_or(|p| 2.0 * self.field.repulsion.big_r < p);
        let result = self.steps_with(path, steps, every, frames, sortable);
        self.unsort();
        result
    }

    /// Takes the state into the sorted storage, unless it holds the state already.
    fn sort_in(&mut self) {
        if !self.sorted_in {
            let s = &self.state;
            self.sorted.load(&s.x, &s.w, s.target.period.is_some(), self.parallel);
            self.sorted_in = true;
        }
    }

    /// Writes the sorted storage back into the state, if it holds the state.
    fn unsort(&mut self) {
        if self.sorted_in {
            self.sorted.store(&mut self.state.x, &mut self.state.w, self.parallel);
            self.sorted_in = false;
            self.hood_stale = true;
        }
    }

    /// [`PointSim::advance_with`]'s loop; `sortable`: whether the steps go through the sorted
    /// storage.
    fn steps_with<P: Path<D> + ?Sized, R: Recorder + Send>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
        sortable: bool,
    ) -> CoreResult<()> {
        if sortable {
            return self.steps_sorted(path, steps, every, frames);
        }
        sized(&mut self.vel, self.state.w.len());
        for _ in 0..steps {
            if !self.vel_valid {
                let s = &self.state;
                self.field.velocities_with(path, &s.x, &s.w, s.target.w_star, &mut self.vel, self.parallel);
                self.vel_valid = true;
            }
            if self.step.is_multiple_of(every) {
                self.record(frames);
            }
            let ok = match self.integrator {
                Integrator::Euler => euler_step(&mut self.state, &self.vel, self.dt, self.parallel),
                Integrator::Rk4 => rk4_step(
                    &self.field,
                    path,
                    &mut self.state,
                    &self.vel,
                    self.dt,
                    &mut self.rk4,
                    self.parallel,
                ),
            };
            self.vel_valid = false;
            self.step += 1;
            if !ok {
                return Err(self.non_finite());
            }
        }
        Ok(())
    }

    /// [`PointSim::steps_with`]'s steps through the sorted storage: on a team of the pool's
    /// threads where this call may ([`SortedPlatoon::steps_team`]), else one step (and one
    /// fork-join, on several threads) at a time; the same steps, rows and bits.
    fn steps_sorted<P: Path<D> + ?Sized, R: Recorder + Send>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        if steps == 0 {
            return Ok(());
        }
        self.sort_in();
        /// What follows a recorded step: the recorder's slots committed, or the row recorded
        /// from the state's arrays.
        enum Then {
            Nothing,
            Commit(Real, Real),
            Record,
        }
        let (n, dt) = (self.state.w.len(), self.dt);
        let (state, vel, step, vel_valid) =
            (&mut self.state, &mut self.vel, &mut self.step, &mut self.vel_valid);
        let (mut left, mut then, mut failed) = (steps, Then::Nothing, false);
        let between = |finite: Option<bool>| {
            if let Some(finite) = finite {
                match std::mem::replace(&mut then, Then::Nothing) {
                    Then::Nothing => {}
                    // SAFETY: the step wrote every robot's values into the slots (`Sink`).
                    Then::Commit(t, w_star) => unsafe { frames.commit(t, w_star) },
                    Then::Record => frames.record(&Row {
                        t: *step as Real * dt,
                        x: &state.x,
                        w: &state.w,
                        w_star: state.target.w_star,
                        repulsion: &vel.repulsion,
                        phi: &vel.phi,
                    }),
                }
                state.target.w_star = state.target.advanced(dt);
                *vel_valid = false;
                *step += 1;
                left -= 1;
                if !finite {
                    failed = true;
                    return None;
                }
            }
            if left == 0 {
                return None;
            }
            let (w_star, t) = (state.target.w_star, *step as Real * dt);
            let out = if *step % every != 0 {
                None
            } else if let Some(slots) = frames.slots(n, D) {
                then = Then::Commit(t, w_star);
                Some(Scatter::new(Sink::Flat(slots), n))
            } else {
                // The state stepped from and its terms, in robot order (`state` holds them
                // until `unsort`), for the recorder's `record`.
                then = Then::Record;
                sized(vel, n);
                let (x, w, repulsion, phi) = (&mut state.x, &mut state.w, &mut vel.repulsion, &mut vel.phi);
                Some(Scatter::new(Sink::Arrays { x, w, repulsion, phi }, n))
            };
            Some((w_star, out))
        };
        // SAFETY: a row's arrays (the recorder's slots, or the state's and velocities'
        // arrays) hold every robot, and nothing touches them until `between` is next called.
        unsafe {
            if self.team {
                self.sorted.steps_team(&self.field, path, dt, between);
            } else {
                self.sorted.steps_each(&self.field, path, dt, self.parallel, between);
            }
        }
        if failed {
            self.unsort();
            return Err(self.non_finite());
        }
        Ok(())
    }

    /// The error for a state that went non-finite, naming the first such robot.
    fn non_finite(&self) -> CoreError {
        let robot = self
            .state
            .x
            .iter()
            .zip(&self.state.w)
            .position(|(x, w)| !w.is_finite() || x.iter().any(|c| !c.is_finite()))
            .unwrap_or(0);
        CoreError::NonFinite {
            step: self.step,
            robot,
            hint: "a path expression left its domain, or the step is unstable (reduce dt or the gains k)"
                .into(),
        }
    }

    /// The Euler loop for small platoons, fused: pair sums, field, recording and update in one
    /// pass per step, on copies of the state in fixed-size arrays (registers, for the sizes
    /// compiled separately), so the steps cost what their arithmetic does. Every number is
    /// computed in the same order as by [`Field::velocities`] and [`euler_step`], so the
    /// results are bit-identical to the general loop (tested).
    fn advance_small<P: Path<D> + ?Sized, R: Recorder>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        #[cfg(target_arch = "x86_64")]
        if lanes::available() {
            return self.advance_lanes(path, steps, every, frames);
        }
        self.advance_small_scalar(path, steps, every, frames)
    }

    /// [`PointSim::advance_small`] without vector lanes (CPUs without AVX2): the fused loop
    /// compiled for each size up to 4 (the state then stays in registers), and once for
    /// larger ones.
    fn advance_small_scalar<P: Path<D> + ?Sized, R: Recorder>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        match self.state.w.len() {
            1 => self.fused::<1, P, R>(path, steps, every, frames),
            2 => self.fused::<2, P, R>(path, steps, every, frames),
            3 => self.fused::<3, P, R>(path, steps, every, frames),
            4 => self.fused::<4, P, R>(path, steps, every, frames),
            _ => self.fused::<BRUTE_FORCE_MAX, P, R>(path, steps, every, frames),
        }
    }

    /// [`PointSim::advance_small`] on a CPU with AVX2, one robot per vector lane: up to
    /// [`lanes::WIDTH`] robots in one vector ([`lanes::run`]), up to [`lanes::MAX_ROBOTS`] in
    /// groups of that many ([`lanes::run_groups`]; `groups` takes it for any size, for tests).
    #[cfg(target_arch = "x86_64")]
    fn advance_lanes<P: Path<D> + ?Sized, R: Recorder>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        self.advance_lanes_as(path, steps, every, frames, false)
    }

    /// [`PointSim::advance_lanes`], through [`lanes::run_groups`] for every size if `groups`.
    #[cfg(target_arch = "x86_64")]
    fn advance_lanes_as<P: Path<D> + ?Sized, R: Recorder>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
        groups: bool,
    ) -> CoreResult<()> {
        let (field, state, dt, step) = (&self.field, &mut self.state, self.dt, self.step);
        assert!(lanes::available() && state.w.len() <= lanes::MAX_ROBOTS);
        // SAFETY: the CPU has AVX2 (asserted), all either loop asks.
        let done = unsafe {
            if state.w.len() <= lanes::WIDTH && !groups {
                lanes::run(field, path, state, dt, step, steps, every, frames)
            } else {
                lanes::run_groups(field, path, state, dt, step, steps, every, frames)
            }
        };
        self.step = done.step;
        self.vel_valid = false;
        if done.finite {
            Ok(())
        } else {
            Err(self.non_finite())
        }
    }

    /// [`PointSim::advance_small`] for `M` robots, or any number up to `M` when `M` is
    /// [`BRUTE_FORCE_MAX`].
    #[inline(always)]
    fn fused<const M: usize, P: Path<D> + ?Sized, R: Recorder>(
        &mut self,
        path: &P,
        steps: u64,
        every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        let n = if M < BRUTE_FORCE_MAX { M } else { self.state.w.len() };
        let rep = self.field.repulsion;
        let mut target = self.state.target;
        // From the path, not the target: for the built-in curves a constant after inlining.
        let period = path.period();
        let dt = self.dt;
        let zero = Vector::<D>::zeros();
        // The state lives in local arrays whose addresses are never taken (the recorder gets
        // copies; element copies, not `copy_from_slice`), so that small sizes stay in registers.
        let (mut x, mut w) = ([zero; M], [0.0; M]);
        #[allow(clippy::manual_memcpy)]
        for i in 0..n {
            x[i] = self.state.x[i];
            w[i] = self.state.w[i];
        }
        let (mut ux, mut uw, mut repulsion, mut phi) = ([zero; M], [0.0; M], [0.0; M], [zero; M]);
        let mut step = self.step;
        let mut phase = step % every;
        let mut finite = true;
        for _ in 0..steps {
            let mut mu = [0.0; M];
            pair_sums(&w[..n], period, &rep, &mut mu[..n]);
            for i in 0..n {
                let (f, df) = path.eval(w[i]);
                (ux[i], uw[i], repulsion[i], phi[i]) =
                    self.field.terms(x[i], w[i], f, df, target.w_star, period, mu[i]);
            }
            if phase == 0 {
                let (x, w, repulsion, phi) = (x, w, repulsion, phi);
                frames.record(&Row {
                    t: step as Real * self.dt,
                    x: &x[..n],
                    w: &w[..n],
                    w_star: target.w_star,
                    repulsion: &repulsion[..n],
                    phi: &phi[..n],
                });
            }
            phase += 1;
            if phase == every {
                phase = 0;
            }
            let mut probe = 0.0;
            for i in 0..n {
                (x[i], w[i]) = euler_update(x[i], w[i], ux[i], uw[i], dt, period);
                probe += x[i].iter().fold(not_finite_probe(w[i]), |acc, &c| acc + not_finite_probe(c));
            }
            target.w_star = target.advanced(dt);
            step += 1;
            if probe != 0.0 {
                finite = false;
                break;
            }
        }
        #[allow(clippy::manual_memcpy)]
        for i in 0..n {
            self.state.x[i] = x[i];
            self.state.w[i] = w[i];
        }
        self.state.target = target;
        self.step = step;
        self.vel_valid = false;
        if finite {
            Ok(())
        } else {
            Err(self.non_finite())
        }
    }

    /// What the batch lanes (`batch_lanes`) step: the field, the state and the step count (as
    /// mutable: the lanes write them back), the step length and whether the run is Euler's.
    pub(crate) fn lane_parts(&mut self) -> (&Field<D>, &mut State<D>, &mut u64, Real, bool) {
        self.vel_valid = false;
        let euler = self.integrator == Integrator::Euler && !self.parallel;
        (&self.field, &mut self.state, &mut self.step, self.dt, euler)
    }

    /// [`PointSim::advance`]'s end for steps taken elsewhere (the batch lanes): the error for a
    /// state that went non-finite, or the divergence check.
    pub(crate) fn lanes_done(&self, finite: bool) -> CoreResult<()> {
        if finite {
            self.check_scale()
        } else {
            Err(self.non_finite())
        }
    }

    /// Records the current state as one row.
    ///
    /// After sorted steps, the sorted storage is freed first (the next steps sort the robots
    /// again: the same order, the same bits), and a recorder with slots gets the row's terms
    /// written straight into them, without the velocity arrays: a large run's last row costs
    /// the row and the neighbourhood, not two more copies of the platoon.
    pub fn snapshot<R: Recorder>(&mut self, frames: &mut R) {
        if self.hood_stale {
            let (order, start) = self.sorted.order();
            self.vel.hood.adopt(order, start);
            self.hood_stale = false;
            self.sorted = SortedPlatoon::default();
        }
        let n = self.state.w.len();
        if !self.vel_valid {
            if let Some(slots) = frames.slots(n, D) {
                // SAFETY: `slots` has room for n * D, n, n and n * D values past the rows
                // recorded, each written below before `commit`, and nothing else meanwhile.
                let (x, w, repulsion, phi) = unsafe {
                    (
                        std::slice::from_raw_parts_mut(slots.x, n * D),
                        std::slice::from_raw_parts_mut(slots.w, n),
                        std::slice::from_raw_parts_mut(slots.repulsion, n),
                        std::slice::from_raw_parts_mut(slots.phi, n * D),
                    )
                };
                let (s, field, hood) = (&self.state, &self.field, &mut self.vel.hood);
                for (to, from) in x.chunks_exact_mut(D).zip(&s.x) {
                    to.copy_from_slice(from.as_slice());
                }
                w.copy_from_slice(&s.w);
                self.pool.run(self.parallel, |parallel| {
                    field.row_terms(&s.x, &s.w, s.target.w_star, hood, repulsion, phi, parallel)
                });
                // SAFETY: every value of the slots is written.
                unsafe { frames.commit(self.step as Real * self.dt, s.target.w_star) };
                return;
            }
        }
        self.ensure_velocities();
        self.record(frames);
    }
}

/// Sizes velocity arrays for `n` robots if they are not (they are allocated on first use),
/// keeping their neighbourhood.
fn sized<const D: usize>(vel: &mut Velocities<D>, n: usize) {
    if vel.uw.len() != n {
        let hood = std::mem::take(&mut vel.hood);
        *vel = Velocities { hood, ..Velocities::new(n) };
    }
}

/// 0 for a finite `v`, NaN otherwise: summed over a state, one test per step for all values.
#[inline(always)]
#[allow(clippy::eq_op)]
fn not_finite_probe(v: Real) -> Real {
    v - v
}

/// A point-robot simulation of either dimension.
#[derive(Debug, Clone)]
pub enum AnyPointSim {
    /// Planar.
    D2(PointSim<2>),
    /// In space.
    D3(PointSim<3>),
}

impl PointSimSpec {
    /// Validates the spec and builds the simulation.
    pub fn build(&self) -> CoreResult<AnyPointSim> {
        positive("dt", self.dt)?;
        let n = self.w0.len();
        if n == 0 {
            return Err(CoreError::invalid("robots", "needs at least one robot"));
        }
        if u32::try_from(n).is_err() {
            return Err(CoreError::invalid("robots", format!("at most {} robots, got {n}", u32::MAX)));
        }
        let dim = self.path.dim();
        if self.x0.len() != n * dim {
            return Err(CoreError::invalid(
                "robots.x",
                format!(
                    "needs {n} positions of {dim} coordinates (the path's dimension) to match robots.w, got {} numbers",
                    self.x0.len()
                ),
            ));
        }
        Ok(match &self.path {
            AnyPath::D2(p) => AnyPointSim::D2(PointSim::new(p.clone(), self)?),
            AnyPath::D3(p) => AnyPointSim::D3(PointSim::new(p.clone(), self)?),
        })
    }
}

impl AnyPointSim {
    /// Robots in the platoon.
    pub fn robots(&self) -> usize {
        match self {
            AnyPointSim::D2(s) => s.state().w.len(),
            AnyPointSim::D3(s) => s.state().w.len(),
        }
    }

    /// Dimension of the path's space.
    pub fn dim(&self) -> usize {
        match self {
            AnyPointSim::D2(_) => 2,
            AnyPointSim::D3(_) => 3,
        }
    }

    /// The coordination gain C in use (resolved when automatic).
    pub fn coordination_gain(&self) -> Real {
        match self {
            AnyPointSim::D2(s) => s.field().gains.c,
            AnyPointSim::D3(s) => s.field().gains.c,
        }
    }

    /// Steps taken so far.
    pub fn steps_done(&self) -> u64 {
        match self {
            AnyPointSim::D2(s) => s.steps_done(),
            AnyPointSim::D3(s) => s.steps_done(),
        }
    }

    /// The current state, flat: positions (N x dim), virtual coordinates (N) and w*.
    pub fn state_flat(&self) -> (Vec<Real>, Vec<Real>, Real) {
        fn flat<const D: usize>(s: &State<D>) -> (Vec<Real>, Vec<Real>, Real) {
            (s.x.iter().flat_map(|v| v.iter().copied()).collect(), s.w.clone(), s.target.w_star)
        }
        match self {
            AnyPointSim::D2(s) => flat(s.state()),
            AnyPointSim::D3(s) => flat(s.state()),
        }
    }

    /// Empty frames sized for `rows` rows.
    pub fn frames(&self, rows: usize) -> Frames {
        Frames::with_capacity(self.robots(), self.dim(), rows)
    }

    /// Empty frames sized for `rows` rows, a number that comes from input (see
    /// [`Frames::try_with_capacity`]).
    pub fn try_frames(&self, rows: u128) -> CoreResult<Frames> {
        Frames::try_with_capacity(self.robots(), self.dim(), rows)
    }

    /// See [`PointSim::advance`].
    pub fn advance<R: Recorder + Send>(
        &mut self,
        steps: u64,
        record_every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        match self {
            AnyPointSim::D2(s) => s.advance(steps, record_every, frames),
            AnyPointSim::D3(s) => s.advance(steps, record_every, frames),
        }
    }

    /// See [`PointSim::snapshot`].
    pub fn snapshot<R: Recorder>(&mut self, frames: &mut R) {
        match self {
            AnyPointSim::D2(s) => s.snapshot(frames),
            AnyPointSim::D3(s) => s.snapshot(frames),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::PathSpec;
    use std::f64::consts::PI;

    const DEG: f64 = PI / 180.0;

    fn circle(radius: f64) -> AnyPath {
        PathSpec::Circle { center: [0.0, 0.0], radius }.build().unwrap()
    }

    fn spec(path: AnyPath, x0: Vec<f64>, w0: Vec<f64>, integrator: Integrator) -> PointSimSpec {
        PointSimSpec {
            path,
            x0,
            w0,
            w_star0: 0.0,
            dt: 0.1,
            integrator,
            k: vec![3.0],
            speed: 1.0,
            kw: 0.5,
            d: 1.0,
            c: None,
            d_opt: 30.0 * DEG,
            repulsion: RepulsionKind::Bounded,
            r: 15.0 * DEG,
            r_top: 5.0 * DEG,
            big_r: 45.0 * DEG,
            alpha_max: 10.0,
            threads: Some(1),
        }
    }

    fn run(spec: &PointSimSpec, steps: u64) -> Frames {
        let mut sim = spec.build().unwrap();
        let mut frames = sim.frames(steps as usize + 1);
        sim.advance(steps, 1, &mut frames).unwrap();
        sim.snapshot(&mut frames);
        frames
    }

    #[test]
    fn first_euler_step_of_the_published_run() {
        // The first two rows of the published log circle2_robot0.csv (six significant digits).
        let s = spec(circle(1.6), vec![-2.0, -2.0, -1.5, 2.0], vec![0.5, 1.0], Integrator::Euler);
        let f = run(&s, 1);
        let row1 = [-1.05547, -1.02946, 0.187146, 0.1, -2.62753, -1.32715];
        let ours = [f.x[4], f.x[5], f.w[2], f.w_star[1], f.path_error[4], f.path_error[5]];
        for (a, b) in ours.iter().zip(row1) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn auto_gain_spaces_three_robots_at_d_opt() {
        let mut s =
            spec(circle(1.8), vec![-4.0, -4.0, -3.5, 4.0, 2.0, 3.75], vec![0.5, 1.0, 1.5], Integrator::Rk4);
        s.speed = -1.0;
        let f = run(&s, 3000);
        let last: Vec<f64> = f.w[f.w.len() - 3..].to_vec();
        let mut sorted = last.clone();
        sorted.sort_by(f64::total_cmp);
        for pair in sorted.windows(2) {
            assert!((pair[1] - pair[0] - 30.0 * DEG).abs() < 1e-6, "{sorted:?}");
        }
    }

    #[test]
    fn rk4_is_fourth_order_on_a_smooth_run() {
        // Gaps stay inside (r, R): the field is smooth along the whole run.
        let w0 = vec![0.0, 0.6, 1.15];
        let x0: Vec<f64> = w0.iter().flat_map(|w: &f64| [2.3 * w.cos(), 2.3 * w.sin()]).collect();
        let final_w = |dt: f64| {
            let mut s = spec(circle(1.8), x0.clone(), w0.clone(), Integrator::Rk4);
            (s.dt, s.speed, s.kw) = (dt, -1.0, 1.0);
            let f = run(&s, (3.0 / dt).round() as u64);
            f.w[f.w.len() - 3..].to_vec()
        };
        let truth = final_w(0.0005);
        let err = |dt| final_w(dt).iter().zip(&truth).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let order = (err(0.02) / err(0.01)).log2();
        assert!((3.6..4.4).contains(&order), "observed order {order}");
    }

    /// (sqrt(w), log(w)): leaves its domain at w <= 0.
    fn sqrt_log() -> AnyPath {
        PathSpec::Expression {
            coords: vec!["sqrt(w)".into(), "log(w)".into()],
            derivatives: vec![None, None],
            period: None,
            constants: vec![],
        }
        .build()
        .unwrap()
    }

    #[test]
    fn leaving_an_expression_domain_stops_the_run() {
        let path = sqrt_log();
        let mut s = spec(path, vec![1.0, 0.0], vec![0.3], Integrator::Euler);
        s.speed = -1.0;
        let mut sim = s.build().unwrap();
        let mut frames = sim.frames(0);
        match sim.advance(100, 1, &mut frames) {
            Err(CoreError::NonFinite { robot: 0, step, .. }) => assert!(step > 0),
            other => panic!("expected NonFinite, got {other:?}"),
        }
    }

    #[test]
    fn a_run_that_grows_without_bound_is_an_error_before_it_overflows() {
        // k = 30 at dt = 0.1 on the reference's circle: Euler's factor |1 - dt k (1 + r^2)| is
        // about 12, so the path error grows 12-fold per step; it stays finite for ~280 steps.
        for n in [3, 40] {
            let w0: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
            let x0: Vec<f64> = w0.iter().flat_map(|w| [2.0 * w.cos(), 2.0 * w.sin()]).collect();
            let mut s = spec(circle(1.6), x0, w0, Integrator::Euler);
            s.k = vec![30.0];
            let mut sim = s.build().unwrap();
            let mut steps = 0;
            let err = loop {
                match sim.advance(10, 1, &mut Discard) {
                    Ok(()) => steps += 10,
                    Err(e) => break e,
                }
                assert!(steps < 1000, "never stopped");
            };
            match err {
                CoreError::Diverged { step, error, limit, rollout: None, .. } => {
                    assert!(error > limit && limit >= 1e6 && error.is_finite(), "{error} {limit}");
                    assert!(step <= 30, "{step}");
                }
                other => panic!("expected Diverged, got {other:?}"),
            }
        }
        // A run that converges is left alone, at any length.
        let mut ok =
            spec(circle(1.6), vec![-2.0, -2.0, 2.0, 3.0], vec![0.5, 1.0], Integrator::Euler).build().unwrap();
        ok.advance(5000, 1000, &mut Discard).unwrap();
    }

    #[test]
    fn recording_more_rows_than_memory_holds_is_an_error_naming_steps() {
        let sim = spec(circle(1.6), vec![-2.0, -2.0], vec![0.5], Integrator::Euler).build().unwrap();
        match sim.try_frames(1 << 62) {
            Err(CoreError::Invalid { field, message }) => {
                assert_eq!(field, "steps");
                assert!(message.contains("bytes") && message.contains("this machine has"), "{message}");
            }
            other => panic!("expected an error, got {other:?}"),
        }
        assert_eq!(sim.try_frames(10).unwrap().t.capacity(), 10);
    }

    #[test]
    fn invalid_specs_name_their_field() {
        let field = |s: PointSimSpec| match s.build() {
            Err(CoreError::Invalid { field, .. }) => field,
            other => panic!("expected Invalid, got {other:?}"),
        };
        let base = || spec(circle(1.6), vec![-2.0, -2.0, -1.5, 2.0], vec![0.5, 1.0], Integrator::Euler);
        assert_eq!(field(PointSimSpec { dt: 0.0, ..base() }), "dt");
        assert_eq!(field(PointSimSpec { k: vec![3.0, -1.0], ..base() }), "control.k");
        assert_eq!(field(PointSimSpec { k: vec![1.0; 3], ..base() }), "control.k");
        assert_eq!(field(PointSimSpec { x0: vec![0.0; 3], ..base() }), "robots.x");
        assert_eq!(field(PointSimSpec { w0: vec![0.5, f64::NAN], ..base() }), "robots.w");
        assert_eq!(field(PointSimSpec { w0: vec![], x0: vec![], ..base() }), "robots");
        assert_eq!(field(PointSimSpec { r_top: 20.0 * DEG, ..base() }), "spacing.r_top");
        assert_eq!(field(PointSimSpec { d_opt: 10.0 * DEG, ..base() }), "spacing.d_opt");
        assert_eq!(field(PointSimSpec { kw: -1.0, ..base() }), "control.kw");
        assert_eq!(field(PointSimSpec { c: Some(f64::INFINITY), ..base() }), "control.C");
    }

    #[test]
    fn thread_count_does_not_change_a_bit() {
        let n = PARALLEL_MIN_ROBOTS + 1000;
        let gap = 2.0 * PI / n as f64;
        let w0: Vec<f64> =
            (0..n).map(|i| -PI + gap * i as f64 + 0.3 * gap * ((i * 7919) % 13) as f64 / 13.0).collect();
        // Robots numbered out of order too: the first step sorts them from scratch.
        let scrambled: Vec<f64> = (0..n).map(|i| w0[(i * 2311) % n]).collect();
        for (integrator, w0) in
            [(Integrator::Euler, &w0), (Integrator::Rk4, &w0), (Integrator::Euler, &scrambled)]
        {
            let w0 = w0.clone();
            let x0: Vec<f64> = w0.iter().flat_map(|w| [2.1 * w.cos(), 1.9 * w.sin()]).collect();
            let mut s = spec(circle(2.0), x0.clone(), w0.clone(), integrator);
            (s.d_opt, s.r, s.r_top, s.big_r) = (0.9 * gap, 0.5 * gap, 0.1 * gap, 1.35 * gap);
            let runs: Vec<Frames> = [Some(1), Some(2), None]
                .into_iter()
                .map(|threads| run(&PointSimSpec { threads, ..s.clone() }, 20))
                .collect();
            for other in &runs[1..] {
                assert_eq!(other, &runs[0]);
            }
        }
    }

    /// The general loop, from the public pieces: the field, then the Euler step.
    fn general_loop<const D: usize>(sim: &PointSim<D>, steps: u64) -> Frames
    where
        Builtin: Dispatch<D>,
    {
        let field = sim.field().clone();
        let mut state = sim.state().clone();
        let n = state.w.len();
        let (mut vel, mut frames) = (Velocities::<D>::new(n), Frames::with_capacity(n, D, 0));
        for step in 0..steps {
            field.velocities(&state.x, &state.w, state.target.w_star, &mut vel, false);
            let row = Row {
                t: step as Real * sim.dt,
                x: &state.x,
                w: &state.w,
                w_star: state.target.w_star,
                repulsion: &vel.repulsion,
                phi: &vel.phi,
            };
            frames.record(&row);
            assert!(euler_step(&mut state, &vel, sim.dt, false));
        }
        frames
    }

    /// The small-platoon loop without vector lanes.
    fn scalar_loop<const D: usize>(sim: &mut PointSim<D>, steps: u64) -> Frames
    where
        Builtin: Dispatch<D>,
    {
        struct Visit<'a, const D: usize> {
            sim: &'a mut PointSim<D>,
            steps: u64,
        }
        impl<const D: usize> PathVisitor<D> for Visit<'_, D>
        where
            Builtin: Dispatch<D>,
        {
            type Output = Frames;
            fn visit<P: Path<D> + ?Sized>(self, path: &P) -> Frames {
                let mut frames = Frames::with_capacity(self.sim.state.w.len(), D, self.steps as usize);
                self.sim.advance_small_scalar(path, self.steps, 1, &mut frames).unwrap();
                frames
            }
        }
        let path = sim.field.path.clone();
        Builtin::dispatch(&*path, Visit { sim, steps })
    }

    #[test]
    fn fused_small_loop_equals_the_general_loop_bit_for_bit() {
        let paths = [
            circle(1.8),
            PathSpec::Lissajous { center: [0.2, -0.1], a: 2.0, b: 0.5 }.build().unwrap(),
            PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
            PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
        ];
        for path in paths {
            for n in [1usize, 2, 3, 4, 5, 9] {
                for kind in [RepulsionKind::Bounded, RepulsionKind::Paper] {
                    let dim = path.dim();
                    // Crowded on purpose: every pair interacts, some saturate, one tie.
                    let w0: Vec<f64> = (0..n).map(|i| 0.3 + 0.2 * i as f64 - 0.05 * (i % 2) as f64).collect();
                    let mut w0 = w0;
                    if n > 3 {
                        w0[3] = w0[2];
                    }
                    let x0: Vec<f64> = (0..n * dim)
                        .map(|k| 1.5 * ((k * 37 % 11) as f64 / 11.0 - 0.5) + 0.3 * k as f64)
                        .collect();
                    let mut s = spec(path.clone(), x0, w0, Integrator::Euler);
                    s.repulsion = kind;
                    let steps = 300;
                    let mut sim = s.build().unwrap();
                    let mut fused = sim.frames(steps);
                    sim.advance(steps as u64, 1, &mut fused).unwrap();
                    // The loop CPUs without AVX2 run (on others, sizes up to 4 take the lanes).
                    let scalar = match s.build().unwrap() {
                        AnyPointSim::D2(mut g) => scalar_loop(&mut g, steps as u64),
                        AnyPointSim::D3(mut g) => scalar_loop(&mut g, steps as u64),
                    };
                    let general = match s.build().unwrap() {
                        AnyPointSim::D2(g) => general_loop(&g, steps as u64),
                        AnyPointSim::D3(g) => general_loop(&g, steps as u64),
                    };
                    assert_eq!(fused, general, "path dim {dim}, {n} robots, {kind:?}");
                    assert_eq!(scalar, general, "scalar loop: path dim {dim}, {n} robots, {kind:?}");
                    assert!(fused.repulsion.iter().any(|&r| r != 0.0) || n == 1);
                }
            }
        }
    }

    /// Frames recorded row by row only (no slots).
    struct ByRow(Frames);

    impl Recorder for ByRow {
        fn record<const D: usize>(&mut self, row: &Row<'_, D>) {
            self.0.record(row)
        }
    }

    #[test]
    fn a_run_that_goes_non_finite_stops_at_the_same_step_on_any_thread_count() {
        // sqrt(w), log(w) leave their domain at w <= 0, where the lowest robots are driven.
        let path = sqrt_log();
        let n = PARALLEL_MIN_ROBOTS + 500;
        let gap = 0.001;
        let w0: Vec<f64> = (0..n).map(|i| 1.0 + gap * i as f64).collect();
        let x0: Vec<f64> = w0.iter().flat_map(|w| [w.sqrt(), w.ln()]).collect();
        let mut s = spec(path, x0, w0, Integrator::Euler);
        s.speed = -1.0;
        (s.d_opt, s.r, s.r_top, s.big_r, s.d) = (0.9 * gap, 0.5 * gap, 0.1 * gap, 1.35 * gap, 0.5 * gap);
        let run = |threads: Option<usize>| {
            let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
            let mut frames = sim.frames(64);
            let err = sim.advance(1000, 3, &mut frames).unwrap_err();
            (err.to_string(), frames)
        };
        let (serial, rows) = run(Some(1));
        assert!(serial.contains("non-finite at step") && !serial.contains("at step 0,"), "{serial}");
        assert!(rows.t.len() > 2, "{serial}: {} rows", rows.t.len());
        assert!(rows.path_error.iter().any(|v| v.is_nan()), "no robot left the domain before the end");
        for threads in [Some(2), None, Some(3)] {
            let (e, f) = run(threads);
            assert_eq!(e, serial, "threads {threads:?}");
            assert_eq!(f.t, rows.t, "threads {threads:?}");
            // Bit for bit: the last rows hold the NaN path errors of robots past w = 0.
            let bits = |f: &Frames| {
                [&f.x, &f.w, &f.w_star, &f.repulsion, &f.path_error]
                    .map(|a| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
            };
            assert!(bits(&f) == bits(&rows), "threads {threads:?}: the rows differ");
        }
    }

    #[test]
    fn sorted_storage_steps_equal_recorded_steps_bit_for_bit() {
        // Recorded steps go through the velocity arrays, the others through the sorted
        // storage: closed and open paths, 2-D and 3-D, robots numbered in and out of order,
        // spread (the vector sums) and crowded (the walk), both repulsions, exact ties,
        // robots crossing the seam and overtaking each other; serial and on two threads.
        let paths = [
            circle(2.0),
            PathSpec::Lissajous { center: [0.0, 0.0], a: 2.0, b: 0.5 }.build().unwrap(),
            PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
            PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
        ];
        let mut overtakes = 0;
        for (case, path) in paths.into_iter().enumerate() {
            // On 2 or more threads, a team (`SortedPlatoon::steps_team`), of 3 threads where the
            // machine has 3 cores (on fewer, a fork-join per step).
            for (n, threads) in [
                (400usize, [Some(1), Some(1), Some(1)]),
                (PARALLEL_MIN_ROBOTS + 500, [Some(2), None, Some(3)]),
            ] {
                let (crowded, scrambled, kind) = (
                    case % 2 == 1,
                    (case + n) % 2 == 0,
                    if case < 2 { RepulsionKind::Bounded } else { RepulsionKind::Paper },
                );
                let span = path.period().unwrap_or(4.0);
                let gap = span / n as f64;
                let mut w0: Vec<f64> = (0..n)
                    .map(|i| -span / 2.0 + gap * (i as f64 + 0.45 * ((i * 7919) % 13) as f64 / 13.0))
                    .collect();
                (w0[20], w0[31], w0[32]) = (w0[21], -0.0, 0.0);
                if scrambled {
                    w0 = (0..n).map(|i| w0[(i * 2311) % n]).collect();
                }
                let dim = path.dim();
                let x0: Vec<f64> =
                    w0.iter().flat_map(|w| [2.1 * w.cos(), 1.9 * w.sin(), 0.3 * w][..dim].to_vec()).collect();
                let mut s = spec(path.clone(), x0, w0, Integrator::Euler);
                let radius = if crowded { 3.2 } else { 1.35 };
                (s.d_opt, s.r, s.r_top, s.big_r, s.d) =
                    (0.9 * gap, 0.5 * gap, 0.1 * gap, radius * gap, 0.5 * gap);
                s.repulsion = kind;
                let run = |every: u64, threads: Option<usize>| {
                    let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                    let mut frames = sim.frames(64);
                    sim.advance(60, every, &mut frames).unwrap();
                    sim.snapshot(&mut frames);
                    // A recorder without slots (rows through the state's arrays) records the same.
                    let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                    let mut by_row = ByRow(sim.frames(64));
                    sim.advance(60, every, &mut by_row).unwrap();
                    sim.snapshot(&mut by_row);
                    assert_eq!(by_row.0, frames, "rows by `record`, every {every}");
                    frames
                };
                // The general loop, from the public pieces (the field, then the Euler step).
                let reference = match s.build().unwrap() {
                    AnyPointSim::D2(g) => general_loop(&g, 61),
                    AnyPointSim::D3(g) => general_loop(&g, 61),
                };
                let rows = |f: &Frames, k: usize| f.w[k * n..(k + 1) * n].to_vec();
                for (every, threads) in [(1, threads[0]), (7, threads[2]), (60, threads[1]), (13, threads[0])]
                {
                    let got = run(every, threads);
                    let label = format!("case {case} n {n} every {every} threads {threads:?}");
                    // Each recorded row, then the final state.
                    let last = got.t.len() - 1;
                    for k in 0..last {
                        assert_eq!(rows(&got, k), rows(&reference, k * every as usize), "{label} row {k}");
                    }
                    assert_eq!(rows(&got, last), rows(&reference, 60), "{label} end");
                    assert_eq!(
                        got.x[last * n * dim..],
                        reference.x[60 * n * dim..61 * n * dim],
                        "{label} end"
                    );
                    if every == 1 {
                        // Every recorded array of every row.
                        assert_eq!(got, reference, "{label}");
                    }
                }
                // Robots that changed places: storage swaps were exercised.
                let order = |k: usize| {
                    let w = rows(&reference, k);
                    let mut ids: Vec<usize> = (0..n).collect();
                    ids.sort_by(|&a, &b| w[a].total_cmp(&w[b]));
                    let first = ids.iter().position(|&i| i == 0).unwrap();
                    ids.rotate_left(first);
                    ids
                };
                overtakes += (order(0) != order(60)) as usize;
            }
        }
        assert!(overtakes >= 4, "only {overtakes} runs reordered");
    }

    /// The bits of every recorded array of `f`.
    fn frame_bits(f: &Frames) -> [Vec<u64>; 6] {
        [&f.t, &f.x, &f.w, &f.w_star, &f.repulsion, &f.path_error]
            .map(|a| a.iter().map(|v| v.to_bits()).collect())
    }

    /// Rows `rows` of `f`.
    fn rows_of(f: &Frames, rows: impl Iterator<Item = usize>) -> Frames {
        let (n, d) = (f.robots, f.dim);
        let mut out = Frames { robots: n, dim: d, ..Frames::default() };
        for k in rows {
            out.t.push(f.t[k]);
            out.w_star.push(f.w_star[k]);
            out.x.extend_from_slice(&f.x[k * n * d..(k + 1) * n * d]);
            out.w.extend_from_slice(&f.w[k * n..(k + 1) * n]);
            out.repulsion.extend_from_slice(&f.repulsion[k * n..(k + 1) * n]);
            out.path_error.extend_from_slice(&f.path_error[k * n * d..(k + 1) * n * d]);
        }
        out
    }

    /// `steps` steps of the small-platoon loop, recorded every `every`: the scalar fused loop,
    /// or with `lanes` the vector lanes (by groups for every size, with `groups`).
    fn small_run<const D: usize>(
        sim: &mut PointSim<D>,
        steps: u64,
        every: u64,
        lanes: bool,
        groups: bool,
    ) -> (CoreResult<()>, Frames)
    where
        Builtin: Dispatch<D>,
    {
        struct Visit<'a, const D: usize> {
            sim: &'a mut PointSim<D>,
            steps: u64,
            every: u64,
            lanes: bool,
            groups: bool,
        }
        impl<const D: usize> PathVisitor<D> for Visit<'_, D>
        where
            Builtin: Dispatch<D>,
        {
            type Output = (CoreResult<()>, Frames);
            fn visit<P: Path<D> + ?Sized>(self, path: &P) -> Self::Output {
                let (sim, steps, every) = (self.sim, self.steps, self.every);
                let mut frames = Frames::with_capacity(sim.state.w.len(), D, 0);
                let result = if self.lanes {
                    #[cfg(target_arch = "x86_64")]
                    let result = sim.advance_lanes_as(path, steps, every, &mut frames, self.groups);
                    #[cfg(not(target_arch = "x86_64"))]
                    let result = sim.advance_small_scalar(path, steps, every, &mut frames);
                    result
                } else {
                    sim.advance_small_scalar(path, steps, every, &mut frames)
                };
                if result.is_ok() {
                    sim.snapshot(&mut frames);
                }
                (result, frames)
            }
        }
        let path = sim.field.path.clone();
        Builtin::dispatch(&*path, Visit { sim, steps, every, lanes, groups })
    }

    #[test]
    fn grouped_lanes_equal_the_general_loop_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        if !lanes::available() {
            return;
        }
        // Closed and open paths, 2-D and 3-D; crowded (every robot has several partners within
        // R, some within r), with exact ties within a group and across groups, robots crossing
        // the seam; recorded every step, sparsely and only at the ends.
        let paths = [
            circle(1.8),
            PathSpec::Lissajous { center: [0.2, -0.1], a: 2.0, b: 0.5 }.build().unwrap(),
            PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
            PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
        ];
        let steps = 90u64;
        for path in paths {
            let dim = path.dim();
            for n in 1usize..=BRUTE_FORCE_MAX {
                for kind in [RepulsionKind::Bounded, RepulsionKind::Paper] {
                    let mut w0: Vec<f64> =
                        (0..n).map(|i| 0.3 + 0.2 * i as f64 - 0.05 * (i % 2) as f64).collect();
                    if n > 3 {
                        w0[3] = w0[2];
                    }
                    if n > 9 {
                        w0[9] = w0[6];
                    }
                    let x0: Vec<f64> = (0..n * dim)
                        .map(|k| 1.5 * ((k * 37 % 11) as f64 / 11.0 - 0.5) + 0.3 * k as f64)
                        .collect();
                    let mut s = spec(path.clone(), x0, w0, Integrator::Euler);
                    s.repulsion = kind;
                    let general = match s.build().unwrap() {
                        AnyPointSim::D2(g) => general_loop(&g, steps + 1),
                        AnyPointSim::D3(g) => general_loop(&g, steps + 1),
                    };
                    assert!(general.repulsion.iter().any(|&r| r != 0.0) || n == 1);
                    for every in [1u64, 7, 1000] {
                        let want = rows_of(
                            &general,
                            (0..steps as usize).step_by(every as usize).chain([steps as usize]),
                        );
                        // Through `advance` (the lanes where there are), the groups for every
                        // size, and the scalar loop.
                        let mut sim = s.build().unwrap();
                        let mut got = sim.frames(steps as usize + 1);
                        sim.advance(steps, every, &mut got).unwrap();
                        sim.snapshot(&mut got);
                        let run = |lanes: bool, groups: bool| match s.build().unwrap() {
                            AnyPointSim::D2(mut g) => small_run(&mut g, steps, every, lanes, groups),
                            AnyPointSim::D3(mut g) => small_run(&mut g, steps, every, lanes, groups),
                        };
                        let (grouped, scalar) = (run(true, true), run(false, false));
                        let label = format!("path dim {dim}, {n} robots, {kind:?}, every {every}");
                        assert!(grouped.0.is_ok() && scalar.0.is_ok(), "{label}");
                        assert!(frame_bits(&got) == frame_bits(&want), "advance: {label}");
                        assert!(frame_bits(&grouped.1) == frame_bits(&want), "groups: {label}");
                        assert!(frame_bits(&scalar.1) == frame_bits(&want), "scalar: {label}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_small_run_that_goes_non_finite_stops_alike_in_lanes_and_scalar() {
        // The lowest robots are driven below w = 0, where sqrt(w) and log(w) leave their domain.
        for n in [1usize, 3, 5, 6, 8, 13, 24, 32] {
            for every in [1u64, 3] {
                let w0: Vec<f64> = (0..n).map(|i| 0.25 + 0.04 * i as f64).collect();
                let x0: Vec<f64> = w0.iter().flat_map(|w| [w.sqrt(), w.ln()]).collect();
                let mut s = spec(sqrt_log(), x0, w0, Integrator::Euler);
                s.speed = -1.0;
                let run = |lanes: bool, groups: bool| match s.build().unwrap() {
                    AnyPointSim::D2(mut g) => {
                        let (r, f) = small_run(&mut g, 200, every, lanes, groups);
                        let s = &g.state;
                        let bits: Vec<u64> =
                            s.w.iter()
                                .chain(s.x.iter().flat_map(|x| x.iter()))
                                .map(|v| v.to_bits())
                                .collect();
                        (r.map_err(|e| e.to_string()), f, (bits, g.steps_done()))
                    }
                    AnyPointSim::D3(_) => unreachable!(),
                };
                let scalar = run(false, false);
                let err = scalar.0.clone().unwrap_err();
                assert!(err.contains("non-finite at step") && !err.contains("at step 0,"), "{err}");
                if every == 1 {
                    assert!(scalar.1.path_error.iter().any(|v| v.is_nan()), "{n} robots: no NaN recorded");
                }
                // The lanes only where they run (not with PLATOON_SIMD=0, CI's scalar pass).
                let lanes = if lanes::available() { vec![(true, false), (true, true)] } else { vec![] };
                for (lanes, groups) in lanes {
                    let got = run(lanes, groups);
                    let label = format!("{n} robots, every {every}, groups {groups}");
                    assert_eq!(got.0, scalar.0, "{label}");
                    assert!(frame_bits(&got.1) == frame_bits(&scalar.1), "{label}: rows differ");
                    assert_eq!(got.2, scalar.2, "{label}: end states differ");
                }
            }
        }
    }

    /// Timing aid for profiling (`cargo test --release small_rollout_timing -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn small_rollout_timing() {
        let sizes: Vec<usize> = std::env::var("PLATOON_SIZES")
            .map(|s| s.split(",").map(|v| v.parse().unwrap()).collect())
            .unwrap_or(vec![1, 2, 3, 6, 12]);
        for n in sizes {
            let w0: Vec<f64> = (0..n).map(|i| 0.5 + 0.5 * i as f64).collect();
            let x0: Vec<f64> = w0.iter().flat_map(|w| [-4.0 + w, 4.0 - w]).collect();
            let s = spec(circle(1.8), x0, w0, Integrator::Euler);
            let mut per = f64::INFINITY;
            let every = std::env::var("PLATOON_EVERY").map(|v| v.parse().unwrap()).unwrap_or(1);
            // One set of frames, emptied between runs: warm pages, as in a process that runs
            // many (Python's allocator reuses the freed arrays' memory).
            let mut frames = s.build().unwrap().frames(1001);
            for _ in 0..20 {
                let start = std::time::Instant::now();
                let reps = 500;
                for _ in 0..reps {
                    let mut sim = s.build().unwrap();
                    for v in [&mut frames.t, &mut frames.x, &mut frames.w, &mut frames.w_star] {
                        v.clear();
                    }
                    frames.repulsion.clear();
                    frames.path_error.clear();
                    sim.advance(1000, every, &mut frames).unwrap();
                }
                per = per.min(start.elapsed().as_secs_f64() / reps as f64);
            }
            println!("{n} robots x 1000 steps: {:.1} us", per * 1e6);
        }
    }
}
