//! The robot agent: the robot's brain (SPEC §3). It reads the body's state,
//! the operator's (late) commands and the ward's IoT readings, runs one speed
//! controller (`naive`, `spid`, `oracle`; `ddpg` with the learner), follows
//! the A* route with pure pursuit, and lets nothing past the safety layer.
//!
//! Pure logic lives in [`controllers`] (one module per speed controller behind
//! one trait), [`progress`], [`odometry`], [`operator`], [`surroundings`],
//! [`motion`], [`shared_control`], [`sight`] and [`separation`], [`drive_model`], [`pursuit`], [`spid`] and [`safety`]; [`agent`] is the
//! task that wires them to the bus.

pub mod agent;
pub mod authority;
pub mod config;
pub mod controllers;
pub mod drive_model;
pub mod fleet;
pub mod motion;
pub mod odometry;
pub mod operator;
pub mod operator_hand;
pub mod operator_pace;
pub mod operator_people;
pub mod operator_start;
pub mod perception;
pub mod progress;
pub mod pursuit;
pub mod reaction;
pub mod replay;
pub mod safety;
pub mod separation;
pub mod shared_control;
pub mod sight;
pub mod spid;
pub mod surroundings;

pub use agent::{RobotAgent, SERVICE};
pub use config::AgentConfig;
/// The learned controller (its observation and action sizes size the learner).
pub use controllers::ddpg;

/// The SPID gains `ward tune-spid --scenario NAME` chose for each shipped
/// scenario, as the files it wrote (see [`spid_gains_file`]).
pub const TUNED_SPID_GAINS: [(&str, &str); 2] = [
    ("busy", include_str!("../spid_gains.toml")),
    ("paper", include_str!("../spid_gains_paper.toml")),
];

/// Where `ward tune-spid` writes a scenario's gains in the source tree.
pub fn spid_gains_file(scenario: &str) -> String {
    if scenario == "busy" {
        "services/robot-agent/spid_gains.toml".into()
    } else {
        format!("services/robot-agent/spid_gains_{scenario}.toml")
    }
}

/// The gains tuned for a shipped scenario (none: not tuned for it). The
/// shipped files are parsed by a test, so a parse error here is a build defect.
pub fn tuned_spid_gains_for(scenario: &str) -> Option<spid::SpidGains> {
    TUNED_SPID_GAINS
        .iter()
        .find(|(n, _)| *n == scenario)
        .map(|(_, text)| toml::from_str(text).expect("shipped SPID gains parse (checked by tests)"))
}

/// The gains tuned for the busy ward, the default world.
pub fn tuned_spid_gains() -> spid::SpidGains {
    tuned_spid_gains_for("busy").unwrap_or_default()
}

#[cfg(test)]
mod tests {
    #[test]
    fn shipped_spid_gains_parse() {
        for (name, text) in crate::TUNED_SPID_GAINS {
            let parsed: Result<crate::spid::SpidGains, _> = toml::from_str(text);
            let g = parsed.unwrap_or_else(|e| panic!("{name}: not SpidGains TOML: {e}"));
            // The file is what the tuner wrote: the defaults scaled by the
            // winner its header records (the winner may be the defaults).
            let best: serde_json::Value = text
                .lines()
                .find_map(|l| l.strip_prefix("# Best: "))
                .and_then(|j| serde_json::from_str(j).ok())
                .unwrap_or_else(|| panic!("{name}: no '# Best: {{json}}' header"));
            let scale = |k: &str| {
                best[k]
                    .as_f64()
                    .unwrap_or_else(|| panic!("{name}: header has no {k}"))
            };
            let (kp, ki) = (scale("kp_scale"), scale("ki_scale"));
            let d = crate::spid::SpidGains::default();
            for (seg, got, base) in [
                ("start", g.start, d.start),
                ("cruise", g.cruise, d.cruise),
                ("decel", g.decel, d.decel),
                ("low", g.low, d.low),
            ] {
                assert!(
                    (got.kp - base.kp * kp).abs() < 1e-9 && (got.ki - base.ki * ki).abs() < 1e-9,
                    "{name}: {seg} gains are not the defaults scaled by the recorded winner"
                );
            }
            assert!(
                (g.ff_gain - scale("ff_gain")).abs() < 1e-9,
                "{name}: ff_gain"
            );
            assert_eq!(Some(g), crate::tuned_spid_gains_for(name));
        }
        assert_eq!(crate::tuned_spid_gains_for("no-such-scenario"), None);
    }
}
