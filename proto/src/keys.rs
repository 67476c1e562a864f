//! The key-space: every Zenoh key expression Ward uses is built here.
//!
//! Layout (`<site>`, `<robot>`, `<sensor>`, `<service>`, `<instance>` are [`Id`]s):
//!
//! | key | message |
//! |---|---|
//! | `ward/<site>/robot/<robot>/cmd` | [`crate::OperatorCommand`] |
//! | `ward/<site>/robot/<robot>/estop` | [`crate::EStop`] |
//! | `ward/<site>/robot/<robot>/ack` | [`crate::CommandAck`] |
//! | `ward/<site>/robot/<robot>/telemetry` | [`crate::Telemetry`] |
//! | `ward/<site>/robot/<robot>/hw/state` | [`crate::HwState`] |
//! | `ward/<site>/robot/<robot>/hw/actuation` | [`crate::Actuation`] |
//! | `ward/<site>/robot/<robot>/hw/depth` | [`crate::DepthScan`] |
//! | `ward/<site>/robot/<robot>/hw/fleet` | [`crate::FleetView`] |
//! | `ward/<site>/robot/<robot>/experience` | [`crate::ExperienceBatch`] |
//! | `ward/<site>/robot/<robot>/station/request` | [`crate::StationRequest`] to the robot's own teleop gateway |
//! | `ward/<site>/robot/<robot>/station/reply` | [`crate::StationReply`] to the gateway of that robot that asked |
//! | `ward/<site>/learner/policy` | [`crate::PolicyUpdate`] |
//! | `ward/<site>/learner/ack/<robot>` | [`crate::ExperienceAck`] |
//! | `ward/<site>/learner/rollout` | [`crate::RolloutStep`] |
//! | `ward/<site>/iot/<kind>/<sensor>` | [`crate::IotReading`] |
//! | `ward/<site>/sim/truth` | [`crate::Truth`] |
//! | `ward/<site>/sim/operator/<robot>` | [`crate::OperatorIntent`] |
//! | `ward/<site>/sync/<service>/<instance>` | [`crate::Watermark`] |
//! | `ward/<site>/alive/<service>/<instance>` | liveliness token (no payload) |
//! | `ward/<site>/netem/up/<rest>` | any of the above, forwarded to `ward/<site>/<rest>` after the uplink delay |
//! | `ward/<site>/netem/down/<rest>` | delayed copy of `ward/<site>/<rest>` (downlink) |

use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Top-level prefix of every key.
pub const ROOT: &str = "ward";
/// Longest id accepted.
pub const MAX_ID_LEN: usize = 32;

#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum IdError {
    #[error("id is empty")]
    Empty,
    #[error("id `{0}` is longer than {MAX_ID_LEN} characters")]
    TooLong(String),
    #[error(
        "id `{0}` may only contain a-z, 0-9, '-' and '_' and must start with a letter or digit"
    )]
    BadChar(String),
}

/// A validated identifier usable as one key chunk: `[a-z0-9][a-z0-9_-]{0,31}`.
///
/// Restricting the alphabet rules out `/`, `*`, `$`, `?` and `#`, so an id can
/// never widen a key expression into a wildcard or address another chunk.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Id(String);

impl Id {
    pub fn new(s: impl Into<String>) -> Result<Self, IdError> {
        let s = s.into();
        let first_ok = s
            .chars()
            .next()
            .map(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
        match first_ok {
            None => return Err(IdError::Empty),
            Some(false) => return Err(IdError::BadChar(s)),
            Some(true) => {}
        }
        if s.len() > MAX_ID_LEN {
            return Err(IdError::TooLong(s));
        }
        if !s
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_')
        {
            return Err(IdError::BadChar(s));
        }
        Ok(Id(s))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for Id {
    type Error = IdError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        Id::new(s)
    }
}

impl From<Id> for String {
    fn from(id: Id) -> String {
        id.0
    }
}

impl fmt::Display for Id {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for Id {
    type Err = IdError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Id::new(s)
    }
}

/// Kinds of IoT sensor; the `<kind>` chunk of `ward/<site>/iot/<kind>/<sensor>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    Occupancy,
    Door,
    Range,
    Vitals,
}

impl SensorKind {
    pub const ALL: [SensorKind; 4] = [
        SensorKind::Occupancy,
        SensorKind::Door,
        SensorKind::Range,
        SensorKind::Vitals,
    ];

    /// Readings about a patient (vitals): only the services that need them
    /// subscribe, and the deployment's ACL keeps them from the rest.
    pub fn is_patient_data(self) -> bool {
        matches!(self, SensorKind::Vitals)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            SensorKind::Occupancy => "occupancy",
            SensorKind::Door => "door",
            SensorKind::Range => "range",
            SensorKind::Vitals => "vitals",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "occupancy" => SensorKind::Occupancy,
            "door" => SensorKind::Door,
            "range" => SensorKind::Range,
            "vitals" => SensorKind::Vitals,
            _ => return None,
        })
    }
}

/// What a concrete key addresses, as parsed by [`Keys::parse`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyKind {
    RobotCmd { robot: Id },
    RobotEstop { robot: Id },
    RobotAck { robot: Id },
    RobotTelemetry { robot: Id },
    HwState { robot: Id },
    HwActuation { robot: Id },
    HwDepth { robot: Id },
    HwFleet { robot: Id },
    RobotExperience { robot: Id },
    StationRequest { robot: Id },
    StationReply { robot: Id },
    LearnerPolicy,
    LearnerAck { robot: Id },
    LearnerRollout,
    Iot { kind: SensorKind, sensor: Id },
    SimTruth,
    SimOperator { robot: Id },
    Sync { service: Id, instance: Id },
    Alive { service: Id, instance: Id },
    NetemUp { rest: String },
    NetemDown { rest: String },
}

impl KeyKind {
    /// A short name for the kind, without its ids (a bounded metrics label).
    pub fn name(&self) -> &'static str {
        match self {
            KeyKind::RobotCmd { .. } => "robot_cmd",
            KeyKind::RobotEstop { .. } => "robot_estop",
            KeyKind::RobotAck { .. } => "robot_ack",
            KeyKind::RobotTelemetry { .. } => "robot_telemetry",
            KeyKind::HwState { .. } => "hw_state",
            KeyKind::HwActuation { .. } => "hw_actuation",
            KeyKind::HwDepth { .. } => "hw_depth",
            KeyKind::HwFleet { .. } => "hw_fleet",
            KeyKind::RobotExperience { .. } => "robot_experience",
            KeyKind::StationRequest { .. } => "station_request",
            KeyKind::StationReply { .. } => "station_reply",
            KeyKind::LearnerPolicy => "learner_policy",
            KeyKind::LearnerAck { .. } => "learner_ack",
            KeyKind::LearnerRollout => "learner_rollout",
            KeyKind::Iot { .. } => "iot",
            KeyKind::SimTruth => "sim_truth",
            KeyKind::SimOperator { .. } => "sim_operator",
            KeyKind::Sync { .. } => "sync",
            KeyKind::Alive { .. } => "alive",
            KeyKind::NetemUp { .. } => "netem_up",
            KeyKind::NetemDown { .. } => "netem_down",
        }
    }

    /// The robot this key is about, if any.
    pub fn robot(&self) -> Option<&Id> {
        match self {
            KeyKind::RobotCmd { robot }
            | KeyKind::RobotEstop { robot }
            | KeyKind::RobotAck { robot }
            | KeyKind::RobotTelemetry { robot }
            | KeyKind::HwState { robot }
            | KeyKind::HwActuation { robot }
            | KeyKind::HwDepth { robot }
            | KeyKind::HwFleet { robot }
            | KeyKind::RobotExperience { robot }
            | KeyKind::StationRequest { robot }
            | KeyKind::StationReply { robot }
            | KeyKind::LearnerAck { robot }
            | KeyKind::SimOperator { robot } => Some(robot),
            _ => None,
        }
    }
}

/// A parsed concrete key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParsedKey {
    pub site: Id,
    pub kind: KeyKind,
}

#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("key `{key}` is not in Ward's key-space: {why}")]
pub struct KeyError {
    pub key: String,
    pub why: String,
}

/// Builds the keys of one site.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    site: Id,
}

impl Keys {
    pub fn new(site: Id) -> Self {
        Keys { site }
    }

    pub fn site(&self) -> &Id {
        &self.site
    }

    fn base(&self) -> String {
        format!("{ROOT}/{}", self.site)
    }

    fn robot(&self, robot: &Id, suffix: &str) -> String {
        format!("{}/robot/{robot}/{suffix}", self.base())
    }

    pub fn robot_cmd(&self, robot: &Id) -> String {
        self.robot(robot, "cmd")
    }
    pub fn robot_estop(&self, robot: &Id) -> String {
        self.robot(robot, "estop")
    }
    pub fn robot_ack(&self, robot: &Id) -> String {
        self.robot(robot, "ack")
    }
    pub fn robot_telemetry(&self, robot: &Id) -> String {
        self.robot(robot, "telemetry")
    }
    pub fn hw_state(&self, robot: &Id) -> String {
        self.robot(robot, "hw/state")
    }
    pub fn hw_actuation(&self, robot: &Id) -> String {
        self.robot(robot, "hw/actuation")
    }
    pub fn hw_depth(&self, robot: &Id) -> String {
        self.robot(robot, "hw/depth")
    }
    pub fn hw_fleet(&self, robot: &Id) -> String {
        self.robot(robot, "hw/fleet")
    }
    pub fn robot_experience(&self, robot: &Id) -> String {
        self.robot(robot, "experience")
    }
    /// `ward/<site>/robot/<robot>/station/request`: what another operator
    /// station asks of this robot's own teleop gateway (its control lease, a
    /// command through it).
    pub fn station_request(&self, robot: &Id) -> String {
        self.robot(robot, "station/request")
    }
    /// `ward/<site>/robot/<station>/station/reply`: the answers to the
    /// requests of the gateway that drives robot `station`.
    pub fn station_reply(&self, station: &Id) -> String {
        self.robot(station, "station/reply")
    }
    /// `ward/<site>/robot/*/experience`: every robot's experience stream.
    pub fn all_experience(&self) -> String {
        format!("{}/robot/*/experience", self.base())
    }
    pub fn learner_policy(&self) -> String {
        format!("{}/learner/policy", self.base())
    }
    /// `ward/<site>/learner/ack/<robot>`: how much of the robot's experience
    /// stream the learner holds (received, and durably checkpointed).
    pub fn learner_ack(&self, robot: &Id) -> String {
        format!("{}/learner/ack/{robot}", self.base())
    }
    /// `ward/<site>/learner/rollout`: each step of the learner's staged rollout.
    pub fn learner_rollout(&self) -> String {
        format!("{}/learner/rollout", self.base())
    }
    /// `ward/<site>/robot/*/telemetry`: every robot's telemetry.
    pub fn all_telemetry(&self) -> String {
        format!("{}/robot/*/telemetry", self.base())
    }
    pub fn iot(&self, kind: SensorKind, sensor: &Id) -> String {
        format!("{}/iot/{}/{sensor}", self.base(), kind.as_str())
    }
    /// `ward/<site>/iot/<kind>/*`: every reading of one kind.
    pub fn iot_of(&self, kind: SensorKind) -> String {
        format!("{}/iot/{}/*", self.base(), kind.as_str())
    }
    /// `ward/<site>/iot/**`: every IoT reading.
    pub fn all_iot(&self) -> String {
        format!("{}/iot/**", self.base())
    }
    pub fn sim_truth(&self) -> String {
        format!("{}/sim/truth", self.base())
    }
    pub fn sim_operator(&self, robot: &Id) -> String {
        format!("{}/sim/operator/{robot}", self.base())
    }
    pub fn sync(&self, service: &Id, instance: &Id) -> String {
        format!("{}/sync/{service}/{instance}", self.base())
    }
    pub fn alive(&self, service: &Id, instance: &Id) -> String {
        format!("{}/alive/{service}/{instance}", self.base())
    }
    /// `ward/<site>/alive/**`: every liveliness token of the site.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/**", self.base())
    }

    /// The uplink entry for `key`: publish here to have the network emulator
    /// deliver to `key` after the uplink delay. `key` must be in this site.
    pub fn netem_up(&self, key: &str) -> Result<String, KeyError> {
        Ok(format!("{}/netem/up/{}", self.base(), self.site_rest(key)?))
    }
    /// The delayed copy of `key` as seen on the operator's side of the downlink.
    pub fn netem_down(&self, key: &str) -> Result<String, KeyError> {
        Ok(format!(
            "{}/netem/down/{}",
            self.base(),
            self.site_rest(key)?
        ))
    }
    /// `ward/<site>/netem/up/**`.
    pub fn all_netem_up(&self) -> String {
        format!("{}/netem/up/**", self.base())
    }
    /// Turns the `<rest>` of a netem key back into the real key.
    pub fn unwrap_netem(&self, rest: &str) -> String {
        format!("{}/{rest}", self.base())
    }

    fn site_rest<'a>(&self, key: &'a str) -> Result<&'a str, KeyError> {
        let base = self.base();
        key.strip_prefix(base.as_str())
            .and_then(|r| r.strip_prefix('/'))
            .filter(|r| !r.is_empty())
            .ok_or_else(|| KeyError {
                key: key.to_string(),
                why: format!("not under `{base}/`"),
            })
    }

    /// The real key behind a `netem/up/...` or `netem/down/...` key; other keys unchanged.
    pub fn strip_netem(key: &str) -> String {
        for marker in ["/netem/up/", "/netem/down/"] {
            if let Some(i) = key.find(marker) {
                return format!("{}/{}", &key[..i], &key[i + marker.len()..]);
            }
        }
        key.to_string()
    }

    /// Parses a concrete key of any site.
    pub fn parse(key: &str) -> Result<ParsedKey, KeyError> {
        let err = |why: &str| KeyError {
            key: key.to_string(),
            why: why.to_string(),
        };
        let parts: Vec<&str> = key.split('/').collect();
        if parts.len() < 3 || parts[0] != ROOT {
            return Err(err("expected `ward/<site>/...`"));
        }
        let id = |s: &str| Id::new(s).map_err(|e| err(&e.to_string()));
        let site = id(parts[1])?;
        let kind = match &parts[2..] {
            ["robot", r, "cmd"] => KeyKind::RobotCmd { robot: id(r)? },
            ["robot", r, "estop"] => KeyKind::RobotEstop { robot: id(r)? },
            ["robot", r, "ack"] => KeyKind::RobotAck { robot: id(r)? },
            ["robot", r, "telemetry"] => KeyKind::RobotTelemetry { robot: id(r)? },
            ["robot", r, "hw", "state"] => KeyKind::HwState { robot: id(r)? },
            ["robot", r, "hw", "actuation"] => KeyKind::HwActuation { robot: id(r)? },
            ["robot", r, "hw", "depth"] => KeyKind::HwDepth { robot: id(r)? },
            ["robot", r, "hw", "fleet"] => KeyKind::HwFleet { robot: id(r)? },
            ["robot", r, "experience"] => KeyKind::RobotExperience { robot: id(r)? },
            ["robot", r, "station", "request"] => KeyKind::StationRequest { robot: id(r)? },
            ["robot", r, "station", "reply"] => KeyKind::StationReply { robot: id(r)? },
            ["learner", "policy"] => KeyKind::LearnerPolicy,
            ["learner", "ack", r] => KeyKind::LearnerAck { robot: id(r)? },
            ["learner", "rollout"] => KeyKind::LearnerRollout,
            ["iot", k, s] => KeyKind::Iot {
                kind: SensorKind::parse(k).ok_or_else(|| err("unknown sensor kind"))?,
                sensor: id(s)?,
            },
            ["sim", "truth"] => KeyKind::SimTruth,
            ["sim", "operator", r] => KeyKind::SimOperator { robot: id(r)? },
            ["sync", s, i] => KeyKind::Sync {
                service: id(s)?,
                instance: id(i)?,
            },
            ["alive", s, i] => KeyKind::Alive {
                service: id(s)?,
                instance: id(i)?,
            },
            ["netem", "up", rest @ ..] if !rest.is_empty() => KeyKind::NetemUp {
                rest: rest.join("/"),
            },
            ["netem", "down", rest @ ..] if !rest.is_empty() => KeyKind::NetemDown {
                rest: rest.join("/"),
            },
            _ => return Err(err("unknown key")),
        };
        Ok(ParsedKey { site, kind })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(s: &str) -> Id {
        Id::new(s).expect("valid id")
    }

    #[test]
    fn ids_reject_wildcards_and_separators() {
        for bad in [
            "",
            "A",
            "a/b",
            "*",
            "a*",
            "$x",
            "a?",
            "-a",
            "a#",
            &"x".repeat(33),
        ] {
            assert!(Id::new(bad).is_err(), "{bad:?} accepted");
        }
        for good in ["r1", "ward-7", "s_1", "0a"] {
            assert!(Id::new(good).is_ok(), "{good:?} rejected");
        }
    }

    #[test]
    fn every_builder_parses_back() {
        let k = Keys::new(id("gh1"));
        let r = id("r1");
        let cases = vec![
            (k.robot_cmd(&r), KeyKind::RobotCmd { robot: r.clone() }),
            (k.robot_estop(&r), KeyKind::RobotEstop { robot: r.clone() }),
            (k.robot_ack(&r), KeyKind::RobotAck { robot: r.clone() }),
            (
                k.robot_telemetry(&r),
                KeyKind::RobotTelemetry { robot: r.clone() },
            ),
            (k.hw_state(&r), KeyKind::HwState { robot: r.clone() }),
            (
                k.hw_actuation(&r),
                KeyKind::HwActuation { robot: r.clone() },
            ),
            (k.hw_depth(&r), KeyKind::HwDepth { robot: r.clone() }),
            (k.hw_fleet(&r), KeyKind::HwFleet { robot: r.clone() }),
            (
                k.iot(SensorKind::Door, &id("d1")),
                KeyKind::Iot {
                    kind: SensorKind::Door,
                    sensor: id("d1"),
                },
            ),
            (k.sim_truth(), KeyKind::SimTruth),
            (
                k.robot_experience(&r),
                KeyKind::RobotExperience { robot: r.clone() },
            ),
            (
                k.station_request(&r),
                KeyKind::StationRequest { robot: r.clone() },
            ),
            (
                k.station_reply(&r),
                KeyKind::StationReply { robot: r.clone() },
            ),
            (k.learner_policy(), KeyKind::LearnerPolicy),
            (k.learner_ack(&r), KeyKind::LearnerAck { robot: r.clone() }),
            (k.learner_rollout(), KeyKind::LearnerRollout),
            (
                k.sim_operator(&r),
                KeyKind::SimOperator { robot: r.clone() },
            ),
            (
                k.sync(&id("sim"), &id("main")),
                KeyKind::Sync {
                    service: id("sim"),
                    instance: id("main"),
                },
            ),
            (
                k.alive(&id("robot-agent"), &r),
                KeyKind::Alive {
                    service: id("robot-agent"),
                    instance: r.clone(),
                },
            ),
        ];
        for (key, kind) in cases {
            let p = Keys::parse(&key).expect("parses");
            assert_eq!(p.site, id("gh1"));
            assert_eq!(p.kind, kind, "{key}");
        }
    }

    #[test]
    fn netem_wraps_and_unwraps() {
        let k = Keys::new(id("gh1"));
        let cmd = k.robot_cmd(&id("r1"));
        let up = k.netem_up(&cmd).expect("in site");
        assert_eq!(up, "ward/gh1/netem/up/robot/r1/cmd");
        match Keys::parse(&up).expect("parses").kind {
            KeyKind::NetemUp { rest } => assert_eq!(k.unwrap_netem(&rest), cmd),
            other => panic!("unexpected {other:?}"),
        }
        assert!(k.netem_up("ward/other/robot/r1/cmd").is_err());
        assert_eq!(Keys::strip_netem(&up), cmd);
        assert_eq!(Keys::strip_netem(&cmd), cmd);
    }

    #[test]
    fn parse_rejects_foreign_keys() {
        for bad in [
            "",
            "ward",
            "x/gh1/sim/truth",
            "ward/gh1/robot/r1",
            "ward/gh1/iot/smell/s1",
            "ward/G/sim/truth",
        ] {
            assert!(Keys::parse(bad).is_err(), "{bad:?} accepted");
        }
    }
}
