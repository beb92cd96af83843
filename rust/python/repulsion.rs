//! Repulsion functions exposed for plots and checks.

use super::convert::array_vec;
use crate::repulsion::{Repulsion, RepulsionKind};
use numpy::{IntoPyArray, PyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;

/// alpha(s) of the named repulsion function at every distance s.
#[pyfunction]
#[pyo3(signature = (kind, s, *, r, r_top, R, alpha_max = 10.0))]
#[allow(non_snake_case)]
pub fn alpha<'py>(
    py: Python<'py>,
    kind: &str,
    s: PyReadonlyArrayDyn<'py, f64>,
    r: f64,
    r_top: f64,
    R: f64,
    alpha_max: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let rep = Repulsion::new(RepulsionKind::parse(kind)?, r, r_top, R, alpha_max)?;
    let (s, _) = array_vec("s", &s, &[None])?;
    Ok(s.iter().map(|&s| rep.alpha(s)).collect::<Vec<_>>().into_pyarray(py))
}

/// The coordination gain C that balances attraction and repulsion at d_opt (C = 1 for N = 1).
#[pyfunction]
#[pyo3(signature = (kind, *, r, r_top, R, d_opt, D, robots, alpha_max = 10.0))]
#[allow(non_snake_case, clippy::too_many_arguments)]
pub fn auto_coordination_gain(
    kind: &str,
    r: f64,
    r_top: f64,
    R: f64,
    d_opt: f64,
    D: f64,
    robots: usize,
    alpha_max: f64,
) -> PyResult<f64> {
    let rep = Repulsion::new(RepulsionKind::parse(kind)?, r, r_top, R, alpha_max)?;
    Ok(rep.auto_coordination_gain(d_opt, D, robots)?)
}
