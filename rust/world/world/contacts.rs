//! Contact queries: every intersection at the current poses ([`World::collisions`]), whether
//! a body at a pose would touch an obstacle or a robot, and whether a point is free.

use parry2d::partitioning::Bvh;

use super::{Contact, Hit, World};
use crate::world::math::{outward_aabb, V2};
use crate::world::primitive::{Overlap, Primitive};
use crate::world::shapes::Body;

impl World {
    /// Every intersection at the current poses: robot-obstacle pairs (the deepest contact per
    /// obstacle) and robot-robot pairs (once, under the lower index), sorted by robot then
    /// `other`. Touching counts, with depth 0.
    pub fn collisions(&self) -> Vec<(usize, Contact)> {
        let mut out = Vec::new();
        for (i, body) in self.robot_prims.iter().enumerate() {
            let first = out.len();
            visit_overlaps(&self.solid.bvh, &self.solid.prims, body, |id, ov| {
                let contact = to_contact(Hit::Obstacle(self.solid.owner[id]), ov);
                match out[first..].iter_mut().find(|(_, c): &&mut (usize, Contact)| c.other == contact.other)
                {
                    Some((_, c)) if c.depth < contact.depth => *c = contact,
                    Some(_) => {}
                    None => out.push((i, contact)),
                }
                true
            });
            visit_overlaps(&self.robot_bvh, &self.robot_prims, body, |j, ov| {
                if j > i {
                    out.push((i, to_contact(Hit::Robot(j), ov)));
                }
                true
            });
            out[first..].sort_by_key(|(_, c)| c.other);
        }
        out
    }

    /// Whether `body` at `pose` would intersect (or touch) a contact obstacle; a non-finite pose
    /// counts as intersecting, so a robot whose state broke down is stalled, not moved.
    pub fn intersects_obstacle(&self, body: &Body, pose: [f64; 3]) -> bool {
        if pose.iter().any(|v| !v.is_finite()) {
            return true;
        }
        visit_overlaps(&self.solid.bvh, &self.solid.prims, &body.at(pose), |_, _| false)
    }

    /// Whether `body` at `pose` would intersect (or touch) a robot other than `exclude_robot`.
    pub fn intersects_robot(&self, body: &Body, pose: [f64; 3], exclude_robot: Option<usize>) -> bool {
        if pose.iter().any(|v| !v.is_finite()) {
            return true;
        }
        visit_overlaps(&self.robot_bvh, &self.robot_prims, &body.at(pose), |j, _| Some(j) == exclude_robot)
    }

    /// Whether the point is outside every contact obstacle (walls and boundaries count as
    /// occupied; a non-finite point is not free).
    pub fn point_is_free(&self, x: f64, y: f64) -> bool {
        if !(x.is_finite() && y.is_finite()) {
            return false;
        }
        let p = V2::new(x, y);
        let aabb = outward_aabb(p, p);
        let s = &*self.solid;
        let inside = s.bvh.intersect_aabb(&aabb).any(|id| s.prims[id as usize].contains_point(p));
        !inside
    }
}

/// Calls `visit(index, overlap)` for each piece of `prims` (indexed by `bvh`) that `body`
/// overlaps, until `visit` returns `false`; returns whether it stopped early.
fn visit_overlaps(
    bvh: &Bvh,
    prims: &[Primitive],
    body: &Primitive,
    mut visit: impl FnMut(usize, Overlap) -> bool,
) -> bool {
    let (lo, hi) = body.bounds();
    let aabb = outward_aabb(lo, hi);
    for id in bvh.intersect_aabb(&aabb) {
        if let Some(ov) = body.overlap(&prims[id as usize]) {
            if !visit(id as usize, ov) {
                return true;
            }
        }
    }
    false
}

fn to_contact(other: Hit, ov: Overlap) -> Contact {
    Contact { other, normal: [ov.normal.x, ov.normal.y], depth: ov.depth, point: [ov.point.x, ov.point.y] }
}
