//! Point robots (single integrators, the paper's model and the reference's numeric mode).

use crate::error::{finite, non_negative, positive, CoreError, CoreResult};
use crate::field::{Field, Gains, Velocities};
use crate::integrate::{euler_step, rk4_step, Integrator, Rk4Scratch, State};
use crate::math::{wrap, Real, Vector};
use crate::path::{AnyPath, Path};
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
    /// Empty frames for `robots` robots in `dim` dimensions, with room for `rows`.
    pub fn with_capacity(robots: usize, dim: usize, rows: usize) -> Self {
        Frames {
            robots,
            dim,
            t: Vec::with_capacity(rows),
            x: Vec::with_capacity(rows * robots * dim),
            w: Vec::with_capacity(rows * robots),
            w_star: Vec::with_capacity(rows),
            repulsion: Vec::with_capacity(rows * robots),
            path_error: Vec::with_capacity(rows * robots * dim),
        }
    }

    /// Number of rows recorded.
    pub fn rows(&self) -> usize {
        self.t.len()
    }
}

/// Receives the recorded states of a run (full frames, or running summaries).
pub trait Recorder {
    /// One recorded state at time `t`, with the velocities evaluated there.
    fn record<const D: usize>(&mut self, t: Real, state: &State<D>, vel: &Velocities<D>);
}

impl Recorder for Frames {
    fn record<const D: usize>(&mut self, t: Real, state: &State<D>, vel: &Velocities<D>) {
        self.t.push(t);
        self.w_star.push(state.target.w_star);
        self.w.extend_from_slice(&state.w);
        self.repulsion.extend_from_slice(&vel.repulsion);
        for (x, phi) in state.x.iter().zip(&vel.phi) {
            self.x.extend_from_slice(x.as_slice());
            self.path_error.extend_from_slice(phi.as_slice());
        }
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
    parallel: bool,
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl<const D: usize> PointSim<D> {
    fn new(path: Arc<dyn Path<D>>, spec: &PointSimSpec) -> CoreResult<Self> {
        let n = spec.w0.len();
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
        Ok(PointSim {
            field: Field { path, gains, repulsion },
            state: State { x, w, target },
            integrator: spec.integrator,
            dt: spec.dt,
            step: 0,
            vel: Velocities::new(n),
            vel_valid: false,
            rk4: if spec.integrator == Integrator::Rk4 { Rk4Scratch::new(n) } else { Rk4Scratch::default() },
            parallel: n >= PARALLEL_MIN_ROBOTS && spec.threads != Some(1),
            pool: match spec.threads {
                Some(0) => {
                    return Err(CoreError::invalid("threads", "must be >= 1 (or unset for all cores)"))
                }
                Some(t) if t > 1 && n >= PARALLEL_MIN_ROBOTS => {
                    Some(Arc::new(rayon::ThreadPoolBuilder::new().num_threads(t).build().map_err(|e| {
                        CoreError::invalid("threads", format!("cannot start {t} threads: {e}"))
                    })?))
                }
                _ => None,
            },
        })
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
        if !self.vel_valid {
            let s = &self.state;
            self.field.velocities(&s.x, &s.w, s.target.w_star, &mut self.vel, self.parallel);
            self.vel_valid = true;
        }
    }

    fn record<R: Recorder>(&self, rec: &mut R) {
        rec.record(self.step as Real * self.dt, &self.state, &self.vel);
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
        match self.pool.clone() {
            Some(pool) => pool.install(|| self.advance_here(steps, record_every, frames)),
            None => self.advance_here(steps, record_every, frames),
        }
    }

    fn advance_here<R: Recorder>(&mut self, steps: u64, record_every: u64, frames: &mut R) -> CoreResult<()> {
        let every = record_every.max(1);
        for _ in 0..steps {
            self.ensure_velocities();
            if self.step % every == 0 {
                self.record(frames);
            }
            let ok = match self.integrator {
                Integrator::Euler => euler_step(&mut self.state, &self.vel, self.dt, self.parallel),
                Integrator::Rk4 => {
                    rk4_step(&self.field, &mut self.state, &self.vel, self.dt, &mut self.rk4, self.parallel)
                }
            };
            self.vel_valid = false;
            self.step += 1;
            if !ok {
                let robot = self
                    .state
                    .x
                    .iter()
                    .zip(&self.state.w)
                    .position(|(x, w)| !w.is_finite() || x.iter().any(|c| !c.is_finite()))
                    .unwrap_or(0);
                return Err(CoreError::NonFinite {
                    step: self.step,
                    robot,
                    hint: "a path expression left its domain, or the step is unstable (reduce dt or the gains k)"
                        .into(),
                });
            }
        }
        Ok(())
    }

    /// Records the current state as one row.
    pub fn snapshot<R: Recorder>(&mut self, frames: &mut R) {
        self.ensure_velocities();
        self.record(frames);
    }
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

    #[test]
    fn leaving_an_expression_domain_stops_the_run() {
        let path = PathSpec::Expression {
            coords: vec!["sqrt(w)".into(), "log(w)".into()],
            derivatives: vec![None, None],
            period: None,
            constants: vec![],
        }
        .build()
        .unwrap();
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
        let x0: Vec<f64> = w0.iter().flat_map(|w| [2.1 * w.cos(), 1.9 * w.sin()]).collect();
        for integrator in [Integrator::Euler, Integrator::Rk4] {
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

    /// Timing aid for profiling (`cargo test --release small_rollout_timing -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn small_rollout_timing() {
        let s =
            spec(circle(1.8), vec![-4.0, -4.0, -3.5, 4.0, 2.0, 3.75], vec![0.5, 1.0, 1.5], Integrator::Euler);
        let start = std::time::Instant::now();
        let reps = 20_000;
        for _ in 0..reps {
            let mut sim = s.build().unwrap();
            let mut frames = sim.frames(2);
            sim.advance(1000, 1000, &mut frames).unwrap();
        }
        let per = start.elapsed().as_secs_f64() / reps as f64;
        println!("3 robots x 1000 steps: {:.1} us", per * 1e6);
    }
}
