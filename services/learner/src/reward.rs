//! The training signal: late operator commands joined with the robots' experience
//! (SPEC §3: "the late operator commands become the training signal (reward), not the
//! control input").
//!
//! # Reward
//! The paper scores a trial by the mean |v − v_ref| (eq. 11, with its spread eq. 12) and by
//! the number of control errors, samples with |v − v_ref| > 10 cm/s (eq. 13). [`reward`] turns
//! both into a per-step signal, with Δ = |v − v_ref| in cm/s:
//!
//! r = −Δ / `scale_cmps` − `error_penalty` · [Δ > `error_threshold_cmps`]
//!
//! Maximising the discounted sum of r therefore lowers the mean difference (eq. 11) and the
//! number of samples counted as control errors (eq. 13). With the defaults (scale 10 cm/s,
//! threshold 10 cm/s, penalty 1) a step at the error threshold costs 1, just past it 2.
//!
//! # Join
//! The robot acts at t_k from what it knows then and streams the step; the operator's intent
//! for t_k reaches it ~30 s later. [`RewardJoiner`] keeps, per robot, the steps waiting for
//! their reward and the operator's command series v_ref(t) (piecewise constant: the latest
//! command issued at or before t; 0 m/s before the first command). Transition k
//! (s_k, a_k, r, s_{k+1}) is emitted once
//! * step k+1 of the same episode is known (or step k is terminal, `done`: then s' = s and
//!   the reward compares v_k with v_ref(t_k), the last consequence observed), and
//! * a command issued at or after t_{k+1} is known, so v_ref(t_{k+1}) is final.
//!
//! r compares v_{k+1} (the consequence of action a_k) with v_ref(t_{k+1}). Transitions come out
//! in (episode, index) order per robot; robots in name order.
//!
//! Dropped and counted ([`JoinerStats`]): a step whose successor is missing while a later
//! step of the robot is known (index gap / episode jumped without `done`); steps still
//! waiting `max_wait_s` after the robot's newest step (commands stopped coming); duplicate
//! or already-processed steps; non-finite inputs; overflow of the per-robot caps. Commands
//! older than the last one still needed are pruned, so memory stays bounded.
//! Because the operator's commands are the clock of the join, the teleop side must keep
//! sending (a heartbeat repeating the current intent) while the operator is idle.

use crate::types::{CommandSample, Ready, Step};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Constants of [`reward`] (paper units: cm/s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardConfig {
    /// cm/s of |v − v_ref| that cost one unit of reward.
    pub scale_cmps: f64,
    /// The paper's control-error threshold (eq. 13: 10 cm/s).
    pub error_threshold_cmps: f64,
    /// Extra cost of a step counted as a control error.
    pub error_penalty: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            scale_cmps: 10.0,
            error_threshold_cmps: 10.0,
            error_penalty: 1.0,
        }
    }
}

/// Per-step reward (module doc): −|v − v_ref|/scale − penalty·[|v − v_ref| > threshold],
/// speeds in m/s, the difference taken in cm/s.
pub fn reward(v_mps: f64, v_ref_mps: f64, cfg: &RewardConfig) -> f32 {
    let diff_cmps = (v_mps - v_ref_mps).abs() * 100.0;
    let penalty = if diff_cmps > cfg.error_threshold_cmps {
        cfg.error_penalty
    } else {
        0.0
    };
    (-diff_cmps / cfg.scale_cmps - penalty) as f32
}

/// Settings of the [`RewardJoiner`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JoinerConfig {
    pub reward: RewardConfig,
    /// A pending step older than this (robot clock, relative to the robot's newest step) is
    /// dropped: its commands are not coming.
    pub max_wait_s: f64,
    /// Hard cap of pending steps per robot (oldest dropped first).
    pub max_pending_steps: usize,
    /// Hard cap of stored commands per robot (oldest dropped first).
    pub max_commands: usize,
}

impl Default for JoinerConfig {
    fn default() -> Self {
        Self {
            reward: RewardConfig::default(),
            max_wait_s: 120.0,
            max_pending_steps: 2048,
            max_commands: 8192,
        }
    }
}

/// Counters of the join (nothing is lost silently, SPEC §7).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct JoinerStats {
    pub steps_in: u64,
    pub commands_in: u64,
    pub emitted: u64,
    /// Successor missing while a later step is known (index gap, episode jumped).
    pub dropped_gap: u64,
    /// Waited longer than `max_wait_s` for commands.
    pub dropped_stale: u64,
    /// Pushed out by `max_pending_steps` / `max_commands`.
    pub dropped_overflow: u64,
    /// Same (episode, index) already pending or already processed.
    pub duplicate_steps: u64,
    /// A command with an issue time already known.
    pub duplicate_commands: u64,
    /// Non-finite time, speed, state or action.
    pub rejected: u64,
}

type Key = (u64, u64);

#[derive(Clone, Debug, Default)]
struct RobotQueue {
    steps: BTreeMap<Key, Step>,
    /// (issued_at_s, v_mps), strictly increasing in time.
    cmds: Vec<(f64, f64)>,
    /// Highest step key emitted or dropped: anything ≤ it is stale.
    processed: Option<Key>,
    newest_step_t: Option<f64>,
}

impl RobotQueue {
    fn v_ref_at(&self, t: f64) -> f64 {
        let i = self.cmds.partition_point(|c| c.0 <= t);
        if i == 0 {
            0.0
        } else {
            self.cmds[i - 1].1
        }
    }
    fn latest_cmd_t(&self) -> Option<f64> {
        self.cmds.last().map(|c| c.0)
    }
    fn covered(&self, t: f64) -> bool {
        self.latest_cmd_t().is_some_and(|c| c >= t)
    }
    fn mark(&mut self, k: Key) {
        self.processed = Some(self.processed.map_or(k, |p| p.max(k)));
    }
    fn pop_first(&mut self) -> Option<Step> {
        let (k, s) = self.steps.pop_first()?;
        self.mark(k);
        Some(s)
    }
}

/// Joins robot steps with late operator commands into rewarded transitions (module doc).
#[derive(Clone, Debug, Default)]
pub struct RewardJoiner {
    cfg: JoinerConfig,
    robots: BTreeMap<String, RobotQueue>,
    stats: JoinerStats,
}

impl RewardJoiner {
    pub fn new(cfg: JoinerConfig) -> Self {
        Self {
            cfg,
            robots: BTreeMap::new(),
            stats: JoinerStats::default(),
        }
    }
    /// A joiner with [`JoinerConfig::default`].
    pub fn default_config() -> Self {
        Self::new(JoinerConfig::default())
    }
    pub fn config(&self) -> &JoinerConfig {
        &self.cfg
    }
    pub fn stats(&self) -> JoinerStats {
        self.stats
    }
    /// Steps waiting for their reward, all robots.
    pub fn pending_steps(&self) -> usize {
        self.robots.values().map(|q| q.steps.len()).sum()
    }
    /// Commands held, all robots.
    pub fn stored_commands(&self) -> usize {
        self.robots.values().map(|q| q.cmds.len()).sum()
    }

    pub fn push_steps(&mut self, steps: &[Step]) {
        for st in steps {
            self.stats.steps_in += 1;
            let finite = st.t_s.is_finite()
                && st.v_mps.is_finite()
                && st.state.iter().chain(&st.action).all(|x| x.is_finite());
            if !finite {
                self.stats.rejected += 1;
                tracing::debug!(robot = %st.robot, episode = st.episode, index = st.index, "non-finite step rejected");
                continue;
            }
            let q = self.robots.entry(st.robot.clone()).or_default();
            let key = (st.episode, st.index);
            if q.processed.is_some_and(|p| key <= p) || q.steps.contains_key(&key) {
                self.stats.duplicate_steps += 1;
                continue;
            }
            q.newest_step_t = Some(q.newest_step_t.map_or(st.t_s, |t| t.max(st.t_s)));
            q.steps.insert(key, st.clone());
            while q.steps.len() > self.cfg.max_pending_steps {
                q.pop_first();
                self.stats.dropped_overflow += 1;
            }
        }
    }

    pub fn push_commands(&mut self, cmds: &[CommandSample]) {
        for c in cmds {
            self.stats.commands_in += 1;
            if !c.issued_at_s.is_finite() || !c.v_mps.is_finite() {
                self.stats.rejected += 1;
                continue;
            }
            let q = self.robots.entry(c.robot.clone()).or_default();
            // Commands usually arrive in issue order: check the tail first.
            let i = match q.cmds.last() {
                Some(&(t, _)) if t < c.issued_at_s => q.cmds.len(),
                _ => q.cmds.partition_point(|x| x.0 < c.issued_at_s),
            };
            if q.cmds.get(i).is_some_and(|x| x.0 == c.issued_at_s) {
                self.stats.duplicate_commands += 1;
                continue;
            }
            q.cmds.insert(i, (c.issued_at_s, c.v_mps));
            if q.cmds.len() > self.cfg.max_commands {
                let n = q.cmds.len() - self.cfg.max_commands;
                q.cmds.drain(..n);
                self.stats.dropped_overflow += n as u64;
            }
        }
    }

    /// Append every transition whose reward is now known to `out` (module doc), then prune.
    pub fn drain_ready(&mut self, out: &mut Vec<Ready>) {
        let cfg = self.cfg;
        for (robot, q) in self.robots.iter_mut() {
            // 1. Emit in key order; stop at the first step that must wait.
            while let Some((&key, step)) = q.steps.first_key_value() {
                let (v_next, t_next, s2) = if step.done {
                    (step.v_mps, step.t_s, None)
                } else if let Some(next) = q.steps.get(&(key.0, key.1 + 1)) {
                    (next.v_mps, next.t_s, Some(next.state.clone()))
                } else if q.steps.len() > 1 {
                    // A later step is known but not k+1: the episode jumped.
                    q.pop_first();
                    self.stats.dropped_gap += 1;
                    continue;
                } else {
                    break; // waiting for step k+1
                };
                if !q.covered(t_next) {
                    break; // waiting for the operator's late commands
                }
                let v_ref = q.v_ref_at(t_next);
                let r = reward(v_next, v_ref, &cfg.reward);
                let Some(step) = q.pop_first() else { break };
                out.push(Ready {
                    robot: robot.clone(),
                    episode: step.episode,
                    index: step.index,
                    t_s: step.t_s,
                    s2: s2.unwrap_or_else(|| step.state.clone()),
                    s: step.state,
                    a: step.action,
                    r,
                    done: step.done,
                    v_cmps: (step.v_mps.abs() * 100.0) as f32,
                    err_cmps: ((v_next - v_ref).abs() * 100.0) as f32,
                });
                self.stats.emitted += 1;
            }
            // 2. Steps that waited too long for commands.
            if let Some(newest) = q.newest_step_t {
                while q
                    .steps
                    .first_key_value()
                    .is_some_and(|(_, s)| s.t_s < newest - cfg.max_wait_s)
                {
                    q.pop_first();
                    self.stats.dropped_stale += 1;
                }
            }
            // 3. Commands: keep the latest one at or before the oldest time still needed.
            let needed = match (
                q.steps.values().map(|s| s.t_s).reduce(f64::min),
                q.newest_step_t,
            ) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (None, b) => b,
                (a, None) => a,
            };
            if let Some(t_keep) = needed {
                let i = q.cmds.partition_point(|c| c.0 <= t_keep);
                if i >= 2 {
                    q.cmds.drain(..i - 1);
                }
            }
        }
    }
}
