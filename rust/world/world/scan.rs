//! Laser scans ([`World::scan`], [`World::scan_all`]): each robot's readings by angular sweep
//! over the pieces its beams can reach, robots in parallel when the work pays for the threads.

use std::sync::Arc;

use rayon::prelude::*;

use super::rays::LINEAR_MAX;
use super::{World, MAX_RAY};
use crate::error::{CoreError, CoreResult};
use crate::pool::Pool;
use crate::world::laser::LaserSpec;
use crate::world::math::{rotate, unit, V2};
use crate::world::sweep::{Sweep, BLOCK};

impl World {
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
    /// [`world::sweep`](crate::world::sweep)): the nearest hit of every beam, exactly. Returns the
    /// number of beam-piece casts it made.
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
}

/// Scans estimated at fewer beam-piece casts than this (robot 0's casts times the robots) run
/// on the caller's thread. Measured on 2 idle cores (docs/design.md): a room scan casts each
/// beam about once (1089 casts per 1081-beam robot), 2 threads ran 0.75x as fast as 1 at 2178
/// casts, 1.2x at 3267, 1.3x at 5445; the cave's 2 robots (13,182) ran 1.74x.
pub(super) const PARALLEL_MIN_CASTS: usize = 5_000;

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
