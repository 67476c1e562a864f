//! What only simulation publishes (the truth), and the lockstep watermark.

use serde::{Deserialize, Serialize};

use super::*;
use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};

/// The simulated robot's true state (not what its sensors say).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotTruth {
    pub robot: Id,
    pub pose: Pose2,
    pub v_mps: f64,
    pub omega_radps: f64,
    /// Contacts with walls, doors or people since the trial began.
    pub collisions: u32,
    /// Smallest distance between the robot's and a person's outline so far, m.
    pub min_clearance_m: f64,
    /// Time spent so far with a person's outline within [`NEAR_PERSON_M`] of the robot's, s.
    #[serde(default)]
    pub near_person_s: f64,
    /// Of `collisions`, the contacts with another robot.
    #[serde(default)]
    pub robot_collisions: u32,
    /// Smallest distance between this robot's outline and another robot's so far, m
    /// (1e6 while no other robot has come near, or alone in the ward).
    #[serde(default = "clearance_none_m")]
    pub min_robot_clearance_m: f64,
}

fn clearance_none_m() -> f64 {
    1.0e6
}

/// What counts as near a person for [`RobotTruth::near_person_s`], m (outline to outline):
/// inside it a person can touch the robot by raising an arm.
pub const NEAR_PERSON_M: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PersonTruth {
    pub id: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DoorTruth {
    pub door: Id,
    pub open_frac: f64,
}

/// Simulator → sensor emulation, scripted operator, dashboard, on `sim/truth`,
/// once per tick. Only simulation publishes it; the robot agent never reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub tick: u64,
    pub t_s: f64,
    pub robots: Vec<RobotTruth>,
    pub people: Vec<PersonTruth>,
    pub doors: Vec<DoorTruth>,
}

impl Message for Truth {
    const KIND: &'static str = "truth";
    const MAX_BYTES: usize = 64 * 1024;
    fn validate(&self) -> Result<(), Invalid> {
        check::range("t_s", self.t_s, 0.0, MAX_TIME_S)?;
        check::len("robots", self.robots.len(), MAX_FLEET)?;
        check::len("people", self.people.len(), MAX_PEOPLE)?;
        check::len("doors", self.doors.len(), MAX_DOORS)?;
        for r in &self.robots {
            r.pose.validate()?;
            check::range("v_mps", r.v_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
            check::range("omega_radps", r.omega_radps, -20.0, 20.0)?;
            check::range("min_clearance_m", r.min_clearance_m, 0.0, 1.0e6)?;
            check::range("near_person_s", r.near_person_s, 0.0, MAX_TIME_S)?;
            check::range("min_robot_clearance_m", r.min_robot_clearance_m, 0.0, 1.0e6)?;
        }
        for p in &self.people {
            check::range("x_m", p.x_m, -MAX_COORD_M, MAX_COORD_M)?;
            check::range("y_m", p.y_m, -MAX_COORD_M, MAX_COORD_M)?;
            check::range("vx_mps", p.vx_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
            check::range("vy_mps", p.vy_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
        }
        for d in &self.doors {
            check::range("open_frac", d.open_frac, 0.0, 1.0)?;
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::SimTruth => Ok(()),
            other => Err(format!("{other:?} is not the truth key")),
        }
    }
}

/// Lockstep progress marker, on `sync/<service>/<instance>`: "everything I
/// publish for ticks ≤ `tick` has been published". Only lockstep runs use it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Watermark {
    pub service: Id,
    pub instance: Id,
    pub tick: u64,
}

impl Message for Watermark {
    const KIND: &'static str = "watermark";
    fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::Sync { service, instance }
                if *service == self.service && *instance == self.instance =>
            {
                Ok(())
            }
            other => Err(format!("{other:?} is not this watermark's key")),
        }
    }
}

/// Another robot of the fleet, as the ward's fleet network reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetMember {
    pub robot: Id,
    pub pose: Pose2,
    pub v_mps: f64,
}

/// The ward's other robots where they are now, to one robot, on
/// `robot/<robot>/hw/fleet`, each tick before its body's state (as the
/// fleet's local network carries their localisation: no operator delay).
/// In simulation the sim publishes it, only with more than one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetView {
    pub robot: Id,
    pub tick: u64,
    pub t_s: f64,
    pub others: Vec<FleetMember>,
}

impl Message for FleetView {
    const KIND: &'static str = "fleet_view";
    fn validate(&self) -> Result<(), Invalid> {
        check::range("t_s", self.t_s, 0.0, MAX_TIME_S)?;
        check::len("others", self.others.len(), MAX_FLEET)?;
        for o in &self.others {
            o.pose.validate()?;
            check::range("v_mps", o.v_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::HwFleet { robot } if *robot == self.robot => Ok(()),
            KeyKind::HwFleet { robot } => Err(format!(
                "fleet view for robot {} on robot {robot}'s key",
                self.robot
            )),
            other => Err(format!("fleet view on a {} key", other.name())),
        }
    }
}
