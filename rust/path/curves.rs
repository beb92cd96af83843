//! The built-in curves.

use super::{eval_lanes_wide, Path};
use crate::math::{sin_cos, sin_cos_lanes_inline, Real, Vector, LANES};
use std::f64::consts::TAU;

/// Circle of `radius` around `center`: f = c + r (cos w, sin w). Closed, period 2 pi.
#[derive(Debug, Clone, PartialEq)]
pub struct Circle {
    /// Centre of the circle.
    pub center: Vector<2>,
    /// Radius (> 0).
    pub radius: Real,
}

impl Path<2> for Circle {
    #[inline(always)]
    fn eval(&self, w: Real) -> (Vector<2>, Vector<2>) {
        let (s, c) = sin_cos(w);
        let r = self.radius;
        (self.center + Vector::<2>::new(r * c, r * s), Vector::<2>::new(-r * s, r * c))
    }
    #[inline]
    fn eval_lanes(&self, w: &[Real; LANES]) -> ([Vector<2>; LANES], [Vector<2>; LANES]) {
        eval_lanes_wide(self, w)
    }
    #[inline(always)]
    fn eval_lanes_inline(&self, w: &[Real; LANES]) -> ([Vector<2>; LANES], [Vector<2>; LANES]) {
        let (s, c) = sin_cos_lanes_inline(w);
        let r = self.radius;
        let (mut f, mut df) = ([Vector::<2>::zeros(); LANES], [Vector::<2>::zeros(); LANES]);
        for i in 0..LANES {
            f[i] = self.center + Vector::<2>::new(r * c[i], r * s[i]);
            df[i] = Vector::<2>::new(-r * s[i], r * c[i]);
        }
        (f, df)
    }
    fn period(&self) -> Option<Real> {
        Some(TAU)
    }
}

/// Ellipse with semi-axes `a`, `b`, turned by `rotation`: f = c + Rot (a cos w, b sin w).
#[derive(Debug, Clone, PartialEq)]
pub struct Ellipse {
    /// Centre of the ellipse.
    pub center: Vector<2>,
    /// Semi-axis along the (rotated) x axis (> 0).
    pub a: Real,
    /// Semi-axis along the (rotated) y axis (> 0).
    pub b: Real,
    /// Rotation of the axes, radians.
    pub rotation: Real,
    /// sin and cos of `rotation`, computed once.
    rot: (Real, Real),
}

impl Ellipse {
    /// The ellipse with these axes, turned by `rotation`.
    pub fn new(center: Vector<2>, a: Real, b: Real, rotation: Real) -> Self {
        Ellipse { center, a, b, rotation, rot: sin_cos(rotation) }
    }

    /// f and f' from sin w and cos w.
    #[inline(always)]
    fn at_sin_cos(&self, s: Real, c: Real) -> (Vector<2>, Vector<2>) {
        let (rs, rc) = self.rot;
        let rot = |u: Real, v: Real| Vector::<2>::new(rc * u - rs * v, rs * u + rc * v);
        (self.center + rot(self.a * c, self.b * s), rot(-self.a * s, self.b * c))
    }
}

impl Path<2> for Ellipse {
    #[inline(always)]
    fn eval(&self, w: Real) -> (Vector<2>, Vector<2>) {
        let (s, c) = sin_cos(w);
        self.at_sin_cos(s, c)
    }
    #[inline]
    fn eval_lanes(&self, w: &[Real; LANES]) -> ([Vector<2>; LANES], [Vector<2>; LANES]) {
        eval_lanes_wide(self, w)
    }
    #[inline(always)]
    fn eval_lanes_inline(&self, w: &[Real; LANES]) -> ([Vector<2>; LANES], [Vector<2>; LANES]) {
        let (s, c) = sin_cos_lanes_inline(w);
        let (mut f, mut df) = ([Vector::<2>::zeros(); LANES], [Vector::<2>::zeros(); LANES]);
        for i in 0..LANES {
            (f[i], df[i]) = self.at_sin_cos(s[i], c[i]);
        }
        (f, df)
    }
    fn period(&self) -> Option<Real> {
        Some(TAU)
    }
}

/// The reference's figure eight ("lissajous"): f = c + (a cos w, a sin w cos w) / (1 + b sin^2 w).
#[derive(Debug, Clone, PartialEq)]
pub struct FigureEight {
    /// Centre of the figure.
    pub center: Vector<2>,
    /// Scale a (> 0).
    pub a: Real,
    /// Coefficient b (> -1 so the denominator stays positive).
    pub b: Real,
}

impl FigureEight {
    /// f and f' from sin w and cos w.
    #[inline(always)]
    fn at_sin_cos(&self, s: Real, c: Real) -> (Vector<2>, Vector<2>) {
        let (a, b) = (self.a, self.b);
        let g = 1.0 + b * s * s;
        let dg = 2.0 * b * s * c;
        // One division: the four of the textbook form cost more than the rest of the step.
        let inv = 1.0 / g;
        let ainv2 = a * inv * inv;
        let f = Vector::<2>::new(a * c * inv, a * s * c * inv);
        let cos2w = c * c - s * s;
        let df = Vector::<2>::new((-s * g - c * dg) * ainv2, (cos2w * g - s * c * dg) * ainv2);
        (self.center + f, df)
    }
}

impl Path<2> for FigureEight {
    #[inline(always)]
    fn eval(&self, w: Real) -> (Vector<2>, Vector<2>) {
        let (s, c) = sin_cos(w);
        self.at_sin_cos(s, c)
    }
    #[inline]
    fn eval_lanes(&self, w: &[Real; LANES]) -> ([Vector<2>; LANES], [Vector<2>; LANES]) {
        eval_lanes_wide(self, w)
    }
    #[inline(always)]
    fn eval_lanes_inline(&self, w: &[Real; LANES]) -> ([Vector<2>; LANES], [Vector<2>; LANES]) {
        let (s, c) = sin_cos_lanes_inline(w);
        let (mut f, mut df) = ([Vector::<2>::zeros(); LANES], [Vector::<2>::zeros(); LANES]);
        for i in 0..LANES {
            (f[i], df[i]) = self.at_sin_cos(s[i], c[i]);
        }
        (f, df)
    }
    fn period(&self) -> Option<Real> {
        Some(TAU)
    }
}

/// General Lissajous curve f = c + (A sin(p w + delta), B sin(q w)), integer p, q. Closed, 2 pi.
#[derive(Debug, Clone, PartialEq)]
pub struct LissajousCurve {
    /// Centre of the curve.
    pub center: Vector<2>,
    /// Amplitude along x (> 0).
    pub ax: Real,
    /// Amplitude along y (> 0).
    pub ay: Real,
    /// Frequency along x (positive integer).
    pub p: Real,
    /// Frequency along y (positive integer).
    pub q: Real,
    /// Phase of x, radians.
    pub delta: Real,
}

impl Path<2> for LissajousCurve {
    #[inline(always)]
    fn eval(&self, w: Real) -> (Vector<2>, Vector<2>) {
        let (sx, cx) = sin_cos(self.p * w + self.delta);
        let (sy, cy) = sin_cos(self.q * w);
        (
            self.center + Vector::<2>::new(self.ax * sx, self.ay * sy),
            Vector::<2>::new(self.ax * self.p * cx, self.ay * self.q * cy),
        )
    }
    fn period(&self) -> Option<Real> {
        Some(TAU)
    }
}

/// Straight line f = point + w direction, in 2 or 3 dimensions. Open.
#[derive(Debug, Clone, PartialEq)]
pub struct Line<const D: usize> {
    /// The point at w = 0.
    pub point: Vector<D>,
    /// df/dw (non-zero); its norm is the path speed per unit of w.
    pub direction: Vector<D>,
}

impl<const D: usize> Path<D> for Line<D> {
    #[inline(always)]
    fn eval(&self, w: Real) -> (Vector<D>, Vector<D>) {
        (self.point + self.direction * w, self.direction)
    }
    fn period(&self) -> Option<Real> {
        None
    }
}

/// Helix around the z axis: f = c + (r cos w, r sin w, pitch w / 2 pi). Open.
#[derive(Debug, Clone, PartialEq)]
pub struct Helix {
    /// Point on the axis at w = 0.
    pub center: Vector<3>,
    /// Radius (> 0).
    pub radius: Real,
    /// Rise per turn (any sign, non-zero).
    pub pitch: Real,
}

impl Path<3> for Helix {
    #[inline(always)]
    fn eval(&self, w: Real) -> (Vector<3>, Vector<3>) {
        let (s, c) = sin_cos(w);
        let r = self.radius;
        let rise = self.pitch / TAU;
        (self.center + Vector::<3>::new(r * c, r * s, rise * w), Vector::<3>::new(-r * s, r * c, rise))
    }
    fn period(&self) -> Option<Real> {
        None
    }
}

/// Lissajous knot: f = c + (A cos(nx w + px), B cos(ny w + py), C cos(nz w + pz)), integer
/// frequencies. Closed, period 2 pi.
#[derive(Debug, Clone, PartialEq)]
pub struct LissajousKnot {
    /// Centre of the knot.
    pub center: Vector<3>,
    /// Amplitudes (A, B, C), each > 0.
    pub amplitude: Vector<3>,
    /// Frequencies (nx, ny, nz), positive integers.
    pub frequency: Vector<3>,
    /// Phases (px, py, pz), radians.
    pub phase: Vector<3>,
}

impl Path<3> for LissajousKnot {
    #[inline(always)]
    fn eval(&self, w: Real) -> (Vector<3>, Vector<3>) {
        let mut f = self.center;
        let mut df = Vector::<3>::zeros();
        for j in 0..3 {
            let (s, c) = sin_cos(self.frequency[j] * w + self.phase[j]);
            f[j] += self.amplitude[j] * c;
            df[j] = -self.amplitude[j] * self.frequency[j] * s;
        }
        (f, df)
    }
    fn period(&self) -> Option<Real> {
        Some(TAU)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::testing::max_fd_error;

    fn grid() -> impl Iterator<Item = Real> {
        (-400..400).map(|i| i as Real * 0.0173)
    }

    /// Every curve's `eval_lanes` equals `eval` lane by lane, to the bit.
    fn lanes_equal_eval<const D: usize>(p: &dyn Path<D>) {
        for block in 0..200 {
            let w: [Real; LANES] = std::array::from_fn(|j| (block * LANES + j) as Real * 0.0371 - 30.0);
            let (f, df) = p.eval_lanes(&w);
            for j in 0..LANES {
                let (ef, edf) = p.eval(w[j]);
                assert_eq!((f[j], df[j]), (ef, edf), "{p:?} at w = {}", w[j]);
            }
        }
    }

    #[test]
    fn lane_evaluation_is_bit_identical() {
        let c2 = Vector::<2>::new(0.3, -0.7);
        let c3 = Vector::<3>::new(0.3, -0.7, 1.1);
        lanes_equal_eval::<2>(&Circle { center: c2, radius: 1.6 });
        lanes_equal_eval::<2>(&Ellipse::new(c2, 2.0, 0.7, 0.4));
        lanes_equal_eval::<2>(&FigureEight { center: c2, a: 2.0, b: 0.5 });
        lanes_equal_eval::<2>(&LissajousCurve { center: c2, ax: 2.0, ay: 1.0, p: 3.0, q: 2.0, delta: 0.5 });
        lanes_equal_eval::<3>(&Helix { center: c3, radius: 1.5, pitch: 0.8 });
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let c2 = Vector::<2>::new(0.3, -0.7);
        let c3 = Vector::<3>::new(0.3, -0.7, 1.1);
        let tol = 1e-8;
        assert!(max_fd_error(&Circle { center: c2, radius: 1.6 }, grid()) < tol);
        assert!(max_fd_error(&Ellipse::new(c2, 2.0, 0.7, 0.4), grid()) < tol);
        assert!(max_fd_error(&FigureEight { center: c2, a: 2.0, b: 0.5 }, grid()) < tol);
        let lc = LissajousCurve { center: c2, ax: 2.0, ay: 1.0, p: 3.0, q: 2.0, delta: 0.5 };
        assert!(max_fd_error(&lc, grid()) < tol);
        let line = Line::<3> { point: c3, direction: Vector::<3>::new(1.0, -2.0, 0.5) };
        assert!(max_fd_error(&line, grid()) < tol);
        assert!(max_fd_error(&Helix { center: c3, radius: 1.5, pitch: 0.8 }, grid()) < tol);
        let knot = LissajousKnot {
            center: c3,
            amplitude: Vector::<3>::new(1.0, 1.5, 0.7),
            frequency: Vector::<3>::new(3.0, 2.0, 7.0),
            phase: Vector::<3>::new(0.7, 0.2, 0.0),
        };
        assert!(max_fd_error(&knot, grid()) < tol);
    }

    #[test]
    fn closed_curves_repeat_after_their_period() {
        let e8 = FigureEight { center: Vector::<2>::zeros(), a: 2.0, b: 0.5 };
        for w in grid() {
            assert!((e8.position(w) - e8.position(w + TAU)).norm() < 1e-12);
        }
        // Known points of the figure eight: (a, 0) at w = 0 and the crossing at the origin.
        assert!((e8.position(0.0) - Vector::<2>::new(2.0, 0.0)).norm() < 1e-15);
        assert!(e8.position(std::f64::consts::FRAC_PI_2).norm() < 1e-15);
        // The circle is at distance radius from its centre everywhere.
        let c = Circle { center: Vector::<2>::new(1.0, 2.0), radius: 1.6 };
        for w in grid() {
            assert!(((c.position(w) - c.center).norm() - 1.6).abs() < 1e-14);
        }
    }
}
