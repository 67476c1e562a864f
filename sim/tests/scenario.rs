//! Scenario files: the shipped ones load, the busy ward's file holds exactly
//! the world the code used to hard-code, and bad files are refused with an
//! error that names the key.

use std::sync::Arc;

use ward_nav::Mission;
use ward_sim::crowd::CrowdParams;
use ward_sim::doors::DoorParams;
use ward_sim::scenario::{Scenario, ScenarioError, BUILTIN};
use ward_sim::{OperatorParams, SensorPeriods};

const BUSY: &str = include_str!("../scenarios/busy.toml");

fn err(text: &str) -> String {
    match Scenario::from_str("test.toml", text, None) {
        Ok(_) => panic!("accepted a bad scenario:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_busy_file_is_the_world_the_code_defaults_to() {
    let busy = Scenario::load("busy").expect("busy loads");
    assert_eq!(busy.name, "busy");
    assert_eq!(busy.operator, OperatorParams::default());
    assert_eq!(busy.people.crowd(), CrowdParams::default());
    assert!(busy.people.enabled && busy.people.lanes.is_empty());
    assert_eq!(busy.doors.params(), DoorParams::default());
    assert!(busy.doors.enabled);
    assert_eq!(busy.sensors.periods(), SensorPeriods::default());
    assert!(busy.sensors.beacons && busy.sensors.occupancy);
    assert_eq!(busy.trial.duration_s, 1800.0);
    assert_eq!(busy.trial.trials, 15);
    assert!(
        Arc::ptr_eq(&busy.mission(), &Mission::embedded_ward()),
        "the busy ward drives the compiled-in mission itself"
    );
    assert_eq!(busy.sha256.len(), 64);
}

#[test]
fn every_shipped_scenario_loads_and_plans_the_95_m_route() {
    for (name, _) in BUILTIN {
        let s = Scenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name, name);
        let len = s.mission().legs[0].path.length_m();
        assert!((90.0..100.0).contains(&len), "{name}: route {len} m");
    }
}

#[test]
fn the_paper_world_has_static_obstacles_only() {
    let paper = Scenario::load("paper").expect("paper loads");
    let m = paper.mission();
    assert!(m.layout.people_lanes.is_empty(), "nobody walks");
    assert!(m.layout.doors.is_empty(), "no door closes across the route");
    let busy = Mission::embedded_ward();
    assert_eq!(
        m.legs[0].path.length_m(),
        busy.legs[0].path.length_m(),
        "the same route"
    );
    assert_eq!(
        m.legs[0].profile.v_mps, busy.legs[0].profile.v_mps,
        "the same target speed curve"
    );
}

#[test]
fn an_unknown_key_is_refused_by_name() {
    let text = BUSY.replace("reaction_s = 0.6", "reaction_s = 0.6\nreacton_s = 0.6");
    let e = err(&text);
    assert!(e.contains("reacton_s"), "{e}");
    let e = err(&format!("{BUSY}\n[weather]\nrain = true\n"));
    assert!(e.contains("weather"), "{e}");
}

#[test]
fn a_value_out_of_range_names_the_key_the_value_and_the_range() {
    let e = err(&BUSY.replace("reaction_s = 0.6", "reaction_s = 9.0"));
    assert!(e.contains("operator.reaction_s"), "{e}");
    assert!(e.contains('9'), "{e}");
    assert!(e.contains("[0, 5]"), "{e}");
    let e = err(&BUSY.replace("preference = [0.95, 1.02]", "preference = [1.02, 0.95]"));
    assert!(e.contains("operator.preference[1]"), "{e}");
    let e = err(&BUSY.replace("duration_s = 1800.0", "duration_s = nan"));
    assert!(e.contains("trial.duration_s"), "{e}");
    let e = err(&BUSY.replace("trials = 15", "trials = 0"));
    assert!(e.contains("trial.trials"), "{e}");
}

#[test]
fn a_missing_key_or_a_wrong_type_is_refused_by_name() {
    let e = err(&BUSY.replace("courtesy_range_m = 1.2\n", ""));
    assert!(e.contains("courtesy_range_m"), "{e}");
    let e = err(&BUSY.replace("dwell_s = 20.0", "dwell_s = \"long\""));
    assert!(e.contains("dwell_s"), "{e}");
}

#[test]
fn a_file_may_start_from_a_shipped_scenario() {
    let text = r#"
base = "busy"
name = "quiet-nights"
[people]
enabled = false
[operator]
preference = [0.9, 0.95]
"#;
    let s = Scenario::from_str("quiet.toml", text, None).expect("a partial file on a base loads");
    assert_eq!(s.name, "quiet-nights");
    assert!(!s.people.enabled);
    assert_eq!(s.operator.preference, [0.9, 0.95]);
    assert_eq!(s.operator.reaction_s, 0.6, "the rest comes from the base");
    assert_ne!(s.sha256, Scenario::load("busy").expect("busy").sha256);
    assert!(s.mission().layout.people_lanes.is_empty());
    let e = err("base = \"hospital\"\nname = \"x\"\n");
    assert!(e.contains("hospital"), "{e}");
}

#[test]
fn lane_overrides_must_name_a_lane_of_the_layout() {
    let text = "base = \"busy\"\nname = \"x\"\n[people.lanes.corridor_east]\npeople = 5\nspeed_mps = 0.8\n";
    let s = Scenario::from_str("x.toml", text, None).expect("a lane override loads");
    let lane = s
        .mission()
        .layout
        .people_lanes
        .iter()
        .find(|l| l.id == "corridor_east")
        .cloned()
        .expect("lane");
    assert_eq!((lane.people, lane.speed_mps), (5, 0.8));
    let e = err(&text.replace("corridor_east", "roof"));
    assert!(
        e.contains("people.lanes.roof") && e.contains("corridor_east"),
        "{e}"
    );
    let e = err(&text.replace("speed_mps = 0.8", "speed_mps = 8.0"));
    assert!(e.contains("people.lanes.corridor_east.speed_mps"), "{e}");
}

#[test]
fn a_missing_map_file_is_an_error_before_anything_starts() {
    let text = "base = \"busy\"\nname = \"x\"\n[route]\nmap = \"no/such/map.yaml\"\n";
    match Scenario::from_str("x.toml", text, None) {
        Err(ScenarioError::Map { message, .. }) => {
            assert!(message.contains("no/such/map.yaml"), "{message}")
        }
        other => panic!("expected a map error, got {other:?}"),
    }
    match Scenario::load("/no/such/scenario.toml") {
        Err(ScenarioError::NotFound(..)) => {}
        other => panic!("expected not found, got {other:?}"),
    }
}

#[test]
fn the_readme_documents_every_key() {
    let readme = include_str!("../scenarios/README.md");
    let busy = Scenario::load("busy").expect("busy");
    let mut keys: Vec<String> = busy
        .ranges()
        .iter()
        .map(|r| r.key.split('[').next().unwrap_or(r.key).to_string())
        .collect();
    // And every key the shipped files set, numeric or not.
    for (_, text) in BUILTIN {
        let t: toml::Table = text.parse().expect("toml");
        for (section, v) in &t {
            match v {
                toml::Value::Table(tab) => {
                    keys.extend(tab.keys().map(|k| format!("{section}.{k}")))
                }
                _ => keys.push(section.clone()),
            }
        }
    }
    keys.sort();
    keys.dedup();
    let missing: Vec<&String> = keys
        .iter()
        .filter(|k| !readme.contains(&format!("`{k}`")))
        .collect();
    assert!(
        missing.is_empty(),
        "sim/scenarios/README.md lacks {missing:?}"
    );
}

#[test]
fn a_fleet_gives_its_robots_their_own_networks_or_is_refused_by_name() {
    let text = "base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 3\nstart_gap_m = 8.0\ndelays = [\"1\", \"ramp:0:30:600\"]\n";
    let s = Scenario::from_str("x.toml", text, None).expect("a fleet with delays loads");
    assert_eq!(s.fleet.robots, 3);
    assert_eq!(s.fleet.delay(0).map(|d| d.base.at(0.0)), Some(1.0));
    assert_eq!(s.fleet.delay(1).map(|d| d.base.at(600.0)), Some(30.0));
    assert!(s.fleet.delay(2).is_none(), "r3 takes the delay it is given");
    let e = err("base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 2\nstart_gap_m = 8.0\ndelays = [\"1\", \"soon\"]\n");
    assert!(e.contains("fleet.delays[1]") && e.contains("soon"), "{e}");
    let e = err("base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 1\nstart_gap_m = 8.0\ndelays = [\"1\", \"2\"]\n");
    assert!(e.contains("fleet.delays") && e.contains("names 2"), "{e}");
    let e = err("base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 50\nstart_gap_m = 10.0\n");
    assert!(e.contains("fleet") && e.contains("route"), "{e}");
}

#[test]
fn a_fleet_gives_its_robots_their_own_operators_over_the_operator_table_or_is_refused_by_name() {
    let text = "base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 3\nstart_gap_m = 8.0\n\
                operators = [{ reaction_s = 1.5 }, {}, { preference = [0.5, 0.6] }]\n";
    let s = Scenario::from_str("x.toml", text, None).expect("a fleet with operators loads");
    let base = Scenario::busy();
    assert_eq!(s.operator_for(0).reaction_s, 1.5);
    assert_eq!(
        s.operator_for(0).preview_s,
        base.operator.preview_s,
        "the keys not given are the [operator] table's"
    );
    assert_eq!(s.operator_for(1), &base.operator);
    assert_eq!(s.operator_for(2).preference, [0.5, 0.6]);
    assert_eq!(s.operator_for(2).reaction_s, base.operator.reaction_s);
    let e = err("base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 2\nstart_gap_m = 8.0\noperators = [{}, { reaction_s = 9.0 }]\n");
    assert!(
        e.contains("fleet.operators[1].reaction_s") && e.contains('9'),
        "{e}"
    );
    let e = err("base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 2\nstart_gap_m = 8.0\noperators = [{ hurry = 1.0 }]\n");
    assert!(
        e.contains("fleet.operators[0]") && e.contains("hurry"),
        "{e}"
    );
    let e = err("base = \"busy\"\nname = \"x\"\n[fleet]\nrobots = 1\nstart_gap_m = 8.0\noperators = [{}, {}]\n");
    assert!(
        e.contains("fleet.operators") && e.contains("names 2"),
        "{e}"
    );
}
