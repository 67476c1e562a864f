//! The flags of the simulation studies (`eval`, `train`, `tune-spid`) and
//! the files they read: policies, SPID gains, scenarios.

use std::sync::Arc;

use anyhow::Context;
use clap::Args;
use ward_proto::ControllerKind;
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::DelayProfile;

#[derive(Args)]
pub(crate) struct EvalArgs {
    /// World scenario: a shipped one (busy, paper) or a TOML file (sim/scenarios/README.md).
    #[arg(long, default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    pub(crate) scenario: String,
    /// Trials (default: the scenario's `trial.trials`).
    #[arg(long)]
    pub(crate) trials: Option<usize>,
    /// Delay profile of uplink and downlink (see `ward up --help`).
    #[arg(long, default_value = "30")]
    pub(crate) delay: DelayProfile,
    /// The delay `ddpg` is trained at with `--train-episodes` (default: the
    /// mix of delays one policy is trained on to serve them all).
    #[arg(long, default_value = ward::train::TRAIN_DELAY_MIX)]
    pub(crate) train_delay: DelayProfile,
    /// Instead of one delay: every controller at each of these constant
    /// delays (s), on the same seeds; `ddpg` is trained once before, at
    /// `--train-delay`.
    #[arg(long, value_delimiter = ',')]
    pub(crate) delay_sweep: Vec<f64>,
    /// Comma-separated controllers.
    #[arg(long, value_delimiter = ',', default_value = "naive,spid,oracle")]
    pub(crate) controllers: Vec<ControllerKind>,
    /// Simulated length of each trial (default: the scenario's `trial.duration_s`).
    #[arg(long)]
    pub(crate) duration_s: Option<f64>,
    /// First seed; trial i uses seed + i.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub(crate) json: bool,
    /// Also write the JSON report to this file (the table still goes to stdout).
    #[arg(long)]
    pub(crate) json_out: Option<std::path::PathBuf>,
    #[arg(long)]
    pub(crate) spid_gains: Option<std::path::PathBuf>,
    /// Write every trial's trace as CSV into this folder.
    #[arg(long)]
    pub(crate) trace_dir: Option<std::path::PathBuf>,
    /// Keep clear of people: walking pace within 1 m of a person the camera tracks
    /// ahead, and a stop 0.25 m short of one in the way (`SafetyConfig::ssm_*`).
    #[arg(long)]
    pub(crate) separation: bool,
    /// Robots in the ward (default: the scenario's `[fleet] robots`, 1 unless it says);
    /// they start `[fleet] start_gap_m` apart along the route, each with its own
    /// operator, and the report gives each robot's figures and the fleet's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=50))]
    pub(crate) robots: Option<u32>,
    /// Train `ddpg` online in the loop for this many episodes (mission legs)
    /// before evaluating it (learner and robot agent as deployed, exploring).
    #[arg(long)]
    pub(crate) train_episodes: Option<u32>,
    /// Training worlds: `ddpg` is trained once per seed, each policy evaluated
    /// on every trial, and reported as the mean (and min-max) over them.
    #[arg(long, value_delimiter = ',', default_values_t = ward::train::TRAIN_SEEDS)]
    pub(crate) train_seeds: Vec<u64>,
    #[command(flatten)]
    pub(crate) learner: LearnerArgs,
    /// Table 2: also train with plain replay and evaluate it as `ddpg-plain`.
    #[arg(long)]
    pub(crate) replay_study: bool,
    /// Noise-decay study: train once per ξ, e.g. `0.999,0.9996,0.9999,0.99999`.
    #[arg(long, value_delimiter = ',')]
    pub(crate) noise_study: Vec<f64>,
    /// Write the paper's figures (SVG + PNG) into this folder.
    #[arg(long)]
    pub(crate) plots_dir: Option<std::path::PathBuf>,
    /// Evaluate `ddpg` with this policy file (from `ward train --policy-out`).
    #[arg(long)]
    pub(crate) policy: Option<std::path::PathBuf>,
}

#[derive(Args)]
pub(crate) struct TrainArgs {
    /// World scenario: a shipped one (busy, paper) or a TOML file.
    #[arg(long, default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    pub(crate) scenario: String,
    /// Training episodes (mission legs, ~2 min simulated each).
    #[arg(long, default_value_t = 60)]
    pub(crate) episodes: u32,
    /// The delay trained at (default: the mix of delays, `ward eval --train-delay`'s).
    #[arg(long, default_value = ward::train::TRAIN_DELAY_MIX)]
    pub(crate) delay: DelayProfile,
    #[arg(long, default_value_t = ward::train::TRAIN_SEED)]
    pub(crate) seed: u64,
    /// Per-RL-step decay ξ of the exploration std (paper: 0.9996).
    #[arg(long, default_value_t = ward_rl::ddpg::PAPER_NOISE_DECAY)]
    pub(crate) noise_decay: f64,
    #[command(flatten)]
    pub(crate) learner: LearnerArgs,
    /// Replay weighting: algorithm1, eq10 or none.
    #[arg(long, default_value = "algorithm1", value_parser = parse_weighting)]
    pub(crate) weighting: ward_rl::Weighting,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub(crate) json: bool,
    /// Write the last published policy (JSON, checksummed) here.
    #[arg(long)]
    pub(crate) policy_out: Option<std::path::PathBuf>,
    /// Write the learner's seed checkpoint here (its networks and counters,
    /// no replay): a learner started from it trains on from them. The run
    /// then ends with one more publication, the actor as training left it,
    /// which is what `--policy-out` writes, so the two hold the same actor.
    #[arg(long)]
    pub(crate) learner_out: Option<std::path::PathBuf>,
    #[arg(long)]
    pub(crate) spid_gains: Option<std::path::PathBuf>,
}

/// The learner's settings `ward eval` (for its training) and `ward train` share.
#[derive(clap::Args, Debug)]
pub(crate) struct LearnerArgs {
    /// Gradient updates per transition while training.
    #[arg(long, default_value_t = ward_rl::ddpg::UPDATES_PER_TRANSITION)]
    pub(crate) updates_per_transition: f32,
    /// Initial exploration std σ₀ in action units (paper: √40/100 ≈ 0.063).
    #[arg(long)]
    pub(crate) sigma0: Option<f64>,
    /// Initial exploration std in the start phase after each departure, action units
    /// (default 0.4; 0: the main schedule there too, as the paper).
    #[arg(long)]
    pub(crate) start_sigma0: Option<f64>,
    /// Prioritised replay (Schaul et al. 2016: α 0.6, β 0.4 → 1) instead of uniform.
    #[arg(long)]
    pub(crate) per: bool,
    /// TD3 options on top of DDPG (twin critics, target smoothing, delayed actor).
    #[arg(long)]
    pub(crate) td3: bool,
    /// One critic, as the paper (default: twin critics, TD3's clipped double Q).
    #[arg(long)]
    pub(crate) single_critic: bool,
    /// The gain scales the plan itself (default: the plan times the operator's pace,
    /// identified from the late commands and the robot's own log of the plan).
    #[arg(long)]
    pub(crate) no_operator_pace: bool,
    /// Departures rise at the policy's gain (default: once the late commands have
    /// shown a departure, later ones rise at this operator's rate off the mark).
    #[arg(long)]
    pub(crate) no_operator_start: bool,
    /// The base is the paced plan as it is (default: as this operator's hand follows
    /// it, late and at their own ramps, once the late commands show that).
    #[arg(long)]
    pub(crate) no_operator_hand: bool,
    /// No cap for people (default: once the late commands show how this operator
    /// slows for people, the camera's people ahead cap the policy's speed the same way).
    #[arg(long)]
    pub(crate) no_operator_people: bool,
}

impl LearnerArgs {
    /// The operator model these flags leave on.
    pub(crate) fn operator(&self) -> ward_robot_agent::config::OperatorModel {
        ward_robot_agent::config::OperatorModel {
            pace: !self.no_operator_pace,
            start: !self.no_operator_start,
            hand: !self.no_operator_hand,
            people: !self.no_operator_people,
        }
    }

    /// Sets these on a training run, the same way for both commands.
    pub(crate) fn apply(&self, t: &mut ward::train::TrainConfig) {
        let d = &mut t.learner.ddpg;
        d.updates_per_transition = self.updates_per_transition;
        if let Some(s0) = self.sigma0 {
            d.noise.sigma0 = s0;
        }
        match self.start_sigma0 {
            Some(s0) if s0 <= 0.0 => d.start_noise = None,
            Some(s0) => {
                let n = d.start_noise.get_or_insert(ward_rl::NoiseSchedule {
                    sigma0: s0,
                    decay: ward_rl::config::START_NOISE_DECAY,
                    sigma_min: 0.0,
                });
                n.sigma0 = s0;
            }
            None => {}
        }
        if self.per {
            d.priority = Some(Default::default());
        }
        if self.td3 {
            *d = d.clone().with_td3();
        }
        if self.single_critic {
            d.twin_critics = false;
        }
        t.operator = self.operator();
    }
}

/// A policy file (`PolicyWeights` JSON), checked like a received policy.
pub(crate) fn load_policy(path: &std::path::Path) -> anyhow::Result<ward_proto::PolicyUpdate> {
    let text = std::fs::read(path).with_context(|| format!("read {}", path.display()))?;
    let w: ward_rl::PolicyWeights =
        serde_json::from_slice(&text).with_context(|| format!("parse {}", path.display()))?;
    w.validate()
        .with_context(|| format!("check {}", path.display()))?;
    Ok(w.to_update(ward_proto::TrainingStats::default()))
}

pub(crate) fn parse_weighting(s: &str) -> Result<ward_rl::Weighting, String> {
    match s.to_ascii_lowercase().as_str() {
        "algorithm1" | "alg1" | "weighted" => Ok(ward_rl::Weighting::Algorithm1),
        "eq10" => Ok(ward_rl::Weighting::Eq10),
        "none" | "plain" => Ok(ward_rl::Weighting::None),
        _ => Err(format!("unknown weighting {s:?}: algorithm1, eq10 or none")),
    }
}

#[derive(Args)]
pub(crate) struct TuneArgs {
    /// World scenario to tune on (its training seeds 1001..).
    #[arg(long, default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    pub(crate) scenario: String,
    /// Training seeds (1001, 1002, ...).
    #[arg(long, default_value_t = 6)]
    pub(crate) seeds: usize,
    #[arg(long, default_value_t = 600.0)]
    pub(crate) duration_s: f64,
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// Where to write the winning gains (default: the shipped file of that
    /// scenario, `services/robot-agent/spid_gains[_NAME].toml`).
    #[arg(long)]
    pub(crate) out: Option<std::path::PathBuf>,
}

pub(crate) fn threads(n: Option<usize>) -> usize {
    n.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()))
}

/// SPID's gains: from `path`, else those tuned for the scenario, else the busy ward's.
pub(crate) fn spid_gains(
    path: &Option<std::path::PathBuf>,
    world: &WorldScenario,
) -> anyhow::Result<ward_robot_agent::spid::SpidGains> {
    match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("read {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("parse SPID gains {}", p.display()))
        }
        None => Ok(match ward_robot_agent::tuned_spid_gains_for(&world.name) {
            Some(g) => g,
            None => {
                tracing::info!(
                    scenario = world.name,
                    "no SPID gains tuned for this scenario: the busy ward's (`ward tune-spid --scenario ...` tunes them)"
                );
                ward_robot_agent::tuned_spid_gains()
            }
        }),
    }
}

pub(crate) fn load_world(name_or_path: &str) -> anyhow::Result<Arc<WorldScenario>> {
    Ok(WorldScenario::load(name_or_path)?)
}
