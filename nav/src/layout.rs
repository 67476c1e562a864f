//! The semantic layer of the ward on top of the occupancy grid: route endpoints, speed zones,
//! doors, corridor range beacons, people lanes, the vitals bed and the nurse station.
//! Serialised as `sim/maps/ward_layout.yaml`.

use serde::{Deserialize, Serialize};

/// Errors loading or validating a layout.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    #[error("layout YAML does not parse: {0}")]
    Yaml(#[from] serde_yaml::Error),
    #[error("layout is invalid: {0}")]
    Invalid(String),
}

/// Axis-aligned rectangle in world metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    pub min_m: [f64; 2],
    pub max_m: [f64; 2],
}

impl Rect {
    pub fn new(min_m: [f64; 2], max_m: [f64; 2]) -> Self {
        Self { min_m, max_m }
    }

    /// Inclusive on every edge so that adjoining zones leave no gap between them.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min_m[0]
            && p[0] <= self.max_m[0]
            && p[1] >= self.min_m[1]
            && p[1] <= self.max_m[1]
    }

    pub fn area_m2(&self) -> f64 {
        (self.max_m[0] - self.min_m[0]).max(0.0) * (self.max_m[1] - self.min_m[1]).max(0.0)
    }

    pub fn centre_m(&self) -> [f64; 2] {
        [
            (self.min_m[0] + self.max_m[0]) / 2.0,
            (self.min_m[1] + self.max_m[1]) / 2.0,
        ]
    }

    fn is_valid(&self) -> bool {
        self.min_m.iter().chain(&self.max_m).all(|v| v.is_finite())
            && self.min_m[0] <= self.max_m[0]
            && self.min_m[1] <= self.max_m[1]
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZoneKind {
    Entrance,
    Lobby,
    Corridor,
    Doorway,
    NurseStation,
    Ward,
}

/// A region with its own speed rules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Zone {
    pub name: String,
    pub kind: ZoneKind,
    pub rect: Rect,
    /// Hard limit enforced by the safety layer.
    pub speed_limit_mps: f64,
    pub accel_limit_mps2: f64,
    /// What a human operator would aim for here; the speed planner's target.
    pub preferred_speed_mps: f64,
}

/// A door that can close across the route; not part of the static map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DoorSpec {
    pub id: String,
    /// Region the leaf blocks when closed; spans the passage exactly between its walls.
    pub rect: Rect,
    /// An automatic door opens when the robot is within this distance.
    pub auto_open_range_m: f64,
}

/// A wall-mounted range sensor looking along the corridor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeaconSpec {
    pub id: String,
    pub pos_m: [f64; 2],
    pub dir_rad: f64,
    pub max_range_m: f64,
    pub fov_rad: f64,
}

/// A polyline pedestrians walk back and forth on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    pub id: String,
    pub points_m: Vec<[f64; 2]>,
    pub people: u32,
    pub speed_mps: f64,
}

/// The bed whose vitals monitor reports at the destination.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BedSpec {
    pub id: String,
    pub pos_m: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    pub robot_radius_m: f64,
    /// Route start: the reception entrance by the doctor's office.
    pub start_a_m: [f64; 2],
    /// Route goal: the cardiology patient ward.
    pub goal_b_m: [f64; 2],
    pub start_heading_rad: f64,
    pub zones: Vec<Zone>,
    pub doors: Vec<DoorSpec>,
    pub beacons: Vec<BeaconSpec>,
    /// Names of zones fitted with people counters.
    pub occupancy_zones: Vec<String>,
    pub vitals_bed: BedSpec,
    pub nurse_station_m: [f64; 2],
    pub people_lanes: Vec<Lane>,
}

impl Layout {
    /// The layout shipped in `sim/maps/`, compiled into the binary.
    pub fn embedded_ward() -> Self {
        const YAML: &str = include_str!("../../sim/maps/ward_layout.yaml");
        Self::from_yaml_str(YAML).expect("embedded ward layout is valid (checked by tests)")
    }

    pub fn from_yaml_str(yaml: &str) -> Result<Self, LayoutError> {
        let layout: Layout = serde_yaml::from_str(yaml)?;
        layout.validate()?;
        Ok(layout)
    }

    pub fn to_yaml_string(&self) -> Result<String, LayoutError> {
        Ok(serde_yaml::to_string(self)?)
    }

    /// Checks the numbers a simulator would otherwise trip over later.
    pub fn validate(&self) -> Result<(), LayoutError> {
        let bad = |msg: String| Err(LayoutError::Invalid(msg));
        let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        if !(self.robot_radius_m.is_finite() && self.robot_radius_m > 0.0) {
            return bad(format!(
                "robot_radius_m {} must be positive",
                self.robot_radius_m
            ));
        }
        if !finite(&self.start_a_m)
            || !finite(&self.goal_b_m)
            || !self.start_heading_rad.is_finite()
        {
            return bad("route endpoints and heading must be finite".into());
        }
        if self.zones.is_empty() {
            return bad("no zones".into());
        }
        for z in &self.zones {
            if !z.rect.is_valid() {
                return bad(format!("zone {} has an invalid rect", z.name));
            }
            let speeds = [z.speed_limit_mps, z.accel_limit_mps2, z.preferred_speed_mps];
            if speeds.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return bad(format!("zone {} needs positive speed/accel values", z.name));
            }
            if z.preferred_speed_mps > z.speed_limit_mps {
                return bad(format!("zone {} prefers a speed above its limit", z.name));
            }
        }
        for d in &self.doors {
            if !(d.rect.is_valid() && d.auto_open_range_m.is_finite() && d.auto_open_range_m >= 0.0)
            {
                return bad(format!("door {} is invalid", d.id));
            }
        }
        for b in &self.beacons {
            let ok = finite(&b.pos_m)
                && b.dir_rad.is_finite()
                && b.max_range_m.is_finite()
                && b.max_range_m > 0.0
                && b.fov_rad.is_finite()
                && b.fov_rad > 0.0;
            if !ok {
                return bad(format!("beacon {} is invalid", b.id));
            }
        }
        for l in &self.people_lanes {
            if l.points_m.len() < 2
                || !l.points_m.iter().all(finite)
                || !(l.speed_mps.is_finite() && l.speed_mps >= 0.0)
            {
                return bad(format!("lane {} is invalid", l.id));
            }
        }
        for name in &self.occupancy_zones {
            if self.zone_named(name).is_none() {
                return bad(format!("occupancy zone {name} is not a zone"));
            }
        }
        if !finite(&self.vitals_bed.pos_m) || !finite(&self.nurse_station_m) {
            return bad("bed and nurse station positions must be finite".into());
        }
        Ok(())
    }

    /// The most specific (smallest-area) zone containing `p`.
    pub fn zone_at(&self, p: [f64; 2]) -> Option<&Zone> {
        self.zones
            .iter()
            .filter(|z| z.rect.contains(p))
            .min_by(|a, b| a.rect.area_m2().total_cmp(&b.rect.area_m2()))
    }

    pub fn zone_named(&self, name: &str) -> Option<&Zone> {
        self.zones.iter().find(|z| z.name == name)
    }
}
