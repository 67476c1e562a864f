//! The dashboard's inputs on the bus task: a command or an E-stop from an
//! HTTP request, checked against the control lease, stamped, published and
//! audited, with the answer sent back to the request.

use std::sync::Arc;
use std::time::Instant;

use ward_proto::{Action, EStop, Id};
use ward_runtime::Outbox;

use super::{speed_of, TeleopGateway};
use crate::audit::AuditEvent;
use crate::control::{action_label, EStopScope, Refusal, Role};
use crate::fleet::FleetView;
use crate::state::{unix_now_s, HumanCmd, Input, Sent, VRef};

impl TeleopGateway {
    /// A dashboard command or E-stop: checked against the control lease under
    /// its lock, stamped, published, audited.
    /// Without a dashboard (a home station serving another station's user)
    /// there is nothing to audit or show here: the asking station audits.
    pub(super) fn on_input(&mut self, input: Input, out: &mut Outbox) {
        let shared = self.link.as_ref().map(|l| Arc::clone(&l.shared));
        let now = Instant::now();
        let (user, role, kind, label, detail, check) = match &input {
            Input::Command {
                user, role, action, ..
            } => (
                user.clone(),
                *role,
                "command",
                action_label(action),
                serde_json::to_string(action).unwrap_or_default(),
                self.control().check_drive(user, *role),
            ),
            Input::EStop {
                user,
                role,
                engaged,
                reason,
                ..
            } => (
                user.clone(),
                *role,
                "estop",
                if *engaged {
                    "e-stop engage"
                } else {
                    "e-stop release"
                }
                .to_string(),
                serde_json::json!({"engaged": engaged, "reason": reason}).to_string(),
                self.control().check_estop(user, *role, *engaged),
            ),
            // Relayed and lifecycle inputs are the bus task's (see `on_wake`).
            Input::Station { .. } | Input::UserGone { .. } => return,
        };
        let needs_seal = match &input {
            Input::Command { action, .. } => matches!(action, Action::SetMode { .. }),
            Input::EStop { engaged, .. } => !engaged,
            Input::Station { .. } | Input::UserGone { .. } => false,
        };
        let targets = match (&input, &shared) {
            (Input::EStop { scope, engaged, .. }, Some(sh)) => {
                self.estop_targets(scope, *engaged, &sh.view().fleet)
            }
            (Input::EStop { scope, engaged, .. }, None) => {
                self.estop_targets(scope, *engaged, &FleetView::default())
            }
            _ => Ok(Vec::new()),
        };
        let stamp = check
            .and(targets)
            .and_then(|t| self.check_sealable(needs_seal).map(|()| t))
            .and_then(|t| {
                let at = self.issue_stamp(now).ok_or_else(|| {
                    Refusal::NotReady(
                        "the gateway has not learnt the Ward clock yet (no simulator stamp seen)"
                            .into(),
                    )
                })?;
                Ok((at, t))
            });
        // One message per robot: a command or an E-stop for this gateway's
        // robot, or an engage for each robot it is for (its own first).
        let result = stamp.map(|(issued_at_s, targets)| match &input {
            Input::Command { action, .. } => {
                // This command takes the next number: the script's window ends before it.
                if let (Some(sh), Some(e)) = (&shared, self.script_trail.close()) {
                    sh.audit.record(e);
                }
                let seq = self.submit(&user, issued_at_s, *action, out);
                vec![Sent {
                    seq,
                    issued_at_s,
                    key: self.cmd_key.clone(),
                }]
            }
            Input::EStop {
                engaged, reason, ..
            } => targets
                .into_iter()
                .map(|robot| {
                    let key = self.estop_key_of(&robot);
                    let mut e = EStop {
                        robot,
                        engaged: *engaged,
                        operator: user.clone(),
                        issued_at_s,
                        reason: reason.clone(),
                        seal: None,
                    };
                    if !engaged {
                        self.seal(&mut e);
                    }
                    let seq = out.publish_numbered(&key, issued_at_s, &e);
                    self.sent.inc();
                    Sent {
                        seq,
                        issued_at_s,
                        key,
                    }
                })
                .collect(),
            Input::Station { .. } | Input::UserGone { .. } => Vec::new(),
        });
        let wall = unix_now_s();
        match (&result, &shared) {
            (_, None) => {}
            (Ok(sent), Some(shared)) => {
                for s in sent {
                    shared.audit.record_durable(AuditEvent::Sent {
                        user: user.clone(),
                        role: Some(role.as_str().into()),
                        kind,
                        action: label.clone(),
                        detail: detail.clone(),
                        key: s.key.clone(),
                        seq: s.seq,
                        sent_at_s: s.issued_at_s,
                        wall_unix_s: wall,
                    });
                }
                let mut v = shared.view();
                v.counts.human_sent += sent.len() as u64;
                if let Some(s) = sent.first() {
                    v.last_human = Some(HumanCmd {
                        user: user.clone(),
                        kind,
                        action: label,
                        seq: s.seq,
                        issued_at_s: s.issued_at_s,
                        applied_at_s: None,
                        outcome: None,
                    });
                    if let Input::Command { action, .. } = &input {
                        if let Some(r) = speed_of(action) {
                            v.push_v_ref(VRef {
                                v_mps: r,
                                by: user.clone(),
                                issued_at_s: s.issued_at_s,
                            });
                        }
                    }
                }
            }
            (Err(r), Some(shared)) => shared.audit.record(AuditEvent::Note {
                user: user.clone(),
                role: Some(role_str(role)),
                kind,
                action: label,
                detail,
                outcome: format!("refused: {r}"),
                wall_unix_s: wall,
            }),
        }
        let reply = match input {
            Input::Command { reply, .. } | Input::EStop { reply, .. } => reply,
            Input::Station { .. } | Input::UserGone { .. } => return,
        };
        // The requester may have gone (closed connection): nothing to tell.
        // An E-stop for several robots answers with its own robot's message.
        let _ = reply.send(result.and_then(|sent| {
            sent.into_iter()
                .next()
                .ok_or_else(|| Refusal::Invalid("no robot to send to".into()))
        }));
    }

    /// The robots an E-stop of `scope` goes to: any robot the fleet view
    /// knows for an engage (stopping is always safe), only this gateway's
    /// for a release (another robot's release is relayed to its own gateway,
    /// which holds its lease and its operator key).
    fn estop_targets(
        &self,
        scope: &EStopScope,
        engaged: bool,
        fleet: &FleetView,
    ) -> Result<Vec<Id>, Refusal> {
        let own = &self.cfg.robot;
        let targets = match scope {
            EStopScope::Own => vec![own.clone()],
            EStopScope::Robot(r) if r == own || fleet.robots().any(|f| f == r) => vec![r.clone()],
            EStopScope::Robot(r) => {
                return Err(Refusal::Invalid(format!(
                    "robot {r} is not in the fleet view: no report of it has reached this gateway"
                )))
            }
            EStopScope::All => std::iter::once(own.clone())
                .chain(fleet.robots().filter(|r| *r != own).cloned())
                .collect(),
        };
        if !engaged && targets.iter().any(|t| t != own) {
            return Err(Refusal::Invalid(format!(
                "a release goes to one robot at a time: name it ({own} is this gateway's own)"
            )));
        }
        Ok(targets)
    }
}

fn role_str(r: Role) -> String {
    r.as_str().to_string()
}
