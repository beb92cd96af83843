//! Batches of small platoons stepped four rollouts at a time: one rollout per AVX2 lane, each
//! robot's coordinate an `F64x4` over the four rollouts (the lane loop of `sim::lanes` puts
//! the robots of one rollout in the lanes instead).
//!
//! A rollout of 3 robots is a chain of dependent steps; four rollouts side by side are four
//! independent chains in one, so a step of four costs about what a step of one does. Every
//! number is computed with the same IEEE operations in the same order as the per-rollout loops
//! ([`crate::field::Field::terms`], [`crate::neighbors::pair_sums`],
//! [`crate::integrate::euler_update`]; no fused multiply-adds), the gains and radii a vector of
//! the four rollouts' own, so results are bit-identical to running each rollout by itself. The
//! running summaries ([`SummaryRecorder`]) are updated in lanes too, with the same figures
//! (tested against the scalar recorder in `tests` below and in Python).

#![cfg(target_arch = "x86_64")]

use super::point::{AnyPointSim, PointSim};
use super::summary::SummaryRecorder;
use crate::error::CoreResult;
use crate::lane::{Avx2, F64x4, Lane, Mask4};
use crate::law::{self, LaneGains, Radii, Terms};
use crate::math::{Real, Vector, LANES};
use crate::path::{Builtin, Dispatch, Path, PathVisitor};
use crate::repulsion::RepulsionKind;
use std::arch::x86_64::*;
use std::sync::Arc;

/// Rollouts per lane set.
pub(crate) const WIDTH: usize = crate::lane::WIDTH;
/// Most robots per rollout the lanes take.
pub(crate) const MAX_ROBOTS: usize = 4;

pub(crate) use crate::cpu::available;

/// The per-rollout gains and radii, one lane each.
struct Params<const D: usize> {
    k: [F64x4; D],
    speed: F64x4,
    /// C Kw, as `Field::terms` forms it.
    ckw: F64x4,
    /// Kw D.
    kwd: F64x4,
    r: F64x4,
    r_top: F64x4,
    big_r: F64x4,
    alpha_max: F64x4,
    paper: bool,
}

/// The running summaries of the lane set (see [`SummaryRecorder`]): one lane per rollout.
struct Summaries<const N: usize> {
    first_tail: usize,
    row: usize,
    period: Option<Real>,
    tol_path: F64x4,
    tol_gap: F64x4,
    d_opt: F64x4,
    t_tail: Real,
    t_last: Real,
    last_err: F64x4,
    tail_err: F64x4,
    /// The candidate time, NaN for none.
    candidate: F64x4,
    gap_min: F64x4,
    gap_max: F64x4,
    gap_err: F64x4,
    /// The tail's first order, as [`order_code`] writes it.
    reference: [u32; WIDTH],
    settled: [bool; WIDTH],
    rel_prev: [F64x4; N],
    rel_sum: [F64x4; N],
    // The properties (see `SummaryRecorder::record_properties`): candidates NaN for none.
    r: F64x4,
    big_r: F64x4,
    tol_rate: F64x4,
    min_gap: F64x4,
    sep_since: F64x4,
    path_since: F64x4,
    spacing_since: F64x4,
    rate_since: F64x4,
    order_since: [Real; WIDTH],
    /// The last row's order, as [`order_code`] writes it.
    order_prev: [u32; WIDTH],
    rel_last: [F64x4; N],
    t_prev: Real,
}

/// A `since` candidate (NaN for none) after a row at `t` where `ok` held or not.
#[inline(always)]
fn held_since(t: Real, since: F64x4, ok: Mask4) -> F64x4 {
    let none = since.is_nan();
    F64x4::choose(ok, F64x4::choose(none, since.splat(t), since), since.splat(Real::NAN))
}

/// Lane `l` of `v`.
#[inline(always)]
fn lane(v: F64x4, l: usize) -> Real {
    v.to_array()[l]
}

/// Robots' ranks (0..n) as a number: 3 bits each, robot 0 lowest; on a closed path relative to
/// robot 0's rank (who follows whom, whatever the rotation).
fn order_code(rank: &[i64], closed: bool) -> u32 {
    let n = rank.len() as i64;
    rank.iter().enumerate().fold(0, |code, (i, &r)| {
        let r = if closed { (r - rank[0]).rem_euclid(n) } else { r };
        code | ((r as u32) << (3 * i))
    })
}

/// The ranks of [`order_code`]'s number.
fn code_ranks(code: u32, n: usize) -> Vec<usize> {
    (0..n).map(|i| ((code >> (3 * i)) & 7) as usize).collect()
}

/// [`SummaryRecorder`]'s `reference` (who follows whom on a closed path, the order on an open
/// one) from ranks, and back.
fn reference_of(rank: &[usize], closed: bool) -> Vec<usize> {
    let n = rank.len();
    let mut order = vec![0; n];
    for (i, &r) in rank.iter().enumerate() {
        order[r] = i;
    }
    if !closed {
        return order;
    }
    let mut follow = vec![0; n];
    for k in 0..n {
        follow[order[k]] = order[(k + 1) % n];
    }
    follow
}

fn ranks_of(reference: &[usize], closed: bool) -> Vec<i64> {
    let n = reference.len();
    let mut rank = vec![0i64; n];
    if closed {
        let mut cur = 0;
        for r in 1..n {
            cur = reference[cur];
            rank[cur] = r as i64;
        }
    } else {
        for (k, &i) in reference.iter().enumerate() {
            rank[i] = k as i64;
        }
    }
    rank
}

impl<const N: usize> Summaries<N> {
    /// The lane set's summaries from the rollouts' recorders (`recs[l]` for lane l; the padding
    /// lanes repeat the last).
    fn load(v: Avx2, recs: &[&SummaryRecorder]) -> Self {
        let get = |f: &dyn Fn(&SummaryRecorder) -> Real| -> F64x4 {
            v.array(std::array::from_fn(|l| f(recs[l.min(recs.len() - 1)])))
        };
        let r0 = recs[0];
        let period = r0.spec.period;
        let started = r0.row > r0.first_tail;
        let per_robot = |f: &dyn Fn(&SummaryRecorder, usize) -> Real| -> [F64x4; N] {
            std::array::from_fn(|i| get(&|r| if started { f(r, i) } else { 0.0 }))
        };
        Summaries {
            first_tail: r0.first_tail,
            row: r0.row,
            period,
            tol_path: get(&|r| r.spec.tol_path),
            tol_gap: get(&|r| r.spec.tol_gap),
            d_opt: get(&|r| r.spec.d_opt),
            t_tail: r0.t_tail,
            t_last: r0.t_last,
            last_err: get(&|r| r.last_err),
            tail_err: get(&|r| r.tail_err),
            candidate: get(&|r| r.candidate.unwrap_or(Real::NAN)),
            gap_min: get(&|r| r.gap_min),
            gap_max: get(&|r| r.gap_max),
            gap_err: get(&|r| r.gap_err),
            reference: std::array::from_fn(|l| {
                let r = recs[l.min(recs.len() - 1)];
                if started {
                    order_code(&ranks_of(&r.reference, period.is_some()), period.is_some())
                } else {
                    0
                }
            }),
            settled: std::array::from_fn(|l| recs[l.min(recs.len() - 1)].settled),
            rel_prev: per_robot(&|r, i| r.rel_prev[i]),
            rel_sum: per_robot(&|r, i| r.rel_sum[i]),
            r: get(&|r| r.spec.r),
            big_r: get(&|r| r.spec.big_r),
            tol_rate: get(&|r| r.spec.tol_rate),
            min_gap: get(&|r| r.min_gap),
            sep_since: get(&|r| r.sep_since.unwrap_or(Real::NAN)),
            path_since: get(&|r| r.path_since.unwrap_or(Real::NAN)),
            spacing_since: get(&|r| r.spacing_since.unwrap_or(Real::NAN)),
            rate_since: get(&|r| r.rate_since.unwrap_or(Real::NAN)),
            order_since: std::array::from_fn(|l| recs[l.min(recs.len() - 1)].order_since),
            order_prev: std::array::from_fn(|l| {
                let r = recs[l.min(recs.len() - 1)];
                if r.row > 0 {
                    order_code(&ranks_of(&r.order_prev, period.is_some()), period.is_some())
                } else {
                    0
                }
            }),
            rel_last: std::array::from_fn(|i| get(&|r| if r.row > 0 { r.rel_last[i] } else { 0.0 })),
            t_prev: r0.t_prev,
        }
    }

    /// Hands lane l's figures back to `recs[l]`.
    fn store(&self, recs: &mut [&mut SummaryRecorder]) {
        let closed = self.period.is_some();
        for (l, r) in recs.iter_mut().enumerate() {
            r.row = self.row;
            r.t_tail = self.t_tail;
            r.t_last = self.t_last;
            r.last_err = lane(self.last_err, l);
            r.tail_err = lane(self.tail_err, l);
            let c = lane(self.candidate, l);
            r.candidate = if c.is_nan() { None } else { Some(c) };
            r.gap_min = lane(self.gap_min, l);
            r.gap_max = lane(self.gap_max, l);
            r.gap_err = lane(self.gap_err, l);
            r.settled = self.settled[l];
            let some = |v: F64x4| {
                let c = lane(v, l);
                if c.is_nan() {
                    None
                } else {
                    Some(c)
                }
            };
            r.min_gap = lane(self.min_gap, l);
            r.sep_since = some(self.sep_since);
            r.path_since = some(self.path_since);
            r.spacing_since = some(self.spacing_since);
            r.rate_since = some(self.rate_since);
            r.order_since = self.order_since[l];
            r.t_prev = self.t_prev;
            if self.row > 0 {
                r.order_prev = reference_of(&code_ranks(self.order_prev[l], N), closed);
                r.rel_last = self.rel_last.iter().map(|&v| lane(v, l)).collect();
            }
            if self.row > self.first_tail {
                r.reference = reference_of(&code_ranks(self.reference[l], N), closed);
                r.rel_prev = self.rel_prev.iter().map(|&v| lane(v, l)).collect();
                r.rel_sum = self.rel_sum.iter().map(|&v| lane(v, l)).collect();
            }
        }
    }

    /// `SummaryRecorder::record` for the four rollouts' rows.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    fn record<const D: usize>(&mut self, t: Real, w: &[F64x4; N], w_star: F64x4, phi: &[[F64x4; D]; N]) {
        let v = w_star.token();
        // max over robots of |phi| (nalgebra's norm: the squares summed from the first), as the
        // square root of the largest square, as the scalar recorder takes it.
        let mut err_sq = v.splat(0.0);
        for p in phi {
            let mut sq = p[0] * p[0];
            for c in &p[1..] {
                sq = sq + *c * *c;
            }
            // f64::max(acc, e): the accumulator where e is NaN, as maxpd's second operand.
            err_sq = sq.max(err_sq);
        }
        let err = err_sq.sqrt();
        let (rank, codes) = ranks(w, self.period.is_some());
        // The gaps between neighbours in w order (and across the seam on a closed path, then
        // the first largest dropped), their error from d_opt, smallest and largest.
        let (mut gap_err, mut gap_min, mut gap_max) = (v.splat(0.0), v.splat(Real::NAN), v.splat(Real::NAN));
        if N >= 2 {
            let mut sorted = [v.splat(0.0); N];
            for (j, s) in sorted.iter_mut().enumerate() {
                for i in 0..N {
                    *s = F64x4::choose(rank[i][j], w[i], *s);
                }
            }
            let mut gaps = [v.splat(0.0); MAX_ROBOTS];
            for j in 1..N {
                gaps[j - 1] = sorted[j] - sorted[j - 1];
            }
            let mut count = N - 1;
            let mut dropped = [v.mask([false; WIDTH]); MAX_ROBOTS];
            if let Some(p) = self.period {
                gaps[count] = (sorted[0] + v.splat(p)) - sorted[N - 1];
                count += 1;
                // np.argmax: the first largest.
                for k in 0..count {
                    let mut first = v.mask([true; WIDTH]);
                    for j in 0..count {
                        let beats = if j < k {
                            gaps[k].gt(gaps[j])
                        } else if j > k {
                            gaps[k].ge(gaps[j])
                        } else {
                            continue;
                        };
                        first = first.and(beats);
                    }
                    dropped[k] = first;
                }
            }
            gap_err = v.splat(0.0);
            (gap_min, gap_max) = (v.splat(Real::INFINITY), v.splat(Real::NEG_INFINITY));
            for k in 0..count {
                let g = gaps[k];
                let e = (g - self.d_opt).abs();
                gap_err = F64x4::choose(dropped[k], v.splat(0.0), e).max(gap_err);
                gap_min = F64x4::choose(dropped[k], v.splat(Real::INFINITY), g).min(gap_min);
                gap_max = F64x4::choose(dropped[k], v.splat(Real::NEG_INFINITY), g).max(gap_max);
            }
        }
        let within = err.lt(self.tol_path).and(gap_err.lt(self.tol_gap));
        let none = self.candidate.is_nan();
        self.candidate =
            F64x4::choose(within, F64x4::choose(none, v.splat(t), self.candidate), v.splat(Real::NAN));
        (self.last_err, self.gap_err, self.gap_min, self.gap_max) = (err, gap_err, gap_min, gap_max);
        // The properties, as `SummaryRecorder::record_properties` updates them.
        // f64::min(acc, g): the accumulator where g is NaN, g where the accumulator is.
        let acc_nan = self.min_gap.is_nan();
        self.min_gap = F64x4::choose(acc_nan, gap_min, gap_min.min(self.min_gap));
        let above_r = gap_min.gt(self.r);
        self.sep_since = held_since(t, self.sep_since, above_r);
        self.path_since = held_since(t, self.path_since, err.lt(self.tol_path));
        let inside = above_r.and(gap_max.lt(self.big_r));
        self.spacing_since = held_since(t, self.spacing_since, inside);
        for l in 0..WIDTH {
            let code = codes[l] as u32;
            if self.row == 0 || code != self.order_prev[l] {
                self.order_since[l] = t;
                self.order_prev[l] = code;
            }
        }
        if self.row == 0 {
            for i in 0..N {
                self.rel_last[i] = w[i] - w_star;
            }
        } else {
            let mut dev = v.splat(0.0);
            for i in 0..N {
                let rel = w[i] - w_star;
                let d = law::wrap_opt(rel - self.rel_last[i], self.period);
                // f64::max(acc, |d|): the accumulator where |d| is NaN.
                dev = d.abs().max(dev);
                self.rel_last[i] = rel;
            }
            let dev = dev / v.splat(t - self.t_prev);
            self.rate_since = held_since(t, self.rate_since, dev.lt(self.tol_rate));
        }
        self.t_prev = t;
        if self.row >= self.first_tail {
            let first = self.row == self.first_tail;
            self.tail_err = if first { err } else { err.max(self.tail_err) };
            for l in 0..WIDTH {
                let code = codes[l] as u32;
                if first {
                    self.reference[l] = code;
                } else {
                    self.settled[l] &= code == self.reference[l];
                }
            }
            for i in 0..N {
                let rel = w[i] - w_star;
                if first {
                    self.rel_sum[i] = v.splat(0.0);
                } else {
                    let d = law::wrap_opt(rel - self.rel_prev[i], self.period);
                    self.rel_sum[i] = self.rel_sum[i] + d;
                }
                self.rel_prev[i] = rel;
            }
            if first {
                self.t_tail = t;
            }
        }
        self.t_last = t;
        self.row += 1;
    }
}

/// The robots' ranks by w in each lane (total order, ties by index: rank_i = #{k < i: w_k <=
/// w_i} + #{k > i: w_k < w_i}), as masks (`rank[i][j]`: the lanes where robot i has rank j),
/// and each lane's [`order_code`] (on a closed path relative to robot 0's rank). The one
/// piece of the lanes in 64-bit integers, which [`F64x4`] has no operations for: the raw
/// vectors, under the token `w` carries.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn ranks<const N: usize>(w: &[F64x4; N], closed: bool) -> ([[Mask4; N]; N], [i64; WIDTH]) {
    let v = w[0].token();
    let mut at = [[v.mask([false; WIDTH]); N]; N];
    // SAFETY: register-only AVX and AVX2 operations, on a CPU with AVX2 (the token `w`
    // carries). The `transmute` turns an `__m256i` into `[i64; WIDTH]`: the same 32 bytes,
    // every bit pattern a valid value of both.
    let codes = unsafe {
        // (Plain loops, not `array::from_fn`: its closures are not AVX2 code, so the intrinsics
        // in them would be calls.)
        let mut keys = [_mm256_setzero_si256(); N];
        for i in 0..N {
            let b = _mm256_castpd_si256(w[i].raw());
            let neg = _mm256_cmpgt_epi64(_mm256_setzero_si256(), b);
            keys[i] = _mm256_xor_si256(b, _mm256_and_si256(neg, _mm256_set1_epi64x(i64::MAX)));
        }
        let mut rank = [_mm256_setzero_si256(); N];
        for i in 0..N {
            let mut r = _mm256_set1_epi64x(i as i64);
            for k in 0..N {
                if k < i {
                    r = _mm256_add_epi64(r, _mm256_cmpgt_epi64(keys[k], keys[i]));
                } else if k > i {
                    r = _mm256_sub_epi64(r, _mm256_cmpgt_epi64(keys[i], keys[k]));
                }
            }
            rank[i] = r;
        }
        for i in 0..N {
            for j in 0..N {
                at[i][j] =
                    v.mask_of(_mm256_castsi256_pd(_mm256_cmpeq_epi64(rank[i], _mm256_set1_epi64x(j as i64))));
            }
        }
        // order_code in lanes: each rank (relative to robot 0's on a closed path, then
        // rem_euclid(N), the ranks' differences being within +-N) in 3 bits.
        let mut code = _mm256_setzero_si256();
        for i in 0..N {
            let mut r = rank[i];
            if closed {
                r = _mm256_sub_epi64(r, rank[0]);
                let neg = _mm256_cmpgt_epi64(_mm256_setzero_si256(), r);
                r = _mm256_add_epi64(r, _mm256_and_si256(neg, _mm256_set1_epi64x(N as i64)));
            }
            code = _mm256_or_si256(code, _mm256_sllv_epi64(r, _mm256_set1_epi64x(3 * i as i64)));
        }
        std::mem::transmute::<__m256i, [i64; WIDTH]>(code)
    };
    (at, codes)
}

/// What one lane set leaves per rollout: the step a lane went non-finite at, with its state
/// then (positions, w, w*), or `None` while finite.
type Failure<const D: usize> = Option<(u64, Vec<Vector<D>>, Vec<Real>, Real)>;

/// `steps` Euler steps of four rollouts of `N` robots: `x[i][d]`, `w[i]`, `w_star` by lane,
/// recording every state whose step index is a multiple of `every` into `sums`. Lanes not in
/// `live` are ignored (padding); a live lane that goes non-finite is noted in `failed`.
/// # Safety
/// The CPU must support AVX2 ([`available`]).
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn run<const N: usize, const D: usize, P: Path<D> + ?Sized>(
    path: &P,
    p: &Params<D>,
    x: &mut [[F64x4; D]; N],
    w: &mut [F64x4; N],
    w_star: &mut F64x4,
    dt: Real,
    step: u64,
    steps: u64,
    every: u64,
    mut sums: Option<&mut Summaries<N>>,
    live: &mut [bool; WIDTH],
    failed: &mut [Failure<D>; WIDTH],
) {
    let period = path.period();
    let v = Avx2::here();
    let g = LaneGains { k: p.k, speed: p.speed, kw_d: p.kwd, c_kw: p.ckw };
    let radii = Radii { r: p.r, r_top: p.r_top, big_r: p.big_r, cap: p.alpha_max };
    let (zero, dtv) = (v.splat(0.0), v.splat(dt));
    let (mut xs, mut ws) = (*x, *w);
    // The bookkeeping of `sim::clock::Clock`, in locals: held in a struct of vectors, it cost
    // this loop a quarter of its time (measured).
    let (mut step, mut phase, mut w_star_l) = (step, step % every, *w_star);
    let next_phase = |p: u64| if p + 1 == every { 0 } else { p + 1 };
    // Goes on while any live lane does (each lane's failure is noted as it happens).
    for _ in 0..steps {
        // mu_i: the pushes of the pairs (i, k), i < k, received in ascending partner order.
        let mut mu = [zero; N];
        if N >= 2 {
            let mut terms = [[zero; MAX_ROBOTS]; MAX_ROBOTS];
            for i in 0..N {
                for k in i + 1..N {
                    let push = law::push(p.paper, &radii, law::wrap_opt(ws[i] - ws[k], period));
                    terms[i][k] = push;
                    terms[k][i] = -push;
                }
            }
            for i in 0..N {
                let mut sum: Option<F64x4> = None;
                for (k, &t) in terms[i][..N].iter().enumerate() {
                    if k != i {
                        sum = Some(sum.map_or(t, |s| s + t));
                    }
                }
                // + 0: the +0 that `pair_sums` leaves where it skips zero terms (as in `lanes`).
                mu[i] = sum.unwrap_or(zero) + zero;
            }
        }
        // The path at every robot of every lane, eight values per evaluation.
        let mut f = [[zero; D]; N];
        let mut df = [[zero; D]; N];
        for base in (0..N).step_by(2) {
            let mut wl = [0.0; LANES];
            for j in 0..2.min(N - base) {
                wl[j * WIDTH..(j + 1) * WIDTH].copy_from_slice(&ws[base + j].to_array());
            }
            let (fv, dfv) = path.eval_lanes_inline(&wl);
            for j in 0..2.min(N - base) {
                for d in 0..D {
                    f[base + j][d] = v.array(std::array::from_fn(|l| fv[j * WIDTH + l][d]));
                    df[base + j][d] = v.array(std::array::from_fn(|l| dfv[j * WIDTH + l][d]));
                }
            }
        }
        // The law, lane by lane with each lane's gains.
        let law: [Terms<F64x4, D>; N] =
            std::array::from_fn(|i| law::terms(&g, &xs[i], ws[i], &f[i], &df[i], w_star_l, period, mu[i]));
        if phase == 0 {
            if let Some(s) = sums.as_deref_mut() {
                s.record(step as Real * dt, &ws, w_star_l, &law.map(|t| t.phi));
            }
        }
        let mut probe = zero;
        for i in 0..N {
            let (x, w, pr) = law::euler_update(&xs[i], ws[i], &law[i].ux, law[i].uw, dtv, period);
            (xs[i], ws[i], probe) = (x, w, probe + pr);
        }
        let bad = law::non_finite(probe).bits();
        if bad == 0 {
            (step, phase, w_star_l) =
                (step + 1, next_phase(phase), law::target_advanced(w_star_l, g.speed, dtv, period));
            continue;
        }
        // The state after the step, the target's included.
        (step, phase, w_star_l) =
            (step + 1, next_phase(phase), law::target_advanced(w_star_l, g.speed, dtv, period));
        for l in 0..WIDTH {
            if live[l] && bad & (1 << l) != 0 {
                live[l] = false;
                failed[l] = Some((
                    step,
                    (0..N).map(|i| Vector::<D>::from_fn(|d, _| lane(xs[i][d], l))).collect(),
                    (0..N).map(|i| lane(ws[i], l)).collect(),
                    lane(w_star_l, l),
                ));
            }
        }
        if !live.iter().any(|&v| v) {
            break;
        }
    }
    (*x, *w, *w_star) = (xs, ws, w_star_l);
}

/// Whether `sims` (1 to [`WIDTH`] rollouts) can step together in lanes: Euler runs of the same
/// path object, robots (at most [`MAX_ROBOTS`]), repulsion form, dt and step count.
fn fits<const D: usize>(sims: &mut [&mut PointSim<D>]) -> bool
where
    Builtin: Dispatch<D>,
{
    let Some((first, rest)) = sims.split_first_mut() else { return false };
    let (field, state, step, dt, euler) = first.lane_parts();
    let (path, kind, n, step, dt) = (field.path.clone(), field.repulsion.kind, state.w.len(), *step, dt);
    if !euler || n > MAX_ROBOTS {
        return false;
    }
    rest.iter_mut().all(|s| {
        let (f, st, s_step, s_dt, s_euler) = s.lane_parts();
        s_euler
            && Arc::ptr_eq(&f.path, &path)
            && f.repulsion.kind == kind
            && st.w.len() == n
            && *s_step == step
            && s_dt.to_bits() == dt.to_bits()
    })
}

/// Advances the rollouts of `sims` (1 to [`WIDTH`], one lane set) `steps` steps, recording
/// every `every`-th state into `recs` (one per rollout) when given: `None` when they cannot
/// step together ([`fits`]), else each rollout's result as [`PointSim::advance`] gives it.
pub(crate) fn advance(
    sims: &mut [AnyPointSim],
    recs: Option<&mut [SummaryRecorder]>,
    steps: u64,
    every: u64,
) -> Option<Vec<CoreResult<()>>> {
    let v = Avx2::detect()?;
    if sims.is_empty() || sims.len() > WIDTH {
        return None;
    }
    if let Some(r) = &recs {
        let r0 = &r[0];
        let same = r.iter().all(|q| {
            q.first_tail == r0.first_tail
                && q.targets.is_none()
                && q.row == r0.row
                && q.spec.period.map(f64::to_bits) == r0.spec.period.map(f64::to_bits)
        });
        if !same {
            return None;
        }
    }
    match &sims[0] {
        AnyPointSim::D2(_) => {
            let mut g: Vec<&mut PointSim<2>> = Vec::with_capacity(WIDTH);
            for s in sims.iter_mut() {
                let AnyPointSim::D2(s) = s else { return None };
                g.push(s);
            }
            advance_dim(v, &mut g, recs, steps, every)
        }
        AnyPointSim::D3(_) => {
            let mut g: Vec<&mut PointSim<3>> = Vec::with_capacity(WIDTH);
            for s in sims.iter_mut() {
                let AnyPointSim::D3(s) = s else { return None };
                g.push(s);
            }
            advance_dim(v, &mut g, recs, steps, every)
        }
    }
}

fn advance_dim<const D: usize>(
    v: Avx2,
    sims: &mut [&mut PointSim<D>],
    recs: Option<&mut [SummaryRecorder]>,
    steps: u64,
    every: u64,
) -> Option<Vec<CoreResult<()>>>
where
    Builtin: Dispatch<D>,
{
    if !fits(sims) {
        return None;
    }
    let n = sims[0].state().w.len();
    Some(match n {
        1 => advance_n::<1, D>(v, sims, recs, steps, every),
        2 => advance_n::<2, D>(v, sims, recs, steps, every),
        3 => advance_n::<3, D>(v, sims, recs, steps, every),
        _ => advance_n::<4, D>(v, sims, recs, steps, every),
    })
}

fn advance_n<const N: usize, const D: usize>(
    v: Avx2,
    sims: &mut [&mut PointSim<D>],
    recs: Option<&mut [SummaryRecorder]>,
    steps: u64,
    every: u64,
) -> Vec<CoreResult<()>>
where
    Builtin: Dispatch<D>,
{
    let b = sims.len();
    // Padding lanes repeat the last rollout.
    let at = |l: usize| l.min(b - 1);
    let field = sims[0].field().clone();
    let (dt, step) = {
        let (_, _, step, dt, _) = sims[0].lane_parts();
        (dt, *step)
    };
    let gains = |f: &dyn Fn(&PointSim<D>) -> Real| v.array(std::array::from_fn(|l| f(sims[at(l)])));
    let params = Params::<D> {
        k: std::array::from_fn(|d| gains(&|s| s.field().gains.k[d])),
        speed: gains(&|s| s.field().gains.speed),
        ckw: gains(&|s| s.field().gains.c * s.field().gains.kw),
        kwd: gains(&|s| s.field().gains.kw * s.field().gains.d),
        r: gains(&|s| s.field().repulsion.r),
        r_top: gains(&|s| s.field().repulsion.r_top),
        big_r: gains(&|s| s.field().repulsion.big_r),
        alpha_max: gains(&|s| s.field().repulsion.alpha_max),
        paper: field.repulsion.kind == RepulsionKind::Paper,
    };
    let mut x: [[F64x4; D]; N] =
        std::array::from_fn(|i| std::array::from_fn(|d| gains(&|s| s.state().x[i][d])));
    let mut w: [F64x4; N] = std::array::from_fn(|i| gains(&|s| s.state().w[i]));
    let mut w_star = gains(&|s| s.state().target.w_star);
    let mut sums = recs.as_deref().map(|r| Summaries::<N>::load(v, &r.iter().collect::<Vec<_>>()));
    let mut live: [bool; WIDTH] = std::array::from_fn(|l| l < b);
    let mut failed: [Failure<D>; WIDTH] = Default::default();
    struct Visit<'a, const N: usize, const D: usize> {
        params: &'a Params<D>,
        x: &'a mut [[F64x4; D]; N],
        w: &'a mut [F64x4; N],
        w_star: &'a mut F64x4,
        dt: Real,
        step: u64,
        steps: u64,
        every: u64,
        sums: Option<&'a mut Summaries<N>>,
        live: &'a mut [bool; WIDTH],
        failed: &'a mut [Failure<D>; WIDTH],
    }
    impl<const N: usize, const D: usize> PathVisitor<D> for Visit<'_, N, D> {
        type Output = ();
        fn visit<P: Path<D> + ?Sized>(self, path: &P) {
            // SAFETY: the CPU has AVX2: the token the values carry, from `Avx2::detect`.
            unsafe {
                run::<N, D, P>(
                    path,
                    self.params,
                    self.x,
                    self.w,
                    self.w_star,
                    self.dt,
                    self.step,
                    self.steps,
                    self.every.max(1),
                    self.sums,
                    self.live,
                    self.failed,
                )
            }
        }
    }
    Builtin::dispatch(
        &*field.path,
        Visit {
            params: &params,
            x: &mut x,
            w: &mut w,
            w_star: &mut w_star,
            dt,
            step,
            steps,
            every,
            sums: sums.as_mut(),
            live: &mut live,
            failed: &mut failed,
        },
    );
    if let (Some(s), Some(r)) = (&sums, recs) {
        s.store(&mut r.iter_mut().collect::<Vec<_>>());
    }
    let mut out = Vec::with_capacity(b);
    for (l, sim) in sims.iter_mut().enumerate() {
        let finite = failed[l].is_none();
        {
            let (_, state, s_step, _, _) = sim.lane_parts();
            if let Some((at, xs, ws, wss)) = failed[l].take() {
                (*s_step, state.target.w_star) = (at, wss);
                state.x.copy_from_slice(&xs);
                state.w.copy_from_slice(&ws);
            } else {
                *s_step = step + steps;
                state.target.w_star = lane(w_star, l);
                for i in 0..N {
                    state.w[i] = lane(w[i], l);
                    state.x[i] = Vector::<D>::from_fn(|d, _| lane(x[i][d], l));
                }
            }
        }
        out.push(sim.lanes_done(finite));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::Integrator;
    use crate::path::{AnyPath, PathSpec};
    use crate::sim::{Batch, PointSimSpec, RunSummary, SummarySpec};
    use std::f64::consts::PI;

    fn lcg(z: &mut u64) -> f64 {
        *z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*z >> 11) as f64 / (1u64 << 53) as f64
    }

    fn specs(path: &AnyPath, n: usize, b: usize, kind: RepulsionKind, seed: u64) -> Vec<PointSimSpec> {
        let mut z = seed;
        let dim = path.dim();
        let deg = PI / 180.0;
        (0..b)
            .map(|_| {
                let w0: Vec<f64> = (0..n).map(|i| 0.2 + 0.25 * i as f64 + 0.1 * lcg(&mut z)).collect();
                let x0: Vec<f64> = (0..n * dim).map(|_| 4.0 * lcg(&mut z) - 2.0).collect();
                PointSimSpec {
                    path: path.clone(),
                    x0,
                    w0,
                    w_star0: lcg(&mut z),
                    dt: 0.1,
                    integrator: Integrator::Euler,
                    k: vec![1.0 + 2.0 * lcg(&mut z)],
                    speed: if lcg(&mut z) < 0.5 { -1.0 } else { 0.7 },
                    kw: 0.5 + 0.5 * lcg(&mut z),
                    d: 0.5 + lcg(&mut z),
                    c: if lcg(&mut z) < 0.5 { None } else { Some(lcg(&mut z)) },
                    coordination: crate::design::Coordination::Uniform,
                    d_opt: (28.0 + 4.0 * lcg(&mut z)) * deg,
                    repulsion: kind,
                    r: (14.0 + 2.0 * lcg(&mut z)) * deg,
                    r_top: 5.0 * deg,
                    big_r: (45.0 + 5.0 * lcg(&mut z)) * deg,
                    alpha_max: 10.0,
                    threads: Some(1),
                }
            })
            .collect()
    }

    fn summary_spec(sim: &AnyPointSim, rows: usize, period: Option<f64>) -> SummarySpec {
        let _ = sim;
        SummarySpec {
            rows,
            tail: 0.3,
            tol_path: 0.05,
            tol_gap: 0.01,
            d_opt: 0.5,
            period,
            speed: -1.0,
            r: 0.26,
            r_top: 0.09,
            big_r: 0.8,
            tol_rate: 0.05,
        }
    }

    fn bits(s: &RunSummary) -> Vec<u64> {
        [
            s.final_path_error,
            s.tail_path_error,
            s.final_gap_min,
            s.final_gap_max,
            s.max_gap_error,
            s.converged_at,
            s.w_rate,
            s.duration,
            s.order_settled as u8 as f64,
        ]
        .map(f64::to_bits)
        .to_vec()
    }

    /// The properties' figures of `s`, as bits.
    fn property_bits(s: &RunSummary) -> Vec<u64> {
        [
            s.min_w_gap,
            s.separation_since,
            s.path_since,
            s.spacing_since,
            s.order_since,
            s.rate_error,
            s.rate_since,
            s.path_pass as u8 as f64,
            s.rate_pass as u8 as f64,
            s.spacing_pass as u8 as f64,
            s.separation_pass as u8 as f64,
            s.separation_top_pass as u8 as f64,
            s.order_pass as u8 as f64,
        ]
        .map(f64::to_bits)
        .to_vec()
    }

    #[test]
    fn lane_sets_equal_rollouts_stepped_one_by_one() {
        if !available() {
            return;
        }
        let paths = [
            PathSpec::Circle { center: [0.0, 0.0], radius: 1.8 }.build().unwrap(),
            PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
            PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
        ];
        for (case, path) in paths.iter().enumerate() {
            for n in 1..=4 {
                for kind in [RepulsionKind::Bounded, RepulsionKind::Paper] {
                    let b = 7;
                    let specs = specs(path, n, b, kind, (case * 10 + n) as u64);
                    let (steps, every) = (150u64, 3u64);
                    let rows = (steps / every) as usize + 1;
                    let period = path.period();
                    let sims: Vec<AnyPointSim> = specs.iter().map(|s| s.build().unwrap()).collect();
                    let sum_specs: Vec<SummarySpec> =
                        sims.iter().map(|s| summary_spec(s, rows, period)).collect();
                    let mut batch = Batch::new(sims.clone(), Some(sum_specs.clone()), Some(1)).unwrap();
                    // In two calls, as Python's chunks come.
                    batch.advance(70, every, 0, false, Default::default()).unwrap();
                    batch.advance(80, every, 0, true, Default::default()).unwrap();
                    let got = batch.summaries().unwrap();
                    for (k, (mut sim, spec)) in sims.into_iter().zip(sum_specs).enumerate() {
                        let mut rec = SummaryRecorder::new(spec);
                        sim.advance(steps, every, &mut rec).unwrap();
                        sim.snapshot(&mut rec);
                        let label = format!("case {case} n {n} {kind:?} rollout {k}");
                        assert_eq!(bits(&rec.summary()), bits(&got[k]), "{label}");
                        assert_eq!(property_bits(&rec.summary()), property_bits(&got[k]), "{label}");
                        let (a, b) = (sim.state_flat(), batch.sims()[k].state_flat());
                        let same = a.0.iter().zip(&b.0).all(|(p, q)| p.to_bits() == q.to_bits())
                            && a.1.iter().zip(&b.1).all(|(p, q)| p.to_bits() == q.to_bits())
                            && a.2.to_bits() == b.2.to_bits();
                        assert!(same, "{label}: {a:?} vs {b:?}");
                        assert_eq!(sim.steps_done(), batch.sims()[k].steps_done());
                    }
                }
            }
        }
    }

    #[test]
    fn one_rollout_going_non_finite_is_reported_alone() {
        if !available() {
            return;
        }
        // sqrt(w), log(w): leaves its domain at w <= 0, where rollout 2's lower robot drifts.
        let path = PathSpec::Expression {
            coords: vec!["sqrt(w)".into(), "log(w)".into()],
            derivatives: vec![None, None],
            period: None,
            constants: vec![],
        }
        .build()
        .unwrap();
        let mut specs = specs(&path, 2, 6, RepulsionKind::Bounded, 5);
        for (k, s) in specs.iter_mut().enumerate() {
            s.w0 = vec![3.0, 3.6];
            s.x0 = vec![3f64.sqrt(), 3f64.ln(), 3.6f64.sqrt(), 3.6f64.ln()];
            (s.speed, s.w_star0) = if k == 2 { (-1.0, 3.0) } else { (0.2, 3.3) };
        }
        let sims: Vec<AnyPointSim> = specs.iter().map(|s| s.build().unwrap()).collect();
        let mut batch = Batch::new(sims.clone(), None, Some(1)).unwrap();
        let err = batch.advance(200, 1, 0, true, Default::default()).unwrap_err().to_string();
        let mut one = sims[2].clone();
        let alone = one.advance(200, 1, &mut crate::sim::Discard).unwrap_err().to_string();
        assert!(err.contains("rollout 2:"), "{err}");
        assert_eq!(err.replace("rollout 2: ", ""), alone);
        for k in [0, 1, 3, 4, 5] {
            let mut s = sims[k].clone();
            s.advance(200, 1, &mut crate::sim::Discard).unwrap();
            assert_eq!(s.state_flat(), batch.sims()[k].state_flat(), "rollout {k}");
        }
    }
}
