//! The DGVF law: the velocity of every robot and of its virtual coordinate.

use crate::math::{wrapped_diff, Real, Vector};
use crate::neighbors::Neighborhood;
use crate::path::{Builtin, Dispatch, Path, PathVisitor};
use crate::repulsion::Repulsion;
use rayon::prelude::*;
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
    pub hood: Neighborhood,
}

impl<const D: usize> Velocities<D> {
    /// Buffers for `n` robots.
    pub fn new(n: usize) -> Self {
        Velocities {
            ux: vec![Vector::<D>::zeros(); n],
            uw: vec![0.0; n],
            repulsion: vec![0.0; n],
            phi: vec![Vector::<D>::zeros(); n],
            hood: Neighborhood::default(),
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
}

impl<const D: usize> Field<D>
where
    Builtin: Dispatch<D>,
{
    /// Evaluates, for every robot i, from the states of all robots:
    /// u_j = s f_j'(w_i) - k_j phi_j and
    /// u_w = s + sum_j k_j phi_j f_j'(w_i) - C Kw wrap(w_i - w*) + Kw D mu_i.
    ///
    /// With `parallel`, robots are split across the current rayon pool; every robot's numbers
    /// are computed the same way either way, so results are bit-identical.
    pub fn velocities(
        &self,
        x: &[Vector<D>],
        w: &[Real],
        w_star: Real,
        out: &mut Velocities<D>,
        parallel: bool,
    ) {
        struct Visit<'a, const D: usize> {
            field: &'a Field<D>,
            x: &'a [Vector<D>],
            w: &'a [Real],
            w_star: Real,
            out: &'a mut Velocities<D>,
            parallel: bool,
        }
        impl<const D: usize> PathVisitor<D> for Visit<'_, D> {
            type Output = ();
            fn visit<P: Path<D> + ?Sized>(self, path: &P) {
                self.field.velocities_with(path, self.x, self.w, self.w_star, self.out, self.parallel)
            }
        }
        Builtin::dispatch(&*self.path, Visit { field: self, x, w, w_star, out, parallel })
    }
}

impl<const D: usize> Field<D> {
    /// [`Field::velocities`] with the path given as its concrete type (`path` is `self.path`).
    #[inline]
    pub fn velocities_with<P: Path<D> + ?Sized>(
        &self,
        path: &P,
        x: &[Vector<D>],
        w: &[Real],
        w_star: Real,
        out: &mut Velocities<D>,
        parallel: bool,
    ) {
        let g = &self.gains;
        let period = self.period();
        let Velocities { ux, uw, repulsion, phi, hood } = out;
        hood.prepare(w, period, &self.repulsion);
        let hood = &*hood;
        let rep_scale = g.kw * g.d;
        let att_scale = g.c * g.kw;
        let robot = |i: usize, ux: &mut Vector<D>, uw: &mut Real, rep: &mut Real, phi: &mut Vector<D>| {
            let (f, df) = path.eval(w[i]);
            let e = x[i] - f;
            let kphi = g.k.component_mul(&e);
            *ux = df * g.speed - kphi;
            *rep = rep_scale * hood.sum(i, w, period, &self.repulsion);
            // The path term last: it waits on the path's evaluation, the others do not.
            *uw = (g.speed - att_scale * wrapped_diff(w[i], w_star, period) + *rep) + kphi.dot(&df);
            *phi = e;
        };
        if parallel {
            ux.par_iter_mut()
                .zip(uw.par_iter_mut())
                .zip(repulsion.par_iter_mut())
                .zip(phi.par_iter_mut())
                .enumerate()
                .with_min_len(PAR_CHUNK)
                .for_each(|(i, (((a, b), c), d))| robot(i, a, b, c, d));
        } else {
            for (i, (((a, b), c), d)) in
                ux.iter_mut().zip(uw.iter_mut()).zip(repulsion.iter_mut()).zip(phi.iter_mut()).enumerate()
            {
                robot(i, a, b, c, d);
            }
        }
    }
}

/// Robots per parallel task: large enough that scheduling costs vanish next to the work.
pub const PAR_CHUNK: usize = 1024;
