//! Every message type on the wire, with its units, limits and checks.
//!
//! Conventions: SI units, unit in the field name (`_m`, `_s`, `_mps`, `_rad`,
//! `_radps`, `_v`); times are on the Ward clock (see [`crate::Envelope`]);
//! enums are CBOR maps tagged by `"type"` in snake_case.
//!
//! Here: the shared limits and vocabulary (poses, modes, goals, controllers);
//! each family of messages in its own module, all re-exported flat.

use serde::{Deserialize, Serialize};

use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};

mod command;
mod iot;
mod learning;
mod robot;
mod sim;
mod station;

pub use command::*;
pub use iot::*;
pub use learning::*;
pub use robot::*;
pub use sim::*;
pub use station::*;

/// Largest |coordinate| accepted, m (a hospital campus fits easily).
pub const MAX_COORD_M: f64 = 10_000.0;
/// Largest |speed| accepted anywhere, m/s.
pub const MAX_SPEED_MPS: f64 = 5.0;
/// Largest time stamp accepted, s (Unix time until year ~2286).
pub const MAX_TIME_S: f64 = 1.0e10;
/// Longest free-text field.
pub const MAX_TEXT: usize = 128;
/// Most people / doors in one truth frame.
pub const MAX_PEOPLE: usize = 256;
pub const MAX_DOORS: usize = 64;
/// Most robots one message may name (a fleet).
pub const MAX_FLEET: usize = 64;

/// A planar pose in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
}

impl Pose2 {
    fn validate(&self) -> Result<(), Invalid> {
        check::range("x_m", self.x_m, -MAX_COORD_M, MAX_COORD_M)?;
        check::range("y_m", self.y_m, -MAX_COORD_M, MAX_COORD_M)?;
        check::range("theta_rad", self.theta_rad, -10.0, 10.0)
    }
}

/// How much the operator drives (paper §3: manual vs autonomous navigation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Operator's speed commands are applied as they arrive.
    Manual,
    /// The robot's controller drives, using operator commands as they arrive (default).
    #[default]
    Assisted,
    /// The robot follows its mission plan alone.
    Autonomous,
}

/// The route's ends: A (reception entrance) and B (cardiology patient ward).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Goal {
    A,
    B,
}

/// Which speed controller the robot agent runs (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    Naive,
    Spid,
    Ddpg,
    Oracle,
    /// The model-based compensator: an operator model identified online, the
    /// newest command's deviation from it weighed by its age.
    Predictor,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::Naive,
        ControllerKind::Spid,
        ControllerKind::Ddpg,
        ControllerKind::Oracle,
        ControllerKind::Predictor,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Naive => "naive",
            ControllerKind::Spid => "spid",
            ControllerKind::Ddpg => "ddpg",
            ControllerKind::Oracle => "oracle",
            ControllerKind::Predictor => "predictor",
        }
    }
}

impl std::str::FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ControllerKind::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| {
                format!("unknown controller `{s}` (naive, spid, ddpg, oracle, predictor)")
            })
    }
}

/// A message for one robot is on one of the `allowed` keys, and that key names its robot.
fn robot_key(kind: &KeyKind, robot: &Id, allowed: &[fn(&KeyKind) -> bool]) -> Result<(), String> {
    if !allowed.iter().any(|f| f(kind)) {
        return Err(format!("{kind:?} is not a key for this message"));
    }
    match kind.robot() {
        Some(r) if r == robot => Ok(()),
        Some(r) => Err(format!(
            "body is for robot `{robot}` but the key is robot `{r}`"
        )),
        None => Err("key names no robot".into()),
    }
}
