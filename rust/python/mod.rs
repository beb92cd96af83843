//! The pyo3 bindings: conversions and error mapping only, no physics.

mod batch;
mod convert;
mod path;
mod repulsion;
mod robots;
mod simulation;
mod world;

use crate::CoreError;
use pyo3::prelude::*;

pyo3::import_exception!(platoon.errors, ConfigError);
pyo3::import_exception!(platoon.errors, SimulationError);

impl From<CoreError> for PyErr {
    fn from(err: CoreError) -> PyErr {
        match &err {
            CoreError::Invalid { field, message } => ConfigError::new_err((field.clone(), message.clone())),
            CoreError::Parse { field, .. } => {
                let msg = err.to_string();
                let msg = msg.strip_prefix(&format!("{field}: ")).unwrap_or(&msg).to_string();
                ConfigError::new_err((field.clone(), msg))
            }
            CoreError::NonFinite { .. } => SimulationError::new_err(err.to_string()),
        }
    }
}

/// The compiled core of platoon.
#[pymodule(gil_used = false)]
pub mod _core {
    #[pymodule_export]
    use super::batch::PyBatch;
    #[pymodule_export]
    use super::path::PyPath;
    #[pymodule_export]
    use super::repulsion::{alpha, auto_coordination_gain};
    #[pymodule_export]
    use super::robots::PyRobotSimulation;
    #[pymodule_export]
    use super::simulation::PySimulation;
    #[pymodule_export]
    use super::world::PyWorld;

    use pyo3::prelude::*;

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        m.add("__version__", env!("CARGO_PKG_VERSION"))
    }
}
