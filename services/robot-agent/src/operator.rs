//! [`OperatorLink`]: the robot's side of the operator's commands — the mode,
//! the latest speed command and its age, the E-stop, the staleness check that
//! keeps a late command from rolling the robot back, and the acks owed for
//! every command and E-stop taken in. Pure: the agent decodes, this decides.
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
#[derive(Debug, Clone, Copy, PartialEq)]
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
}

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
    pub estop: bool,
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

impl Default for OperatorLink {
    fn default() -> Self {
        OperatorLink {
            mode: Mode::Assisted,
            estop: false,
            last_cmd: None,
            speed_operator: None,
            pending_acks: Vec::new(),
            seq: SeqTracker::default(),
            senders: HashMap::new(),
            sender_restarts: 0,
        }
    }
}

impl OperatorLink {
    /// Sequence gaps seen in the command stream.
    pub fn gaps(&self) -> u64 {
        self.seq.gaps
    }

    /// An E-stop: takes effect on the very next control tick, whatever the controller.
    pub fn on_estop(&mut self, env: Envelope<EStop>) {
        self.estop = env.body.engaged;
        self.pending_acks.push(PendingAck {
            cmd_src: env.src,
            cmd_seq: env.seq,
            issued_at_s: env.body.issued_at_s,
            outcome: AckOutcome::Applied,
        });
    }

    /// A command that arrived on `key`.
    pub fn on_command(&mut self, key: &str, env: Envelope<OperatorCommand>) -> Applied {
        let ev = self.seq.observe(&env.src, key, env.seq);
        let cmd = env.body;
        let clock = self
            .senders
            .entry((env.src.clone(), key.to_string()))
            .or_default();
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
                    Action::SetMode { mode } => {
                        self.mode = mode;
                        Applied::Nothing
                    }
                    Action::SetGoal { goal } => Applied::Goal(goal),
                };
                (AckOutcome::Applied, applied)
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
            },
        }
    }

    fn taken(a: Applied) -> bool {
        matches!(a, Applied::Speed { .. })
    }

    #[test]
    fn a_late_command_is_stale_but_a_restarted_sender_is_heard() {
        let mut link = OperatorLink::default();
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
}
