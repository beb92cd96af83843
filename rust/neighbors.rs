//! Neighbour sums mu_i = sum_k alpha(|w_ik|) sign(w_ik) over the w-neighbourhood of each robot.

use crate::math::{wrapped_diff, Real};
use crate::repulsion::Repulsion;

/// The direction of the push robot k gives robot i: sign(w_i - w_k), with the reference's
/// tie-break for equal w (-1 for the lower index, +1 otherwise).
#[inline]
pub fn direction(diff: Real, i: usize, k: usize) -> Real {
    if diff > 0.0 {
        1.0
    } else if diff < 0.0 || i < k {
        -1.0
    } else {
        1.0
    }
}

/// Writes mu_i for every robot into `mu`, by direct summation over all pairs.
///
/// Differences are circular on closed paths (`period`), plain on open ones. mu is not wrapped
/// (the reference wraps it, which only matters with more than three saturated neighbours and
/// is a defect).
pub fn repulsion_sums(w: &[Real], period: Option<Real>, rep: &Repulsion, mu: &mut [Real]) {
    for (i, (&wi, mi)) in w.iter().zip(mu.iter_mut()).enumerate() {
        let mut sum = 0.0;
        for (k, &wk) in w.iter().enumerate() {
            if k == i {
                continue;
            }
            let d = wrapped_diff(wi, wk, period);
            let a = rep.alpha(d.abs());
            if a != 0.0 {
                sum += a * direction(d, i, k);
            }
        }
        *mi = sum;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::repulsion::RepulsionKind;
    use std::f64::consts::{PI, TAU};

    #[test]
    fn ties_and_wraparound() {
        let rep = Repulsion::new(RepulsionKind::Bounded, 0.2, 0.1, 0.6, 10.0).unwrap();
        let mut mu = vec![0.0; 2];
        repulsion_sums(&[1.0, 1.0], Some(TAU), &rep, &mut mu);
        assert_eq!(mu, vec![-1.0, 1.0]); // equal w: lower index pushed back
        // Two robots straddling +-pi are 0.1 apart on the circle; the one at -pi + 0.05 is ahead.
        repulsion_sums(&[PI - 0.05, -PI + 0.05], Some(TAU), &rep, &mut mu);
        assert_eq!(mu, vec![-1.0, 1.0]);
        // On an open path they are far apart.
        repulsion_sums(&[PI - 0.05, -PI + 0.05], None, &rep, &mut mu);
        assert_eq!(mu, vec![0.0, 0.0]);
        // Three robots 0.3 apart: the middle one is balanced.
        let mut mu3 = vec![0.0; 3];
        repulsion_sums(&[0.0, 0.3, 0.6], Some(TAU), &rep, &mut mu3);
        let a = rep.alpha(0.3);
        assert!((mu3[0] + a).abs() < 1e-15 && mu3[1].abs() < 1e-15 && (mu3[2] - a).abs() < 1e-15);
    }
}
