//! `ward-learner`: the learner service's logic (SPEC §2–§4, §7), free of I/O.
//!
//! Robot agents stream [`Step`]s (what the actor saw and did every 0.5 s) and the operator
//! commands they received late ([`CommandSample`]). The [`RewardJoiner`] turns them into
//! rewarded transitions ([`Ready`]) once the late command for the step's consequence is
//! known; the [`Trainer`] stores them in the weighted replay buffer, runs DDPG updates and
//! hands out versioned [`ward_rl::PolicyWeights`]; [`checkpoint`] saves and resumes it all.
//! [`rollout`] stages each new version over a fleet (a canary first). [`task`] puts them
//! on the bus; the other modules touch no network.

pub mod checkpoint;
pub mod reward;
pub mod rollout;
pub mod task;
pub mod trainer;
pub mod types;

pub use checkpoint::{load, save, save_with, CheckpointError, SaveOptions};
pub use reward::{reward, JoinerConfig, JoinerStats, RewardConfig, RewardJoiner};
pub use rollout::{Rollout, RolloutConfig, RolloutEvent};
pub use task::{LearnerTask, LearnerTaskConfig};
pub use trainer::{IngestStats, LearnerConfig, LearnerError, TrainStats, Trainer};
pub use types::{CommandSample, Ready, Step};
