//! Simulations: point robots (single integrators) under the DGVF law.

pub mod point;

pub use point::{AnyPointSim, Frames, PointSim, PointSimSpec};
