//! Differential-drive (unicycle) robots and their controllers: the reference system's "robot
//! mode", where each robot drives to goals handed out by the planner, plus a smooth go-to-goal
//! controller and a field follower that tracks the DGVF velocity directly.

pub mod controller;
pub mod field_follow;
pub mod smooth;
pub mod turn_then_go;
pub mod unicycle;

pub use controller::{ControllerSpec, Event, GoalController, Output};
pub use field_follow::{FieldFollow, FieldFollowParams};
pub use smooth::{Smooth, SmoothParams};
pub use turn_then_go::{TurnThenGo, TurnThenGoParams};
pub use unicycle::{integrate, Command, Limits, Odometry, OdometryNoise, Pose, RateLimiter};
