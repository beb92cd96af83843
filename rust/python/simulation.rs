//! `platoon._core.Simulation`: a point-robot DGVF run, advanced in chunks with the GIL released.

use super::convert::{array_vec, shaped};
use super::guarded;
use super::path::PyPath;
use crate::integrate::Integrator;
use crate::repulsion::RepulsionKind;
use crate::sim::{AnyPointSim, Frames, PointSimSpec};
use crate::CoreError;
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A running simulation of point robots under the DGVF law.
#[pyclass(name = "Simulation", module = "platoon._core")]
pub struct PySimulation {
    sim: AnyPointSim,
    spec: PointSimSpec,
}

fn frames_to_dict<'py>(py: Python<'py>, f: Frames) -> PyResult<Bound<'py, PyDict>> {
    let (rows, n, d) = (f.rows(), f.robots, f.dim);
    let out = PyDict::new(py);
    out.set_item("t", f.t.into_pyarray(py))?;
    out.set_item("x", shaped(py, f.x, &[rows, n, d])?)?;
    out.set_item("w", shaped(py, f.w, &[rows, n])?)?;
    out.set_item("w_star", f.w_star.into_pyarray(py))?;
    out.set_item("repulsion", shaped(py, f.repulsion, &[rows, n])?)?;
    out.set_item("path_error", shaped(py, f.path_error, &[rows, n, d])?)?;
    Ok(out)
}

impl PySimulation {
    /// The core simulation.
    pub(crate) fn inner(&self) -> &AnyPointSim {
        &self.sim
    }

    /// The validated spec it was built from.
    pub(crate) fn spec(&self) -> &PointSimSpec {
        &self.spec
    }

    /// The path's period (closed paths).
    pub(crate) fn period(&self) -> Option<f64> {
        self.spec.path.period()
    }
}

#[pymethods]
impl PySimulation {
    #[new]
    #[pyo3(signature = (
        path, x0, w0, *, w_star0, dt, integrator, k, speed, kw, D, C, d_opt, repulsion, r, r_top, R,
        alpha_max = 10.0, threads = None
    ))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        path: &PyPath,
        x0: PyReadonlyArrayDyn<'_, f64>,
        w0: PyReadonlyArrayDyn<'_, f64>,
        w_star0: f64,
        dt: f64,
        integrator: &str,
        k: PyReadonlyArrayDyn<'_, f64>,
        speed: f64,
        kw: f64,
        D: f64,
        C: Option<f64>,
        d_opt: f64,
        repulsion: &str,
        r: f64,
        r_top: f64,
        R: f64,
        alpha_max: f64,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let (w0, _) = array_vec("robots.w", &w0, &[None])?;
        let (x0, _) = array_vec("robots.x", &x0, &[Some(w0.len()), Some(path.path.dim())])?;
        let (k, _) = array_vec("control.k", &k, &[None])?;
        let spec = PointSimSpec {
            path: path.path.clone(),
            x0,
            w0,
            w_star0,
            dt,
            integrator: Integrator::parse(integrator)?,
            k,
            speed,
            kw,
            d: D,
            c: C,
            d_opt,
            repulsion: RepulsionKind::parse(repulsion)?,
            r,
            r_top,
            big_r: R,
            alpha_max,
            threads,
        };
        Ok(PySimulation { sim: guarded(|| spec.build())?, spec })
    }

    /// Robots in the platoon.
    #[getter]
    fn robots(&self) -> usize {
        self.sim.robots()
    }

    /// Dimension of the path's space.
    #[getter]
    fn dim(&self) -> usize {
        self.sim.dim()
    }

    /// The coordination gain C in use (resolved when automatic).
    #[getter]
    fn coordination_gain(&self) -> f64 {
        self.sim.coordination_gain()
    }

    /// Steps taken so far.
    #[getter]
    fn steps_done(&self) -> u64 {
        self.sim.steps_done()
    }

    /// Advances `steps` steps with the GIL released, returning the recorded rows (states whose
    /// step index is a multiple of `record_every`, taken before stepping from them) as arrays;
    /// with `snapshot`, the state after the last step is appended as one more row.
    #[pyo3(signature = (steps, record_every = 1, snapshot = false))]
    fn advance<'py>(
        &mut self,
        py: Python<'py>,
        steps: u64,
        record_every: u64,
        snapshot: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        if record_every == 0 {
            return Err(CoreError::invalid("record_every", "must be >= 1").into());
        }
        let start = self.sim.steps_done();
        let rows = (start + steps).div_ceil(record_every) - start.div_ceil(record_every);
        let mut frames = self.sim.try_frames(rows as u128 + snapshot as u128)?;
        let sim = &mut self.sim;
        py.detach(|| {
            guarded(|| {
                sim.advance(steps, record_every, &mut frames)?;
                if snapshot {
                    sim.snapshot(&mut frames);
                }
                Ok::<_, CoreError>(())
            })
        })?;
        frames_to_dict(py, frames)
    }

    /// The current state as one recorded row.
    fn snapshot<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let mut frames = self.sim.frames(1);
        let sim = &mut self.sim;
        guarded(|| {
            sim.snapshot(&mut frames);
            Ok::<_, CoreError>(())
        })?;
        frames_to_dict(py, frames)
    }
}
