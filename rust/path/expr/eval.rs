//! The evaluator: one stack machine, generic over [`Scalar`], that runs a program on `f64`
//! (values) or [`Dual`] (values and derivatives), and the stack depth a program needs.

use super::program::{Func, Op};
use crate::path::dual::Dual;

/// The number type the evaluator runs on: implemented for `f64` (values) and [`Dual`]
/// (values and derivatives), so both share the one evaluator and constant folding.
pub(super) trait Scalar:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
{
    fn constant(c: f64) -> Self;
    fn add_c(self, c: f64) -> Self;
    fn mul_c(self, c: f64) -> Self;
    fn div_c(self, c: f64) -> Self;
    fn rsub_c(self, c: f64) -> Self;
    fn rdiv_c(self, c: f64) -> Self;
    fn powi(self, n: i32) -> Self;
    fn powf(self, c: f64) -> Self;
    fn pow(self, y: Self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    fn tan(self) -> Self;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    fn asin(self) -> Self;
    fn acos(self) -> Self;
    fn atan(self) -> Self;
    fn sinh(self) -> Self;
    fn cosh(self) -> Self;
    fn tanh(self) -> Self;

    #[inline]
    fn call(self, f: Func) -> Self {
        match f {
            Func::Sin => self.sin(),
            Func::Cos => self.cos(),
            Func::Tan => self.tan(),
            Func::Exp => self.exp(),
            Func::Ln => self.ln(),
            Func::Sqrt => self.sqrt(),
            Func::Abs => self.abs(),
            Func::Asin => self.asin(),
            Func::Acos => self.acos(),
            Func::Atan => self.atan(),
            Func::Sinh => self.sinh(),
            Func::Cosh => self.cosh(),
            Func::Tanh => self.tanh(),
        }
    }
}

macro_rules! forward_unary {
    ($($name:ident),*) => {
        $(
            #[inline]
            fn $name(self) -> Self {
                <Self>::$name(self)
            }
        )*
    };
}

impl Scalar for f64 {
    #[inline]
    fn constant(c: f64) -> f64 {
        c
    }
    #[inline]
    fn add_c(self, c: f64) -> f64 {
        self + c
    }
    #[inline]
    fn mul_c(self, c: f64) -> f64 {
        self * c
    }
    #[inline]
    fn div_c(self, c: f64) -> f64 {
        self / c
    }
    #[inline]
    fn rsub_c(self, c: f64) -> f64 {
        c - self
    }
    #[inline]
    fn rdiv_c(self, c: f64) -> f64 {
        c / self
    }
    #[inline]
    fn powi(self, n: i32) -> f64 {
        f64::powi(self, n)
    }
    #[inline]
    fn powf(self, c: f64) -> f64 {
        f64::powf(self, c)
    }
    #[inline]
    fn pow(self, y: f64) -> f64 {
        f64::powf(self, y)
    }
    forward_unary!(sin, cos, tan, exp, ln, sqrt, abs, asin, acos, atan, sinh, cosh, tanh);
}

impl Scalar for Dual {
    #[inline]
    fn constant(c: f64) -> Dual {
        Dual::constant(c)
    }
    #[inline]
    fn add_c(self, c: f64) -> Dual {
        self + c
    }
    #[inline]
    fn mul_c(self, c: f64) -> Dual {
        self * c
    }
    #[inline]
    fn div_c(self, c: f64) -> Dual {
        self / c
    }
    #[inline]
    fn rsub_c(self, c: f64) -> Dual {
        c - self
    }
    #[inline]
    fn rdiv_c(self, c: f64) -> Dual {
        c / self
    }
    #[inline]
    fn powi(self, n: i32) -> Dual {
        Dual::powi(self, n)
    }
    #[inline]
    fn powf(self, c: f64) -> Dual {
        Dual::powf(self, c)
    }
    #[inline]
    fn pow(self, y: Dual) -> Dual {
        Dual::pow(self, y)
    }
    forward_unary!(sin, cos, tan, exp, ln, sqrt, abs, asin, acos, atan, sinh, cosh, tanh);
}

/// Runs a well-formed program. The top of the stack is kept in `acc`; `stack` holds the
/// values below it and must have room for `stack_depth(ops)` values.
#[inline]
pub(super) fn exec<T: Scalar>(ops: &[Op], w: T, stack: &mut [T]) -> T {
    let mut acc = T::constant(0.0);
    let mut sp = 0usize;
    for op in ops {
        acc = match *op {
            Op::Const(c) => {
                stack[sp] = acc;
                sp += 1;
                T::constant(c)
            }
            Op::Var => {
                stack[sp] = acc;
                sp += 1;
                w
            }
            Op::Add => {
                sp -= 1;
                stack[sp] + acc
            }
            Op::Sub => {
                sp -= 1;
                stack[sp] - acc
            }
            Op::Mul => {
                sp -= 1;
                stack[sp] * acc
            }
            Op::Div => {
                sp -= 1;
                stack[sp] / acc
            }
            Op::Pow => {
                sp -= 1;
                stack[sp].pow(acc)
            }
            Op::Neg => -acc,
            Op::AddC(c) => acc.add_c(c),
            Op::MulC(c) => acc.mul_c(c),
            Op::DivC(c) => acc.div_c(c),
            Op::RSubC(c) => acc.rsub_c(c),
            Op::RDivC(c) => acc.rdiv_c(c),
            Op::PowI(n) => acc.powi(n),
            Op::PowF(c) => acc.powf(c),
            Op::Call(f) => acc.call(f),
        };
    }
    acc
}

/// Most values on the stack at once while running `ops` (values below the top, plus the
/// one placeholder pushed by the first instruction, i.e. the plain postfix depth).
pub(super) fn stack_depth(ops: &[Op]) -> usize {
    let mut depth = 0usize;
    let mut max = 0usize;
    for op in ops {
        match op {
            Op::Const(_) | Op::Var => {
                depth += 1;
                max = max.max(depth);
            }
            Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => depth -= 1,
            _ => {}
        }
    }
    max
}
