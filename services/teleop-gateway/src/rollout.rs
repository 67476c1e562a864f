//! The learner's staged rollout as the dashboard shows it and the audit trail
//! records it: where it stands (the version every robot drives, the one on
//! trial at the canary) and its latest steps, from the learner's
//! `learner/rollout` messages.

use std::collections::VecDeque;

use serde::Serialize;
use ward_proto::RolloutStep;

use crate::audit::AuditEvent;

/// Steps kept for the dashboard (the audit trail keeps them all).
pub const ROLLOUT_HISTORY: usize = 32;

/// Who the audit trail names for the learner's steps.
pub const LEARNER_USER: &str = "learner";

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RolloutView {
    pub canary: Option<String>,
    /// The version every robot drives.
    pub fleet_version: Option<u64>,
    /// The version on trial at the canary.
    pub candidate: Option<u64>,
    /// Latest steps, oldest first.
    pub steps: VecDeque<RolloutStep>,
}

impl RolloutView {
    /// Takes in one step; where the rollout stands follows the newest step
    /// by the learner's clock (a late copy of an older one changes only the list).
    pub fn apply(&mut self, s: RolloutStep) {
        if self.steps.back().is_none_or(|last| s.t_s >= last.t_s) {
            self.canary = Some(s.canary.to_string());
            self.fleet_version = s.fleet_version;
            self.candidate = s.candidate;
        }
        self.steps.push_back(s);
        while self.steps.len() > ROLLOUT_HISTORY {
            self.steps.pop_front();
        }
    }

    /// The state without the list (for the dashboard's once-a-second frame).
    pub fn summary(&self) -> RolloutSummary {
        RolloutSummary {
            canary: self.canary.clone(),
            fleet_version: self.fleet_version,
            candidate: self.candidate,
            last: self.steps.back().cloned(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutSummary {
    pub canary: Option<String>,
    pub fleet_version: Option<u64>,
    pub candidate: Option<u64>,
    pub last: Option<RolloutStep>,
}

/// The audit trail's row for a step: by the learner, what it did to which
/// version at which robot, and why.
pub fn audit_event(s: &RolloutStep, wall_unix_s: f64) -> AuditEvent {
    AuditEvent::Note {
        user: LEARNER_USER.into(),
        role: None,
        kind: "rollout",
        action: format!("{} v{}", s.step.as_str(), s.version),
        detail: serde_json::json!({
            "version": s.version,
            "canary": s.canary,
            "step": s.step,
            "why": s.detail,
            "t_s": s.t_s,
            "fleet_version": s.fleet_version,
            "candidate": s.candidate,
        })
        .to_string(),
        outcome: "ok".into(),
        wall_unix_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::{Id, RolloutStepKind};

    fn step(t_s: f64, version: u64, kind: RolloutStepKind, fleet: u64) -> RolloutStep {
        RolloutStep {
            t_s,
            version,
            canary: Id::new("r1").expect("id"),
            step: kind,
            detail: String::new(),
            fleet_version: Some(fleet),
            candidate: (kind != RolloutStepKind::Promoted).then_some(version),
        }
    }

    #[test]
    fn the_newest_step_says_where_the_rollout_stands_and_the_list_is_bounded() {
        let mut v = RolloutView::default();
        v.apply(step(10.0, 5, RolloutStepKind::Offered, 4));
        v.apply(step(70.0, 5, RolloutStepKind::Promoted, 5));
        assert_eq!((v.fleet_version, v.candidate), (Some(5), None));
        // A late copy of an older step is listed but moves nothing back.
        v.apply(step(20.0, 5, RolloutStepKind::InUse, 4));
        assert_eq!((v.fleet_version, v.candidate), (Some(5), None));
        for i in 0..100 {
            v.apply(step(100.0 + f64::from(i), 6, RolloutStepKind::Offered, 5));
        }
        assert_eq!(v.steps.len(), ROLLOUT_HISTORY);
        assert_eq!(v.summary().candidate, Some(6));
    }
}
