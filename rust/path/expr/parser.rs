//! The recursive-descent parser: checks the grammar (see [`super`]), resolves names, and
//! emits the postfix program as it goes, folding every w-free sub-expression to a constant.

use super::lexer::{Lexer, Tok};
use super::names::{closest, lookup_function, shown, BUILTIN_NAMES, FUNCTIONS};
use super::program::{const_pow_op, fold_binary, fold_unary, BinOp, Op};
use super::ExprError;

/// Deepest allowed nesting of parentheses, calls, unary signs and powers.
pub(super) const MAX_DEPTH: usize = 256;

/// Recursive-descent parser that emits the postfix program as it goes, folding constants.
///
/// Invariant: each parsed sub-expression occupies a contiguous tail `ops[start..]`, and it is
/// w-free exactly when that tail is a single `Op::Const`.
pub(super) struct Parser<'a> {
    lexer: Lexer,
    /// Current token and its character position.
    tok: Tok,
    pos: usize,
    constants: &'a [(String, f64)],
    /// The program emitted so far.
    pub(super) ops: Vec<Op>,
    depth: usize,
    /// Positions of the currently open parentheses.
    open: Vec<usize>,
}

impl<'a> Parser<'a> {
    pub(super) fn new(src: &str, constants: &'a [(String, f64)]) -> Parser<'a> {
        Parser {
            lexer: Lexer::new(src),
            tok: Tok::End,
            pos: 0,
            constants,
            ops: Vec::new(),
            depth: 0,
            open: Vec::new(),
        }
    }

    /// Parses the whole source into `self.ops`.
    pub(super) fn parse_all(&mut self) -> Result<(), ExprError> {
        if self.lexer.is_blank() {
            return Err(ExprError::new(0, "empty expression"));
        }
        self.advance()?;
        self.expr()?;
        match self.tok {
            Tok::End => Ok(()),
            Tok::RParen => Err(ExprError::new(self.pos, "unmatched ')'")),
            _ => Err(ExprError::new(
                self.pos,
                format!("unexpected {} after a complete expression (missing operator?)", self.tok.describe()),
            )),
        }
    }

    /// Lexes the next token into `self.tok` / `self.pos`.
    fn advance(&mut self) -> Result<(), ExprError> {
        (self.tok, self.pos) = self.lexer.next_token()?;
        Ok(())
    }

    fn const_tail(&self, start: usize) -> Option<f64> {
        match self.ops.get(start..) {
            Some([Op::Const(c)]) => Some(*c),
            _ => None,
        }
    }

    /// Emits `a op b` where `a` is `ops[l..r]` and `b` is `ops[r..]`, folding constants.
    fn emit_binary(&mut self, op: BinOp, l: usize, r: usize) {
        let a = match self.ops[l..r] {
            [Op::Const(a)] => Some(a),
            _ => None,
        };
        let b = self.const_tail(r);
        let new = match (a, b) {
            (Some(a), Some(b)) => {
                self.ops.truncate(l);
                Op::Const(fold_binary(op, a, b))
            }
            (None, Some(b)) => {
                self.ops.truncate(r);
                match op {
                    BinOp::Add => Op::AddC(b),
                    BinOp::Sub => Op::AddC(-b),
                    BinOp::Mul => Op::MulC(b),
                    BinOp::Div => Op::DivC(b),
                    BinOp::Pow => const_pow_op(b),
                }
            }
            (Some(a), None) if op != BinOp::Pow => {
                self.ops.remove(l);
                match op {
                    BinOp::Add => Op::AddC(a),
                    BinOp::Sub => Op::RSubC(a),
                    BinOp::Mul => Op::MulC(a),
                    _ => Op::RDivC(a),
                }
            }
            _ => match op {
                BinOp::Add => Op::Add,
                BinOp::Sub => Op::Sub,
                BinOp::Mul => Op::Mul,
                BinOp::Div => Op::Div,
                BinOp::Pow => Op::Pow,
            },
        };
        self.ops.push(new);
    }

    /// Emits a unary instruction on `ops[start..]`, folding constants.
    fn emit_unary(&mut self, op: Op, start: usize) {
        if let Some(c) = self.const_tail(start) {
            self.ops[start] = Op::Const(fold_unary(op, c));
        } else {
            self.ops.push(op);
        }
    }

    fn expr(&mut self) -> Result<(), ExprError> {
        let l = self.ops.len();
        self.term()?;
        loop {
            let op = match self.tok {
                Tok::Plus => BinOp::Add,
                Tok::Minus => BinOp::Sub,
                _ => return Ok(()),
            };
            self.advance()?;
            let r = self.ops.len();
            self.term()?;
            self.emit_binary(op, l, r);
        }
    }

    fn term(&mut self) -> Result<(), ExprError> {
        let l = self.ops.len();
        self.unary()?;
        loop {
            let op = match self.tok {
                Tok::Star => BinOp::Mul,
                Tok::Slash => BinOp::Div,
                _ => return Ok(()),
            };
            self.advance()?;
            let r = self.ops.len();
            self.unary()?;
            self.emit_binary(op, l, r);
        }
    }

    fn unary(&mut self) -> Result<(), ExprError> {
        if self.depth >= MAX_DEPTH {
            return Err(ExprError::new(
                self.pos,
                format!("expression is nested too deeply (more than {MAX_DEPTH} levels)"),
            ));
        }
        self.depth += 1;
        let result = self.unary_inner();
        self.depth -= 1;
        result
    }

    fn unary_inner(&mut self) -> Result<(), ExprError> {
        match self.tok {
            Tok::Minus => {
                self.advance()?;
                let start = self.ops.len();
                self.unary()?;
                self.emit_unary(Op::Neg, start);
                Ok(())
            }
            Tok::Plus => {
                self.advance()?;
                self.unary()
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<(), ExprError> {
        let l = self.ops.len();
        self.primary()?;
        if self.tok == Tok::Caret {
            self.advance()?;
            let r = self.ops.len();
            self.unary()?;
            self.emit_binary(BinOp::Pow, l, r);
        }
        Ok(())
    }

    fn primary(&mut self) -> Result<(), ExprError> {
        let pos = self.pos;
        match std::mem::replace(&mut self.tok, Tok::End) {
            Tok::Num(v) => {
                self.ops.push(Op::Const(v));
                self.advance()
            }
            Tok::LParen => {
                self.advance()?;
                self.open.push(pos);
                self.expr()?;
                self.close_paren(pos, None)
            }
            Tok::Ident(name) => {
                self.advance()?;
                if self.tok == Tok::LParen {
                    self.call(&name, pos)
                } else {
                    self.name(&name, pos)
                }
            }
            other => {
                self.tok = other;
                Err(self.missing_operand())
            }
        }
    }

    /// The error for a token that cannot start an operand.
    fn missing_operand(&self) -> ExprError {
        let msg = match &self.tok {
            Tok::End => "missing operand at end of input".to_string(),
            Tok::RParen if self.open.is_empty() => "unmatched ')'".to_string(),
            t => format!("missing operand before {}", t.describe()),
        };
        ExprError::new(self.pos, msg)
    }

    /// Expects the ')' that closes the '(' at `open_pos` (of a call to `func`, if any).
    fn close_paren(&mut self, open_pos: usize, func: Option<&str>) -> Result<(), ExprError> {
        match &self.tok {
            Tok::RParen => {
                self.open.pop();
                self.advance()
            }
            Tok::End => Err(ExprError::new(open_pos, "unclosed '(': missing ')' before end of input")),
            Tok::Comma => Err(ExprError::new(
                self.pos,
                match func {
                    Some(f) => format!("function '{f}' takes exactly one argument"),
                    None => "unexpected ',' (only inside a function call)".to_string(),
                },
            )),
            t => {
                Err(ExprError::new(self.pos, format!("expected ')' or an operator, found {}", t.describe())))
            }
        }
    }

    /// `name(` … : a function call; `self.tok` is the '('.
    fn call(&mut self, name: &str, pos: usize) -> Result<(), ExprError> {
        let Some(func) = lookup_function(name) else {
            let msg = if BUILTIN_NAMES.contains(&name) || self.constants.iter().any(|(n, _)| n == name) {
                format!("'{}' is not a function (use '*' to multiply)", shown(name))
            } else {
                let mut msg = format!(
                    "unknown function '{}'; available functions: {}",
                    shown(name),
                    FUNCTIONS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
                );
                if let Some(s) = closest(name, FUNCTIONS.iter().map(|(n, _)| *n)) {
                    msg.push_str(&format!("; did you mean '{s}'?"));
                }
                msg
            };
            return Err(ExprError::new(pos, msg));
        };
        let open_pos = self.pos;
        self.advance()?;
        self.open.push(open_pos);
        if self.tok == Tok::RParen {
            return Err(ExprError::new(
                self.pos,
                format!("function '{name}' takes exactly one argument, got none"),
            ));
        }
        let start = self.ops.len();
        self.expr()?;
        self.close_paren(open_pos, Some(name))?;
        self.emit_unary(Op::Call(func), start);
        Ok(())
    }

    /// A name not followed by '(': `w`, a constant, or an error.
    fn name(&mut self, name: &str, pos: usize) -> Result<(), ExprError> {
        let value = match name {
            "w" => {
                self.ops.push(Op::Var);
                return Ok(());
            }
            "pi" => std::f64::consts::PI,
            "tau" => std::f64::consts::TAU,
            _ => match self.constants.iter().find(|(n, _)| n == name) {
                Some(&(_, v)) => v,
                None => return Err(self.unknown_name(name, pos)),
            },
        };
        self.ops.push(Op::Const(value));
        Ok(())
    }

    fn unknown_name(&self, name: &str, pos: usize) -> ExprError {
        if lookup_function(name).is_some() {
            return ExprError::new(
                pos,
                format!("function '{name}' needs parentheses around its argument: {name}(...)"),
            );
        }
        let allowed: Vec<&str> =
            BUILTIN_NAMES.iter().copied().chain(self.constants.iter().map(|(n, _)| n.as_str())).collect();
        let listed: Vec<String> = allowed.iter().map(|n| shown(n)).collect();
        let mut msg = format!("unknown name '{}'; allowed names are {}", shown(name), listed.join(", "));
        if let Some(s) = closest(name, allowed.iter().copied()) {
            msg.push_str(&format!("; did you mean '{s}'?"));
        } else if let Some(s) = closest(name, FUNCTIONS.iter().map(|(n, _)| *n)) {
            msg.push_str(&format!("; did you mean the function '{s}(...)'?"));
        }
        ExprError::new(pos, msg)
    }
}
