//! [`Surroundings`]: what the ward's IoT sensors last said and where their
//! doors and beacons sit along each leg of the route, so controllers (and the
//! safety layer) can ask what is *ahead* of the robot. Pure: the agent feeds
//! it readings as they arrive.

use std::collections::HashMap;
use std::sync::Arc;

use ward_nav::{Layout, Mission};
use ward_proto::{Id, IotReading, IotValue};

use crate::pursuit::wrap_pi;

/// Doors and beacons are looked for this far ahead on the route, m.
pub const LOOK_AHEAD_M: f64 = 10.0;
/// A door this far behind the robot still counts as ahead, m (the robot's
/// body is still in its frame).
const DOOR_BEHIND_M: f64 = 0.3;
/// A beacon's beam looks along the route when within this of its direction, rad.
const BEAM_ALONG_TOL_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Beacon readings older than this are not an obstacle, s (beacons report at
/// 5 Hz: five missed readings).
pub const BEACON_FRESH_S: f64 = 1.0;

/// A corridor beacon as seen from one leg.
#[derive(Debug, Clone)]
struct BeaconOnLeg {
    id: Id,
    /// Its arc length along the leg, m.
    s_m: f64,
    /// Its beam looks the way the leg drives (not back at the robot).
    looks_along: bool,
}

/// Most sensors whose latest reading is kept.
pub const MAX_SENSORS: usize = 1024;

#[derive(Debug)]
pub struct Surroundings {
    layout: Arc<Layout>,
    iot: HashMap<Id, IotReading>,
    /// Readings of sensors beyond [`MAX_SENSORS`] not kept.
    pub ignored: u64,
    /// Arc length of each door / beacon along each leg.
    door_s: [Vec<(Id, f64)>; 2],
    beacons: [Vec<BeaconOnLeg>; 2],
}

impl Surroundings {
    pub fn new(mission: &Mission) -> Self {
        let along = |l: usize, p: [f64; 2]| mission.legs[l].path.project(p, None);
        Surroundings {
            layout: mission.layout.clone(),
            iot: HashMap::new(),
            ignored: 0,
            door_s: [0, 1].map(|l| {
                mission
                    .layout
                    .doors
                    .iter()
                    .filter_map(|d| {
                        Some((Id::new(d.id.clone()).ok()?, along(l, d.rect.centre_m())))
                    })
                    .collect()
            }),
            beacons: [0, 1].map(|l| {
                mission
                    .layout
                    .beacons
                    .iter()
                    .filter_map(|b| {
                        let s_m = along(l, b.pos_m);
                        let heading = mission.legs[l].path.heading_at(s_m);
                        Some(BeaconOnLeg {
                            id: Id::new(b.id.clone()).ok()?,
                            s_m,
                            looks_along: wrap_pi(b.dir_rad - heading).abs() < BEAM_ALONG_TOL_RAD,
                        })
                    })
                    .collect()
            }),
        }
    }

    /// Keeps the latest reading of each sensor (of at most [`MAX_SENSORS`]:
    /// sensor ids come from the bus, so a flood of new ones must not grow the map).
    pub fn on_reading(&mut self, r: IotReading) {
        if self.iot.len() >= MAX_SENSORS && !self.iot.contains_key(&r.sensor) {
            self.ignored += 1;
            if self.ignored <= 5 || self.ignored % 1000 == 0 {
                tracing::warn!(sensor = %r.sensor, ignored = self.ignored, "more sensors than {MAX_SENSORS}: reading not kept");
            }
            return;
        }
        self.iot.insert(r.sensor.clone(), r);
    }

    /// Latest reading of a door sensor.
    pub fn door_open_frac(&self, door: &Id) -> Option<f64> {
        match self.iot.get(door).map(|r| &r.value) {
            Some(IotValue::Door { open_frac }) => Some(*open_frac),
            _ => None,
        }
    }

    /// Nearest door ahead of arc length `s_m` on `leg`: its distance, m, and
    /// its sensor's open fraction (open when it has not reported).
    pub fn door_ahead(&self, leg: usize, s_m: f64) -> Option<(f64, f64)> {
        self.door_s[leg]
            .iter()
            .filter(|(_, ds)| *ds > s_m - DOOR_BEHIND_M && *ds < s_m + LOOK_AHEAD_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(id, ds)| ((ds - s_m).max(0.0), self.door_open_frac(id).unwrap_or(1.0)))
    }

    /// Smallest range reported by a beacon ahead of `s_m` on `leg`, m (the
    /// beacon's own reading, measured from where it hangs).
    pub fn beacon_reading_ahead(&self, leg: usize, s_m: f64) -> Option<f64> {
        self.beacons_ahead(leg, s_m)
            .filter_map(|b| match self.iot.get(&b.id).map(|r| &r.value) {
                Some(IotValue::Range { range_m, .. }) => Some(*range_m),
                _ => None,
            })
            .reduce(f64::min)
    }

    /// How far ahead along the route, from the robot at `s_m` on `leg`, the
    /// nearest body a corridor beacon sees, m (the safety layer's beacon
    /// range): a beacon `d` ahead whose beam looks the way the robot drives
    /// and reads `r` puts that body `d + r` ahead. Left out: beacons looking
    /// back at the robot (the nearest body in their beam may be the robot
    /// itself), readings at the beacon's max range (nothing seen), and
    /// readings older than [`BEACON_FRESH_S`] at `now_s` (a quiet sensor
    /// gateway is not an obstacle).
    pub fn beacon_range_ahead(&self, leg: usize, s_m: f64, now_s: f64) -> Option<f64> {
        self.beacons_ahead(leg, s_m)
            .filter(|b| b.looks_along)
            .filter_map(|b| {
                let r = self.iot.get(&b.id)?;
                match r.value {
                    IotValue::Range {
                        range_m,
                        max_range_m,
                    } if range_m < max_range_m && now_s - r.measured_at_s <= BEACON_FRESH_S => {
                        Some(b.s_m - s_m + range_m)
                    }
                    _ => None,
                }
            })
            .reduce(f64::min)
    }

    fn beacons_ahead(&self, leg: usize, s_m: f64) -> impl Iterator<Item = &BeaconOnLeg> {
        self.beacons[leg]
            .iter()
            .filter(move |b| b.s_m > s_m && b.s_m < s_m + LOOK_AHEAD_M)
    }

    /// People counted in the zone at `pos_m`.
    pub fn zone_occupancy(&self, pos_m: [f64; 2]) -> Option<u32> {
        let zone = self.layout.zone_at(pos_m).map(|z| z.name.clone());
        self.iot.values().find_map(|r| match &r.value {
            IotValue::Occupancy { zone: z, count } if Some(z) == zone.as_ref() => Some(*count),
            _ => None,
        })
    }
}
