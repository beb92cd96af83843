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

use std::fmt;

use super::dual::Dual;

/// Deepest allowed nesting of parentheses, calls, unary signs and powers.
const MAX_DEPTH: usize = 256;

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

/// A one-argument function of the expression language.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Func {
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

/// Function names as written in expressions (`log` and `ln` are synonyms).
const FUNCTIONS: &[(&str, Func)] = &[
    ("sin", Func::Sin),
    ("cos", Func::Cos),
    ("tan", Func::Tan),
    ("exp", Func::Exp),
    ("log", Func::Ln),
    ("ln", Func::Ln),
    ("sqrt", Func::Sqrt),
    ("abs", Func::Abs),
    ("asin", Func::Asin),
    ("acos", Func::Acos),
    ("atan", Func::Atan),
    ("sinh", Func::Sinh),
    ("cosh", Func::Cosh),
    ("tanh", Func::Tanh),
];

/// Built-in names that are not functions.
const BUILTIN_NAMES: &[&str] = &["w", "pi", "tau"];

fn lookup_function(name: &str) -> Option<Func> {
    FUNCTIONS.iter().find(|(n, _)| *n == name).map(|&(_, f)| f)
}

/// One instruction of the postfix program.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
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

/// The number type the evaluator runs on: implemented for `f64` (values) and [`Dual`]
/// (values and derivatives), so both share the one evaluator and constant folding.
trait Scalar:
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
fn exec<T: Scalar>(ops: &[Op], w: T, stack: &mut [T]) -> T {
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
fn stack_depth(ops: &[Op]) -> usize {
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

/// The binary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
}

/// Power with a constant exponent: integer-valued exponents use `powi` (exact for negative
/// bases), the others `powf`.
fn const_pow_op(c: f64) -> Op {
    if c.fract() == 0.0 && c.abs() <= f64::from(i32::MAX) {
        Op::PowI(c as i32)
    } else {
        Op::PowF(c)
    }
}

/// Applies a unary instruction to a constant, with the same code the evaluator runs.
fn fold_unary(op: Op, c: f64) -> f64 {
    exec(&[Op::Const(c), op], 0.0, &mut [0.0])
}

/// Applies a binary operator to two constants, with the same code the evaluator runs.
fn fold_binary(op: BinOp, a: f64, b: f64) -> f64 {
    match op {
        BinOp::Add => a + b,
        BinOp::Sub => a - b,
        BinOp::Mul => a * b,
        BinOp::Div => a / b,
        BinOp::Pow => fold_unary(const_pow_op(b), a),
    }
}

fn check_constants(constants: &[(String, f64)]) -> Result<(), ExprError> {
    for (i, (full, value)) in constants.iter().enumerate() {
        let name = &shown(full);
        if !is_identifier(full) {
            return Err(ExprError::new(
                0,
                format!(
                    "invalid constant name '{name}': names must start with a letter or '_' \
                     and contain only ASCII letters, digits and '_'"
                ),
            ));
        }
        if full == "w" {
            return Err(ExprError::new(0, "invalid constant name 'w': 'w' is the path variable"));
        }
        if BUILTIN_NAMES.contains(&full.as_str()) {
            return Err(ExprError::new(
                0,
                format!("invalid constant name '{name}': '{name}' is a built-in constant"),
            ));
        }
        if lookup_function(full).is_some() {
            return Err(ExprError::new(0, format!("invalid constant name '{name}': '{name}' is a function")));
        }
        if !value.is_finite() {
            return Err(ExprError::new(0, format!("constant '{name}' must be a finite number, got {value}")));
        }
        if constants[..i].iter().any(|(n, _)| n == full) {
            return Err(ExprError::new(0, format!("constant '{name}' is defined more than once")));
        }
    }
    Ok(())
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    match chars.next() {
        Some(c) if c.is_ascii_alphabetic() || c == '_' => {}
        _ => return false,
    }
    chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Levenshtein distance between two short strings.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, ca) in a.chars().enumerate() {
        cur[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// Names longer than this are not typos of anything: no suggestion is looked for (the edit
/// distance costs the product of the lengths), and messages show them cut (see [`shown`]).
const NAME_SHOWN: usize = 40;

/// `name` as a message shows it: whole when short, else its start and its length.
fn shown(name: &str) -> String {
    let count = name.chars().count();
    if count <= NAME_SHOWN {
        name.to_string()
    } else {
        format!("{}... ({count} characters)", name.chars().take(NAME_SHOWN - 8).collect::<String>())
    }
}

/// The closest candidate to `name`, if it is close enough to be a plausible typo.
fn closest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    let count = name.chars().count();
    let limit = match count {
        0..=1 => 0,
        2..=4 => 1,
        5..=NAME_SHOWN => 2,
        _ => return None,
    };
    candidates
        // Lengths further apart than the limit cannot be within it.
        .filter(|c| c.chars().count().abs_diff(count) <= limit)
        .map(|c| (edit_distance(name, c), c))
        .filter(|&(d, _)| (1..=limit).contains(&d))
        .min_by_key(|&(d, _)| d)
        .map(|(_, c)| c)
}

/// A lexical token.
#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Plus,
    Minus,
    Star,
    Slash,
    Caret,
    LParen,
    RParen,
    Comma,
    End,
}

impl Tok {
    fn describe(&self) -> String {
        match self {
            Tok::Num(_) => "a number".to_string(),
            Tok::Ident(n) => format!("'{n}'"),
            Tok::Plus => "'+'".to_string(),
            Tok::Minus => "'-'".to_string(),
            Tok::Star => "'*'".to_string(),
            Tok::Slash => "'/'".to_string(),
            Tok::Caret => "'^'".to_string(),
            Tok::LParen => "'('".to_string(),
            Tok::RParen => "')'".to_string(),
            Tok::Comma => "','".to_string(),
            Tok::End => "end of input".to_string(),
        }
    }
}

/// Recursive-descent parser that emits the postfix program as it goes, folding constants.
///
/// Invariant: each parsed sub-expression occupies a contiguous tail `ops[start..]`, and it is
/// w-free exactly when that tail is a single `Op::Const`.
struct Parser<'a> {
    chars: Vec<char>,
    /// Next character to lex.
    next: usize,
    /// Current token and its character position.
    tok: Tok,
    pos: usize,
    constants: &'a [(String, f64)],
    ops: Vec<Op>,
    depth: usize,
    /// Positions of the currently open parentheses.
    open: Vec<usize>,
}

impl<'a> Parser<'a> {
    fn new(src: &str, constants: &'a [(String, f64)]) -> Parser<'a> {
        Parser {
            chars: src.chars().collect(),
            next: 0,
            tok: Tok::End,
            pos: 0,
            constants,
            ops: Vec::new(),
            depth: 0,
            open: Vec::new(),
        }
    }

    fn parse_all(&mut self) -> Result<(), ExprError> {
        if self.chars.iter().all(|c| c.is_whitespace()) {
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
        while self.next < self.chars.len() && self.chars[self.next].is_whitespace() {
            self.next += 1;
        }
        self.pos = self.next;
        let Some(&c) = self.chars.get(self.next) else {
            self.tok = Tok::End;
            return Ok(());
        };
        let single = match c {
            '+' => Some(Tok::Plus),
            '-' => Some(Tok::Minus),
            '*' => Some(Tok::Star),
            '/' => Some(Tok::Slash),
            '^' => Some(Tok::Caret),
            '(' => Some(Tok::LParen),
            ')' => Some(Tok::RParen),
            ',' => Some(Tok::Comma),
            _ => None,
        };
        if let Some(t) = single {
            self.next += 1;
            self.tok = t;
            return Ok(());
        }
        if c.is_ascii_digit() || c == '.' {
            self.tok = Tok::Num(self.lex_number()?);
            return Ok(());
        }
        if c.is_ascii_alphabetic() || c == '_' {
            let start = self.next;
            while self.next < self.chars.len()
                && (self.chars[self.next].is_ascii_alphanumeric() || self.chars[self.next] == '_')
            {
                self.next += 1;
            }
            self.tok = Tok::Ident(self.chars[start..self.next].iter().collect());
            return Ok(());
        }
        Err(ExprError::new(self.pos, format!("unexpected character '{c}'")))
    }

    fn digits(&mut self) -> usize {
        let start = self.next;
        while self.next < self.chars.len() && self.chars[self.next].is_ascii_digit() {
            self.next += 1;
        }
        self.next - start
    }

    fn lex_number(&mut self) -> Result<f64, ExprError> {
        let start = self.next;
        let mut mantissa = self.digits();
        if self.chars.get(self.next) == Some(&'.') {
            self.next += 1;
            mantissa += self.digits();
        }
        let mut problem = None;
        if mantissa == 0 {
            problem = Some("no digits");
        } else if matches!(self.chars.get(self.next), Some('e' | 'E')) {
            self.next += 1;
            if matches!(self.chars.get(self.next), Some('+' | '-')) {
                self.next += 1;
            }
            if self.digits() == 0 {
                problem = Some("the exponent has no digits");
            }
        }
        // A number must not run straight into another number, a '.' or a name.
        let glued = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '.';
        if problem.is_none() && self.chars.get(self.next).is_some_and(|&c| glued(c)) {
            problem = Some(if self.chars[self.next] == '.' {
                "more than one '.'"
            } else {
                "it runs into a name (use '*' to multiply)"
            });
        }
        if let Some(why) = problem {
            while self.next < self.chars.len() && glued(self.chars[self.next]) {
                self.next += 1;
            }
            let text: String = self.chars[start..self.next].iter().collect();
            return Err(ExprError::new(start, format!("malformed number '{text}': {why}")));
        }
        let text: String = self.chars[start..self.next].iter().collect();
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(ExprError::new(start, format!("number '{text}' is too large"))),
            Err(_) => Err(ExprError::new(start, format!("malformed number '{text}'"))),
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_unknown_names_are_rejected_fast_with_a_short_message() {
        // 40,000-character names: the edit distance between two of them would cost 1.6e9 steps.
        let long = "a".repeat(40_000);
        let constants = vec![(long.clone(), 1.0)];
        let start = std::time::Instant::now();
        let e = Expr::parse(&format!("{long}b * w"), &constants).unwrap_err();
        assert!(start.elapsed().as_secs_f64() < 5.0);
        assert!(e.message.len() < 400, "{}", e.message.len());
        assert!(e.message.contains("(40001 characters)"), "{}", e.message);
        assert!(e.message.contains("(40000 characters)"), "{}", e.message);
        let e = Expr::parse("w", &[(format!("{long}!"), 1.0)]).unwrap_err();
        assert!(e.message.len() < 400 && e.message.contains("40001 characters"), "{}", e.message);
        // Short typos still get their suggestion.
        let e = Expr::parse("alpah * w", &[("alpha".into(), 1.0)]).unwrap_err();
        assert!(e.message.contains("did you mean 'alpha'?"), "{}", e.message);
    }
    use std::f64::consts::{PI, TAU};

    fn consts(list: &[(&str, f64)]) -> Vec<(String, f64)> {
        list.iter().map(|&(n, v)| (n.to_string(), v)).collect()
    }

    fn parse(src: &str) -> Expr {
        Expr::parse(src, &[]).unwrap_or_else(|e| panic!("{src:?}: {e}"))
    }

    fn err(src: &str, constants: &[(&str, f64)]) -> ExprError {
        match Expr::parse(src, &consts(constants)) {
            Ok(e) => panic!("{src:?} parsed to {e:?}"),
            Err(e) => e,
        }
    }

    /// Sample points in [-4, 4], avoiding exact special values.
    fn ws() -> impl Iterator<Item = f64> {
        (0..=160).map(|i| -4.0 + 0.05 * f64::from(i) + 1e-3)
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
    }

    fn fd(e: &Expr, w: f64) -> f64 {
        let h = 1e-5 * w.abs().clamp(1e-3, 1.0);
        (e.eval(w + h) - e.eval(w - h)) / (2.0 * h)
    }

    /// Checks value (and the dual value) against `f` and the derivative against `df` and a
    /// central finite difference, at every `w` where `f` is finite.
    fn check(
        src: &str,
        c: &[(&str, f64)],
        f: impl Fn(f64) -> f64,
        df: impl Fn(f64) -> f64,
        points: impl Iterator<Item = f64>,
    ) {
        let e = Expr::parse(src, &consts(c)).unwrap_or_else(|e| panic!("{src:?}: {e}"));
        let mut n = 0;
        for w in points {
            let want = f(w);
            if !want.is_finite() {
                continue;
            }
            n += 1;
            let got = e.eval(w);
            assert!(close(got, want, 1e-13), "{src} at {w}: {got} vs {want}");
            let (v, d) = e.eval_dual(w);
            assert!(close(v, got, 1e-15), "{src} at {w}: dual value {v} vs {got}");
            let hand = df(w);
            assert!(close(d, hand, 1e-12), "{src} at {w}: d {d} vs hand {hand}");
            let num = fd(&e, w);
            assert!(close(d, num, 1e-6), "{src} at {w}: d {d} vs fd {num}");
        }
        assert!(n > 10, "{src}: too few finite sample points");
    }

    #[test]
    fn figure_eight() {
        let (a, b) = (2.0, 0.5);
        check(
            "a*cos(w)/(1 + b*sin(w)^2)",
            &[("a", a), ("b", b)],
            |w| a * w.cos() / (1.0 + b * w.sin() * w.sin()),
            |w| {
                let (s, c) = w.sin_cos();
                let q = 1.0 + b * s * s;
                (-a * s * q - a * c * 2.0 * b * s * c) / (q * q)
            },
            ws(),
        );
        check(
            "a*sin(w)*cos(w)/(1+b*sin(w)^2)",
            &[("a", a), ("b", b)],
            |w| a * w.sin() * w.cos() / (1.0 + b * w.sin().powi(2)),
            |w| {
                let (s, c) = w.sin_cos();
                let q = 1.0 + b * s * s;
                let num = a * s * c;
                (a * (c * c - s * s) * q - num * 2.0 * b * s * c) / (q * q)
            },
            ws(),
        );
    }

    #[test]
    fn ellipse_and_friends() {
        check(
            "rx * cos(w) + cx",
            &[("rx", 3.0), ("cx", -1.0)],
            |w| 3.0 * w.cos() - 1.0,
            |w| -3.0 * w.sin(),
            ws(),
        );
        check("ry*sin(w)", &[("ry", 1.5)], |w| 1.5 * w.sin(), |w| 1.5 * w.cos(), ws());
        check("exp(-w^2)", &[], |w| (-w * w).exp(), |w| -2.0 * w * (-w * w).exp(), ws());
        check(
            "sqrt(abs(w))+log(2+cos(w))",
            &[],
            |w| w.abs().sqrt() + (2.0 + w.cos()).ln(),
            |w| w.signum() / (2.0 * w.abs().sqrt()) - w.sin() / (2.0 + w.cos()),
            ws(),
        );
        check("tan(w/3)", &[], |w| (w / 3.0).tan(), |w| (1.0 + (w / 3.0).tan().powi(2)) / 3.0, ws());
        check(
            "w^w",
            &[],
            |w| w.powf(w),
            |w| w.powf(w) * (w.ln() + 1.0),
            (1..=80).map(|i| 0.05 * f64::from(i)),
        );
        check("(w-3)^2", &[], |w| (w - 3.0) * (w - 3.0), |w| 2.0 * (w - 3.0), ws());
        check(
            "(w - 1)^3 - 2/(w^2+1) + 2^w + w^1.5",
            &[],
            |w| (w - 1.0).powi(3) - 2.0 / (w * w + 1.0) + 2f64.powf(w) + w.powf(1.5),
            |w| {
                3.0 * (w - 1.0).powi(2)
                    + 4.0 * w / (w * w + 1.0).powi(2)
                    + 2f64.powf(w) * 2f64.ln()
                    + 1.5 * w.sqrt()
            },
            (1..=80).map(|i| 0.05 * f64::from(i)),
        );
        check(
            "asin(w/5) + acos(w/5)*2 + atan(w) + sinh(w) - cosh(w/2) + tanh(3*w) + ln(w^2+1)",
            &[],
            |w| {
                (w / 5.0).asin() + (w / 5.0).acos() * 2.0 + w.atan() + w.sinh() - (w / 2.0).cosh()
                    + (3.0 * w).tanh()
                    + (w * w + 1.0).ln()
            },
            |w| {
                let r = (1.0 - w * w / 25.0).sqrt();
                1.0 / (5.0 * r) - 2.0 / (5.0 * r) + 1.0 / (1.0 + w * w) + w.cosh() - (w / 2.0).sinh() / 2.0
                    + 3.0 * (1.0 - (3.0 * w).tanh().powi(2))
                    + 2.0 * w / (w * w + 1.0)
            },
            ws(),
        );
        check("-w^2", &[], |w| -(w * w), |w| -2.0 * w, ws());
        check(
            "1/w - 3/(2*w) + -+-w",
            &[],
            |w| 1.0 / w - 3.0 / (2.0 * w) + w,
            |w| -1.0 / (w * w) + 1.5 / (w * w) + 1.0,
            ws(),
        );
        check("2^-w", &[], |w| 2f64.powf(-w), |w| -(2f64.powf(-w)) * 2f64.ln(), ws());
        check("w^(0*w + 2)", &[], |w| w * w, |w| 2.0 * w, ws());
    }

    #[test]
    fn precedence_and_associativity() {
        let cases: &[(&str, f64)] = &[
            ("2^3^2", 512.0),
            ("-2^2", -4.0),
            ("(-2)^2", 4.0),
            ("2^-1", 0.5),
            ("1 - 2 - 3", -4.0),
            ("12 / 3 / 2", 2.0),
            ("2 + 3 * 4", 14.0),
            ("2 * 3 ^ 2", 18.0),
            ("-3 * -2", 6.0),
            ("+5", 5.0),
            ("--5", 5.0),
            ("1.5 + .5 + 2. + 1e-3 + 3E+2 + 2e1", 324.001),
            ("(((1)))", 1.0),
            ("2*pi", TAU),
            ("tau/2", PI),
            ("(-8)^(1/3)", f64::NAN),
        ];
        for &(src, want) in cases {
            let e = parse(src);
            assert!(e.is_constant(), "{src}");
            let got = e.eval(0.7);
            if want.is_nan() {
                assert!(got.is_nan(), "{src}: {got}");
            } else {
                assert!(close(got, want, 1e-15), "{src}: {got} vs {want}");
            }
            assert_eq!(e.eval_dual(3.0).1, 0.0, "{src}");
        }
        // w-dependent versions of the same rules.
        let e = parse("w^3^2");
        assert_eq!(e.eval(2.0), 512.0);
        let e = parse("-w^2");
        assert_eq!(e.eval(3.0), -9.0);
        assert_eq!(e.eval_dual(3.0), (-9.0, -6.0));
        let e = parse("w - 2 - w");
        assert_eq!(e.eval(5.0), -2.0);
        let e = parse("w / 2 / w");
        assert_eq!(e.eval(5.0), 0.5);
        let e = parse("2^w^2");
        assert_eq!(e.eval(2.0), 16.0);
    }

    #[test]
    fn constant_folding() {
        let c = consts(&[("a", 1.25), ("b", -0.5)]);
        let e = Expr::parse("2*pi*a", &c).unwrap();
        assert!(e.is_constant());
        assert_eq!(e.ops, vec![Op::Const(2.0 * PI * 1.25)]);
        assert_eq!(e.eval(123.0), 2.0 * PI * 1.25);
        assert_eq!(e.eval_dual(123.0), (2.0 * PI * 1.25, 0.0));
        assert_eq!(e.max_depth, 1);

        let e = Expr::parse("sin(a)^2 + cos(a)^2 + exp(b) - sqrt(abs(b)) / tau", &c).unwrap();
        assert!(e.is_constant());
        let want = 1.25f64.sin().powi(2) + 1.25f64.cos().powi(2) + (-0.5f64).exp() - 0.5f64.sqrt() / TAU;
        assert_eq!(e.eval(0.0), want);

        // Folded sub-expressions inside a w-dependent expression.
        let e = Expr::parse("w * (2*pi*a) + (3 - 1)^2 * w", &c).unwrap();
        assert!(!e.is_constant());
        assert_eq!(e.ops, vec![Op::Var, Op::MulC(2.0 * PI * 1.25), Op::Var, Op::MulC(4.0), Op::Add]);
        for w in ws() {
            assert_eq!(e.eval(w), w * (2.0 * PI * 1.25) + 4.0 * w);
            assert_eq!(e.eval_dual(w).1, 2.0 * PI * 1.25 + 4.0);
        }
        // `0*w` depends on w syntactically, so it is not folded.
        assert!(!parse("0*w").is_constant());
        assert!(!parse("w").is_constant());
        assert!(parse("log(-1)").is_constant());
        assert!(parse("log(-1)").eval(0.0).is_nan());
        // Constant exponents: integers use powi, others powf; w-dependent ones the general pow.
        assert_eq!(parse("w^2").ops, vec![Op::Var, Op::PowI(2)]);
        assert_eq!(parse("w^-1").ops, vec![Op::Var, Op::PowI(-1)]);
        assert_eq!(parse("w^0.5").ops, vec![Op::Var, Op::PowF(0.5)]);
        assert_eq!(parse("2^w").ops, vec![Op::Const(2.0), Op::Var, Op::Pow]);
        assert_eq!(parse("1 - w").ops, vec![Op::Var, Op::RSubC(1.0)]);
        assert_eq!(parse("1 / w").ops, vec![Op::Var, Op::RDivC(1.0)]);
        assert_eq!(parse("w - 1").ops, vec![Op::Var, Op::AddC(-1.0)]);
        assert_eq!(parse("w / 4").ops, vec![Op::Var, Op::DivC(4.0)]);
        // Negative bases with integer exponents are fine.
        assert_eq!(parse("(w-3)^3").eval_dual(1.0), (-8.0, 12.0));
        assert!(parse("w^0.5").eval(-1.0).is_nan());
        assert!(parse("sqrt(w)").eval(-1.0).is_nan());
    }

    #[test]
    fn deep_stacks_use_the_vec_fallback() {
        // Right-nested sums need one stack slot per level.
        let n = 100;
        let mut src = String::new();
        for _ in 0..n {
            src.push_str("w+(");
        }
        src.push('w');
        for _ in 0..n {
            src.push(')');
        }
        let e = parse(&src);
        assert!(e.max_depth > INLINE_STACK);
        assert_eq!(e.eval(1.5), 1.5 * f64::from(n + 1));
        assert_eq!(e.eval_dual(1.5), (1.5 * f64::from(n + 1), f64::from(n + 1)));
        // Long flat chains stay shallow.
        let src = vec!["w"; 5000].join(" * 1 + ");
        let e = parse(&src);
        assert_eq!(e.max_depth, 2);
        assert_eq!(e.eval(2.0), 10000.0);
        assert_eq!(e.eval_dual(2.0).1, 5000.0);
    }

    #[test]
    fn nesting_limit() {
        let ok = format!("{}w{}", "(".repeat(200), ")".repeat(200));
        assert_eq!(parse(&ok).eval(2.5), 2.5);
        let deep = format!("{}w{}", "(".repeat(10_000), ")".repeat(10_000));
        let e = err(&deep, &[]);
        assert!(e.message.contains("nested too deeply"), "{e}");
        assert_eq!(e.position, MAX_DEPTH);
        let e = err(&"-".repeat(10_000), &[]);
        assert!(e.message.contains("nested too deeply"), "{e}");
        let e = err(&"sin(".repeat(10_000), &[]);
        assert!(e.message.contains("nested too deeply"), "{e}");
        let e = err(&"w^".repeat(10_000), &[]);
        assert!(e.message.contains("nested too deeply"), "{e}");
    }

    #[test]
    fn error_positions() {
        let ab = &[("alpha", 1.0), ("b", 2.0)];
        let cases: &[(&str, usize, &str)] = &[
            ("", 0, "empty expression"),
            ("   ", 0, "empty expression"),
            ("w + $", 4, "unexpected character '$'"),
            ("#w", 0, "unexpected character '#'"),
            ("2 * é", 4, "unexpected character 'é'"),
            ("é + $", 0, "unexpected character 'é'"),
            ("w + foo", 4, "unknown name 'foo'"),
            ("sin(w) * alpah", 9, "did you mean 'alpha'?"),
            ("pie", 0, "did you mean 'pi'?"),
            ("1 + foo(w)", 4, "unknown function 'foo'"),
            ("sine(w)", 0, "did you mean 'sin'?"),
            ("alpha(w)", 0, "'alpha' is not a function"),
            ("w(2)", 0, "'w' is not a function"),
            ("sin w", 0, "function 'sin' needs parentheses"),
            ("2*cos", 2, "function 'cos' needs parentheses"),
            ("sin(w, 2)", 5, "takes exactly one argument"),
            ("sin()", 4, "takes exactly one argument, got none"),
            ("(w + 1", 0, "unclosed '('"),
            ("2 * (w + (1)", 4, "unclosed '('"),
            ("sin(w", 3, "unclosed '('"),
            ("w + 1)", 5, "unmatched ')'"),
            (")", 0, "unmatched ')'"),
            ("(w))", 3, "unmatched ')'"),
            ("()", 1, "missing operand before ')'"),
            ("(w w)", 3, "expected ')' or an operator, found 'w'"),
            ("(w, 2)", 2, "unexpected ','"),
            ("w w", 2, "unexpected 'w' after a complete expression"),
            ("2 (w)", 2, "unexpected '(' after a complete expression"),
            ("w +", 3, "missing operand at end of input"),
            ("* w", 0, "missing operand before '*'"),
            ("w * / 2", 4, "missing operand before '/'"),
            ("w ^ ^ 2", 4, "missing operand before '^'"),
            ("w -", 3, "missing operand at end of input"),
            ("1e", 0, "malformed number '1e'"),
            ("w + 1e+", 4, "malformed number '1e+'"),
            ("1.2.3", 0, "malformed number '1.2.3'"),
            ("w*2w", 2, "malformed number '2w'"),
            ("3 + .", 4, "malformed number '.'"),
            ("1e999", 0, "too large"),
        ];
        for &(src, pos, msg) in cases {
            let e = err(src, ab);
            assert_eq!(e.position, pos, "{src:?}: {e}");
            assert!(e.message.contains(msg), "{src:?}: {e}");
        }
        // The unknown-name message lists what is allowed.
        let e = err("zzz", ab);
        assert_eq!(e.message, "unknown name 'zzz'; allowed names are w, pi, tau, alpha, b");
        assert_eq!(
            e.to_string(),
            "at position 0: unknown name 'zzz'; allowed names are w, pi, tau, alpha, b"
        );
        // Positions count characters, not bytes.
        let e = err("ä", &[]);
        assert_eq!(e.position, 0);
        let e = err("(w + 1) * äb", &[]);
        assert_eq!(e.position, 10);
    }

    #[test]
    fn bad_constants() {
        let cases: &[(&str, f64, &str)] = &[
            ("w", 1.0, "path variable"),
            ("pi", 1.0, "built-in"),
            ("tau", 1.0, "built-in"),
            ("sin", 1.0, "is a function"),
            ("ln", 1.0, "is a function"),
            ("", 1.0, "invalid constant name"),
            ("2a", 1.0, "invalid constant name"),
            ("a-b", 1.0, "invalid constant name"),
            ("ä", 1.0, "invalid constant name"),
            ("a", f64::NAN, "finite"),
            ("a", f64::INFINITY, "finite"),
        ];
        for &(name, value, msg) in cases {
            let e = err("w", &[(name, value)]);
            assert_eq!(e.position, 0, "{name}");
            assert!(e.message.contains(msg), "{name}: {e}");
        }
        let e = err("w", &[("a", 1.0), ("a", 2.0)]);
        assert!(e.message.contains("more than once"), "{e}");
        let ok = Expr::parse("_x1 * w + e", &consts(&[("_x1", 2.0), ("e", 1.0)])).unwrap();
        assert_eq!(ok.eval(3.0), 7.0);
    }

    /// Tiny deterministic PRNG (xorshift64*).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        fn below(&mut self, n: usize) -> usize {
            (self.next() % n as u64) as usize
        }
    }

    fn exercise(src: &str, c: &[(String, f64)]) {
        if let Ok(e) = Expr::parse(src, c) {
            for w in [-1.5, 0.0, 0.5, 2.0] {
                let v = e.eval(w);
                let (dv, _) = e.eval_dual(w);
                assert!(v.to_bits() == dv.to_bits() || (v.is_nan() && dv.is_nan()));
            }
        }
    }

    #[test]
    fn garbage_never_panics() {
        let c = consts(&[("a", 2.0), ("b", 0.5)]);
        let alphabet: Vec<char> =
            "w w pi tau a b sin cos log exp ( ( ) ) + - * / ^ , . 1 2 0 9 e E _ x $ # ä  \t"
                .chars()
                .collect();
        let tokens = [
            "w", "pi", "a", "sin(", "cos(", "sqrt(", "(", ")", "+", "-", "*", "/", "^", "2", "1.5", "1e-3",
            ",", " ", "abs(", "w^w", "tan(", "3E+2", ".", "e",
        ];
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        for _ in 0..3000 {
            let len = rng.below(24);
            let src: String = (0..len).map(|_| alphabet[rng.below(alphabet.len())]).collect();
            exercise(&src, &c);
            let len = rng.below(16);
            let src: String = (0..len).map(|_| tokens[rng.below(tokens.len())]).collect();
            exercise(&src, &c);
        }
        let valid = [
            "a*cos(w)/(1 + b*sin(w)^2)",
            "sqrt(abs(w))+log(2+cos(w))",
            "-2^-w^2 * (1.5e-3 + tau) / ln(3)",
            "asin(w/5)*acos(.5)+atan(2.)-sinh(w)*cosh(w)^tanh(w)",
        ];
        for src in valid {
            Expr::parse(src, &c).unwrap();
            let chars: Vec<char> = src.chars().collect();
            for i in 0..=chars.len() {
                let prefix: String = chars[..i].iter().collect();
                let suffix: String = chars[i..].iter().collect();
                exercise(&prefix, &c);
                exercise(&suffix, &c);
            }
        }
    }
}
