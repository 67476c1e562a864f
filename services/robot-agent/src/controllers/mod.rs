//! The speed controllers (SPEC §3), one module each behind [`SpeedController`]:
//! [`naive`], [`spid`], [`oracle`], the model-based [`predictor`] and the
//! learned [`ddpg`]. The agent calls
//! [`SpeedController::reference`] once per control tick with what the robot
//! knows at that tick ([`TickContext`]) and tracks the speed it returns with
//! the SPID loop; the safety layer comes after, whatever the controller.
//!
//! Lifecycle, per tick: [`SpeedController::on_tick_start`] (before anything
//! is estimated: a learned controller swaps in new weights here, never in
//! the middle of a tick), [`SpeedController::on_leg_end`] when the robot has
//! just arrived at A or B, [`SpeedController::reference`], and
//! [`SpeedController::on_tick_end`] with what the safety layer and steering
//! made of it. Between ticks the agent hands each controller the operator's
//! speed commands and the messages on the keys it asked for.

pub mod ddpg;
pub mod naive;
pub mod oracle;
pub mod predictor;
pub mod spid;

use ward_nav::Leg;
use ward_proto::{CommandSample, ControllerKind, HwState, Keys, Mode};
use ward_runtime::{Outbox, Rejections};

use crate::config::AgentConfig;
use crate::perception::Perception;
use crate::surroundings::Surroundings;

/// What the robot knows at one control tick.
#[derive(Debug, Clone, Copy)]
pub struct TickContext<'a> {
    /// The body's state as reported this tick (tick number, time, pose, ranges, battery).
    pub hw: &'a HwState,
    /// Time since the previous tick, s.
    pub dt_s: f64,
    /// Speed from the wheel encoders, m/s.
    pub v_mps: f64,
    /// Low-passed acceleration, m/s².
    pub accel_mps2: f64,
    pub mode: Mode,
    pub estop: bool,
    /// Latest operator speed command received (late by the network), 0 without one, m/s.
    pub command_mps: f64,
    /// The leg being driven (or, while dwelling, the one just finished) and its index.
    pub leg: &'a Leg,
    pub leg_index: usize,
    /// Arc length of the robot along the leg, m.
    pub s_m: f64,
    /// At the end of a leg, turning and waiting.
    pub dwelling: bool,
    /// The route's planned speed just ahead of the robot (0 while dwelling), m/s.
    pub v_plan_mps: f64,
    /// IoT readings and where doors and beacons sit along the route.
    pub surroundings: &'a Surroundings,
    /// What the depth camera shows beyond the map (people ahead, free space).
    pub perception: &'a Perception,
}

/// What became of a tick's reference, for controllers that judge themselves by it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutcome {
    /// The reference tracked after the operator's mode was applied, m/s.
    pub v_ref_mps: f64,
    /// The robot turned in place this tick (speed held at 0 by steering).
    pub rotating: bool,
    /// The safety layer limited this tick's output.
    pub limited: bool,
}

/// One speed controller. Every hook but [`SpeedController::reference`] has a
/// do-nothing default.
pub trait SpeedController: Send {
    fn kind(&self) -> ControllerKind;

    /// Controllers whose reference is the operator's own speed (naive: the
    /// latest command; oracle: the undelayed intent) return that speed here
    /// for a given latest command, m/s: their tracker is tuned for steps, and
    /// a dwell at A or B ends when that speed says go rather than on the
    /// mission's timetable. `None` (the default): the reference is shaped
    /// from the plan.
    fn operator_speed_mps(&self, _command_mps: f64) -> Option<f64> {
        None
    }

    /// Keys this controller reads beyond what every controller gets.
    fn subscriptions(&self) -> Vec<String> {
        Vec::new()
    }

    /// A message on one of [`SpeedController::subscriptions`]; false when the
    /// key is not one of them.
    fn on_message(&mut self, _key: &str, _payload: &[u8]) -> bool {
        false
    }

    /// An operator speed command the agent accepted (in order, not stale).
    fn on_speed_command(&mut self, _cmd: CommandSample) {}

    /// The next speed command is from another operator than the last one.
    fn on_new_operator(&mut self) {}

    /// Start of a control tick at `t_s`, before the tick is estimated.
    fn on_tick_start(&mut self, _t_s: f64, _out: &mut Outbox) {}

    /// The robot has just arrived at the end of a leg, at `t_s`.
    fn on_leg_end(&mut self, _t_s: f64, _out: &mut Outbox) {}

    /// The speed to track this tick, m/s (before the operator's mode and the
    /// end-of-route cap). Called exactly once per tick.
    fn reference(&mut self, tick: &TickContext, out: &mut Outbox) -> f64;

    /// End of a control tick.
    fn on_tick_end(&mut self, _tick: &TickContext, _outcome: &TickOutcome) {}

    /// The policy version driving now, if a learned policy drives.
    fn policy_version(&self) -> Option<u64> {
        None
    }

    /// Who drives and why, for a controller that shares control with the
    /// operator ([`crate::shared_control`]).
    fn arbitration(&self) -> Option<ward_proto::Arbitration> {
        None
    }

    /// The learned controller's policy slot (for benchmarks and inspection).
    fn policy(&self) -> Option<&ddpg::PolicySlot> {
        None
    }

    /// Experience batches sent and not yet acknowledged by the learner (a
    /// controller that streams experience).
    fn experience_backlog(&self) -> Option<usize> {
        None
    }

    /// Does the reference follow the operator (see [`SpeedController::operator_speed_mps`])?
    fn follows_operator(&self) -> bool {
        self.operator_speed_mps(0.0).is_some()
    }

    /// Is this tick's reference the operator's own (then it is tracked with
    /// the gains for steps, else with SPID's)? Asked at every tick's start;
    /// a controller that hands over to a fresh command changes its answer.
    fn tracks_operator_now(&self) -> bool {
        self.follows_operator()
    }
}

/// The controller `cfg` names, reading its own keys under `keys`; `src` is the
/// agent's envelope source, `rejections` where bad input is counted.
pub fn build(
    cfg: &AgentConfig,
    keys: &Keys,
    src: String,
    rejections: &Rejections,
) -> Box<dyn SpeedController> {
    match cfg.controller {
        ControllerKind::Naive => Box::new(naive::NaiveController),
        ControllerKind::Spid => Box::new(spid::SpidController),
        ControllerKind::Oracle => Box::new(oracle::OracleController::new(
            keys.sim_operator(&cfg.robot),
            rejections.clone(),
        )),
        ControllerKind::Predictor => Box::new(predictor::PredictorController::default()),
        ControllerKind::Ddpg => Box::new(ddpg::DdpgController::new(
            cfg,
            keys,
            src,
            rejections.clone(),
        )),
    }
}
