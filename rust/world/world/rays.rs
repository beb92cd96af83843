//! Single ray casts ([`World::cast_ray`]): the nearest hit among the visible obstacles and
//! the robots, searched piece by piece in small worlds and best-first through the BVH in
//! large ones, with the `f32` bounds rounded so that pruning never drops a closer hit.

use std::cell::Cell;

use parry2d::partitioning::Bvh;

use super::{Hit, World, MAX_RAY};
use crate::world::math::{f32_above, f32_down, f32_up, ray_aabb_entry, V2};

impl World {
    /// First thing hit by the ray from `origin` along `dir` (normalised here) within `max_range`,
    /// ignoring the body of robot `exclude_robot`: the distance and what was hit. A ray starting
    /// inside a solid hits it at 0; touching counts (see [`Primitive`](crate::world::Primitive)); a
    /// zero or non-finite direction hits nothing.
    pub fn cast_ray(
        &self,
        origin: [f64; 2],
        dir: [f64; 2],
        max_range: f64,
        exclude_robot: Option<usize>,
    ) -> Option<(f64, Hit)> {
        let d = V2::new(dir[0], dir[1]);
        let d = d / d.norm();
        let o = V2::new(origin[0], origin[1]);
        if !(d.iter().chain(o.iter()).all(|v| v.is_finite()) && max_range >= 0.0) {
            return None;
        }
        self.cast(o, d, max_range.min(MAX_RAY), exclude_robot)
    }

    /// The ray query on a unit `d`; ties between an obstacle and a robot go to the obstacle.
    #[inline]
    pub(super) fn cast(&self, o: V2, d: V2, max: f64, exclude: Option<usize>) -> Option<(f64, Hit)> {
        let inv = V2::new(1.0 / d.x, 1.0 / d.y);
        let r = &*self.rays;
        let obstacle = if r.prims.len() <= LINEAR_MAX {
            linear_cast(r.prims.len(), max, |id, best| r.prims[id].cast_ray(o, d, best))
        } else {
            bvh_cast(&r.bvh, o, inv, max, |id, best| r.prims[id].cast_ray(o, d, best))
        }
        .map(|(id, t)| (t, Hit::Obstacle(r.owner[id])));
        let limit = obstacle.map_or(max, |(t, _)| t);
        let robot_leaf = |id: usize, best: f64| {
            (Some(id) != exclude).then(|| self.robot_prims[id].cast_ray(o, d, best)).flatten()
        };
        let robot = if self.robot_prims.len() <= LINEAR_MAX {
            linear_cast(self.robot_prims.len(), limit, robot_leaf)
        } else {
            bvh_cast(&self.robot_bvh, o, inv, limit, robot_leaf)
        }
        .map(|(id, t)| (t, Hit::Robot(id)));
        match (obstacle, robot) {
            (Some(a), Some(b)) if b.0 < a.0 => Some(b),
            (None, b) => b,
            (a, _) => a,
        }
    }
}

/// Worlds with at most this many pieces are searched piece by piece: cheaper than a best-first
/// BVH walk, which keeps a heap per ray.
pub(super) const LINEAR_MAX: usize = 16;

/// The nearest hit among pieces `0..count`, testing each against the best distance so far.
fn linear_cast(count: usize, max: f64, leaf: impl Fn(usize, f64) -> Option<f64>) -> Option<(usize, f64)> {
    let mut best = max;
    let mut found = None;
    for id in 0..count {
        if let Some(t) = leaf(id, best) {
            if t < best || found.is_none() {
                best = t;
                found = Some(id);
            }
        }
    }
    found.map(|id| (id, best))
}

/// Best-first ray traversal of `bvh`: the leaf with the smallest `f64` hit distance `<= max`.
///
/// parry's `find_best` orders and prunes by `f32` costs; node entry distances are rounded down
/// and leaf hits up (the limit strictly above `max`), so pruning never drops a closer
/// hit, while the answer itself is tracked in `f64` (ties keep the first leaf found). `leaf(id, best)` casts on leaf `id` up to `best`.
#[inline]
fn bvh_cast(
    bvh: &Bvh,
    o: V2,
    inv_d: V2,
    max: f64,
    leaf: impl Fn(usize, f64) -> Option<f64>,
) -> Option<(usize, f64)> {
    let best = Cell::new(max);
    let found = Cell::new(None);
    bvh.find_best(
        f32_above(max),
        |node, _| ray_aabb_entry(node.mins(), node.maxs(), o, inv_d, best.get()).map_or(f32::MAX, f32_down),
        |id, _| {
            let t = leaf(id as usize, best.get())?;
            if t < best.get() || found.get().is_none() {
                best.set(t);
                found.set(Some(id as usize));
            }
            Some(f32_up(t))
        },
    );
    found.get().map(|id| (id, best.get()))
}
