//! The lexer: splits the source into tokens ([`Tok`]), each with its character position, and
//! reports malformed numbers and stray characters.

use super::ExprError;

/// A lexical token.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Tok {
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
    /// The token as an error message names it.
    pub(super) fn describe(&self) -> String {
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

/// The characters of the source and how far they have been lexed.
pub(super) struct Lexer {
    chars: Vec<char>,
    /// Next character to lex.
    next: usize,
}

impl Lexer {
    pub(super) fn new(src: &str) -> Lexer {
        Lexer { chars: src.chars().collect(), next: 0 }
    }

    /// True when the source is empty or all whitespace.
    pub(super) fn is_blank(&self) -> bool {
        self.chars.iter().all(|c| c.is_whitespace())
    }

    /// Lexes the next token: the token and its character position ([`Tok::End`] at the end).
    pub(super) fn next_token(&mut self) -> Result<(Tok, usize), ExprError> {
        while self.next < self.chars.len() && self.chars[self.next].is_whitespace() {
            self.next += 1;
        }
        let pos = self.next;
        let Some(&c) = self.chars.get(self.next) else {
            return Ok((Tok::End, pos));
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
            return Ok((t, pos));
        }
        if c.is_ascii_digit() || c == '.' {
            return Ok((Tok::Num(self.lex_number()?), pos));
        }
        if c.is_ascii_alphabetic() || c == '_' {
            let start = self.next;
            while self.next < self.chars.len()
                && (self.chars[self.next].is_ascii_alphanumeric() || self.chars[self.next] == '_')
            {
                self.next += 1;
            }
            return Ok((Tok::Ident(self.chars[start..self.next].iter().collect()), pos));
        }
        Err(ExprError::new(pos, format!("unexpected character '{c}'")))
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
}
