//! Robot body ↔ robot agent (state, actuation) and the robot's telemetry to operators.

use serde::{Deserialize, Serialize};

use super::*;
use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};

/// Robot body → robot agent, on `robot/<robot>/hw/state`, once per control tick.
/// In simulation the body is the simulator; on a real robot, its drivers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HwState {
    pub robot: Id,
    /// Control tick index (0.1 s ticks in simulation).
    pub tick: u64,
    pub t_s: f64,
    /// Localisation estimate in the map frame.
    pub pose: Pose2,
    /// Encoder-measured wheel speeds, left/right, rad/s.
    pub wheel_radps: [f64; 2],
    /// Cumulative encoder wheel angles, left/right, rad.
    pub wheel_angle_rad: [f64; 2],
    /// Gyro yaw rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Onboard forward range sensor: nearest obstacle in the robot-wide strip straight ahead, from the robot's front, m.
    pub front_range_m: f64,
    /// People detector: distance ahead to the nearest person within 0.6 m
    /// beside the robot's outline (a warning field), m; 100 when nobody is seen.
    pub person_range_m: f64,
    pub battery_v: f64,
}

impl Message for HwState {
    const KIND: &'static str = "hw_state";
    fn validate(&self) -> Result<(), Invalid> {
        check::range("t_s", self.t_s, 0.0, MAX_TIME_S)?;
        self.pose.validate()?;
        for w in self.wheel_radps {
            check::range("wheel_radps", w, -200.0, 200.0)?;
        }
        for a in self.wheel_angle_rad {
            check::finite("wheel_angle_rad", a)?;
        }
        check::range("yaw_rate_radps", self.yaw_rate_radps, -20.0, 20.0)?;
        check::range("front_range_m", self.front_range_m, 0.0, 100.0)?;
        check::range("person_range_m", self.person_range_m, 0.0, 100.0)?;
        check::range("battery_v", self.battery_v, 0.0, 60.0)
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::HwState { .. })],
        )
    }
}

/// Robot agent → robot body, on `robot/<robot>/hw/actuation`, once per tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Actuation {
    pub robot: Id,
    /// The tick of the [`HwState`] this answers.
    pub tick: u64,
    /// Motor duty (fraction of battery voltage), left/right, in [-1, 1].
    pub duty: [f64; 2],
    /// Short the windings and apply the mechanical brake.
    pub brake: bool,
}

impl Message for Actuation {
    const KIND: &'static str = "actuation";
    fn validate(&self) -> Result<(), Invalid> {
        for d in self.duty {
            check::range("duty", d, -1.0, 1.0)?;
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::HwActuation { .. })],
        )
    }
}

/// The last operator speed command the robot has, as it reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LastCommand {
    pub v_mps: f64,
    pub issued_at_s: f64,
    /// How late it is now (now − issued_at), s.
    pub age_s: f64,
}

/// Who a controller that shares control with the operator follows now, and
/// why: over the last two minutes of this operator's commands, how often
/// each guess of what they wanted missed by more than 10 cm/s — their
/// command as late as the link makes it now, or the controller's own model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Arbitration {
    /// The operator's newest command is what the robot tracks now.
    pub operator_drives: bool,
    /// Share of samples (0…1) the late command missed; none: too little history yet.
    pub command_miss: Option<f64>,
    /// Share of samples (0…1) the model missed.
    pub model_miss: Option<f64>,
    /// The model corrected by the newest command's residual against it is
    /// what the robot tracks now (false from an older robot).
    #[serde(default)]
    pub corrected_drives: bool,
    /// Share of samples (0…1) the corrected model missed; none: too little
    /// history yet, or from an older robot.
    #[serde(default)]
    pub corrected_miss: Option<f64>,
    /// A learned controller: whether its gain or the model under it drives
    /// the prediction (none: not a learned controller, or from an older robot).
    #[serde(default)]
    pub learned: Option<LearnedGain>,
}

/// Whether a learned controller's gain or the identified model under it
/// (gain 1) drives, judged like [`Arbitration`] over the last two minutes of
/// this operator's commands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnedGain {
    pub gain_drives: bool,
    /// Share of samples (0…1) the learned gain missed; none: no history yet.
    pub gain_miss: Option<f64>,
    /// Share of samples (0…1) the model alone missed.
    pub base_miss: Option<f64>,
}

/// Which safety rule, if any, is holding the controller's output back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyLimit {
    None,
    ZoneSpeed,
    Accel,
    RangeSlow,
    RangeStop,
    PersonNear,
    StaleSensors,
    EStop,
}

/// Robot → operators, on `robot/<robot>/telemetry`, once per control tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    pub robot: Id,
    pub tick: u64,
    pub t_s: f64,
    pub pose: Pose2,
    /// Measured forward speed, m/s.
    pub v_mps: f64,
    /// Speed the speed loop is tracking, m/s: the active controller's
    /// reference under the safety cap, ramped at the zone's acceleration limit.
    pub v_target_mps: f64,
    /// The mission plan's speed at the robot's position, m/s.
    pub v_plan_mps: f64,
    pub controller: ControllerKind,
    pub mode: Mode,
    pub goal: Goal,
    /// Progress along the current leg and its length, m.
    pub route_s_m: f64,
    pub route_len_m: f64,
    pub last_cmd: Option<LastCommand>,
    pub estop: bool,
    pub safety: SafetyLimit,
    /// Version of the DDPG policy in use, if any.
    pub policy_version: Option<u64>,
    /// Operator command sequence gaps seen so far (lost or reordered commands).
    pub cmd_gaps: u64,
    /// Messages this robot agent rejected so far.
    pub rejected: u64,
    /// Shared control (`predictor`, `ddpg`): who drives and why; none for
    /// the controllers that always or never follow the operator.
    #[serde(default)]
    pub arbitration: Option<Arbitration>,
    /// Time of this agent run's first tick, s: a new value means the agent
    /// restarted (a staged rollout restarts its watch of the canary then).
    #[serde(default)]
    pub run_started_s: f64,
}

impl Message for Telemetry {
    const KIND: &'static str = "telemetry";
    fn validate(&self) -> Result<(), Invalid> {
        check::range("t_s", self.t_s, 0.0, MAX_TIME_S)?;
        check::range("run_started_s", self.run_started_s, 0.0, MAX_TIME_S)?;
        self.pose.validate()?;
        check::range("v_mps", self.v_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
        check::range(
            "v_target_mps",
            self.v_target_mps,
            -MAX_SPEED_MPS,
            MAX_SPEED_MPS,
        )?;
        check::range("v_plan_mps", self.v_plan_mps, 0.0, MAX_SPEED_MPS)?;
        check::range("route_s_m", self.route_s_m, 0.0, 1.0e5)?;
        check::range("route_len_m", self.route_len_m, 0.0, 1.0e5)?;
        if let Some(c) = &self.last_cmd {
            check::range("last_cmd.v_mps", c.v_mps, 0.0, MAX_SPEED_MPS)?;
            check::range("last_cmd.issued_at_s", c.issued_at_s, 0.0, MAX_TIME_S)?;
            check::range("last_cmd.age_s", c.age_s, -1.0, MAX_TIME_S)?;
        }
        if let Some(a) = &self.arbitration {
            for (field, x) in [
                ("arbitration.command_miss", a.command_miss),
                ("arbitration.model_miss", a.model_miss),
                ("arbitration.corrected_miss", a.corrected_miss),
                (
                    "arbitration.learned.gain_miss",
                    a.learned.and_then(|l| l.gain_miss),
                ),
                (
                    "arbitration.learned.base_miss",
                    a.learned.and_then(|l| l.base_miss),
                ),
            ] {
                if let Some(x) = x {
                    check::range(field, x, 0.0, 1.0)?;
                }
            }
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::RobotTelemetry { .. })],
        )
    }
}
