//! The dashboard's banner: who drives (a human, the scripted operator,
//! nobody), which controller and, for the shared controllers, on which
//! guess and why, and whether commands are late. Pure: built from the view.

use serde::Serialize;
use ward_proto::Telemetry;

use crate::control::Control;
use crate::state::HumanCmd;

/// A command older than this at the robot (or unacknowledged this long at
/// the operator) is "late" and the dashboard says so.
pub const LATE_S: f64 = 2.0;

/// Who is driving, as the dashboard shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Driver {
    Human { user: String, since_unix_s: f64 },
    Script,
    Nobody,
}

pub fn driver(control: &Control, scripted: bool) -> Driver {
    match control.holder() {
        Some(h) => Driver::Human {
            user: h.user.clone(),
            since_unix_s: h.since_unix_s,
        },
        None if scripted => Driver::Script,
        None => Driver::Nobody,
    }
}

/// The "commands are late" banner.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Lateness {
    pub late: bool,
    /// How late the newest acknowledged command reached the robot (applied − issued), s.
    pub uplink_delay_s: Option<f64>,
    /// Age of the newest operator command at the robot when it last reported, s.
    pub robot_cmd_age_s: Option<f64>,
    /// How long the newest human command has been waiting for its ack, s.
    pub unacked_s: Option<f64>,
    /// How old the robot's newest telemetry is here, s.
    pub telemetry_age_s: Option<f64>,
    pub message: String,
}

/// Commands are late when they reach the robot more than [`LATE_S`] after
/// they were sent, when a human's command waits that long for its ack, or
/// when this view of the robot is that old. The message always gives the
/// age of the robot's newest command and who and what drives.
pub fn lateness(
    tel: Option<&Telemetry>,
    telemetry_age_s: Option<f64>,
    uplink_delay_s: Option<f64>,
    last_human: Option<&HumanCmd>,
    now_s: Option<f64>,
    driver: &Driver,
) -> Lateness {
    let robot_cmd_age_s = tel.and_then(|t| t.last_cmd).map(|c| c.age_s);
    let unacked_s = last_human
        .filter(|h| h.applied_at_s.is_none())
        .zip(now_s)
        .map(|(h, now)| now - h.issued_at_s);
    let who = match driver {
        Driver::Human { user, .. } => format!("operator {user}"),
        Driver::Script => "the scripted operator".to_string(),
        Driver::Nobody => "no operator".to_string(),
    };
    let ctl = tel.map_or_else(
        || "no controller reported yet".to_string(),
        |t| {
            format!(
                "controller {} ({}) is driving{}",
                t.controller.as_str(),
                crate::control::mode_str(t.mode),
                t.arbitration
                    .map_or_else(String::new, |a| arbitration_str(&a))
            )
        },
    );
    let mut why = Vec::new();
    if tel.is_none() {
        why.push("no telemetry from the robot yet".to_string());
    }
    if let Some(d) = uplink_delay_s.filter(|d| *d > LATE_S) {
        why.push(format!(
            "commands reach the robot {d:.1} s after they are sent"
        ));
    }
    if let Some(u) = unacked_s.filter(|u| *u > LATE_S) {
        why.push(format!("the last command is unacknowledged after {u:.1} s"));
    }
    if let Some(a) = telemetry_age_s.filter(|a| *a > LATE_S) {
        why.push(format!("this view of the robot is {a:.1} s old"));
    }
    let newest = match robot_cmd_age_s {
        Some(a) => format!("the robot's newest command is {a:.1} s old"),
        None if tel.is_some() => "the robot has received no command yet".to_string(),
        None => String::new(),
    };
    let late = !why.is_empty();
    let mut parts = Vec::new();
    if late {
        parts.push(format!("Commands are late: {}", why.join("; ")));
    } else {
        parts.push("Commands on time".to_string());
    }
    if !newest.is_empty() {
        parts.push(newest);
    }
    parts.push(format!("{ctl}, {who} commands."));
    Lateness {
        late,
        uplink_delay_s,
        robot_cmd_age_s,
        unacked_s,
        telemetry_age_s,
        message: parts.join("; "),
    }
}

/// Who a shared controller follows and why, for the banner.
fn arbitration_str(a: &ward_proto::Arbitration) -> String {
    let who = if a.operator_drives {
        "on the operator's newest command"
    } else if a.corrected_drives {
        "on its own prediction corrected by the newest command"
    } else {
        "on its own prediction"
    };
    let corrected = a
        .corrected_miss
        .map(|x| format!(", the corrected prediction {:.0} %", 100.0 * x))
        .unwrap_or_default();
    let shared = match (a.command_miss, a.model_miss) {
        (Some(c), Some(m)) => format!(
            " {who} (over the last 2 min of commands, the command as late as now missed by > 10 cm/s {:.0} % of the time, the prediction {:.0} %{corrected})",
            100.0 * c,
            100.0 * m
        ),
        _ => format!(" {who} (too few of this operator's commands yet to judge: the newest drives when it arrived at most 0.75 s late)"),
    };
    match a.learned {
        Some(l) => format!("{shared}; {}", learned_str(&l)),
        None => shared,
    }
}

/// Whether a learned controller's gain or the model under it drives its prediction.
fn learned_str(l: &ward_proto::LearnedGain) -> String {
    let why = match (l.gain_miss, l.base_miss) {
        (Some(g), Some(b)) => format!(
            "it missed {:.0} %, the model alone {:.0} %",
            100.0 * g,
            100.0 * b
        ),
        _ => "too few commands yet to judge".into(),
    };
    if l.gain_drives {
        format!("the learned gain on the identified model drives the prediction ({why})")
    } else {
        format!("the identified model drives the prediction without the learned gain ({why})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::test_support::tel;
    use ward_proto::ControllerKind;

    #[test]
    fn banner_says_which_guess_drives_and_why() {
        let mut t = tel(Some(30.0));
        t.controller = ControllerKind::Ddpg;
        t.arbitration = Some(ward_proto::Arbitration {
            operator_drives: false,
            command_miss: Some(0.66),
            model_miss: Some(0.32),
            corrected_drives: false,
            corrected_miss: Some(0.45),
            learned: Some(ward_proto::LearnedGain {
                gain_drives: false,
                gain_miss: Some(0.41),
                base_miss: Some(0.35),
            }),
        });
        let l = lateness(
            Some(&t),
            Some(30.0),
            Some(30.0),
            None,
            Some(40.0),
            &Driver::Script,
        );
        assert!(
            l.message
                .contains("controller ddpg (assisted) is driving on its own prediction")
                && l.message.contains("66 %")
                && l.message.contains("prediction 32 %, the corrected prediction 45 %")
                && l.message.contains("the identified model drives the prediction without the learned gain (it missed 41 %, the model alone 35 %)"),
            "{}",
            l.message
        );
        t.arbitration = Some(ward_proto::Arbitration {
            operator_drives: false,
            command_miss: Some(0.3),
            model_miss: Some(0.25),
            corrected_drives: true,
            corrected_miss: Some(0.12),
            learned: None,
        });
        let l = lateness(
            Some(&t),
            Some(0.5),
            Some(0.5),
            None,
            Some(40.0),
            &Driver::Script,
        );
        assert!(
            l.message.contains(
                "on its own prediction corrected by the newest command (over the last 2 min"
            ) && l.message.contains("the corrected prediction 12 %"),
            "{}",
            l.message
        );
        t.arbitration = Some(ward_proto::Arbitration {
            operator_drives: true,
            command_miss: None,
            model_miss: None,
            corrected_drives: false,
            corrected_miss: None,
            learned: None,
        });
        let l = lateness(
            Some(&t),
            Some(0.5),
            Some(0.5),
            None,
            Some(40.0),
            &Driver::Script,
        );
        assert!(
            l.message.contains(
                "on the operator's newest command (too few of this operator's commands yet"
            ),
            "{}",
            l.message
        );
    }

    #[test]
    fn banner_says_why_and_who() {
        // 30 s uplink: late, with the command's age, the controller and the driver.
        let t = tel(Some(30.0));
        let l = lateness(
            Some(&t),
            Some(30.0),
            Some(30.0),
            None,
            Some(40.0),
            &Driver::Script,
        );
        assert!(l.late);
        assert!(
            l.message.contains("reach the robot 30.0 s after"),
            "{}",
            l.message
        );
        assert!(
            l.message.contains("newest command is 30.0 s old"),
            "{}",
            l.message
        );
        assert!(
            l.message.contains("controller spid (assisted)"),
            "{}",
            l.message
        );
        assert!(l.message.contains("scripted operator"), "{}", l.message);
        // Fast link: on time.
        let t = tel(Some(0.1));
        let l = lateness(
            Some(&t),
            Some(0.1),
            Some(0.1),
            None,
            Some(10.1),
            &Driver::Script,
        );
        assert!(!l.late, "{}", l.message);
        // A human who sent one command a while ago on a fast link: not late, but its age is shown.
        let l = lateness(
            Some(&tel(Some(12.0))),
            Some(0.1),
            Some(0.1),
            None,
            Some(10.1),
            &Driver::Script,
        );
        assert!(!l.late && l.message.contains("12.0 s old"), "{}", l.message);
        let h = HumanCmd {
            user: "ann".into(),
            kind: "command",
            action: "stop".into(),
            seq: 0,
            issued_at_s: 5.0,
            applied_at_s: None,
            outcome: None,
        };
        let d = Driver::Human {
            user: "ann".into(),
            since_unix_s: 0.0,
        };
        let l = lateness(Some(&t), Some(0.1), Some(0.1), Some(&h), Some(10.0), &d);
        assert!(l.late);
        assert_eq!(l.unacked_s, Some(5.0));
        assert!(l.message.contains("operator ann"), "{}", l.message);
        let l = lateness(Some(&t), Some(4.0), None, None, Some(14.0), &d);
        assert!(l.late && l.message.contains("4.0 s old"), "{}", l.message);
        let l = lateness(None, None, None, None, None, &Driver::Nobody);
        assert!(
            l.late && l.message.contains("no telemetry"),
            "{}",
            l.message
        );
    }
}
