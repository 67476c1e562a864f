//! The learned controller shipped in the binary (`services/ward/policy/`):
//! the policy the robot starts from and the learner's seed, from one
//! documented training run on the busy ward, with the manifest that names
//! the run and checks the files.

use std::sync::Arc;

use anyhow::Context;
use serde::Deserialize;
use ward_proto::{PolicyUpdate, TrainingStats};
use ward_rl::PolicyWeights;

const POLICY_JSON: &[u8] = include_bytes!("../policy/busy.policy.json");
const LEARNER_SEED: &[u8] = include_bytes!("../policy/busy.learner-seed");
const MANIFEST: &str = include_str!("../policy/manifest.toml");

/// `policy/manifest.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The world it was trained in (and the only one it is used for).
    pub scenario: String,
    pub train_seed: u64,
    pub episodes: u32,
    pub version: u64,
    /// The observation layout the policy was trained on.
    pub obs_layout: String,
    /// The command that made both files.
    pub command: String,
    pub policy_sha256: String,
    pub learner_seed_sha256: String,
    /// The actor's input for the probe observation of the shipped-policy
    /// test, as it was when the policy was trained.
    pub observation_probe: Vec<f32>,
}

pub fn manifest() -> anyhow::Result<Manifest> {
    toml::from_str(MANIFEST).context("shipped policy manifest")
}

/// The shipped files, as built into the binary.
pub fn files() -> (&'static [u8], &'static [u8]) {
    (POLICY_JSON, LEARNER_SEED)
}

/// The shipped policy, checked like a received one (layout, checksum, finite, shape).
pub fn policy() -> anyhow::Result<PolicyUpdate> {
    let w: PolicyWeights = serde_json::from_slice(POLICY_JSON).context("shipped policy")?;
    anyhow::ensure!(
        w.obs_layout == ward_robot_agent::ddpg::OBS_LAYOUT,
        "shipped policy was trained on observation layout `{}`, the robot reads `{}`: train it again (services/ward/policy/README.md)",
        w.obs_layout,
        ward_robot_agent::ddpg::OBS_LAYOUT
    );
    w.validate().context("shipped policy")?;
    let m = w.to_mlp().context("shipped policy")?;
    anyhow::ensure!(
        m.input_dim() == ward_robot_agent::ddpg::STATE_DIM
            && m.output_dim() == ward_robot_agent::ddpg::ACTION_DIM,
        "shipped policy maps {} → {}, the robot needs {} → {}",
        m.input_dim(),
        m.output_dim(),
        ward_robot_agent::ddpg::STATE_DIM,
        ward_robot_agent::ddpg::ACTION_DIM
    );
    Ok(w.to_update(TrainingStats::default()))
}

/// The learner's seed checkpoint bytes.
pub fn learner_seed() -> Arc<[u8]> {
    Arc::from(LEARNER_SEED)
}

/// The shipped policy and learner seed for `scenario`, if one was trained there.
pub fn for_scenario(scenario: &str) -> anyhow::Result<Option<(PolicyUpdate, Arc<[u8]>)>> {
    if manifest()?.scenario != scenario {
        return Ok(None);
    }
    Ok(Some((policy()?, learner_seed())))
}
