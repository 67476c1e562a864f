//! [`LearnerTask`]: the learner service on the bus. It consumes every robot's
//! `experience` stream, joins steps with the late operator commands into
//! rewarded transitions, trains, publishes versioned actor weights on
//! `learner/policy`, and checkpoints atomically so a restart resumes.

use std::path::PathBuf;

use ward_proto::{decode, ExperienceBatch, Id, Keys, TrainingStats};
use ward_runtime::{Counter, Outbox, Rejections, SeqEvent, SeqTracker, Task, TaskId};

use crate::checkpoint;
use crate::reward::RewardJoiner;
use crate::trainer::{LearnerConfig, Trainer};
use crate::types::{CommandSample, Ready, Step};

pub const SERVICE: &str = "learner";

#[derive(Debug, Clone)]
pub struct LearnerTaskConfig {
    pub site: Id,
    pub instance: Id,
    pub learner: LearnerConfig,
    /// Checkpoint file; resumed from at start when present.
    pub checkpoint: Option<PathBuf>,
    /// Save a checkpoint every this many updates.
    pub checkpoint_every_updates: u64,
    /// Most updates run per received batch (keeps a burst from stalling the task).
    pub max_updates_per_batch: u64,
}

pub struct LearnerTask {
    id: TaskId,
    keys: Keys,
    cfg: LearnerTaskConfig,
    pub trainer: Trainer,
    joiner: RewardJoiner,
    ready: Vec<Ready>,
    seq: SeqTracker,
    last_checkpoint_updates: u64,
    stats: TrainingStats,
    pub rejections: Rejections,
    pub batches: Counter,
    pub lost_batches: Counter,
    pub published: Counter,
    key_policy: String,
}

impl LearnerTask {
    pub fn new(cfg: LearnerTaskConfig) -> anyhow::Result<Self> {
        let trainer = match &cfg.checkpoint {
            Some(p) if p.exists() => {
                let t = checkpoint::load(p)?;
                tracing::info!(path = %p.display(), updates = t.total_updates(), "resumed from checkpoint");
                t
            }
            _ => Trainer::new(cfg.learner.clone())?,
        };
        let keys = Keys::new(cfg.site.clone());
        Ok(LearnerTask {
            id: TaskId {
                service: Id::new(SERVICE)?,
                instance: cfg.instance.clone(),
            },
            key_policy: keys.learner_policy(),
            keys,
            last_checkpoint_updates: trainer.total_updates(),
            trainer,
            joiner: RewardJoiner::default_config(),
            ready: Vec::new(),
            seq: SeqTracker::default(),
            stats: TrainingStats::default(),
            rejections: Rejections::default(),
            batches: Counter::default(),
            lost_batches: Counter::default(),
            published: Counter::default(),
            cfg,
        })
    }

    pub fn training_stats(&self) -> TrainingStats {
        self.stats
    }

    fn on_batch(&mut self, key: &str, b: ExperienceBatch, stamp_s: f64, out: &mut Outbox) {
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
        self.stats.updates = self.trainer.total_updates();
        self.stats.transitions = self.trainer.ingest_stats().transitions;
        let eps = self.trainer.episode_stats();
        self.stats.episodes = eps.len() as u64;
        if let Some(&(_, r, _, _)) = eps.iter().rev().find(|e| e.3 > 0) {
            self.stats.avg_reward = r;
        }
        if let Some(w) = self.trainer.due_policy() {
            out.publish(&self.key_policy, stamp_s, &w.to_update(self.stats));
            self.published.inc();
        }
        if let Some(path) = &self.cfg.checkpoint {
            if self.trainer.total_updates()
                >= self.last_checkpoint_updates + self.cfg.checkpoint_every_updates
            {
                match checkpoint::save(&self.trainer, path) {
                    Ok(()) => self.last_checkpoint_updates = self.trainer.total_updates(),
                    Err(e) => tracing::warn!(path = %path.display(), "checkpoint failed: {e}"),
                }
            }
        }
        let _ = key;
    }
}

impl Task for LearnerTask {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        vec![self.keys.all_experience()]
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        match decode::<ExperienceBatch>(key, payload) {
            Ok(env) => {
                self.batches.inc();
                if let SeqEvent::Gap { missing } = self.seq.observe(&env.src, key, env.seq) {
                    // Nothing is lost silently: a missing batch is counted and logged.
                    self.lost_batches.add(missing);
                    tracing::warn!(src = %env.src, missing, "experience batches missing");
                }
                self.on_batch(key, env.body, env.stamp_s, out);
            }
            Err(e) => self.rejections.reject(SERVICE, key, &e),
        }
    }
}
