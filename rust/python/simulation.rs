//! `platoon._core.Simulation`: a point-robot DGVF run, advanced in chunks with the GIL released.

use super::convert::{array_vec, shaped};
use super::guarded;
use super::path::PyPath;
use crate::design::Coordination;
use crate::integrate::{Integrator, Tolerances};
use crate::math::Real;
use crate::repulsion::RepulsionKind;
use crate::sim::record::Slots;
use crate::sim::{AnyPointSim, Frames, PointSimSpec, Recorder, Row};
use crate::CoreError;
use numpy::{
    IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyReadwriteArrayDyn, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A running simulation of point robots under the DGVF law.
#[pyclass(name = "Simulation", module = "platoon._core")]
pub struct PySimulation {
    sim: AnyPointSim,
    /// The spec, without its `x0` and `w0` where `initial` holds them.
    spec: PointSimSpec,
    /// The initial x and w when they came as arrays nobody can write (a scenario's): kept
    /// by reference, not copied (a copy is 24 bytes a robot in 2-D, for the life of the run).
    initial: Option<Initial>,
    /// Robots in the platoon (the core simulation holds none once spent).
    n: usize,
    /// Whether the last snapshot took the state ([`PySimulation::snapshot_into`] with `last`).
    spent: bool,
}

/// A simulation's initial x and w, by reference.
type Initial = (Py<PyArrayDyn<f64>>, Py<PyArrayDyn<f64>>);

/// Whether `a` is a C-ordered array that owns its values and is not writeable: one that
/// nothing changes (short of setting its flag back).
fn frozen(a: &Bound<'_, PyArrayDyn<f64>>) -> PyResult<bool> {
    Ok(a.is_c_contiguous()
        && a.getattr("base")?.is_none()
        && !a.getattr("flags")?.getattr("writeable")?.extract::<bool>()?)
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

/// The six arrays of a recording, in order.
const ARRAYS: [&str; 6] = ["t", "x", "w", "w_star", "repulsion", "path_error"];

/// Rows recorded straight into caller-owned arrays (numpy's, of [`ARRAYS`]' shapes), from
/// row `row` on: no buffer of the core's, nothing to copy into numpy afterwards.
struct RowsInto<'a> {
    robots: usize,
    dim: usize,
    row: usize,
    /// `t`, `x`, `w`, `w_star`, `repulsion`, `path_error`, flat, row-major.
    out: [&'a mut [Real]; 6],
}

impl RowsInto<'_> {
    fn set<const D: usize>(&mut self, row: &Row<'_, D>) {
        let (n, r) = (self.robots, self.row);
        let [t, x, w, w_star, repulsion, phi] = &mut self.out;
        t[r] = row.t;
        w_star[r] = row.w_star;
        w[r * n..(r + 1) * n].copy_from_slice(row.w);
        repulsion[r * n..(r + 1) * n].copy_from_slice(row.repulsion);
        for (to, from) in x[r * n * D..(r + 1) * n * D].chunks_exact_mut(D).zip(row.x) {
            to.copy_from_slice(from.as_slice());
        }
        for (to, from) in phi[r * n * D..(r + 1) * n * D].chunks_exact_mut(D).zip(row.phi) {
            to.copy_from_slice(from.as_slice());
        }
        self.row += 1;
    }
}

impl Recorder for RowsInto<'_> {
    fn record<const D: usize>(&mut self, row: &Row<'_, D>) {
        self.set(row);
    }

    fn slots(&mut self, n: usize, dim: usize) -> Option<Slots> {
        assert!(n == self.robots && dim == self.dim);
        let r = self.row;
        // Index the row's first value (checked: the arrays hold it), then point past it.
        let [_, x, w, _, repulsion, phi] = &mut self.out;
        let _ = (
            &x[(r + 1) * n * dim - 1],
            &w[(r + 1) * n - 1],
            &repulsion[(r + 1) * n - 1],
            &phi[(r + 1) * n * dim - 1],
        );
        Some(Slots {
            x: x[r * n * dim..].as_mut_ptr(),
            w: w[r * n..].as_mut_ptr(),
            repulsion: repulsion[r * n..].as_mut_ptr(),
            phi: phi[r * n * dim..].as_mut_ptr(),
        })
    }

    unsafe fn commit(&mut self, t: Real, w_star: Real) {
        let r = self.row;
        self.out[0][r] = t;
        self.out[3][r] = w_star;
        self.row += 1;
    }
}

/// Write guards on the six arrays of `out` (a dict of [`ARRAYS`]), each float64, C-ordered and
/// shaped (rows, N, dim), (rows, N) or (rows,) for `n` robots in `d` dimensions, with room for
/// `rows` rows from row `row`.
fn out_arrays<'py>(
    out: &Bound<'py, PyDict>,
    n: usize,
    d: usize,
    row: usize,
    rows: usize,
) -> PyResult<Vec<PyReadwriteArrayDyn<'py, f64>>> {
    let mut guards = Vec::with_capacity(ARRAYS.len());
    for key in ARRAYS {
        let field = format!("out.{key}");
        let value = out.get_item(key)?.ok_or_else(|| CoreError::invalid(&field, "is required"))?;
        let arr = value
            .cast::<PyArrayDyn<f64>>()
            .map_err(|_| CoreError::invalid(&field, "must be a float64 numpy array"))?;
        let tail: &[usize] = match key {
            "x" | "path_error" => &[n, d],
            "w" | "repulsion" => &[n],
            _ => &[],
        };
        let shape = arr.shape().to_vec();
        if shape.len() != 1 + tail.len() || shape[1..] != *tail || row + rows > shape[0] {
            let want = format!("needs shape (>= {}, {tail:?}), got {shape:?}", row + rows);
            return Err(CoreError::invalid(&field, want).into());
        }
        guards.push(arr.try_readwrite()?);
    }
    if out.len() != ARRAYS.len() {
        return Err(CoreError::invalid("out", format!("needs exactly {}", ARRAYS.join(", "))).into());
    }
    Ok(guards)
}

/// The slices of `guards` (from [`out_arrays`]) as a recorder from row `row`.
fn into<'a>(
    guards: &'a mut [PyReadwriteArrayDyn<'_, f64>],
    n: usize,
    d: usize,
    row: usize,
) -> PyResult<RowsInto<'a>> {
    let not_contiguous = || PyErr::from(CoreError::invalid("out", "arrays must be C-contiguous"));
    let mut slices = guards.iter_mut().map(|g| g.as_slice_mut().map_err(|_| not_contiguous()));
    let mut next = || slices.next().expect("six arrays");
    let out = [next()?, next()?, next()?, next()?, next()?, next()?];
    Ok(RowsInto { robots: n, dim: d, row, out })
}

impl PySimulation {
    /// A copy of the core simulation with its state taken back from the sorted storage
    /// (this one's `advance` calls leave it there: `AnyPointSim::advance_held`).
    pub(crate) fn settled(&self) -> PyResult<AnyPointSim> {
        self.live()?;
        let mut sim = self.sim.clone();
        sim.settle();
        Ok(sim)
    }

    /// The validated spec it was built from.
    pub(crate) fn spec(&self, py: Python<'_>) -> PyResult<PointSimSpec> {
        let mut spec = self.spec.clone();
        if let Some((x0, w0)) = &self.initial {
            spec.x0 = x0.bind(py).readonly().as_slice()?.to_vec();
            spec.w0 = w0.bind(py).readonly().as_slice()?.to_vec();
        }
        Ok(spec)
    }

    /// Robots in the platoon.
    pub(crate) fn robot_count(&self) -> usize {
        self.n
    }

    /// An error once the last snapshot has taken the state.
    fn live(&self) -> PyResult<()> {
        if self.spent {
            return Err(CoreError::invalid(
                "simulation",
                "its last snapshot (snapshot_into with last=True) took its state: build a new one",
            )
            .into());
        }
        Ok(())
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
        alpha_max = 10.0, threads = None, rtol = 1e-6, atol = 1e-9, dt_min = None, dt_max = None,
        design = None, C_anchor = None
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
        rtol: f64,
        atol: f64,
        dt_min: Option<f64>,
        dt_max: Option<f64>,
        design: Option<&str>,
        C_anchor: Option<f64>,
    ) -> PyResult<Self> {
        let initial = if frozen(&x0)? && frozen(&w0)? {
            Some(((*x0).clone().unbind(), (*w0).clone().unbind()))
        } else {
            None
        };
        let (w0, _) = array_vec("robots.w", &w0, &[None])?;
        let (x0, _) = array_vec("robots.x", &x0, &[Some(w0.len()), Some(path.path.dim())])?;
        let (k, _) = array_vec("control.k", &k, &[None])?;
        let spec = PointSimSpec {
            path: path.path.clone(),
            x0,
            w0,
            w_star0,
            dt,
            integrator: match Integrator::parse(integrator)? {
                Integrator::Dp54(_) => Integrator::Dp54(Tolerances::new(rtol, atol, dt_min, dt_max)?),
                fixed => fixed,
            },
            k,
            speed,
            kw,
            d: D,
            c: C,
            coordination: Coordination::parse(design, C_anchor)?,
            d_opt,
            repulsion: RepulsionKind::parse(repulsion)?,
            r,
            r_top,
            big_r: R,
            alpha_max,
            threads,
        };
        let sim = guarded(|| spec.build())?;
        let mut spec = spec;
        if initial.is_some() {
            (spec.x0, spec.w0) = (Vec::new(), Vec::new());
        }
        let n = sim.robots();
        Ok(PySimulation { sim, spec, initial, n, spent: false })
    }

    /// Robots in the platoon.
    #[getter]
    fn robots(&self) -> usize {
        self.n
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

    /// The adaptive integrator's figures so far (`None` for the fixed steps): steps accepted
    /// and rejected (of those, for the barrier or a state not finite), the smallest gap in w
    /// over the start and every accepted state, and the shortest and longest step.
    #[getter]
    fn stepping<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(s) = self.sim.stepping() else { return Ok(None) };
        let out = PyDict::new(py);
        out.set_item("accepted", s.accepted)?;
        out.set_item("rejected", s.rejected)?;
        out.set_item("rejected_events", s.rejected_events)?;
        out.set_item("min_gap", s.min_gap)?;
        out.set_item("h_min", s.h_min)?;
        out.set_item("h_max", s.h_max)?;
        Ok(Some(out))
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
        self.live()?;
        if record_every == 0 {
            return Err(CoreError::invalid("record_every", "must be >= 1").into());
        }
        let start = self.sim.steps_done();
        let rows = (start + steps).div_ceil(record_every) - start.div_ceil(record_every);
        let mut frames = self.sim.try_frames(rows as u128 + snapshot as u128)?;
        let sim = &mut self.sim;
        py.detach(|| {
            guarded(|| {
                sim.advance_held(steps, record_every, &mut frames)?;
                if snapshot {
                    sim.snapshot(&mut frames);
                }
                Ok::<_, CoreError>(())
            })
        })?;
        frames_to_dict(py, frames)
    }

    /// [`PySimulation::advance`] recording into `out` (a dict of float64 arrays `t`, `x`, `w`,
    /// `w_star`, `repulsion`, `path_error`, with room for the rows) from row `row` on: no copy
    /// of the rows. Returns the number of rows written. With `defer_start`, a large
    /// platoon's row at step 0 may be left without its x and w (`start_deferred` says whether
    /// it was), for `write_start_into` to write once the run is over: a long run then does
    /// not hold the start's state twice (the caller's and the first row's).
    #[pyo3(signature = (steps, record_every, out, row, snapshot = false, defer_start = false))]
    #[allow(clippy::too_many_arguments)]
    fn advance_into(
        &mut self,
        py: Python<'_>,
        steps: u64,
        record_every: u64,
        out: Bound<'_, PyDict>,
        row: usize,
        snapshot: bool,
        defer_start: bool,
    ) -> PyResult<usize> {
        self.live()?;
        if record_every == 0 {
            return Err(CoreError::invalid("record_every", "must be >= 1").into());
        }
        let start = self.sim.steps_done();
        let rows = ((start + steps).div_ceil(record_every) - start.div_ceil(record_every)) as usize
            + snapshot as usize;
        let (n, d) = (self.n, self.sim.dim());
        let mut guards = out_arrays(&out, n, d, row, rows)?;
        let mut rec = into(&mut guards, n, d, row)?;
        let sim = &mut self.sim;
        sim.defer_start(defer_start);
        let result = py.detach(|| {
            guarded(|| {
                sim.advance_held(steps, record_every, &mut rec)?;
                if snapshot {
                    sim.snapshot(&mut rec);
                }
                Ok::<_, CoreError>(())
            })
        });
        sim.defer_start(false);
        result?;
        Ok(rec.row - row)
    }

    /// [`PySimulation::snapshot`] into row `row` of `out` (as for `advance_into`); returns 1.
    /// With `last`, the simulation's state goes into the row (a large platoon's row is then
    /// never beside a copy of its state) and the simulation cannot be used after.
    #[pyo3(signature = (out, row, last = false))]
    fn snapshot_into(
        &mut self,
        py: Python<'_>,
        out: Bound<'_, PyDict>,
        row: usize,
        last: bool,
    ) -> PyResult<usize> {
        self.live()?;
        let (n, d) = (self.n, self.sim.dim());
        let mut guards = out_arrays(&out, n, d, row, 1)?;
        let mut rec = into(&mut guards, n, d, row)?;
        let sim = &mut self.sim;
        py.detach(|| {
            guarded(|| {
                if last {
                    sim.snapshot_last(&mut rec);
                } else {
                    sim.snapshot(&mut rec);
                }
                Ok::<_, CoreError>(())
            })
        })?;
        self.spent = last;
        Ok(1)
    }

    /// Whether a row at step 0 was recorded without its x and w (`advance_into`'s
    /// `defer_start`): `write_start_into` writes them.
    #[getter]
    fn start_deferred(&self) -> bool {
        self.sim.start_deferred()
    }

    /// Writes the start's x and w (as the simulation started from them: w wrapped into the
    /// period) into row `row` of `out` (as for `advance_into`): the row a deferred start
    /// left without them.
    fn write_start_into(&self, py: Python<'_>, out: Bound<'_, PyDict>, row: usize) -> PyResult<()> {
        let (n, d) = (self.n, self.sim.dim());
        let mut guards = out_arrays(&out, n, d, row, 1)?;
        let rec = into(&mut guards, n, d, row)?;
        let [_, x, w, _, _, _] = rec.out;
        let (x, w) = (&mut x[row * n * d..(row + 1) * n * d], &mut w[row * n..(row + 1) * n]);
        match &self.initial {
            Some((x0, w0)) => {
                let (x0, w0) = (x0.bind(py).readonly(), w0.bind(py).readonly());
                self.sim.start_row(x0.as_slice()?, w0.as_slice()?, x, w);
            }
            None => self.sim.start_row(&self.spec.x0, &self.spec.w0, x, w),
        }
        Ok(())
    }

    /// The current state as one recorded row.
    fn snapshot<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.live()?;
        let mut frames = self.sim.frames(1);
        let sim = &mut self.sim;
        guarded(|| {
            sim.snapshot(&mut frames);
            Ok::<_, CoreError>(())
        })?;
        frames_to_dict(py, frames)
    }
}
