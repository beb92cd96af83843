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
    /// The state stayed finite but left any sensible scale (an unstable step growing without
    /// bound); the run stops as for a non-finite state.
    #[error(
        "{prefix}state diverged by step {step}: robot {robot} is {error:.3e} m from the path, more \
         than {limit:.3e} m (10^6 times the start's scale): the step is unstable (reduce dt or \
         the gains k, or use integrator = 'rk4')",
        prefix = rollout.map_or(String::new(), |k| format!("rollout {k}: "))
    )]
    Diverged {
        /// The rollout of a batch, if any.
        rollout: Option<usize>,
        /// The step reached.
        step: u64,
        /// The robot farthest from the path.
        robot: usize,
        /// Its distance from the path, m.
        error: f64,
        /// The limit, m.
        limit: f64,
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

/// `v` as a message shows it: six significant digits, like C's `%g` (`1e+308`, not 309
/// digits; `0.35`, not `0.35000000000000003`).
pub fn num(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let exp = v.abs().log10().floor() as i32;
    let trim = |s: String| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if !(-4..6).contains(&exp) {
        let s = format!("{v:.5e}");
        let (mantissa, e) = s.split_once('e').unwrap_or((&s, "0"));
        let e: i32 = e.parse().unwrap_or(0);
        format!("{}e{}{:02}", trim(mantissa.to_string()), if e < 0 { '-' } else { '+' }, e.abs())
    } else {
        trim(format!("{v:.*}", (5 - exp).max(0) as usize))
    }
}

/// Checks that `v` is finite, naming `field` otherwise.
pub fn finite(field: &str, v: f64) -> CoreResult<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(CoreError::invalid(field, format!("must be a finite number, got {}", num(v))))
    }
}

/// Checks that `v` is finite and strictly positive.
pub fn positive(field: &str, v: f64) -> CoreResult<f64> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(CoreError::invalid(field, format!("must be > 0, got {}", num(v))))
    }
}

/// Checks that `v` is finite and not negative.
pub fn non_negative(field: &str, v: f64) -> CoreResult<f64> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(CoreError::invalid(field, format!("must be >= 0, got {}", num(v))))
    }
}

/// The memory this process may use, in bytes, if known: the machine's physical memory
/// (`MemTotal` in /proc/meminfo), or less where a cgroup (`memory.max`) or the address-space
/// limit (`RLIMIT_AS`, as `ulimit -v` sets) allows less.
pub fn physical_memory() -> Option<u64> {
    static MEM: std::sync::OnceLock<Option<u64>> = std::sync::OnceLock::new();
    *MEM.get_or_init(|| {
        let total = (|| {
            let info = std::fs::read_to_string("/proc/meminfo").ok()?;
            let line = info.lines().find(|l| l.starts_with("MemTotal:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            kib.checked_mul(1024)
        })();
        let cgroup =
            std::fs::read_to_string("/sys/fs/cgroup/memory.max").ok().and_then(|s| s.trim().parse().ok());
        [total, cgroup, address_space_limit()].into_iter().flatten().min()
    })
}

/// The soft `RLIMIT_AS`, if one is set (read on 64-bit Linux, where `rlim_t` is 64 bits).
fn address_space_limit() -> Option<u64> {
    #[cfg(all(target_os = "linux", target_pointer_width = "64"))]
    {
        extern "C" {
            fn getrlimit(resource: std::ffi::c_int, rlim: *mut [u64; 2]) -> std::ffi::c_int;
        }
        const RLIMIT_AS: std::ffi::c_int = 9;
        let mut lim = [0u64; 2];
        // SAFETY: `int getrlimit(int, struct rlimit *)` writes one `struct rlimit`, two
        // `rlim_t`, through its pointer and keeps nothing. On 64-bit Linux `rlim_t` is a 64-bit
        // unsigned integer (glibc and musl), so `[u64; 2]` has the struct's size and
        // alignment, and `&mut lim` is valid, writable and unaliased for the call.
        let ok = unsafe { getrlimit(RLIMIT_AS, &mut lim) } == 0;
        (ok && lim[0] != u64::MAX).then_some(lim[0])
    }
    #[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
    {
        None
    }
}

/// `bytes` for a person: `13.2 TB`, `512 B`.
pub fn human_bytes(bytes: u128) -> String {
    const UNITS: [&str; 7] = ["B", "kB", "MB", "GB", "TB", "PB", "EB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1000.0 && u + 1 < UNITS.len() {
        v /= 1000.0;
        u += 1;
    }
    if u == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.3} {}", UNITS[u])
    }
}

/// Checks that `count` values of `size` bytes each (what `what` needs, sized by the input
/// `field`) can be held in this machine's memory, before anything is allocated.
pub fn check_size(field: &str, what: &str, count: u128, size: usize) -> CoreResult<usize> {
    let bytes = count.saturating_mul(size as u128);
    let memory = physical_memory();
    let fits_address =
        usize::try_from(count).is_ok() && usize::try_from(bytes).is_ok_and(|b| b <= isize::MAX as usize);
    if !fits_address || memory.is_some_and(|m| bytes > m as u128) {
        let has = memory
            .map_or_else(|| "unknown memory".into(), |m| format!("{} of memory", human_bytes(m as u128)));
        return Err(CoreError::invalid(
            field,
            format!("{what} would need {} ({bytes} bytes); this machine has {has}", human_bytes(bytes)),
        ));
    }
    Ok(count as usize)
}

/// Reserves room for `additional` more values in `v`, checked by [`check_size`] and then
/// fallibly ([`Vec::try_reserve_exact`]): a size that comes from input is an error, never an
/// abort.
pub fn try_reserve<T>(v: &mut Vec<T>, additional: u128, field: &str, what: &str) -> CoreResult<()> {
    let total = additional.saturating_add(v.len() as u128);
    check_size(field, what, total, std::mem::size_of::<T>().max(1))?;
    v.try_reserve_exact(additional as usize).map_err(|_| {
        let bytes = additional.saturating_mul(std::mem::size_of::<T>() as u128);
        CoreError::invalid(
            field,
            format!("{what}: could not allocate {} ({bytes} bytes)", human_bytes(bytes)),
        )
    })
}

/// A vector of `count` copies of `value`, checked as [`try_reserve`] does.
pub fn try_filled<T: Clone>(count: u128, value: T, field: &str, what: &str) -> CoreResult<Vec<T>> {
    let mut v = Vec::new();
    try_reserve(&mut v, count, field, what)?;
    v.resize(count as usize, value);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_past_memory_are_errors_naming_the_field_and_the_bytes() {
        let err = try_filled(1u128 << 60, 0f32, "laser.samples", "the scans of 3 robots").unwrap_err();
        let CoreError::Invalid { field, message } = err else { panic!() };
        assert_eq!(field, "laser.samples");
        assert!(message.contains("4611686018427387904 bytes"), "{message}");
        assert!(message.contains("this machine has"), "{message}");
        // Past the address space: no overflow, no panic.
        assert!(check_size("steps", "rows", u128::MAX, 8).is_err());
        assert!(check_size("steps", "rows", 1 << 70, 1).is_err());
        let v = try_filled(10, 1.5f64, "x", "y").unwrap();
        assert_eq!(v, vec![1.5; 10]);
        assert_eq!(human_bytes(512), "512 B");
        assert_eq!(human_bytes(13_194_139_533_312), "13.194 TB");
        assert!(physical_memory().is_some_and(|m| m > 1 << 20));
    }

    #[test]
    fn numbers_in_messages_are_short() {
        let cases = [
            (1e308, "1e+308"),
            (-1e-300, "-1e-300"),
            (0.35000000000000003, "0.35"),
            (0.1, "0.1"),
            (-1.0, "-1"),
            (123456.0, "123456"),
            (1234567.0, "1.23457e+06"),
            (0.0001, "0.0001"),
            (0.00001234, "1.234e-05"),
            (30.0, "30"),
            (0.0, "0"),
            (f64::NAN, "NaN"),
            (f64::NEG_INFINITY, "-inf"),
        ];
        for (v, want) in cases {
            assert_eq!(num(v), want, "{v:e}");
        }
    }
}
