//! Paths whose coordinates are user expressions in w, differentiated automatically.

use super::expr::Expr;
use super::Path;
use crate::math::{Real, Vector};

/// A path with one compiled expression per coordinate; f' comes from dual numbers unless an
/// explicit derivative expression is given for that coordinate (how a published run whose
/// derivative was hand-coded is reproduced).
#[derive(Debug, Clone)]
pub struct ExpressionPath<const D: usize> {
    /// f_j(w), one per coordinate.
    pub coords: [Expr; D],
    /// Optional explicit f_j'(w), overriding automatic differentiation.
    pub derivatives: [Option<Expr>; D],
    /// Period of a closed path, `None` for an open one.
    pub period: Option<Real>,
}

impl<const D: usize> Path<D> for ExpressionPath<D> {
    fn eval(&self, w: Real) -> (Vector<D>, Vector<D>) {
        let mut f = Vector::<D>::zeros();
        let mut df = Vector::<D>::zeros();
        for j in 0..D {
            match &self.derivatives[j] {
                Some(d) => {
                    f[j] = self.coords[j].eval(w);
                    df[j] = d.eval(w);
                }
                None => (f[j], df[j]) = self.coords[j].eval_dual(w),
            }
        }
        (f, df)
    }
    fn period(&self) -> Option<Real> {
        self.period
    }
}
