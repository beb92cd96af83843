//! The Rust core of platoon: distributed guiding-vector-field (DGVF) platoon control.
//!
//! Paths and their derivatives, the DGVF law, repulsion, neighbour sums, the virtual target,
//! integrators and simulations live here; the Python package owns configuration, orchestration,
//! logging and plotting. The pyo3 bindings sit behind the `python` feature so that `cargo test`
//! runs the pure-Rust tests without Python.

pub mod bucket;
mod cpu;
pub mod design;
pub mod dp54;
pub mod equilibrium;
pub mod error;
pub mod estimator;
pub mod field;
pub mod integrate;
mod lane;
pub mod law;
pub mod math;
pub mod neighbors;
pub mod path;
pub mod pool;
pub mod repulsion;
pub mod robot;
pub mod sim;
pub mod target;
mod team;
pub mod world;

#[cfg(feature = "python")]
pub mod python;

pub use error::{CoreError, CoreResult};
