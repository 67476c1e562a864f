//! A world as a file (SPEC §3 "Scenarios"): the map and route, the people,
//! the doors, the scripted operator, the IoT sensors and the trial length,
//! read from one TOML file and checked before anything starts. `busy` (the
//! hospital ward, our hard benchmark) and `paper` (the paper's own regime)
//! ship in `sim/scenarios/` and are compiled in; users point `--scenario`
//! at a file of their own, which may start from a shipped one with
//! `base = "busy"` and change only what differs.
//!
//! Every number is range-checked here ([`Scenario::ranges`] is the one list
//! of ranges; `sim/scenarios/README.md` documents each key): an unknown key,
//! a missing key or a value out of range is an error naming the key.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use ward_nav::{Layout, Mission, OccupancyGrid};

use crate::camera::CameraParams;
use crate::operator::OperatorParams;

/// The scenarios shipped with Ward, by name.
pub const BUILTIN: [(&str, &str); 2] = [
    ("busy", include_str!("../../scenarios/busy.toml")),
    ("paper", include_str!("../../scenarios/paper.toml")),
];

/// The scenario used when none is named.
pub const DEFAULT_SCENARIO: &str = "busy";

/// The name of the map and layout compiled into the binary.
pub const EMBEDDED_WARD: &str = "ward";

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("scenario {0:?} is neither a shipped scenario (busy, paper) nor a readable file: {1}")]
    NotFound(String, std::io::Error),
    #[error("scenario {source_name}: {message}")]
    Parse {
        source_name: String,
        message: String,
    },
    #[error("scenario {source_name}: `{key}` = {value} is out of range {range}")]
    OutOfRange {
        source_name: String,
        key: String,
        value: String,
        range: String,
    },
    #[error("scenario {source_name}: {message}")]
    Invalid {
        source_name: String,
        message: String,
    },
    #[error("scenario {source_name}: map: {message}")]
    Map {
        source_name: String,
        message: String,
    },
}

mod spec;

pub use spec::*;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    #[serde(default)]
    description: String,
    route: RouteSpec,
    trial: TrialSpec,
    people: PeopleSpec,
    doors: DoorsSpec,
    operator: OperatorParams,
    sensors: SensorsSpec,
    camera: CameraParams,
    #[serde(default)]
    fleet: FleetSpec,
}

/// A checked scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// SHA-256 of the file's bytes (of the base file too, when it has one).
    pub sha256: String,
    pub route: RouteSpec,
    pub trial: TrialSpec,
    pub people: PeopleSpec,
    pub doors: DoorsSpec,
    pub operator: OperatorParams,
    pub sensors: SensorsSpec,
    pub camera: CameraParams,
    pub fleet: FleetSpec,
    /// Each robot's operator, from `fleet.operators` over `operator` (as many as it names).
    pub fleet_operators: Vec<OperatorParams>,
    /// Folder that relative map paths are read from (none: a shipped scenario).
    dir: Option<PathBuf>,
    mission: OnceLock<Arc<Mission>>,
}

/// One range check: `key`, the value, and the closed range it must lie in.
pub struct Range {
    pub key: &'static str,
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

fn r(key: &'static str, value: f64, lo: f64, hi: f64) -> Range {
    Range { key, value, lo, hi }
}

fn parse_value(source_name: &str, text: &str) -> Result<toml::Table, ScenarioError> {
    text.parse::<toml::Table>()
        .map_err(|e| ScenarioError::Parse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })
}

/// `over` onto `base`, table by table; any other value replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The `[operator]` keys with their ranges.
fn operator_ranges(o: &OperatorParams, dwell_s: f64) -> Vec<Range> {
    vec![
        r("operator.reaction_s", o.reaction_s, 0.0, 5.0),
        r("operator.preview_s", o.preview_s, 0.0, 10.0),
        r("operator.ramp_up_mps2", o.ramp_up_mps2, 0.01, 5.0),
        r("operator.ramp_down_mps2", o.ramp_down_mps2, 0.01, 5.0),
        r(
            "operator.start_ramp_mps2",
            o.start_ramp_mps2.unwrap_or(o.ramp_up_mps2),
            0.01,
            5.0,
        ),
        r("operator.preference[0]", o.preference[0], 0.1, 1.5),
        r(
            "operator.preference[1]",
            o.preference[1],
            o.preference[0],
            1.5,
        ),
        r("operator.jitter_mps", o.jitter_mps, 0.0, 0.5),
        r("operator.jitter_tau_s", o.jitter_tau_s, 0.0, 60.0),
        r("operator.people_ahead_m", o.people_ahead_m, 0.0, 20.0),
        r("operator.people_lateral_m", o.people_lateral_m, 0.0, 5.0),
        r("operator.people_slow_mps", o.people_slow_mps, 0.0, 2.0),
        r("operator.door_gap_m", o.door_gap_m, 0.0, 5.0),
        r("operator.door_look_m", o.door_look_m, 0.0, 30.0),
        r("operator.door_slow_m", o.door_slow_m, 0.0, 10.0),
        r("operator.stop_decel_mps2", o.stop_decel_mps2, 0.01, 5.0),
        r("operator.dwell_jitter_s", o.dwell_jitter_s, 0.0, dwell_s),
        r("operator.nurse_pause_prob", o.nurse_pause_prob, 0.0, 1.0),
        r("operator.nurse_pause_s[0]", o.nurse_pause_s[0], 0.0, 600.0),
        r(
            "operator.nurse_pause_s[1]",
            o.nurse_pause_s[1],
            o.nurse_pause_s[0],
            600.0,
        ),
        r("operator.arrive_tol_m", o.arrive_tol_m, 0.05, 5.0),
    ]
}

/// `fleet.operators`: each entry's keys over the file's `[operator]` table.
fn fleet_operators(
    source_name: &str,
    table: &toml::Table,
) -> Result<Vec<OperatorParams>, ScenarioError> {
    let overrides = match table.get("fleet").and_then(|f| f.get("operators")) {
        None => return Ok(Vec::new()),
        Some(toml::Value::Array(a)) => a,
        Some(_) => {
            return Err(ScenarioError::Invalid {
                source_name: source_name.to_string(),
                message: "`fleet.operators` must be an array of tables of `[operator]` keys".into(),
            })
        }
    };
    let base = match table.get("operator") {
        Some(toml::Value::Table(t)) => t.clone(),
        _ => toml::Table::new(),
    };
    let mut out = Vec::with_capacity(overrides.len());
    for (i, over) in overrides.iter().enumerate() {
        let toml::Value::Table(over) = over else {
            return Err(ScenarioError::Invalid {
                source_name: source_name.to_string(),
                message: format!("`fleet.operators[{i}]` must be a table of `[operator]` keys"),
            });
        };
        let mut t = base.clone();
        merge(&mut t, over.clone());
        let o: OperatorParams =
            toml::Value::Table(t)
                .try_into()
                .map_err(|e: toml::de::Error| ScenarioError::Parse {
                    source_name: source_name.to_string(),
                    message: format!("`fleet.operators[{i}]`: {e}"),
                })?;
        out.push(o);
    }
    Ok(out)
}

impl Scenario {
    /// A shipped scenario by name, or a file by path.
    pub fn load(name_or_path: &str) -> Result<Arc<Scenario>, ScenarioError> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_str(name_or_path, text, None).map(Arc::new);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioError::NotFound(name_or_path.to_string(), e))?;
        let dir = path.parent().map(Path::to_path_buf);
        Self::from_str(&path.display().to_string(), &text, dir).map(Arc::new)
    }

    /// The shipped `busy` ward.
    pub fn busy() -> Arc<Scenario> {
        static BUSY: OnceLock<Arc<Scenario>> = OnceLock::new();
        BUSY.get_or_init(|| {
            Self::load(DEFAULT_SCENARIO)
                .expect("the shipped busy scenario is valid (checked by tests)")
        })
        .clone()
    }

    /// Parses and checks a scenario's text; `dir` resolves relative map paths.
    pub fn from_str(
        source_name: &str,
        text: &str,
        dir: Option<PathBuf>,
    ) -> Result<Scenario, ScenarioError> {
        let mut hasher = Sha256::new();
        hasher.update(text.as_bytes());
        let mut table = parse_value(source_name, text)?;
        if let Some(base) = table.remove("base") {
            let base_name = base.as_str().ok_or_else(|| ScenarioError::Invalid {
                source_name: source_name.to_string(),
                message: "`base` must be the name of a shipped scenario (busy, paper)".into(),
            })?;
            let (_, base_text) =
                BUILTIN
                    .iter()
                    .find(|(n, _)| *n == base_name)
                    .ok_or_else(|| ScenarioError::Invalid {
                        source_name: source_name.to_string(),
                        message: format!(
                            "`base` = {base_name:?} is not a shipped scenario (busy, paper)"
                        ),
                    })?;
            hasher.update(base_text.as_bytes());
            let mut merged = parse_value(base_name, base_text)?;
            merge(&mut merged, table);
            table = merged;
        }
        let fleet_operators = fleet_operators(source_name, &table)?;
        let file: File = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| ScenarioError::Parse {
                source_name: source_name.to_string(),
                message: e.to_string(),
            })?;
        let sc = Scenario {
            name: file.name,
            description: file.description,
            sha256: format!("{:x}", hasher.finalize()),
            route: file.route,
            trial: file.trial,
            people: file.people,
            doors: file.doors,
            operator: file.operator,
            sensors: file.sensors,
            camera: file.camera,
            fleet: file.fleet,
            fleet_operators,
            dir,
            mission: OnceLock::new(),
        };
        sc.check(source_name)?;
        // Plan now: a route that cannot be planned must stop the start, not a trial.
        let mission = sc.mission_for(source_name)?;
        sc.check_fleet(source_name, &mission)?;
        Ok(sc)
    }

    /// Every numeric key with its range (the README's table documents the same).
    pub fn ranges(&self) -> Vec<Range> {
        let p = &self.people;
        let d = &self.doors;
        let s = &self.sensors;
        let c = &self.camera;
        vec![
            r("route.dwell_s", self.route.dwell_s, 0.0, 600.0),
            r("trial.duration_s", self.trial.duration_s, 1.0, 86_400.0),
            r("trial.trials", self.trial.trials as f64, 1.0, 1000.0),
            r("people.person_radius_m", p.person_radius_m, 0.05, 1.0),
            r("people.speed_spread", p.speed_spread, 0.0, 0.9),
            r(
                "people.mean_walk_between_pauses_s",
                p.mean_walk_between_pauses_s,
                0.0,
                3600.0,
            ),
            r("people.pause_s[0]", p.pause_s[0], 0.0, 600.0),
            r("people.pause_s[1]", p.pause_s[1], p.pause_s[0], 600.0),
            r("people.courtesy_range_m", p.courtesy_range_m, 0.0, 10.0),
            r("people.turn_back_after_s", p.turn_back_after_s, 0.1, 600.0),
            r("doors.speed_frac_per_s", d.speed_frac_per_s, 0.01, 10.0),
            r("doors.open_s[0]", d.open_s[0], 0.1, 3600.0),
            r("doors.open_s[1]", d.open_s[1], d.open_s[0], 3600.0),
            r("doors.closed_s[0]", d.closed_s[0], 0.0, 3600.0),
            r("doors.closed_s[1]", d.closed_s[1], d.closed_s[0], 3600.0),
            r("doors.auto_open_dwell_s", d.auto_open_dwell_s, 0.0, 60.0),
            r("doors.block_below_frac", d.block_below_frac, 0.0, 1.0),
            r(
                "sensors.occupancy_period_s",
                s.occupancy_period_s,
                0.05,
                60.0,
            ),
            r("sensors.door_period_s", s.door_period_s, 0.05, 60.0),
            r("sensors.range_period_s", s.range_period_s, 0.05, 60.0),
            r("sensors.vitals_period_s", s.vitals_period_s, 0.05, 60.0),
            r("camera.fov_deg", c.fov_deg, 1.0, 180.0),
            r("camera.max_range_m", c.max_range_m, 0.5, 20.0),
            r("camera.resolution_deg", c.resolution_deg, 0.25, 10.0),
            r("camera.noise_sd_at_1m_m", c.noise_sd_at_1m_m, 0.0, 0.5),
            r("camera.dropout_prob", c.dropout_prob, 0.0, 1.0),
            r("camera.period_s", c.period_s, 0.05, 10.0),
            r(
                "fleet.robots",
                f64::from(self.fleet.robots),
                1.0,
                f64::from(MAX_ROBOTS),
            ),
            r("fleet.start_gap_m", self.fleet.start_gap_m, 0.7, 50.0),
        ]
        .into_iter()
        .chain(operator_ranges(&self.operator, self.route.dwell_s))
        .collect()
    }

    /// Robot `i`'s scripted operator's parameters.
    pub fn operator_for(&self, i: usize) -> &OperatorParams {
        self.fleet_operators.get(i).unwrap_or(&self.operator)
    }

    fn check(&self, source_name: &str) -> Result<(), ScenarioError> {
        for c in self.ranges() {
            if !(c.value.is_finite() && c.value >= c.lo && c.value <= c.hi) {
                return Err(ScenarioError::OutOfRange {
                    source_name: source_name.to_string(),
                    key: c.key.to_string(),
                    value: c.value.to_string(),
                    range: format!("[{}, {}]", c.lo, c.hi),
                });
            }
        }
        for (i, o) in self.fleet_operators.iter().enumerate() {
            for c in operator_ranges(o, self.route.dwell_s) {
                if !(c.value.is_finite() && c.value >= c.lo && c.value <= c.hi) {
                    let key = c.key.strip_prefix("operator.").unwrap_or(c.key);
                    return Err(ScenarioError::OutOfRange {
                        source_name: source_name.to_string(),
                        key: format!("fleet.operators[{i}].{key}"),
                        value: c.value.to_string(),
                        range: format!("[{}, {}]", c.lo, c.hi),
                    });
                }
            }
        }
        for (id, l) in &self.people.lanes {
            if !(l.speed_mps.is_finite() && (0.0..=3.0).contains(&l.speed_mps)) {
                return Err(ScenarioError::OutOfRange {
                    source_name: source_name.to_string(),
                    key: format!("people.lanes.{id}.speed_mps"),
                    value: l.speed_mps.to_string(),
                    range: "[0, 3]".into(),
                });
            }
            if l.people > 50 {
                return Err(ScenarioError::OutOfRange {
                    source_name: source_name.to_string(),
                    key: format!("people.lanes.{id}.people"),
                    value: l.people.to_string(),
                    range: "[0, 50]".into(),
                });
            }
        }
        Ok(())
    }

    /// Every robot of the fleet starts on the route's first leg.
    pub fn check_fleet(&self, source_name: &str, mission: &Mission) -> Result<(), ScenarioError> {
        let len_m = mission.legs[0].path.length_m();
        let last = self.fleet.start_s_m(self.fleet.robots.max(1) as usize - 1);
        if last > len_m {
            return Err(ScenarioError::Invalid {
                source_name: source_name.to_string(),
                message: format!(
                    "`fleet`: {} robots {} m apart need {last:.1} m of route; the route from A to B is {len_m:.1} m",
                    self.fleet.robots, self.fleet.start_gap_m
                ),
            });
        }
        for (i, d) in self.fleet.delays.iter().enumerate() {
            if let Err(e) = d.parse::<crate::DelayProfile>() {
                return Err(ScenarioError::Invalid {
                    source_name: source_name.to_string(),
                    message: format!("`fleet.delays[{i}]` = {d:?}: {e}"),
                });
            }
        }
        if self.fleet.delays.len() > self.fleet.robots as usize {
            return Err(ScenarioError::Invalid {
                source_name: source_name.to_string(),
                message: format!(
                    "`fleet.delays` names {} robots; the fleet has {}",
                    self.fleet.delays.len(),
                    self.fleet.robots
                ),
            });
        }
        if self.fleet_operators.len() > self.fleet.robots as usize {
            return Err(ScenarioError::Invalid {
                source_name: source_name.to_string(),
                message: format!(
                    "`fleet.operators` names {} robots; the fleet has {}",
                    self.fleet_operators.len(),
                    self.fleet.robots
                ),
            });
        }
        Ok(())
    }

    fn read_map_file(&self, rel: &str) -> PathBuf {
        match &self.dir {
            Some(d) => d.join(rel),
            None => PathBuf::from(rel),
        }
    }

    /// The layout as this scenario changes it: lanes overridden or dropped,
    /// doors and sensors left out where disabled.
    fn layout(&self, source_name: &str) -> Result<Layout, ScenarioError> {
        let map_err = |message: String| ScenarioError::Map {
            source_name: source_name.to_string(),
            message,
        };
        let mut layout = if self.route.layout == EMBEDDED_WARD {
            Layout::embedded_ward()
        } else {
            let path = self.read_map_file(&self.route.layout);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| map_err(format!("layout {}: {e}", path.display())))?;
            Layout::from_yaml_str(&text)
                .map_err(|e| map_err(format!("layout {}: {e}", path.display())))?
        };
        for id in self.people.lanes.keys() {
            if !layout.people_lanes.iter().any(|l| &l.id == id) {
                return Err(ScenarioError::Invalid {
                    source_name: source_name.to_string(),
                    message: format!(
                        "`people.lanes.{id}`: the layout has no lane {id:?} (it has: {})",
                        layout
                            .people_lanes
                            .iter()
                            .map(|l| l.id.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                });
            }
        }
        if self.people.enabled {
            for lane in &mut layout.people_lanes {
                if let Some(o) = self.people.lanes.get(&lane.id) {
                    lane.people = o.people;
                    lane.speed_mps = o.speed_mps;
                }
            }
        } else {
            layout.people_lanes.clear();
        }
        if !self.doors.enabled {
            layout.doors.clear();
        }
        if !self.sensors.beacons {
            layout.beacons.clear();
        }
        if !self.sensors.occupancy {
            layout.occupancy_zones.clear();
        }
        Ok(layout)
    }

    fn mission_for(&self, source_name: &str) -> Result<Arc<Mission>, ScenarioError> {
        if let Some(m) = self.mission.get() {
            return Ok(m.clone());
        }
        let layout = self.layout(source_name)?;
        let embedded = self.route.map == EMBEDDED_WARD && self.route.layout == EMBEDDED_WARD;
        let mission = if embedded
            && layout == Layout::embedded_ward()
            && self.route.dwell_s == ward_nav::DEFAULT_DWELL_S
        {
            // The compiled-in ward, unchanged: share the process's one plan.
            Mission::embedded_ward()
        } else {
            let grid = if self.route.map == EMBEDDED_WARD {
                OccupancyGrid::embedded_ward()
            } else {
                let path = self.read_map_file(&self.route.map);
                OccupancyGrid::load_yaml(&path).map_err(|e| ScenarioError::Map {
                    source_name: source_name.to_string(),
                    message: format!("{}: {e}", path.display()),
                })?
            };
            let mut m = Mission::plan(Arc::new(grid), Arc::new(layout)).map_err(|e| {
                ScenarioError::Map {
                    source_name: source_name.to_string(),
                    message: format!("no route from A to B: {e}"),
                }
            })?;
            m.dwell_s = self.route.dwell_s;
            Arc::new(m)
        };
        Ok(self.mission.get_or_init(|| mission).clone())
    }

    /// The planned mission of this scenario's world (planned when loaded).
    pub fn mission(&self) -> Arc<Mission> {
        self.mission_for(&self.name)
            .expect("planned when the scenario was loaded")
    }

    /// `{name, sha256}` for reports.
    pub fn id(&self) -> ScenarioId {
        ScenarioId {
            name: self.name.clone(),
            sha256: self.sha256.clone(),
        }
    }
}

/// Which world a report was measured in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioId {
    pub name: String,
    pub sha256: String,
}
