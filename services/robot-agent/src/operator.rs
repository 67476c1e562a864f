//! [`OperatorLink`]: the robot's side of the operator's commands — the mode,
//! the latest speed command and its age, the E-stop (latched, released only
//! as [`crate::authority`] allows, like a mode change), the staleness check that
//! keeps a late command from rolling the robot back, and the acks owed for
//! every command and E-stop taken in. The agent decodes, this decides.
//!
//! A command numbered below the newest taken from its sender is stale (late
//! or a duplicate), unless the sender issued it later (Ward clock): then the
//! sender restarted and numbers from 0 again. Its new run's commands are
//! taken, not dropped as stale until the numbers catch up, and the dead run's
//! still in flight are stale.

use std::collections::HashMap;
use ward_proto::{
    AckOutcome, Action, CommandAck, CommandSample, EStop, Envelope, Goal, Id, LastCommand, Mode,
    OperatorCommand,
};

use ward_runtime::{SeqEvent, SeqTracker};

use crate::authority::{Authority, Refusal};

/// A speed command as received: what was asked, and when it was issued.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceivedCommand {
    pub v_mps: f64,
    pub issued_at_s: f64,
}

/// An ack owed to the sender of a command or E-stop, sent with the next tick's outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct PendingAck {
    pub cmd_src: String,
    pub cmd_seq: u64,
    pub issued_at_s: f64,
    pub outcome: AckOutcome,
}

impl PendingAck {
    /// The ack message, applied at `applied_at_s`.
    pub fn to_ack(self, robot: Id, applied_at_s: f64) -> CommandAck {
        CommandAck {
            robot,
            cmd_src: self.cmd_src,
            cmd_seq: self.cmd_seq,
            issued_at_s: self.issued_at_s,
            applied_at_s,
            outcome: self.outcome,
        }
    }
}

/// What an accepted command asks of the rest of the robot.
#[derive(Debug, Clone, PartialEq)]
pub enum Applied {
    /// A speed command (the controller may learn from it); `new_operator`:
    /// the first from this operator since another's (or the first at all).
    Speed {
        sample: CommandSample,
        new_operator: bool,
    },
    /// Drive to this end of the route.
    Goal(Goal),
    /// Taken in here (stop, mode) or rejected as stale.
    Nothing,
    /// A mode change without the authority it needs (acked as rejected).
    Refused(Refusal),
}

/// Most command senders whose clocks are kept.
pub const MAX_SENDERS: usize = 1024;

/// When one sender's commands were issued, Ward clock s.
#[derive(Debug, Clone, Copy, Default)]
struct SenderClock {
    /// The newest command taken.
    newest_issued_s: Option<f64>,
    /// The first command of its current run, once it has restarted.
    run_start_s: Option<f64>,
}

#[derive(Debug)]
pub struct OperatorLink {
    pub mode: Mode,
    authority: Authority,
    last_cmd: Option<ReceivedCommand>,
    /// Who issued the last speed command taken (the command's `operator`).
    speed_operator: Option<String>,
    pending_acks: Vec<PendingAck>,
    seq: SeqTracker,
    /// Per (sender, key): when its commands were issued.
    senders: HashMap<(String, String), SenderClock>,
    /// Senders seen numbering from the start again (restarted).
    pub sender_restarts: u64,
}

impl OperatorLink {
    /// Gives motion back as `authority` allows.
    pub fn new(authority: Authority) -> Self {
        OperatorLink {
            mode: Mode::Assisted,
            authority,
            last_cmd: None,
            speed_operator: None,
            pending_acks: Vec::new(),
            seq: SeqTracker::default(),
            senders: HashMap::new(),
            sender_restarts: 0,
        }
    }

    /// The E-stop holds the robot.
    pub fn estop(&self) -> bool {
        self.authority.engaged()
    }

    /// Releases and mode changes refused since start.
    pub fn refused(&self) -> u64 {
        self.authority.refused
    }

    /// Sequence gaps seen in the command stream.
    pub fn gaps(&self) -> u64 {
        self.seq.gaps
    }

    /// An E-stop that arrived when the robot's clock read `now_s`: an engage
    /// takes effect on the very next control tick, whatever the controller;
    /// a release only if [`Authority::release`] takes it.
    pub fn on_estop(&mut self, env: Envelope<EStop>, now_s: f64) -> Result<(), Refusal> {
        let e = &env.body;
        let r = match e.engaged {
            true => {
                self.authority.engage(e.issued_at_s, now_s);
                Ok(())
            }
            false => self.authority.release(e, e.issued_at_s),
        };
        self.pending_acks.push(PendingAck {
            cmd_src: env.src,
            cmd_seq: env.seq,
            issued_at_s: e.issued_at_s,
            outcome: outcome_of(&r),
        });
        r
    }

    /// A command that arrived on `key`.
    pub fn on_command(&mut self, key: &str, env: Envelope<OperatorCommand>) -> Applied {
        let ev = self.seq.observe(&env.src, key, env.seq);
        let cmd = env.body;
        let id = (env.src.clone(), key.to_string());
        if self.senders.len() >= MAX_SENDERS && !self.senders.contains_key(&id) {
            // Sender names come from the bus: forget the one that issued least recently.
            let quietest = self
                .senders
                .iter()
                .min_by(|a, b| {
                    let t = |c: &SenderClock| c.newest_issued_s.unwrap_or(f64::NEG_INFINITY);
                    t(a.1).total_cmp(&t(b.1))
                })
                .map(|(k, _)| k.clone());
            if let Some(k) = quietest {
                self.senders.remove(&k);
            }
        }
        let clock = self.senders.entry(id).or_default();
        let (newest, run_start) = (clock.newest_issued_s, clock.run_start_s);
        // A command older than one already applied must not roll the robot
        // back: numbered below the newest and not issued later (late or
        // duplicate), or issued before its sender's restart (a dead run's).
        let stale = (ev == SeqEvent::Stale && newest.is_none_or(|t| cmd.issued_at_s <= t))
            || run_start.is_some_and(|r| cmd.issued_at_s < r);
        if ev == SeqEvent::Stale && !stale {
            // Numbered below what came before but issued later: the sender restarted.
            self.seq.rebase(&env.src, key, env.seq);
            clock.run_start_s = Some(cmd.issued_at_s);
            self.sender_restarts += 1;
            tracing::info!(src = %env.src, key, seq = env.seq, "command sender restarted: its numbering began again");
        }
        let (outcome, applied) = match stale {
            true => (
                AckOutcome::Rejected {
                    reason: "stale: a newer command was already applied".into(),
                },
                Applied::Nothing,
            ),
            false => {
                clock.newest_issued_s =
                    Some(newest.map_or(cmd.issued_at_s, |t| t.max(cmd.issued_at_s)));
                let applied = match cmd.action {
                    Action::Speed { v_mps } => {
                        self.last_cmd = Some(ReceivedCommand {
                            v_mps,
                            issued_at_s: cmd.issued_at_s,
                        });
                        let new_operator =
                            self.speed_operator.as_deref() != Some(cmd.operator.as_str());
                        if new_operator {
                            self.speed_operator = Some(cmd.operator.clone());
                        }
                        Applied::Speed {
                            sample: CommandSample {
                                issued_at_s: cmd.issued_at_s,
                                v_mps,
                            },
                            new_operator,
                        }
                    }
                    Action::Stop => {
                        self.last_cmd = Some(ReceivedCommand {
                            v_mps: 0.0,
                            issued_at_s: cmd.issued_at_s,
                        });
                        Applied::Nothing
                    }
                    Action::SetMode { mode } => match self.authority.grant(&cmd, cmd.issued_at_s) {
                        Ok(()) => {
                            self.mode = mode;
                            Applied::Nothing
                        }
                        Err(r) => Applied::Refused(r),
                    },
                    Action::SetGoal { goal } => Applied::Goal(goal),
                };
                let outcome = match &applied {
                    Applied::Refused(r) => outcome_of(&Err(r.clone())),
                    _ => AckOutcome::Applied,
                };
                (outcome, applied)
            }
        };
        if let SeqEvent::Gap { missing } = ev {
            tracing::debug!(missing, "operator command sequence gap");
        }
        self.pending_acks.push(PendingAck {
            cmd_src: env.src,
            cmd_seq: env.seq,
            issued_at_s: cmd.issued_at_s,
            outcome,
        });
        applied
    }

    /// The latest speed command, 0 without one, m/s.
    pub fn command_mps(&self) -> f64 {
        self.last_cmd.map_or(0.0, |c| c.v_mps)
    }

    /// The latest speed command and how late it is at `now_s`.
    pub fn last_command(&self, now_s: f64) -> Option<LastCommand> {
        self.last_cmd.map(|c| LastCommand {
            v_mps: c.v_mps,
            issued_at_s: c.issued_at_s,
            age_s: now_s - c.issued_at_s,
        })
    }

    /// The acks owed, oldest first.
    pub fn take_acks(&mut self) -> std::vec::Drain<'_, PendingAck> {
        self.pending_acks.drain(..)
    }
}

fn outcome_of(r: &Result<(), Refusal>) -> AckOutcome {
    match r {
        Ok(()) => AckOutcome::Applied,
        Err(e) => AckOutcome::Rejected {
            reason: format!("unauthorized: {e}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn speed(seq: u64, issued_at_s: f64, v_mps: f64) -> Envelope<OperatorCommand> {
        Envelope {
            v: 1,
            src: "teleop-gateway/main".into(),
            seq,
            stamp_s: issued_at_s,
            body: OperatorCommand {
                robot: Id::new("r1").expect("id"),
                operator: "op".into(),
                issued_at_s,
                action: Action::Speed { v_mps },
                seal: None,
            },
        }
    }

    fn taken(a: Applied) -> bool {
        matches!(a, Applied::Speed { .. })
    }

    #[test]
    fn a_late_command_is_stale_but_a_restarted_sender_is_heard() {
        let mut link = OperatorLink::new(Authority::new(Vec::new(), None));
        let k = "ward/gh1/robot/r1/cmd";
        for i in 0..5 {
            assert!(taken(link.on_command(k, speed(i, 10.0 + i as f64, 0.5))));
        }
        // Reordered: number 2 again, issued before the newest: never applied.
        assert!(!taken(link.on_command(k, speed(2, 12.0, 0.1))));
        assert_eq!(link.command_mps(), 0.5);
        // The gateway restarts and numbers from 0, issuing later on the Ward clock.
        assert!(taken(link.on_command(k, speed(0, 30.0, 0.8))));
        assert!(taken(link.on_command(k, speed(1, 30.5, 0.9))));
        assert_eq!((link.command_mps(), link.sender_restarts), (0.9, 1));
        // A late one of the first run is still stale, and the same message twice too.
        assert!(!taken(link.on_command(k, speed(4, 14.0, 0.1))));
        assert!(!taken(link.on_command(k, speed(1, 30.5, 0.9))));
        assert_eq!(link.sender_restarts, 1);
        let outcomes: Vec<bool> = link
            .take_acks()
            .map(|a| a.outcome == AckOutcome::Applied)
            .collect();
        assert_eq!(outcomes.iter().filter(|a| !**a).count(), 3);
        assert_eq!(outcomes.len(), 10);
    }

    #[test]
    fn a_mode_change_needs_a_trusted_seal_and_a_release_too() {
        let key = ward_proto::SealKey::from_secret([1; 32]);
        let mut link = OperatorLink::new(Authority::new(vec![key.public()], None));
        let k = "ward/gh1/robot/r1/cmd";
        let mode = |seq: u64, at: f64, sealed: bool| {
            let mut e = speed(seq, at, 0.0);
            e.body.action = Action::SetMode { mode: Mode::Manual };
            if sealed {
                key.seal(&mut e.body, [seq as u8; 16]);
            }
            e
        };
        assert!(matches!(
            link.on_command(k, mode(0, 1.0, false)),
            Applied::Refused(_)
        ));
        assert_eq!(link.mode, Mode::Assisted);
        assert_eq!(link.on_command(k, mode(1, 2.0, true)), Applied::Nothing);
        assert_eq!(link.mode, Mode::Manual);
        let stop = |engaged: bool, at: f64, sealed: bool| {
            let mut body = EStop {
                robot: Id::new("r1").expect("id"),
                engaged,
                operator: "op".into(),
                issued_at_s: at,
                reason: String::new(),
                seal: None,
            };
            if sealed {
                key.seal(&mut body, [at as u8; 16]);
            }
            Envelope {
                v: 1,
                src: "x/1".into(),
                seq: 0,
                stamp_s: at,
                body,
            }
        };
        assert_eq!(link.on_estop(stop(true, 10.0, false), 10.0), Ok(()));
        assert!(link.estop());
        assert!(link.on_estop(stop(false, 11.0, false), 11.0).is_err());
        assert!(link.estop());
        assert_eq!(link.on_estop(stop(false, 12.0, true), 12.0), Ok(()));
        assert!(!link.estop());
        assert_eq!(link.refused(), 2);
        let rejected: Vec<String> = link
            .take_acks()
            .filter_map(|a| match a.outcome {
                AckOutcome::Rejected { reason } => Some(reason),
                AckOutcome::Applied => None,
            })
            .collect();
        assert_eq!(rejected.len(), 2);
        assert!(
            rejected
                .iter()
                .all(|r| r.starts_with("unauthorized: not sealed")),
            "{rejected:?}"
        );
    }
}
