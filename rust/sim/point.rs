//! Point robots (single integrators, the paper's model and the reference's numeric mode).

use super::clock::{drive, Clock};
use super::lanes;
use super::record::{Frames, Recorder, Row, Slots};
use super::sorted::{Scatter, Sink, SortedPlatoon};
use crate::design::{Coordination, EqualSpacing};
use crate::error::{check_size, finite, non_negative, positive, CoreError, CoreResult};
use crate::field::{Field, Gains, Velocities};
use crate::integrate::{euler_step, rk4_step, Integrator, Rk4Scratch, State};
use crate::law;
use crate::math::{Real, Vector};
use crate::neighbors::{pair_sums, BRUTE_FORCE_MAX};
use crate::path::{AnyPath, Builtin, Dispatch, Path, PathVisitor};
use crate::pool::Pool;
use crate::repulsion::{Repulsion, RepulsionKind};
use crate::target::SharedTarget;
use std::sync::Arc;

mod adaptive;
mod any;
pub use adaptive::Stepping;
pub use any::AnyPointSim;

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
    /// The coordination design: the thesis' uniform C, or exact equal spacing
    /// (`crate::design`; then `c` must be `None`).
    pub coordination: Coordination,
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
    /// Whether `state`'s x and w are released while the sorted storage holds the state (a
    /// held call, [`PointSim::advance_held`]): rebuilt by [`PointSim::settle`].
    released: bool,
    /// Whether this `advance` call leaves the state in the sorted storage.
    hold: bool,
    /// Whether the sorted storage's order is newer than the velocity arrays' neighbourhood.
    hood_stale: bool,
    /// Whether a row at step 0 that the sorted storage records leaves its x and w unwritten
    /// ([`PointSim::defer_start`]), and whether one did.
    defer_start: bool,
    start_deferred: bool,
    parallel: bool,
    /// Whether this `advance` call may step on a team of its pool's threads.
    team: bool,
    /// Where parallel steps run (the shared pool unless a thread count was asked for).
    pool: Pool,
    /// A path error past which the run has diverged: 10^6 times the start's scale (its
    /// largest path error or position, at least 1 m).
    diverge_limit: Real,
    /// The adaptive integrator's state (dp54 runs).
    dp54: Option<Box<adaptive::Adaptive<D>>>,
}

impl<const D: usize> PointSim<D>
where
    Builtin: Dispatch<D>,
{
    fn new(path: Arc<dyn Path<D>>, spec: &PointSimSpec) -> CoreResult<Self> {
        let n = spec.w0.len();
        // State, velocity arrays, neighbourhood and sorted storage: about (6 D + 8) f64 per
        // robot, and RK4's stages: beside the sorted storage (x, two w, two accumulated
        // velocities, a stage sorted apart) where it steps there, else the general loop's
        // three velocity arrays and stage state; checked before any of it is allocated.
        let sortable = n > BRUTE_FORCE_MAX && path.period().is_none_or(|p| 2.0 * spec.big_r < p);
        let rk4 = match (spec.integrator, sortable) {
            (Integrator::Euler, _) => 0,
            (Integrator::Rk4, true) => 3 * D + 8,
            (Integrator::Rk4, false) => 3 * (2 * D + 2) + D + 1,
            // Six stages' and a dense row's velocities, stage and trial states, the order.
            (Integrator::Dp54(_), _) => 7 * (2 * D + 2) + 2 * D + 6,
        };
        let per_robot = (6 * D + 8 + rk4) * 8;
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
        let period = path.period();
        let design = match spec.coordination {
            Coordination::Uniform => None,
            Coordination::Equal { c_anchor } => {
                if spec.c.is_some() {
                    return Err(CoreError::invalid(
                        "control.C",
                        "is 'equal' (the equal-spacing design); its gain is control.C_anchor",
                    ));
                }
                Some(EqualSpacing::new(&repulsion, spec.d_opt, d, c_anchor, n, period)?)
            }
        };
        let c = match (spec.c, design) {
            (_, Some(e)) => e.c_anchor,
            (Some(c), None) => non_negative("control.C", c)?,
            (None, None) => repulsion.auto_coordination_gain(spec.d_opt, d, n)?,
        };
        let gains = Gains {
            k,
            speed: finite("control.speed", spec.speed)?,
            kw: non_negative("control.kw", spec.kw)?,
            d,
            c,
        };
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
            .map(|&wi| finite("robots.w", wi).map(|wi| law::wrap_opt(wi, period)))
            .collect::<CoreResult<Vec<_>>>()?;
        adaptive::check_start(&repulsion, &w, period)?;
        let w_star = finite("target.w0", spec.w_star0)?;
        let target = SharedTarget { w_star: law::wrap_opt(w_star, period), speed: gains.speed, period };
        let mut sim = PointSim {
            field: Field { path, gains, repulsion, design },
            state: State { x, w, target },
            integrator: spec.integrator,
            dt: spec.dt,
            step: 0,
            // Allocated on first use (`sized`): sorted Euler steps, and rows recorded into a
            // recorder's slots, never need them.
            vel: Velocities::default(),
            vel_valid: false,
            // Allocated on first use (RK4 through the general loop).
            rk4: Rk4Scratch::default(),
            sorted: SortedPlatoon::default(),
            sorted_in: false,
            released: false,
            hold: false,
            hood_stale: false,
            defer_start: false,
            start_deferred: false,
            parallel: n >= PARALLEL_MIN_ROBOTS && spec.threads != Some(1),
            team: false,
            pool: Pool::new(spec.threads)?,
            diverge_limit: 0.0,
            dp54: None,
        };
        if let Integrator::Dp54(tol) = spec.integrator {
            let s = &sim.state;
            let ad =
                adaptive::Adaptive::new(tol, &sim.field.repulsion, &s.w, period, s.target.w_star, spec.dt);
            sim.dp54 = Some(Box::new(ad));
        }
        let scale = sim.state.x.iter().map(|x| x.norm()).fold(sim.largest_path_error().1.max(1.0), Real::max);
        sim.diverge_limit = 1e6 * scale;
        Ok(sim)
    }

    /// The field (path, gains with the resolved C, repulsion).
    pub fn field(&self) -> &Field<D> {
        &self.field
    }

    /// The current state (after a held call, [`PointSim::settle`] first).
    pub fn state(&self) -> &State<D> {
        debug_assert!(!self.released, "the state is held in the sorted storage: settle first");
        &self.state
    }

    /// Robots in the platoon.
    pub fn robots(&self) -> usize {
        if self.released {
            self.sorted.len()
        } else {
            self.state.w.len()
        }
    }

    /// Takes the state back from the sorted storage after a held call
    /// ([`PointSim::advance_held`]); nothing to do otherwise.
    pub fn settle(&mut self) {
        self.unsort();
    }

    /// Steps taken so far.
    pub fn steps_done(&self) -> u64 {
        self.step
    }

    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The step length T, s.
    pub fn dt(&self) -> Real {
        self.dt
    }

    /// Replaces the robots' positions (the measured poses fed back into the DGVF).
    pub fn set_positions(&mut self, x: &[Vector<D>]) {
        self.settle();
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
                *w = law::wrap_opt(next, period);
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
        self.settle();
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

    /// [`PointSim::advance`], leaving the state in the sorted storage where the steps went
    /// through it (Euler's and RK4's of large platoons), with `state`'s x and w released
    /// while it is there: the next held call steps on from the storage as it is (no
    /// gathering, no repair scan; the same steps and bits), and [`PointSim::snapshot`]
    /// records its row straight from the storage. Whatever else reads or changes the state
    /// takes it back first ([`PointSim::settle`]; [`PointSim::state`] needs it called).
    pub fn advance_held<R: Recorder + Send>(
        &mut self,
        steps: u64,
        record_every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        self.hold = true;
        let result = self.advance(steps, record_every, frames);
        self.hold = false;
        result
    }

    /// Whether a row recorded at step 0 into a recorder's slots by the sorted storage (a
    /// large platoon's first row) leaves its x and w unwritten: the start, which the caller
    /// holds and writes afterwards ([`PointSim::start_row`]), so that a long run does not
    /// hold the first row's state beside the storage. Whether it happened:
    /// [`PointSim::start_deferred`].
    pub fn defer_start(&mut self, defer: bool) {
        self.defer_start = defer;
    }

    /// Whether a row at step 0 was recorded without its x and w ([`PointSim::defer_start`]).
    pub fn start_deferred(&self) -> bool {
        self.start_deferred
    }

    /// The start's row of x and w from the start given to [`PointSimSpec`] (`x0`, `w0`),
    /// into `x` and `w`: the values the simulation starts from (w wrapped into the period),
    /// bit for bit.
    pub fn start_row(&self, x0: &[Real], w0: &[Real], x: &mut [Real], w: &mut [Real]) {
        x.copy_from_slice(x0);
        let period = self.field.period();
        for (to, &from) in w.iter_mut().zip(w0) {
            *to = law::wrap_opt(from, period);
        }
    }

    /// The largest distance of a robot from the path, and that robot: `|x - f(w)|`.
    fn largest_path_error(&self) -> (usize, Real) {
        if self.released {
            return self.sorted.largest_path_error(&*self.field.path);
        }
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
        if let Integrator::Dp54(_) = self.integrator {
            return self.advance_dp54(path, steps, every, frames);
        }
        // The equal-spacing design steps through the general loop only (`crate::design`).
        let thesis = self.field.design.is_none();
        // Steps of a platoon the sorted walk serves go through the sorted storage (see
        // `SortedPlatoon`), recorded or not, Euler's and RK4's (unless a test sends RK4
        // through the general loop); the others through the velocity arrays, with the same
        // bits.
        let n = self.robots();
        let period = self.field.period();
        let sortable = thesis
            && (self.integrator == Integrator::Euler || !super::sorted::rk4_general())
            && n > BRUTE_FORCE_MAX
            && period.is_none_or(|p| 2.0 * self.field.repulsion.big_r < p);
        if !sortable {
            self.settle();
        }
        if thesis && self.integrator == Integrator::Euler && n <= BRUTE_FORCE_MAX && !self.parallel {
            return self.advance_small(path, steps, every, frames);
        }
        let result = self.steps_with(path, steps, every, frames, sortable);
        if !self.hold {
            self.unsort();
        }
        result
    }

    /// Takes the state into the sorted storage, unless it holds the state already; in a held
    /// call, then releases the state's x and w (the storage is the state until `unsort`).
    fn sort_in(&mut self) {
        if !self.sorted_in {
            let s = &self.state;
            self.sorted.load(&s.x, &s.w, s.target.period.is_some(), self.parallel);
            self.sorted_in = true;
        }
        if self.hold && !self.released {
            (self.state.x, self.state.w) = (Vec::new(), Vec::new());
            self.released = true;
        }
    }

    /// Writes the sorted storage back into the state, if it holds the state (into the
    /// state's arrays allocated again if they were released).
    fn unsort(&mut self) {
        if self.sorted_in {
            if self.released {
                let n = self.sorted.len();
                self.state.x.resize(n, Vector::<D>::zeros());
                self.state.w.resize(n, 0.0);
                self.released = false;
            }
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
        if self.integrator == Integrator::Rk4 {
            self.rk4.sized(self.state.w.len());
        }
        let mut clock = Clock::of(&self.state.target, self.step, every, self.dt);
        let (field, state, vel, vel_valid, rk4) =
            (&self.field, &mut self.state, &mut self.vel, &mut self.vel_valid, &mut self.rk4);
        let (integrator, dt, parallel) = (self.integrator, self.dt, self.parallel);
        let finite = drive(&mut clock, steps, |c| {
            // The integrators read the target (RK4's stages); the clock advances it.
            state.target = c.target();
            if !*vel_valid {
                field.velocities_with(path, &state.x, &state.w, c.w_star, vel, parallel);
                *vel_valid = true;
            }
            if c.records() {
                frames.record(&Row {
                    t: c.t(),
                    x: &state.x,
                    w: &state.w,
                    w_star: c.w_star,
                    repulsion: &vel.repulsion,
                    phi: &vel.phi,
                });
            }
            let finite = match integrator {
                Integrator::Euler => euler_step(state, vel, dt, parallel),
                Integrator::Rk4 => rk4_step(field, path, state, vel, dt, rk4, parallel),
                Integrator::Dp54(_) => unreachable!("dp54 steps in `advance_dp54`"),
            };
            *vel_valid = false;
            finite
        });
        self.state.target = clock.target();
        self.step = clock.step;
        if !finite {
            return Err(self.non_finite());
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
        let (n, dt) = (self.sorted.len(), self.dt);
        let mut clock = Clock::of(&self.state.target, self.step, every, dt);
        let (state, vel, vel_valid) = (&mut self.state, &mut self.vel, &mut self.vel_valid);
        let (mut left, mut then, mut failed) = (steps, Then::Nothing, false);
        let (defer, mut deferred) = (self.defer_start, false);
        // The sorted storage's passes call this between steps (`None` before the first): it
        // finishes the step that ended (its row, the clock), says whether to go on, and where
        // the next step's row goes. The clock is `drive`'s, ticked here since the team owns
        // the loop.
        let between = |finite: Option<bool>| {
            if let Some(finite) = finite {
                match std::mem::replace(&mut then, Then::Nothing) {
                    Then::Nothing => {}
                    // SAFETY: the step wrote every robot's values into the slots (`Sink`).
                    Then::Commit(t, w_star) => unsafe { frames.commit(t, w_star) },
                    Then::Record => frames.record(&Row {
                        t: clock.t(),
                        x: &state.x,
                        w: &state.w,
                        w_star: clock.w_star,
                        repulsion: &vel.repulsion,
                        phi: &vel.phi,
                    }),
                }
                clock.tick();
                *vel_valid = false;
                left -= 1;
                if !finite {
                    failed = true;
                    return None;
                }
            }
            if left == 0 {
                return None;
            }
            let (w_star, t) = (clock.w_star, clock.t());
            let out = if !clock.records() {
                None
            } else if let Some(slots) = frames.slots(n, D) {
                then = Then::Commit(t, w_star);
                let out = Scatter::new(Sink::Flat(slots), n);
                if defer && clock.step == 0 {
                    // The start's x and w, which the caller writes from the start it gave.
                    deferred = true;
                    Some(out.terms_only())
                } else {
                    Some(out)
                }
            } else {
                // The state stepped from and its terms, in robot order (`state` holds them
                // until `unsort`, in arrays allocated again if a held call released them),
                // for the recorder's `record`.
                then = Then::Record;
                sized(vel, n);
                state.x.resize(n, Vector::<D>::zeros());
                state.w.resize(n, 0.0);
                let (x, w, repulsion, phi) = (&mut state.x, &mut state.w, &mut vel.repulsion, &mut vel.phi);
                Some(Scatter::new(Sink::Arrays { x, w, repulsion, phi }, n))
            };
            Some((w_star, out))
        };
        // SAFETY: a row's arrays (the recorder's slots, or the state's and velocities'
        // arrays) hold every robot, and nothing touches them until `between` is next called.
        unsafe {
            match (self.integrator, self.team) {
                (Integrator::Euler, true) => self.sorted.steps_team(&self.field, path, dt, between),
                (Integrator::Euler, false) => {
                    self.sorted.steps_each(&self.field, path, dt, self.parallel, between)
                }
                (Integrator::Rk4, true) => self.sorted.steps_rk4_team(&self.field, path, dt, between),
                (Integrator::Rk4, false) => {
                    self.sorted.steps_rk4_each(&self.field, path, dt, self.parallel, between)
                }
                (Integrator::Dp54(_), _) => unreachable!("dp54 steps in `advance_dp54`"),
            }
        }
        self.state.target = clock.target();
        self.step = clock.step;
        self.start_deferred |= deferred;
        if failed {
            self.unsort();
            return Err(self.non_finite());
        }
        Ok(())
    }

    /// The first robot whose state is not finite (0 if none is).
    pub(crate) fn first_non_finite(&self) -> usize {
        self.state
            .x
            .iter()
            .zip(&self.state.w)
            .position(|(x, w)| !w.is_finite() || x.iter().any(|c| !c.is_finite()))
            .unwrap_or(0)
    }

    /// The error for a state that went non-finite, naming the first such robot.
    fn non_finite(&self) -> CoreError {
        CoreError::NonFinite {
            step: self.step,
            robot: self.first_non_finite(),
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
        let mut clock = Clock::of(&self.state.target, self.step, every, dt);
        let finite = drive(&mut clock, steps, |c| {
            let mut mu = [0.0; M];
            pair_sums(&w[..n], period, &rep, &mut mu[..n]);
            for i in 0..n {
                let (f, df) = path.eval(w[i]);
                (ux[i], uw[i], repulsion[i], phi[i]) =
                    self.field.terms(x[i], w[i], f, df, c.w_star, period, mu[i]);
            }
            if c.records() {
                let (x, w, repulsion, phi) = (x, w, repulsion, phi);
                frames.record(&Row {
                    t: c.t(),
                    x: &x[..n],
                    w: &w[..n],
                    w_star: c.w_star,
                    repulsion: &repulsion[..n],
                    phi: &phi[..n],
                });
            }
            let mut probe = 0.0;
            for i in 0..n {
                let (xi, wi, p) = law::euler_update(&x[i].into(), w[i], &ux[i].into(), uw[i], dt, period);
                (x[i], w[i], probe) = (xi.into(), wi, probe + p);
            }
            probe == 0.0
        });
        #[allow(clippy::manual_memcpy)]
        for i in 0..n {
            self.state.x[i] = x[i];
            self.state.w[i] = w[i];
        }
        self.state.target = clock.target();
        self.step = clock.step;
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
        self.settle();
        self.vel_valid = false;
        // Not for the equal-spacing design, which the lanes do not know (`crate::design`).
        let euler = self.integrator == Integrator::Euler && !self.parallel && self.field.design.is_none();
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
    /// After a held call ([`PointSim::advance_held`]), a recorder with slots gets the row
    /// straight from the sorted storage, by a step's pass without its update
    /// ([`SortedPlatoon::record`]): what only stepping needs is freed first, then the
    /// storage but for its order once the row is written, and the state is taken back from
    /// the row. A large run's last row then costs the row beside the storage, nothing more.
    /// After other sorted steps, the sorted storage is freed first (the next steps sort the
    /// robots again: the same order, the same bits), and a recorder with slots gets the row's
    /// terms written straight into them, without the velocity arrays.
    pub fn snapshot<R: Recorder>(&mut self, frames: &mut R) {
        if self.sorted_in {
            if let Some(slots) = frames.slots(self.sorted.len(), D) {
                self.snapshot_held(slots);
                // SAFETY: every value of the slots is written (`snapshot_held`).
                unsafe { frames.commit(self.step as Real * self.dt, self.state.target.w_star) };
                return;
            }
            self.settle();
        }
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

impl<const D: usize> PointSim<D>
where
    Builtin: Dispatch<D>,
{
    /// [`PointSim::snapshot`] for the last time: the state, where it is held in the sorted
    /// storage, is handed over to the row ([`SortedPlatoon::record_last`]), so that the row
    /// never stands beside a copy of the state. The same row as [`PointSim::snapshot`]'s;
    /// the simulation holds no state after (0 robots): the caller drops it.
    pub fn snapshot_last<R: Recorder>(&mut self, frames: &mut R) {
        if self.sorted_in {
            if let Some(slots) = frames.slots(self.sorted.len(), D) {
                self.record_sorted(slots, true);
                // SAFETY: the pass wrote every value of the row into the slots.
                unsafe { frames.commit(self.step as Real * self.dt, self.state.target.w_star) };
                self.sorted = SortedPlatoon::default();
                (self.sorted_in, self.released, self.hood_stale) = (false, false, false);
                return;
            }
        }
        self.snapshot(frames);
    }

    /// [`PointSim::snapshot`]'s row from the sorted storage into `slots`, which have room
    /// for a row of every robot: the storage then freed but for its order, the state taken
    /// back from the row.
    fn snapshot_held(&mut self, slots: Slots) {
        let n = self.sorted.len();
        self.record_sorted(slots, false);
        self.sorted.release();
        // SAFETY: the pass wrote the row's n * D positions and n w into the slots.
        let (x, w) =
            unsafe { (std::slice::from_raw_parts(slots.x, n * D), std::slice::from_raw_parts(slots.w, n)) };
        self.state.x = x.chunks_exact(D).map(Vector::<D>::from_column_slice).collect();
        self.state.w = w.to_vec();
        (self.sorted_in, self.released, self.hood_stale) = (false, false, true);
    }

    /// The row of the state held in the sorted storage into `slots` (room for every robot),
    /// by [`SortedPlatoon::record`], or with `last` by [`SortedPlatoon::record_last`] (the
    /// storage handed over to the row); what only stepping needs, and the state's own x and
    /// w, freed first.
    fn record_sorted(&mut self, slots: Slots, last: bool) {
        struct Visit<'a, const D: usize> {
            sorted: &'a mut SortedPlatoon<D>,
            field: &'a Field<D>,
            w_star: Real,
            dt: Real,
            out: Scatter<D>,
            parallel: bool,
            last: bool,
        }
        impl<const D: usize> PathVisitor<D> for Visit<'_, D> {
            type Output = ();
            fn visit<P: Path<D> + ?Sized>(self, path: &P) {
                let Visit { sorted, field, w_star, dt, out, parallel, last } = self;
                // SAFETY: the slots have room for every robot's row, written by this pass
                // alone (the caller's word).
                unsafe {
                    if last {
                        sorted.record_last(field, path, w_star, dt, parallel, out)
                    } else {
                        sorted.record(field, path, w_star, dt, parallel, out)
                    }
                };
            }
        }
        self.sorted.release_transient();
        (self.state.x, self.state.w) = (Vec::new(), Vec::new());
        self.released = true;
        let out = Scatter::new(Sink::Flat(slots), self.sorted.len());
        let path = self.field.path.clone();
        let (w_star, dt) = (self.state.target.w_star, self.dt);
        let (sorted, field, pool) = (&mut self.sorted, &self.field, &self.pool);
        pool.run(self.parallel, |parallel| {
            Builtin::dispatch(&*path, Visit { sorted, field, w_star, dt, out, parallel, last })
        });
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

#[cfg(test)]
mod tests;
