//! Neighbour sums mu_i = sum_k alpha(|w_ik|) sign(w_ik) over the w-neighbourhood of each robot.

use crate::bucket;
pub(crate) use crate::bucket::{before, by_w, Idx, Sortable};
#[cfg(target_arch = "x86_64")]
use crate::lane::{Avx2, F64x4, Lane, WIDTH};
use crate::law::wrapped_diff;
use crate::math::Real;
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

/// Adds mu_i for every robot into `mu` (zeroed by the caller), each pair once: alpha and the
/// direction are antisymmetric in (i, k), and robot i still receives its terms in ascending k,
/// the order of [`repulsion_sums`], so the bits are the same.
#[inline(always)]
pub fn pair_sums(w: &[Real], period: Option<Real>, rep: &Repulsion, mu: &mut [Real]) {
    let n = w.len();
    for i in 0..n {
        for k in i + 1..n {
            let d = wrapped_diff(w[i], w[k], period);
            let a = rep.alpha(d.abs());
            if a != 0.0 {
                let push = a * direction(d, i, k);
                mu[i] += push;
                mu[k] -= push;
            }
        }
    }
}

/// Platoons up to this size sum over all pairs (cheaper than sorting, and the reference's
/// summation order); larger ones walk the sorted order.
pub const BRUTE_FORCE_MAX: usize = 32;

/// The sorted order of w, kept between evaluations so that it can be repaired cheaply, and the
/// rank of every robot in it. Once prepared, each robot's sum is independent of the others',
/// so sums can be computed in any order or in parallel with bit-identical results.
///
/// On a closed path the order is circular: it starts at position `start` (the smallest w) and
/// wraps around the end of the array, so robots crossing the seam at +-period/2 only move
/// `start`, instead of shifting the whole array every step.
#[derive(Debug, Clone, Default)]
pub struct Neighborhood {
    order: Vec<Idx>,
    rank: Vec<Idx>,
    /// Position in `order` of the smallest w (0 on open paths).
    start: usize,
    sorted: bool,
    /// Small platoons: every sum, computed in `prepare` pair by pair.
    sums: Vec<Real>,
    /// Sorted platoons: every sum by logical position (0 at `start`), computed in `prepare`
    /// (see [`Neighborhood::fill_sums`]).
    by_position: Vec<Real>,
    /// The counting sort's counters and second order.
    scratch: Scratch,
}

impl Neighborhood {
    /// Sorts the robots by w (repairing the previous order) when the platoon is large enough
    /// for the sorted walk to pay; with `parallel`, on the current rayon pool (the order is the
    /// same either way: the unique one by w, ties by index).
    pub fn prepare(&mut self, w: &[Real], period: Option<Real>, rep: &Repulsion, parallel: bool) {
        let n = w.len();
        self.sorted = n > BRUTE_FORCE_MAX && period.is_none_or(|p| 2.0 * rep.big_r < p);
        if !self.sorted {
            self.sums.clear();
            self.sums.resize(n, 0.0);
            pair_sums(w, period, rep, &mut self.sums);
            return;
        }
        self.start = sort(
            w,
            &mut self.order,
            &mut self.rank,
            self.start,
            period.is_some(),
            parallel,
            &mut self.scratch,
        );
        self.fill_sums(w, period, rep, parallel);
    }

    /// Takes `order` (robots by position, circular from `start` on a closed path) as the
    /// previous order, for the next [`Neighborhood::prepare`] to repair.
    pub(crate) fn adopt(&mut self, order: &[Idx], start: usize) {
        self.order.clear();
        self.order.extend_from_slice(order);
        self.rank.resize(order.len(), 0);
        for (p, &i) in order.iter().enumerate() {
            self.rank[i as usize] = p as Idx;
        }
        self.start = start;
    }

    /// Every robot's sum by logical position in the sorted order, in a pass over positions in
    /// chunks: each chunk copies w of its positions (and 3 more on each side) into sorted order
    /// first, so a robot's neighbours are its neighbours in memory. With AVX2, four positions per
    /// vector: the terms of the two nearest robots on each side, masked beyond R, summed in the
    /// walk's order (behind, then ahead, nearest first), so the same bits as
    /// [`Neighborhood::walk`]; positions within 3 of the seam or the ends, ones whose third
    /// neighbour on a side is still within R (crowded platoons) and ones with a neighbour at
    /// exactly the same w (the push's direction then goes by index) take the walk.
    fn fill_sums(&mut self, w: &[Real], period: Option<Real>, rep: &Repulsion, parallel: bool) {
        let n = w.len();
        let mut by_position = std::mem::take(&mut self.by_position);
        by_position.resize(n, 0.0);
        let this = &*self;
        let fill = |l0: usize, out: &mut [Real]| {
            // w of positions l0 - HALO .. l0 + len + HALO (within 0..n), in sorted order
            // (robots whose walk goes further are walked).
            let first = l0.saturating_sub(HALO);
            let end = (l0 + out.len() + HALO).min(n);
            let ws: Vec<Real> =
                (first..end).map(|l| w[this.order[physical(l, this.start, n)] as usize]).collect();
            this.sums_at(l0, out, &ws, first, w, period, rep)
        };
        if parallel {
            by_position.par_chunks_mut(PAR_SCAN).enumerate().for_each(|(c, out)| fill(c * PAR_SCAN, out));
        } else {
            for (c, out) in by_position.chunks_mut(PAR_SCAN).enumerate() {
                fill(c * PAR_SCAN, out);
            }
        }
        self.by_position = by_position;
    }

    /// Sums of the logical positions `l0..l0 + out.len()` (see [`Neighborhood::fill_sums`]);
    /// `ws[k]` is w at logical position `first + k`, for every position within [`HALO`] of them.
    #[allow(clippy::too_many_arguments)]
    fn sums_at(
        &self,
        l0: usize,
        out: &mut [Real],
        ws: &[Real],
        first: usize,
        w: &[Real],
        period: Option<Real>,
        rep: &Repulsion,
    ) {
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::available() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.sums_at_avx2(l0, out, ws, first, w, period, rep) };
        }
        let _ = (ws, first);
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.walk_position(l0 + j, w, period, rep);
        }
    }

    /// The walk's sum for the robot at logical position `l`.
    #[inline(always)]
    fn walk_position(&self, l: usize, w: &[Real], period: Option<Real>, rep: &Repulsion) -> Real {
        let (order, n) = (&self.order[..w.len()], w.len());
        walk(
            physical(l, self.start, n),
            self.start,
            n,
            |q| (order[q] as usize, w[order[q] as usize]),
            period,
            rep,
        )
    }

    /// [`Neighborhood::sums_at`] four positions per AVX2 vector.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn sums_at_avx2(
        &self,
        l0: usize,
        out: &mut [Real],
        ws: &[Real],
        first: usize,
        w: &[Real],
        period: Option<Real>,
        rep: &Repulsion,
    ) {
        let mut j = 0;
        while j < out.len() {
            let l = l0 + j;
            // Whole blocks only (the copy `ws` has no seam inside: it ends at the logical ends).
            if j + WIDTH > out.len() {
                out[j] = self.walk_position(l, w, period, rep);
                j += 1;
                continue;
            }
            let (sum, walk) = sums_lanes(ws, l - first, 0, ws.len(), rep);
            let sums = sum.to_array();
            for lane in 0..WIDTH {
                out[j + lane] = if walk & (1 << lane) != 0 {
                    self.walk_position(l + lane, w, period, rep)
                } else {
                    sums[lane]
                };
            }
            j += WIDTH;
        }
    }

    /// The robots in sorted order, from the smallest w (after a [`Neighborhood::prepare`] of
    /// a sorted platoon).
    #[cfg(test)]
    pub(crate) fn logical_order(&self) -> Vec<usize> {
        let n = self.order.len();
        (0..n).map(|l| self.order[physical(l, self.start, n)] as usize).collect()
    }

    /// mu_i of robot `i`: the sum over robots within R (by the sorted order, or over all pairs
    /// for small platoons), computed by the last [`Neighborhood::prepare`].
    #[inline(always)]
    pub fn sum(&self, i: usize) -> Real {
        if !self.sorted {
            return self.sums[i];
        }
        self.by_position[logical(self.rank[i] as usize, self.start, self.by_position.len())]
    }
}

/// The sum of the robot at (physical) position `p` of a sorted order of `n` robots, circular
/// from position `start` on a closed path, walking the order both ways from it: `at(q)` is the
/// index and the w of the robot at position q.
#[inline(always)]
pub(crate) fn walk(
    p: usize,
    start: usize,
    n: usize,
    at: impl Fn(usize) -> (usize, Real),
    period: Option<Real>,
    rep: &Repulsion,
) -> Real {
    match rep.kind {
        RepulsionKind::Bounded => walk_with(p, start, n, at, period, rep.big_r, |s| rep.alpha_bounded(s)),
        RepulsionKind::Paper => walk_with(p, start, n, at, period, rep.big_r, |s| rep.alpha_paper(s)),
    }
}

/// [`walk`] with `alpha` on [0, R].
#[inline(always)]
fn walk_with(
    p: usize,
    start: usize,
    n: usize,
    at: impl Fn(usize) -> (usize, Real),
    period: Option<Real>,
    big_r: Real,
    alpha: impl Fn(Real) -> Real,
) -> Real {
    let (i, wi) = at(p);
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
    // The walk's distance is the wrapped difference itself, to the bit: w_i - w_k (+ period
    // past the seam, at `start`) is what `wrap` computes within R.
    let (mut q, mut off) = (p, 0.0);
    loop {
        if q == start {
            if !closed {
                break;
            }
            off = per;
        }
        q = if q == 0 { n - 1 } else { q - 1 };
        if q == p {
            break;
        }
        let (k, wk) = at(q);
        let d = wi - wk + off;
        if d > big_r {
            break;
        }
        sum += term(k, d);
    }
    let (mut q, mut off) = (p, 0.0);
    loop {
        q = if q + 1 == n { 0 } else { q + 1 };
        if q == start {
            if !closed {
                break;
            }
            off = per;
        }
        if q == p {
            break;
        }
        let (k, wk) = at(q);
        let ahead = wk - wi + off;
        if ahead > big_r {
            break;
        }
        sum += term(k, -ahead);
    }
    sum
}

/// The walk's sums of four consecutive positions of a sorted array of w, `ws[at..at + 4]`,
/// from their neighbours within `ws[lo..hi]` (a stretch sorted without a seam): the terms of
/// every robot within R on each side, in the walk's order (behind, then ahead, nearest
/// first), so the same bits; the four lanes go on together while any of them does, each adding
/// nothing once its own walk has stopped. Also a mask (bit per lane) of the positions the walk
/// must do instead: ones whose walk would go past `lo` or `hi` (the seam or the ends of the
/// stretch) and ones with a neighbour at exactly the same w (the push's direction then goes by
/// index).
///
/// Panics unless `lo <= at` and `at + 4 <= hi <= ws.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn sums_lanes(ws: &[Real], at: usize, lo: usize, hi: usize, rep: &Repulsion) -> (F64x4, i32) {
    assert!(lo <= at && at + WIDTH <= hi && hi <= ws.len());
    let v = Avx2::here();
    let (big_r, zero) = (v.splat(rep.big_r), v.splat(0.0));
    let paper = rep.kind == RepulsionKind::Paper;
    let (r, near) = (v.splat(rep.r), v.splat(if paper { rep.alpha_max } else { 1.0 }));
    let (plus, minus) = (v.splat(1.0), v.splat(-1.0));
    let wi = v.load(ws[at..at + WIDTH].try_into().expect("four entries"));
    let mut sum = zero;
    let mut odd = v.mask([false; WIDTH]);
    for side in 0..2 {
        // The walk goes on while `!(d > R)` (NaN goes on, as there).
        let mut on = v.mask([true; WIDTH]);
        let mut k = 1;
        loop {
            let inside = if side == 0 { at >= lo + k } else { at + WIDTH + k <= hi };
            if !inside {
                // Past the stretch: the lanes still walking are left to the walk.
                odd = odd.or(on);
                break;
            }
            let from = if side == 0 { at - k } else { at + k };
            // SAFETY: entries from..from + WIDTH lie within lo..hi, so within ws: behind,
            // from = at - k >= lo; ahead, from + WIDTH = at + WIDTH + k <= hi (`inside`).
            let wk = unsafe { v.load_unchecked(ws, from) };
            // (w_i - w_k) + 0 behind, (w_k - w_i) + 0 ahead: the walk's `+ off` only turns a
            // -0 into +0, and a zero difference is a tie, left to the walk.
            let gap = if side == 0 { wi - wk } else { wk - wi };
            on = on.and(gap.not_gt(big_r));
            if on.bits() == 0 {
                // Every lane's walk stopped here: nothing more to add on this side.
                break;
            }
            // Behind, d = gap; ahead, d = -gap (`term(k, -ahead)`).
            let d = if side == 0 { gap } else { -gap };
            odd = odd.or(on.and(d.eq(zero)));
            let s = d.abs();
            // Within r alpha is its maximum (in a crowd, most neighbours): no division then.
            let saturated = s.le(r);
            let a = if on.and_not(saturated).bits() == 0 {
                near
            } else if paper {
                crate::law::alpha(true, &rep.radii(s), s)
            } else {
                crate::law::alpha(false, &rep.radii(s), s)
            };
            let dir = F64x4::choose(d.gt(zero), plus, minus);
            // A lane whose walk stopped adds +0, which changes no sum (a sum is never -0).
            sum = sum + (a * dir).keep(on);
            k += 1;
        }
    }
    (sum, odd.bits())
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
        *m = hood.sum(i);
    }
}

/// The position in the order array of logical position `l` (0 at `start`) of a circular order
/// of `n`, and back.
#[inline(always)]
pub(crate) fn physical(l: usize, start: usize, n: usize) -> usize {
    if l + start >= n {
        l + start - n
    } else {
        l + start
    }
}

/// See [`physical`].
#[inline(always)]
pub(crate) fn logical(p: usize, start: usize, n: usize) -> usize {
    if p >= start {
        p - start
    } else {
        p + n - start
    }
}

/// Sorts every robot by w, ties by index (a total order: the same result serial or in
/// parallel), and rebuilds the rank table.
fn full_sort(w: &[Real], order: &mut Vec<Idx>, rank: &mut Vec<Idx>, parallel: bool) {
    let n = w.len();
    *order = sorted_by_w(n, |i| (w[i], i as Idx), parallel);
    rank.resize(n, 0);
    for (p, &i) in order.iter().enumerate() {
        rank[i as usize] = p as Idx;
    }
}

/// The robots' order as an index array (and its rank table).
struct Order<'a> {
    w: &'a [Real],
    order: &'a mut [Idx],
    rank: &'a mut [Idx],
}

impl Sortable for Order<'_> {
    #[inline(always)]
    fn before(&self, p: usize, q: usize) -> bool {
        let (a, b) = (self.order[p], self.order[q]);
        before(self.w[a as usize], self.w[b as usize], a, b)
    }
    #[inline(always)]
    fn swap(&mut self, p: usize, q: usize) {
        self.order.swap(p, q);
        self.rank[self.order[p] as usize] = p as Idx;
        self.rank[self.order[q] as usize] = q as Idx;
    }
    #[inline(always)]
    fn key(&self, p: usize) -> Real {
        self.w[self.order[p] as usize]
    }
    #[inline(always)]
    fn id(&self, p: usize) -> Idx {
        self.order[p]
    }
}

/// Sorts `order` (and its `rank` table) into the order of `w`, circular from the returned
/// start on a closed path: the previous order repaired when few robots changed places
/// (one scan of adjacent pairs, parallel with `parallel`, plus work proportional to the robots
/// out of place), else counted into buckets ([`bucket::sort_into`]), or sorted from scratch when
/// there is no previous order.
fn sort(
    w: &[Real],
    order: &mut Vec<Idx>,
    rank: &mut Vec<Idx>,
    start: usize,
    circular: bool,
    parallel: bool,
    scratch: &mut Scratch,
) -> usize {
    let n = w.len();
    if order.len() != n || rank.len() != n || start >= n.max(1) {
        full_sort(w, order, rank, parallel);
        return 0;
    }
    if n < 2 {
        return 0;
    }
    let mut seq = Order { w, order, rank };
    let bad = descents(&seq, n, circular, parallel);
    if bucket::repairs(bad.len(), n) {
        if let Some(start) = fix(&mut seq, n, start, circular, bad) {
            return start;
        }
    }
    if bucket::strategy() == bucket::Strategy::Repair {
        full_sort(w, order, rank, parallel);
    } else {
        // Into the second order, then swapped with the first (the rank table rebuilt).
        let mut into = std::mem::take(&mut scratch.order);
        into.resize(n, 0);
        let key = |p: usize| w[order[p] as usize];
        bucket::sort_into(n, start, key, &mut scratch.counts, OrderInto { w, from: order, to: &mut into });
        scratch.order = std::mem::replace(order, into);
        for (p, &i) in order.iter().enumerate() {
            rank[i as usize] = p as Idx;
        }
    }
    0
}

/// The counting sort's counters and the second order it sorts into, kept between calls (two
/// 32-bit words per robot).
#[derive(Debug, Clone, Default)]
struct Scratch {
    counts: Vec<u32>,
    order: Vec<Idx>,
}

/// The robots' order (`from`, an index array) counting-sorted into a second one (`to`).
struct OrderInto<'a> {
    w: &'a [Real],
    from: &'a [Idx],
    to: &'a mut [Idx],
}

impl Sortable for OrderInto<'_> {
    #[inline(always)]
    fn before(&self, p: usize, q: usize) -> bool {
        let (a, b) = (self.to[p], self.to[q]);
        before(self.w[a as usize], self.w[b as usize], a, b)
    }
    #[inline(always)]
    fn swap(&mut self, p: usize, q: usize) {
        self.to.swap(p, q);
    }
    #[inline(always)]
    fn key(&self, p: usize) -> Real {
        self.w[self.to[p] as usize]
    }
    #[inline(always)]
    fn id(&self, p: usize) -> Idx {
        self.to[p]
    }
}

impl bucket::Placed for OrderInto<'_> {
    #[inline(always)]
    fn put(&mut self, from: usize, to: usize) {
        self.to[to] = self.from[from];
    }
}

/// The positions of `seq` (of `n` robots) whose robot sorts before its predecessor's
/// (circularly on closed paths), in one scan of adjacent pairs (parallel with `parallel`).
pub(crate) fn descents(seq: &(impl Sortable + Sync), n: usize, circular: bool, parallel: bool) -> Vec<usize> {
    if n < 2 {
        return Vec::new();
    }
    let descends = |m: &usize| seq.before(*m, if *m == 0 { n - 1 } else { *m - 1 });
    let first = if circular { 0 } else { 1 };
    if parallel {
        (first..n).into_par_iter().with_min_len(PAR_SCAN).filter(descends).collect()
    } else {
        (first..n).filter(descends).collect()
    }
}

/// `0..n` sorted by `key` (w and robot index) in [`by_w`]'s total order, so the same result
/// serial or in parallel.
pub(crate) fn sorted_by_w(n: usize, key: impl Fn(usize) -> (Real, Idx) + Sync, parallel: bool) -> Vec<Idx> {
    let by = |a: &Idx, b: &Idx| {
        let ((wa, ia), (wb, ib)) = (key(*a as usize), key(*b as usize));
        by_w(wa, wb, ia, ib)
    };
    let mut order: Vec<Idx> = (0..n as Idx).collect();
    if parallel {
        order.par_sort_unstable_by(by);
    } else {
        order.sort_unstable_by(by);
    }
    order
}

/// Sorts `seq` (of `n` robots, circular from `start` on a closed path) given `bad`, every
/// position whose robot sorts before its predecessor's (circularly on closed paths; from 1 on
/// open ones), and returns the new start; `None` when it is too scrambled to be worth it.
///
/// A circularly sorted order has one descent, at its start (the seam); robots that crossed the
/// seam only move it. Other descents are robots out of place: they are fixed by insertion in
/// the circular order from each of them only.
pub(crate) fn fix(
    seq: &mut impl Sortable,
    n: usize,
    start: usize,
    circular: bool,
    mut bad: Vec<usize>,
) -> Option<usize> {
    // The new start: the smallest robot among the descents (the old start when there are
    // none left, e.g. all robots at one w on an open path, or `n` equal values).
    let start = if circular {
        let s = bad.iter().copied().reduce(|a, b| if seq.before(b, a) { b } else { a });
        match s {
            Some(s) => {
                bad.retain(|&m| m != s);
                s
            }
            None => start,
        }
    } else {
        0
    };
    if bad.is_empty() {
        return Some(start);
    }
    // Insertion sort in logical positions (0 at `start`) visiting only what can have changed:
    // after a position whose robot moved, the next one (its predecessor changed); otherwise
    // the next out-of-place one.
    let phys = |l: usize| physical(l, start, n);
    let mut out_of_place: Vec<usize> = bad.iter().map(|&m| logical(m, start, n)).collect();
    out_of_place.sort_unstable();
    let budget = 4 * n;
    let mut moves = 0usize;
    let mut next = 0usize;
    for &m in &out_of_place {
        if m < next {
            continue;
        }
        let mut j = m;
        while j < n {
            let mut k = j;
            while k > 0 && seq.before(phys(k), phys(k - 1)) {
                seq.swap(phys(k), phys(k - 1));
                k -= 1;
                moves += 1;
            }
            if moves > budget {
                return None;
            }
            j += 1;
            if k == j - 1 {
                break;
            }
        }
        next = j;
    }
    Some(start)
}

/// Positions per parallel task of the order scans and the sums (small enough that 10^4 robots
/// still split evenly over a few threads).
const PAR_SCAN: usize = 2048;

/// The margin of sorted w each chunk of positions copies for the vectorised sums
/// ([`Neighborhood`]'s): robots with more neighbours than this within R on a side are walked.
pub(crate) const HALO: usize = 8;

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
                // Sorted, read circularly from its start.
                let logical: Vec<usize> = (0..n).map(|l| hood.order[(hood.start + l) % n] as usize).collect();
                assert!(logical.windows(2).all(|p| w[p[0]] <= w[p[1]]));
                assert!((0..n).all(|q| hood.rank[hood.order[q] as usize] as usize == q));
            }
        }
    }

    #[test]
    fn sums_by_position_equal_the_walk_bit_for_bit() {
        // Spread platoons (one or two neighbours within R: the vector path) and crowded ones
        // (the walk), ties and robots at the seam, both alpha forms, open and closed paths.
        let mut seed = 7u64;
        for (case, period) in [Some(TAU), None, Some(3.0)].into_iter().enumerate() {
            for kind in [RepulsionKind::Bounded, RepulsionKind::Paper] {
                for (n, radius) in [(400usize, 1.4), (1000, 1.4), (333, 2.6), (200, 6.0)] {
                    let span = period.unwrap_or(4.0);
                    let gap = span / n as f64;
                    let rep = Repulsion::new(kind, 0.5 * gap, 0.1 * gap, radius * gap, 10.0).unwrap();
                    let mut w: Vec<f64> = (0..n)
                        .map(|i| -span / 2.0 + gap * (i as f64 + 0.3 * (lcg(&mut seed) - 0.5)))
                        .collect();
                    w[100] = w[101];
                    w[150] = -0.0;
                    w[151] = 0.0;
                    if let Some(p) = period {
                        w[0] = -p / 2.0;
                        w[n - 1] = p / 2.0 - 1e-3 * gap;
                    }
                    // Scramble the storage order: positions and indices differ.
                    for i in (1..n).rev() {
                        w.swap(i, (lcg(&mut seed) * (i + 1) as f64) as usize);
                    }
                    let mut hood = Neighborhood::default();
                    for parallel in [false, true] {
                        hood.prepare(&w, period, &rep, parallel);
                        assert!(hood.sorted);
                        for l in 0..n {
                            let (got, want) = (hood.by_position[l], hood.walk_position(l, &w, period, &rep));
                            assert_eq!(
                                got.to_bits(),
                                want.to_bits(),
                                "case {case} {kind:?} n {n} R {radius} pos {l}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn repaired_order_follows_a_platoon_across_the_seam() {
        // A platoon turning both ways, robots crossing the seam every step, a few swapping
        // places: the repaired circular order gives the brute-force sums each step.
        let mut seed = 9u64;
        let rep = Repulsion::new(RepulsionKind::Bounded, 0.02, 0.005, 0.05, 10.0).unwrap();
        for speed in [0.013, -0.021] {
            let n = 300;
            let mut w: Vec<f64> = (0..n).map(|i| -PI + TAU * i as f64 / n as f64).collect();
            let mut hood = Neighborhood::default();
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            for step in 0..60 {
                for (i, wi) in w.iter_mut().enumerate() {
                    let jitter = if i % 17 == step % 17 { (lcg(&mut seed) - 0.5) * 0.05 } else { 0.0 };
                    *wi = crate::law::wrap(*wi + speed + jitter, TAU);
                }
                repulsion_sums(&w, Some(TAU), &rep, &mut a);
                hood.prepare(&w, Some(TAU), &rep, step % 2 == 0);
                for (i, m) in b.iter_mut().enumerate() {
                    *m = hood.sum(i);
                }
                for i in 0..n {
                    assert!((a[i] - b[i]).abs() < 1e-12, "speed {speed} step {step} robot {i}");
                }
                let logical: Vec<usize> = (0..n).map(|l| hood.order[(hood.start + l) % n] as usize).collect();
                assert!(logical.windows(2).all(|p| w[p[0]] <= w[p[1]]), "speed {speed} step {step}");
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
