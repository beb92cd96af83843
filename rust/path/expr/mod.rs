//! Expression paths: formulas in one variable `w`, parsed once and compiled to a flat
//! postfix program, then evaluated as `f64` or, for the derivative `d/dw`, as [`Dual`].
//!
//! Grammar (whitespace ignored):
//!
//! ```text
//! expr    := term (('+' | '-') term)*          left-associative
//! term    := unary (('*' | '/') unary)*        left-associative
//! unary   := ('-' | '+') unary | power
//! power   := primary ('^' unary)?              right-associative, binds tighter than unary '-'
//! primary := number | 'w' | 'pi' | 'tau' | constant | function '(' expr ')' | '(' expr ')'
//! ```
//!
//! so `-w^2 = -(w^2)`, `2^3^2 = 2^(3^2)` and `2^-w = 2^(-w)`. Functions: `sin cos tan exp
//! log ln sqrt abs asin acos atan sinh cosh tanh` (`log` and `ln` are both the natural
//! logarithm). Every sub-expression that does not depend on `w` is folded to one constant.
//!
//! The pieces: `lexer` splits the source into tokens, `parser` checks the grammar and emits
//! the program, folding constants by `program`'s rules, `names` holds the built-in and user
//! names and the typo suggestions of the error messages, and `eval` runs a program.

mod eval;
mod lexer;
mod names;
mod parser;
mod program;
#[cfg(test)]
mod tests;

use std::fmt;

use super::dual::Dual;
use eval::{exec, stack_depth, Scalar};
use names::check_constants;
use parser::Parser;
use program::Op;

/// Evaluation stack size that lives on the machine stack; deeper programs use a `Vec`.
const INLINE_STACK: usize = 32;

/// A parse error: `position` is the 0-based character offset in the source string where the problem is.
#[derive(Debug, Clone, PartialEq)]
pub struct ExprError {
    /// 0-based character (not byte) offset of the offending token in the source.
    pub position: usize,
    /// What is wrong, in words.
    pub message: String,
}

impl ExprError {
    fn new(position: usize, message: impl Into<String>) -> ExprError {
        ExprError { position, message: message.into() }
    }
}

impl fmt::Display for ExprError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "at position {}: {}", self.position, self.message)
    }
}

impl std::error::Error for ExprError {}

/// A compiled expression in one variable `w`.
#[derive(Debug, Clone)]
pub struct Expr {
    /// The postfix program; never empty, and well formed (leaves exactly one value).
    ops: Vec<Op>,
    /// Most values on the evaluation stack at any point of the program.
    max_depth: usize,
}

impl Expr {
    /// Parses `src`; `constants` are user-named constants (name, value) usable in the expression.
    pub fn parse(src: &str, constants: &[(String, f64)]) -> Result<Expr, ExprError> {
        check_constants(constants)?;
        let mut parser = Parser::new(src, constants);
        parser.parse_all()?;
        let ops = parser.ops;
        let max_depth = stack_depth(&ops);
        Ok(Expr { ops, max_depth })
    }

    /// Value at w.
    #[inline]
    pub fn eval(&self, w: f64) -> f64 {
        self.run(w)
    }

    /// (value, derivative) at w, by dual numbers.
    #[inline]
    pub fn eval_dual(&self, w: f64) -> (f64, f64) {
        let d = self.run(Dual::var(w));
        (d.re, d.eps)
    }

    /// True when the expression does not depend on w.
    pub fn is_constant(&self) -> bool {
        matches!(self.ops.as_slice(), [Op::Const(_)])
    }

    /// Runs the program on a stack that lives on the machine stack when it is small enough.
    #[inline]
    fn run<T: Scalar>(&self, w: T) -> T {
        if let [Op::Const(c)] = self.ops.as_slice() {
            return T::constant(*c);
        }
        if self.max_depth <= INLINE_STACK {
            let mut stack = [T::constant(0.0); INLINE_STACK];
            exec(&self.ops, w, &mut stack)
        } else {
            let mut stack = vec![T::constant(0.0); self.max_depth];
            exec(&self.ops, w, &mut stack)
        }
    }
}
