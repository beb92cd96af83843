//! The interface the orchestrator drives each robot's controller through, and the choice of
//! controller a scenario names.

use super::field_follow::FieldFollowParams;
use super::smooth::{Smooth, SmoothParams};
use super::turn_then_go::{TurnThenGo, TurnThenGoParams};
use super::unicycle::{Command, Pose};
use crate::error::{CoreError, CoreResult};

/// The scenario field naming the controller; its parameters are `robot.controller.*`.
pub const FIELD: &str = "robot.controller";

/// Something the planner has to hear about (the reference robot node reports these).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Event {
    /// The robot reached its goal and waits for the next one (once per goal).
    Arrived,
    /// The robot stopped for an obstacle and starts waiting.
    Obstacle,
    /// The wait after an obstacle is over and the robot moves again.
    Resumed,
}

/// One control period's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// The velocity command to hold for the period.
    pub cmd: Command,
    /// What happened this period, if anything.
    pub event: Option<Event>,
}

impl Output {
    /// A command without an event.
    pub fn new(cmd: Command) -> Self {
        Output { cmd, event: None }
    }
}

/// A controller that drives one robot to the goals the planner hands out.
pub trait GoalController: Send + Sync {
    /// Command for the next control period from the (estimated) pose, the current goal, the
    /// smallest laser range this period (f64::INFINITY without a laser), time t and period dt.
    fn step(&mut self, pose: Pose, goal: [f64; 2], min_range: f64, t: f64, dt: f64) -> Output;
    /// Whether the robot counts as arrived (waiting for its next goal).
    fn arrived(&self) -> bool;
    /// A new goal was handed out.
    fn set_goal(&mut self, goal: [f64; 2]);
}

/// Which controller a robot runs, with its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerSpec {
    /// The reference robot node: turn in place, then drive straight (bang-bang).
    TurnThenGo(TurnThenGoParams),
    /// Combined v and omega under acceleration and jerk limits.
    Smooth(SmoothParams),
    /// No goals: track the DGVF velocity at the robot's pose ([`super::FieldFollow`]).
    Field(FieldFollowParams),
}

impl ControllerSpec {
    /// The names [`ControllerSpec::parse_name`] accepts, in the order of the variants.
    pub const NAMES: [&'static str; 3] = ["turn_then_go", "smooth", "field"];

    /// The controller called `name`, with its default parameters.
    pub fn parse_name(name: &str) -> CoreResult<Self> {
        match name {
            "turn_then_go" => Ok(ControllerSpec::TurnThenGo(TurnThenGoParams::default())),
            "smooth" => Ok(ControllerSpec::Smooth(SmoothParams::default())),
            "field" => Ok(ControllerSpec::Field(FieldFollowParams::default())),
            _ => Err(CoreError::invalid(
                FIELD,
                format!("unknown controller {name:?}; allowed: {}", Self::NAMES.join(", ")),
            )),
        }
    }

    /// The name [`ControllerSpec::parse_name`] maps to this variant.
    pub fn name(&self) -> &'static str {
        match self {
            ControllerSpec::TurnThenGo(_) => Self::NAMES[0],
            ControllerSpec::Smooth(_) => Self::NAMES[1],
            ControllerSpec::Field(_) => Self::NAMES[2],
        }
    }

    /// Checks the parameters, naming the offending `robot.controller.*` or `robot.limits.*`.
    pub fn validate(&self) -> CoreResult<()> {
        match self {
            ControllerSpec::TurnThenGo(p) => p.validate(),
            ControllerSpec::Smooth(p) => p.validate(),
            ControllerSpec::Field(p) => p.validate(),
        }
    }

    /// Whether this controller follows goals from the planner (all but `field`).
    pub fn follows_goals(&self) -> bool {
        !matches!(self, ControllerSpec::Field(_))
    }

    /// A fresh goal controller for one robot; `field` is no goal controller (it has no goals
    /// and needs the field velocity instead), so it is an error here.
    pub fn build(&self) -> CoreResult<Box<dyn GoalController>> {
        match self {
            ControllerSpec::TurnThenGo(p) => Ok(Box::new(TurnThenGo::new(*p)?)),
            ControllerSpec::Smooth(p) => Ok(Box::new(Smooth::new(*p)?)),
            ControllerSpec::Field(_) => Err(CoreError::invalid(
                FIELD,
                "\"field\" follows the DGVF velocity, not goals: build a FieldFollow instead",
            )),
        }
    }
}

/// The reference's arrival test: inside the square of half-side `tol` about the goal.
#[inline]
pub(crate) fn in_box(pose: Pose, goal: [f64; 2], tol: f64) -> bool {
    (goal[0] - pose[0]).abs() < tol && (goal[1] - pose[1]).abs() < tol
}

/// Whether `elapsed` seconds cover a wait of `wait`: t = k dt carries rounding, so exactly
/// wait / dt periods would otherwise sometimes need one more.
#[inline]
pub(crate) fn waited(elapsed: f64, wait: f64, dt: f64) -> bool {
    elapsed >= wait - 1e-6 * dt
}

/// Whether `dt` is a usable control period; controllers hold still on anything else instead
/// of panicking or dividing by zero.
#[inline]
pub(crate) fn usable_period(dt: f64) -> bool {
    dt > 0.0 && dt.is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_controller_names_round_trip() {
        for name in ControllerSpec::NAMES {
            let spec = ControllerSpec::parse_name(name).unwrap();
            assert_eq!(spec.name(), name);
            assert!(spec.validate().is_ok());
            assert_eq!(spec.build().is_ok(), spec.follows_goals());
        }
        match ControllerSpec::parse_name("pid") {
            Err(CoreError::Invalid { field, message }) => {
                assert_eq!(field, "robot.controller");
                assert!(message.contains("turn_then_go, smooth, field"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        match ControllerSpec::parse_name("field").unwrap().build() {
            Err(CoreError::Invalid { field, .. }) => assert_eq!(field, "robot.controller"),
            _ => panic!("field is no goal controller"),
        }
    }

    #[test]
    fn robot_controller_build_validates() {
        let bad = ControllerSpec::TurnThenGo(TurnThenGoParams { speed: -1.0, ..Default::default() });
        assert!(matches!(bad.validate(), Err(CoreError::Invalid { ref field, .. })
            if field == "robot.controller.speed"));
        assert!(bad.build().is_err());
        let mut p = SmoothParams::default();
        p.limits.accel_max = 0.0;
        let e = ControllerSpec::Smooth(p).build().err().unwrap();
        assert!(matches!(e, CoreError::Invalid { ref field, .. } if field == "robot.limits.accel_max"));
    }

    #[test]
    fn robot_controller_helpers() {
        assert!(in_box([1.95, 0.91, 0.0], [2.0, 1.0], 0.1));
        assert!(!in_box([1.9, 1.0, 0.0], [2.0, 1.0], 0.1));
        assert!(waited(50.0 * 0.1 + 2.0 * 0.1 - 0.2, 5.0, 0.1));
        assert!(waited(5.5 - 0.5, 5.0, 0.1));
        assert!(!waited(4.9, 5.0, 0.1));
        assert!(!usable_period(0.0) && !usable_period(f64::NAN) && usable_period(0.1));
    }
}
