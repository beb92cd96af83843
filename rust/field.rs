//! The DGVF law: the velocity of every robot and of its virtual coordinate.

use crate::math::{wrapped_diff, Real, Vector};
use crate::neighbors::repulsion_sums_sorted;
use crate::path::Path;
use crate::repulsion::Repulsion;
use std::sync::Arc;

/// Gains of the DGVF law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains<const D: usize> {
    /// Path-convergence gain k_j per dimension (> 0).
    pub k: Vector<D>,
    /// Rate s of the virtual target, rad/s.
    pub speed: Real,
    /// Scale Kw of coordination and repulsion (>= 0).
    pub kw: Real,
    /// Repulsion gain D (>= 0).
    pub d: Real,
    /// Coordination (attraction to w*) gain C (>= 0).
    pub c: Real,
}

/// Velocities at one state, and the terms worth recording.
#[derive(Debug, Clone, Default)]
pub struct Velocities<const D: usize> {
    /// dx_i/dt.
    pub ux: Vec<Vector<D>>,
    /// dw_i/dt.
    pub uw: Vec<Real>,
    /// The repulsion term Kw D mu_i.
    pub repulsion: Vec<Real>,
    /// Path error phi_i = x_i - f(w_i).
    pub phi: Vec<Vector<D>>,
    /// Robots sorted by w at the last evaluation, repaired at the next.
    pub order: Vec<usize>,
}

impl<const D: usize> Velocities<D> {
    /// Buffers for `n` robots.
    pub fn new(n: usize) -> Self {
        Velocities {
            ux: vec![Vector::<D>::zeros(); n],
            uw: vec![0.0; n],
            repulsion: vec![0.0; n],
            phi: vec![Vector::<D>::zeros(); n],
            order: Vec::new(),
        }
    }
}

/// The DGVF vector field of a platoon on one path.
#[derive(Debug, Clone)]
pub struct Field<const D: usize> {
    /// The desired path.
    pub path: Arc<dyn Path<D>>,
    /// The gains.
    pub gains: Gains<D>,
    /// The repulsion function and radii.
    pub repulsion: Repulsion,
}

impl<const D: usize> Field<D> {
    /// Period of the path's w (closed paths) or `None`.
    pub fn period(&self) -> Option<Real> {
        self.path.period()
    }

    /// Evaluates, for every robot i, from the states of all robots:
    /// u_j = s f_j'(w_i) - k_j phi_j and
    /// u_w = s + sum_j k_j phi_j f_j'(w_i) - C Kw wrap(w_i - w*) + Kw D mu_i.
    pub fn velocities(&self, x: &[Vector<D>], w: &[Real], w_star: Real, out: &mut Velocities<D>) {
        let g = &self.gains;
        let period = self.period();
        repulsion_sums_sorted(w, period, &self.repulsion, &mut out.order, &mut out.repulsion);
        let rep_scale = g.kw * g.d;
        let att_scale = g.c * g.kw;
        for i in 0..w.len() {
            let (f, df) = self.path.eval(w[i]);
            let phi = x[i] - f;
            let kphi = g.k.component_mul(&phi);
            out.ux[i] = df * g.speed - kphi;
            let rep = rep_scale * out.repulsion[i];
            out.repulsion[i] = rep;
            out.uw[i] = g.speed + kphi.dot(&df) - att_scale * wrapped_diff(w[i], w_star, period) + rep;
            out.phi[i] = phi;
        }
    }
}
