//! The core's error type: everything a user can cause comes back as a `CoreError`.

/// What went wrong, naming the scenario field (dotted, as in the TOML file) it came from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoreError {
    /// A value out of its allowed range, of the wrong shape or not finite.
    #[error("{field}: {message}")]
    Invalid {
        /// The scenario field, e.g. `control.k` or `path.radius`.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// An expression that does not parse; `position` is the 0-based character offset.
    #[error("{field}: syntax error at position {position}: {message}")]
    Parse {
        /// The scenario field holding the expression, e.g. `path.x`.
        field: String,
        /// 0-based character offset of the offending token.
        position: usize,
        /// What the parser expected or found.
        message: String,
    },
    /// The state stopped being finite during a run (a path expression outside its domain,
    /// an unstable step); the run stops instead of carrying NaN on.
    #[error("state became non-finite at step {step} (robot {robot}): {hint}")]
    NonFinite {
        /// The step whose result was not finite.
        step: u64,
        /// The first robot with a non-finite value.
        robot: usize,
        /// Likely causes.
        hint: String,
    },
}

/// Result alias for the core.
pub type CoreResult<T> = Result<T, CoreError>;

impl CoreError {
    /// Shorthand for [`CoreError::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        CoreError::Invalid { field: field.into(), message: message.into() }
    }
}

/// Checks that `v` is finite, naming `field` otherwise.
pub fn finite(field: &str, v: f64) -> CoreResult<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(CoreError::invalid(field, format!("must be a finite number, got {v}")))
    }
}

/// Checks that `v` is finite and strictly positive.
pub fn positive(field: &str, v: f64) -> CoreResult<f64> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(CoreError::invalid(field, format!("must be > 0, got {v}")))
    }
}

/// Checks that `v` is finite and not negative.
pub fn non_negative(field: &str, v: f64) -> CoreResult<f64> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(CoreError::invalid(field, format!("must be >= 0, got {v}")))
    }
}
