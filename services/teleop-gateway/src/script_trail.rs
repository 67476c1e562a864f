//! How the scripted operator's 10 Hz stream enters the audit trail: by
//! windows of at most [`MAX_COMMANDS`] consecutive numbers stamped within
//! [`MAX_SPAN_S`], not a row per command. A window's row is recorded durably
//! before its first command leaves and declares that range, so a gateway
//! killed mid-window still sent nothing the trail does not cover; its summary
//! (count, speeds asked) is recorded when the next command does not fit, when
//! a person's command takes the next number, when the script yields, or at
//! shutdown. Pure: the task records what this returns.

use ward_proto::Action;

use crate::audit::AuditEvent;
use crate::state::unix_now_s;

/// Most commands one window covers (10 s of the 10 Hz script).
pub const MAX_COMMANDS: u64 = 100;
/// Longest span of stamps one window covers, s.
pub const MAX_SPAN_S: f64 = 10.0;

#[derive(Debug, Clone)]
struct Window {
    first_seq: u64,
    first_at_s: f64,
    last_seq: u64,
    last_at_s: f64,
    count: u64,
    speed_min_mps: f64,
    speed_max_mps: f64,
    other_actions: u64,
}

/// The open window on one key, if any.
#[derive(Debug, Clone)]
pub struct ScriptTrail {
    key: String,
    open: Option<Window>,
}

/// What to record before a scripted command leaves: the summary of the
/// window it does not fit in, then (durably) the new window it opens.
#[derive(Debug, Default)]
pub struct Admit {
    pub close: Option<AuditEvent>,
    pub open: Option<AuditEvent>,
}

impl ScriptTrail {
    pub fn new(key: String) -> ScriptTrail {
        ScriptTrail { key, open: None }
    }

    /// Takes scripted command `seq`, stamped `at_s`, about to leave.
    pub fn admit(&mut self, seq: u64, at_s: f64, action: &Action) -> Admit {
        let fits = self.open.as_ref().is_some_and(|w| {
            seq == w.last_seq + 1
                && seq < w.first_seq + MAX_COMMANDS
                && at_s >= w.last_at_s
                && at_s <= w.first_at_s + MAX_SPAN_S
        });
        let mut out = Admit::default();
        if !fits {
            out.close = self.close();
            self.open = Some(Window {
                first_seq: seq,
                first_at_s: at_s,
                last_seq: seq,
                last_at_s: at_s,
                count: 0,
                speed_min_mps: f64::INFINITY,
                speed_max_mps: f64::NEG_INFINITY,
                other_actions: 0,
            });
            out.open = Some(AuditEvent::ScriptWindow {
                key: self.key.clone(),
                seq,
                first_at_s: at_s,
                max_commands: MAX_COMMANDS,
                max_span_s: MAX_SPAN_S,
                wall_unix_s: unix_now_s(),
            });
        }
        if let Some(w) = self.open.as_mut() {
            w.last_seq = seq;
            w.last_at_s = at_s;
            w.count += 1;
            match action {
                Action::Speed { v_mps } => {
                    w.speed_min_mps = w.speed_min_mps.min(*v_mps);
                    w.speed_max_mps = w.speed_max_mps.max(*v_mps);
                }
                Action::Stop => {
                    w.speed_min_mps = w.speed_min_mps.min(0.0);
                    w.speed_max_mps = w.speed_max_mps.max(0.0);
                }
                _ => w.other_actions += 1,
            }
        }
        out
    }

    /// Closes the open window: its summary, to record.
    pub fn close(&mut self) -> Option<AuditEvent> {
        let w = self.open.take()?;
        let speeds = w.speed_min_mps <= w.speed_max_mps;
        Some(AuditEvent::ScriptSummary {
            key: self.key.clone(),
            seq: w.first_seq,
            seq_last: w.last_seq,
            sent_last_s: w.last_at_s,
            count: w.count,
            detail: serde_json::json!({
                "first_at_s": w.first_at_s,
                "speed_min_mps": speeds.then_some(w.speed_min_mps),
                "speed_max_mps": speeds.then_some(w.speed_max_mps),
                "other_actions": w.other_actions,
            })
            .to_string(),
            wall_unix_s: unix_now_s(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn speed(v: f64) -> Action {
        Action::Speed { v_mps: v }
    }

    fn summary(e: Option<AuditEvent>) -> (u64, u64, u64) {
        match e {
            Some(AuditEvent::ScriptSummary {
                seq,
                seq_last,
                count,
                ..
            }) => (seq, seq_last, count),
            other => panic!("not a summary: {other:?}"),
        }
    }

    #[test]
    fn a_window_holds_ten_seconds_of_consecutive_commands() {
        let mut t = ScriptTrail::new("k".into());
        let first = t.admit(0, 100.0, &speed(0.5));
        assert!(first.close.is_none());
        assert!(matches!(
            first.open,
            Some(AuditEvent::ScriptWindow {
                seq: 0,
                max_commands: MAX_COMMANDS,
                ..
            })
        ));
        for s in 1..MAX_COMMANDS {
            let a = t.admit(s, 100.0 + s as f64 * 0.1, &speed(0.4));
            assert!(a.open.is_none() && a.close.is_none(), "{s}");
        }
        // The 101st opens the next window and closes this one.
        let next = t.admit(MAX_COMMANDS, 110.0, &speed(0.5));
        assert_eq!(summary(next.close), (0, MAX_COMMANDS - 1, MAX_COMMANDS));
        assert!(next.open.is_some());
    }

    #[test]
    fn a_gap_in_numbers_or_a_long_pause_starts_a_new_window() {
        let mut t = ScriptTrail::new("k".into());
        t.admit(0, 0.0, &speed(0.5));
        t.admit(1, 0.1, &speed(0.5));
        // A person's command took number 2.
        let a = t.admit(3, 0.3, &speed(0.5));
        assert_eq!(summary(a.close), (0, 1, 2));
        let b = t.admit(4, 30.0, &Action::Stop);
        assert_eq!(summary(b.close), (3, 3, 1));
        let Some(AuditEvent::ScriptSummary { detail, .. }) = t.close() else {
            panic!("open window");
        };
        assert!(detail.contains("\"speed_max_mps\":0.0"), "{detail}");
        assert!(t.close().is_none());
    }
}
