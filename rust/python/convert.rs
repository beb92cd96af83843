//! Conversions between Python values and the core's types.

use crate::CoreError;
use numpy::{ndarray, Element, IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::conversion::FromPyObjectOwned;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A dict read key by key under a dotted prefix (`path`, `world.obstacles[2]`); a key set to
/// None counts as absent; `finish` rejects keys nobody asked for.
pub struct Fields<'py> {
    dict: Bound<'py, PyDict>,
    prefix: String,
    used: Vec<&'static str>,
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> PyErr {
    CoreError::invalid(field, message).into()
}

/// Exactly `N` numbers (a list, tuple or 1-D array), naming `field` otherwise.
pub fn numbers<const N: usize>(v: &Bound<'_, PyAny>, field: &str) -> PyResult<[f64; N]> {
    let what = || if N == 2 { "[x, y]".to_string() } else { format!("{N} numbers") };
    let xs: Vec<f64> = v.extract().map_err(|_| invalid(field, format!("must be {}", what())))?;
    xs.try_into()
        .map_err(|xs: Vec<f64>| invalid(field, format!("must be {}, got {} numbers", what(), xs.len())))
}

impl<'py> Fields<'py> {
    /// Wraps `dict`, whose keys are reported as `prefix.key`.
    pub fn new(dict: Bound<'py, PyDict>, prefix: impl Into<String>) -> Self {
        Fields { dict, prefix: prefix.into(), used: Vec::new() }
    }

    /// Wraps `value`, which must be a dict (the error names `prefix`).
    pub fn from_any(value: &Bound<'py, PyAny>, prefix: String) -> PyResult<Self> {
        let dict = value.cast::<PyDict>().map_err(|_| invalid(&prefix, "must be a dict"))?.clone();
        Ok(Fields { dict, prefix, used: Vec::new() })
    }

    /// `prefix.key`.
    pub fn name(&self, key: &str) -> String {
        format!("{}.{key}", self.prefix)
    }

    fn get(&mut self, key: &'static str) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.used.push(key);
        Ok(self.dict.get_item(key)?.filter(|v| !v.is_none()))
    }

    /// Whether `key` is given (and not None).
    pub fn has(&self, key: &str) -> PyResult<bool> {
        Ok(self.dict.get_item(key)?.is_some_and(|v| !v.is_none()))
    }

    /// A key that must be there.
    pub fn required(&mut self, key: &'static str) -> PyResult<Bound<'py, PyAny>> {
        self.get(key)?.ok_or_else(|| invalid(self.name(key), "is required"))
    }

    /// A required (`default` None) or defaulted number.
    pub fn f64(&mut self, key: &'static str, default: Option<f64>) -> PyResult<f64> {
        match (self.get(key)?, default) {
            (Some(v), _) => v.extract::<f64>().map_err(|_| invalid(self.name(key), "must be a number")),
            (None, Some(d)) => Ok(d),
            (None, None) => Err(invalid(self.name(key), "is required")),
        }
    }

    /// An optional number.
    pub fn opt_f64(&mut self, key: &'static str) -> PyResult<Option<f64>> {
        match self.get(key)? {
            Some(v) => v.extract::<f64>().map(Some).map_err(|_| invalid(self.name(key), "must be a number")),
            None => Ok(None),
        }
    }

    /// An integer of type `T` (`what` says which, for the error), or `default`.
    pub fn int<T: FromPyObjectOwned<'py>>(
        &mut self,
        key: &'static str,
        default: T,
        what: &str,
    ) -> PyResult<T> {
        match self.get(key)? {
            Some(v) => v.extract::<T>().map_err(|_| invalid(self.name(key), format!("must be {what}"))),
            None => Ok(default),
        }
    }

    /// A boolean, or `default`.
    pub fn bool(&mut self, key: &'static str, default: bool) -> PyResult<bool> {
        match self.get(key)? {
            Some(v) => v.extract::<bool>().map_err(|_| invalid(self.name(key), "must be true or false")),
            None => Ok(default),
        }
    }

    /// A list of numbers of any length, or `default`.
    pub fn vec(&mut self, key: &'static str, default: Option<Vec<f64>>) -> PyResult<Vec<f64>> {
        match (self.get(key)?, default) {
            (Some(v), _) => {
                v.extract::<Vec<f64>>().map_err(|_| invalid(self.name(key), "must be a list of numbers"))
            }
            (None, Some(d)) => Ok(d),
            (None, None) => Err(invalid(self.name(key), "is required")),
        }
    }

    /// Exactly `N` numbers, or `default`.
    pub fn point<const N: usize>(
        &mut self,
        key: &'static str,
        default: Option<[f64; N]>,
    ) -> PyResult<[f64; N]> {
        match (self.get(key)?, default) {
            (Some(v), _) => numbers(&v, &self.name(key)),
            (None, Some(d)) => Ok(d),
            (None, None) => Err(invalid(self.name(key), "is required")),
        }
    }

    /// A list of [x, y] points.
    pub fn points(&mut self, key: &'static str) -> PyResult<Vec<[f64; 2]>> {
        let field = self.name(key);
        let v = self.required(key)?;
        let items: Vec<Bound<'py, PyAny>> =
            v.extract().map_err(|_| invalid(&field, "must be a list of [x, y] points"))?;
        items.iter().enumerate().map(|(i, p)| numbers(p, &format!("{field}[{i}]"))).collect()
    }

    /// An optional string.
    pub fn opt_str(&mut self, key: &'static str) -> PyResult<Option<String>> {
        match self.get(key)? {
            Some(v) => {
                v.extract::<String>().map(Some).map_err(|_| invalid(self.name(key), "must be a string"))
            }
            None => Ok(None),
        }
    }

    /// A required string.
    pub fn string(&mut self, key: &'static str) -> PyResult<String> {
        self.opt_str(key)?.ok_or_else(|| invalid(self.name(key), "is required"))
    }

    /// The required `type` key, one of `allowed`.
    pub fn kind(&mut self, allowed: &[&str]) -> PyResult<String> {
        let field = self.name("type");
        let kind: String =
            self.required("type")?.extract().map_err(|_| invalid(&field, "must be a string"))?;
        if !allowed.contains(&kind.as_str()) {
            return Err(invalid(field, format!("unknown type '{kind}'; allowed: {}", allowed.join(", "))));
        }
        Ok(kind)
    }

    /// A mapping of names to numbers (empty if absent), sorted by name.
    pub fn constants(&mut self, key: &'static str) -> PyResult<Vec<(String, f64)>> {
        let Some(v) = self.get(key)? else { return Ok(vec![]) };
        let bad = || invalid(self.name(key), "must be a table of name = number");
        let d = v.cast_into::<PyDict>().map_err(|_| bad())?;
        let mut out = Vec::with_capacity(d.len());
        for (k, val) in d.iter() {
            out.push((k.extract::<String>().map_err(|_| bad())?, val.extract::<f64>().map_err(|_| bad())?));
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }

    /// Fails on any key that was never read.
    pub fn finish(self) -> PyResult<()> {
        for k in self.dict.keys() {
            let k: String = k.str()?.extract()?;
            if !self.used.contains(&k.as_str()) {
                let mut allowed = self.used.clone();
                allowed.sort_unstable();
                allowed.dedup();
                return Err(invalid(self.name(&k), format!("unknown key; allowed: {}", allowed.join(", "))));
            }
        }
        Ok(())
    }
}

/// Copies a float64 array of any shape into a Vec, checking its shape against `shape`
/// (`None` entries match any length) and naming `field` on mismatch.
pub fn array_vec(
    field: &str,
    a: &PyReadonlyArrayDyn<'_, f64>,
    shape: &[Option<usize>],
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let got = a.shape().to_vec();
    let matches = got.len() == shape.len() && got.iter().zip(shape).all(|(g, s)| s.is_none_or(|s| s == *g));
    if !matches {
        let want: Vec<String> =
            shape.iter().map(|s| s.map_or("any".to_string(), |s| s.to_string())).collect();
        return Err(
            CoreError::invalid(field, format!("must have shape ({}), got {got:?}", want.join(", "))).into()
        );
    }
    let data = match a.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => a.as_array().iter().copied().collect(),
    };
    Ok((data, got))
}

/// Moves `v` into a numpy array of `shape` without copying: the Vec becomes the array's buffer,
/// already in its final shape (`into_pyarray` then `reshape` would make a second array object).
pub fn shaped<'py, T: Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(shape), v)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| PyRuntimeError::new_err(format!("recorded arrays of the wrong size: {e}")))
}
