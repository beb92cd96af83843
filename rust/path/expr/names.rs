//! The names of the expression language: the functions, the built-in constants, and the
//! user's named constants (checked once per parse), with the typo suggestions and the
//! shortening of long names that the error messages use.

use super::program::Func;
use super::ExprError;

/// Function names as written in expressions (`log` and `ln` are synonyms).
pub(super) const FUNCTIONS: &[(&str, Func)] = &[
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
pub(super) const BUILTIN_NAMES: &[&str] = &["w", "pi", "tau"];

pub(super) fn lookup_function(name: &str) -> Option<Func> {
    FUNCTIONS.iter().find(|(n, _)| *n == name).map(|&(_, f)| f)
}

pub(super) fn check_constants(constants: &[(String, f64)]) -> Result<(), ExprError> {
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
pub(super) fn shown(name: &str) -> String {
    let count = name.chars().count();
    if count <= NAME_SHOWN {
        name.to_string()
    } else {
        format!("{}... ({count} characters)", name.chars().take(NAME_SHOWN - 8).collect::<String>())
    }
}

/// The closest candidate to `name`, if it is close enough to be a plausible typo.
pub(super) fn closest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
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
