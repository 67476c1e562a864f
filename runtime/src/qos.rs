//! Quality of service per key, decided in one place.
//!
//! E-stops are express and highest priority; commands interactive-high;
//! the robot's body loop real-time; bulk data (truth, telemetry, IoT) data
//! priority. Everything is reliable; congestion control blocks for control
//! traffic (never drop a command silently) and drops for high-rate views
//! (a stale telemetry frame is worthless).

use ward_proto::{KeyKind, Keys};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Priority {
    RealTime,
    InteractiveHigh,
    DataHigh,
    Data,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub priority: Priority,
    pub express: bool,
    /// Block the publisher rather than drop when a link is congested.
    pub block: bool,
}

impl Qos {
    /// Lockstep runs need every message of a publisher in one FIFO lane, so
    /// that a watermark can never overtake the data it covers.
    pub const LOCKSTEP: Qos = Qos {
        priority: Priority::Data,
        express: false,
        block: true,
    };

    pub fn for_key(key: &str) -> Qos {
        let kind = Keys::parse(key).map(|p| p.kind);
        match kind {
            Ok(KeyKind::RobotEstop { .. }) => Qos {
                priority: Priority::RealTime,
                express: true,
                block: true,
            },
            // A command relayed through the robot's home station ranks as the command.
            Ok(
                KeyKind::RobotCmd { .. }
                | KeyKind::RobotAck { .. }
                | KeyKind::StationRequest { .. }
                | KeyKind::StationReply { .. },
            ) => Qos {
                priority: Priority::InteractiveHigh,
                express: true,
                block: true,
            },
            Ok(KeyKind::HwState { .. }) | Ok(KeyKind::HwActuation { .. }) => Qos {
                priority: Priority::RealTime,
                express: true,
                block: true,
            },
            // The camera's frames feed the same loop but rank below commands and
            // E-stops (a frame is ten times the body state's size); blocking keeps
            // lockstep runs whole.
            Ok(KeyKind::HwDepth { .. } | KeyKind::HwFleet { .. }) => Qos {
                priority: Priority::DataHigh,
                express: true,
                block: true,
            },
            Ok(KeyKind::NetemUp { rest }) | Ok(KeyKind::NetemDown { rest }) => {
                // The emulated link carries whatever it carries with that traffic's QoS.
                let inner = format!("ward/x/{rest}");
                Qos::for_key(&inner)
            }
            Ok(KeyKind::RobotTelemetry { .. }) | Ok(KeyKind::SimTruth) => Qos {
                priority: Priority::DataHigh,
                express: false,
                block: false,
            },
            _ => Qos {
                priority: Priority::Data,
                express: false,
                block: true,
            },
        }
    }
}
