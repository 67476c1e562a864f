//! The learner task's side of a staged rollout ([`crate::rollout`]): the
//! weights each decision moves (the fleet's, the one on trial, the newest
//! waiting), the canary's telemetry in, and the policies out, each
//! addressed to the robots it is for.

use ward_proto::{decode, Id, Keys, RolloutStep, Telemetry, MAX_ROLLOUT_DETAIL};
use ward_rl::PolicyWeights;
use ward_runtime::Outbox;

use super::{LearnerTask, LearnerTaskConfig, SERVICE};
use crate::rollout::{Action, Rollout, RolloutEvent};
use crate::trainer::Trainer;

/// A staged rollout's state beside the decisions: the weights it moves.
pub(super) struct Staged {
    pub rollout: Rollout,
    pub canary: Id,
    pub key_telemetry: String,
    pub key_rollout: String,
    /// What every robot drives (rolled back to).
    pub fleet: PolicyWeights,
    /// On trial at the canary.
    pub candidate: Option<PolicyWeights>,
    /// The newest version waiting for the canary.
    pub pending: Option<PolicyWeights>,
    /// Every rollout step, in order (for the audit trail and tests).
    pub log: Vec<RolloutEvent>,
}

impl Staged {
    /// The rollout `cfg` asks for, starting from what `trainer` holds (none: no staging).
    pub(super) fn new(
        cfg: &LearnerTaskConfig,
        keys: &Keys,
        trainer: &Trainer,
    ) -> anyhow::Result<Option<Staged>> {
        match &cfg.rollout {
            Some(rc) => {
                let canary = Id::new(rc.canary.clone())?;
                anyhow::ensure!(
                    cfg.robots.contains_key(&canary),
                    "rollout canary {canary} is not one of the fleet's robots"
                );
                let fleet = trainer.policy();
                let current = (fleet.version > 0).then_some(fleet.version);
                Ok(Some(Staged {
                    rollout: Rollout::new(rc.clone(), current),
                    key_telemetry: keys.robot_telemetry(&canary),
                    key_rollout: keys.learner_rollout(),
                    canary,
                    fleet,
                    candidate: None,
                    pending: None,
                    log: Vec::new(),
                }))
            }
            None => Ok(None),
        }
    }
}

impl LearnerTask {
    pub(super) fn publish(
        &mut self,
        w: &PolicyWeights,
        to: Vec<Id>,
        stamp_s: f64,
        out: &mut Outbox,
    ) {
        let mut u = w.to_update(self.stats);
        u.to = to;
        if let Some(k) = &self.cfg.key {
            k.seal(&mut u, rand::random());
        }
        out.publish(&self.key_policy, stamp_s, &u);
        self.published.inc();
    }

    /// Publishes what the staged rollout decided, and logs its steps.
    pub(super) fn carry_out(&mut self, action: Option<Action>, stamp_s: f64, out: &mut Outbox) {
        let Some(st) = &mut self.staged else { return };
        let canary = vec![st.canary.clone()];
        let publish = match action {
            None => None,
            Some(Action::Offer { version }) => {
                if st.candidate.as_ref().is_none_or(|c| c.version != version) {
                    st.candidate = st.pending.take().filter(|p| p.version == version);
                }
                st.candidate.clone().map(|w| (w, canary))
            }
            Some(Action::Promote { .. }) => st.candidate.take().map(|w| {
                st.fleet = w.clone();
                let rest = self
                    .cfg
                    .robots
                    .keys()
                    .filter(|r| **r != st.canary)
                    .cloned()
                    .collect();
                (w, rest)
            }),
            Some(Action::RollBack { .. }) => {
                st.candidate = None;
                let back = self.trainer.relabel(&st.fleet);
                st.fleet = back.clone();
                Some((back, canary))
            }
        };
        let events = st.rollout.drain_events();
        for e in &events {
            tracing::info!(
                target: "ward::rollout",
                version = e.version,
                robot = %e.robot,
                step = e.kind.as_str(),
                "{}",
                e.detail
            );
            out.publish(
                &st.key_rollout,
                stamp_s,
                &RolloutStep {
                    t_s: e.t_s,
                    version: e.version,
                    canary: st.canary.clone(),
                    step: e.kind,
                    detail: clip(&e.detail, MAX_ROLLOUT_DETAIL).to_string(),
                    fleet_version: st.rollout.fleet_version(),
                    candidate: st.rollout.candidate(),
                },
            );
        }
        st.log.extend(events);
        if let Some((w, to)) = publish {
            if !to.is_empty() {
                self.publish(&w, to, stamp_s, out);
            }
        }
    }

    /// Every staged-rollout step so far (none without a rollout).
    pub fn rollout_log(&self) -> &[RolloutEvent] {
        self.staged.as_ref().map_or(&[], |s| &s.log)
    }

    /// The version every robot drives and the one on trial at the canary.
    pub fn rollout_state(&self) -> Option<(Option<u64>, Option<u64>)> {
        self.staged
            .as_ref()
            .map(|s| (s.rollout.fleet_version(), s.rollout.candidate()))
    }

    pub(super) fn on_telemetry(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        let Some(st) = &mut self.staged else { return };
        match decode::<Telemetry>(key, payload) {
            Ok(env) => {
                let t = env.body;
                let at_end = t.route_len_m - t.route_s_m < 0.5 && t.v_mps.abs() < 0.05;
                st.rollout.on_agent_run(t.t_s, t.run_started_s);
                st.rollout.on_telemetry(
                    t.t_s,
                    t.policy_version,
                    t.v_mps,
                    t.last_cmd.map(|c| c.v_mps),
                    t.estop || at_end,
                );
                let action = st.rollout.poll(t.t_s);
                self.carry_out(action, env.stamp_s, out);
            }
            Err(e) => self.rejections.reject(SERVICE, key, &e),
        }
    }
}

/// `s` cut to at most `max` bytes, at a character boundary.
fn clip(s: &str, max: usize) -> &str {
    let mut end = s.len().min(max);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}
