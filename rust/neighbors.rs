//! Neighbour sums mu_i = sum_k alpha(|w_ik|) sign(w_ik) over the w-neighbourhood of each robot.

use crate::math::{wrapped_diff, Real};
use crate::repulsion::{Repulsion, RepulsionKind};
use rayon::prelude::*;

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

/// Platoons up to this size sum over all pairs (cheaper than sorting, and the reference's
/// summation order); larger ones walk the sorted order.
pub const BRUTE_FORCE_MAX: usize = 32;

/// The sorted order of w, kept between evaluations so that it can be repaired cheaply, and the
/// rank of every robot in it. Once prepared, each robot's sum is independent of the others',
/// so sums can be computed in any order or in parallel with bit-identical results.
#[derive(Debug, Clone, Default)]
pub struct Neighborhood {
    order: Vec<usize>,
    rank: Vec<usize>,
    /// Room for the rotated order.
    scratch: Vec<usize>,
    sorted: bool,
    /// Small platoons: every sum, computed in `prepare` pair by pair.
    sums: Vec<Real>,
}

impl Neighborhood {
    /// Sorts the robots by w (repairing the previous order) when the platoon is large enough
    /// for the sorted walk to pay; with `parallel`, on the current rayon pool (the order is the
    /// same either way: the unique one by w, ties by index).
    pub fn prepare(&mut self, w: &[Real], period: Option<Real>, rep: &Repulsion, parallel: bool) {
        let n = w.len();
        self.sorted = n > BRUTE_FORCE_MAX && period.is_none_or(|p| 2.0 * rep.big_r < p);
        if !self.sorted {
            // Each pair once: alpha and the direction are antisymmetric in (i, k), and robot
            // i still receives its terms in ascending k, the order of `repulsion_sums`.
            self.sums.clear();
            self.sums.resize(n, 0.0);
            for i in 0..n {
                for k in i + 1..n {
                    let d = wrapped_diff(w[i], w[k], period);
                    let a = rep.alpha(d.abs());
                    if a != 0.0 {
                        let push = a * direction(d, i, k);
                        self.sums[i] += push;
                        self.sums[k] -= push;
                    }
                }
            }
            return;
        }
        if !repair(w, &mut self.order, &mut self.rank, &mut self.scratch, period.is_some(), parallel) {
            full_sort(w, &mut self.order, &mut self.rank);
        }
    }

    /// mu_i of robot `i`: the sum over robots within R, walking the sorted order both ways
    /// (or all pairs for small platoons). Requires [`Neighborhood::prepare`] on the same `w`.
    #[inline(always)]
    pub fn sum(&self, i: usize, w: &[Real], period: Option<Real>, rep: &Repulsion) -> Real {
        if !self.sorted {
            return self.sums[i];
        }
        // One copy of the walk per alpha function, without a match per neighbour.
        match rep.kind {
            RepulsionKind::Bounded => self.walk(i, w, period, rep.big_r, |s| rep.alpha_bounded(s)),
            RepulsionKind::Paper => self.walk(i, w, period, rep.big_r, |s| rep.alpha_paper(s)),
        }
    }

    /// The sorted walk of [`Neighborhood::sum`] with `alpha` on [0, R].
    #[inline(always)]
    fn walk(
        &self,
        i: usize,
        w: &[Real],
        period: Option<Real>,
        big_r: Real,
        alpha: impl Fn(Real) -> Real,
    ) -> Real {
        let n = w.len();
        let order = &self.order[..n];
        let p = self.rank[i];
        let wi = w[i];
        let (closed, per) = (period.is_some(), period.unwrap_or(0.0));
        let term = |k: usize, d: Real| {
            let a = alpha(d.abs());
            if a != 0.0 {
                a * direction(d, i, k)
            } else {
                0.0
            }
        };
        let mut sum = 0.0;
        // Behind, then ahead, around the seam on a closed path (2R < period: no robot twice).
        // The walk's distance is the wrapped difference itself, to the bit: w_i - w_k
        // (+ period past the seam) is what `wrap` computes for differences within R.
        let (mut q, mut off) = (p, 0.0);
        loop {
            if q == 0 {
                if !closed {
                    break;
                }
                (q, off) = (n, per);
            }
            q -= 1;
            if q == p {
                break;
            }
            let k = order[q];
            let d = wi - w[k] + off;
            if d > big_r {
                break;
            }
            sum += term(k, d);
        }
        let (mut q, mut off) = (p, 0.0);
        loop {
            q += 1;
            if q == n {
                if !closed {
                    break;
                }
                (q, off) = (0, per);
            }
            if q == p {
                break;
            }
            let k = order[q];
            let ahead = w[k] - wi + off;
            if ahead > big_r {
                break;
            }
            sum += term(k, -ahead);
        }
        sum
    }
}

/// Writes mu_i for every robot into `mu` through a [`Neighborhood`] (serial convenience).
pub fn repulsion_sums_sorted(
    w: &[Real],
    period: Option<Real>,
    rep: &Repulsion,
    hood: &mut Neighborhood,
    mu: &mut [Real],
) {
    hood.prepare(w, period, rep, false);
    for (i, m) in mu.iter_mut().enumerate() {
        *m = hood.sum(i, w, period, rep);
    }
}

/// Whether robot `a` sorts before robot `b`: by w, ties by index.
#[inline(always)]
fn before(w: &[Real], a: usize, b: usize) -> bool {
    w[a] < w[b] || (w[a] == w[b] && a < b)
}

/// Sorts every robot by w, ties by index, and rebuilds the rank table.
fn full_sort(w: &[Real], order: &mut Vec<usize>, rank: &mut Vec<usize>) {
    let n = w.len();
    order.clear();
    order.extend(0..n);
    order.sort_unstable_by(|&a, &b| w[a].total_cmp(&w[b]).then(a.cmp(&b)));
    rank.resize(n, 0);
    for (p, &i) in order.iter().enumerate() {
        rank[i] = p;
    }
}

/// Repairs the previous `order` (and its `rank` table) into the sorted order of `w`, in time
/// proportional to N for the scans (parallel with `parallel`) plus the robots out of place
/// (serial); returns `false` when the order is too scrambled (or missing) to be worth it.
///
/// On a closed path robots crossing the seam at +-period/2 jump from one end of the order to
/// the other; the order is first rotated to start at the smallest w, which undoes that jump,
/// so what is left are local swaps: found by a scan of adjacent pairs, then fixed by insertion
/// from each out-of-place position only.
fn repair(
    w: &[Real],
    order: &mut Vec<usize>,
    rank: &mut [usize],
    scratch: &mut Vec<usize>,
    circular: bool,
    parallel: bool,
) -> bool {
    let n = w.len();
    if order.len() != n || rank.len() != n {
        return false;
    }
    if circular && n > 1 {
        let least = |a: usize, b: usize| if before(w, order[b], order[a]) { b } else { a };
        let start = if parallel {
            (0..n).into_par_iter().with_min_len(PAR_SCAN).reduce(|| 0, least)
        } else {
            (0..n).fold(0, least)
        };
        if start != 0 {
            if parallel {
                scratch.resize(n, 0);
                let src = &*order;
                scratch
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(PAR_SCAN)
                    .for_each(|(p, o)| *o = src[(p + start) % n]);
                std::mem::swap(order, scratch);
                rank.par_iter_mut().with_min_len(PAR_SCAN).for_each(|r| *r = (*r + n - start) % n);
            } else {
                order.rotate_left(start);
                rank.iter_mut().for_each(|r| *r = (*r + n - start) % n);
            }
        }
    }
    // Positions whose robot sorts before its predecessor's.
    let out_of_place = |m: &usize| before(w, order[*m], order[*m - 1]);
    let bad: Vec<usize> = if parallel {
        (1..n).into_par_iter().with_min_len(PAR_SCAN).filter(out_of_place).collect()
    } else {
        (1..n).filter(out_of_place).collect()
    };
    // Insertion sort visiting only what can have changed: after a position whose robot moved,
    // the next one (its predecessor changed); otherwise the next out-of-place one.
    let budget = 4 * n;
    let mut moves = 0usize;
    let mut next = 0usize;
    for &m in &bad {
        if m < next {
            continue;
        }
        let mut j = m;
        while j < n {
            let mut k = j;
            while k > 0 && before(w, order[k], order[k - 1]) {
                order.swap(k, k - 1);
                rank[order[k]] = k;
                rank[order[k - 1]] = k - 1;
                k -= 1;
                moves += 1;
            }
            if moves > budget {
                return false;
            }
            j += 1;
            if k == j - 1 {
                break;
            }
        }
        next = j;
    }
    true
}

/// Robots per parallel task of the order scans.
const PAR_SCAN: usize = 8192;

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

    /// A tiny deterministic generator, so the test needs no dependency.
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn sorted_walk_equals_brute_force() {
        let mut seed = 42u64;
        for (case, period) in [Some(TAU), None, Some(TAU), None, Some(3.0)].into_iter().enumerate() {
            for &n in &[33usize, 64, 500] {
                let rep = Repulsion::new(RepulsionKind::Bounded, 0.02, 0.005, 0.05, 10.0).unwrap();
                let span = period.unwrap_or(4.0);
                let mut w: Vec<f64> = (0..n).map(|_| (lcg(&mut seed) - 0.5) * span).collect();
                // Exact ties, and pairs straddling the seam of a closed path.
                w[1] = w[0];
                w[5] = w[4];
                w[6] = w[4];
                if let Some(p) = period {
                    w[10] = p / 2.0 - 0.001;
                    w[11] = -p / 2.0 + 0.001;
                    w[12] = -p / 2.0;
                }
                let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
                repulsion_sums(&w, period, &rep, &mut a);
                let mut hood = Neighborhood::default();
                repulsion_sums_sorted(&w, period, &rep, &mut hood, &mut b);
                for i in 0..n {
                    assert!((a[i] - b[i]).abs() < 1e-12, "case {case} n {n} robot {i}: {} vs {}", a[i], b[i]);
                }
                // Repairing a stale order gives the same sums.
                for wi in w.iter_mut() {
                    *wi += (lcg(&mut seed) - 0.5) * 0.01;
                }
                repulsion_sums(&w, period, &rep, &mut a);
                repulsion_sums_sorted(&w, period, &rep, &mut hood, &mut b);
                for i in 0..n {
                    assert!((a[i] - b[i]).abs() < 1e-12);
                }
                assert!(hood.order.windows(2).all(|p| w[p[0]] <= w[p[1]]));
            }
        }
    }

    #[test]
    fn small_platoons_pair_by_pair_equal_direct_summation_bit_for_bit() {
        let mut seed = 3u64;
        let rep = Repulsion::new(RepulsionKind::Bounded, 0.3, 0.05, 0.9, 10.0).unwrap();
        for n in 1..=BRUTE_FORCE_MAX {
            let mut w: Vec<f64> = (0..n).map(|_| (lcg(&mut seed) - 0.5) * 2.0 * PI).collect();
            if n > 2 {
                w[2] = w[1];
            }
            for period in [Some(TAU), None] {
                let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
                repulsion_sums(&w, period, &rep, &mut a);
                repulsion_sums_sorted(&w, period, &rep, &mut Neighborhood::default(), &mut b);
                for i in 0..n {
                    assert!(a[i] == b[i], "n {n} robot {i}: {} vs {}", a[i], b[i]);
                }
            }
        }
    }
}
