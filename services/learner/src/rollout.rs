//! Staged rollout of new policy versions across a fleet. A new version goes
//! to one canary robot first; it goes to the rest only after the canary has
//! driven it for `watch_s` without its live tracking error regressing and
//! without a stall. A regression or a stall rolls the canary back, and that
//! version is never offered again. Pure: the learner task feeds it what the
//! canary reports and what the reward joiner learns, and carries out its
//! [`Action`]s on the bus.
//!
//! The live tracking error is the paper's |v − v_ref| of the canary's own
//! steps, joined with the operator's commands as they arrive (one uplink
//! delay late), in cm/s. The baseline is the same figure over the `watch_s`
//! the canary drove on the fleet's weights before the candidate took over
//! (a rolled-back version's steps never count), so both are measured on the
//! same robot, in the same way, close in time.
//!
//! Without a baseline (too few steps on the fleet's weights) nothing is
//! offered, so a watch can always be decided; after a rollback the canary
//! drives the fleet's weights for a watch before the next offer, which gives
//! that offer its baseline.
//!
//! A fault never lets a version through: the watch restarts whenever the
//! canary's telemetry falls silent for more than `max_gap_s` (a partition, a
//! router lost for longer than that), and goes back to the offer when the
//! telemetry comes from a new run of its agent (a restart, however quick), so
//! a promotion always rests on `watch_s` of watching one run of the canary
//! driving the version without a gap, and on joined errors that cover all of
//! it. The canary reporting another version, or none (its stall guard
//! benched it), while watched is a stall: the version is rolled back.

use std::collections::{BTreeSet, VecDeque};

use serde::Serialize;
use ward_proto::RolloutStepKind;

/// How a rollout decides (the learner's `--rollout-*` settings).
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutConfig {
    /// The robot that drives a new version first.
    pub canary: String,
    /// How long the canary drives a version before it may go to the rest, s.
    pub watch_s: f64,
    /// A regression: the candidate's mean error above the baseline's times this…
    pub regression_ratio: f64,
    /// …plus this, cm/s (the noise of a few minutes' mean).
    pub regression_margin_cmps: f64,
    /// A stall: the operator asks for motion and the canary stands this long, s.
    pub stall_s: f64,
    /// Telemetry silent this long restarts the watch, s.
    pub max_gap_s: f64,
    /// Least joined steps the watched span must hold (0.5 s each).
    pub min_joined: usize,
    /// An offer not yet in use at the canary is repeated this often, s (the
    /// first one may have been lost in a partition).
    pub reoffer_s: f64,
}

impl RolloutConfig {
    /// Five minutes of watching, 20 % + 1 cm/s of slack, 30 s stalls.
    pub fn new(canary: impl Into<String>) -> Self {
        RolloutConfig {
            canary: canary.into(),
            watch_s: 300.0,
            regression_ratio: 1.2,
            regression_margin_cmps: 1.0,
            stall_s: 30.0,
            max_gap_s: 5.0,
            min_joined: 120,
            reoffer_s: 10.0,
        }
    }

    /// Watching for `watch_s`: a watch shorter than the default asks for
    /// fewer joined steps, at most [`MIN_COVER`] of the steps it can hold
    /// (else a short watch could never promote).
    pub fn with_watch_s(mut self, watch_s: f64) -> Self {
        self.watch_s = watch_s;
        let fits = (MIN_COVER * watch_s / STEP_S).floor().max(1.0) as usize;
        self.min_joined = self.min_joined.min(fits);
        self
    }
}

/// What the learner does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Publish `version` to the canary alone.
    Offer { version: u64 },
    /// Publish `version` to every robot but the canary (which drives it already).
    Promote { version: u64 },
    /// Put the canary back on the fleet's weights (under a new version
    /// number, since robots only move forward) and never offer `version` again.
    RollBack { version: u64, reason: String },
}

/// One step of a rollout, for the audit trail, the dashboard and the logs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutEvent {
    pub t_s: f64,
    pub version: u64,
    pub robot: String,
    pub kind: RolloutStepKind,
    pub detail: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    Idle,
    Offered {
        version: u64,
        last_offer_s: f64,
    },
    Watching {
        version: u64,
        /// The canary first reported driving it.
        since_s: f64,
        /// The current span of watching without a gap began.
        watch_from_s: f64,
        /// The canary's error on the fleet's weights before it, cm/s, as
        /// known when it went in use (history is trimmed as the watch goes on).
        baseline: Option<f64>,
    },
}

/// The robot's RL step, s: one joined error per step.
const STEP_S: f64 = 0.5;
/// Share of a watch's steps that must be joined (some are lost to a gap or
/// held back while the operator's commands are still on their way).
pub const MIN_COVER: f64 = 0.8;
/// Errors kept, in watches of the canary's driving: a baseline and a watch.
const HISTORY_S_FACTOR: f64 = 3.0;
/// Operator asks for more than this: the robot should move, m/s.
const STALL_CMD_MPS: f64 = 0.1;
/// The robot moves less than this: it stands, m/s.
const STALL_V_MPS: f64 = 0.02;

pub struct Rollout {
    cfg: RolloutConfig,
    stage: Stage,
    /// The newest version waiting for the canary to be free.
    pending: Option<u64>,
    /// The version every robot drives (promoted last).
    fleet: Option<u64>,
    rejected: BTreeSet<u64>,
    /// The canary's joined errors: (step time, |v − v_ref| cm/s).
    errors: VecDeque<(f64, f64)>,
    /// When the canary drove a version since rolled back: never a baseline.
    rolled_back_spans: Vec<(f64, f64)>,
    /// After a rollback the canary drives the fleet's weights for a watch
    /// before the next offer: that is the next version's baseline.
    resume_at_s: f64,
    last_telemetry_s: Option<f64>,
    /// The run of the canary's agent last heard from (its first tick's time, s).
    agent_run_s: Option<f64>,
    /// The canary, watched on a version, reported driving another (or none:
    /// its stall guard benched it): why, for the next poll to roll back.
    left_candidate: Option<String>,
    standing_since_s: Option<f64>,
    events: Vec<RolloutEvent>,
}

fn mean(xs: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = xs.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    (n > 0).then(|| sum / n as f64)
}

impl Rollout {
    /// A rollout whose fleet drives `fleet` now (none: no policy yet).
    pub fn new(cfg: RolloutConfig, fleet: Option<u64>) -> Self {
        Rollout {
            cfg,
            stage: Stage::Idle,
            pending: None,
            fleet,
            rejected: BTreeSet::new(),
            errors: VecDeque::new(),
            rolled_back_spans: Vec::new(),
            resume_at_s: f64::NEG_INFINITY,
            last_telemetry_s: None,
            agent_run_s: None,
            left_candidate: None,
            standing_since_s: None,
            events: Vec::new(),
        }
    }

    pub fn canary(&self) -> &str {
        &self.cfg.canary
    }

    /// The version every robot drives.
    pub fn fleet_version(&self) -> Option<u64> {
        self.fleet
    }

    /// The version on trial at the canary, if any.
    pub fn candidate(&self) -> Option<u64> {
        match self.stage {
            Stage::Idle => None,
            Stage::Offered { version, .. } | Stage::Watching { version, .. } => Some(version),
        }
    }

    pub fn rejected(&self) -> &BTreeSet<u64> {
        &self.rejected
    }

    /// The events since the last call.
    pub fn drain_events(&mut self) -> Vec<RolloutEvent> {
        std::mem::take(&mut self.events)
    }

    fn event(&mut self, t_s: f64, version: u64, kind: RolloutStepKind, detail: String) {
        self.events.push(RolloutEvent {
            t_s,
            version,
            robot: self.cfg.canary.clone(),
            kind,
            detail,
        });
    }

    /// The trainer has a new version. Offered to the canary now, or once the
    /// version on trial is decided (only the newest waits).
    pub fn on_version(&mut self, version: u64, t_s: f64) -> Option<Action> {
        if self.rejected.contains(&version) || self.fleet.is_some_and(|f| version <= f) {
            return None;
        }
        match self.stage {
            Stage::Idle if self.may_offer(t_s) => Some(self.offer(version, t_s)),
            _ => {
                self.pending = Some(version);
                None
            }
        }
    }

    /// An offer needs the canary's baseline first (enough joined steps on
    /// the fleet's weights): a watch without one could never be decided.
    fn may_offer(&self, t_s: f64) -> bool {
        t_s >= self.resume_at_s && self.baseline_before(t_s).is_some()
    }

    fn offer(&mut self, version: u64, t_s: f64) -> Action {
        self.stage = Stage::Offered {
            version,
            last_offer_s: t_s,
        };
        self.event(
            t_s,
            version,
            RolloutStepKind::Offered,
            "to the canary".into(),
        );
        Action::Offer { version }
    }

    /// The canary's telemetry: the version it drives, its speed, the
    /// speed of the newest operator command it holds, whether it is stopped
    /// on purpose (E-stop, dwelling at the end of a leg).
    pub fn on_telemetry(
        &mut self,
        t_s: f64,
        policy_version: Option<u64>,
        v_mps: f64,
        cmd_mps: Option<f64>,
        held: bool,
    ) {
        if let Some(last) = self.last_telemetry_s {
            if t_s - last > self.cfg.max_gap_s {
                self.restart_watch(
                    t_s,
                    format!("the canary was silent for {:.1} s", t_s - last),
                );
            }
        }
        self.last_telemetry_s = Some(t_s);
        if let Stage::Offered { version, .. } = self.stage {
            if policy_version == Some(version) {
                self.stage = Stage::Watching {
                    version,
                    since_s: t_s,
                    watch_from_s: t_s,
                    baseline: self.baseline_before(t_s),
                };
                self.event(
                    t_s,
                    version,
                    RolloutStepKind::InUse,
                    "the canary drives it".into(),
                );
            }
        }
        if let Stage::Watching { version, .. } = self.stage {
            if policy_version != Some(version) && self.left_candidate.is_none() {
                self.left_candidate = Some(match policy_version {
                    None => "the canary stopped driving it: its stall guard benched it".into(),
                    Some(v) => format!("the canary drives v{v} instead"),
                });
            }
        }
        let wants_motion = cmd_mps.is_some_and(|c| c > STALL_CMD_MPS);
        if wants_motion && !held && v_mps.abs() < STALL_V_MPS {
            self.standing_since_s.get_or_insert(t_s);
        } else {
            self.standing_since_s = None;
        }
    }

    /// Which run of the canary's agent reports (its first tick's time, s):
    /// another run means the agent restarted, a fault however short its
    /// silence, so the watch starts again.
    /// A restarted agent may come back on another version, so a watch goes
    /// back to the offer, repeated at once.
    pub fn on_agent_run(&mut self, t_s: f64, run_started_s: f64) {
        let before = self.agent_run_s.replace(run_started_s);
        if !before.is_some_and(|b| b != run_started_s) {
            return;
        }
        self.standing_since_s = None;
        if let Stage::Watching { version, .. } = self.stage {
            self.stage = Stage::Offered {
                version,
                last_offer_s: f64::NEG_INFINITY,
            };
            self.left_candidate = None;
            self.event(
                t_s,
                version,
                RolloutStepKind::WatchRestarted,
                "the canary's agent restarted: offered again".into(),
            );
        }
    }

    /// A fault at the canary: a watch in progress begins again at `t_s`.
    fn restart_watch(&mut self, t_s: f64, why: String) {
        if let Stage::Watching {
            version,
            since_s,
            baseline,
            ..
        } = self.stage
        {
            self.stage = Stage::Watching {
                version,
                since_s,
                watch_from_s: t_s,
                baseline,
            };
            self.event(t_s, version, RolloutStepKind::WatchRestarted, why);
        }
        self.standing_since_s = None;
    }

    /// One of the canary's steps, joined with the operator's command: its
    /// tracking error, cm/s.
    pub fn on_joined(&mut self, t_s: f64, err_cmps: f64) {
        if !(t_s.is_finite() && err_cmps.is_finite()) {
            return;
        }
        self.errors.push_back((t_s, err_cmps));
        let keep_from = t_s - HISTORY_S_FACTOR * self.cfg.watch_s;
        while self.errors.front().is_some_and(|e| e.0 < keep_from) {
            self.errors.pop_front();
        }
    }

    /// Decides what it can at `t_s`.
    pub fn poll(&mut self, t_s: f64) -> Option<Action> {
        match self.stage {
            Stage::Idle => self.offer_pending(t_s),
            Stage::Offered {
                version,
                last_offer_s,
            } => (t_s - last_offer_s >= self.cfg.reoffer_s).then(|| {
                self.stage = Stage::Offered {
                    version,
                    last_offer_s: t_s,
                };
                Action::Offer { version }
            }),
            Stage::Watching {
                version,
                since_s,
                watch_from_s,
                baseline,
            } => {
                let baseline = baseline.or_else(|| self.baseline_before(since_s));
                self.judge(t_s, version, since_s, watch_from_s, baseline)
            }
        }
    }

    /// The canary's mean error over its last `watch_s` of steps before
    /// `since_s` on the fleet's weights (a rolled-back version's steps
    /// skipped); none with fewer than half `min_joined` of them.
    fn baseline_before(&self, since_s: f64) -> Option<f64> {
        let want = (self.cfg.watch_s / STEP_S).round() as usize;
        let before: Vec<f64> = self
            .errors
            .iter()
            .rev()
            .filter(|e| e.0 < since_s)
            .filter(|e| {
                !self
                    .rolled_back_spans
                    .iter()
                    .any(|s| (s.0..=s.1).contains(&e.0))
            })
            .take(want)
            .map(|e| e.1)
            .collect();
        (before.len() * 2 >= self.cfg.min_joined)
            .then(|| mean(before.iter().copied()))
            .flatten()
    }

    fn judge(
        &mut self,
        t_s: f64,
        version: u64,
        since_s: f64,
        watch_from_s: f64,
        baseline: Option<f64>,
    ) -> Option<Action> {
        if let Some(reason) = self.left_candidate.take() {
            self.rolled_back_spans.push((since_s, t_s));
            return Some(self.roll_back(t_s, version, reason));
        }
        if let Some(s) = self.standing_since_s {
            if t_s - s >= self.cfg.stall_s {
                let reason = format!(
                    "stall: the operator asked for motion and the canary stood for {:.0} s",
                    t_s - s
                );
                self.rolled_back_spans.push((since_s, t_s));
                return Some(self.roll_back(t_s, version, reason));
            }
        }
        let until = watch_from_s + self.cfg.watch_s;
        // The joined errors trail the clock by the uplink delay: decide only
        // once they cover the whole watched span.
        let covered = self.errors.back().is_some_and(|e| e.0 >= until);
        if t_s < until || !covered {
            return None;
        }
        let live: Vec<f64> = self
            .errors
            .iter()
            .filter(|e| e.0 >= watch_from_s && e.0 < until)
            .map(|e| e.1)
            .collect();
        if live.len() < self.cfg.min_joined {
            return None;
        }
        let live_mean = mean(live.iter().copied()).unwrap_or(0.0);
        let Some(baseline) = baseline else {
            // Nothing to judge against (yet): never a promotion without it.
            return None;
        };
        match Some(baseline) {
            Some(b)
                if live_mean > b * self.cfg.regression_ratio + self.cfg.regression_margin_cmps =>
            {
                let reason = format!(
                    "regression: live tracking error {live_mean:.2} cm/s against {b:.2} cm/s before it"
                );
                self.rolled_back_spans.push((since_s, t_s));
                Some(self.roll_back(t_s, version, reason))
            }
            _ => {
                let detail = format!(
                    "live tracking error {live_mean:.2} cm/s against {baseline:.2} cm/s before it, no stall, {:.0} s watched",
                    self.cfg.watch_s
                );
                self.fleet = Some(version);
                self.event(t_s, version, RolloutStepKind::Promoted, detail);
                self.stage = Stage::Idle;
                Some(Action::Promote { version })
            }
        }
    }

    fn roll_back(&mut self, t_s: f64, version: u64, reason: String) -> Action {
        self.rejected.insert(version);
        self.standing_since_s = None;
        self.resume_at_s = t_s + self.cfg.watch_s;
        self.event(t_s, version, RolloutStepKind::RolledBack, reason.clone());
        self.stage = Stage::Idle;
        Action::RollBack { version, reason }
    }

    /// Idle (after a promotion or a rollback, which go out first): offers
    /// the newest version waiting, if any, on the next [`Rollout::poll`].
    fn offer_pending(&mut self, t_s: f64) -> Option<Action> {
        if self.stage != Stage::Idle || self.pending.is_none() || !self.may_offer(t_s) {
            return None;
        }
        let v = self.pending.take()?;
        if self.rejected.contains(&v) || self.fleet.is_some_and(|f| v <= f) {
            return None;
        }
        Some(self.offer(v, t_s))
    }
}

#[cfg(test)]
mod tests;
