//! Every message type on the wire, with its units, limits and checks.
//!
//! Conventions: SI units, unit in the field name (`_m`, `_s`, `_mps`, `_rad`,
//! `_radps`, `_v`); times are on the Ward clock (see [`crate::Envelope`]);
//! enums are CBOR maps tagged by `"type"` in snake_case.

use serde::{Deserialize, Serialize};

use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};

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

/// What an operator asks of a robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Action {
    /// Desired forward speed, m/s (≥ 0: the robot does not reverse on command).
    Speed {
        v_mps: f64,
    },
    /// Controlled stop (not an E-stop).
    Stop,
    SetMode {
        mode: Mode,
    },
    SetGoal {
        goal: Goal,
    },
}

impl Action {
    fn validate(&self) -> Result<(), Invalid> {
        match self {
            Action::Speed { v_mps } => check::range("v_mps", *v_mps, 0.0, MAX_SPEED_MPS),
            _ => Ok(()),
        }
    }
}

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

/// Operator → robot, on `robot/<robot>/cmd` (via the uplink). The scripted
/// operator's intents use the same body on `sim/operator/<robot>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OperatorCommand {
    pub robot: Id,
    /// Who issued it (dashboard user or `script`).
    pub operator: String,
    /// When the operator issued it, Ward clock s. The robot measures command age from it.
    pub issued_at_s: f64,
    pub action: Action,
}

impl Message for OperatorCommand {
    const KIND: &'static str = "operator_command";
    fn validate(&self) -> Result<(), Invalid> {
        check::len("operator", self.operator.len(), MAX_TEXT)?;
        check::range("issued_at_s", self.issued_at_s, 0.0, MAX_TIME_S)?;
        self.action.validate()
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[
                |k| matches!(k, KeyKind::RobotCmd { .. }),
                |k| matches!(k, KeyKind::SimOperator { .. }),
            ],
        )
    }
}

/// Emergency stop, on `robot/<robot>/estop` (express, highest priority).
/// Overrides every controller from the first control tick after it arrives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EStop {
    pub robot: Id,
    /// true engages, false releases.
    pub engaged: bool,
    pub operator: String,
    pub issued_at_s: f64,
    pub reason: String,
}

impl Message for EStop {
    const KIND: &'static str = "estop";
    fn validate(&self) -> Result<(), Invalid> {
        check::len("operator", self.operator.len(), MAX_TEXT)?;
        check::len("reason", self.reason.len(), MAX_TEXT)?;
        check::range("issued_at_s", self.issued_at_s, 0.0, MAX_TIME_S)
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::RobotEstop { .. })],
        )
    }
}

/// What became of a command at the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum AckOutcome {
    Applied,
    Rejected { reason: String },
}

/// Robot → operator, on `robot/<robot>/ack`: one per command or E-stop received.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandAck {
    pub robot: Id,
    /// Envelope `src` and `seq` of the acknowledged command.
    pub cmd_src: String,
    pub cmd_seq: u64,
    pub issued_at_s: f64,
    /// Control tick time at which it took effect, Ward clock s.
    pub applied_at_s: f64,
    pub outcome: AckOutcome,
}

impl Message for CommandAck {
    const KIND: &'static str = "command_ack";
    fn validate(&self) -> Result<(), Invalid> {
        check::len("cmd_src", self.cmd_src.len(), MAX_TEXT)?;
        check::range("issued_at_s", self.issued_at_s, 0.0, MAX_TIME_S)?;
        check::range("applied_at_s", self.applied_at_s, 0.0, MAX_TIME_S)?;
        if let AckOutcome::Rejected { reason } = &self.outcome {
            check::len("reason", reason.len(), MAX_TEXT)?;
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::RobotAck { .. })],
        )
    }
}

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
}

impl Message for Telemetry {
    const KIND: &'static str = "telemetry";
    fn validate(&self) -> Result<(), Invalid> {
        check::range("t_s", self.t_s, 0.0, MAX_TIME_S)?;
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

/// One IoT sensor's reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum IotValue {
    /// People counted in a zone.
    Occupancy { zone: String, count: u32 },
    /// Door leaf position: 0 closed … 1 fully open.
    Door { open_frac: f64 },
    /// Corridor range beacon: distance to the nearest body in its beam, m
    /// (`max_range_m` when nothing is seen).
    Range { range_m: f64, max_range_m: f64 },
    /// Bedside vitals of the patient at B.
    Vitals {
        heart_rate_bpm: f64,
        spo2_pct: f64,
        resp_rate_bpm: f64,
    },
}

/// Sensor gateway → everyone, on `iot/<kind>/<sensor>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IotReading {
    pub sensor: Id,
    /// When the sensor measured it, Ward clock s.
    pub measured_at_s: f64,
    pub value: IotValue,
}

impl IotReading {
    pub fn kind(&self) -> crate::keys::SensorKind {
        use crate::keys::SensorKind;
        match self.value {
            IotValue::Occupancy { .. } => SensorKind::Occupancy,
            IotValue::Door { .. } => SensorKind::Door,
            IotValue::Range { .. } => SensorKind::Range,
            IotValue::Vitals { .. } => SensorKind::Vitals,
        }
    }
}

impl Message for IotReading {
    const KIND: &'static str = "iot_reading";
    fn validate(&self) -> Result<(), Invalid> {
        check::range("measured_at_s", self.measured_at_s, 0.0, MAX_TIME_S)?;
        match &self.value {
            IotValue::Occupancy { zone, count } => {
                check::len("zone", zone.len(), MAX_TEXT)?;
                check::range("count", f64::from(*count), 0.0, 10_000.0)
            }
            IotValue::Door { open_frac } => check::range("open_frac", *open_frac, 0.0, 1.0),
            IotValue::Range {
                range_m,
                max_range_m,
            } => {
                check::range("max_range_m", *max_range_m, 0.0, 100.0)?;
                check::range("range_m", *range_m, 0.0, *max_range_m)
            }
            IotValue::Vitals {
                heart_rate_bpm,
                spo2_pct,
                resp_rate_bpm,
            } => {
                check::range("heart_rate_bpm", *heart_rate_bpm, 0.0, 300.0)?;
                check::range("spo2_pct", *spo2_pct, 0.0, 100.0)?;
                check::range("resp_rate_bpm", *resp_rate_bpm, 0.0, 100.0)
            }
        }
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::Iot { kind: k, sensor } if *k == self.kind() && *sensor == self.sensor => {
                Ok(())
            }
            KeyKind::Iot { .. } => Err("sensor kind or id differs from the key".into()),
            other => Err(format!("{other:?} is not an IoT key")),
        }
    }
}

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
        check::len("robots", self.robots.len(), 64)?;
        check::len("people", self.people.len(), MAX_PEOPLE)?;
        check::len("doors", self.doors.len(), MAX_DOORS)?;
        for r in &self.robots {
            r.pose.validate()?;
            check::range("v_mps", r.v_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
            check::range("omega_radps", r.omega_radps, -20.0, 20.0)?;
            check::range("min_clearance_m", r.min_clearance_m, 0.0, 1.0e6)?;
            check::range("near_person_s", r.near_person_s, 0.0, MAX_TIME_S)?;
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

/// Most state/action dimensions a learning message may carry.
pub const MAX_RL_DIM: usize = 64;
/// Most steps or commands in one experience batch.
pub const MAX_BATCH_STEPS: usize = 1024;

/// One RL step as the robot lived it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperienceStep {
    /// Consecutive within the episode, from 0.
    pub index: u64,
    pub t_s: f64,
    /// The controller's observation (see the robot agent's feature list).
    pub state: Vec<f32>,
    /// The action taken, normalised to [-1, 1].
    pub action: Vec<f32>,
    /// Measured speed at `t_s`, m/s.
    pub v_mps: f64,
    /// The episode ended after this step.
    pub done: bool,
}

/// An operator command as the robot received it (late): the training signal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommandSample {
    pub issued_at_s: f64,
    pub v_mps: f64,
}

/// Robot agent → learner, on `robot/<robot>/experience`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperienceBatch {
    pub robot: Id,
    /// The observation layout the steps' `state` is in (see [`PolicyUpdate::obs_layout`]);
    /// empty from robots older than named layouts.
    #[serde(default)]
    pub obs_layout: String,
    pub episode: u64,
    pub steps: Vec<ExperienceStep>,
    /// Operator speed commands received since the previous batch.
    pub commands: Vec<CommandSample>,
}

/// Longest observation layout name, bytes.
pub const MAX_LAYOUT_NAME: usize = 64;

fn finite32(field: &'static str, xs: &[f32]) -> Result<(), Invalid> {
    check::len(field, xs.len(), MAX_RL_DIM)?;
    for x in xs {
        check::finite(field, f64::from(*x))?;
    }
    Ok(())
}

impl Message for ExperienceBatch {
    const KIND: &'static str = "experience_batch";
    const MAX_BYTES: usize = 512 * 1024;
    fn validate(&self) -> Result<(), Invalid> {
        check::len("obs_layout", self.obs_layout.len(), MAX_LAYOUT_NAME)?;
        check::len("steps", self.steps.len(), MAX_BATCH_STEPS)?;
        check::len("commands", self.commands.len(), MAX_BATCH_STEPS * 10)?;
        for s in &self.steps {
            check::range("t_s", s.t_s, 0.0, MAX_TIME_S)?;
            finite32("state", &s.state)?;
            finite32("action", &s.action)?;
            for a in &s.action {
                check::range("action", f64::from(*a), -1.0, 1.0)?;
            }
            check::range("v_mps", s.v_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?;
        }
        for c in &self.commands {
            check::range("issued_at_s", c.issued_at_s, 0.0, MAX_TIME_S)?;
            check::range("v_mps", c.v_mps, 0.0, MAX_SPEED_MPS)?;
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::RobotExperience { .. })],
        )
    }
}

/// Learner → robot agent, on `learner/ack/<robot>`: how far the learner holds
/// one experience stream (`src`, numbered by the envelope `seq`). Sent after
/// every batch and every 2 s, so a robot can tell what to send again after a
/// partition or a restart of either side (SPEC §7: nothing lost silently).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperienceAck {
    pub robot: Id,
    /// The envelope `src` of the acknowledged stream, e.g. `robot-agent/r1`.
    pub src: String,
    /// Every batch with `seq < durable_next_seq` is in the learner's last
    /// checkpoint (received, if the learner keeps no checkpoint): the robot may forget it.
    pub durable_next_seq: u64,
    /// The learner accepts batches strictly in order; this is the next one it will accept.
    pub received_next_seq: u64,
}

impl Message for ExperienceAck {
    const KIND: &'static str = "experience_ack";
    fn validate(&self) -> Result<(), Invalid> {
        check::len("src", self.src.len(), 64)?;
        if self.durable_next_seq > self.received_next_seq {
            return Err(Invalid::Bad {
                field: "durable_next_seq",
                why: "beyond received_next_seq".into(),
            });
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::LearnerAck { .. })],
        )
    }
}

/// How the learner is doing, shipped with each policy.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrainingStats {
    pub updates: u64,
    pub transitions: u64,
    pub episodes: u64,
    pub avg_reward: f64,
    pub avg_q: f64,
    pub critic_loss: f64,
}

/// Learner → robot agents, on `learner/policy`: a complete actor network.
/// Robots check version, shapes, finiteness and checksum before using it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyUpdate {
    /// Strictly increasing per learner.
    pub version: u64,
    /// The observation layout the actor reads (order and scaling of its input, e.g.
    /// `ward-obs-v1`); a robot refuses weights for a layout other than its own. Empty
    /// from learners older than named layouts.
    #[serde(default)]
    pub obs_layout: String,
    /// Widths from input to output, e.g. `[16, 40, 40, 1]`.
    pub layer_sizes: Vec<u32>,
    /// One per weight layer: `"relu"`, `"tanh"` or `"identity"`.
    pub activations: Vec<String>,
    /// Row-major weights then biases, layer by layer, as little-endian f32
    /// (the `ward-rl` flat layout).
    pub params: Vec<f32>,
    /// SHA-256 over the `ward-rl` canonical encoding of version, shapes and params.
    pub checksum: Vec<u8>,
    pub stats: TrainingStats,
}

impl Message for PolicyUpdate {
    const KIND: &'static str = "policy_update";
    const MAX_BYTES: usize = 1024 * 1024;
    fn validate(&self) -> Result<(), Invalid> {
        check::len("obs_layout", self.obs_layout.len(), MAX_LAYOUT_NAME)?;
        check::len("layer_sizes", self.layer_sizes.len(), 16)?;
        if self.layer_sizes.len() < 2 || self.activations.len() + 1 != self.layer_sizes.len() {
            return Err(Invalid::Bad {
                field: "layer_sizes",
                why: "need ≥ 2 widths and one activation per layer".into(),
            });
        }
        for w in &self.layer_sizes {
            check::range("layer_sizes", f64::from(*w), 1.0, 4096.0)?;
        }
        for a in &self.activations {
            if !matches!(a.as_str(), "relu" | "tanh" | "identity") {
                return Err(Invalid::Bad {
                    field: "activations",
                    why: format!("unknown activation `{a}`"),
                });
            }
        }
        if self.checksum.len() != 32 {
            return Err(Invalid::Bad {
                field: "checksum",
                why: format!("{} bytes, want 32", self.checksum.len()),
            });
        }
        for p in &self.params {
            check::finite("params", f64::from(*p))?;
        }
        for x in [
            self.stats.avg_reward,
            self.stats.avg_q,
            self.stats.critic_loss,
        ] {
            check::finite("stats", x)?;
        }
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::LearnerPolicy => Ok(()),
            other => Err(format!("{other:?} is not the policy key")),
        }
    }
}
