//! The robot agent: the robot's brain (SPEC §3). It reads the body's state,
//! the operator's (late) commands and the ward's IoT readings, runs one speed
//! controller (`naive`, `spid`, `oracle`; `ddpg` with the learner), follows
//! the A* route with pure pursuit, and lets nothing past the safety layer.
//!
//! Pure logic lives in [`controllers`] (one module per speed controller behind
//! one trait), [`progress`], [`odometry`], [`operator`], [`surroundings`],
//! [`motion`], [`drive_model`], [`pursuit`], [`spid`] and [`safety`]; [`agent`] is the
//! task that wires them to the bus.

pub mod agent;
pub mod config;
pub mod controllers;
pub mod drive_model;
pub mod motion;
pub mod odometry;
pub mod operator;
pub mod progress;
pub mod pursuit;
pub mod safety;
pub mod spid;
pub mod surroundings;

pub use agent::{RobotAgent, SERVICE};
pub use config::AgentConfig;
/// The learned controller (its observation and action sizes size the learner).
pub use controllers::ddpg;

/// The SPID gains chosen by `ward tune-spid` (see `spid_gains.toml`), or the
/// hand-set defaults if the file does not parse.
pub fn tuned_spid_gains() -> spid::SpidGains {
    toml::from_str(include_str!("../spid_gains.toml")).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    #[test]
    fn shipped_spid_gains_parse() {
        let parsed: Result<crate::spid::SpidGains, _> =
            toml::from_str(include_str!("../spid_gains.toml"));
        let g = parsed.expect("spid_gains.toml is valid SpidGains TOML");
        assert_eq!(g, crate::tuned_spid_gains());
    }
}
