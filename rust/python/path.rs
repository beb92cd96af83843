//! `platoon._core.Path`: a built path, evaluated on arrays of w.

use super::convert::{array_vec, Fields};
use super::guarded;
use crate::error::try_filled;
use crate::path::{AnyPath, PathSpec};
use crate::CoreError;
use numpy::{IntoPyArray, PyArray2, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A desired path built from a spec dict (`{"type": "circle", "radius": 1.6, ...}`).
#[pyclass(name = "Path", module = "platoon._core", frozen)]
pub struct PyPath {
    pub(crate) path: AnyPath,
    pub(crate) spec: PathSpec,
}

fn spec_from_dict(d: Bound<'_, PyDict>) -> PyResult<PathSpec> {
    let mut f = Fields::new(d, "path");
    let kind = f.string("type")?;
    let spec = match kind.as_str() {
        "circle" => PathSpec::Circle { center: f.point("center", Some([0.0; 2]))?, radius: f.f64("radius", None)? },
        "ellipse" => PathSpec::Ellipse {
            center: f.point("center", Some([0.0; 2]))?,
            a: f.f64("a", None)?,
            b: f.f64("b", None)?,
            rotation: f.f64("rotation", Some(0.0))?,
        },
        "lissajous" => PathSpec::Lissajous {
            center: f.point("center", Some([0.0; 2]))?,
            a: f.f64("a", None)?,
            b: f.f64("b", None)?,
        },
        "lissajous_curve" => PathSpec::LissajousCurve {
            center: f.point("center", Some([0.0; 2]))?,
            ax: f.f64("A", None)?,
            ay: f.f64("B", None)?,
            p: f.f64("p", None)?,
            q: f.f64("q", None)?,
            delta: f.f64("delta", Some(0.0))?,
        },
        "line" => PathSpec::Line { point: f.vec("point", None)?, direction: f.vec("direction", None)? },
        "helix" => PathSpec::Helix {
            center: f.point("center", Some([0.0; 3]))?,
            radius: f.f64("radius", None)?,
            pitch: f.f64("pitch", None)?,
        },
        "lissajous3d" => PathSpec::Lissajous3d {
            center: f.point("center", Some([0.0; 3]))?,
            amplitude: f.point("amplitude", None)?,
            frequency: f.point("frequency", None)?,
            phase: f.point("phase", Some([0.0; 3]))?,
        },
        "expression" => {
            let mut coords = vec![f.string("x")?, f.string("y")?];
            if let Some(z) = f.opt_str("z")? {
                coords.push(z);
            }
            let derivatives = ["dx", "dy", "dz"]
                .iter()
                .take(coords.len())
                .map(|k| f.opt_str(k))
                .collect::<PyResult<Vec<_>>>()?;
            for extra in ["dz"].iter().skip(coords.len() - 2) {
                if f.opt_str(extra)?.is_some() {
                    return Err(CoreError::invalid("path.dz", "given without path.z").into());
                }
            }
            PathSpec::Expression { coords, derivatives, period: f.opt_f64("period")?, constants: f.constants("constants")? }
        }
        other => {
            return Err(CoreError::invalid(
                "path.type",
                format!(
                    "unknown path type '{other}'; allowed: circle, ellipse, lissajous, lissajous_curve, line, helix, lissajous3d, expression"
                ),
            )
            .into())
        }
    };
    f.finish()?;
    Ok(spec)
}

#[pymethods]
impl PyPath {
    #[new]
    fn new(spec: Bound<'_, PyDict>) -> PyResult<Self> {
        let spec = spec_from_dict(spec)?;
        Ok(PyPath { path: spec.build()?, spec })
    }

    /// Dimension of the path's space (2 or 3).
    #[getter]
    fn dim(&self) -> usize {
        self.path.dim()
    }

    /// Period in w of a closed path, None for an open one.
    #[getter]
    fn period(&self) -> Option<f64> {
        self.path.period()
    }

    /// The path type name.
    #[getter]
    fn kind(&self) -> &'static str {
        self.spec.type_name()
    }

    /// Positions f(w) and tangents f'(w) at every w: two arrays of shape (len(w), dim).
    #[allow(clippy::type_complexity)]
    fn eval<'py>(
        &self,
        py: Python<'py>,
        w: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let (w, _) = array_vec("w", &w, &[None])?;
        let (n, d) = (w.len(), self.path.dim());
        let what = format!("f(w) and f'(w) at {n} values of w");
        let size = n as u128 * d as u128;
        let (mut pos, mut tan) = (try_filled(size, 0.0, "w", &what)?, try_filled(size, 0.0, "w", &what)?);
        py.detach(|| {
            guarded(|| {
                self.path.eval_many(&w, &mut pos, &mut tan);
                Ok::<_, PyErr>(())
            })
        })?;
        Ok((pos.into_pyarray(py).reshape([n, d])?, tan.into_pyarray(py).reshape([n, d])?))
    }

    fn __repr__(&self) -> String {
        format!("Path({:?})", self.spec)
    }
}
