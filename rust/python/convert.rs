//! Conversions between Python values and the core's types.

use crate::CoreError;
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::HashSet;

/// A Python dict read field by field; `finish` rejects keys nobody asked for.
pub struct Fields<'py> {
    dict: Bound<'py, PyDict>,
    prefix: &'static str,
    used: HashSet<String>,
}

impl<'py> Fields<'py> {
    /// Wraps `dict`, whose keys are reported as `prefix.key`.
    pub fn new(dict: Bound<'py, PyDict>, prefix: &'static str) -> Self {
        Fields { dict, prefix, used: HashSet::new() }
    }

    fn name(&self, key: &str) -> String {
        format!("{}.{key}", self.prefix)
    }

    fn get(&mut self, key: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.used.insert(key.to_string());
        self.dict.get_item(key)
    }

    /// A required or defaulted number.
    pub fn f64(&mut self, key: &str, default: Option<f64>) -> PyResult<f64> {
        match self.get(key)? {
            Some(v) => v.extract::<f64>().map_err(|_| self.type_error(key, "a number")),
            None => default.ok_or_else(|| CoreError::invalid(self.name(key), "is required").into()),
        }
    }

    /// An optional number.
    pub fn opt_f64(&mut self, key: &str) -> PyResult<Option<f64>> {
        match self.get(key)? {
            Some(v) if v.is_none() => Ok(None),
            Some(v) => v.extract::<f64>().map(Some).map_err(|_| self.type_error(key, "a number")),
            None => Ok(None),
        }
    }

    /// A list of numbers, or `default`.
    pub fn vec(&mut self, key: &str, default: Option<Vec<f64>>) -> PyResult<Vec<f64>> {
        match self.get(key)? {
            Some(v) => v.extract::<Vec<f64>>().map_err(|_| self.type_error(key, "a list of numbers")),
            None => default.ok_or_else(|| CoreError::invalid(self.name(key), "is required").into()),
        }
    }

    /// A fixed-length list of numbers, or `default`.
    pub fn array<const N: usize>(&mut self, key: &str, default: Option<[f64; N]>) -> PyResult<[f64; N]> {
        let v = self.vec(key, default.map(|d| d.to_vec()))?;
        v.try_into().map_err(|v: Vec<f64>| {
            CoreError::invalid(self.name(key), format!("needs {N} numbers, got {}", v.len())).into()
        })
    }

    /// An optional string.
    pub fn opt_str(&mut self, key: &str) -> PyResult<Option<String>> {
        match self.get(key)? {
            Some(v) if v.is_none() => Ok(None),
            Some(v) => v.extract::<String>().map(Some).map_err(|_| self.type_error(key, "a string")),
            None => Ok(None),
        }
    }

    /// A required string.
    pub fn string(&mut self, key: &str) -> PyResult<String> {
        self.opt_str(key)?.ok_or_else(|| CoreError::invalid(self.name(key), "is required").into())
    }

    /// A mapping of names to numbers (empty if absent).
    pub fn constants(&mut self, key: &str) -> PyResult<Vec<(String, f64)>> {
        match self.get(key)? {
            Some(v) if v.is_none() => Ok(vec![]),
            Some(v) => {
                let d =
                    v.cast_into::<PyDict>().map_err(|_| self.type_error(key, "a table of name = number"))?;
                let mut out = Vec::with_capacity(d.len());
                for (k, val) in d.iter() {
                    let name: String =
                        k.extract().map_err(|_| self.type_error(key, "a table of name = number"))?;
                    let value: f64 =
                        val.extract().map_err(|_| self.type_error(key, "a table of name = number"))?;
                    out.push((name, value));
                }
                out.sort_by(|a, b| a.0.cmp(&b.0));
                Ok(out)
            }
            None => Ok(vec![]),
        }
    }

    fn type_error(&self, key: &str, what: &str) -> PyErr {
        CoreError::invalid(self.name(key), format!("must be {what}")).into()
    }

    /// Fails on any key that was never read.
    pub fn finish(self) -> PyResult<()> {
        for k in self.dict.keys() {
            let k: String = k.extract()?;
            if !self.used.contains(&k) {
                let mut allowed: Vec<&String> = self.used.iter().collect();
                allowed.sort();
                return Err(CoreError::invalid(
                    self.name(&k),
                    format!(
                        "unknown key; allowed: {}",
                        allowed.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
                    ),
                )
                .into());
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
