//! Emulated hospital IoT sensors: people counters per zone, door position
//! sensors, corridor range beacons and the bedside vitals monitor at B. Each
//! samples the true world at its own rate with its own noise; the sensor
//! gateway's simulation driver wraps this (real gateways read hardware).

use std::sync::Arc;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use ward_nav::{BeaconSpec, Layout};
use ward_proto::{Id, IotReading, IotValue, Truth};

use crate::rng::stream;

/// Sampling periods, s: counters 1 Hz, door switches 2 Hz, ToF beacons 5 Hz,
/// a bedside monitor's 1 Hz numeric output.
pub const OCCUPANCY_PERIOD_S: f64 = 1.0;
pub const DOOR_PERIOD_S: f64 = 0.5;
pub const RANGE_PERIOD_S: f64 = 0.2;
pub const VITALS_PERIOD_S: f64 = 1.0;
/// How often each kind of sensor reports, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorPeriods {
    pub occupancy_s: f64,
    pub door_s: f64,
    pub range_s: f64,
    pub vitals_s: f64,
}

impl Default for SensorPeriods {
    fn default() -> Self {
        SensorPeriods {
            occupancy_s: OCCUPANCY_PERIOD_S,
            door_s: DOOR_PERIOD_S,
            range_s: RANGE_PERIOD_S,
            vitals_s: VITALS_PERIOD_S,
        }
    }
}

/// Body radius used for range returns off people and the robot, m.
const BODY_RADIUS_M: f64 = 0.25;

enum Kind {
    Occupancy { zone: usize },
    Door { door: usize },
    Range { beacon: BeaconSpec },
    Vitals,
}

struct Sensor {
    id: Id,
    kind: Kind,
    period_s: f64,
    next_s: f64,
}

pub struct EmulatedSensors {
    layout: Arc<Layout>,
    sensors: Vec<Sensor>,
    rng: ChaCha8Rng,
    hr_bpm: f64,
    spo2_pct: f64,
    resp_bpm: f64,
}

fn sensor_id(name: &str) -> Id {
    // Layout names are validated ids in practice; fall back to a sanitised form.
    Id::new(name.to_string()).unwrap_or_else(|_| {
        let s: String = name
            .to_ascii_lowercase()
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .take(32)
            .collect();
        Id::new(s).unwrap_or_else(|_| Id::new("sensor").expect("literal id"))
    })
}

impl EmulatedSensors {
    pub fn new(layout: Arc<Layout>, seed: u64) -> Self {
        Self::with_periods(layout, seed, SensorPeriods::default())
    }

    /// Every sensor of the layout, reporting at `periods`.
    pub fn with_periods(layout: Arc<Layout>, seed: u64, periods: SensorPeriods) -> Self {
        let mut rng = stream(seed, "iot");
        let mut sensors = Vec::new();
        let mut add = |id: String, kind: Kind, period_s: f64, rng: &mut ChaCha8Rng| {
            // Sensors are not synchronised with each other: random phase.
            let next_s = rng.random_range(0.0..period_s);
            sensors.push(Sensor {
                id: sensor_id(&id),
                kind,
                period_s,
                next_s,
            });
        };
        for name in &layout.occupancy_zones {
            if let Some(zone) = layout.zones.iter().position(|z| &z.name == name) {
                add(
                    format!("occ-{name}"),
                    Kind::Occupancy { zone },
                    periods.occupancy_s,
                    &mut rng,
                );
            }
        }
        for (door, d) in layout.doors.iter().enumerate() {
            add(d.id.clone(), Kind::Door { door }, periods.door_s, &mut rng);
        }
        for b in &layout.beacons {
            add(
                b.id.clone(),
                Kind::Range { beacon: b.clone() },
                periods.range_s,
                &mut rng,
            );
        }
        add(
            layout.vitals_bed.id.clone(),
            Kind::Vitals,
            periods.vitals_s,
            &mut rng,
        );
        EmulatedSensors {
            layout,
            sensors,
            rng,
            hr_bpm: 74.0,
            spo2_pct: 97.0,
            resp_bpm: 15.0,
        }
    }

    pub fn sensor_count(&self) -> usize {
        self.sensors.len()
    }

    /// Readings of every sensor whose sampling time has come by `truth.t_s`.
    pub fn sample(&mut self, truth: &Truth) -> Vec<IotReading> {
        let t = truth.t_s;
        let mut out = Vec::new();
        let noise = Normal::new(0.0, 1.0).expect("unit normal");
        for i in 0..self.sensors.len() {
            if self.sensors[i].next_s > t {
                continue;
            }
            let period = self.sensors[i].period_s;
            // Catch up without bursting if the caller skipped time.
            self.sensors[i].next_s = (self.sensors[i].next_s + period).max(t + period * 0.5);
            let value = match &self.sensors[i].kind {
                Kind::Occupancy { zone } => {
                    let rect = &self.layout.zones[*zone].rect;
                    let count = truth
                        .people
                        .iter()
                        .filter(|p| rect.contains([p.x_m, p.y_m]))
                        .count() as u32;
                    // Overhead counters occasionally miss or double-count someone.
                    let miscount = self.rng.random_bool(0.02);
                    let count = if miscount && count > 0 && self.rng.random_bool(0.5) {
                        count - 1
                    } else if miscount {
                        count + 1
                    } else {
                        count
                    };
                    IotValue::Occupancy {
                        zone: self.layout.zones[*zone].name.clone(),
                        count,
                    }
                }
                Kind::Door { door } => {
                    let open = truth.doors.get(*door).map_or(0.0, |d| d.open_frac);
                    let n: f64 = noise.sample(&mut self.rng);
                    IotValue::Door {
                        open_frac: (open + 0.01 * n).clamp(0.0, 1.0),
                    }
                }
                Kind::Range { beacon } => {
                    let d = beacon_range(beacon, truth);
                    let n: f64 = noise.sample(&mut self.rng);
                    IotValue::Range {
                        range_m: (d + 0.02 * n).clamp(0.0, beacon.max_range_m),
                        max_range_m: beacon.max_range_m,
                    }
                }
                Kind::Vitals => {
                    let (a, b, c): (f64, f64, f64) = (
                        noise.sample(&mut self.rng),
                        noise.sample(&mut self.rng),
                        noise.sample(&mut self.rng),
                    );
                    // Mean-reverting random walks around a stable patient's values.
                    self.hr_bpm += 0.05 * (74.0 - self.hr_bpm) + 0.6 * a;
                    self.spo2_pct =
                        (self.spo2_pct + 0.05 * (97.0 - self.spo2_pct) + 0.15 * b).min(100.0);
                    self.resp_bpm += 0.05 * (15.0 - self.resp_bpm) + 0.2 * c;
                    IotValue::Vitals {
                        heart_rate_bpm: self.hr_bpm.clamp(0.0, 300.0),
                        spo2_pct: self.spo2_pct.clamp(0.0, 100.0),
                        resp_rate_bpm: self.resp_bpm.clamp(0.0, 100.0),
                    }
                }
            };
            out.push(IotReading {
                sensor: self.sensors[i].id.clone(),
                measured_at_s: t,
                value,
            });
        }
        out
    }
}

/// Distance along a beacon's beam to the first person or robot in it.
fn beacon_range(b: &BeaconSpec, truth: &Truth) -> f64 {
    let (c, s) = (b.dir_rad.cos(), b.dir_rad.sin());
    let bodies = truth
        .people
        .iter()
        .map(|p| [p.x_m, p.y_m])
        .chain(truth.robots.iter().map(|r| [r.pose.x_m, r.pose.y_m]));
    let mut best = b.max_range_m;
    for q in bodies {
        let d = [q[0] - b.pos_m[0], q[1] - b.pos_m[1]];
        let along = d[0] * c + d[1] * s;
        let lateral = (-d[0] * s + d[1] * c).abs();
        // A ToF beam of half-angle fov/2 widens with distance; bodies have width.
        let half_width = BODY_RADIUS_M + along.max(0.0) * (b.fov_rad / 2.0).tan();
        if along > 0.0 && lateral < half_width {
            best = best.min((along - BODY_RADIUS_M).max(0.0));
        }
    }
    best
}
