//! [`DdpgConfig`]: every hyperparameter of the learner in one place, each with its source
//! (the paper's Table 1 and §3, TD3, Schaul et al.'s prioritised replay, or "our choice"),
//! and its presets: the paper's, TD3's changes on top, and the Pendulum sanity run.
//!
//! Actions are normalised to [−1, 1]; [`DdpgConfig::action_scale`] maps the paper's
//! exploration variance σ²₀ = 40 (cm/s)² onto that range.

use crate::adam::AdamConfig;
use crate::exploration::NoiseSchedule;
use crate::priority::PriorityConfig;
use crate::RlError;
use serde::{Deserialize, Serialize};

/// The paper's initial exploration variance σ²₀ (Table 1), in paper units (cm/s)².
pub const PAPER_SIGMA2_0: f32 = 40.0;
/// The paper's per-step decay ξ of the exploration std (Table 1; eq. 9).
pub const PAPER_NOISE_DECAY: f64 = 0.9996;
/// Gradient updates per received transition, the learner's default. The paper gives
/// none: the robot's experience is slow to come (two RL steps a second) and updates are
/// cheap, so the learner reuses each transition several times (BENCHMARKS.md gives the
/// comparison this value came from).
pub const UPDATES_PER_TRANSITION: f32 = 8.0;
/// Initial std of the exploration in the first seconds after a standstill, normalised
/// units (one σ: gain 1 ± 0.4). Our choice, not the paper's: see [`DdpgConfig::start_noise`].
pub const START_SIGMA0: f64 = 0.4;
/// Its decay per start-phase step: ~6 such steps a departure, so σ halves every ~23
/// departures and is ≈ 0.07 after 60 training episodes.
pub const START_NOISE_DECAY: f64 = 0.995;

/// Every hyperparameter of the learner, with its source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DdpgConfig {
    /// State dimension (robot agent: speed, accel, planned speeds, ranges, IoT; SPEC §3).
    pub state_dim: usize,
    /// Action dimension (robot agent: 1, a gain on the planned speed).
    pub action_dim: usize,
    /// Actor X hidden widths, ReLU; tanh output (paper §3, Fig. 2: 2 × 40).
    pub actor_hidden: Vec<usize>,
    /// Critic Q(s, a) hidden widths, ReLU; linear output (paper §3: 2 × 60).
    pub critic_hidden: Vec<usize>,
    /// Discount Υ (Table 1: 0.85; eq. 1, 4).
    pub gamma: f32,
    /// Soft-assign rate ε of the targets (Table 1: 0.007; eq. 7).
    pub soft_update_eps: f32,
    /// Actor learning rate τ (eq. 6). Not given by the paper: our choice.
    pub actor_lr: f32,
    /// Critic learning rate τ (eq. 5). Not given by the paper: our choice.
    pub critic_lr: f32,
    /// Minibatch size. Not given by the paper: our choice.
    pub batch_size: usize,
    /// Replay capacity (transitions, counting weighted copies). Not given: our choice.
    pub replay_capacity: usize,
    /// Environment steps before learning starts. Our choice. The pendulum loop acts
    /// uniformly at random meanwhile; the robot agent drives SPID (action 0, no noise) until
    /// the learner's first policy arrives.
    pub learning_starts: usize,
    /// Gradient updates per received transition (the replay ratio). Not given by the
    /// paper: [`UPDATES_PER_TRANSITION`].
    pub updates_per_transition: f32,
    /// Paper units (cm/s) per normalised action unit: maps σ²₀ = 40 onto [−1, 1].
    pub action_scale: f32,
    /// Exploration, normalised units: σ₀ = √σ²₀ / action_scale (Table 1, eq. 8), decay
    /// ξ = 0.9996 per environment step (Table 1, eq. 9), floor σ_min = 0 (the paper has none).
    pub noise: NoiseSchedule,
    /// Exploration in the first seconds after the robot leaves a standstill (the robot
    /// agent says how long), instead of [`DdpgConfig::noise`]; `None`: `noise` there too.
    /// Our choice, not the paper's. The paper finds the errors in the start and stop
    /// phases and replays low-speed transitions more (Algorithm 1); this explores them
    /// more. Around gain 1 with the paper's σ₀ the start's reward is flat in the action
    /// (any gain above ≈ 0.83 accelerates at the robot's limit), so the critic only sees
    /// the slope towards the operator's soft start where the noise reaches far below it.
    #[serde(default)]
    pub start_noise: Option<NoiseSchedule>,
    /// TD3: two critics, targets use min(Q'₁, Q'₂).
    pub twin_critics: bool,
    /// TD3: target policy smoothing a' = clip(X'(s') + clip(N(0, σ_t), ±c), ±1).
    pub target_smoothing: bool,
    /// TD3 smoothing std σ_t (normalised units).
    pub target_noise_sigma: f32,
    /// TD3 smoothing clip c (normalised units).
    pub target_noise_clip: f32,
    /// TD3: actor and target updates every `policy_delay` critic steps (1 = DDPG).
    pub policy_delay: usize,
    /// Adam β₁, β₂, ε (Kingma & Ba defaults).
    pub adam_beta1: f32,
    pub adam_beta2: f32,
    pub adam_eps: f32,
    /// Actor output layer drawn from U(±limit) instead of Glorot, so the untrained actor
    /// outputs ≈ 0 (Lillicrap et al. 2016, §7: 3·10⁻³). `None`: Glorot like every layer.
    #[serde(default)]
    pub actor_out_init: Option<f32>,
    /// Prioritised replay (Schaul et al. 2016) instead of uniform sampling. Not the
    /// paper's: `None` in its preset.
    #[serde(default)]
    pub priority: Option<PriorityConfig>,
    /// Seed of every random choice (init, exploration, smoothing): same seed, same run.
    pub seed: u64,
}

impl DdpgConfig {
    /// The paper's configuration (Table 1 + §3 sizes). `action_scale` defaults to 100 cm/s
    /// per normalised unit (action 1 ≙ 1 m/s), so σ₀ = √40 / 100 ≈ 0.063.
    pub fn paper(state_dim: usize, action_dim: usize) -> Self {
        let action_scale = 100.0;
        Self {
            state_dim,
            action_dim,
            actor_hidden: vec![40, 40],
            critic_hidden: vec![60, 60],
            gamma: 0.85,
            soft_update_eps: 0.007,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            batch_size: 64,
            replay_capacity: 100_000,
            learning_starts: 1_000,
            updates_per_transition: UPDATES_PER_TRANSITION,
            action_scale,
            noise: NoiseSchedule {
                sigma0: paper_sigma0(action_scale),
                decay: PAPER_NOISE_DECAY,
                sigma_min: 0.0,
            },
            start_noise: Some(NoiseSchedule {
                sigma0: START_SIGMA0,
                decay: START_NOISE_DECAY,
                sigma_min: 0.0,
            }),
            twin_critics: false,
            target_smoothing: false,
            target_noise_sigma: 0.2,
            target_noise_clip: 0.5,
            policy_delay: 1,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            actor_out_init: Some(3e-3),
            priority: None,
            seed: 0,
        }
    }

    /// Same as [`DdpgConfig::paper`] with a different action scale (σ₀ recomputed).
    pub fn with_action_scale(mut self, action_scale: f32) -> Self {
        self.action_scale = action_scale;
        self.noise.sigma0 = paper_sigma0(action_scale);
        self
    }

    /// TD3's three changes on top of DDPG: twin critics, target smoothing, delayed actor.
    pub fn with_td3(mut self) -> Self {
        self.twin_critics = true;
        self.target_smoothing = true;
        self.policy_delay = 2;
        self
    }

    /// Pendulum-v1 sanity config (not the paper's: γ 0.85 is for the robot's short
    /// control horizon). Paper net sizes (40/60), γ 0.99, lr 1e-3, batch 128, one update
    /// per step, constant σ = 0.1 (of max torque), ε = 0.005, 1,000 random warm-up steps;
    /// TD3 twin critics + smoothing + delay 2, because plain DDPG's overestimation makes
    /// it noisier from seed to seed.
    pub fn pendulum() -> Self {
        Self {
            gamma: 0.99,
            soft_update_eps: 0.005,
            batch_size: 128,
            replay_capacity: 100_000,
            learning_starts: 1_000,
            updates_per_transition: 1.0,
            action_scale: 1.0,
            noise: NoiseSchedule {
                sigma0: 0.1,
                decay: 1.0,
                sigma_min: 0.0,
            },
            start_noise: None,
            twin_critics: true,
            target_smoothing: true,
            policy_delay: 2,
            actor_out_init: None,
            ..Self::paper(3, 1)
        }
    }

    pub(crate) fn validate(&self) -> Result<(), RlError> {
        let bad = |m: &str| Err(RlError::Config(m.into()));
        if self.state_dim == 0 || self.action_dim == 0 {
            return bad("state_dim and action_dim must be > 0");
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.soft_update_eps) {
            return bad("gamma and soft_update_eps must be in [0, 1]");
        }
        if self.batch_size == 0 || self.policy_delay == 0 {
            return bad("batch_size and policy_delay must be > 0");
        }
        let pos = [self.actor_lr, self.critic_lr, self.action_scale];
        if pos.iter().any(|x| !x.is_finite() || *x <= 0.0) {
            return bad("learning rates and action_scale must be > 0");
        }
        for n in std::iter::once(&self.noise).chain(&self.start_noise) {
            let ok = n.decay.is_finite() && n.decay > 0.0 && n.sigma0 >= 0.0 && n.sigma_min >= 0.0;
            if !(ok && n.sigma0.is_finite() && n.sigma_min.is_finite()) {
                return bad("noise decay must be > 0, sigma0 and sigma_min finite and ≥ 0");
            }
        }
        if !self.updates_per_transition.is_finite() || self.updates_per_transition < 0.0 {
            return bad("updates_per_transition must be finite and ≥ 0");
        }
        Ok(())
    }

    pub(crate) fn adam(&self, lr: f32) -> AdamConfig {
        AdamConfig {
            lr,
            beta1: self.adam_beta1,
            beta2: self.adam_beta2,
            eps: self.adam_eps,
        }
    }
}

/// σ₀ in normalised units for `action_scale` paper units per unit: √σ²₀ / action_scale.
fn paper_sigma0(action_scale: f32) -> f64 {
    f64::from(PAPER_SIGMA2_0).sqrt() / f64::from(action_scale)
}
