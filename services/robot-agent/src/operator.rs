//! [`OperatorLink`]: the robot's side of the operator's commands — the mode,
//! the latest speed command and its age, the E-stop, the sequence check that
//! keeps a stale command from rolling the robot back, and the acks owed for
//! every command and E-stop taken in. Pure: the agent decodes, this decides.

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
    /// A speed command (the controller may learn from it).
    Speed(CommandSample),
    /// Drive to this end of the route.
    Goal(Goal),
    /// Taken in here (stop, mode) or rejected as stale.
    Nothing,
}

#[derive(Debug)]
pub struct OperatorLink {
    pub mode: Mode,
    pub estop: bool,
    last_cmd: Option<ReceivedCommand>,
    pending_acks: Vec<PendingAck>,
    seq: SeqTracker,
}

impl Default for OperatorLink {
    fn default() -> Self {
        OperatorLink {
            mode: Mode::Assisted,
            estop: false,
            last_cmd: None,
            pending_acks: Vec::new(),
            seq: SeqTracker::default(),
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
        let (outcome, applied) = match ev {
            // A command older than one already applied must not roll the robot back.
            SeqEvent::Stale => (
                AckOutcome::Rejected {
                    reason: "stale: a newer command was already applied".into(),
                },
                Applied::Nothing,
            ),
            SeqEvent::InOrder | SeqEvent::Gap { .. } => {
                let applied = match cmd.action {
                    Action::Speed { v_mps } => {
                        self.last_cmd = Some(ReceivedCommand {
                            v_mps,
                            issued_at_s: cmd.issued_at_s,
                        });
                        Applied::Speed(CommandSample {
                            issued_at_s: cmd.issued_at_s,
                            v_mps,
                        })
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
