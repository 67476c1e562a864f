//! The hospital's IoT sensors' readings.

use serde::{Deserialize, Serialize};

use super::*;
use crate::envelope::Message;
use crate::error::{check, Invalid};
use crate::keys::{Id, KeyKind};

/// One IoT sensor's reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum IotValue {
    /// People counted in a zone.
    Occupancy { zone: String, count: u32 },
    /// Door leaf position: 0 closed … 1 fully open.
    Door { open_frac: f64 },
    /// Corridor range beacon: distance to the nearest body in its beam, m
    /// (`max_range_m` when nothing is seen).
    Range { range_m: f64, max_range_m: f64 },
    /// Bedside vitals of the patient at B.
    Vitals {
        heart_rate_bpm: f64,
        spo2_pct: f64,
        resp_rate_bpm: f64,
    },
}

/// Sensor gateway → everyone, on `iot/<kind>/<sensor>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IotReading {
    pub sensor: Id,
    /// When the sensor measured it, Ward clock s.
    pub measured_at_s: f64,
    pub value: IotValue,
}

impl IotReading {
    pub fn kind(&self) -> crate::keys::SensorKind {
        use crate::keys::SensorKind;
        match self.value {
            IotValue::Occupancy { .. } => SensorKind::Occupancy,
            IotValue::Door { .. } => SensorKind::Door,
            IotValue::Range { .. } => SensorKind::Range,
            IotValue::Vitals { .. } => SensorKind::Vitals,
        }
    }
}

impl Message for IotReading {
    const KIND: &'static str = "iot_reading";
    fn validate(&self) -> Result<(), Invalid> {
        check::range("measured_at_s", self.measured_at_s, 0.0, MAX_TIME_S)?;
        match &self.value {
            IotValue::Occupancy { zone, count } => {
                check::len("zone", zone.len(), MAX_TEXT)?;
                check::range("count", f64::from(*count), 0.0, 10_000.0)
            }
            IotValue::Door { open_frac } => check::range("open_frac", *open_frac, 0.0, 1.0),
            IotValue::Range {
                range_m,
                max_range_m,
            } => {
                check::range("max_range_m", *max_range_m, 0.0, 100.0)?;
                check::range("range_m", *range_m, 0.0, *max_range_m)
            }
            IotValue::Vitals {
                heart_rate_bpm,
                spo2_pct,
                resp_rate_bpm,
            } => {
                check::range("heart_rate_bpm", *heart_rate_bpm, 0.0, 300.0)?;
                check::range("spo2_pct", *spo2_pct, 0.0, 100.0)?;
                check::range("resp_rate_bpm", *resp_rate_bpm, 0.0, 100.0)
            }
        }
    }
    fn check_key(&self, kind: &KeyKind) -> Result<(), String> {
        match kind {
            KeyKind::Iot { kind: k, sensor } if *k == self.kind() && *sensor == self.sensor => {
                Ok(())
            }
            KeyKind::Iot { .. } => Err("sensor kind or id differs from the key".into()),
            other => Err(format!("{other:?} is not an IoT key")),
        }
    }
}
