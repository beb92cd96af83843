//! A counting sort by w for platoons that reorder much of themselves in a step.
//!
//! The sorted storage ([`crate::sim`]'s `SortedPlatoon`) and the neighbourhood of the general
//! loop ([`crate::neighbors::Neighborhood`]) keep the robots' order between steps and repair it
//! by insertion from the robots that changed places ([`crate::neighbors::fix`]): work in
//! proportion to how far they moved, the right thing once a platoon has formed. A platoon that
//! starts at random reorders much of itself every step of its transient; there the repair's
//! cost grows with the displacements (thousands of places per robot at 10^6 robots) and a
//! comparison sort costs O(N log N) with every comparison a gather. This sort is O(N) for any
//! state: robots are counted into N buckets by w (a monotone map of w, so robots in a bucket
//! sort before those of the next), moved into their bucket in place (each move puts one robot
//! into its bucket's range), and each bucket (one or two robots, on average) is finished by
//! insertion, or by a comparison sort when a crowd of robots shares it.
//!
//! The order it leaves is the one total order of [`crate::neighbors::before`] (w, ties by
//! robot index), which is also what the repair leaves: the steps that follow are the same
//! whichever sort ran, bit for bit (only where the order begins in storage, the seam, may
//! differ, and no sum depends on it).

use crate::math::Real;
use std::sync::atomic::{AtomicU8, Ordering::Relaxed};

/// The repair runs when at most one robot in this many changed places in a step; more, and
/// the counting sort does.
pub(crate) const REPAIR_MAX_SHARE: usize = 16;

/// A robot index or position in the sorted order: 32 bits, half the memory traffic of
/// `usize` in the walks over large platoons (which are at most `Idx::MAX` robots).
pub(crate) type Idx = u32;

/// Whether robot `a` sorts before robot `b`: by w, ties by index (-0 and +0 are a tie).
#[inline(always)]
pub(crate) fn before(wa: Real, wb: Real, a: Idx, b: Idx) -> bool {
    wa < wb || (wa == wb && a < b)
}

/// The sort key of [`before`] as a total order (NaN last): -0 is +0.
#[inline(always)]
pub(crate) fn by_w(wa: Real, wb: Real, a: Idx, b: Idx) -> std::cmp::Ordering {
    (wa + 0.0).total_cmp(&(wb + 0.0)).then(a.cmp(&b))
}

/// A circular sequence of robots that [`crate::neighbors::fix`] sorts by [`before`] in place
/// (and a [`Counting`] sort's destination, within its buckets).
pub(crate) trait Sortable {
    /// The robot at (physical) position `p` sorts before the one at `q`.
    fn before(&self, p: usize, q: usize) -> bool;
    /// Exchanges the robots at positions `p` and `q`.
    fn swap(&mut self, p: usize, q: usize);
    /// The w of the robot at position `p`.
    fn key(&self, p: usize) -> Real;
    /// The index of the robot at position `p`.
    fn id(&self, p: usize) -> Idx;
}

/// Robots stored by position: their w and index, and what moves with them (`with`: the
/// sorted storage's positions, an RK4 stage's home positions, nothing in tests), sorted by
/// [`before`]. The one [`Sortable`] of every sequence that stores its w itself.
pub(crate) struct Keyed<'a, T> {
    /// The w at each position.
    pub w: &'a mut [Real],
    /// The robot at each position.
    pub id: &'a mut [Idx],
    /// What else moves with the robot at each position.
    pub with: &'a mut [T],
}

impl<T> Sortable for Keyed<'_, T> {
    #[inline(always)]
    fn before(&self, p: usize, q: usize) -> bool {
        before(self.w[p], self.w[q], self.id[p], self.id[q])
    }
    #[inline(always)]
    fn swap(&mut self, p: usize, q: usize) {
        self.with.swap(p, q);
        self.w.swap(p, q);
        self.id.swap(p, q);
    }
    #[inline(always)]
    fn key(&self, p: usize) -> Real {
        self.w[p]
    }
    #[inline(always)]
    fn id(&self, p: usize) -> Idx {
        self.id[p]
    }
}

/// How large platoons keep their order between steps (the result is the same either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    /// The repair when few robots changed places in a step, the counting sort otherwise.
    Auto,
    /// Always the repair first (a comparison sort when it gives up): the order keeping of
    /// before the counting sort, for tests and benchmarks.
    Repair,
    /// Always the counting sort.
    Counting,
}

static STRATEGY: AtomicU8 = AtomicU8::new(0);

/// Sets the strategy of every simulation in the process (tests and benchmarks: each strategy
/// gives the same numbers).
pub fn set_strategy(s: Strategy) {
    STRATEGY.store(s as u8, Relaxed);
}

/// The strategy [`set_strategy`] set (`Auto` by default).
pub fn strategy() -> Strategy {
    match STRATEGY.load(Relaxed) {
        1 => Strategy::Repair,
        2 => Strategy::Counting,
        _ => Strategy::Auto,
    }
}

/// Whether an order with `descents` robots out of place among `n` is repaired by insertion
/// (else counting-sorted): the forced strategy, or, by default, at most one robot in
/// [`REPAIR_MAX_SHARE`]. The one decision of every sorted order (the velocity arrays'
/// neighbourhood and the sorted storage).
#[inline]
pub(crate) fn repairs(descents: usize, n: usize) -> bool {
    match strategy() {
        Strategy::Auto => descents <= n / REPAIR_MAX_SHARE,
        Strategy::Repair => true,
        Strategy::Counting => false,
    }
}

/// Buckets of at most this many robots are finished by insertion, larger ones by a
/// comparison sort.
const INSERTION_MAX: usize = 24;

/// How w maps to buckets: `(w - lo) * scale`, rounded down, at most the last bucket. Each
/// operation rounds monotonically, so a robot that sorts before another is never in a later
/// bucket.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Buckets {
    lo: Real,
    scale: Real,
    /// How many buckets.
    pub count: usize,
}

impl Buckets {
    /// `count` buckets over [lo, hi] (every robot in the first when the span cannot be
    /// divided: one w for all, or a span too small or too large to scale).
    pub fn new(lo: Real, hi: Real, count: usize) -> Self {
        let count = count.max(1);
        let scale = count as Real / (hi - lo);
        let scale = if scale.is_finite() && scale > 0.0 { scale } else { 0.0 };
        Buckets { lo, scale, count }
    }

    /// The bucket of `w`.
    #[inline(always)]
    pub fn of(&self, w: Real) -> usize {
        (((w - self.lo) * self.scale) as usize).min(self.count - 1)
    }

    /// Part `v` of `parts`' buckets (contiguous, every bucket in one part).
    pub fn share(&self, v: usize, parts: usize) -> std::ops::Range<usize> {
        v * self.count / parts..(v + 1) * self.count / parts
    }
}

/// A counting sort of `n` robots by w from their storage into another one, in parts: each
/// part counts the robots of its own buckets, moves them to their places (a range of the
/// sorted order, the buckets before the part's holding the robots before it) and finishes
/// its buckets there. The parts' buckets, and so their places, are disjoint: parts may run
/// at once, on any threads (the sorted storage's team sort), and one part is the serial sort
/// (the velocity arrays' neighbourhood, an RK4 stage's order): one implementation, the same
/// order for any number of parts.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Counting {
    buckets: Buckets,
    n: usize,
    /// Where the current order begins: robots are read from there, so that they keep their
    /// order within a bucket (little left for [`finish`] when the order was nearly right).
    start: usize,
}

/// Where a part of a [`Counting`] sort puts its robots: positions `0..len` standing for the
/// part's places of the sorted order, sorted within its buckets afterwards.
pub(crate) trait Placed: Sortable {
    /// The robot at position `from` of the storage being sorted goes to position `to` here.
    fn put(&mut self, from: usize, to: usize);
}

impl Counting {
    /// The sort of the `n` robots whose w at position p is `key(p)` (every w finite), their
    /// current order beginning at `start`: buckets over the span of w, one per robot.
    pub fn new(n: usize, start: usize, key: impl Fn(usize) -> Real) -> Self {
        assert!(n <= u32::MAX as usize, "robot indices are 32-bit");
        let (mut lo, mut hi) = (Real::INFINITY, Real::NEG_INFINITY);
        for p in 0..n {
            let w = key(p);
            lo = lo.min(w);
            hi = hi.max(w);
        }
        Counting { buckets: Buckets::new(lo, hi, n), n, start }
    }

    /// The counters every part together needs (one per bucket).
    pub fn counters(&self) -> usize {
        self.buckets.count
    }

    /// Part `v` of `parts`'s counters: a range of [`Counting::counters`], disjoint from the
    /// other parts'.
    pub fn share(&self, v: usize, parts: usize) -> std::ops::Range<usize> {
        self.buckets.share(v, parts)
    }

    /// Part `v` of `parts`: `key(p)` the w at position p of the storage, `counts` the part's
    /// counters ([`Counting::share`]), `to(below, mine)` where its `mine` robots go, the
    /// places `below..below + mine` of the sorted order as positions `0..mine`.
    pub fn part<S: Placed>(
        &self,
        v: usize,
        parts: usize,
        key: impl Fn(usize) -> Real,
        counts: &mut [u32],
        to: impl FnOnce(usize, usize) -> S,
    ) {
        // Copies in registers (the stores below cannot alias them).
        let (n, start, b) = (self.n, self.start, self.buckets);
        let range = b.share(v, parts);
        assert_eq!(counts.len(), range.len());
        // Counts the robots of the part's buckets, then turns each count into where its
        // bucket begins in the sorted order.
        counts.fill(0);
        let mut below = 0usize;
        for p in 0..n {
            let k = b.of(key(p));
            if k < range.start {
                below += 1;
            } else if k < range.end {
                counts[k - range.start] += 1;
            }
        }
        let mut at = below as u32;
        for c in counts.iter_mut() {
            (*c, at) = (at, at + *c);
        }
        let mut seq = to(below, at as usize - below);
        // Each robot of the part's buckets to its place, in the order from `start`; `counts`
        // becomes each bucket's end.
        for l in 0..n {
            let p = if l + start >= n { l + start - n } else { l + start };
            let k = b.of(key(p));
            if range.contains(&k) {
                let c = &mut counts[k - range.start];
                seq.put(p, *c as usize - below);
                *c += 1;
            }
        }
        // Every bucket of more than one robot sorted.
        let mut a = below;
        for &e in counts.iter() {
            let e = e as usize;
            if e - a > 1 {
                finish(&mut seq, a - below, e - below);
            }
            a = e;
        }
    }
}

/// The serial counting sort ([`Counting`] in one part) of the `n` robots whose w at position
/// p is `key(p)` (every w finite, the order beginning at `start`) into `to`; `counts` its
/// counters, kept between calls.
pub(crate) fn sort_into<S: Placed>(
    n: usize,
    start: usize,
    key: impl Fn(usize) -> Real,
    counts: &mut Vec<u32>,
    to: S,
) {
    let sort = Counting::new(n, start, &key);
    counts.resize(sort.counters(), 0);
    sort.part(0, 1, key, counts, |_, _| to);
}

/// Robots moved by a [`Counting`] sort from one [`Keyed`]-like storage (`w`, `id`, and
/// `with(p)`: what moves with the robot at position p) into another (`to`).
pub(crate) struct Moved<'a, T, F> {
    /// The w at each position of the storage being sorted.
    pub w: &'a [Real],
    /// The robot at each position.
    pub id: &'a [Idx],
    /// What moves with the robot at a position.
    pub with: F,
    /// Where they go.
    pub to: Keyed<'a, T>,
}

impl<T, F> Sortable for Moved<'_, T, F> {
    #[inline(always)]
    fn before(&self, p: usize, q: usize) -> bool {
        self.to.before(p, q)
    }
    #[inline(always)]
    fn swap(&mut self, p: usize, q: usize) {
        self.to.swap(p, q);
    }
    #[inline(always)]
    fn key(&self, p: usize) -> Real {
        self.to.key(p)
    }
    #[inline(always)]
    fn id(&self, p: usize) -> Idx {
        self.to.id(p)
    }
}

impl<T, F: Fn(usize) -> T> Placed for Moved<'_, T, F> {
    #[inline(always)]
    fn put(&mut self, from: usize, to: usize) {
        (self.to.w[to], self.to.id[to], self.to.with[to]) = (self.w[from], self.id[from], (self.with)(from));
    }
}

/// Sorts positions `a..e` of `seq`: by insertion when few, else by a comparison sort of the
/// positions then applied by swaps.
fn finish<S: Sortable>(seq: &mut S, a: usize, e: usize) {
    if e - a <= INSERTION_MAX {
        for j in a + 1..e {
            let mut k = j;
            while k > a && seq.before(k, k - 1) {
                seq.swap(k, k - 1);
                k -= 1;
            }
        }
        return;
    }
    // from[t]: the position whose robot goes to a + t.
    let mut from: Vec<usize> = (a..e).collect();
    from.sort_unstable_by(|&p, &q| by_w(seq.key(p), seq.key(q), seq.id(p), seq.id(q)));
    // Applied by swaps: pos[o] is where the robot first at a + o is now, orig[t] which one
    // is at a + t now.
    let len = e - a;
    let mut pos: Vec<usize> = (0..len).collect();
    let mut orig: Vec<usize> = (0..len).collect();
    for t in 0..len {
        let o = from[t] - a;
        let cur = pos[o];
        if cur != t {
            seq.swap(a + t, a + cur);
            let d = orig[t];
            (pos[d], orig[cur]) = (cur, d);
            (pos[o], orig[t]) = (t, o);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neighbors::Idx;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The brute-force truth: a comparison sort of (w, index) pairs.
    fn truth(w: &[Real]) -> Vec<Idx> {
        let mut o: Vec<Idx> = (0..w.len() as Idx).collect();
        o.sort_by(|&a, &b| by_w(w[a as usize], w[b as usize], a, b));
        o
    }

    #[test]
    fn sorts_every_kind_of_platoon_like_a_comparison_sort() {
        let mut seed = 11u64;
        let mut counts = Vec::new();
        // Miri runs some 10^4 times slower: the small sizes there.
        let sizes: &[usize] =
            if cfg!(miri) { &[0, 1, 2, 3, 7, 64] } else { &[0, 1, 2, 3, 7, 64, 1000, 4099] };
        for &n in sizes {
            for case in 0..6 {
                let mut w: Vec<Real> = (0..n)
                    .map(|i| match case {
                        0 => lcg(&mut seed) * 6.0 - 3.0,      // random
                        1 => (lcg(&mut seed) * 8.0).floor(),  // crowds of ties
                        2 => 1.0,                             // all one w
                        3 => 1e-3 * lcg(&mut seed),           // crowded
                        4 => i as f64 + 0.9 * lcg(&mut seed), // nearly sorted
                        _ => {
                            if i % 7 == 0 {
                                1e300
                            } else {
                                -1e-300 * i as f64
                            }
                        } // huge span
                    })
                    .collect();
                if n > 3 {
                    (w[1], w[2]) = (-0.0, 0.0);
                }
                let expect = truth(&w);
                // Stored in a scrambled order with the start anywhere.
                let mut id: Vec<Idx> = (0..n as Idx).collect();
                for p in (1..n).rev() {
                    id.swap(p, (lcg(&mut seed) * (p + 1) as f64) as usize);
                }
                let sw: Vec<Real> = id.iter().map(|&i| w[i as usize]).collect();
                // What moves with each robot: its index again, as another type.
                let with: Vec<u64> = id.iter().map(|&i| u64::from(i)).collect();
                let start = if n > 0 { (lcg(&mut seed) * n as f64) as usize } else { 0 };
                // Serially, and in 2, 3 and 7 parts (run one after another here; the team runs
                // them at once): the same order.
                for parts in [1, 2, 3, 7] {
                    let (mut tw, mut tid, mut twith) = (vec![0.0; n], vec![0; n], vec![0u64; n]);
                    let key = |p: usize| sw[p];
                    if parts == 1 {
                        let to = Keyed { w: &mut tw, id: &mut tid, with: &mut twith };
                        sort_into(
                            n,
                            start,
                            key,
                            &mut counts,
                            Moved { w: &sw, id: &id, with: |p: usize| with[p], to },
                        );
                    } else {
                        let sort = Counting::new(n, start, key);
                        counts.resize(sort.counters(), 0);
                        for v in 0..parts {
                            let share = sort.share(v, parts);
                            sort.part(v, parts, key, &mut counts[share], |below, mine| {
                                let r = below..below + mine;
                                let to = Keyed {
                                    w: &mut tw[r.clone()],
                                    id: &mut tid[r.clone()],
                                    with: &mut twith[r],
                                };
                                Moved { w: &sw, id: &id, with: |p: usize| with[p], to }
                            });
                        }
                    }
                    assert_eq!(tid, expect, "n {n} case {case} parts {parts}");
                    for (p, &i) in tid.iter().enumerate() {
                        assert_eq!(tw[p].to_bits(), w[i as usize].to_bits());
                        assert_eq!(twith[p], u64::from(i));
                    }
                }
            }
        }
    }
}
