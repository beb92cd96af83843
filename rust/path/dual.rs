//! Forward-mode automatic differentiation with dual numbers `re + eps·ε`, `ε² = 0`.
//!
//! A [`Dual`] carries a value and its derivative with respect to one variable; every
//! operation applies the chain rule, so evaluating a formula on `Dual::var(w)` yields the
//! formula's value and its exact (to rounding) derivative at `w`.

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A dual number: a value `re` and its derivative `eps`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dual {
    /// The value.
    pub re: f64,
    /// The derivative with respect to the independent variable.
    pub eps: f64,
}

impl Dual {
    /// Builds a dual number from a value and a derivative.
    #[inline]
    pub const fn new(re: f64, eps: f64) -> Dual {
        Dual { re, eps }
    }

    /// The independent variable at `w` (derivative 1).
    #[inline]
    pub const fn var(w: f64) -> Dual {
        Dual { re: w, eps: 1.0 }
    }

    /// A constant `c` (derivative 0).
    #[inline]
    pub const fn constant(c: f64) -> Dual {
        Dual { re: c, eps: 0.0 }
    }

    /// Applies a function with value `f` and derivative `df` at `self.re` (chain rule).
    #[inline]
    fn chain(self, f: f64, df: f64) -> Dual {
        Dual { re: f, eps: df * self.eps }
    }

    /// Sine.
    #[inline]
    pub fn sin(self) -> Dual {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c)
    }

    /// Cosine.
    #[inline]
    pub fn cos(self) -> Dual {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s)
    }

    /// Tangent.
    #[inline]
    pub fn tan(self) -> Dual {
        let t = self.re.tan();
        self.chain(t, 1.0 + t * t)
    }

    /// Exponential `e^x`.
    #[inline]
    pub fn exp(self) -> Dual {
        let e = self.re.exp();
        self.chain(e, e)
    }

    /// Natural logarithm.
    #[inline]
    pub fn ln(self) -> Dual {
        Dual { re: self.re.ln(), eps: self.eps / self.re }
    }

    /// Square root.
    #[inline]
    pub fn sqrt(self) -> Dual {
        let s = self.re.sqrt();
        Dual { re: s, eps: self.eps / (2.0 * s) }
    }

    /// Absolute value; derivative `sign(re)·eps`, taken as 0 at `re == 0`.
    #[inline]
    pub fn abs(self) -> Dual {
        let sign = if self.re > 0.0 {
            1.0
        } else if self.re < 0.0 {
            -1.0
        } else if self.re == 0.0 {
            0.0
        } else {
            f64::NAN
        };
        Dual { re: self.re.abs(), eps: sign * self.eps }
    }

    /// Integer power `x^n`; well defined for negative `x`.
    #[inline]
    pub fn powi(self, n: i32) -> Dual {
        if n == 0 {
            return Dual::constant(1.0);
        }
        let below = match n.checked_sub(1) {
            Some(m) => self.re.powi(m),
            None => self.re.powf(f64::from(n) - 1.0),
        };
        Dual { re: self.re.powi(n), eps: f64::from(n) * below * self.eps }
    }

    /// Real power `x^c` with a constant exponent.
    #[inline]
    pub fn powf(self, c: f64) -> Dual {
        if c == 0.0 {
            return Dual::constant(1.0);
        }
        Dual { re: self.re.powf(c), eps: c * self.re.powf(c - 1.0) * self.eps }
    }

    /// General power `x^y = exp(y ln x)`; derivative `y x^(y-1) x' + x^y ln(x) y'`.
    #[inline]
    pub fn pow(self, y: Dual) -> Dual {
        let re = self.re.powf(y.re);
        // Each term is skipped when its derivative factor is exactly zero, so that e.g. a
        // negative base with a locally constant integer exponent keeps a finite derivative.
        let mut eps = 0.0;
        if self.eps != 0.0 {
            eps += y.re * self.re.powf(y.re - 1.0) * self.eps;
        }
        if y.eps != 0.0 {
            eps += re * self.re.ln() * y.eps;
        }
        Dual { re, eps }
    }

    /// Arcsine.
    #[inline]
    pub fn asin(self) -> Dual {
        self.chain(self.re.asin(), 1.0 / (1.0 - self.re * self.re).sqrt())
    }

    /// Arccosine.
    #[inline]
    pub fn acos(self) -> Dual {
        self.chain(self.re.acos(), -1.0 / (1.0 - self.re * self.re).sqrt())
    }

    /// Arctangent.
    #[inline]
    pub fn atan(self) -> Dual {
        self.chain(self.re.atan(), 1.0 / (1.0 + self.re * self.re))
    }

    /// Hyperbolic sine.
    #[inline]
    pub fn sinh(self) -> Dual {
        self.chain(self.re.sinh(), self.re.cosh())
    }

    /// Hyperbolic cosine.
    #[inline]
    pub fn cosh(self) -> Dual {
        self.chain(self.re.cosh(), self.re.sinh())
    }

    /// Hyperbolic tangent.
    #[inline]
    pub fn tanh(self) -> Dual {
        let t = self.re.tanh();
        self.chain(t, 1.0 - t * t)
    }
}

impl From<f64> for Dual {
    /// A constant.
    #[inline]
    fn from(c: f64) -> Dual {
        Dual::constant(c)
    }
}

impl Neg for Dual {
    type Output = Dual;
    #[inline]
    fn neg(self) -> Dual {
        Dual { re: -self.re, eps: -self.eps }
    }
}

impl Add for Dual {
    type Output = Dual;
    #[inline]
    fn add(self, o: Dual) -> Dual {
        Dual { re: self.re + o.re, eps: self.eps + o.eps }
    }
}

impl Sub for Dual {
    type Output = Dual;
    #[inline]
    fn sub(self, o: Dual) -> Dual {
        Dual { re: self.re - o.re, eps: self.eps - o.eps }
    }
}

impl Mul for Dual {
    type Output = Dual;
    #[inline]
    fn mul(self, o: Dual) -> Dual {
        Dual { re: self.re * o.re, eps: self.eps * o.re + self.re * o.eps }
    }
}

impl Div for Dual {
    type Output = Dual;
    #[inline]
    fn div(self, o: Dual) -> Dual {
        let re = self.re / o.re;
        Dual { re, eps: (self.eps - re * o.eps) / o.re }
    }
}

impl Add<f64> for Dual {
    type Output = Dual;
    #[inline]
    fn add(self, c: f64) -> Dual {
        Dual { re: self.re + c, eps: self.eps }
    }
}

impl Sub<f64> for Dual {
    type Output = Dual;
    #[inline]
    fn sub(self, c: f64) -> Dual {
        Dual { re: self.re - c, eps: self.eps }
    }
}

impl Mul<f64> for Dual {
    type Output = Dual;
    #[inline]
    fn mul(self, c: f64) -> Dual {
        Dual { re: self.re * c, eps: self.eps * c }
    }
}

impl Div<f64> for Dual {
    type Output = Dual;
    #[inline]
    fn div(self, c: f64) -> Dual {
        Dual { re: self.re / c, eps: self.eps / c }
    }
}

impl Add<Dual> for f64 {
    type Output = Dual;
    #[inline]
    fn add(self, x: Dual) -> Dual {
        Dual { re: self + x.re, eps: x.eps }
    }
}

impl Sub<Dual> for f64 {
    type Output = Dual;
    #[inline]
    fn sub(self, x: Dual) -> Dual {
        Dual { re: self - x.re, eps: -x.eps }
    }
}

impl Mul<Dual> for f64 {
    type Output = Dual;
    #[inline]
    fn mul(self, x: Dual) -> Dual {
        Dual { re: self * x.re, eps: self * x.eps }
    }
}

impl Div<Dual> for f64 {
    type Output = Dual;
    #[inline]
    fn div(self, x: Dual) -> Dual {
        let re = self / x.re;
        Dual { re, eps: -re * x.eps / x.re }
    }
}

impl AddAssign for Dual {
    #[inline]
    fn add_assign(&mut self, o: Dual) {
        *self = *self + o;
    }
}

impl SubAssign for Dual {
    #[inline]
    fn sub_assign(&mut self, o: Dual) {
        *self = *self - o;
    }
}

impl MulAssign for Dual {
    #[inline]
    fn mul_assign(&mut self, o: Dual) {
        *self = *self * o;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central finite difference of `f` at `x`.
    fn fd(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        let h = 1e-5 * x.abs().max(1.0);
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    /// Checks `g(var(x))` against `f(x)` (value, exactly) and its finite difference.
    fn check(name: &str, f: impl Fn(f64) -> f64, g: impl Fn(Dual) -> Dual, xs: &[f64]) {
        for &x in xs {
            let d = g(Dual::var(x));
            assert_eq!(d.re, f(x), "{name}: value at {x}");
            let want = fd(&f, x);
            let tol = 1e-7 * want.abs().max(1.0);
            assert!(
                (d.eps - want).abs() <= tol,
                "{name}: derivative at {x}: dual {} vs finite difference {want}",
                d.eps
            );
        }
    }

    const XS: &[f64] = &[-2.7, -1.3, -0.4, 0.3, 0.9, 1.7, 3.1];
    const POS: &[f64] = &[0.2, 0.7, 1.0, 1.9, 4.5, 13.0];
    const UNIT: &[f64] = &[-0.9, -0.5, -0.1, 0.2, 0.6, 0.85];

    #[test]
    fn elementary_functions_match_finite_differences() {
        check("sin", f64::sin, Dual::sin, XS);
        check("cos", f64::cos, Dual::cos, XS);
        check("tan", f64::tan, Dual::tan, &[-1.2, -0.4, 0.3, 0.9, 1.4]);
        check("exp", f64::exp, Dual::exp, XS);
        check("ln", f64::ln, Dual::ln, POS);
        check("sqrt", f64::sqrt, Dual::sqrt, POS);
        check("abs", f64::abs, Dual::abs, XS);
        check("asin", f64::asin, Dual::asin, UNIT);
        check("acos", f64::acos, Dual::acos, UNIT);
        check("atan", f64::atan, Dual::atan, XS);
        check("sinh", f64::sinh, Dual::sinh, XS);
        check("cosh", f64::cosh, Dual::cosh, XS);
        check("tanh", f64::tanh, Dual::tanh, XS);
    }

    #[test]
    fn powers_match_finite_differences() {
        for n in [-3, -1, 1, 2, 3, 5] {
            check("powi", |x| x.powi(n), |d| d.powi(n), XS);
        }
        for c in [-1.5, 0.5, 1.0, 2.5, 3.7] {
            check("powf", |x| x.powf(c), |d| d.powf(c), POS);
        }
        // x^x and x^(sin x), both depending on the variable.
        check("pow x^x", |x| x.powf(x), |d| d.pow(d), POS);
        check("pow x^sin x", |x| x.powf(x.sin()), |d| d.pow(d.sin()), POS);
        // 2^x: constant base.
        check("pow 2^x", |x| 2f64.powf(x), |x| Dual::constant(2.0).pow(x), XS);
    }

    #[test]
    fn powers_hand_derived() {
        // d/dx (x-3)^2 = 2(x-3), also at negative bases.
        for x in [-4.0, 0.0, 3.0, 5.5] {
            let d = (Dual::var(x) - 3.0).powi(2);
            assert_eq!(d.re, (x - 3.0) * (x - 3.0));
            assert_eq!(d.eps, 2.0 * (x - 3.0));
        }
        assert_eq!(Dual::var(0.0).powi(0), Dual::new(1.0, 0.0));
        assert_eq!(Dual::var(0.0).powf(0.0), Dual::new(1.0, 0.0));
        // d/dx x^x = x^x (ln x + 1)
        let x = 1.7f64;
        let d = Dual::var(x).pow(Dual::var(x));
        let want = x.powf(x) * (x.ln() + 1.0);
        assert!((d.eps - want).abs() < 1e-14 * want);
        // A negative base with a constant integer exponent through the general pow.
        let d = Dual::var(-2.0).pow(Dual::constant(3.0));
        assert_eq!(d, Dual::new(-8.0, 12.0));
        // i32::MIN must not overflow.
        let d = Dual::var(1.0).powi(i32::MIN);
        assert_eq!(d.re, 1.0);
    }

    #[test]
    fn abs_at_zero_and_nan() {
        assert_eq!(Dual::var(0.0).abs(), Dual::new(0.0, 0.0));
        assert_eq!(Dual::var(-0.0).abs().eps, 0.0);
        assert_eq!(Dual::var(-2.0).abs(), Dual::new(2.0, -1.0));
        assert!(Dual::var(f64::NAN).abs().eps.is_nan());
    }

    #[test]
    fn arithmetic_matches_finite_differences() {
        // f(x) = (3x + 1) / (x^2 + 2) - 4 / x + 5 - x * 2 - (1 - x)
        let f = |x: f64| (3.0 * x + 1.0) / (x * x + 2.0) - 4.0 / x + 5.0 - x * 2.0 - (1.0 - x);
        let g = |x: Dual| (3.0 * x + 1.0) / (x * x + 2.0) - 4.0 / x + 5.0 - x * 2.0 - (1.0 - x) + x / 1.0 - x;
        for &x in XS {
            let d = g(Dual::var(x));
            let want = fd(f, x);
            assert!((d.re - f(x)).abs() < 1e-14 * f(x).abs().max(1.0));
            assert!((d.eps - want).abs() < 1e-7 * want.abs().max(1.0), "at {x}");
        }
        // Hand-derived: d/dx x/(1+x^2) = (1-x^2)/(1+x^2)^2.
        for &x in XS {
            let d = Dual::var(x) / (1.0 + Dual::var(x) * Dual::var(x));
            let want = (1.0 - x * x) / ((1.0 + x * x) * (1.0 + x * x));
            assert!((d.eps - want).abs() < 1e-15);
        }
        let mut a = Dual::var(2.0);
        a += Dual::constant(1.0);
        a -= Dual::var(0.5);
        a *= Dual::new(2.0, 1.0);
        assert_eq!(a, Dual::new(5.0, 2.5));
        assert_eq!(-Dual::new(1.0, -2.0), Dual::new(-1.0, 2.0));
        assert_eq!(Dual::from(4.0), Dual::constant(4.0));
    }
}
