//! Operator station ↔ operator station: a robot's control lease, and the
//! commands of a user who drives that robot from another robot's dashboard.
//! A robot's own teleop gateway is its home station: it holds the robot's
//! one control lease, numbers, seals and sends what goes to the robot, and
//! answers every request; the asking station only relays its user's wishes.

use serde::{Deserialize, Serialize};

use super::*;
use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};

/// Longest role name on the wire.
pub const MAX_ROLE: usize = 16;

/// What a station asks of a robot's home station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum StationOp {
    /// Take the robot's control lease (`force`: an admin takes it from its holder).
    Take { force: bool },
    /// Give it back.
    Release,
    /// Keep holding it: a holder whose station stops renewing loses the lease.
    Renew,
    /// A command for the robot, sent by its home station if the user holds the lease.
    Command { action: Action },
    /// An E-stop release, sealed and sent by the home station if the user holds the lease.
    EStopRelease { reason: String },
}

/// A request to robot `robot`'s home station, on `robot/<robot>/station/request`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationRequest {
    /// Request number, unique per asking station: its reply carries it back.
    pub id: u64,
    /// The robot the asking station drives: its reply key.
    pub station: Id,
    /// The robot asked about.
    pub robot: Id,
    /// The user, as the asking station authenticated them.
    pub user: String,
    /// Their role there: viewer, operator, clinician or admin.
    pub role: String,
    pub op: StationOp,
}

impl Message for StationRequest {
    const KIND: &'static str = "station_request";
    fn validate(&self) -> Result<(), Invalid> {
        check::len("user", self.user.len(), MAX_TEXT)?;
        check::len("role", self.role.len(), MAX_ROLE)?;
        match &self.op {
            StationOp::Command { action } => action.validate(),
            StationOp::EStopRelease { reason } => check::len("reason", reason.len(), MAX_TEXT),
            _ => Ok(()),
        }
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.robot,
            &[|k| matches!(k, KeyKind::StationRequest { .. })],
        )
    }
}

/// What the home station did with a request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum StationOutcome {
    /// Done. `holder`: who holds the lease now, since when (Unix s), and
    /// whether the robot's scripted operator drives while nobody does; for a
    /// command or a release, the message sent to the robot.
    Done {
        holder: Option<String>,
        since_unix_s: Option<f64>,
        scripted: bool,
        sent: Option<StationSent>,
    },
    /// Refused: `code` is the gateway API's refusal code (`control_held`,
    /// `not_driver`, `forbidden`, `invalid_command`, `not_ready`).
    Refused {
        code: String,
        reason: String,
        holder: Option<String>,
    },
}

/// A message the home station sent to its robot for a request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationSent {
    pub key: String,
    pub seq: u64,
    pub issued_at_s: f64,
}

/// The answer to request `id`, on `robot/<station>/station/reply`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationReply {
    pub id: u64,
    /// The robot the request was about.
    pub robot: Id,
    /// The asking station's robot.
    pub station: Id,
    pub outcome: StationOutcome,
}

impl Message for StationReply {
    const KIND: &'static str = "station_reply";
    fn validate(&self) -> Result<(), Invalid> {
        let holder = match &self.outcome {
            StationOutcome::Done {
                holder,
                since_unix_s,
                sent,
                ..
            } => {
                if let Some(t) = since_unix_s {
                    check::range("since_unix_s", *t, 0.0, MAX_TIME_S)?;
                }
                if let Some(s) = sent {
                    check::len("key", s.key.len(), 4 * MAX_TEXT)?;
                    check::range("issued_at_s", s.issued_at_s, 0.0, MAX_TIME_S)?;
                }
                holder
            }
            StationOutcome::Refused {
                code,
                reason,
                holder,
            } => {
                check::len("code", code.len(), MAX_TEXT)?;
                check::len("reason", reason.len(), 4 * MAX_TEXT)?;
                holder
            }
        };
        check::len(
            "holder",
            holder.as_ref().map_or(0, String::len),
            2 * MAX_TEXT,
        )
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        robot_key(
            kind,
            &self.station,
            &[|k| matches!(k, KeyKind::StationReply { .. })],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{decode, encode, Keys};

    fn id(s: &str) -> Id {
        Id::new(s).expect("id")
    }

    #[test]
    fn a_request_is_for_the_robot_its_key_names_and_a_reply_for_the_station_that_asked() {
        let k = Keys::new(id("gh1"));
        let req = StationRequest {
            id: 1,
            station: id("r1"),
            robot: id("r2"),
            user: "op".into(),
            role: "operator".into(),
            op: StationOp::Command {
                action: Action::Speed { v_mps: 0.5 },
            },
        };
        let bytes = encode("teleop-gateway/main", 1, 0.0, &req);
        let got = decode::<StationRequest>(&k.station_request(&id("r2")), &bytes).expect("decodes");
        assert_eq!(got.body, req);
        assert!(decode::<StationRequest>(&k.station_request(&id("r1")), &bytes).is_err());
        let mut fast = req.clone();
        fast.op = StationOp::Command {
            action: Action::Speed { v_mps: 50.0 },
        };
        let bytes = encode("teleop-gateway/main", 2, 0.0, &fast);
        assert!(
            decode::<StationRequest>(&k.station_request(&id("r2")), &bytes).is_err(),
            "a command out of the wire's range is refused as it would be on the robot's key"
        );
        let reply = StationReply {
            id: 1,
            robot: id("r2"),
            station: id("r1"),
            outcome: StationOutcome::Refused {
                code: "control_held".into(),
                reason: "doc@r3 holds control".into(),
                holder: Some("doc@r3".into()),
            },
        };
        let bytes = encode("teleop-gateway/r2", 1, 0.0, &reply);
        assert_eq!(
            decode::<StationReply>(&k.station_reply(&id("r1")), &bytes)
                .expect("decodes")
                .body,
            reply
        );
        assert!(decode::<StationReply>(&k.station_reply(&id("r2")), &bytes).is_err());
    }
}
