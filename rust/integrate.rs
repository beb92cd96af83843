//! Time integrators: Euler, exactly the reference's step, and classic RK4.

use crate::error::{CoreError, CoreResult};

/// How a simulation advances one step of length dt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrator {
    /// Forward Euler: x += T u, w = wrap(w + wrap(T u_w)), then w* = wrap(w* + T s). Reproduces
    /// the reference's numeric mode.
    Euler,
    /// Classic fourth-order Runge-Kutta on (x, w) with w* advanced exactly.
    Rk4,
}

impl Integrator {
    /// Parses the scenario name ("euler" or "rk4").
    pub fn parse(name: &str) -> CoreResult<Self> {
        match name {
            "euler" => Ok(Integrator::Euler),
            "rk4" => Ok(Integrator::Rk4),
            other => Err(CoreError::invalid(
                "integrator",
                format!("unknown integrator '{other}'; allowed: 'euler', 'rk4'"),
            )),
        }
    }
}

use crate::field::{Field, Velocities};
use crate::math::{wrap, Real, Vector};
use crate::target::SharedTarget;

/// The DGVF state of a platoon: positions, virtual coordinates and the target.
#[derive(Debug, Clone, PartialEq)]
pub struct State<const D: usize> {
    /// Robot positions x_i.
    pub x: Vec<Vector<D>>,
    /// Virtual coordinates w_i (wrapped on closed paths).
    pub w: Vec<Real>,
    /// The virtual target.
    pub target: SharedTarget,
}

#[inline]
fn wrap_opt(a: Real, period: Option<Real>) -> Real {
    match period {
        Some(p) => wrap(a, p),
        None => a,
    }
}

/// Scratch buffers for the RK4 stages.
#[derive(Debug, Clone, Default)]
pub struct Rk4Scratch<const D: usize> {
    k: [Velocities<D>; 3],
    x: Vec<Vector<D>>,
    w: Vec<Real>,
}

impl<const D: usize> Rk4Scratch<D> {
    /// Buffers for `n` robots.
    pub fn new(n: usize) -> Self {
        Rk4Scratch {
            k: [Velocities::new(n), Velocities::new(n), Velocities::new(n)],
            x: vec![Vector::<D>::zeros(); n],
            w: vec![0.0; n],
        }
    }
}

/// One Euler step from `state`, whose velocities `v` were evaluated already. Returns whether
/// every new value is finite.
pub fn euler_step<const D: usize>(state: &mut State<D>, v: &Velocities<D>, dt: Real) -> bool {
    let period = state.target.period;
    let mut finite = true;
    for i in 0..state.w.len() {
        state.x[i] += v.ux[i] * dt;
        state.w[i] = wrap_opt(state.w[i] + wrap_opt(dt * v.uw[i], period), period);
        finite &= state.w[i].is_finite() && state.x[i].iter().all(|c| c.is_finite());
    }
    state.target.w_star = state.target.advanced(dt);
    finite
}

/// One RK4 step from `state`, whose velocities `k1` were evaluated already. Returns whether
/// every new value is finite.
pub fn rk4_step<const D: usize>(
    field: &Field<D>,
    state: &mut State<D>,
    k1: &Velocities<D>,
    dt: Real,
    s: &mut Rk4Scratch<D>,
) -> bool {
    let n = state.w.len();
    let period = state.target.period;
    let [k2, k3, k4] = &mut s.k;
    // Stage states are left unwrapped: f is periodic and every difference in w is wrapped.
    let mut stage = |h: Real, from: &Velocities<D>, into: &mut Velocities<D>| {
        for i in 0..n {
            s.x[i] = state.x[i] + from.ux[i] * h;
            s.w[i] = state.w[i] + from.uw[i] * h;
        }
        field.velocities(&s.x, &s.w, state.target.advanced(h), into);
    };
    stage(0.5 * dt, k1, k2);
    stage(0.5 * dt, k2, k3);
    stage(dt, k3, k4);
    let sixth = dt / 6.0;
    let mut finite = true;
    for i in 0..n {
        state.x[i] += (k1.ux[i] + (k2.ux[i] + k3.ux[i]) * 2.0 + k4.ux[i]) * sixth;
        let dw = (k1.uw[i] + 2.0 * (k2.uw[i] + k3.uw[i]) + k4.uw[i]) * sixth;
        state.w[i] = wrap_opt(state.w[i] + wrap_opt(dw, period), period);
        finite &= state.w[i].is_finite() && state.x[i].iter().all(|c| c.is_finite());
    }
    state.target.w_star = state.target.advanced(dt);
    finite
}
