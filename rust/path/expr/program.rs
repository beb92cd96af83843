//! The postfix program an expression compiles to: its instructions ([`Op`]), the functions
//! it calls ([`Func`]), and the constant folding the parser applies as it emits them, which
//! runs the evaluator's own code so that folded and unfolded results are the same bits.

use super::eval::exec;

/// A one-argument function of the expression language.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Func {
    Sin,
    Cos,
    Tan,
    Exp,
    Ln,
    Sqrt,
    Abs,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
}

/// One instruction of the postfix program.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Op {
    /// Push a constant.
    Const(f64),
    /// Push `w`.
    Var,
    /// Negate the top.
    Neg,
    /// Pop b, pop a, push a + b (likewise the next four).
    Add,
    Sub,
    Mul,
    Div,
    /// General power a^b.
    Pow,
    /// top + c.
    AddC(f64),
    /// top * c.
    MulC(f64),
    /// top / c.
    DivC(f64),
    /// c - top.
    RSubC(f64),
    /// c / top.
    RDivC(f64),
    /// top^n, integer n.
    PowI(i32),
    /// top^c, constant non-integer c.
    PowF(f64),
    /// f(top).
    Call(Func),
}

/// The binary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
}

/// Power with a constant exponent: integer-valued exponents use `powi` (exact for negative
/// bases), the others `powf`.
pub(super) fn const_pow_op(c: f64) -> Op {
    if c.fract() == 0.0 && c.abs() <= f64::from(i32::MAX) {
        Op::PowI(c as i32)
    } else {
        Op::PowF(c)
    }
}

/// Applies a unary instruction to a constant, with the same code the evaluator runs.
pub(super) fn fold_unary(op: Op, c: f64) -> f64 {
    exec(&[Op::Const(c), op], 0.0, &mut [0.0])
}

/// Applies a binary operator to two constants, with the same code the evaluator runs.
pub(super) fn fold_binary(op: BinOp, a: f64, b: f64) -> f64 {
    match op {
        BinOp::Add => a + b,
        BinOp::Sub => a - b,
        BinOp::Mul => a * b,
        BinOp::Div => a / b,
        BinOp::Pow => fold_unary(const_pow_op(b), a),
    }
}
