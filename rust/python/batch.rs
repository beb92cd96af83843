//! `platoon._core.Batch`: rollouts advanced together, writing into numpy arrays in place.

use super::convert::shaped;
use super::guarded;
use super::simulation::PySimulation;
use crate::sim::{AnyPointSim, Batch, Out, SummarySpec};
use crate::CoreError;
use numpy::{
    IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyReadwriteArrayDyn, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Rollouts of equal shape advanced together, in parallel across rollouts, GIL released.
#[pyclass(name = "Batch", module = "platoon._core")]
pub struct PyBatch {
    batch: Batch,
}

/// The arrays a batch can record, in the order `Batch::advance` takes them.
const ARRAYS: [&str; 5] = ["x", "w", "w_star", "repulsion", "path_error"];

enum Guard<'py> {
    F64(PyReadwriteArrayDyn<'py, f64>),
    F32(PyReadwriteArrayDyn<'py, f32>),
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (sims, *, summary = None, threads = None))]
    fn new(
        sims: Vec<PyRef<'_, PySimulation>>,
        summary: Option<Bound<'_, PyDict>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let periods: Vec<Option<f64>> = sims.iter().map(|s| s.period()).collect();
        let specs = summary_specs(summary, &periods)?;
        let sims = sims.iter().map(|s| s.settled()).collect::<PyResult<_>>()?;
        Ok(PyBatch { batch: Batch::new(sims, specs, threads)? })
    }

    /// Rollouts of `sim`'s spec with some numbers varied: `columns` maps spec fields (k,
    /// speed, kw, D, C, d_opt, r, r_top, R, w_star0: shape (B,), k also (B, dim); x0 (B, N,
    /// dim); w0 (B, N)) to one value per rollout, float64. Each rollout's spec is validated as
    /// `Simulation` does; an error names the rollout (`vary[b].field`).
    #[staticmethod]
    #[pyo3(signature = (sim, columns, *, summary = None, threads = None))]
    fn varied(
        sim: PyRef<'_, PySimulation>,
        columns: Bound<'_, PyDict>,
        summary: Option<Bound<'_, PyDict>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let base = sim.spec(columns.py())?;
        let (n, dim) = (base.w0.len(), base.path.dim());
        let mut cols: Vec<(String, Vec<f64>, usize)> = Vec::new();
        let mut b: Option<usize> = None;
        for (key, value) in columns.iter() {
            let key: String = key.extract()?;
            let a: PyReadonlyArrayDyn<'_, f64> = value.extract()?;
            let shape = a.shape().to_vec();
            let tail: Vec<usize> = match key.as_str() {
                "k" if shape.len() == 2 => vec![shape[1]],
                "k" | "speed" | "kw" | "D" | "C" | "d_opt" | "r" | "r_top" | "R" | "w_star0" => vec![],
                "x0" => vec![n, dim],
                "w0" => vec![n],
                _ => return Err(CoreError::invalid("vary", format!("cannot vary '{key}' by arrays")).into()),
            };
            if shape.is_empty() || shape[1..] != tail[..] || b.is_some_and(|b| b != shape[0]) {
                return Err(CoreError::invalid(
                    format!("vary.{key}"),
                    format!(
                        "needs shape ({}, {tail:?}), got {shape:?}",
                        b.map_or("B".into(), |b| b.to_string())
                    ),
                )
                .into());
            }
            b = Some(shape[0]);
            let per = tail.iter().product::<usize>();
            let values =
                a.as_slice().map(<[f64]>::to_vec).unwrap_or_else(|_| a.as_array().iter().copied().collect());
            cols.push((key, values, per));
        }
        let b = b.ok_or_else(|| PyErr::from(CoreError::invalid("vary", "needs at least one column")))?;
        let build = |i: usize| -> Result<AnyPointSim, CoreError> {
            let mut spec = base.clone();
            for (key, values, per) in &cols {
                let v = &values[i * per..(i + 1) * per];
                match key.as_str() {
                    "k" => spec.k = v.to_vec(),
                    "speed" => spec.speed = v[0],
                    "kw" => spec.kw = v[0],
                    "D" => spec.d = v[0],
                    "C" => spec.c = Some(v[0]),
                    "d_opt" => spec.d_opt = v[0],
                    "r" => spec.r = v[0],
                    "r_top" => spec.r_top = v[0],
                    "R" => spec.big_r = v[0],
                    "w_star0" => spec.w_star0 = v[0],
                    "x0" => spec.x0 = v.to_vec(),
                    _ => spec.w0 = v.to_vec(),
                }
            }
            spec.build().map_err(|e| match e {
                CoreError::Invalid { field, message } => {
                    CoreError::Invalid { field: format!("vary[{i}].{field}"), message }
                }
                other => other,
            })
        };
        let sims = py_build(sim.py(), b, build)?;
        let periods = vec![base.path.period(); b];
        let specs = summary_specs(summary, &periods)?;
        Ok(PyBatch { batch: Batch::new(sims, specs, threads)? })
    }

    /// Whether small platoons step four rollouts at a time in vector lanes when no arrays are
    /// recorded (the default; the same numbers either way).
    #[getter]
    fn lanes(&self) -> bool {
        self.batch.lanes
    }

    #[setter]
    fn set_lanes(&mut self, on: bool) {
        self.batch.lanes = on;
    }

    /// Has each rollout's running summary judge convergence against its equilibrium's gaps
    /// (one list of N - 1 gaps, or None for d_opt, per rollout); before the first advance.
    fn set_gap_targets(&mut self, targets: Vec<Option<Vec<f64>>>) -> PyResult<()> {
        Ok(self.batch.set_gap_targets(targets)?)
    }

    /// Rollouts in the batch.
    fn __len__(&self) -> usize {
        self.batch.len()
    }

    /// Advances every rollout `steps` steps (and records the final state when `finish`),
    /// writing the recorded rows from row `row` on into the C-contiguous float64 or float32
    /// arrays of `out` (keys among x, w, w_star, repulsion, path_error; shapes
    /// (B, rows, N[, dim]), (B, rows) for w_star). Returns the number of rows written.
    #[pyo3(signature = (steps, record_every, row, finish, out))]
    fn advance(
        &mut self,
        py: Python<'_>,
        steps: u64,
        record_every: u64,
        row: usize,
        finish: bool,
        out: Bound<'_, PyDict>,
    ) -> PyResult<usize> {
        if record_every == 0 {
            return Err(CoreError::invalid("record_every", "must be >= 1").into());
        }
        let (b, n, d) = (self.batch.len(), self.batch.robots(), self.batch.dim());
        let start = self.batch.sims()[0].steps_done();
        let rows = ((start + steps).div_ceil(record_every) - start.div_ceil(record_every)) as usize
            + finish as usize;
        let mut guards: Vec<Option<Guard<'_>>> = (0..5).map(|_| None).collect();
        for (key, value) in out.iter() {
            let key: String = key.extract()?;
            let a = ARRAYS.iter().position(|k| *k == key).ok_or_else(|| {
                PyErr::from(CoreError::invalid(
                    "record",
                    format!("unknown array '{key}'; allowed: {}", ARRAYS.join(", ")),
                ))
            })?;
            let tail: &[usize] = match key.as_str() {
                "x" | "path_error" => &[n, d],
                "w" | "repulsion" => &[n],
                _ => &[],
            };
            let guard = if let Ok(arr) = value.cast::<PyArrayDyn<f64>>() {
                Guard::F64(arr.try_readwrite()?)
            } else if let Ok(arr) = value.cast::<PyArrayDyn<f32>>() {
                Guard::F32(arr.try_readwrite()?)
            } else {
                return Err(CoreError::invalid(
                    format!("record.{key}"),
                    "must be a float64 or float32 numpy array",
                )
                .into());
            };
            let shape = match &guard {
                Guard::F64(g) => g.shape().to_vec(),
                Guard::F32(g) => g.shape().to_vec(),
            };
            let ok = shape.len() == 2 + tail.len()
                && shape[0] == b
                && shape[2..] == *tail
                && row + rows <= shape[1];
            if !ok {
                return Err(CoreError::invalid(
                    format!("record.{key}"),
                    format!("needs shape ({b}, >= {}, {tail:?}), got {shape:?}", row + rows),
                )
                .into());
            }
            guards[a] = Some(guard);
        }
        let mut outs: [Option<Out<'_>>; 5] = Default::default();
        for (slot, guard) in outs.iter_mut().zip(guards.iter_mut()) {
            *slot = match guard {
                Some(Guard::F64(g)) => Some(Out::F64(g.as_slice_mut().map_err(|_| not_contiguous())?)),
                Some(Guard::F32(g)) => Some(Out::F32(g.as_slice_mut().map_err(|_| not_contiguous())?)),
                None => None,
            };
        }
        let batch = &mut self.batch;
        py.detach(|| guarded(|| batch.advance(steps, record_every, row, finish, outs)))?;
        Ok(rows)
    }

    /// Running summaries, one value per rollout in each array (empty dict without them).
    fn summaries<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        if let Some(s) = self.batch.summaries() {
            let col = |f: fn(&crate::sim::RunSummary) -> f64| s.iter().map(f).collect::<Vec<_>>();
            out.set_item("final_path_error", col(|r| r.final_path_error).into_pyarray(py))?;
            out.set_item("tail_path_error", col(|r| r.tail_path_error).into_pyarray(py))?;
            out.set_item("final_gap_min", col(|r| r.final_gap_min).into_pyarray(py))?;
            out.set_item("final_gap_max", col(|r| r.final_gap_max).into_pyarray(py))?;
            out.set_item("max_gap_error", col(|r| r.max_gap_error).into_pyarray(py))?;
            out.set_item("converged_at", col(|r| r.converged_at).into_pyarray(py))?;
            out.set_item("w_rate", col(|r| r.w_rate).into_pyarray(py))?;
            out.set_item("duration", col(|r| r.duration).into_pyarray(py))?;
            out.set_item(
                "order_settled",
                s.iter().map(|r| r.order_settled).collect::<Vec<_>>().into_pyarray(py),
            )?;
            // The paper's claims, as `platoon.metrics.properties` measures them.
            out.set_item("min_w_gap", col(|r| r.min_w_gap).into_pyarray(py))?;
            out.set_item("separation_since", col(|r| r.separation_since).into_pyarray(py))?;
            out.set_item("path_since", col(|r| r.path_since).into_pyarray(py))?;
            out.set_item("spacing_since", col(|r| r.spacing_since).into_pyarray(py))?;
            out.set_item("order_since", col(|r| r.order_since).into_pyarray(py))?;
            out.set_item("rate_error", col(|r| r.rate_error).into_pyarray(py))?;
            out.set_item("rate_since", col(|r| r.rate_since).into_pyarray(py))?;
            let flag = |f: fn(&crate::sim::RunSummary) -> bool| s.iter().map(f).collect::<Vec<_>>();
            out.set_item("path_pass", flag(|r| r.path_pass).into_pyarray(py))?;
            out.set_item("rate_pass", flag(|r| r.rate_pass).into_pyarray(py))?;
            out.set_item("spacing_pass", flag(|r| r.spacing_pass).into_pyarray(py))?;
            out.set_item("separation_pass", flag(|r| r.separation_pass).into_pyarray(py))?;
            out.set_item("separation_top_pass", flag(|r| r.separation_top_pass).into_pyarray(py))?;
            out.set_item("order_pass", flag(|r| r.order_pass).into_pyarray(py))?;
        }
        Ok(out)
    }

    /// Current states: positions (B, N, dim), virtual coordinates (B, N) and targets (B,).
    #[allow(clippy::type_complexity)]
    fn state<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (b, n, d) = (self.batch.len(), self.batch.robots(), self.batch.dim());
        let (mut x, mut w, mut ws) =
            (Vec::with_capacity(b * n * d), Vec::with_capacity(b * n), Vec::with_capacity(b));
        for sim in self.batch.sims() {
            let (sx, sw, sws) = sim.state_flat();
            x.extend(sx);
            w.extend(sw);
            ws.push(sws);
        }
        Ok((
            shaped(py, x, &[b, n, d])?.into_any(),
            shaped(py, w, &[b, n])?.into_any(),
            ws.into_pyarray(py).into_any(),
        ))
    }

    /// Steps taken so far (the same for every rollout).
    #[getter]
    fn steps_done(&self) -> u64 {
        self.batch.sims()[0].steps_done()
    }
}

/// `b` simulations from `build`, built with the GIL released.
fn py_build(
    py: Python<'_>,
    b: usize,
    build: impl Fn(usize) -> Result<AnyPointSim, CoreError> + Sync,
) -> PyResult<Vec<AnyPointSim>> {
    py.detach(|| guarded(|| (0..b).map(&build).collect::<Result<Vec<_>, _>>()))
}

/// The running summaries' specs from Python's dict of per-rollout lists (rows, tail,
/// tol_path, tol_gap, d_opt, speed, r, r_top, R, tol_rate), with each rollout's path period.
fn summary_specs(
    summary: Option<Bound<'_, PyDict>>,
    periods: &[Option<f64>],
) -> PyResult<Option<Vec<SummarySpec>>> {
    let Some(d) = summary else { return Ok(None) };
    let get = |k: &str| -> PyResult<Vec<f64>> {
        d.get_item(k)?
            .ok_or_else(|| PyErr::from(CoreError::invalid("summary", format!("needs '{k}'"))))?
            .extract()
    };
    let (rows, tail, tol_path, tol_gap, d_opt, speed) =
        (get("rows")?, get("tail")?, get("tol_path")?, get("tol_gap")?, get("d_opt")?, get("speed")?);
    let (r, r_top, big_r, tol_rate) = (get("r")?, get("r_top")?, get("R")?, get("tol_rate")?);
    let b = periods.len();
    let all = [&rows, &tail, &tol_path, &tol_gap, &d_opt, &speed, &r, &r_top, &big_r, &tol_rate];
    if all.iter().any(|v| v.len() != b) {
        return Err(CoreError::invalid("summary", format!("every entry needs {b} values")).into());
    }
    Ok(Some(
        (0..b)
            .map(|i| SummarySpec {
                rows: rows[i] as usize,
                tail: tail[i],
                tol_path: tol_path[i],
                tol_gap: tol_gap[i],
                d_opt: d_opt[i],
                period: periods[i],
                speed: speed[i],
                r: r[i],
                r_top: r_top[i],
                big_r: big_r[i],
                tol_rate: tol_rate[i],
            })
            .collect(),
    ))
}

fn not_contiguous() -> PyErr {
    CoreError::invalid("record", "output arrays must be C-contiguous").into()
}
