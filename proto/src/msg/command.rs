//! Operator → robot: commands, the E-stop, and the robot's acknowledgement.

use serde::{Deserialize, Serialize};

use super::*;
use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};
use crate::seal::{sealed_in_field, Seal};

sealed_in_field!(OperatorCommand, EStop);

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
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        match self {
            Action::Speed { v_mps } => check::range("v_mps", *v_mps, 0.0, MAX_SPEED_MPS),
            _ => Ok(()),
        }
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
    /// An operator's seal: required on a mode change (it gives motion
    /// authority to someone), absent on speed commands, stops and goals.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seal: Option<Seal>,
}

impl Message for OperatorCommand {
    const KIND: &'static str = "operator_command";
    fn validate(&self) -> Result<(), Invalid> {
        check::len("operator", self.operator.len(), MAX_TEXT)?;
        check::range("issued_at_s", self.issued_at_s, 0.0, MAX_TIME_S)?;
        if let Some(s) = &self.seal {
            s.validate()?;
        }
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
/// An engage overrides every controller from the first control tick after it
/// arrives, whoever sent it, and latches; only a sealed release frees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EStop {
    pub robot: Id,
    /// true engages, false releases.
    pub engaged: bool,
    pub operator: String,
    pub issued_at_s: f64,
    pub reason: String,
    /// An operator's seal: required on a release, ignored on an engage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seal: Option<Seal>,
}

impl Message for EStop {
    const KIND: &'static str = "estop";
    fn validate(&self) -> Result<(), Invalid> {
        check::len("operator", self.operator.len(), MAX_TEXT)?;
        check::len("reason", self.reason.len(), MAX_TEXT)?;
        if let Some(s) = &self.seal {
            s.validate()?;
        }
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
