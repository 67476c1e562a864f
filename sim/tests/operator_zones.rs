//! The scripted operator keeps the limits of the zone the robot is in, as the
//! robot's safety layer does: never asking for more than that zone's speed
//! limit, never ramping faster than its acceleration limit. Both sides must
//! agree on where a zone begins, or every doorway exit scores a control
//! error that no controller can avoid. Driven on the paper scenario's two
//! legs with a robot that tracks the operator exactly.

mod common;

use std::sync::Arc;

use ward_sim::operator::ScriptedOperator;
use ward_sim::scenario::Scenario;

const DT_S: f64 = 0.1;

#[test]
fn the_operator_keeps_the_limits_of_the_zone_the_robot_is_in() {
    let world = Scenario::load("paper").expect("paper scenario");
    let mission = world.mission();
    let mut params = world.operator.clone();
    params.jitter_mps = 0.0;
    params.preference = [1.01, 1.01];
    let mut op = ScriptedOperator::new(params, Arc::clone(&mission), 3);
    let (mut leg, mut s, mut v) = (0usize, 0.0f64, 0.0f64);
    let (mut over_speed, mut over_accel, mut in_doorways) = (0usize, 0usize, 0usize);
    for tick in 0..4000u64 {
        let t = tick as f64 * DT_S;
        let path = &mission.legs[leg].path;
        let [x, y] = path.point_at(s);
        let truth = common::robot_on_path(tick, t, path, s, v);
        let intent = op.step(&truth);
        if intent.leg != leg {
            (leg, s) = (intent.leg, 0.0);
        }
        let zone = mission
            .layout
            .zone_at([x, y])
            .expect("the route stays on the map");
        if zone.speed_limit_mps < 0.5 {
            in_doorways += 1;
        }
        if intent.v_ref_mps > zone.speed_limit_mps + 1e-9 {
            over_speed += 1;
            eprintln!(
                "t={t:.1} ({x:.2}, {y:.2}) in {}: intent {:.3} > limit {:.3}",
                zone.name, intent.v_ref_mps, zone.speed_limit_mps
            );
        }
        if intent.v_ref_mps - v > zone.accel_limit_mps2 * DT_S + 1e-9 {
            over_accel += 1;
            eprintln!(
                "t={t:.1} ({x:.2}, {y:.2}) in {}: ramp {:.3} m/s^2 > limit {:.3}",
                zone.name,
                (intent.v_ref_mps - v) / DT_S,
                zone.accel_limit_mps2
            );
        }
        v = intent.v_ref_mps;
        s += v * DT_S;
    }
    assert!(
        in_doorways > 50,
        "the drive crossed the doorways ({in_doorways} ticks in them)"
    );
    assert_eq!(
        (over_speed, over_accel),
        (0, 0),
        "ticks over the zone's speed and accel limits"
    );
}
