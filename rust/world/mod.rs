//! The world: parry2d obstacles and robot bodies, laser scans, collisions.
//!
//! Obstacles ([`Obstacle`]) and robot footprints ([`Body`]) compile into exact `f64` convex
//! pieces ([`Primitive`]); a parry2d BVH over them keeps ray and contact queries local.
//! Floorplan bitmaps become boxes ([`bitmap`]); lasers ([`LaserSpec`]) scan the [`World`].

pub mod bitmap;
pub mod laser;
pub mod math;
pub mod primitive;
pub mod shapes;
pub(crate) mod sweep;
#[allow(clippy::module_inception)]
pub mod world;

pub use bitmap::{bitmap_obstacles, bitmap_rects, BitmapFit, BitmapPlacement, PixelRect};
pub use laser::{LaserSpec, MinRangeRule};
pub use primitive::{Overlap, Primitive};
pub use shapes::{Body, Obstacle, ObstacleFlags};
pub use world::{Contact, Hit, World};
