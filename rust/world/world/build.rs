//! Building a [`World`]: the obstacles compiled into the ray and contact layers, each with
//! its BVH, and the robots placed at their first poses.

use parry2d::partitioning::{Bvh, BvhBuildStrategy};
use std::sync::Arc;

use super::{Layer, World};
use crate::error::{CoreError, CoreResult};
use crate::world::math::outward_aabb;
use crate::world::primitive::Primitive;
use crate::world::shapes::{Body, Obstacle, ObstacleFlags};

impl Layer {
    fn new(prims: Vec<Primitive>, owner: Vec<usize>) -> Layer {
        let bvh = build_bvh(&prims);
        Layer { prims, owner, bvh }
    }
}

impl World {
    /// A world with `obstacles` and one robot per body, at `poses = [x, y, theta]`; step 0.
    pub fn new(obstacles: Vec<Obstacle>, bodies: Vec<Body>, poses: &[[f64; 3]]) -> CoreResult<World> {
        World::with_flags(obstacles, Vec::new(), bodies, poses)
    }

    /// [`World::new`] with each obstacle's [`ObstacleFlags`] (`flags[i]` for `obstacles[i]`;
    /// empty: every obstacle visible and in contact). An obstacle that is not `visible` is
    /// skipped by rays and scans; one without `contact` by contacts, stalls, collisions and
    /// [`World::point_is_free`].
    pub fn with_flags(
        obstacles: Vec<Obstacle>,
        flags: Vec<ObstacleFlags>,
        bodies: Vec<Body>,
        poses: &[[f64; 3]],
    ) -> CoreResult<World> {
        if !flags.is_empty() && flags.len() != obstacles.len() {
            return Err(CoreError::invalid(
                "world.obstacles",
                format!("{} flags for {} obstacles", flags.len(), obstacles.len()),
            ));
        }
        let flags = if flags.is_empty() { vec![ObstacleFlags::default(); obstacles.len()] } else { flags };
        let (mut rays, mut solid) = ((Vec::new(), Vec::new()), (Vec::new(), Vec::new()));
        for (i, (o, f)) in obstacles.iter().zip(&flags).enumerate() {
            let p = o.primitives(&format!("world.obstacles[{i}]"))?;
            for (on, layer) in [(f.visible, &mut rays), (f.contact, &mut solid)] {
                if on {
                    layer.1.extend(std::iter::repeat_n(i, p.len()));
                    layer.0.extend(p.iter().cloned());
                }
            }
        }
        for (i, b) in bodies.iter().enumerate() {
            b.validate(&format!("world.robots[{i}]"))?;
        }
        let all = flags.iter().all(|f| f.visible && f.contact);
        let rays = Arc::new(Layer::new(rays.0, rays.1));
        let solid = if all { rays.clone() } else { Arc::new(Layer::new(solid.0, solid.1)) };
        let mut world = World {
            obstacles,
            flags,
            rays,
            solid,
            bodies,
            poses: Vec::new(),
            robot_prims: Vec::new(),
            robot_bvh: Bvh::new(),
            moving: false,
            step: 0,
            beam_table: Arc::default(),
        };
        world.place_robots(poses)?;
        Ok(world)
    }
}

pub(super) fn build_bvh(prims: &[Primitive]) -> Bvh {
    if prims.is_empty() {
        return Bvh::new();
    }
    let aabbs: Vec<_> = prims
        .iter()
        .map(|p| {
            let (lo, hi) = p.bounds();
            outward_aabb(lo, hi)
        })
        .collect();
    Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs)
}
