//! `platoon._core.Batch`: rollouts advanced together, writing into numpy arrays in place.

use super::convert::shaped;
use super::guarded;
use super::simulation::PySimulation;
use crate::sim::{Batch, Out, SummarySpec};
use crate::CoreError;
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadwriteArrayDyn, PyUntypedArrayMethods};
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
        let specs = match summary {
            None => None,
            Some(d) => {
                let get = |k: &str| -> PyResult<Vec<f64>> {
                    d.get_item(k)?
                        .ok_or_else(|| PyErr::from(CoreError::invalid("summary", format!("needs '{k}'"))))?
                        .extract()
                };
                let (rows, tail, tol_path, tol_gap, d_opt, speed) = (
                    get("rows")?,
                    get("tail")?,
                    get("tol_path")?,
                    get("tol_gap")?,
                    get("d_opt")?,
                    get("speed")?,
                );
                let b = sims.len();
                if [&rows, &tail, &tol_path, &tol_gap, &d_opt, &speed].iter().any(|v| v.len() != b) {
                    return Err(CoreError::invalid("summary", format!("every entry needs {b} values")).into());
                }
                Some(
                    (0..b)
                        .map(|i| SummarySpec {
                            rows: rows[i] as usize,
                            tail: tail[i],
                            tol_path: tol_path[i],
                            tol_gap: tol_gap[i],
                            d_opt: d_opt[i],
                            period: sims[i].period(),
                            speed: speed[i],
                        })
                        .collect(),
                )
            }
        };
        let sims = sims.iter().map(|s| s.inner().clone()).collect();
        Ok(PyBatch { batch: Batch::new(sims, specs, threads)? })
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

fn not_contiguous() -> PyErr {
    CoreError::invalid("record", "output arrays must be C-contiguous").into()
}
