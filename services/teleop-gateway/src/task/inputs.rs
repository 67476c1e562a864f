//! The dashboard's inputs on the bus task: a command or an E-stop from an
//! HTTP request, checked against the control lease, stamped, published and
//! audited, with the answer sent back to the request.

use std::sync::Arc;
use std::time::Instant;

use ward_proto::{Action, EStop};
use ward_runtime::Outbox;

use super::{speed_of, TeleopGateway};
use crate::audit::AuditEvent;
use crate::control::{action_label, Refusal, Role};
use crate::state::{unix_now_s, HumanCmd, Input, Sent, VRef};

impl TeleopGateway {
    /// A dashboard command or E-stop: checked against the control lease under
    /// its lock, stamped, published, audited.
    pub(super) fn on_input(&mut self, input: Input, out: &mut Outbox) {
        let Some(l) = &self.link else { return };
        let shared = Arc::clone(&l.shared);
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
                shared.control().check_drive(user, *role),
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
                shared.control().check_estop(user, *role, *engaged),
            ),
        };
        let needs_seal = match &input {
            Input::Command { action, .. } => matches!(action, Action::SetMode { .. }),
            Input::EStop { engaged, .. } => !engaged,
        };
        let stamp = check
            .and_then(|()| self.check_sealable(needs_seal))
            .and_then(|()| {
                shared.view().clock.issue(now).ok_or_else(|| {
                    Refusal::NotReady(
                        "the gateway has not learnt the Ward clock yet (no simulator stamp seen)"
                            .into(),
                    )
                })
            });
        let result = stamp.map(|issued_at_s| {
            let (key, seq) = match &input {
                Input::Command { action, .. } => {
                    // This command takes the next number: the script's window ends before it.
                    if let Some(e) = self.script_trail.close() {
                        shared.audit.record(e);
                    }
                    let seq = self.submit(&user, issued_at_s, *action, out);
                    (self.cmd_key.clone(), seq)
                }
                Input::EStop {
                    engaged, reason, ..
                } => {
                    let mut e = EStop {
                        robot: self.cfg.robot.clone(),
                        engaged: *engaged,
                        operator: user.clone(),
                        issued_at_s,
                        reason: reason.clone(),
                        seal: None,
                    };
                    if !engaged {
                        self.seal(&mut e);
                    }
                    let seq = out.publish_numbered(&self.estop_key, issued_at_s, &e);
                    self.sent.inc();
                    (self.estop_key.clone(), seq)
                }
            };
            Sent {
                seq,
                issued_at_s,
                key,
            }
        });
        let wall = unix_now_s();
        match &result {
            Ok(s) => {
                shared.audit.record_durable(AuditEvent::Sent {
                    user: user.clone(),
                    role: Some(role.as_str().into()),
                    kind,
                    action: label.clone(),
                    detail,
                    key: s.key.clone(),
                    seq: s.seq,
                    sent_at_s: s.issued_at_s,
                    wall_unix_s: wall,
                });
                let mut v = shared.view();
                v.counts.human_sent += 1;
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
            Err(r) => shared.audit.record(AuditEvent::Note {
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
        };
        // The requester may have gone (closed connection): nothing to tell.
        let _ = reply.send(result);
    }
}

fn role_str(r: Role) -> String {
    r.as_str().to_string()
}
