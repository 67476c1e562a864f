//! The learner's training loop, without I/O: rewarded transitions in, policy weights out.
//!
//! * [`Trainer::ingest`] stores each transition `Weighting::copies(v)` times (paper
//!   Algorithm 1, line 10; v = |speed at step k| in cm/s) and earns
//!   [`DdpgConfig::updates_per_transition`] update credits once `warmup_transitions`
//!   transitions are in.
//! * [`Trainer::train`] spends up to `max_updates` credits on [`Ddpg::update`].
//! * [`Trainer::due_policy`] hands out a new [`PolicyWeights`] every
//!   `publish_every_updates` updates; versions are 1, 2, 3, … strictly increasing, also
//!   across a checkpoint/resume.
//! * Per-episode average reward and average Q(s, a) (critic at ingest time) feed the
//!   paper's Fig. 5 and Fig. 6.

use crate::types::Ready;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use ward_rl::{Ddpg, DdpgConfig, PolicyWeights, ReplayBuffer, RlError, Transition, Weighting};

/// Learner settings around the hyperparameters ([`DdpgConfig`]): how it stores,
/// publishes and reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnerConfig {
    /// The observation layout the robots' states are in: stamped on every policy, and
    /// experience in another layout is not trained on.
    pub obs_layout: String,
    pub ddpg: DdpgConfig,
    /// Replay weighting (paper: Algorithm 1).
    pub weighting: Weighting,
    /// Replay capacity in stored copies.
    pub replay_capacity: usize,
    /// Publish a new policy version every this many updates.
    pub publish_every_updates: u64,
    /// Transitions to ingest before training starts.
    pub warmup_transitions: u64,
    /// Cap of the per-episode statistics table (oldest episodes dropped).
    pub max_episode_stats: usize,
}

impl LearnerConfig {
    /// Defaults around a DDPG config: Algorithm 1 weighting, its replay capacity, publish
    /// every 200 updates, warm-up = `ddpg.learning_starts`.
    pub fn new(obs_layout: &str, ddpg: DdpgConfig) -> Self {
        Self {
            obs_layout: obs_layout.to_string(),
            weighting: Weighting::Algorithm1,
            replay_capacity: ddpg.replay_capacity,
            publish_every_updates: 200,
            warmup_transitions: ddpg.learning_starts as u64,
            max_episode_stats: 10_000,
            ddpg,
        }
    }
    /// The paper's preset ([`DdpgConfig::paper`]) with the defaults of [`LearnerConfig::new`].
    pub fn paper(obs_layout: &str, state_dim: usize, action_dim: usize) -> Self {
        Self::new(obs_layout, DdpgConfig::paper(state_dim, action_dim))
    }
    fn validate(&self) -> Result<(), LearnerError> {
        let bad = |m: &str| Err(LearnerError::Config(m.into()));
        if self.obs_layout.is_empty() || self.obs_layout.len() > ward_proto::MAX_LAYOUT_NAME {
            return bad("obs_layout must name the observation layout (1 to 64 bytes)");
        }
        if self.replay_capacity == 0 {
            return bad("replay_capacity must be > 0");
        }
        if self.publish_every_updates == 0 {
            return bad("publish_every_updates must be > 0");
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LearnerError {
    #[error("invalid learner configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Rl(#[from] RlError),
}

/// What one [`Trainer::train`] call did (means over its updates; 0 when none ran).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainStats {
    pub updates: u64,
    pub critic_loss: f32,
    pub mean_q: f32,
    /// Mean actor loss (−Q(s, X(s))) over the updates that stepped the actor.
    pub actor_loss: Option<f32>,
}

/// Ingest counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct IngestStats {
    /// Transitions accepted (one per [`Ready`]).
    pub transitions: u64,
    /// Copies stored in the replay buffer (weighted).
    pub copies: u64,
    /// Rejected by the replay buffer (dimension, non-finite).
    pub rejected: u64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct EpisodeAcc {
    pub sum_r: f64,
    pub sum_q: f64,
    pub n: u64,
    /// Insertion order, for pruning the oldest.
    pub seq: u64,
}

/// DDPG + weighted replay + publication and statistics bookkeeping.
#[derive(Clone, Debug)]
pub struct Trainer {
    pub(crate) cfg: LearnerConfig,
    pub(crate) ddpg: Ddpg,
    pub(crate) replay: ReplayBuffer,
    pub(crate) ingest: IngestStats,
    /// Updates earned but not yet run.
    pub(crate) credit: f64,
    pub(crate) total_updates: u64,
    pub(crate) updates_since_publish: u64,
    /// Last published version (0: none yet).
    pub(crate) version: u64,
    pub(crate) episodes: BTreeMap<(String, u64), EpisodeAcc>,
    pub(crate) episode_seq: u64,
    /// Experience streams taken in, by envelope `src`: the next `seq` to accept.
    /// Saved with the checkpoint, so a resumed learner knows which batches it
    /// already holds and robots resend only the rest.
    pub streams: BTreeMap<String, u64>,
    /// Transitions ingested before the current warm-up began (not saved: a
    /// resumed learner has its replay buffer back and needs none).
    warmup_base: u64,
}

/// Why a saved run (checkpoint or seed) cannot go on in this learner.
pub fn layout_mismatch(saved: &str, configured: &str) -> String {
    if saved.is_empty() {
        format!("the saved run names no observation layout (written before layouts were named); this learner trains on `{configured}`: start it without the saved run")
    } else {
        format!("the saved run was trained on observation layout `{saved}`; this learner trains on `{configured}`")
    }
}

/// The replay buffer's seed, derived from the DDPG seed (same seed, same run).
fn replay_seed(seed: u64) -> u64 {
    seed ^ 0x5EED_5EED_0BAD_CAFE
}

impl Trainer {
    pub fn new(cfg: LearnerConfig) -> Result<Self, LearnerError> {
        cfg.validate()?;
        let ddpg = Ddpg::new(cfg.ddpg.clone())?;
        let replay = ReplayBuffer::new(
            cfg.ddpg.state_dim,
            cfg.ddpg.action_dim,
            cfg.replay_capacity,
            replay_seed(cfg.ddpg.seed),
        )?;
        Ok(Self::from_parts(cfg, ddpg, replay))
    }

    pub(crate) fn from_parts(cfg: LearnerConfig, ddpg: Ddpg, replay: ReplayBuffer) -> Self {
        Self {
            cfg,
            ddpg,
            replay,
            ingest: IngestStats::default(),
            credit: 0.0,
            total_updates: 0,
            updates_since_publish: 0,
            version: 0,
            episodes: BTreeMap::new(),
            episode_seq: 0,
            streams: BTreeMap::new(),
            warmup_base: 0,
        }
    }

    /// Collects `warmup_transitions` again before the next update: for a
    /// learner started from a seed, whose replay buffer starts empty.
    pub fn warm_up_again(&mut self) {
        self.warmup_base = self.ingest.transitions;
        self.credit = 0.0;
    }

    /// Takes this deployment's learner settings (warm-up, publication
    /// period, statistics cap) over a seed's, keeping the seed's networks and
    /// hyperparameters; fails if `cfg` is for another observation or action.
    pub fn adopt_settings(&mut self, cfg: &LearnerConfig) -> Result<(), LearnerError> {
        if self.cfg.obs_layout != cfg.obs_layout {
            return Err(LearnerError::Config(layout_mismatch(
                &self.cfg.obs_layout,
                &cfg.obs_layout,
            )));
        }
        let (have, want) = (&self.cfg.ddpg, &cfg.ddpg);
        if (have.state_dim, have.action_dim) != (want.state_dim, want.action_dim) {
            return Err(LearnerError::Config(format!(
                "the seed maps {} → {}, this learner is for {} → {}",
                have.state_dim, have.action_dim, want.state_dim, want.action_dim
            )));
        }
        cfg.validate()?;
        self.cfg.warmup_transitions = cfg.warmup_transitions;
        self.cfg.publish_every_updates = cfg.publish_every_updates;
        self.cfg.max_episode_stats = cfg.max_episode_stats;
        Ok(())
    }

    pub(crate) fn fresh_replay(cfg: &LearnerConfig) -> Result<ReplayBuffer, RlError> {
        ReplayBuffer::new(
            cfg.ddpg.state_dim,
            cfg.ddpg.action_dim,
            cfg.replay_capacity,
            replay_seed(cfg.ddpg.seed),
        )
    }

    pub fn config(&self) -> &LearnerConfig {
        &self.cfg
    }
    pub fn ddpg(&self) -> &Ddpg {
        &self.ddpg
    }
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }
    pub fn ingest_stats(&self) -> IngestStats {
        self.ingest
    }
    pub fn total_updates(&self) -> u64 {
        self.total_updates
    }
    /// Updates earned and not yet run.
    pub fn pending_updates(&self) -> u64 {
        self.credit.floor() as u64
    }
    /// Last published policy version (0 before the first).
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Store transitions (weighted); returns how many were accepted. Rejected ones are
    /// counted in [`IngestStats::rejected`] and logged.
    pub fn ingest(&mut self, ready: &[Ready]) -> usize {
        let mut accepted = 0;
        let (sd, ad) = (self.cfg.ddpg.state_dim, self.cfg.ddpg.action_dim);
        let mut sa = Vec::with_capacity(sd + ad);
        for x in ready {
            let t = Transition {
                s: &x.s,
                a: &x.a,
                r: x.r,
                s2: &x.s2,
                done: x.done,
            };
            match self.replay.push_weighted(t, self.cfg.weighting, x.v_cmps) {
                Ok(m) => {
                    accepted += 1;
                    self.ingest.transitions += 1;
                    self.ingest.copies += m as u64;
                    if self.ingest.transitions > self.warmup_base + self.cfg.warmup_transitions {
                        self.credit += self.cfg.ddpg.updates_per_transition as f64;
                    }
                    // Q(s, a) of the current critic (paper Fig. 6: average Q per episode).
                    sa.clear();
                    sa.extend_from_slice(&x.s);
                    sa.extend_from_slice(&x.a);
                    let mut q = [0.0f32];
                    let q = match self.ddpg.critics()[0].forward_one(&sa, &mut q) {
                        Ok(()) => q[0] as f64,
                        Err(_) => f64::NAN,
                    };
                    self.record_episode(&x.robot, x.episode, x.r as f64, q);
                }
                Err(e) => {
                    self.ingest.rejected += 1;
                    tracing::warn!(robot = %x.robot, episode = x.episode, index = x.index, error = %e, "transition rejected");
                }
            }
        }
        accepted
    }

    fn record_episode(&mut self, robot: &str, episode: u64, r: f64, q: f64) {
        let key = (robot.to_owned(), episode);
        if !self.episodes.contains_key(&key) {
            self.episode_seq += 1;
            self.episodes.insert(
                key.clone(),
                EpisodeAcc {
                    seq: self.episode_seq,
                    ..Default::default()
                },
            );
            while self.episodes.len() > self.cfg.max_episode_stats.max(1) {
                let oldest = self
                    .episodes
                    .iter()
                    .min_by_key(|(_, a)| a.seq)
                    .map(|(k, _)| k.clone());
                match oldest {
                    Some(k) => self.episodes.remove(&k),
                    None => break,
                };
            }
        }
        if let Some(acc) = self.episodes.get_mut(&key) {
            acc.sum_r += r;
            acc.sum_q += q;
            acc.n += 1;
        }
    }

    /// Run the earned updates, at most `max_updates`.
    pub fn train(&mut self, max_updates: u64) -> TrainStats {
        let n = (self.credit.floor() as u64).min(max_updates);
        let mut st = TrainStats::default();
        let (mut cl, mut mq, mut al, mut n_al) = (0.0f64, 0.0f64, 0.0f64, 0u64);
        for _ in 0..n {
            match self.ddpg.update(&mut self.replay) {
                Ok(u) => {
                    st.updates += 1;
                    cl += u.critic_loss as f64;
                    mq += u.mean_q as f64;
                    if let Some(a) = u.actor_loss {
                        al += a as f64;
                        n_al += 1;
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "DDPG update failed");
                    break;
                }
            }
        }
        self.credit -= st.updates as f64;
        self.total_updates += st.updates;
        self.updates_since_publish += st.updates;
        if st.updates > 0 {
            st.critic_loss = (cl / st.updates as f64) as f32;
            st.mean_q = (mq / st.updates as f64) as f32;
        }
        if n_al > 0 {
            st.actor_loss = Some((al / n_al as f64) as f32);
        }
        st
    }

    /// A new policy version if `publish_every_updates` updates ran since the last one.
    pub fn due_policy(&mut self) -> Option<PolicyWeights> {
        if self.updates_since_publish >= self.cfg.publish_every_updates {
            Some(self.publish_now())
        } else {
            None
        }
    }

    /// Publish the current actor as the next version now (e.g. on shutdown).
    pub fn publish_now(&mut self) -> PolicyWeights {
        self.version += 1;
        self.updates_since_publish = 0;
        self.ddpg.policy_weights(self.version, &self.cfg.obs_layout)
    }

    /// `w`'s weights again under the next version (robots only move forward:
    /// a rollback is published as a new version of the old weights).
    pub fn relabel(&mut self, w: &PolicyWeights) -> PolicyWeights {
        self.version += 1;
        let mut out = w.clone();
        out.version = self.version;
        out.checksum = out.compute_checksum();
        out
    }

    /// The current actor, labelled with the last published version (0 before the first);
    /// use [`Trainer::due_policy`] / [`Trainer::publish_now`] to deploy.
    pub fn policy(&self) -> PolicyWeights {
        self.ddpg.policy_weights(self.version, &self.cfg.obs_layout)
    }

    /// (episode, average reward, average Q, steps) per episode id, ascending; robots running
    /// the same episode id are pooled.
    pub fn episode_stats(&self) -> Vec<(u64, f64, f64, u64)> {
        let mut by_ep: BTreeMap<u64, (f64, f64, u64)> = BTreeMap::new();
        for ((_, ep), a) in &self.episodes {
            let e = by_ep.entry(*ep).or_default();
            e.0 += a.sum_r;
            e.1 += a.sum_q;
            e.2 += a.n;
        }
        by_ep
            .into_iter()
            .filter(|(_, v)| v.2 > 0)
            .map(|(ep, (r, q, n))| (ep, r / n as f64, q / n as f64, n))
            .collect()
    }

    /// Same, one row per (robot, episode).
    pub fn episode_stats_by_robot(&self) -> Vec<(String, u64, f64, f64, u64)> {
        self.episodes
            .iter()
            .filter(|(_, a)| a.n > 0)
            .map(|((r, ep), a)| {
                (
                    r.clone(),
                    *ep,
                    a.sum_r / a.n as f64,
                    a.sum_q / a.n as f64,
                    a.n,
                )
            })
            .collect()
    }
}
