//! Numeric type aliases and angle helpers, in one place so the choice of linear-algebra crate
//! sits in one file.

/// The scalar type of every computation.
pub type Real = f64;

/// A point or vector in the path's space, D = 2 or 3.
pub type Vector<const D: usize> = nalgebra::SVector<Real, D>;

/// Wraps `a` into `[-period/2, period/2]` (the reference's `wrap` to `[-pi, pi]` for 2 pi).
///
/// `a - period * round(a / period)`: for one turn off this is exactly `a -/+ period`, which is
/// what the reference's subtract-a-turn loop computes, so reference logs are reproduced bit-near.
#[inline]
pub fn wrap(a: Real, period: Real) -> Real {
    let half = 0.5 * period;
    // Up to one turn off (every step of a run), a compare and a subtraction instead of a
    // division and a rounding; the same result but within an ulp of +-period/2.
    if a.abs() <= period {
        if a >= half {
            a - period
        } else if a <= -half {
            a + period
        } else {
            a
        }
    } else {
        a - period * (a / period).round()
    }
}

/// Difference `a - b` on a path: circular for closed paths (`Some(period)`), plain otherwise.
#[inline]
pub fn wrapped_diff(a: Real, b: Real, period: Option<Real>) -> Real {
    match period {
        Some(p) => wrap(a - b, p),
        None => a - b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn fast_wrap_equals_the_rounding_form() {
        let mut seed = 7u64;
        for p in [2.0 * PI, 1.0, 3.7] {
            for _ in 0..100_000 {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let a = ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 6.0 * p;
                assert_eq!(wrap(a, p).to_bits(), (a - p * (a / p).round()).to_bits(), "{a} {p}");
            }
            for a in [0.5 * p, -0.5 * p, p, -p, 0.0, 1.5 * p] {
                assert_eq!(wrap(a, p).to_bits(), (a - p * (a / p).round()).to_bits(), "{a} {p}");
            }
        }
    }

    #[test]
    fn wrap_maps_into_half_open_turn() {
        let tau = 2.0 * PI;
        for &(a, want) in &[(0.0, 0.0), (PI + 0.5, -PI + 0.5), (-PI - 0.5, PI - 0.5), (7.0, 7.0 - tau)] {
            assert!((wrap(a, tau) - want).abs() < 1e-15, "{a}");
        }
        for i in -1000..1000 {
            let a = i as f64 * 0.037;
            let w = wrap(a, tau);
            assert!(w.abs() <= PI + 1e-15);
            assert!(((a - w) / tau - ((a - w) / tau).round()).abs() < 1e-12);
        }
        assert_eq!(wrapped_diff(3.0, -3.0, None), 6.0);
        assert!((wrapped_diff(3.0, -3.0, Some(tau)) - (6.0 - tau)).abs() < 1e-15);
    }
}
