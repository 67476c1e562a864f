//! The tables of a scenario file, one type each: `[route]`, `[trial]`,
//! `[people]`, `[doors]`, `[sensors]` and `[fleet]` (the `[operator]` and
//! `[camera]` tables are the operator's and the camera's own parameters).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::crowd::CrowdParams;
use crate::doors::DoorParams;
use crate::iot::SensorPeriods;

/// `[route]`: where the robot drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteSpec {
    /// `"ward"` (compiled in) or a map_server YAML, relative to the scenario file.
    pub map: String,
    /// `"ward"` (compiled in) or a layout YAML, relative to the scenario file.
    pub layout: String,
    /// Planned dwell at each end of the route before the next leg, s.
    pub dwell_s: f64,
}

/// `[trial]`: one evaluation trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialSpec {
    /// Simulated length of a trial, s (paper: 30 min = 3600 samples at 0.5 s).
    pub duration_s: f64,
    /// Trials of an evaluation (paper: 15).
    pub trials: usize,
}

/// One lane's people, overriding the layout's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneOverride {
    pub people: u32,
    pub speed_mps: f64,
}

/// `[people]`: pedestrians on the layout's lanes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeopleSpec {
    /// False: nobody walks (the layout's lanes are dropped).
    pub enabled: bool,
    pub person_radius_m: f64,
    pub speed_spread: f64,
    pub mean_walk_between_pauses_s: f64,
    pub pause_s: [f64; 2],
    pub courtesy_range_m: f64,
    pub turn_back_after_s: f64,
    /// Per-lane people count and speed, by lane id.
    #[serde(default)]
    pub lanes: BTreeMap<String, LaneOverride>,
}

impl PeopleSpec {
    pub fn crowd(&self) -> CrowdParams {
        CrowdParams {
            person_radius_m: self.person_radius_m,
            speed_spread: self.speed_spread,
            mean_walk_between_pauses_s: self.mean_walk_between_pauses_s,
            pause_s: self.pause_s,
            courtesy_range_m: self.courtesy_range_m,
            turn_back_after_s: self.turn_back_after_s,
        }
    }
}

/// `[doors]`: the doors across the route.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DoorsSpec {
    /// False: no doors (the passages are open; no door sensors).
    pub enabled: bool,
    pub speed_frac_per_s: f64,
    pub open_s: [f64; 2],
    pub closed_s: [f64; 2],
    pub auto_open_dwell_s: f64,
    pub block_below_frac: f64,
    pub hold_open_while_near: bool,
}

impl DoorsSpec {
    pub fn params(&self) -> DoorParams {
        DoorParams {
            speed_frac_per_s: self.speed_frac_per_s,
            open_s: self.open_s,
            closed_s: self.closed_s,
            auto_open_dwell_s: self.auto_open_dwell_s,
            block_below_frac: self.block_below_frac,
            hold_open_while_near: self.hold_open_while_near,
        }
    }
}

/// `[sensors]`: the ward's IoT sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsSpec {
    /// People counters in the layout's occupancy zones.
    pub occupancy: bool,
    /// Corridor range beacons of the layout.
    pub beacons: bool,
    pub occupancy_period_s: f64,
    pub door_period_s: f64,
    pub range_period_s: f64,
    pub vitals_period_s: f64,
}

impl SensorsSpec {
    pub fn periods(&self) -> SensorPeriods {
        SensorPeriods {
            occupancy_s: self.occupancy_period_s,
            door_s: self.door_period_s,
            range_s: self.range_period_s,
            vitals_s: self.vitals_period_s,
        }
    }
}

/// `[fleet]`: how many robots drive in the ward and where they start. Robot
/// `i` (0-based) starts `i × start_gap_m` along the route from A, so the
/// fleet sets off as a convoy; each has its own scripted operator (the
/// `[operator]` parameters, its own random draws) and its own network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetSpec {
    pub robots: u32,
    pub start_gap_m: f64,
    /// Robot `i`'s delay profile (the `--delay` syntax, both ways), for as
    /// many robots as it names; the others take the delay they are given.
    #[serde(default)]
    pub delays: Vec<String>,
    /// Robot `i`'s operator: these `[operator]` keys over the scenario's
    /// `[operator]` table, for as many robots as it names; the others drive
    /// with `[operator]` as it is. Checked like `[operator]` when the file loads.
    #[serde(default)]
    pub operators: Vec<toml::Table>,
}

impl Default for FleetSpec {
    fn default() -> Self {
        FleetSpec {
            robots: 1,
            start_gap_m: 8.0,
            delays: Vec::new(),
            operators: Vec::new(),
        }
    }
}

impl FleetSpec {
    /// Where robot `i` starts along the route's first leg, m.
    pub fn start_s_m(&self, i: usize) -> f64 {
        i as f64 * self.start_gap_m
    }

    /// Robot `i`'s own delay profile, if the file gives it one (checked
    /// when the scenario loads, so a bad one never reaches a trial).
    pub fn delay(&self, i: usize) -> Option<crate::DelayProfile> {
        self.delays.get(i).and_then(|d| d.parse().ok())
    }
}

/// Most robots a scenario may put in one ward.
pub const MAX_ROBOTS: u32 = 50;
