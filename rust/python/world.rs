//! `platoon._core.World`: obstacles, robot bodies and one laser model, with parallel scans, ray
//! casts and contact queries (the heavy calls release the GIL).

use super::convert::{array_vec, Fields};
use super::guarded;
use crate::error::{positive, try_filled};
use crate::pool::Pool;
use crate::world::{
    bitmap_obstacles, BitmapFit, BitmapPlacement, Body, Hit, LaserSpec, MinRangeRule, Obstacle,
    ObstacleFlags, World,
};
use crate::CoreError;
use numpy::{IntoPyArray, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// Obstacles, robot bodies (one dict per pose, or one dict for all) and their shared laser.
#[pyclass(name = "World", module = "platoon._core")]
pub struct PyWorld {
    world: World,
    laser: LaserSpec,
    pool: Pool,
    threads: Option<usize>,
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> PyErr {
    CoreError::invalid(field, message).into()
}

/// An obstacle dict and its flags (`"contact"`, `"visible"`: booleans, default true).
pub(crate) fn obstacle(value: &Bound<'_, PyAny>, i: usize) -> PyResult<(Obstacle, ObstacleFlags)> {
    let mut d = Fields::from_any(value, format!("world.obstacles[{i}]"))?;
    let o = match d.kind(&["box", "disc", "convex", "polygon", "polyline"])?.as_str() {
        "box" => Obstacle::Box {
            center: d.point("center", None)?,
            half_extents: d.point("half_extents", None)?,
            angle: d.f64("angle", Some(0.0))?,
        },
        "disc" => Obstacle::Disc { center: d.point("center", None)?, radius: d.f64("radius", None)? },
        "convex" => Obstacle::ConvexPolygon { points: d.points("points")? },
        "polygon" => Obstacle::Polygon { points: d.points("points")? },
        _ => Obstacle::Polyline { points: d.points("points")?, closed: d.bool("closed", false)? },
    };
    let flags = ObstacleFlags { contact: d.bool("contact", true)?, visible: d.bool("visible", true)? };
    d.finish()?;
    Ok((o, flags))
}

pub(crate) fn body(value: &Bound<'_, PyAny>, prefix: String) -> PyResult<Body> {
    let d_prefix = prefix.clone();
    let mut d = Fields::from_any(value, prefix)?;
    let b = match d.kind(&["box", "disc"])?.as_str() {
        // A box by its full `size` (as scenario files and Stage give it) or its half extents.
        "box" if d.has("size")? => {
            let size = d.point::<2>("size", None)?;
            for (i, s) in size.iter().enumerate() {
                positive(&d.name(&format!("size[{i}]")), *s)?;
            }
            Body::Box { half_extents: [0.5 * size[0], 0.5 * size[1]] }
        }
        "box" => Body::Box { half_extents: d.point("half_extents", None)? },
        _ => Body::Disc { radius: d.f64("radius", None)? },
    };
    d.finish()?;
    b.validate(&d_prefix)?;
    Ok(b)
}

pub(crate) fn laser(value: Option<&Bound<'_, PyAny>>) -> PyResult<LaserSpec> {
    let dflt = LaserSpec::default();
    let Some(value) = value.filter(|v| !v.is_none()) else {
        return Ok(dflt);
    };
    let mut d = Fields::from_any(value, "laser".to_string())?;
    let spec = LaserSpec {
        mount: d.point("mount", Some(dflt.mount))?,
        fov: d.f64("fov", Some(dflt.fov))?,
        samples: d.int("samples", dflt.samples, "a whole number >= 1")?,
        range_min: d.f64("range_min", Some(dflt.range_min))?,
        range_max: d.f64("range_max", Some(dflt.range_max))?,
        noise_std: d.f64("noise_std", Some(dflt.noise_std))?,
        seed: d.int("seed", dflt.seed, "a whole number >= 0")?,
        min_range_rule: match d.opt_str("min_range_rule")? {
            Some(name) => MinRangeRule::parse("laser.min_range_rule", &name)?,
            None => dflt.min_range_rule,
        },
    };
    d.finish()?;
    spec.validate()?;
    Ok(spec)
}

fn poses(a: &PyReadonlyArrayDyn<'_, f64>, robots: Option<usize>) -> PyResult<Vec<[f64; 3]>> {
    let (flat, _) = array_vec("world.robot_poses", a, &[robots, Some(3)])?;
    Ok(flat.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect())
}

fn hit(h: Hit) -> (&'static str, usize) {
    match h {
        Hit::Obstacle(i) => ("obstacle", i),
        Hit::Robot(i) => ("robot", i),
    }
}

fn finite_all(field: &str, v: &[f64]) -> PyResult<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite, got {v:?}")))
    }
}

impl PyWorld {
    fn robot_index(&self, field: &str, i: usize) -> PyResult<usize> {
        if i < self.world.robot_count() {
            Ok(i)
        } else {
            Err(invalid(field, format!("no robot {i} among {}", self.world.robot_count())))
        }
    }
}

#[pymethods]
impl PyWorld {
    #[new]
    #[pyo3(signature = (obstacles, bodies, poses, *, laser = None, threads = None))]
    fn new(
        py: Python<'_>,
        obstacles: Vec<Bound<'_, PyAny>>,
        bodies: Bound<'_, PyAny>,
        poses: PyReadonlyArrayDyn<'_, f64>,
        laser: Option<Bound<'_, PyAny>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let (obstacles, flags): (Vec<_>, Vec<_>) = obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| obstacle(o, i))
            .collect::<PyResult<Vec<_>>>()?
            .into_iter()
            .unzip();
        let poses = self::poses(&poses, None)?;
        let n = poses.len();
        let bodies = if bodies.is_instance_of::<PyDict>() {
            let b = body(&bodies, "world.robots".to_string())?;
            b.validate("world.robots")?;
            vec![b; n]
        } else {
            let items: Vec<Bound<'_, PyAny>> = bodies
                .extract()
                .map_err(|_| invalid("world.robots", "must be a body dict or a list of them"))?;
            if items.len() != n {
                return Err(invalid(
                    "world.robots",
                    format!("{} bodies for {n} poses (give one per pose, or one dict for all)", items.len()),
                ));
            }
            items
                .iter()
                .enumerate()
                .map(|(i, b)| body(b, format!("world.robots[{i}]")))
                .collect::<PyResult<_>>()?
        };
        let laser = self::laser(laser.as_ref())?;
        let pool = Pool::new(threads)?;
        let world = py.detach(|| guarded(|| World::with_flags(obstacles, flags, bodies, &poses)))?;
        Ok(PyWorld { world, laser, pool, threads })
    }

    /// Number of robots.
    #[getter]
    fn robots(&self) -> usize {
        self.world.robot_count()
    }

    /// Number of obstacles, as given.
    #[getter]
    fn obstacles(&self) -> usize {
        self.world.obstacles().len()
    }

    /// Beams per scan (laser.samples).
    #[getter]
    fn samples(&self) -> usize {
        self.laser.samples
    }

    /// Threads of the world's own pool; None when scans use the shared pool (one per core).
    #[getter]
    fn threads(&self) -> Option<usize> {
        self.threads
    }

    /// The step number that keys laser noise (0 at construction, +1 per set_poses).
    #[getter]
    fn step(&self) -> u64 {
        self.world.step()
    }

    /// Current robot poses, shape (N, 3): x, y, theta.
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let flat: Vec<f64> = self.world.poses().iter().flatten().copied().collect();
        flat.into_pyarray(py).reshape([self.world.robot_count(), 3])
    }

    /// The laser in use, every field filled in.
    #[getter]
    fn laser<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let l = &self.laser;
        let d = PyDict::new(py);
        d.set_item("fov", l.fov)?;
        d.set_item("samples", l.samples)?;
        d.set_item("range_min", l.range_min)?;
        d.set_item("range_max", l.range_max)?;
        d.set_item("noise_std", l.noise_std)?;
        d.set_item("seed", l.seed)?;
        d.set_item("min_range_rule", l.min_range_rule.name())?;
        d.set_item("mount", l.mount.to_vec())?;
        Ok(d)
    }

    /// Moves every robot to `poses` (N, 3) and advances the step by one.
    fn set_poses(&mut self, poses: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        let poses = self::poses(&poses, Some(self.world.robot_count()))?;
        Ok(self.world.set_robot_poses(&poses)?)
    }

    /// Every robot's laser readings, float32 (N, samples), robots in parallel, GIL released.
    fn scan<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, samples) = (self.world.robot_count(), self.laser.samples);
        let mut out = try_filled(
            n as u128 * samples as u128,
            0.0_f32,
            "laser.samples",
            &format!("the scans of {n} robots with {samples} beams each"),
        )?;
        let (world, laser, pool) = (&self.world, &self.laser, &self.pool);
        py.detach(|| guarded(|| world.scan_all(std::slice::from_ref(laser), &mut out, pool)))?;
        out.into_pyarray(py).reshape([n, samples])
    }

    /// First hit of the ray within max_range: (distance, "obstacle" | "robot", index) or None.
    #[pyo3(signature = (origin, direction, max_range, exclude_robot = None))]
    fn cast_ray(
        &self,
        origin: [f64; 2],
        direction: [f64; 2],
        max_range: f64,
        exclude_robot: Option<usize>,
    ) -> PyResult<Option<(f64, &'static str, usize)>> {
        finite_all("origin", &origin)?;
        finite_all("direction", &direction)?;
        if direction == [0.0, 0.0] {
            return Err(invalid("direction", "must not be zero"));
        }
        if max_range.is_nan() || max_range < 0.0 {
            return Err(invalid("max_range", format!("must be >= 0, got {max_range}")));
        }
        if let Some(i) = exclude_robot {
            self.robot_index("exclude_robot", i)?;
        }
        let h = self.world.cast_ray(origin, direction, max_range, exclude_robot);
        Ok(h.map(|(t, h)| {
            let (kind, index) = hit(h);
            (t, kind, index)
        }))
    }

    /// Every intersection now: (robot, "obstacle" | "robot", index, depth), sorted.
    fn collisions(&self, py: Python<'_>) -> PyResult<Vec<(usize, &'static str, usize, f64)>> {
        let world = &self.world;
        let contacts = py.detach(|| guarded(|| Ok::<_, PyErr>(world.collisions())))?;
        Ok(contacts
            .into_iter()
            .map(|(i, c)| {
                let (kind, index) = hit(c.other);
                (i, kind, index, c.depth)
            })
            .collect())
    }

    /// Whether robot `robot`'s body, at `pose` (default: its current pose), touches an obstacle.
    #[pyo3(signature = (robot, pose = None))]
    fn intersects_obstacle(&self, robot: usize, pose: Option<[f64; 3]>) -> PyResult<bool> {
        let i = self.robot_index("robot", robot)?;
        let pose = pose.unwrap_or(self.world.poses()[i]);
        finite_all("pose", &pose)?;
        Ok(self.world.intersects_obstacle(&self.world.bodies()[i], pose))
    }

    /// Whether the point lies outside every obstacle (walls count as occupied).
    fn point_is_free(&self, x: f64, y: f64) -> PyResult<bool> {
        finite_all("point", &[x, y])?;
        Ok(self.world.point_is_free(x, y))
    }

    /// Occupied pixels (bool (H, W), row 0 on top) as box obstacle dicts, stretched to `size`.
    #[staticmethod]
    #[pyo3(signature = (occupied, center, size, *, fit = "occupied_bounds"))]
    fn rectangles_from_bitmap<'py>(
        py: Python<'py>,
        occupied: Bound<'py, PyAny>,
        center: [f64; 2],
        size: [f64; 2],
        fit: &str,
    ) -> PyResult<Bound<'py, PyList>> {
        let arr = occupied
            .cast::<numpy::PyArrayDyn<bool>>()
            .map_err(|_| invalid("occupied", "must be a bool numpy array of shape (H, W)"))?;
        let arr = arr.readonly();
        let shape = arr.shape().to_vec();
        let [h, w] = shape[..] else {
            return Err(invalid("occupied", format!("must have shape (H, W), got {shape:?}")));
        };
        let img: Vec<bool> = arr.as_array().iter().copied().collect();
        let fit = match fit {
            "occupied_bounds" => BitmapFit::OccupiedBounds,
            "whole_image" => BitmapFit::WholeImage,
            other => {
                return Err(invalid(
                    "fit",
                    format!("unknown fit '{other}'; allowed: occupied_bounds, whole_image"),
                ))
            }
        };
        let placement = BitmapPlacement { center, size, fit };
        let obstacles = py.detach(|| guarded(|| bitmap_obstacles(&img, w, h, &placement)))?;
        let out = PyList::empty(py);
        for o in obstacles {
            let Obstacle::Box { center, half_extents, angle } = o else {
                unreachable!("bitmaps become boxes")
            };
            let d = PyDict::new(py);
            d.set_item("type", "box")?;
            d.set_item("center", center.to_vec())?;
            d.set_item("half_extents", half_extents.to_vec())?;
            d.set_item("angle", angle)?;
            out.append(d)?;
        }
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "World(robots={}, obstacles={}, samples={})",
            self.world.robot_count(),
            self.world.obstacles().len(),
            self.laser.samples
        )
    }
}
