//! Moving the robots: all at once each step ([`World::set_robot_poses`]), or one at a time
//! within a step over a BVH of swept boxes ([`World::begin_moves`], [`World::move_robot`]).

use parry2d::partitioning::{Bvh, BvhBuildStrategy};

use super::build::build_bvh;
use super::World;
use crate::error::{CoreError, CoreResult};
use crate::world::math::outward_aabb;

impl World {
    /// Moves every robot to its new pose and advances the step by one.
    pub fn set_robot_poses(&mut self, poses: &[[f64; 3]]) -> CoreResult<()> {
        self.place_robots(poses)?;
        self.step += 1;
        Ok(())
    }

    /// Prepares robots to move one at a time ([`World::move_robot`]) within one step, each
    /// from its pose to `next[i]` or not at all: the robots' BVH is built once over both
    /// poses' bounds (a leaf box may be larger than its body: queries test the bodies
    /// themselves), so a move costs O(1) instead of a rebuild. [`World::set_robot_poses`]
    /// makes the boxes tight again.
    pub fn begin_moves(&mut self, next: &[[f64; 3]]) -> CoreResult<()> {
        if next.len() != self.bodies.len() {
            return Err(CoreError::invalid(
                "world.robot_poses",
                format!("{} poses for {} robots", next.len(), self.bodies.len()),
            ));
        }
        let aabbs: Vec<_> = self
            .robot_prims
            .iter()
            .zip(self.bodies.iter().zip(next))
            .map(|(now, (body, p))| {
                let (mut lo, mut hi) = now.bounds();
                // A non-finite pose is never moved to (it counts as intersecting).
                if p.iter().all(|v| v.is_finite()) {
                    let (l, h) = body.at(*p).bounds();
                    lo = lo.inf(&l);
                    hi = hi.sup(&h);
                }
                outward_aabb(lo, hi)
            })
            .collect();
        self.robot_bvh =
            if aabbs.is_empty() { Bvh::new() } else { Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs) };
        self.moving = true;
        Ok(())
    }

    /// Moves robot `i` to `pose`, which must be its pose or the one given to
    /// [`World::begin_moves`] for it since the last [`World::set_robot_poses`].
    pub fn move_robot(&mut self, i: usize, pose: [f64; 3]) -> CoreResult<()> {
        if !self.moving || i >= self.bodies.len() || pose.iter().any(|v| !v.is_finite()) {
            return Err(CoreError::invalid(
                format!("world.robot_poses[{i}]"),
                "a move needs begin_moves first, an existing robot and a finite pose",
            ));
        }
        self.poses[i] = pose;
        self.robot_prims[i] = self.bodies[i].at(pose);
        Ok(())
    }

    pub(super) fn place_robots(&mut self, poses: &[[f64; 3]]) -> CoreResult<()> {
        if poses.len() != self.bodies.len() {
            return Err(CoreError::invalid(
                "world.robot_poses",
                format!("{} poses for {} robots", poses.len(), self.bodies.len()),
            ));
        }
        if let Some(i) = poses.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
            return Err(CoreError::invalid(
                format!("world.robot_poses[{i}]"),
                format!("must be finite, got {:?}", poses[i]),
            ));
        }
        self.poses.clear();
        self.poses.extend_from_slice(poses);
        self.robot_prims.clear();
        self.robot_prims.extend(self.bodies.iter().zip(poses).map(|(b, p)| b.at(*p)));
        self.robot_bvh = build_bvh(&self.robot_prims);
        self.moving = false;
        Ok(())
    }
}
