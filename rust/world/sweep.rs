//! Laser scans by angular sweep: each piece a scan might see is tested only against the beams
//! inside its angular extent, and pieces (or whole BVH subtrees) hidden behind what the beams
//! already hit are skipped.
//!
//! A per-beam ray cast costs a tree walk per beam even when most beams see one wall. Here the
//! scan visits the obstacles instead: a piece's axis-aligned box, seen from the sensor, spans a
//! range of beams (from the angles of its corners, with a margin far wider than the error of
//! the fast `atan2` used for them), and only those beams are cast exactly against the piece, each
//! up to its nearest hit so far. The BVH is walked in a few passes of growing radius, so that
//! near pieces are found first; a subtree is pruned when it lies beyond the range, outside the
//! field of view, or behind the hits of every beam it spans (kept per block of beams). The cost
//! follows what the beams can reach: obstacles behind walls or out of range cost a box test at
//! the highest subtree that hides them.
//!
//! The result is exactly the per-beam nearest hit: the culling only skips beams and pieces that
//! provably cannot change a beam's nearest hit (tested against brute force).

use parry2d::partitioning::{Bvh, TraversalAction};

use super::math::{cross, slab, V2};
use super::primitive::Primitive;

/// Beams per block of the occlusion bounds.
pub(crate) const BLOCK: usize = 16;

/// Margin added to every angular extent, rad: fifty times [`atan2_approx`]'s error (< 2e-6).
const MARGIN: f64 = 1e-4;

/// Angle of `(x, y)` to within 2e-6 rad (a polynomial, no libm call); 0 for the origin.
#[inline]
pub(crate) fn atan2_approx(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if den == 0.0 {
        return 0.0;
    }
    let t = num / den;
    let t2 = t * t;
    let mut r = t
        * (0.999_977_26
            + t2 * (-0.332_623_47
                + t2 * (0.193_543_46 + t2 * (-0.116_432_87 + t2 * (0.052_653_32 - t2 * 0.011_721_20)))));
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// Distance from `o` to the closed box `[lo, hi]` (0 inside).
#[inline(always)]
fn box_distance(o: V2, lo: V2, hi: V2) -> f64 {
    V2::new((lo.x - o.x).max(o.x - hi.x).max(0.0), (lo.y - o.y).max(o.y - hi.y).max(0.0)).norm()
}

/// One scan in progress: the sensor, its beams and their nearest hits so far.
pub(crate) struct Sweep<'a> {
    /// Sensor origin.
    pub o: V2,
    /// Unit vector of the sensor heading.
    pub h: V2,
    /// Field of view, rad.
    pub fov: f64,
    /// Angle between beams (0 for one beam).
    pub step: f64,
    /// Unit direction of every beam.
    pub dirs: &'a [V2],
    /// Componentwise inverse of every beam's direction (for slab tests).
    pub inv: &'a [V2],
    /// Nearest hit of each beam so far (the range where none).
    pub best: &'a mut [f64],
    /// Whether each beam hit anything.
    pub hit: &'a mut [bool],
    /// Largest `best` of each block of [`BLOCK`] beams.
    pub block_max: &'a mut [f64],
    /// Range of the sensor.
    pub range: f64,
    /// Beam-piece casts so far (a measure of the scan's work).
    pub casts: usize,
}

/// Up to two ranges of beams (inclusive), as the field of view can wrap around.
type Spans = ([(usize, usize); 2], usize);

impl Sweep<'_> {
    /// Beams initialised to "nothing within range".
    pub fn reset(&mut self) {
        self.best.fill(self.range);
        self.hit.fill(false);
        self.block_max.fill(self.range);
    }

    /// The distance from the origin to the box and the beams that may enter it; `None` when
    /// it is beyond the range or outside the field of view.
    #[inline]
    fn spans(&self, lo: V2, hi: V2) -> Option<(f64, Spans)> {
        let o = self.o;
        let dmin = box_distance(o, lo, hi);
        if dmin > self.range {
            return None;
        }
        let n = self.dirs.len();
        if dmin == 0.0 {
            return Some((0.0, ([(0, n - 1), (0, 0)], 1)));
        }
        // Corner angles relative to the direction of the centre: the box does not contain the
        // origin, so they lie within (-pi, pi) of it.
        let c = 0.5 * (lo + hi) - o;
        let centre = atan2_approx(cross(self.h, c), self.h.dot(&c));
        let (mut a, mut b) = (0.0_f64, 0.0_f64);
        for p in [V2::new(lo.x, lo.y), V2::new(hi.x, lo.y), V2::new(hi.x, hi.y), V2::new(lo.x, hi.y)] {
            let q = p - o;
            let d = atan2_approx(cross(c, q), c.dot(&q));
            a = a.min(d);
            b = b.max(d);
        }
        let (a, b) = (centre + a - MARGIN, centre + b + MARGIN);
        let half = 0.5 * self.fov;
        let mut out: Spans = ([(0, 0); 2], 0);
        for shift in [0.0, std::f64::consts::TAU, -std::f64::consts::TAU] {
            let (a, b) = (a + shift, b + shift);
            if b < -half || a > half || out.1 == 2 {
                continue;
            }
            let (k0, k1) = if n == 1 {
                if a <= 0.0 && b >= 0.0 {
                    (0, 0)
                } else {
                    continue;
                }
            } else {
                let k0 = ((a + half) / self.step).ceil().max(0.0) as usize;
                let k1 = (((b + half) / self.step).floor().max(0.0) as usize).min(n - 1);
                if k0 > k1 {
                    continue;
                }
                (k0, k1)
            };
            out.0[out.1] = (k0, k1);
            out.1 += 1;
        }
        (out.1 > 0).then_some((dmin, out))
    }

    /// Whether some beam in `spans` has its nearest hit so far at `dmin` or beyond.
    #[inline]
    fn visible(&self, dmin: f64, spans: &Spans) -> bool {
        spans.0[..spans.1]
            .iter()
            .any(|&(k0, k1)| self.block_max[k0 / BLOCK..=k1 / BLOCK].iter().any(|&m| m >= dmin))
    }

    /// Casts the beams that may see `prim` against it.
    #[inline]
    fn leaf(&mut self, prim: &Primitive) {
        let (lo, hi) = prim.bounds();
        let Some((dmin, spans)) = self.spans(lo, hi) else {
            return;
        };
        if !self.visible(dmin, &spans) {
            return;
        }
        let rect = prim.axis_rect();
        for &(k0, k1) in &spans.0[..spans.1] {
            self.casts += k1 + 1 - k0;
            let mut changed = false;
            match rect {
                Some((lo, hi)) => {
                    // Branch-free: the nearer of the slab hit and the best so far.
                    for k in k0..=k1 {
                        let (b, h) = (self.best[k], self.hit[k]);
                        let (t0, t1) = slab(self.o, self.inv[k], lo, hi, b);
                        let take = (t0 <= t1) & ((t0 < b) | !h);
                        self.best[k] = if take { t0 } else { b };
                        self.hit[k] = h | take;
                        changed |= take;
                    }
                }
                None => {
                    for k in k0..=k1 {
                        if self.best[k] < dmin {
                            continue;
                        }
                        if let Some(t) = prim.cast_ray(self.o, self.dirs[k], self.best[k]) {
                            if t < self.best[k] || !self.hit[k] {
                                self.best[k] = t;
                                self.hit[k] = true;
                                changed = true;
                            }
                        }
                    }
                }
            }
            if changed {
                for b in k0 / BLOCK..=k1 / BLOCK {
                    let end = ((b + 1) * BLOCK).min(self.best.len());
                    self.block_max[b] = self.best[b * BLOCK..end].iter().copied().fold(0.0, f64::max);
                }
            }
        }
    }

    /// Sweeps the pieces `prims` (indexed by `bvh`, or all of them when `linear`), skipping
    /// piece `exclude`.
    pub fn pieces(&mut self, prims: &[Primitive], bvh: &Bvh, linear: bool, exclude: Option<usize>) {
        if linear {
            // Near pieces first, so that far ones are found hidden.
            let mut order: Vec<(f64, usize)> = (0..prims.len())
                .filter(|&i| Some(i) != exclude)
                .map(|i| {
                    let (lo, hi) = prims[i].bounds();
                    (box_distance(self.o, lo, hi), i)
                })
                .collect();
            order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            for (_, i) in order {
                self.leaf(&prims[i]);
            }
            return;
        }
        // Passes of doubling radius: near pieces first, so that far ones are found hidden.
        let radii = [1.0 / 32.0, 1.0 / 16.0, 1.0 / 8.0, 1.0 / 4.0, 1.0 / 2.0, 1.0].map(|f| f * self.range);
        let mut inner = -1.0;
        for outer in radii {
            bvh.traverse(|node| {
                let lo = V2::new(node.mins().x as f64, node.mins().y as f64);
                let hi = V2::new(node.maxs().x as f64, node.maxs().y as f64);
                if let Some(id) = node.leaf_data() {
                    // Each leaf in the pass whose ring holds its (f32) box distance; `leaf`
                    // culls it on its own (tighter) bounds.
                    let (id, dmin) = (id as usize, box_distance(self.o, lo, hi));
                    if dmin > inner && dmin <= outer && Some(id) != exclude {
                        self.leaf(&prims[id]);
                    }
                    return TraversalAction::Continue;
                }
                let Some((dmin, spans)) = self.spans(lo, hi) else {
                    return TraversalAction::Prune;
                };
                if dmin > outer || !self.visible(dmin, &spans) {
                    return TraversalAction::Prune;
                }
                TraversalAction::Continue
            });
            inner = outer;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atan2_approx_is_within_two_microradians() {
        let mut worst: f64 = 0.0;
        for i in 0..20_000 {
            let a = -std::f64::consts::PI + i as f64 * (std::f64::consts::TAU / 20_000.0);
            for r in [1e-3, 1.0, 7e3] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let e = (atan2_approx(y, x) - y.atan2(x)).abs();
                worst = worst.max(e.min(std::f64::consts::TAU - e));
            }
        }
        assert!(worst < 2e-6, "{worst}");
        assert_eq!(atan2_approx(0.0, 0.0), 0.0);
    }
}
