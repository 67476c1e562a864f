//! [`LearnerTask`]: the learner service on the bus. It consumes every robot's
//! `experience` stream, joins steps with the late operator commands into
//! rewarded transitions, trains, publishes versioned actor weights on
//! `learner/policy`, and checkpoints atomically so a restart resumes.
//!
//! Experience is taken only under the seal of its own robot's pinned key (tied
//! to the batch's stream and number), strictly in `seq` order per stream (a
//! [`ward_runtime::reliable::Receiver`]), and acknowledged on
//! `learner/ack/<robot>` (received, and durable = in the last checkpoint), so
//! a robot keeps and resends what a partition or a restart lost: no batch is
//! lost and none is trained on twice. Over a fleet with a staged rollout each
//! new version goes to a canary first (`staged.rs`, [`crate::rollout`]).

use std::path::PathBuf;

use std::collections::BTreeMap;

use ward_proto::{
    decode, experience_bound, ExperienceAck, ExperienceBatch, Id, Keys, PublicKey, RejectReason,
    SealKey, TrainingStats,
};
use ward_runtime::reliable::{Arrival, Receiver};
use ward_runtime::{Counter, Outbox, Rejections, Task, TaskId};

use crate::checkpoint;
use crate::reward::RewardJoiner;
use crate::rollout::RolloutConfig;
use crate::trainer::{layout_mismatch, LearnerConfig, Trainer};
use crate::types::{CommandSample, Ready, Step};

mod staged;

pub const SERVICE: &str = "learner";

#[derive(Debug, Clone)]
pub struct LearnerTaskConfig {
    pub site: Id,
    pub instance: Id,
    pub learner: LearnerConfig,
    /// Checkpoint file; resumed from at start when present.
    pub checkpoint: Option<PathBuf>,
    /// Seed checkpoint bytes ([`checkpoint::seed_bytes`]) to start from when
    /// no checkpoint file holds a run to resume.
    pub seed: Option<std::sync::Arc<[u8]>>,
    /// Save a checkpoint every this many updates.
    pub checkpoint_every_updates: u64,
    /// Most updates run per received batch (keeps a burst from stalling the task).
    pub max_updates_per_batch: u64,
    /// Also checkpoint once this many accepted batches are not yet in a checkpoint,
    /// so robots need not hold unacknowledged experience for long.
    pub checkpoint_every_batches: u64,
    /// Seals every policy published; none: unsealed (robots refuse them).
    pub key: Option<SealKey>,
    /// The fleet's robot keys, by robot id: a batch is taken only sealed by
    /// its own robot's key. A robot not here has its experience refused.
    pub robots: BTreeMap<Id, PublicKey>,
    /// A staged rollout over the fleet (`robots`): each new version to the
    /// canary first ([`crate::rollout`]); none: every version to every robot.
    pub rollout: Option<RolloutConfig>,
}

/// How often acks are repeated without new experience, s (real-time runs).
pub const ACK_PERIOD_S: f64 = 2.0;

pub struct LearnerTask {
    id: TaskId,
    keys: Keys,
    cfg: LearnerTaskConfig,
    pub trainer: Trainer,
    joiner: RewardJoiner,
    ready: Vec<Ready>,
    /// The experience streams: what each holds, and what of it is durable
    /// (in the last checkpoint: what robots may forget).
    streams: Receiver,
    /// Per stream: the robot it belongs to (to address its ack).
    stream_robot: BTreeMap<String, Id>,
    batches_since_checkpoint: u64,
    timer_calls: u64,
    last_checkpoint_updates: u64,
    /// Transitions already counted in the process's metrics (a resumed run's are not new).
    metered_transitions: u64,
    stats: TrainingStats,
    pub rejections: Rejections,
    /// Batches trained on (accepted in order and in the learner's layout).
    pub batches: Counter,
    /// Batches in an observation layout other than the learner's: acknowledged (the
    /// robot cannot make them usable by resending) and not trained on.
    pub wrong_layout: Counter,
    pub published: Counter,
    pub checkpoints: Counter,
    key_policy: String,
    staged: Option<staged::Staged>,
}

impl LearnerTask {
    pub fn new(cfg: LearnerTaskConfig) -> anyhow::Result<Self> {
        let trainer = match &cfg.checkpoint {
            Some(p) if p.exists() => {
                let t = checkpoint::load(p)?;
                if t.config().obs_layout != cfg.learner.obs_layout {
                    anyhow::bail!(
                        "checkpoint {}: {}",
                        p.display(),
                        layout_mismatch(&t.config().obs_layout, &cfg.learner.obs_layout)
                    );
                }
                tracing::info!(
                    path = %p.display(),
                    updates = t.total_updates(),
                    transitions = t.ingest_stats().transitions,
                    streams = ?t.streams,
                    "resumed from checkpoint"
                );
                t
            }
            _ => match &cfg.seed {
                Some(bytes) => {
                    let mut t = checkpoint::from_bytes(bytes)?;
                    t.adopt_settings(&cfg.learner)?;
                    t.warm_up_again();
                    tracing::info!(
                        updates = t.total_updates(),
                        version = t.version(),
                        "started from the seed: training on from its networks"
                    );
                    t
                }
                None => Trainer::new(cfg.learner.clone())?,
            },
        };
        let keys = Keys::new(cfg.site.clone());
        let staged = staged::Staged::new(&cfg, &keys, &trainer)?;
        Ok(LearnerTask {
            staged,
            id: TaskId {
                service: Id::new(SERVICE)?,
                instance: cfg.instance.clone(),
            },
            key_policy: keys.learner_policy(),
            keys,
            streams: Receiver::resume(trainer.streams.clone(), cfg.checkpoint.is_some()),
            stream_robot: BTreeMap::new(),
            batches_since_checkpoint: 0,
            timer_calls: 0,
            last_checkpoint_updates: trainer.total_updates(),
            metered_transitions: trainer.ingest_stats().transitions,
            trainer,
            joiner: RewardJoiner::default_config(),
            ready: Vec::new(),
            stats: TrainingStats::default(),
            rejections: Rejections::default(),
            batches: Counter::default(),
            wrong_layout: Counter::default(),
            published: Counter::default(),
            checkpoints: Counter::default(),
            cfg,
        })
    }

    pub fn training_stats(&self) -> TrainingStats {
        self.stats
    }

    fn on_batch(&mut self, b: ExperienceBatch, stamp_s: f64, out: &mut Outbox) {
        let robot = b.robot.to_string();
        let steps: Vec<Step> = b
            .steps
            .into_iter()
            .map(|s| Step {
                robot: robot.clone(),
                episode: b.episode,
                index: s.index,
                t_s: s.t_s,
                state: s.state,
                action: s.action,
                v_mps: s.v_mps,
                done: s.done,
            })
            .collect();
        let cmds: Vec<CommandSample> = b
            .commands
            .iter()
            .map(|c| CommandSample {
                robot: robot.clone(),
                issued_at_s: c.issued_at_s,
                v_mps: c.v_mps,
            })
            .collect();
        self.joiner.push_commands(&cmds);
        self.joiner.push_steps(&steps);
        self.ready.clear();
        self.joiner.drain_ready(&mut self.ready);
        self.trainer.ingest(&self.ready);
        let ts = self.trainer.train(self.cfg.max_updates_per_batch);
        if ts.updates > 0 {
            self.stats.critic_loss = f64::from(ts.critic_loss);
            self.stats.avg_q = f64::from(ts.mean_q);
        }
        let m = ward_runtime::metrics::global();
        m.learner_updates.inc_by(ts.updates);
        let transitions = self.trainer.ingest_stats().transitions;
        m.learner_transitions
            .inc_by(transitions.saturating_sub(self.metered_transitions));
        self.metered_transitions = transitions;
        self.stats.updates = self.trainer.total_updates();
        self.stats.transitions = transitions;
        let eps = self.trainer.episode_stats();
        self.stats.episodes = eps.len() as u64;
        if let Some(&(_, r, _, _)) = eps.iter().rev().find(|e| e.3 > 0) {
            self.stats.avg_reward = r;
        }
        if let Some(st) = &mut self.staged {
            let canary = st.canary.as_str();
            for r in self.ready.iter().filter(|r| r.robot == canary) {
                st.rollout.on_joined(r.t_s, f64::from(r.err_cmps));
            }
        }
        if let Some(w) = self.trainer.due_policy() {
            match &mut self.staged {
                None => self.publish(&w, Vec::new(), stamp_s, out),
                Some(st) => {
                    let action = st.rollout.on_version(w.version, stamp_s);
                    match action {
                        Some(_) => st.candidate = Some(w),
                        None => st.pending = Some(w),
                    }
                    self.carry_out(action, stamp_s, out);
                }
            }
        }
        self.batches_since_checkpoint += 1;
        if let Some(path) = self.cfg.checkpoint.clone() {
            let by_updates = self.trainer.total_updates()
                >= self.last_checkpoint_updates + self.cfg.checkpoint_every_updates;
            let by_batches = self.batches_since_checkpoint >= self.cfg.checkpoint_every_batches;
            if by_updates || by_batches {
                self.save_checkpoint(&path);
            }
        } else {
            // Nothing is durable without a checkpoint: acknowledge what was received.
            self.streams.persisted();
        }
    }

    /// Saves the trainer; what it holds becomes durable (acked as such).
    fn save_checkpoint(&mut self, path: &std::path::Path) {
        self.trainer.streams = self.streams.received().clone();
        match checkpoint::save(&self.trainer, path) {
            Ok(()) => {
                self.last_checkpoint_updates = self.trainer.total_updates();
                self.batches_since_checkpoint = 0;
                self.streams.persisted();
                self.checkpoints.inc();
            }
            Err(e) => tracing::warn!(path = %path.display(), "checkpoint failed: {e}"),
        }
    }

    /// Acknowledges every known stream (or only `only`).
    fn ack(&self, only: Option<&str>, stamp_s: f64, out: &mut Outbox) {
        for (src, robot) in &self.stream_robot {
            if only.is_some_and(|o| o != src) {
                continue;
            }
            let ack = self.streams.ack(src);
            out.publish(
                &self.keys.learner_ack(robot),
                stamp_s,
                &ExperienceAck {
                    robot: robot.clone(),
                    src: src.clone(),
                    durable_next_seq: ack.durable_next_seq,
                    received_next_seq: ack.received_next_seq,
                },
            );
        }
    }

    /// The experience streams as received.
    pub fn streams(&self) -> &Receiver {
        &self.streams
    }

    /// The stream counters, for logs and tests: (accepted, missing at gaps, out of order, duplicates).
    pub fn stream_counts(&self) -> (u64, u64, u64, u64) {
        (
            self.batches.get(),
            self.streams.missing.get(),
            self.streams.out_of_order.get(),
            self.streams.duplicates.get(),
        )
    }
}

impl Task for LearnerTask {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        let mut s = vec![self.keys.all_experience()];
        if let Some(st) = &self.staged {
            s.push(st.key_telemetry.clone());
        }
        s
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        if self.staged.as_ref().is_some_and(|s| s.key_telemetry == key) {
            return self.on_telemetry(key, payload, out);
        }
        match decode::<ExperienceBatch>(key, payload) {
            Ok(env) => {
                let bound = experience_bound(&env.src, env.seq);
                let sealed = self
                    .cfg
                    .robots
                    .get(&env.body.robot)
                    .ok_or_else(|| format!("no key is pinned for robot `{}`", env.body.robot))
                    .and_then(|k| {
                        ward_proto::seal::verify_bound(&env.body, std::slice::from_ref(k), &bound)
                            .map_err(|e| e.to_string())
                    });
                if let Err(why) = sealed {
                    // Not acknowledged: the stream is not this sender's to move.
                    let why = format!("experience batch {bound} refused: {why}");
                    self.rejections
                        .reject_reason(SERVICE, key, RejectReason::Unauthorized, &why);
                    return;
                }
                self.stream_robot
                    .insert(env.src.clone(), env.body.robot.clone());
                match self.streams.arrive(&env.src, env.seq) {
                    Arrival::Duplicate => {}
                    Arrival::Ahead { expected, first } => {
                        // Nothing is lost silently: the gap is logged and acked,
                        // and the robot resends from `expected`; later batches wait for it.
                        if first {
                            tracing::warn!(src = %env.src, expected, got = env.seq, "experience batches missing; asking for a resend");
                        }
                    }
                    Arrival::Next if env.body.obs_layout != self.cfg.learner.obs_layout => {
                        self.wrong_layout.inc();
                        let why = format!(
                            "states in observation layout `{}`, this learner trains on `{}`",
                            env.body.obs_layout, self.cfg.learner.obs_layout
                        );
                        self.rejections
                            .reject_reason(SERVICE, key, RejectReason::WrongShape, &why);
                    }
                    Arrival::Next => {
                        self.batches.inc();
                        self.on_batch(env.body, env.stamp_s, out);
                    }
                }
                self.ack(Some(&env.src), env.stamp_s, out);
            }
            Err(e) => self.rejections.reject(SERVICE, key, &e),
        }
    }

    fn timer_period_s(&self) -> Option<f64> {
        Some(ACK_PERIOD_S)
    }

    fn on_timer(&mut self, now_s: f64, out: &mut Outbox) {
        // Experience that came in since the last checkpoint becomes durable
        // within ~10 s even when robots stop sending (so they can forget it).
        if self.batches_since_checkpoint > 0 && self.timer_calls % 5 == 4 {
            if let Some(path) = self.cfg.checkpoint.clone() {
                self.save_checkpoint(&path);
            }
        }
        self.ack(None, now_s, out);
        self.timer_calls += 1;
        if self.timer_calls % 10 != 1 {
            return;
        }
        tracing::info!(
            target: "ward::experience",
            accepted = self.streams.accepted.get(),
            gaps = self.streams.missing.get(),
            out_of_order = self.streams.out_of_order.get(),
            duplicates = self.streams.duplicates.get(),
            checkpoints = self.checkpoints.get(),
            updates = self.trainer.total_updates(),
            streams = ?self.streams.received(),
            durable = ?self.streams.durable(),
            "learner experience in"
        );
    }
}
