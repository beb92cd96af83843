//! Tests of the expression language: values and derivatives against closed forms and finite
//! differences, precedence, constant folding, stack sizes, and the error messages.

use super::parser::MAX_DEPTH;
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
    check("w^w", &[], |w| w.powf(w), |w| w.powf(w) * (w.ln() + 1.0), (1..=80).map(|i| 0.05 * f64::from(i)));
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
    assert_eq!(e.to_string(), "at position 0: unknown name 'zzz'; allowed names are w, pi, tau, alpha, b");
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
        "w w pi tau a b sin cos log exp ( ( ) ) + - * / ^ , . 1 2 0 9 e E _ x $ # ä  \t".chars().collect();
    let tokens = [
        "w", "pi", "a", "sin(", "cos(", "sqrt(", "(", ")", "+", "-", "*", "/", "^", "2", "1.5", "1e-3", ",",
        " ", "abs(", "w^w", "tan(", "3E+2", ".", "e",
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
