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
}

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
        let target = SharedTarget { w_star: period.map_or(w_star, |p| wrap(w_star, p)), speed: gains.speed, period };
        Ok(PointSim {
            field: Field { path, gains, repulsion },
            state: State { x, w, target },
            integrator: spec.integrator,
            dt: spec.dt,
            step: 0,
            vel: Velocities::new(n),
            vel_valid: false,
            rk4: if spec.integrator == Integrator::Rk4 { Rk4Scratch::new(n) } else { Rk4Scratch::default() },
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

    fn ensure_velocities(&mut self) {
        if !self.vel_valid {
            let s = &self.state;
            self.field.velocities(&s.x, &s.w, s.target.w_star, &mut self.vel);
            self.vel_valid = true;
        }
    }

    fn record(&self, frames: &mut Frames) {
        frames.t.push(self.step as Real * self.dt);
        frames.w_star.push(self.state.target.w_star);
        frames.w.extend_from_slice(&self.state.w);
        frames.repulsion.extend_from_slice(&self.vel.repulsion);
        for (x, phi) in self.state.x.iter().zip(&self.vel.phi) {
            frames.x.extend_from_slice(x.as_slice());
            frames.path_error.extend_from_slice(phi.as_slice());
        }
    }

    /// Advances `steps` steps, recording into `frames` every state whose step index is a
    /// multiple of `record_every`, before stepping from it (so the state after the last step is
    /// left for the next call or [`PointSim::snapshot`]).
    pub fn advance(&mut self, steps: u64, record_every: u64, frames: &mut Frames) -> CoreResult<()> {
        let every = record_every.max(1);
        for _ in 0..steps {
            self.ensure_velocities();
            if self.step % every == 0 {
                self.record(frames);
            }
            let ok = match self.integrator {
                Integrator::Euler => euler_step(&mut self.state, &self.vel, self.dt),
                Integrator::Rk4 => rk4_step(&self.field, &mut self.state, &self.vel, self.dt, &mut self.rk4),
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
    pub fn snapshot(&mut self, frames: &mut Frames) {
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

    /// Empty frames sized for `rows` rows.
    pub fn frames(&self, rows: usize) -> Frames {
        Frames::with_capacity(self.robots(), self.dim(), rows)
    }

    /// See [`PointSim::advance`].
    pub fn advance(&mut self, steps: u64, record_every: u64, frames: &mut Frames) -> CoreResult<()> {
        match self {
            AnyPointSim::D2(s) => s.advance(steps, record_every, frames),
            AnyPointSim::D3(s) => s.advance(steps, record_every, frames),
        }
    }

    /// See [`PointSim::snapshot`].
    pub fn snapshot(&mut self, frames: &mut Frames) {
        match self {
            AnyPointSim::D2(s) => s.snapshot(frames),
            AnyPointSim::D3(s) => s.snapshot(frames),
        }
    }
}
