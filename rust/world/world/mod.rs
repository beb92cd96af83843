//! The [`World`]: static obstacles in a parry2d BVH, robot bodies at their current poses, and
//! the ray, scan and contact queries on them.
//!
//! Broad phase: the static pieces sit in a BVH built once, so a ray or contact query costs
//! O(log n + what is near). Robots move every step, so their BVH is rebuilt from scratch by
//! [`World::set_robot_poses`] (binned SAH build, O(n log n), a few microseconds for 50 robots);
//! refitting would save little at this size and rebuilding keeps the tree tight however robots
//! reshuffle. Traversal uses parry's best-first search on its `f32` boxes (rounded outward),
//! the box and narrow-phase tests themselves run in `f64`, so results are exact `f64` geometry.
//!
//! The pieces: `build` compiles the obstacles into their layers, `moves` places the robots,
//! `rays` casts single rays, `scan` runs the lasers, and `contacts` answers the collision
//! and free-space queries.

mod build;
mod contacts;
mod moves;
mod rays;
mod scan;
#[cfg(test)]
mod tests;

use std::sync::{Arc, Mutex};

use parry2d::partitioning::Bvh;

use super::math::V2;
use super::primitive::Primitive;
use super::shapes::{Body, Obstacle, ObstacleFlags};

/// What a ray or a robot ran into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Hit {
    /// The static obstacle with this index in the list given to [`World::new`].
    Obstacle(usize),
    /// The robot with this index.
    Robot(usize),
}

/// An intersection of a robot with an obstacle or another robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// What the robot intersects.
    pub other: Hit,
    /// Unit normal from the robot toward `other`: moving the robot by `-depth * normal` separates
    /// them.
    pub normal: [f64; 2],
    /// Penetration depth (0 when they only touch).
    pub depth: f64,
    /// A point of `other` inside (or on) the robot.
    pub point: [f64; 2],
}

/// Static obstacles and robot bodies, with ray casts, laser scans and collision queries.
#[derive(Debug, Clone)]
pub struct World {
    obstacles: Vec<Obstacle>,
    flags: Vec<ObstacleFlags>,
    /// The pieces of the visible obstacles (rays and scans).
    rays: Arc<Layer>,
    /// The pieces of the contact obstacles (contacts, stalls, `point_is_free`); the same
    /// [`Arc`] as `rays` when every obstacle is both.
    solid: Arc<Layer>,
    bodies: Vec<Body>,
    poses: Vec<[f64; 3]>,
    robot_prims: Vec<Primitive>,
    robot_bvh: Bvh,
    /// Whether `robot_bvh` holds swept boxes ([`World::begin_moves`]).
    moving: bool,
    step: u64,
    /// Unit vectors of the beams relative to the heading, for the last laser geometry seen
    /// (field of view bits, beams): a scan rotates them instead of evaluating 1081 sines.
    beam_table: Arc<Mutex<Option<BeamTable>>>,
}

/// Static pieces with their BVH.
#[derive(Debug, Clone)]
struct Layer {
    prims: Vec<Primitive>,
    /// Obstacle index of each piece in `prims`.
    owner: Vec<usize>,
    bvh: Bvh,
}

/// Beam unit vectors for one laser geometry: (field of view bits, beams, vectors).
type BeamTable = (u64, usize, Arc<[V2]>);

/// Rays longer than this are cut to it so that the `f32` BVH bounds stay finite.
const MAX_RAY: f64 = 1e30;

impl World {
    /// The obstacles, as given.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// Each obstacle's flags, as given (all default when none were).
    pub fn flags(&self) -> &[ObstacleFlags] {
        &self.flags
    }

    /// The convex pieces and walls the visible obstacles compiled into (what rays see).
    pub fn primitives(&self) -> &[Primitive] {
        &self.rays.prims
    }

    /// The convex pieces and walls the contact obstacles compiled into (what robots touch).
    pub fn contact_primitives(&self) -> &[Primitive] {
        &self.solid.prims
    }

    /// Number of robots.
    pub fn robot_count(&self) -> usize {
        self.bodies.len()
    }

    /// Robot footprints.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// Current robot poses `[x, y, theta]`.
    pub fn poses(&self) -> &[[f64; 3]] {
        &self.poses
    }

    /// The step number that keys laser noise.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Sets the step number (e.g. when resuming a run), keeping the noise sequence reproducible.
    pub fn set_step(&mut self, step: u64) {
        self.step = step;
    }
}
