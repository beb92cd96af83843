//! `platoon._core.RobotSimulation`: the robot mode, advanced in chunks with the GIL released.

use super::convert::{array_vec, shaped, Fields};
use super::guarded;
use super::simulation::PySimulation;
use super::world::{body, laser, obstacle};
use crate::robot::{
    ControllerSpec, FieldFollowParams, Limits, OdometryNoise, SmoothParams, TurnThenGoParams,
};
use crate::sim::{Mode, RobotFrames, RobotSim, RobotSimSpec};
use crate::CoreError;
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// Differential-drive robots in a world under a DGVF planner or following its field.
#[pyclass(name = "RobotSimulation", module = "platoon._core")]
pub struct PyRobotSimulation {
    sim: RobotSim,
}

fn limits(d: Option<Bound<'_, PyDict>>, base: Limits, prefix: &'static str) -> PyResult<Limits> {
    let Some(d) = d else { return Ok(base) };
    let mut f = Fields::new(d, prefix);
    let l = Limits {
        v_min: f.f64("v_min", Some(base.v_min))?,
        v_max: f.f64("v_max", Some(base.v_max))?,
        omega_max: f.f64("omega_max", Some(base.omega_max))?,
        accel_max: f.f64("accel_max", Some(base.accel_max))?,
        alpha_max: f.f64("alpha_max", Some(base.alpha_max))?,
        jerk_max: f.f64("jerk_max", Some(base.jerk_max))?,
    };
    f.finish()?;
    l.validate(prefix)?;
    Ok(l)
}

fn controller(name: &str, params: Option<Bound<'_, PyDict>>) -> PyResult<ControllerSpec> {
    let spec = ControllerSpec::parse_name(name)?;
    let Some(d) = params else { return Ok(spec) };
    let mut f = Fields::new(d, "robot.controller");
    let spec = match spec {
        ControllerSpec::TurnThenGo(p) => ControllerSpec::TurnThenGo(TurnThenGoParams {
            angle_tolerance: f.f64("angle_tolerance", Some(p.angle_tolerance))?,
            turn_rate: f.f64("turn_rate", Some(p.turn_rate))?,
            speed: f.f64("speed", Some(p.speed))?,
            arrive_tolerance: f.f64("arrive_tolerance", Some(p.arrive_tolerance))?,
            stop_range: f.f64("stop_range", Some(p.stop_range))?,
            wait: f.f64("wait", Some(p.wait))?,
        }),
        ControllerSpec::Smooth(p) => ControllerSpec::Smooth(SmoothParams {
            speed: f.f64("speed", Some(p.speed))?,
            k_rho: f.f64("k_rho", Some(p.k_rho))?,
            k_alpha: f.f64("k_alpha", Some(p.k_alpha))?,
            cos_power: f.f64("cos_power", Some(p.cos_power))?,
            arrive_tolerance: f.f64("arrive_tolerance", Some(p.arrive_tolerance))?,
            stop_range: f.f64("stop_range", Some(p.stop_range))?,
            slow_range: f.f64("slow_range", Some(p.slow_range))?,
            wait: f.f64("wait", Some(p.wait))?,
            limits: p.limits,
        }),
        ControllerSpec::Field(p) => ControllerSpec::Field(FieldFollowParams {
            heading_gain: f.f64("heading_gain", Some(p.heading_gain))?,
            speed_gain: f.f64("speed_gain", Some(p.speed_gain))?,
            feedforward: f.f64("feedforward", Some(if p.feedforward { 1.0 } else { 0.0 }))? != 0.0,
            stop_range: f.f64("stop_range", Some(p.stop_range))?,
            limits: p.limits,
        }),
    };
    f.finish()?;
    spec.validate()?;
    Ok(spec)
}

fn frames_to_dict<'py>(
    py: Python<'py>,
    f: RobotFrames,
    n: usize,
    samples: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let rows = f.t.len();
    let scans = f.scan_t.len();
    let out = PyDict::new(py);
    out.set_item("t", f.t.into_pyarray(py))?;
    out.set_item("pose", shaped(py, f.pose, &[rows, n, 3])?)?;
    out.set_item("goal", shaped(py, f.goal, &[rows, n, 2])?)?;
    out.set_item("cmd", shaped(py, f.cmd, &[rows, n, 2])?)?;
    out.set_item("w", shaped(py, f.w, &[rows, n])?)?;
    out.set_item("w_star", f.w_star.into_pyarray(py))?;
    out.set_item("repulsion", shaped(py, f.repulsion, &[rows, n])?)?;
    out.set_item("path_error", shaped(py, f.path_error, &[rows, n, 2])?)?;
    out.set_item("scan", shaped(py, f.scan, &[scans, n, samples])?)?;
    out.set_item("scan_t", f.scan_t.into_pyarray(py))?;
    Ok(out)
}

#[pymethods]
impl PyRobotSimulation {
    #[new]
    #[pyo3(signature = (
        planner, poses, *, obstacles, body, laser = None, controller, controller_params = None,
        limits = None, control_period = 0.1, mode = "goal_barrier", feedback = "planned",
        odometry = None, stall = true, threads = None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        planner: &PySimulation,
        poses: PyReadonlyArrayDyn<'_, f64>,
        obstacles: Bound<'_, PyList>,
        body: Bound<'_, PyAny>,
        laser: Option<Bound<'_, PyAny>>,
        controller: &str,
        controller_params: Option<Bound<'_, PyDict>>,
        limits: Option<Bound<'_, PyDict>>,
        control_period: f64,
        mode: &str,
        feedback: &str,
        odometry: Option<Bound<'_, PyDict>>,
        stall: bool,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let py = poses.py();
        let n = planner.robot_count();
        let (flat, _) = array_vec("robots.pose", &poses, &[Some(n), Some(3)])?;
        let poses = flat.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
        let (obstacles, obstacle_flags): (Vec<_>, Vec<_>) = obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| obstacle(&o, i))
            .collect::<PyResult<Vec<_>>>()?
            .into_iter()
            .unzip();
        let body = self::body(&body, "robot.body".to_string())?;
        let laser = match laser.filter(|l| !l.is_none()) {
            Some(l) => Some(self::laser(Some(&l))?),
            None => None,
        };
        let mode = match (mode, feedback) {
            ("goal_barrier", "planned") => Mode::GoalBarrier { measured: false },
            ("goal_barrier", "measured") => Mode::GoalBarrier { measured: true },
            ("goal_barrier", other) => {
                return Err(CoreError::invalid(
                    "orchestration.feedback",
                    format!("unknown feedback '{other}'; allowed: 'planned', 'measured'"),
                )
                .into())
            }
            ("continuous", _) => Mode::Continuous,
            (other, _) => {
                return Err(CoreError::invalid(
                    "orchestration.mode",
                    format!("unknown mode '{other}'; allowed: 'goal_barrier', 'continuous'"),
                )
                .into())
            }
        };
        let odometry = match odometry {
            None => OdometryNoise::default(),
            Some(d) => {
                let mut f = Fields::new(d, "robot.odometry");
                let o = OdometryNoise {
                    std_v: f.f64("std_v", Some(0.0))?,
                    std_omega: f.f64("std_omega", Some(0.0))?,
                    seed: f.int("seed", 0u64, "a whole number in [0, 2^64)")?,
                };
                f.finish()?;
                o
            }
        };
        let spec = RobotSimSpec {
            planner: planner.spec(py)?,
            poses,
            obstacles,
            obstacle_flags,
            bodies: vec![body],
            laser,
            controller: self::controller(controller, controller_params)?,
            limits: self::limits(limits, Limits::default(), "robot.limits")?,
            control_period,
            mode,
            odometry,
            stall,
            threads,
        };
        Ok(PyRobotSimulation { sim: guarded(|| spec.build())? })
    }

    /// Robots.
    #[getter]
    fn robots(&self) -> usize {
        self.sim.robots()
    }

    /// Beams per scan (0 without a laser).
    #[getter]
    fn samples(&self) -> usize {
        self.sim.samples()
    }

    /// Control periods so far.
    #[getter]
    fn steps_done(&self) -> u64 {
        self.sim.steps_done()
    }

    /// DGVF steps the planner has taken.
    #[getter]
    fn planner_steps(&self) -> u64 {
        self.sim.planner_steps()
    }

    /// The coordination gain C the planner uses.
    #[getter]
    fn coordination_gain(&self) -> f64 {
        self.sim.coordination_gain()
    }

    /// Runs `steps` control periods with the GIL released; returns the recorded rows (and the
    /// scans of every `scan_every`-th recorded row, 0 for none).
    #[pyo3(signature = (steps, record_every = 1, scan_every = 0))]
    fn advance<'py>(
        &mut self,
        py: Python<'py>,
        steps: u64,
        record_every: u64,
        scan_every: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        if record_every == 0 {
            return Err(CoreError::invalid("record_every", "must be >= 1").into());
        }
        let mut f = RobotFrames::default();
        let sim = &mut self.sim;
        py.detach(|| guarded(|| sim.advance(steps, record_every, scan_every, &mut f)))?;
        frames_to_dict(py, f, self.sim.robots(), self.sim.samples())
    }

    /// The current state as one row (with its scan when `scan`).
    #[pyo3(signature = (scan = false))]
    fn snapshot<'py>(&mut self, py: Python<'py>, scan: bool) -> PyResult<Bound<'py, PyDict>> {
        let mut f = RobotFrames::default();
        let sim = &mut self.sim;
        guarded(|| sim.snapshot(&mut f, scan))?;
        frames_to_dict(py, f, self.sim.robots(), self.sim.samples())
    }

    /// Every event so far: times (E,), robots (E,), kinds (E,) as codes
    /// 0 goal, 1 arrived, 2 obstacle, 3 resumed, 4 stall, 5 collision.
    #[allow(clippy::type_complexity)]
    fn events<'py>(&self, py: Python<'py>) -> (Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>) {
        let e = &self.sim.events;
        (
            e.iter().map(|e| e.0).collect::<Vec<_>>().into_pyarray(py).into_any(),
            e.iter().map(|e| e.1 as u32).collect::<Vec<_>>().into_pyarray(py).into_any(),
            e.iter().map(|e| e.2 as u8).collect::<Vec<_>>().into_pyarray(py).into_any(),
        )
    }
}
