//! Desired paths f(w) with their tangents f'(w): built-in curves and user expressions.

pub mod curves;
pub mod dual;
pub mod expr;
pub mod expression;
pub mod spec;

use crate::math::{Real, Vector, LANES};
use std::any::Any;
use std::sync::Arc;

pub use curves::{Circle, Ellipse, FigureEight, Helix, Line, LissajousCurve, LissajousKnot};
pub use expression::ExpressionPath;
pub use spec::PathSpec;

/// A desired path in D dimensions, parametrised by the virtual coordinate w.
///
/// `Any` so that hot loops can find the concrete built-in curve behind a `dyn Path` once per
/// call and run a copy of themselves compiled for it (see [`Dispatch`]).
pub trait Path<const D: usize>: Send + Sync + std::fmt::Debug + Any {
    /// Position f(w) and tangent f'(w) = df/dw, computed together (they share sines and cosines).
    fn eval(&self, w: Real) -> (Vector<D>, Vector<D>);

    /// The period in w of a closed path, `None` for an open one.
    fn period(&self) -> Option<Real>;

    /// [`Path::eval`] at [`LANES`] values of w, each result bit-identical to `eval`'s; curves
    /// override it with code that vectorises (one call per block for a `dyn Path`).
    #[inline]
    fn eval_lanes(&self, w: &[Real; LANES]) -> ([Vector<D>; LANES], [Vector<D>; LANES]) {
        self.eval_lanes_inline(w)
    }

    /// The body of [`Path::eval_lanes`], always inlined, for loops that are themselves
    /// compiled for a wider instruction set (the small-platoon loop).
    #[inline(always)]
    fn eval_lanes_inline(&self, w: &[Real; LANES]) -> ([Vector<D>; LANES], [Vector<D>; LANES]) {
        let (mut f, mut df) = ([Vector::<D>::zeros(); LANES], [Vector::<D>::zeros(); LANES]);
        for i in 0..LANES {
            (f[i], df[i]) = self.eval(w[i]);
        }
        (f, df)
    }

    /// Position f(w).
    fn position(&self, w: Real) -> Vector<D> {
        self.eval(w).0
    }

    /// Tangent f'(w).
    fn tangent(&self, w: Real) -> Vector<D> {
        self.eval(w).1
    }
}

/// `path.eval_lanes_inline(w)` compiled for AVX2 where the CPU has it (detected at run time),
/// so that the curves' lane loops vectorise 4 wide; the same bits either way (see
/// [`crate::vectorized_fn!`], which does this for non-generic functions).
#[inline]
pub fn eval_lanes_wide<const D: usize, P: Path<D>>(
    path: &P,
    w: &[Real; LANES],
) -> ([Vector<D>; LANES], [Vector<D>; LANES]) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2<const D: usize, P: Path<D>>(
            path: &P,
            w: &[Real; LANES],
        ) -> ([Vector<D>; LANES], [Vector<D>; LANES]) {
            path.eval_lanes_inline(w)
        }
        if crate::cpu::available() {
            // SAFETY: `avx2` is safe code whose only precondition is its `#[target_feature]`:
            // that the CPU has AVX2, which `cpu::available` has just checked.
            return unsafe { avx2(path, w) };
        }
    }
    path.eval_lanes_inline(w)
}

/// Code generic over the path type, run by [`Dispatch::dispatch`] on the concrete curve.
pub trait PathVisitor<const D: usize> {
    /// What the visit returns.
    type Output;
    /// Runs with the path's concrete type `P` known (a built-in curve), or `dyn Path<D>`.
    fn visit<P: Path<D> + ?Sized>(self, path: &P) -> Self::Output;
}

/// Static dispatch over the built-in curves of each dimension: a loop that evaluates the path
/// once per robot and step is compiled once per curve, with the evaluation inlined, instead of
/// making a virtual call per robot (which also stalls the loop on the call's result).
pub trait Dispatch<const D: usize> {
    /// Calls `visitor` with the concrete type behind `path` when it is a built-in curve, with
    /// `dyn Path<D>` otherwise (expression paths, user types).
    fn dispatch<V: PathVisitor<D>>(path: &dyn Path<D>, visitor: V) -> V::Output;
}

/// The implementor of [`Dispatch`] for D = 2 and 3.
pub struct Builtin;

impl Dispatch<2> for Builtin {
    #[inline]
    fn dispatch<V: PathVisitor<2>>(path: &dyn Path<2>, visitor: V) -> V::Output {
        let any = path as &dyn Any;
        if let Some(p) = any.downcast_ref::<Circle>() {
            visitor.visit(p)
        } else if let Some(p) = any.downcast_ref::<FigureEight>() {
            visitor.visit(p)
        } else if let Some(p) = any.downcast_ref::<Ellipse>() {
            visitor.visit(p)
        } else if let Some(p) = any.downcast_ref::<LissajousCurve>() {
            visitor.visit(p)
        } else if let Some(p) = any.downcast_ref::<Line<2>>() {
            visitor.visit(p)
        } else {
            visitor.visit(path)
        }
    }
}

impl Dispatch<3> for Builtin {
    #[inline]
    fn dispatch<V: PathVisitor<3>>(path: &dyn Path<3>, visitor: V) -> V::Output {
        let any = path as &dyn Any;
        if let Some(p) = any.downcast_ref::<Helix>() {
            visitor.visit(p)
        } else if let Some(p) = any.downcast_ref::<LissajousKnot>() {
            visitor.visit(p)
        } else if let Some(p) = any.downcast_ref::<Line<3>>() {
            visitor.visit(p)
        } else {
            visitor.visit(path)
        }
    }
}

/// A path of either dimension, as the simulations and bindings hold it.
#[derive(Debug, Clone)]
pub enum AnyPath {
    /// A planar path.
    D2(Arc<dyn Path<2>>),
    /// A path in space.
    D3(Arc<dyn Path<3>>),
}

impl AnyPath {
    /// Builds and validates the path a spec describes.
    pub fn from_spec(spec: &PathSpec) -> crate::CoreResult<Self> {
        spec.build()
    }

    /// The dimension n of the path's space.
    pub fn dim(&self) -> usize {
        match self {
            AnyPath::D2(_) => 2,
            AnyPath::D3(_) => 3,
        }
    }

    /// The period of a closed path, `None` for an open one.
    pub fn period(&self) -> Option<Real> {
        match self {
            AnyPath::D2(p) => p.period(),
            AnyPath::D3(p) => p.period(),
        }
    }

    /// Evaluates f and f' at every w, writing row-major (len(w), dim) into `pos` and `tan`.
    pub fn eval_many(&self, w: &[Real], pos: &mut [Real], tan: &mut [Real]) {
        fn go<const D: usize>(p: &dyn Path<D>, w: &[Real], pos: &mut [Real], tan: &mut [Real]) {
            for ((wi, pc), tc) in w.iter().zip(pos.chunks_exact_mut(D)).zip(tan.chunks_exact_mut(D)) {
                let (f, df) = p.eval(*wi);
                pc.copy_from_slice(f.as_slice());
                tc.copy_from_slice(df.as_slice());
            }
        }
        match self {
            AnyPath::D2(p) => go(p.as_ref(), w, pos, tan),
            AnyPath::D3(p) => go(p.as_ref(), w, pos, tan),
        }
    }
}

#[cfg(test)]
pub(crate) mod testing {
    use super::*;

    /// Largest deviation of f' from central finite differences of f over `ws`, relative to |f'|+1.
    pub fn max_fd_error<const D: usize>(p: &dyn Path<D>, ws: impl Iterator<Item = Real>) -> Real {
        let h = 1e-6;
        let mut worst: Real = 0.0;
        for w in ws {
            let fd = (p.position(w + h) - p.position(w - h)) / (2.0 * h);
            let d = p.tangent(w);
            worst = worst.max((fd - d).norm() / (1.0 + d.norm()));
        }
        worst
    }
}
