//! Vector aliases and the f64 <-> f32 bridge to parry2d.
//!
//! parry2d 0.31 (as this crate depends on it) is built in `f32`, while every world computation is
//! `f64`. Exact geometry (ray casts, contacts) therefore runs here in `f64`; parry's `f32` is only
//! used for bounding boxes in its BVH, which are rounded *outward* so that pruning stays
//! conservative and never hides a hit that the `f64` test would find.

use parry2d::bounding_volume::Aabb;

/// A 2-D point or vector in world units (metres).
pub type V2 = crate::math::Vector<2>;

/// parry2d's vector type (`glamx::Vec2`, `f32`).
pub type PVec = parry2d::math::Vector;

/// parry2d's pose type (`glamx::Pose2`, `f32`): rotation then translation.
pub type PPose = parry2d::math::Pose;

/// 2-D cross product (z of the 3-D one).
#[inline]
pub(crate) fn cross(a: V2, b: V2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Unit vector at angle `a`.
#[inline]
pub(crate) fn unit(a: f64) -> V2 {
    // The single-reduction sin_cos: every beam of every scan goes through here.
    let (s, c) = crate::math::sin_cos(a);
    V2::new(c, s)
}

/// `p` rotated by the angle whose cosine and sine are `c`, `s`.
#[inline]
pub(crate) fn rotate(p: V2, c: f64, s: f64) -> V2 {
    V2::new(c * p.x - s * p.y, s * p.x + c * p.y)
}

/// Largest `f32` not above `x` (so an `f32` box built from it still contains `x`).
#[inline]
pub(crate) fn f32_down(x: f64) -> f32 {
    let f = x as f32;
    if f as f64 > x {
        step_f32(f, false)
    } else {
        f
    }
}

/// Smallest `f32` not below `x`.
#[inline]
pub(crate) fn f32_up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x {
        step_f32(f, true)
    } else {
        f
    }
}

/// Smallest `f32` strictly above `x`, for inclusive bounds in searches that compare with `<`.
#[inline]
pub(crate) fn f32_above(x: f64) -> f32 {
    let f = f32_up(x);
    if f as f64 > x {
        f
    } else {
        step_f32(f, true)
    }
}

/// The neighbouring `f32` (`f32::next_up`/`next_down` need Rust 1.86; the crate supports 1.85).
fn step_f32(f: f32, up: bool) -> f32 {
    if f.is_nan() || (f.is_infinite() && (f > 0.0) == up) {
        return f;
    }
    if f == 0.0 {
        let tiny = f32::from_bits(1);
        return if up { tiny } else { -tiny };
    }
    let bits = f.to_bits();
    let away_from_zero = (f > 0.0) == up;
    f32::from_bits(if away_from_zero { bits + 1 } else { bits - 1 })
}

/// An `f64` box `[lo, hi]` as a parry `Aabb` that contains it.
#[inline]
pub(crate) fn outward_aabb(lo: V2, hi: V2) -> Aabb {
    Aabb::new(PVec::new(f32_down(lo.x), f32_down(lo.y)), PVec::new(f32_up(hi.x), f32_up(hi.y)))
}

/// Entry and exit distances `(t0, t1)` of the ray from `o` with inverse direction `inv`
/// through the closed box `[lo, hi]`, clipped to `[0, max]`: a hit at `t0` when `t0 <= t1`
/// (0 from inside; touching counts), by the slab test as the NumPy baseline computes it. A ray
/// parallel to a slab is inside it for every t or for none.
#[inline(always)]
pub(crate) fn slab(o: V2, inv: V2, lo: V2, hi: V2, max: f64) -> (f64, f64) {
    let (mut t0, mut t1) = (0.0_f64, max);
    for (lo, hi, o, inv) in [(lo.x, hi.x, o.x, inv.x), (lo.y, hi.y, o.y, inv.y)] {
        // Selects, not branches or f64::min/max (NaN-aware, slower): a hit or a miss per
        // beam is what the predictor cannot guess.
        let (a, b) = ((lo - o) * inv, (hi - o) * inv);
        let (near, far) = if a < b { (a, b) } else { (b, a) };
        let (near, far) = if inv.is_infinite() {
            let inside = lo <= o && o <= hi;
            if inside {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (f64::INFINITY, f64::NEG_INFINITY)
            }
        } else {
            (near, far)
        };
        t0 = if near > t0 { near } else { t0 };
        t1 = if far < t1 { far } else { t1 };
    }
    (t0, t1)
}

/// Entry time in `[0, max]` of the ray `o + t d` into the `f32` box (`None` if it misses).
///
/// Computed in `f64` on the exactly-converted corners, so the BVH sees the same ray as the
/// narrow phase; touching the boundary counts as a hit.
#[inline]
pub(crate) fn ray_aabb_entry(lo: PVec, hi: PVec, o: V2, inv_d: V2, max: f64) -> Option<f64> {
    let (lo, hi) = (V2::new(lo.x as f64, lo.y as f64), V2::new(hi.x as f64, hi.y as f64));
    let (t0, t1) = slab(o, inv_d, lo, hi, max);
    (t0 <= t1).then_some(t0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_f32_rounding_is_outward() {
        for &x in &[0.1, -0.1, 1.0, 1e-40, -1e-40, 0.0, 16.3, -7.77, 3e38, 1e300] {
            assert!(f32_down(x) as f64 <= x, "{x}");
            assert!(f32_up(x) as f64 >= x, "{x}");
            assert!(f32_up(x) as f64 - f32_down(x) as f64 <= (x.abs() * 2.4e-7).max(3e-45) || x > 3e38);
        }
        assert_eq!(f32_down(1.0), 1.0);
        assert_eq!(f32_up(1.0), 1.0);
    }

    #[test]
    fn world_ray_aabb_entry() {
        let (lo, hi) = (PVec::new(1.0, -1.0), PVec::new(2.0, 1.0));
        let inv = |d: V2| V2::new(1.0 / d.x, 1.0 / d.y);
        assert_eq!(ray_aabb_entry(lo, hi, V2::zeros(), inv(V2::new(1.0, 0.0)), 10.0), Some(1.0));
        // Along the top edge: touching counts.
        assert_eq!(ray_aabb_entry(lo, hi, V2::new(0.0, 1.0), inv(V2::new(1.0, 0.0)), 10.0), Some(1.0));
        assert_eq!(ray_aabb_entry(lo, hi, V2::new(0.0, 1.5), inv(V2::new(1.0, 0.0)), 10.0), None);
        assert_eq!(ray_aabb_entry(lo, hi, V2::zeros(), inv(V2::new(-1.0, 0.0)), 10.0), None);
        assert_eq!(ray_aabb_entry(lo, hi, V2::zeros(), inv(V2::new(1.0, 0.0)), 0.5), None);
        assert_eq!(ray_aabb_entry(lo, hi, V2::new(1.5, 0.0), inv(V2::new(0.0, 1.0)), 10.0), Some(0.0));
    }
}
