//! Robot agent ↔ learner: experience, its acknowledgement, and policies.

use serde::{Deserialize, Serialize};

use super::*;
use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};
use crate::seal::{sealed_in_field, Seal};

sealed_in_field!(ExperienceBatch, PolicyUpdate);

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
    /// The robot's seal, tied to the envelope's `src` and `seq`
    /// ([`experience_bound`]): a learner that pins robot keys takes no other.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seal: Option<Seal>,
}

/// What an experience batch's seal is tied to: its stream and number, so a
/// sealed batch replayed under another number is refused.
pub fn experience_bound(src: &str, seq: u64) -> String {
    format!("{src}#{seq}")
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
        if let Some(s) = &self.seal {
            s.validate()?;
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
    /// `ward-obs-v2`); a robot refuses weights for a layout other than its own. Empty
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
    /// The robots this version is for (a staged rollout: the canary first,
    /// then the rest); empty: every robot. Under the seal like the rest.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub to: Vec<Id>,
    /// The learner's seal: robots take a policy from the bus only when a
    /// learner key they pin has sealed it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seal: Option<Seal>,
}

impl Message for PolicyUpdate {
    const KIND: &'static str = "policy_update";
    const MAX_BYTES: usize = 1024 * 1024;
    fn validate(&self) -> Result<(), Invalid> {
        check::len("obs_layout", self.obs_layout.len(), MAX_LAYOUT_NAME)?;
        check::len("to", self.to.len(), MAX_FLEET)?;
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
        if let Some(s) = &self.seal {
            s.validate()?;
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

/// A step of a staged rollout (the learner's `rollout` module says when each is taken).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RolloutStepKind {
    /// The version went to the canary alone.
    Offered,
    /// The canary reported driving it: its watch began.
    InUse,
    /// The canary's telemetry had a gap: the watch starts over.
    WatchRestarted,
    /// The canary drove it through the watch: it went to the rest of the fleet.
    Promoted,
    /// The canary regressed or stalled on it: back to the fleet's weights, never offered again.
    RolledBack,
}

impl RolloutStepKind {
    pub fn as_str(self) -> &'static str {
        match self {
            RolloutStepKind::Offered => "offered",
            RolloutStepKind::InUse => "in_use",
            RolloutStepKind::WatchRestarted => "watch_restarted",
            RolloutStepKind::Promoted => "promoted",
            RolloutStepKind::RolledBack => "rolled_back",
        }
    }
}

/// Longest [`RolloutStep::detail`], bytes.
pub const MAX_ROLLOUT_DETAIL: usize = 256;

/// Learner → dashboards and the audit trail, on `learner/rollout`: one step of
/// a staged rollout, with where the rollout stands after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutStep {
    /// When the learner took the step (Ward clock, the canary's telemetry time), s.
    pub t_s: f64,
    /// The version the step is about.
    pub version: u64,
    pub canary: Id,
    pub step: RolloutStepKind,
    /// Why, in words (the errors compared, the stall, the gap).
    pub detail: String,
    /// The version every robot drives once the learner has acted on the step.
    pub fleet_version: Option<u64>,
    /// The version on trial at the canary once the learner has acted on the step.
    pub candidate: Option<u64>,
}

impl Message for RolloutStep {
    const KIND: &'static str = "rollout_step";
    fn validate(&self) -> Result<(), Invalid> {
        check::finite("t_s", self.t_s)?;
        check::len("detail", self.detail.len(), MAX_ROLLOUT_DETAIL)?;
        Ok(())
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::LearnerRollout => Ok(()),
            other => Err(format!("{other:?} is not the rollout key")),
        }
    }
}
