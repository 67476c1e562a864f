//! [`AgentConfig`]: everything a robot agent is started with. Each default
//! is documented where the setting's own type lives (gains, safety, pursuit,
//! drive model); the agent-level ones here.

use ward_proto::{ControllerKind, Id, PolicyUpdate, PublicKey, SealKey};

use crate::controllers::ddpg::Explore;
use crate::drive_model::DriveModel;
use crate::perception::PerceptionConfig;
use crate::pursuit::PurePursuit;
use crate::safety::SafetyConfig;
use crate::separation::SeparationConfig;
use crate::spid::SpidGains;

#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub site: Id,
    pub robot: Id,
    pub controller: ControllerKind,
    /// Gains of the `spid` controller (tuned by `ward tune-spid` on the eval metric).
    pub spid: SpidGains,
    /// Gains of the speed tracker under `naive` and `oracle`, whose reference is
    /// the operator's command itself: tuned for tracking, not for the plan.
    pub tracker: SpidGains,
    pub safety: SafetyConfig,
    /// What the depth camera's frames are made into ([`crate::perception`]).
    pub perception: PerceptionConfig,
    /// Whether the people the camera tracks cap the speed ([`crate::separation`]).
    pub separation: SeparationConfig,
    /// One of a fleet: keep the fleet's traffic rule with the other robots
    /// reported on `hw/fleet` ([`crate::fleet`]).
    pub fleet: bool,
    pub pursuit: PurePursuit,
    pub model: DriveModel,
    /// Yaw-rate loop gain (duty per rad/s of error) on top of the feed-forward.
    pub yaw_kp: f64,
    /// Turn-in-place yaw rate at the ends of the route, rad/s.
    pub turn_rate_radps: f64,
    /// `ddpg`: where the last good policy is kept across restarts.
    pub policy_store: Option<std::path::PathBuf>,
    /// `ddpg`: explore around the actor (training).
    pub explore: Option<Explore>,
    /// `ddpg`: stream experience to the learner, one batch per this many RL steps.
    pub experience_every_steps: usize,
    /// `ddpg`: a policy to start with (checked like any received one).
    pub initial_policy: Option<PolicyUpdate>,
    /// `ddpg`: folder where experience batches wait until the learner has
    /// checkpointed them (survives a restart of the agent); none: in memory only.
    pub experience_spool: Option<std::path::PathBuf>,
    /// `ddpg`: what the controller identifies of this operator from the late commands.
    pub operator: OperatorModel,
    /// Operator keys whose seal releases the E-stop and changes the mode
    /// ([`crate::authority`]); none: the robot can be stopped but not released.
    pub trusted_operators: Vec<PublicKey>,
    /// Where the E-stop latch is kept across restarts; none: in memory only.
    pub estop_store: Option<std::path::PathBuf>,
    /// `ddpg`: learner keys whose seal a policy from the bus must carry; none:
    /// only the policy it starts with drives.
    pub trusted_learners: Vec<PublicKey>,
    /// `ddpg`: the robot's key, sealing its experience batches; none: unsealed
    /// (a learner that pins robot keys refuses them).
    pub robot_key: Option<SealKey>,
}

/// The parts of the operator model (identified online from the late commands)
/// the `ddpg` controller drives with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OperatorModel {
    /// The gain scales the plan times this operator's pace
    /// ([`crate::operator_pace`]); off: the plan itself.
    pub pace: bool,
    /// Once a departure has been seen, later departures rise as this operator
    /// leaves a standstill ([`crate::operator_start`]), unless exploring; off:
    /// at the policy's gain.
    pub start: bool,
    /// The base follows the plan as this operator's hand does, late and at
    /// their own ramps ([`crate::operator_hand`]), once the late commands show
    /// it; off: the paced plan as it is.
    #[serde(default = "yes")]
    pub hand: bool,
    /// Once the late commands show how this operator slows for people, the
    /// camera's people ahead cap the speed the same way
    /// ([`crate::operator_people`]), unless exploring.
    #[serde(default = "yes")]
    pub people: bool,
}

fn yes() -> bool {
    true
}

impl Default for OperatorModel {
    fn default() -> Self {
        OperatorModel {
            pace: true,
            start: true,
            hand: true,
            people: true,
        }
    }
}

impl AgentConfig {
    pub fn new(site: Id, robot: Id, controller: ControllerKind) -> Self {
        AgentConfig {
            site,
            robot,
            controller,
            spid: SpidGains::default(),
            tracker: SpidGains::default(),
            safety: SafetyConfig::default(),
            perception: PerceptionConfig::default(),
            separation: SeparationConfig::default(),
            fleet: false,
            pursuit: PurePursuit::default(),
            model: DriveModel::default(),
            yaw_kp: 0.05,
            turn_rate_radps: 0.8,
            policy_store: None,
            explore: None,
            experience_every_steps: 10,
            initial_policy: None,
            experience_spool: None,
            operator: OperatorModel::default(),
            trusted_operators: Vec::new(),
            estop_store: None,
            trusted_learners: Vec::new(),
            robot_key: None,
        }
    }
}
