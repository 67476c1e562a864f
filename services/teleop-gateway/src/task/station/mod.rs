//! One control lease per robot, whichever dashboard drives it. Every
//! gateway is its robot's home station: it holds that robot's lease and is
//! the only sender of its commands. A dashboard user who picks another robot
//! has their requests relayed, over `robot/<robot>/station/request`, to that
//! robot's home station, which checks them against its lease exactly as its
//! own dashboard's, sends what is due and answers on the asking station's
//! `station/reply`. The asking station renews the leases its users hold
//! elsewhere; the home station lets a lease lapse when the renewals stop.
//!
//! A home station takes the asking station's word for who the user is and
//! what role they have: the router's ACL decides which stations may ask.

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use tokio::sync::oneshot;
use ward_proto::{
    Action, Envelope, Id, StationOp, StationOutcome, StationReply, StationRequest, StationSent,
};
use ward_runtime::Outbox;

use super::TeleopGateway;
use crate::audit::AuditEvent;
use crate::control::{self, EStopScope, Refusal, Role, RENEW_EVERY_S};
use crate::state::{unix_now_s, Driver, Input, Sent, StationDone};

/// How long a relayed request waits for the home station's answer.
pub const STATION_TIMEOUT: Duration = Duration::from_secs(4);
/// How often the task looks after its leases and relays, s.
pub const UPKEEP_S: f64 = 0.5;

type Reply = oneshot::Sender<Result<StationDone, Refusal>>;

struct Pending {
    robot: Id,
    user: String,
    role: Role,
    op: StationOp,
    since: Instant,
    /// None for the station's own renewals and give-backs.
    reply: Option<Reply>,
}

/// The asking side: requests in flight, and the leases this station's users
/// hold on other robots (which it renews).
#[derive(Default)]
pub(super) struct Relay {
    next_id: u64,
    pending: HashMap<u64, Pending>,
    held: BTreeMap<Id, (String, Role)>,
    last_renew: Option<Instant>,
}

impl TeleopGateway {
    /// A request from another station about this gateway's robot.
    pub(super) fn on_station_request(&mut self, env: Envelope<StationRequest>, out: &mut Outbox) {
        let req = env.body;
        let user = format!("{}@{}", req.user, req.station);
        let result = match req.role.parse::<Role>() {
            Ok(role) => self.serve(&user, role, &req.op, out),
            Err(e) => Err(Refusal::Invalid(e)),
        };
        let (holder, since_unix_s) = match self.control().holder() {
            Some(h) => (Some(h.user.clone()), Some(h.since_unix_s)),
            None => (None, None),
        };
        if let (Some(l), StationOp::Take { .. } | StationOp::Release) = (&self.link, &req.op) {
            // Commands and releases are audited where they are sent (on_input).
            l.shared.audit.record(AuditEvent::Note {
                user: user.clone(),
                role: Some(req.role.clone()),
                kind: "control",
                action: format!("{} (from {}'s station)", op_label(&req.op), req.station),
                detail: String::new(),
                outcome: match &result {
                    Ok(_) => "ok".into(),
                    Err(r) => format!("refused: {r}"),
                },
                wall_unix_s: unix_now_s(),
            });
        }
        let outcome = match result {
            Ok(sent) => StationOutcome::Done {
                holder,
                since_unix_s,
                scripted: self.cfg.scripted,
                sent: sent.map(|s| StationSent {
                    key: s.key,
                    seq: s.seq,
                    issued_at_s: s.issued_at_s,
                }),
            },
            Err(r) => StationOutcome::Refused {
                code: r.code().into(),
                reason: r.to_string(),
                holder,
            },
        };
        let reply = StationReply {
            id: req.id,
            robot: self.cfg.robot.clone(),
            station: req.station.clone(),
            outcome,
        };
        let key = self.keys.station_reply(&req.station);
        out.publish(&key, unix_now_s(), &reply);
    }

    /// Does what a remote user asks, under this robot's one lease.
    fn serve(
        &mut self,
        user: &str,
        role: Role,
        op: &StationOp,
        out: &mut Outbox,
    ) -> Result<Option<Sent>, Refusal> {
        let now = unix_now_s();
        let input = match op {
            StationOp::Take { force } => {
                return self
                    .control()
                    .take_remote(user, role, *force, now)
                    .map(|()| None)
            }
            StationOp::Release => return self.control().release(user, role).map(|()| None),
            StationOp::Renew => return self.control().renew(user, now).map(|()| None),
            StationOp::Command { action } => {
                // The same bounds as this gateway's own dashboard's.
                let action = match action {
                    Action::Speed { v_mps } => control::speed_action(*v_mps)?,
                    a => *a,
                };
                let (tx, rx) = oneshot::channel();
                (
                    Input::Command {
                        user: user.to_string(),
                        role,
                        action,
                        reply: tx,
                    },
                    rx,
                )
            }
            StationOp::EStopRelease { reason } => {
                let (tx, rx) = oneshot::channel();
                (
                    Input::EStop {
                        user: user.to_string(),
                        role,
                        engaged: false,
                        scope: EStopScope::Own,
                        reason: control::estop_reason(Some(reason))?,
                        reply: tx,
                    },
                    rx,
                )
            }
        };
        let (input, mut rx) = input;
        self.on_input(input, out);
        match rx.try_recv() {
            Ok(r) => r.map(Some),
            Err(_) => Err(Refusal::NotReady(
                "the home station did not send the command".into(),
            )),
        }
    }

    /// Relays a dashboard user's request to `robot`'s home station.
    pub(super) fn relay(
        &mut self,
        robot: Id,
        user: String,
        role: Role,
        op: StationOp,
        reply: Option<Reply>,
        out: &mut Outbox,
    ) {
        if robot == self.cfg.robot {
            if let Some(tx) = reply {
                let _ = tx.send(Err(Refusal::Invalid(
                    "this gateway is that robot's own station: ask it directly".into(),
                )));
            }
            return;
        }
        let r = &mut self.relay;
        r.next_id += 1;
        let id = r.next_id;
        let req = StationRequest {
            id,
            station: self.cfg.robot.clone(),
            robot: robot.clone(),
            user: user.clone(),
            role: role.as_str().into(),
            op: op.clone(),
        };
        out.publish(&self.keys.station_request(&robot), unix_now_s(), &req);
        r.pending.insert(
            id,
            Pending {
                robot,
                user,
                role,
                op,
                since: Instant::now(),
                reply,
            },
        );
    }

    /// A home station's answer to one of this station's requests.
    pub(super) fn on_station_reply(&mut self, rep: StationReply) {
        let Some(p) = self.relay.pending.remove(&rep.id) else {
            // Late (already answered as timed out) or not ours.
            return;
        };
        if p.robot != rep.robot {
            if let Some(tx) = p.reply {
                let _ = tx.send(Err(Refusal::NotReady(format!(
                    "the answer came from robot {}, not {}",
                    rep.robot, p.robot
                ))));
            }
            return;
        }
        let result = match rep.outcome {
            StationOutcome::Done {
                holder,
                since_unix_s,
                scripted,
                sent,
            } => Ok(StationDone {
                driver: match holder {
                    Some(user) => Driver::Human {
                        user,
                        since_unix_s: since_unix_s.unwrap_or(0.0),
                    },
                    None if scripted => Driver::Script,
                    None => Driver::Nobody,
                },
                sent: sent.map(|s| Sent {
                    seq: s.seq,
                    issued_at_s: s.issued_at_s,
                    key: s.key,
                }),
            }),
            StationOutcome::Refused {
                code,
                reason,
                holder,
            } => Err(refusal_from(&code, reason, holder, p.role, &p.op)),
        };
        let held_now = match (&p.op, &result) {
            (StationOp::Take { .. } | StationOp::Renew, Ok(_)) => Some(true),
            (StationOp::Release, Ok(_)) => Some(false),
            // Whatever the robot's station says, this user no longer drives it.
            (StationOp::Renew | StationOp::Command { .. }, Err(Refusal::HeldBy { .. }))
            | (StationOp::Renew | StationOp::Command { .. }, Err(Refusal::NotDriver)) => {
                Some(false)
            }
            _ => None,
        };
        match held_now {
            Some(true) => {
                self.relay
                    .held
                    .insert(p.robot.clone(), (p.user.clone(), p.role));
            }
            Some(false) => {
                // Only the asker's own lease: another user's refusal says nothing of it.
                let theirs = self
                    .relay
                    .held
                    .get(&p.robot)
                    .is_some_and(|(u, _)| *u == p.user);
                let lost = theirs && self.relay.held.remove(&p.robot).is_some();
                if let (true, StationOp::Renew, Some(l), Err(r)) =
                    (lost, &p.op, &self.link, &result)
                {
                    l.shared.audit.record(AuditEvent::Note {
                        user: p.user.clone(),
                        role: Some(p.role.as_str().into()),
                        kind: "control",
                        action: format!("lease on {} lost", p.robot),
                        detail: String::new(),
                        outcome: format!("refused: {r}"),
                        wall_unix_s: unix_now_s(),
                    });
                }
            }
            None => {}
        }
        self.show_held();
        if let Some(tx) = p.reply {
            let _ = tx.send(result);
        }
    }

    /// The user has no session left: give back what they hold elsewhere.
    pub(super) fn user_gone(&mut self, user: &str, out: &mut Outbox) {
        let theirs: Vec<(Id, Role)> = self
            .relay
            .held
            .iter()
            .filter(|(_, (u, _))| u == user)
            .map(|(r, (_, role))| (r.clone(), *role))
            .collect();
        for (robot, role) in theirs {
            self.relay.held.remove(&robot);
            self.relay(robot, user.into(), role, StationOp::Release, None, out);
        }
        self.show_held();
    }

    /// Runs on the task's timer and wakes: the lease of this robot lapses when
    /// its remote holder's station went quiet; this station renews what its
    /// users hold elsewhere and gives up on requests nobody answered.
    pub(super) fn station_upkeep(&mut self, out: &mut Outbox) {
        let lapsed = self.control().lapse(unix_now_s());
        if let Some(user) = lapsed {
            tracing::info!(user, "control lease lapsed: its station stopped renewing");
            if let Some(l) = &self.link {
                l.shared.audit.record(AuditEvent::Note {
                    user,
                    role: None,
                    kind: "control",
                    action: "lease lapsed".into(),
                    detail: String::new(),
                    outcome: "its station stopped renewing".into(),
                    wall_unix_s: unix_now_s(),
                });
            }
        }
        let now = Instant::now();
        let expired: Vec<u64> = self
            .relay
            .pending
            .iter()
            .filter(|(_, p)| now.duration_since(p.since) > STATION_TIMEOUT)
            .map(|(id, _)| *id)
            .collect();
        for id in expired {
            if let Some(Pending {
                robot,
                reply: Some(tx),
                ..
            }) = self.relay.pending.remove(&id)
            {
                let _ = tx.send(Err(Refusal::NotReady(format!(
                    "robot {robot}'s own station did not answer within {} s",
                    STATION_TIMEOUT.as_secs()
                ))));
            }
        }
        let due = self
            .relay
            .last_renew
            .is_none_or(|t| now.duration_since(t).as_secs_f64() >= RENEW_EVERY_S);
        if due && !self.relay.held.is_empty() {
            self.relay.last_renew = Some(now);
            let held: Vec<(Id, String, Role)> = self
                .relay
                .held
                .iter()
                .map(|(r, (u, role))| (r.clone(), u.clone(), *role))
                .collect();
            for (robot, user, role) in held {
                self.relay(robot, user, role, StationOp::Renew, None, out);
            }
        }
    }

    fn show_held(&self) {
        if let Some(l) = &self.link {
            l.shared.view().fleet.held_here = self
                .relay
                .held
                .iter()
                .map(|(r, (u, _))| (r.to_string(), u.clone()))
                .collect();
        }
    }
}

fn op_label(op: &StationOp) -> &'static str {
    match op {
        StationOp::Take { force: true } => "take (force)",
        StationOp::Take { force: false } => "take",
        StationOp::Release => "release",
        StationOp::Renew => "renew",
        StationOp::Command { .. } => "command",
        StationOp::EStopRelease { .. } => "e-stop release",
    }
}

/// The home station's refusal as this gateway's own (same code, same status).
fn refusal_from(
    code: &str,
    reason: String,
    holder: Option<String>,
    role: Role,
    op: &StationOp,
) -> Refusal {
    match code {
        "control_held" => Refusal::HeldBy {
            holder: holder.unwrap_or(reason),
        },
        "not_driver" => Refusal::NotDriver,
        "forbidden" => Refusal::Forbidden {
            role,
            what: match op {
                StationOp::Take { .. } | StationOp::Release | StationOp::Renew => "take control",
                StationOp::Command { .. } => "drive",
                StationOp::EStopRelease { .. } => "use the E-stop",
            },
        },
        "invalid_command" => Refusal::Invalid(reason),
        _ => Refusal::NotReady(reason),
    }
}

#[cfg(test)]
mod tests;
