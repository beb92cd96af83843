//! The [`World`]: static obstacles in a parry2d BVH, robot bodies at their current poses, and
//! the ray, scan and contact queries on them.
//!
//! Broad phase: the static pieces sit in a BVH built once, so a ray or contact query costs
//! O(log n + what is near). Robots move every step, so their BVH is rebuilt from scratch by
//! [`World::set_robot_poses`] (binned SAH build, O(n log n), a few microseconds for 50 robots);
//! refitting would save little at this size and rebuilding keeps the tree tight however robots
//! reshuffle. Traversal uses parry's best-first search on its `f32` boxes (rounded outward),
//! the box and narrow-phase tests themselves run in `f64`, so results are exact `f64` geometry.

use std::cell::Cell;
use std::sync::{Arc, Mutex};

use crate::pool::Pool;
use parry2d::partitioning::{Bvh, BvhBuildStrategy};
use rayon::prelude::*;

use super::laser::LaserSpec;
use super::math::{f32_above, f32_down, f32_up, outward_aabb, ray_aabb_entry, rotate, unit, V2};
use super::primitive::{Overlap, Primitive};
use super::shapes::{Body, Obstacle, ObstacleFlags};
use super::sweep::{Sweep, BLOCK};
use crate::error::{CoreError, CoreResult};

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

impl Layer {
    fn new(prims: Vec<Primitive>, owner: Vec<usize>) -> Layer {
        let bvh = build_bvh(&prims);
        Layer { prims, owner, bvh }
    }
}

/// Beam unit vectors for one laser geometry: (field of view bits, beams, vectors).
type BeamTable = (u64, usize, Arc<[V2]>);

/// Rays longer than this are cut to it so that the `f32` BVH bounds stay finite.
const MAX_RAY: f64 = 1e30;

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

    fn place_robots(&mut self, poses: &[[f64; 3]]) -> CoreResult<()> {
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

    /// First thing hit by the ray from `origin` along `dir` (normalised here) within `max_range`,
    /// ignoring the body of robot `exclude_robot`: the distance and what was hit. A ray starting
    /// inside a solid hits it at 0; touching counts (see [`Primitive`]); a zero or non-finite
    /// direction hits nothing.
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
    fn cast(&self, o: V2, d: V2, max: f64, exclude: Option<usize>) -> Option<(f64, Hit)> {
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

    /// Fills `out` (`spec.samples` long) with robot `robot`'s laser readings at the current
    /// poses and step; its own body is invisible to it, other robots are seen.
    pub fn scan(&self, robot: usize, spec: &LaserSpec, out: &mut [f32]) -> CoreResult<()> {
        spec.validate()?;
        if robot >= self.robot_count() {
            return Err(CoreError::invalid(
                "robot",
                format!("no robot {robot} among {}", self.robot_count()),
            ));
        }
        if out.len() != spec.samples {
            return Err(CoreError::invalid(
                "out",
                format!("needs {} ranges (laser.samples), got {}", spec.samples, out.len()),
            ));
        }
        self.scan_into(robot, spec, out);
        Ok(())
    }

    /// Scans every robot into `out` (robot-major, `robots x samples`), robots in parallel on
    /// `pool`. `specs` holds one laser for all robots or one per
    /// robot, all with the same `samples`. Each robot's readings depend only on the world, so
    /// they are bit-identical whatever the pool size.
    pub fn scan_all(&self, specs: &[LaserSpec], out: &mut [f32], pool: &Pool) -> CoreResult<()> {
        let n = self.robot_count();
        if specs.is_empty() || (specs.len() != 1 && specs.len() != n) {
            return Err(CoreError::invalid(
                "laser",
                format!("give one laser for all robots or one per robot ({n}), got {}", specs.len()),
            ));
        }
        for s in specs {
            s.validate()?;
        }
        let samples = specs[0].samples;
        if let Some(s) = specs.iter().find(|s| s.samples != samples) {
            return Err(CoreError::invalid(
                "laser.samples",
                format!("all lasers need the same number of beams, got {samples} and {}", s.samples),
            ));
        }
        if out.len() != n * samples {
            return Err(CoreError::invalid(
                "out",
                format!("needs {n} x {samples} ranges, got {}", out.len()),
            ));
        }
        let spec_of = |i: usize| &specs[if specs.len() == 1 { 0 } else { i }];
        if n <= 1 || pool.current_num_threads() <= 1 {
            // On the caller's thread: handing a job to a one-thread pool costs a context
            // switch each way, longer than a scan.
            for (i, ranges) in out.chunks_mut(samples).enumerate() {
                self.scan_into(i, spec_of(i), ranges);
            }
            return Ok(());
        }
        // Robot 0 first, on the caller's thread: its beam-piece casts, times the robots,
        // estimate the scan's work, and below `PARALLEL_MIN_CASTS` the hand-off to the team
        // costs more than it saves (and a team for one remaining robot saves nothing). The
        // estimate depends only on the world, and each robot's
        // readings only on the world, so the readings are the same bits either way.
        let (first, rest) = out.split_at_mut(samples);
        let casts = self.scan_into(0, spec_of(0), first);
        if n < 3 || casts.saturating_mul(n) < parallel_min_casts() {
            for (i, ranges) in rest.chunks_mut(samples).enumerate() {
                self.scan_into(i + 1, spec_of(i + 1), ranges);
            }
            return Ok(());
        }
        pool.run(true, |parallel| {
            if parallel {
                rest.par_chunks_mut(samples).enumerate().for_each(|(i, ranges)| {
                    self.scan_into(i + 1, spec_of(i + 1), ranges);
                })
            } else {
                rest.chunks_mut(samples).enumerate().for_each(|(i, ranges)| {
                    self.scan_into(i + 1, spec_of(i + 1), ranges);
                })
            }
        });
        Ok(())
    }

    /// The beams' unit vectors relative to the sensor heading (cached per geometry).
    fn beams(&self, spec: &LaserSpec) -> Arc<[V2]> {
        let key = (spec.fov.to_bits(), spec.samples);
        let mut cache = self.beam_table.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((fov, n, table)) = cache.as_ref() {
            if (*fov, *n) == key {
                return table.clone();
            }
        }
        let table: Arc<[V2]> = (0..spec.samples).map(|k| unit(spec.beam_angle(k))).collect();
        *cache = Some((key.0, key.1, table.clone()));
        table
    }

    /// Robot `robot`'s readings by angular sweep over the pieces its beams can reach (see
    /// [`super::sweep`]): the nearest hit of every beam, exactly. Returns the number of
    /// beam-piece casts it made.
    fn scan_into(&self, robot: usize, spec: &LaserSpec, out: &mut [f32]) -> usize {
        let [x, y, theta] = self.poses[robot];
        let (s, c) = theta.sin_cos();
        let origin = V2::new(x, y) + rotate(V2::new(spec.mount[0], spec.mount[1]), c, s);
        let (hs, hc) = crate::math::sin_cos(theta + spec.mount[2]);
        let table = self.beams(spec);
        let dirs: Vec<V2> = table.iter().map(|u| rotate(*u, hc, hs)).collect();
        let inv: Vec<V2> = dirs.iter().map(|d| V2::new(1.0 / d.x, 1.0 / d.y)).collect();
        let n = spec.samples;
        let (mut best, mut hit, mut block_max) = (vec![0.0; n], vec![false; n], vec![0.0; n.div_ceil(BLOCK)]);
        let mut sweep = Sweep {
            o: origin,
            h: V2::new(hc, hs),
            fov: spec.fov,
            step: if n > 1 { spec.fov / (n - 1) as f64 } else { 0.0 },
            dirs: &dirs,
            inv: &inv,
            best: &mut best,
            hit: &mut hit,
            block_max: &mut block_max,
            range: spec.range_max.min(MAX_RAY),
            casts: 0,
        };
        sweep.reset();
        sweep.pieces(&self.rays.prims, &self.rays.bvh, self.rays.prims.len() <= LINEAR_MAX, None);
        sweep.pieces(&self.robot_prims, &self.robot_bvh, self.robot_prims.len() <= LINEAR_MAX, Some(robot));
        let casts = sweep.casts;
        for (k, r) in out.iter_mut().enumerate() {
            *r = spec.reading(hit[k].then_some(best[k]), self.step, robot, k);
        }
        casts
    }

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

fn build_bvh(prims: &[Primitive]) -> Bvh {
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

/// Scans estimated at fewer beam-piece casts than this (robot 0's casts times the robots) run
/// on the caller's thread. Measured on 2 idle cores (docs/design.md): a room scan casts each
/// beam about once (1089 casts per 1081-beam robot), 2 threads ran 0.75x as fast as 1 at 2178
/// casts, 1.2x at 3267, 1.3x at 5445; the cave's 2 robots (13,182) ran 1.74x.
const PARALLEL_MIN_CASTS: usize = 5_000;

/// [`PARALLEL_MIN_CASTS`], or `PLATOON_PARALLEL_MIN_CASTS` when set (for measuring the choice).
fn parallel_min_casts() -> usize {
    static V: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *V.get_or_init(|| {
        std::env::var("PLATOON_PARALLEL_MIN_CASTS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(PARALLEL_MIN_CASTS)
    })
}

/// Worlds with at most this many pieces are searched piece by piece: cheaper than a best-first
/// BVH walk, which keeps a heap per ray.
const LINEAR_MAX: usize = 16;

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI, TAU};

    /// Independent truth: slab test in the box frame.
    fn slab(o: [f64; 2], d: [f64; 2], c: [f64; 2], h: [f64; 2], angle: f64) -> Option<f64> {
        let (s, co) = angle.sin_cos();
        let (rx, ry) = (o[0] - c[0], o[1] - c[1]);
        let o = [co * rx + s * ry, -s * rx + co * ry];
        let d = [co * d[0] + s * d[1], -s * d[0] + co * d[1]];
        let (mut t0, mut t1) = (0.0_f64, f64::INFINITY);
        for k in 0..2 {
            if d[k] == 0.0 {
                if o[k].abs() > h[k] {
                    return None;
                }
            } else {
                let (a, b) = ((-h[k] - o[k]) / d[k], (h[k] - o[k]) / d[k]);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        (t0 <= t1).then_some(t0)
    }

    /// Independent truth: the quadratic |o + t d - c|^2 = r^2.
    fn quadratic(o: [f64; 2], d: [f64; 2], c: [f64; 2], r: f64) -> Option<f64> {
        let m = [o[0] - c[0], o[1] - c[1]];
        let cc = m[0] * m[0] + m[1] * m[1] - r * r;
        if cc <= 0.0 {
            return Some(0.0);
        }
        let b = 2.0 * (m[0] * d[0] + m[1] * d[1]);
        let disc = b * b - 4.0 * cc;
        if disc < 0.0 {
            return None;
        }
        let t = (-b - disc.sqrt()) / 2.0;
        (t >= 0.0).then_some(t)
    }

    fn field_of<T: std::fmt::Debug>(r: CoreResult<T>) -> String {
        match r {
            Err(CoreError::Invalid { field, .. }) => field,
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    const BOXES: [([f64; 2], [f64; 2], f64); 3] =
        [([4.0, 1.0], [0.5, 1.25], 0.0), ([-3.0, 2.5], [1.0, 0.3], 0.7), ([0.5, -4.0], [2.0, 0.5], -1.2)];
    const DISCS: [([f64; 2], f64); 2] = [([-2.0, -2.0], 0.8), ([1.0, 4.0], 1.5)];

    fn analytic_world() -> World {
        let mut obs: Vec<Obstacle> = BOXES
            .iter()
            .map(|&(center, half_extents, angle)| Obstacle::Box { center, half_extents, angle })
            .collect();
        obs.extend(DISCS.iter().map(|&(center, radius)| Obstacle::Disc { center, radius }));
        World::new(obs, vec![], &[]).unwrap()
    }

    fn analytic_truth(o: [f64; 2], d: [f64; 2], max: f64) -> Option<(f64, Hit)> {
        let boxes = BOXES
            .iter()
            .enumerate()
            .filter_map(|(i, &(c, h, a))| slab(o, d, c, h, a).map(|t| (t, Hit::Obstacle(i))));
        let discs = DISCS
            .iter()
            .enumerate()
            .filter_map(|(i, &(c, r))| quadratic(o, d, c, r).map(|t| (t, Hit::Obstacle(3 + i))));
        boxes.chain(discs).filter(|&(t, _)| t <= max).min_by(|a, b| a.0.total_cmp(&b.0))
    }

    #[test]
    fn world_rays_match_analytic_boxes_and_discs() {
        let world = analytic_world();
        let mut seed = 42;
        let (mut hits, mut misses) = (0, 0);
        for _ in 0..200 {
            let o = [lcg(&mut seed) * 12.0 - 6.0, lcg(&mut seed) * 12.0 - 6.0];
            for k in 0..90 {
                let a = k as f64 * TAU / 90.0 + 0.001;
                let d = [a.cos(), a.sin()];
                let got = world.cast(V2::new(o[0], o[1]), V2::new(d[0], d[1]), 30.0, None);
                let want = analytic_truth(o, d, 30.0);
                match (got, want) {
                    (Some((t, h)), Some((tw, hw))) => {
                        assert!((t - tw).abs() < 1e-9, "{o:?} {a}: {t} vs {tw}");
                        if t > 0.0 {
                            assert_eq!(h, hw);
                        }
                        hits += 1;
                    }
                    (None, None) => misses += 1,
                    other => panic!("{o:?} {a}: {other:?}"),
                }
            }
        }
        assert!(hits > 1000 && misses > 1000, "{hits} {misses}");
        // Exact cases, including the conventions at the boundary.
        let c = |o: [f64; 2], d: [f64; 2]| world.cast_ray(o, d, 30.0, None);
        assert_eq!(c([0.0, 1.0], [1.0, 0.0]), Some((3.5, Hit::Obstacle(0))));
        // Along the top edge of box 0 (y = 2.25): touching is a hit, at the edge's start.
        assert_eq!(c([0.0, 2.25], [1.0, 0.0]), Some((3.5, Hit::Obstacle(0))));
        assert_eq!(c([0.0, 2.25 + 1e-9], [1.0, 0.0]), None);
        // Tangent to disc 4 (centre (1, 4), r 1.5) at its bottom... from the left, y = 5.5: top.
        assert_eq!(c([-5.0, 5.5], [1.0, 0.0]), Some((6.0, Hit::Obstacle(4))));
        assert_eq!(c([-5.0, 5.5 + 1e-9], [1.0, 0.0]), None);
        // Starting inside a solid: 0.
        assert_eq!(c([4.0, 1.0], [0.0, 1.0]), Some((0.0, Hit::Obstacle(0))));
        // Beyond max range: nothing; exactly at it: a hit.
        assert_eq!(world.cast_ray([0.0, 1.0], [1.0, 0.0], 3.4, None), None);
        assert_eq!(world.cast_ray([0.0, 1.0], [1.0, 0.0], 3.5, None), Some((3.5, Hit::Obstacle(0))));
        assert_eq!(c([0.0, 1.0], [0.0, 0.0]), None);
        // A scan in free space reads range_max where nothing is hit.
        let w = World::new(analytic_world().obstacles().to_vec(), vec![Body::ERRATIC], &[[0.0, 1.0, 0.0]])
            .unwrap();
        let spec = LaserSpec { samples: 5, fov: PI, range_max: 30.0, ..LaserSpec::default() };
        let mut r = [0.0_f32; 5];
        w.scan(0, &spec, &mut r).unwrap();
        for (k, &got) in r.iter().enumerate() {
            let a = spec.beam_angle(k);
            let want = analytic_truth([0.0, 1.0], [a.cos(), a.sin()], 30.0).map_or(30.0, |h| h.0);
            assert_eq!(got, want as f32, "beam {k}");
        }
        assert_eq!(r[2], 3.5);
    }

    #[test]
    fn world_own_body_is_invisible_other_robots_are_seen() {
        let bodies = vec![Body::ERRATIC, Body::Disc { radius: 0.5 }];
        let mut w = World::new(vec![], bodies, &[[0.0, 0.0, 0.0], [3.0, 0.0, 0.3]]).unwrap();
        let spec = LaserSpec { samples: 3, fov: PI, range_max: 10.0, ..LaserSpec::default() };
        let mut r = [0.0_f32; 3];
        w.scan(0, &spec, &mut r).unwrap();
        assert_eq!(r, [10.0, 2.5, 10.0]);
        // Robot 1 looks back (beam at +pi/2 after turning by pi/2): sees robot 0's front face.
        w.set_robot_poses(&[[0.0, 0.0, 0.0], [3.0, 0.0, FRAC_PI_2]]).unwrap();
        w.scan(1, &spec, &mut r).unwrap();
        assert_eq!(r[0], 10.0);
        assert!((r[2] as f64 - 2.925).abs() < 1e-6, "{r:?}");
        let (t, hit) = w.cast_ray([3.0, 0.0], [-1.0, 0.0], 10.0, Some(1)).unwrap();
        assert!((t - 2.925).abs() < 1e-12 && hit == Hit::Robot(0));
        assert_eq!(w.cast_ray([3.0, 0.0], [-1.0, 0.0], 10.0, None), Some((0.0, Hit::Robot(1))));
        // A laser mounted ahead of robot 0: readings from the mount, not the centre.
        let front = LaserSpec { mount: [0.05, 0.0, 0.0], ..spec };
        w.scan(0, &front, &mut r).unwrap();
        assert!((r[1] as f64 - 2.45).abs() < 1e-6, "{r:?}");
    }

    #[test]
    fn world_range_min_clamps_and_inside_reads_range_min() {
        let w = World::new(
            vec![Obstacle::rect(0.1, -1.0, 0.2, 1.0)],
            vec![Body::Disc { radius: 0.05 }],
            &[[0.0; 3]],
        )
        .unwrap();
        let spec = LaserSpec { samples: 1, range_min: 0.2, range_max: 5.0, ..LaserSpec::default() };
        let mut r = [0.0_f32];
        w.scan(0, &spec, &mut r).unwrap();
        assert_eq!(r[0], 0.2, "hit at 0.1 < range_min reads range_min");
        let w2 = World::new(w.obstacles().to_vec(), vec![Body::ERRATIC], &[[0.15, 0.0, 0.0]]).unwrap();
        w2.scan(0, &spec, &mut r).unwrap();
        assert_eq!(r[0], 0.2, "inside an obstacle reads range_min");
    }

    #[test]
    fn world_concave_notch_and_walls() {
        // A U opening upward: outer 0..3 x 0..3, notch 1..2 x 1..3.
        let u = vec![
            [0.0, 0.0],
            [3.0, 0.0],
            [3.0, 3.0],
            [2.0, 3.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 3.0],
            [0.0, 3.0],
        ];
        let wall = vec![[5.0, -1.0], [5.0, 4.0]];
        let w = World::new(
            vec![Obstacle::Polygon { points: u }, Obstacle::Polyline { points: wall, closed: false }],
            vec![],
            &[],
        )
        .unwrap();
        let c = |o: [f64; 2], d: [f64; 2]| w.cast_ray(o, d, 30.0, None);
        // From inside the notch: side walls, bottom, and out through the opening.
        assert_eq!(c([1.25, 2.0], [1.0, 0.0]), Some((0.75, Hit::Obstacle(0))));
        assert_eq!(c([1.25, 2.0], [-1.0, 0.0]), Some((0.25, Hit::Obstacle(0))));
        assert_eq!(c([1.5, 2.0], [0.0, -1.0]), Some((1.0, Hit::Obstacle(0))));
        assert_eq!(c([1.5, 2.0], [0.0, 1.0]), None);
        let d = [1.0 / 2f64.sqrt(), -1.0 / 2f64.sqrt()];
        let (t, _) = c([1.0, 2.0], [d[0], d[1]]).unwrap();
        assert_eq!(t, 0.0, "on the notch wall: touching");
        let (t, _) = c([1.25, 2.0], d).unwrap();
        assert!((t - 0.75 * 2f64.sqrt()).abs() < 1e-12, "{t}");
        // From outside, the outline; from inside the solid, 0.
        assert_eq!(c([-1.0, 2.0], [1.0, 0.0]), Some((1.0, Hit::Obstacle(0))));
        assert_eq!(c([0.5, 2.0], [1.0, 0.0]), Some((0.0, Hit::Obstacle(0))));
        // The wall at x = 5 from both sides, and its end when running along it.
        assert_eq!(c([3.5, 2.0], [1.0, 0.0]), Some((1.5, Hit::Obstacle(1))));
        assert_eq!(c([7.0, 2.0], [-1.0, 0.0]), Some((2.0, Hit::Obstacle(1))));
        assert_eq!(c([5.0, 6.0], [0.0, -1.0]), Some((2.0, Hit::Obstacle(1))));
        assert_eq!(c([7.0, 4.5], [-1.0, 0.0]), None);
        assert!(w.point_is_free(1.5, 2.0) && !w.point_is_free(0.5, 0.5) && !w.point_is_free(5.0, 0.0));
        assert!(w.point_is_free(4.9, 0.0) && !w.point_is_free(f64::NAN, 0.0));
    }

    fn room(n_robots: usize) -> (World, Vec<[f64; 3]>) {
        let mut obs = vec![
            Obstacle::Polyline {
                points: vec![[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]],
                closed: true,
            },
            Obstacle::Box { center: [3.0, 3.0], half_extents: [1.0, 0.5], angle: 0.4 },
            Obstacle::Box { center: [-4.0, 5.0], half_extents: [0.8, 0.8], angle: 0.0 },
            Obstacle::Box { center: [-5.0, -4.0], half_extents: [1.5, 0.4], angle: -0.8 },
            Obstacle::Box { center: [6.0, -2.5], half_extents: [0.6, 1.2], angle: 1.0 },
        ];
        obs.push(Obstacle::Box { center: [0.0, -1.0], half_extents: [0.5, 0.5], angle: 0.0 });
        let poses: Vec<[f64; 3]> = (0..n_robots)
            .map(|i| {
                let a = i as f64 * TAU / n_robots as f64;
                [7.5 * a.cos(), 7.5 * a.sin(), a + FRAC_PI_2]
            })
            .collect();
        (World::new(obs, vec![Body::ERRATIC; n_robots], &poses).unwrap(), poses)
    }

    #[test]
    fn world_noise_is_seeded_gaussian_and_thread_independent() {
        let (mut w, poses) = room(8);
        let spec = LaserSpec { noise_std: 0.01, seed: 99, samples: 181, ..LaserSpec::default() };
        let exact_spec = LaserSpec { noise_std: 0.0, ..spec };
        let n = w.robot_count() * spec.samples;
        let mut exact = vec![0.0_f32; n];
        w.scan_all(&[exact_spec], &mut exact, &Pool::new(None).unwrap()).unwrap();
        assert!(exact.iter().all(|&r| r > 0.1 && r < 30.0), "the room is closed, robots are free");
        let mut noisy = vec![0.0_f32; n];
        let (mut sum, mut sum2, mut count) = (0.0, 0.0, 0.0);
        let mut first = Vec::new();
        for step in 0..50 {
            w.set_robot_poses(&poses).unwrap();
            w.scan_all(&[spec], &mut noisy, &Pool::new(None).unwrap()).unwrap();
            if step == 0 {
                first = noisy.clone();
            }
            for (a, b) in noisy.iter().zip(&exact) {
                let e = *a as f64 - *b as f64;
                sum += e;
                sum2 += e * e;
                count += 1.0;
            }
        }
        let mean = sum / count;
        let std = (sum2 / count - mean * mean).sqrt();
        // n = 72,400 deviates: 5 sigma on the mean is 1.9e-4, on the std about 1.3e-4 (+ f32 rounding).
        assert!(mean.abs() < 2e-4, "{mean}");
        assert!((std - 0.01).abs() < 2e-4, "{std}");
        // Same seed and step: same numbers; another world with the same history agrees.
        let (mut w2, _) = room(8);
        w2.set_step(1);
        let mut again = vec![0.0_f32; n];
        w2.scan_all(&[spec], &mut again, &Pool::new(None).unwrap()).unwrap();
        assert_eq!(again, first);
        w2.scan_all(&[LaserSpec { seed: 100, ..spec }], &mut again, &Pool::new(None).unwrap()).unwrap();
        assert_ne!(again, first);
        // Bit-identical across pool sizes, and scan_all equals robot-by-robot scan.
        let mut reference = vec![0.0_f32; n];
        w.scan_all(&[spec], &mut reference, &Pool::new(Some(1)).unwrap()).unwrap();
        for threads in [2, 3, 8] {
            let mut out = vec![0.0_f32; n];
            w.scan_all(&[spec], &mut out, &Pool::new(Some(threads)).unwrap()).unwrap();
            assert!(out.iter().zip(&reference).all(|(a, b)| a.to_bits() == b.to_bits()), "{threads}");
        }
        // Enough work for the thread team (the choice depends on the world only): the
        // same bits again.
        // (In the closed room every beam is cast at least once.)
        let wide = LaserSpec { samples: PARALLEL_MIN_CASTS.div_ceil(w.robot_count()), ..spec };
        let m = w.robot_count() * wide.samples;
        assert!(m >= PARALLEL_MIN_CASTS);
        let (mut serial, mut parallel) = (vec![0.0_f32; m], vec![0.0_f32; m]);
        w.scan_all(&[wide], &mut serial, &Pool::new(Some(1)).unwrap()).unwrap();
        w.scan_all(&[wide], &mut parallel, &Pool::new(Some(2)).unwrap()).unwrap();
        assert!(serial.iter().zip(&parallel).all(|(a, b)| a.to_bits() == b.to_bits()));
        for (i, chunk) in reference.chunks(spec.samples).enumerate() {
            let mut one = vec![0.0_f32; spec.samples];
            w.scan(i, &spec, &mut one).unwrap();
            assert_eq!(one, chunk);
        }
    }

    #[test]
    fn world_flags_split_rays_from_contacts() {
        // Three walls across the x axis at x = 1, 2, 3: hidden (contact only), ghost (seen
        // only), plain. Enough copies of each for the BVH path as well as the linear one.
        for copies in [1, 10] {
            let mut obs = Vec::new();
            let mut flags = Vec::new();
            for (x, contact, visible) in [(1.0, true, false), (2.0, false, true), (3.0, true, true)] {
                for k in 0..copies {
                    obs.push(Obstacle::Box {
                        center: [x, 10.0 * k as f64],
                        half_extents: [0.1, 1.0],
                        angle: 0.0,
                    });
                    flags.push(ObstacleFlags { contact, visible });
                }
            }
            let w =
                World::with_flags(obs, flags, vec![Body::Disc { radius: 0.05 }], &[[0.0, 0.0, 0.0]]).unwrap();
            let (t, hit) = w.cast_ray([0.0, 0.0], [1.0, 0.0], 10.0, Some(0)).unwrap();
            assert!((t - 1.9).abs() < 1e-12 && hit == Hit::Obstacle(copies), "{t} {hit:?}");
            let spec = LaserSpec { fov: 0.1, samples: 1, range_max: 10.0, ..LaserSpec::default() };
            let mut out = [0.0_f32];
            w.scan(0, &spec, &mut out).unwrap();
            assert_eq!(out[0], 1.9_f32);
            // The hidden wall blocks; the ghost does not.
            assert!(w.intersects_obstacle(&Body::ERRATIC, [1.0, 0.0, 0.0]));
            assert!(!w.intersects_obstacle(&Body::ERRATIC, [2.0, 0.0, 0.0]));
            assert!(!w.point_is_free(1.0, 0.0) && w.point_is_free(2.0, 0.0) && !w.point_is_free(3.0, 0.0));
            let mut w = w;
            w.set_robot_poses(&[[2.0, 0.0, 0.0]]).unwrap();
            assert!(w.collisions().is_empty());
            w.set_robot_poses(&[[1.0, 0.0, 0.0]]).unwrap();
            assert_eq!(w.collisions().iter().map(|(_, c)| c.other).collect::<Vec<_>>(), [Hit::Obstacle(0)]);
        }
        let two = vec![Obstacle::rect(0.0, 0.0, 1.0, 1.0); 2];
        assert_eq!(
            field_of(World::with_flags(two, vec![ObstacleFlags::default()], vec![], &[])),
            "world.obstacles"
        );
    }

    #[test]
    fn world_bvh_matches_brute_force_on_10000_boxes() {
        let mut seed = 7;
        let obs: Vec<Obstacle> = (0..10_000)
            .map(|_| Obstacle::Box {
                center: [lcg(&mut seed) * 100.0 - 50.0, lcg(&mut seed) * 100.0 - 50.0],
                half_extents: [0.02 + 0.1 * lcg(&mut seed), 0.02 + 0.1 * lcg(&mut seed)],
                angle: lcg(&mut seed) * PI,
            })
            .collect();
        let poses = [[0.0, 0.0, 0.0], [20.0, -13.0, 1.0], [-37.0, 41.0, -2.0], [49.0, 49.0, 3.0]];
        let w = World::new(obs, vec![Body::Disc { radius: 0.01 }; 4], &poses).unwrap();
        let spec = LaserSpec { fov: TAU, samples: 720, range_max: 30.0, ..LaserSpec::default() };
        let mut out = vec![0.0_f32; 4 * 720];
        w.scan_all(&[spec], &mut out, &Pool::new(None).unwrap()).unwrap();
        let mut hits = 0;
        for (i, p) in poses.iter().enumerate() {
            for k in 0..spec.samples {
                let d = unit(p[2] + spec.beam_angle(k));
                let o = V2::new(p[0], p[1]);
                let brute =
                    w.primitives().iter().filter_map(|q| q.cast_ray(o, d, spec.range_max)).reduce(f64::min);
                hits += brute.is_some() as usize;
                assert_eq!(out[i * 720 + k], spec.reading(brute, 0, i, k), "robot {i} beam {k}");
            }
        }
        assert!(hits > 1000, "{hits}");
    }

    #[test]
    fn world_collisions_with_margin() {
        let eps = 1e-6;
        let h = 0.075;
        // Robot 0 (box) left of obstacle 0; robot 1 (disc r 0.2) below obstacle 1; robot 2 free.
        let obstacles = |gap: f64| {
            vec![
                Obstacle::rect(h + gap, -1.0, 1.0, 1.0),
                Obstacle::Disc { center: [0.0, 5.0 + 0.2 + 0.3 + gap], radius: 0.3 },
                Obstacle::Polyline { points: vec![[-9.0, -9.0], [-9.0, 9.0]], closed: false },
            ]
        };
        let bodies =
            vec![Body::ERRATIC, Body::Disc { radius: 0.2 }, Body::ERRATIC, Body::Disc { radius: 0.2 }];
        let poses = [[0.0, 0.0, 0.0], [0.0, 5.0, 0.0], [-5.0, 0.0, 0.0], [-5.0, 0.4 + eps, 0.0]];
        let apart = World::new(obstacles(eps), bodies.clone(), &poses).unwrap();
        assert!(apart.collisions().is_empty(), "{:?}", apart.collisions());
        let mut poses_in = poses;
        poses_in[3][1] = 0.4 - eps + 0.075 - 0.2;
        // robot 3 disc now overlaps robot 2's box: box top at 0.075, disc bottom at 0.075 - eps
        let touching = World::new(obstacles(-eps), bodies.clone(), &poses_in).unwrap();
        let c = touching.collisions();
        assert_eq!(c.len(), 3, "{c:?}");
        assert_eq!((c[0].0, c[0].1.other), (0, Hit::Obstacle(0)));
        assert!((c[0].1.depth - eps).abs() < 1e-12 && c[0].1.normal == [1.0, 0.0]);
        assert_eq!((c[1].0, c[1].1.other), (1, Hit::Obstacle(1)));
        assert!((c[1].1.depth - eps).abs() < 1e-12);
        assert!((c[1].1.normal[1] - 1.0).abs() < 1e-12, "{:?}", c[1].1.normal);
        assert_eq!((c[2].0, c[2].1.other), (2, Hit::Robot(3)));
        assert!((c[2].1.depth - eps).abs() < 1e-9);
        // Stall checks on hypothetical poses, and a wall.
        let w = &apart;
        assert!(!w.intersects_obstacle(&Body::ERRATIC, [0.0, 0.0, 0.0]));
        assert!(w.intersects_obstacle(&Body::ERRATIC, [2.0 * eps, 0.0, 0.0]));
        assert!(w.intersects_obstacle(&Body::ERRATIC, [0.0, 0.0, 0.3]), "rotated corners reach it");
        assert!(w.intersects_obstacle(&Body::ERRATIC, [-9.0 + h - eps, 0.0, 0.0]));
        assert!(!w.intersects_obstacle(&Body::ERRATIC, [-9.0 + h + eps, 0.0, 0.0]));
        assert!(w.intersects_obstacle(&Body::ERRATIC, [f64::NAN, 0.0, 0.0]));
        assert!(w.intersects_robot(&Body::ERRATIC, [-5.0, -0.15, 0.0], None));
        assert!(!w.intersects_robot(&Body::ERRATIC, [-5.0, -0.15 - eps, 0.0], None));
        assert!(!w.intersects_robot(&Body::ERRATIC, [-5.0, 0.0, 0.0], Some(2)));
    }

    #[test]
    fn world_validation_names_fields() {
        let bad_obstacle =
            vec![Obstacle::rect(0.0, 0.0, 1.0, 1.0), Obstacle::Disc { center: [0.0, 0.0], radius: -1.0 }];
        assert_eq!(field_of(World::new(bad_obstacle, vec![], &[])), "world.obstacles[1].radius");
        let bodies = vec![Body::ERRATIC, Body::Disc { radius: 0.0 }];
        assert_eq!(field_of(World::new(vec![], bodies, &[[0.0; 3]; 2])), "world.robots[1].radius");
        assert_eq!(field_of(World::new(vec![], vec![Body::ERRATIC], &[])), "world.robot_poses");
        let mut w = World::new(vec![], vec![Body::ERRATIC; 2], &[[0.0; 3]; 2]).unwrap();
        assert_eq!(
            field_of(w.set_robot_poses(&[[0.0; 3], [0.0, f64::INFINITY, 0.0]])),
            "world.robot_poses[1]"
        );
        let spec = LaserSpec { samples: 4, ..LaserSpec::default() };
        let mut out = vec![0.0_f32; 8];
        assert_eq!(field_of(w.scan(2, &spec, &mut out[..4])), "robot");
        assert_eq!(field_of(w.scan(0, &spec, &mut out)), "out");
        assert_eq!(field_of(w.scan(0, &LaserSpec { fov: -1.0, ..spec }, &mut out[..4])), "laser.fov");
        assert_eq!(field_of(w.scan_all(&[spec; 3], &mut out, &Pool::new(None).unwrap())), "laser");
        assert_eq!(
            field_of(w.scan_all(
                &[spec, LaserSpec { samples: 5, ..spec }],
                &mut out,
                &Pool::new(None).unwrap()
            )),
            "laser.samples"
        );
        assert_eq!(field_of(w.scan_all(&[spec], &mut out[..7], &Pool::new(None).unwrap())), "out");
        assert_eq!(field_of(Pool::new(Some(0))), "threads");
        assert!(w.scan_all(&[spec], &mut out, &Pool::new(None).unwrap()).is_ok());
    }

    /// Every beam's nearest hit by brute force: each piece tested along the same direction.
    fn brute_force_scan(w: &World, robot: usize, spec: &LaserSpec) -> Vec<f32> {
        let [x, y, theta] = w.poses[robot];
        let (s, c) = theta.sin_cos();
        let o = V2::new(x, y) + rotate(V2::new(spec.mount[0], spec.mount[1]), c, s);
        let (hs, hc) = crate::math::sin_cos(theta + spec.mount[2]);
        (0..spec.samples)
            .map(|k| {
                let d = rotate(unit(spec.beam_angle(k)), hc, hs);
                let all = w.rays.prims.iter().map(|p| p.cast_ray(o, d, spec.range_max)).chain(
                    w.robot_prims.iter().enumerate().map(|(j, p)| {
                        if j == robot {
                            None
                        } else {
                            p.cast_ray(o, d, spec.range_max)
                        }
                    }),
                );
                let t = all.flatten().fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.min(t))));
                spec.reading(t, w.step, robot, k)
            })
            .collect()
    }

    #[test]
    fn world_sweep_scan_equals_brute_force() {
        let mut seed = 11;
        let (mut exact, mut total) = (0, 0);
        for (case, pieces) in [3usize, 12, 60, 400].into_iter().enumerate() {
            let mut obs = vec![Obstacle::Polyline {
                points: vec![[-12.0, -12.0], [12.0, -12.0], [12.0, 12.0], [-12.0, 12.0]],
                closed: case % 2 == 0,
            }];
            for i in 0..pieces {
                let (cx, cy) = (lcg(&mut seed) * 22.0 - 11.0, lcg(&mut seed) * 22.0 - 11.0);
                let size = 0.05 + lcg(&mut seed) * if pieces > 100 { 0.4 } else { 1.5 };
                obs.push(match i % 4 {
                    0 => Obstacle::rect(cx - size, cy - 0.5 * size, cx + size, cy + 0.5 * size),
                    1 => Obstacle::Box {
                        center: [cx, cy],
                        half_extents: [size, 0.3 * size],
                        angle: lcg(&mut seed) * 3.0,
                    },
                    2 => Obstacle::Disc { center: [cx, cy], radius: size },
                    _ => Obstacle::Polyline {
                        points: vec![[cx, cy], [cx + size, cy + 2.0 * size], [cx - size, cy + size]],
                        closed: false,
                    },
                });
            }
            let n = 7 + 20 * (case % 2);
            let poses: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    [lcg(&mut seed) * 20.0 - 10.0, lcg(&mut seed) * 20.0 - 10.0, lcg(&mut seed) * 7.0 - 3.5]
                })
                .collect();
            let w = World::new(obs, vec![Body::ERRATIC; n], &poses).unwrap();
            let specs = [
                LaserSpec::default(),
                LaserSpec { fov: TAU, samples: 720, range_max: 8.0, ..LaserSpec::default() },
                LaserSpec { fov: 1.0, samples: 2, mount: [0.1, -0.05, 0.4], ..LaserSpec::default() },
                LaserSpec { samples: 1, range_min: 0.3, ..LaserSpec::default() },
                LaserSpec { noise_std: 0.02, seed: 5, samples: 181, ..LaserSpec::default() },
            ];
            for spec in specs {
                let mut out = vec![0.0_f32; n * spec.samples];
                w.scan_all(&[spec], &mut out, &Pool::new(None).unwrap()).unwrap();
                for r in 0..n {
                    // Rectangles are cast by the slab test, other pieces as by `cast_ray`:
                    // readings agree to a float32 rounding, and mostly to the bit.
                    let want = brute_force_scan(&w, r, &spec);
                    let got = &out[r * spec.samples..(r + 1) * spec.samples];
                    for (k, (a, b)) in got.iter().zip(&want).enumerate() {
                        assert!(
                            (a - b).abs() <= f32::EPSILON * a.abs().max(1.0),
                            "case {case} robot {r} beam {k}: {a} vs {b} {spec:?}"
                        );
                    }
                    exact += got.iter().zip(&want).filter(|(a, b)| a == b).count();
                    total += want.len();
                }
            }
        }
        assert!(exact as f64 > 0.99 * total as f64, "{exact} of {total} bit-identical");
    }

    /// `cargo test --release world_scan_throughput -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn world_scan_throughput() {
        let (w, _) = room(50);
        let spec = LaserSpec::default();
        let mut out = vec![0.0_f32; 50 * spec.samples];
        for threads in [1, 2, 4] {
            let pool = Pool::new(Some(threads)).unwrap();
            w.scan_all(&[spec], &mut out, &pool).unwrap();
            let reps = 40;
            let t = std::time::Instant::now();
            for _ in 0..reps {
                w.scan_all(&[spec], &mut out, &pool).unwrap();
            }
            let s = t.elapsed().as_secs_f64();
            let rays = (reps * 50 * spec.samples) as f64;
            println!(
                "room, {threads} thread(s): {:.2} Mrays/s ({:.2} ms per step)",
                rays / s / 1e6,
                s / reps as f64 * 1e3
            );
        }
        // A cave: a 500 x 500 floorplan of smooth blobs stretched to 16 x 16 m.
        let (wpx, hpx) = (500, 500);
        let img: Vec<bool> = (0..wpx * hpx)
            .map(|i| {
                let (x, y) = ((i % wpx) as f64 / wpx as f64, (i / wpx) as f64 / hpx as f64);
                let v = (x * 17.0).sin() * (y * 13.0).cos() + 0.6 * (x * 7.0 + y * 11.0).sin();
                v > 0.55 || i % wpx < 3 || i / wpx < 3 || i % wpx >= wpx - 3 || i / wpx >= hpx - 3
            })
            .collect();
        let place = crate::world::BitmapPlacement {
            center: [0.0, 0.0],
            size: [16.0, 16.0],
            fit: crate::world::BitmapFit::OccupiedBounds,
        };
        let obs = crate::world::bitmap_obstacles(&img, wpx, hpx, &place).unwrap();
        let boxes = obs.len();
        let empty = World::new(obs.clone(), vec![], &[]).unwrap();
        let mut seed = 3;
        let mut poses = Vec::new();
        while poses.len() < 50 {
            let p = [lcg(&mut seed) * 15.0 - 7.5, lcg(&mut seed) * 15.0 - 7.5, lcg(&mut seed) * TAU];
            if !empty.intersects_obstacle(&Body::ERRATIC, p) {
                poses.push(p);
            }
        }
        let w = World::new(obs, vec![Body::ERRATIC; 50], &poses).unwrap();
        for threads in [1, 2] {
            let pool = Pool::new(Some(threads)).unwrap();
            let reps = 40;
            let t = std::time::Instant::now();
            for _ in 0..reps {
                w.scan_all(&[spec], &mut out, &pool).unwrap();
            }
            let s = t.elapsed().as_secs_f64();
            let rays = (reps * 50 * spec.samples) as f64;
            println!(
                "cave ({boxes} boxes), {threads} thread(s): {:.2} Mrays/s ({:.2} ms per step)",
                rays / s / 1e6,
                s / reps as f64 * 1e3
            );
        }
    }
}
