//! The per-robot mathematics of the DGVF platoon, written once: the wrap of w, the repulsion
//! alpha and its push, the law (u_x, u_w), the Euler update and the target's advance.
//!
//! Each function is generic over a [`Lane`]: `f64` for one robot (the general loop, the
//! scalar twins), [`crate::lane::F64x4`] for four robots in the lanes of one AVX2 vector (the
//! platoon's, the small platoons' and the batch's vectorised loops). The operations are the
//! same IEEE operations in the same order for both, so every loop built on them gives the same
//! bits (what the bit-identity tests check), and a change to the mathematics is made here once.

use crate::lane::Lane;
use crate::math::{Real, Vector};

/// Gains of the DGVF law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains<const D: usize> {
    /// Path-convergence gain k_j per dimension (> 0).
    pub k: Vector<D>,
    /// Rate s of the virtual target, rad/s.
    pub speed: Real,
    /// Scale Kw of coordination and repulsion (>= 0).
    pub kw: Real,
    /// Repulsion gain D (>= 0).
    pub d: Real,
    /// Coordination (attraction to w*) gain C (>= 0).
    pub c: Real,
}

/// [`Gains`] as lanes, with the products the law uses: each lane may have its own (a batch's
/// lanes are rollouts).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LaneGains<L, const D: usize> {
    /// k_j.
    pub k: [L; D],
    /// s.
    pub speed: L,
    /// Kw D.
    pub kw_d: L,
    /// C Kw.
    pub c_kw: L,
}

impl<const D: usize> Gains<D> {
    /// The gains in every lane of `like`'s kind.
    #[inline(always)]
    pub(crate) fn lanes<L: Lane>(&self, like: L) -> LaneGains<L, D> {
        LaneGains {
            k: std::array::from_fn(|d| like.splat(self.k[d])),
            speed: like.splat(self.speed),
            kw_d: like.splat(self.kw * self.d),
            c_kw: like.splat(self.c * self.kw),
        }
    }
}

/// `a` wrapped into [-p/2, p/2] (the reference's `wrap` to [-pi, pi] for p = 2 pi): within
/// one turn a compare and an add (the common case, every step), beyond it
/// `a - p round(a / p)`. For one turn off this is exactly `a -/+ p`, what the reference's
/// subtract-a-turn loop computes, so reference logs are reproduced bit-near. Lanes already inside (-p/2, p/2), nearly always all of them, come
/// back after one test the branch predictor learns, so a step's chain of dependent operations
/// does not wait on selects.
#[inline(always)]
pub(crate) fn wrap<L: Lane>(a: L, p: Real) -> L {
    let (period, half) = (a.splat(p), a.splat(0.5 * p));
    let abs = a.abs();
    if L::all(abs.lt(half)) {
        return a;
    }
    // NaN fails the comparison, so it takes the far path too.
    if !L::all(abs.le(period)) {
        return a.map(|v| wrap_far(v, p));
    }
    L::choose(a.ge(half), a - period, L::choose(a.le(-half), a + period, a))
}

/// [`wrap`] of one value of a vector some lane of which is more than a turn off (or NaN): the
/// same pieces, as branches.
#[inline(always)]
fn wrap_far(v: Real, p: Real) -> Real {
    let half = 0.5 * p;
    if v.abs() > p || v.is_nan() {
        v - p * (v / p).round()
    } else if v >= half {
        v - p
    } else if v <= -half {
        v + p
    } else {
        v
    }
}

/// Difference `a - b` on a path: circular for closed paths (`Some(period)`), plain otherwise.
#[inline(always)]
pub fn wrapped_diff(a: Real, b: Real, period: Option<Real>) -> Real {
    wrap_opt(a - b, period)
}

/// [`wrap`] on a closed path (`Some(period)`), `a` itself on an open one.
#[inline(always)]
pub(crate) fn wrap_opt<L: Lane>(a: L, period: Option<Real>) -> L {
    match period {
        Some(p) => wrap(a, p),
        None => a,
    }
}

/// The radii of the repulsion alpha: r, r_top, R, and the paper form's cap.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Radii<L> {
    /// r: alpha is its maximum within it.
    pub r: L,
    /// r_top (the bounded form's pole, below r).
    pub r_top: L,
    /// R: alpha is 0 past it.
    pub big_r: L,
    /// The paper form's cap alpha_max.
    pub cap: L,
}

#[cfg(test)]
impl<L: Copy> Radii<L> {
    /// `f` of each radius.
    fn map<M>(self, f: impl Fn(L) -> M) -> Radii<M> {
        Radii { r: f(self.r), r_top: f(self.r_top), big_r: f(self.big_r), cap: f(self.cap) }
    }
}

/// alpha(s) for a distance s >= 0 in w: the bounded form
/// `(R - s) / ((s - r_top) (R - r)) (r - r_top)` (1 within r), or the paper's
/// `min(1 / (s - r) - 1 / (R - r), cap)` (`cap` within r); 0 past R.
#[inline(always)]
pub(crate) fn alpha<L: Lane>(paper: bool, k: &Radii<L>, s: L) -> L {
    let (middle, near) = if paper {
        // `min` gives the cap for a NaN m, as `f64::min` does.
        ((s.splat(1.0) / (s - k.r) - s.splat(1.0) / (k.big_r - k.r)).min(k.cap), k.cap)
    } else {
        ((k.big_r - s) / ((s - k.r_top) * (k.big_r - k.r)) * (k.r - k.r_top), s.splat(1.0))
    };
    L::choose(s.gt(k.big_r), s.splat(0.0), L::choose(s.le(k.r), near, middle))
}

/// The push alpha(|d|) sign(d) a robot receives from a neighbour `d` behind it in w (`d < 0`:
/// ahead), with a tie (`d == 0`) pushing back: the push of the pair's lower index.
#[inline(always)]
pub(crate) fn push<L: Lane>(paper: bool, k: &Radii<L>, d: L) -> L {
    let zero = d.splat(0.0);
    alpha(paper, k, d.abs()) * L::choose(d.gt(zero), d.splat(1.0), d.splat(-1.0))
}

/// One robot's velocities and the terms a row records, from [`terms`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Terms<L, const D: usize> {
    /// u_x.
    pub ux: [L; D],
    /// u_w.
    pub uw: L,
    /// The repulsion term Kw D mu.
    pub repulsion: L,
    /// The path error phi = x - f(w).
    pub phi: [L; D],
}

/// The DGVF law at (x, w), given f(w) and f'(w), the target w* and the robot's repulsion sum
/// mu: phi = x - f, u_x = s f' - k phi and
/// u_w = (s - C Kw wrap(w - w*) + Kw D mu) + (k phi) . f'.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn terms<L: Lane, const D: usize>(
    g: &LaneGains<L, D>,
    x: &[L; D],
    w: L,
    f: &[L; D],
    df: &[L; D],
    w_star: L,
    period: Option<Real>,
    mu: L,
) -> Terms<L, D> {
    let to_target = wrap_opt(w - w_star, period);
    let mut ux = [w; D];
    let mut phi = [w; D];
    let mut dot = w;
    for d in 0..D {
        phi[d] = x[d] - f[d];
        let kphi = g.k[d] * phi[d];
        ux[d] = df[d] * g.speed - kphi;
        // The products summed from the first (as nalgebra's dot of 2- and 3-vectors).
        let p = kphi * df[d];
        dot = if d == 0 { p } else { dot + p };
    }
    let repulsion = g.kw_d * mu;
    // The path term last: it waits on the path's evaluation, the others do not.
    let uw = (g.speed - g.c_kw * to_target + repulsion) + dot;
    Terms { ux, uw, repulsion, phi }
}

/// One robot's Euler update (x + u_x dt, wrap(w + wrap(dt u_w))), the reference's step, and a
/// probe of the new values: 0 where they are all finite, NaN elsewhere (summed over a state,
/// one test per step finds any non-finite value: [`non_finite`]).
#[inline(always)]
pub(crate) fn euler_update<L: Lane, const D: usize>(
    x: &[L; D],
    w: L,
    ux: &[L; D],
    uw: L,
    dt: L,
    period: Option<Real>,
) -> ([L; D], L, L) {
    let w = wrap_opt(w + wrap_opt(dt * uw, period), period);
    let mut probe = not_finite_probe(w);
    let x: [L; D] = std::array::from_fn(|d| {
        let xd = x[d] + ux[d] * dt;
        probe = probe + not_finite_probe(xd);
        xd
    });
    (x, w, probe)
}

/// 0 for a finite `v`, NaN otherwise (v - v).
#[inline(always)]
#[allow(clippy::eq_op)]
pub(crate) fn not_finite_probe<L: Lane>(v: L) -> L {
    v - v
}

/// Where a sum of [`not_finite_probe`]s saw a non-finite value, lane by lane.
#[inline(always)]
pub(crate) fn non_finite<L: Lane>(probe: L) -> L::Mask {
    probe.ne(probe.splat(0.0))
}

/// The target after a further `dt`: wrap(w* + dt s) on a closed path.
#[inline(always)]
pub(crate) fn target_advanced<L: Lane>(w_star: L, speed: L, dt: L, period: Option<Real>) -> L {
    wrap_opt(w_star + dt * speed, period)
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

    /// Values every lane function must agree with its scalar twin on: ordinary ones, the wrap
    /// and alpha boundaries, far outside a turn, and non-finite ones.
    fn awkward() -> Vec<Real> {
        let tau = 2.0 * PI;
        let mut v = vec![0.0, -0.0, PI, -PI, tau, -tau, 3.0 * PI, -5.0 * PI, 1e9, -1e300, 0.15, 0.45, 0.05];
        v.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1.5, -1.5, 3.0, -3.0]);
        v.extend([PI.next_up(), PI.next_down(), (-PI).next_up(), (-PI).next_down()]);
        let mut z: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..400 {
            z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            v.push(((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 20.0);
        }
        v
    }

    fn same(a: Real, b: Real) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// Every 4 consecutive values of `awkward()` as lanes through `four`, bit for bit against
    /// `one` on each value: the same generic function, instantiated for both lane types.
    #[cfg(target_arch = "x86_64")]
    fn same_bits(four: impl Fn(F64x4) -> F64x4, one: impl Fn(Real) -> Real) {
        let Some(avx2) = Avx2::detect() else { return };
        for block in awkward().windows(4) {
            let lanes: [Real; 4] = block.try_into().unwrap();
            let got = four(avx2.array(lanes)).to_array();
            for (l, &x) in lanes.iter().enumerate() {
                assert!(same(got[l], one(x)), "{x}: {} vs {}", got[l], one(x));
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    use crate::lane::{Avx2, F64x4};

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn wrap_alpha_and_push_give_the_same_bits_in_lanes() {
        for period in [Some(2.0 * PI), Some(3.0), None] {
            same_bits(|a| wrap_opt(a, period), |a| wrap_opt(a, period));
        }
        for paper in [false, true] {
            let k = |like: Real| Radii {
                r: like * 0.15,
                r_top: like * 0.05,
                big_r: like * 0.45,
                cap: like * 10.0,
            };
            same_bits(|s| alpha(paper, &k(1.0).map(|v| s.splat(v)), s), |s| alpha(paper, &k(1.0), s));
            same_bits(|d| push(paper, &k(1.0).map(|v| d.splat(v)), d), |d| push(paper, &k(1.0), d));
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_law_and_the_update_give_the_same_bits_in_lanes() {
        let g = Gains { k: Vector::<2>::new(1.5, 0.7), speed: -1.0, kw: 0.8, d: 0.3, c: 0.25 };
        let (f, df) = ([0.3, -1.2], [1.1, 0.4]);
        for period in [Some(2.0 * PI), None] {
            // Each output of the law (and of the update) as a function of one input, the others
            // fixed: every awkward value goes through every input.
            for input in 0..4 {
                let law_of = |w: F64x4| {
                    let at = |i: usize, fixed: Real| if input == i { w } else { w.splat(fixed) };
                    let x = [at(0, 0.4), w.splat(-1.1)];
                    let t = terms(
                        &g.lanes(w),
                        &x,
                        at(1, 0.2),
                        &f.map(|v| w.splat(v)),
                        &df.map(|v| w.splat(v)),
                        at(2, 0.1),
                        period,
                        at(3, 0.7),
                    );
                    let (x, w2, probe) = euler_update(&x, t.uw, &t.ux, t.repulsion, w.splat(0.05), period);
                    [t.ux[0], t.ux[1], t.uw, t.repulsion, t.phi[0], x[0], w2, probe]
                };
                let law_one = |w: Real| {
                    let at = |i: usize, fixed: Real| if input == i { w } else { fixed };
                    let x = [at(0, 0.4), -1.1];
                    let t = terms(&g.lanes(w), &x, at(1, 0.2), &f, &df, at(2, 0.1), period, at(3, 0.7));
                    let (x, w2, probe) = euler_update(&x, t.uw, &t.ux, t.repulsion, 0.05, period);
                    [t.ux[0], t.ux[1], t.uw, t.repulsion, t.phi[0], x[0], w2, probe]
                };
                for out in 0..8 {
                    same_bits(|w| law_of(w)[out], |w| law_one(w)[out]);
                }
            }
        }
    }
}
