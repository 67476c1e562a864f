//! The fleet's traffic rule on a straight 40 m leg with one narrow stretch
//! (10–20 m) and the goal's last 8 m: who holds, where, and who goes.

use ward_nav::traffic::{OnLeg, Other, TrafficRule};
use ward_nav::Path;

const RULE: TrafficRule = TrafficRule {
    robot_radius_m: 0.3,
    ahead_m: 4.0,
    pass_lateral_m: 1.3,
    pass_mps: 0.3,
    standoff_m: 0.8,
    decel_mps2: 0.3,
    look_m: 5.0,
};
const NARROW: [(f64, f64); 1] = [(10.0, 20.0)];
const EAST: f64 = 0.0;
const WEST: f64 = std::f64::consts::PI;

fn leg() -> Path {
    Path::new(vec![[0.0, 0.0], [40.0, 0.0]])
}

fn cap(path: &Path, s_m: f64, others: &[Other]) -> f64 {
    let me = OnLeg {
        id: "r2",
        path,
        narrow: &NARROW,
        s_m,
        xy_m: [s_m, 0.0],
        heading_rad: EAST,
    };
    RULE.limit(&me, others, 1.0)
}

fn at(id: &str, x_m: f64, y_m: f64, theta_rad: f64) -> Other<'_> {
    Other {
        id,
        xy_m: [x_m, y_m],
        theta_rad,
    }
}

#[test]
fn alone_or_with_robots_out_of_the_way_nothing_is_capped() {
    let p = leg();
    assert_eq!(cap(&p, 5.0, &[]), 1.0);
    // Far behind, going the same way; and far beyond the narrow stretch, going away.
    assert_eq!(
        cap(
            &p,
            5.0,
            &[at("r1", 1.0, 0.0, EAST), at("r3", 28.0, 0.0, EAST)]
        ),
        1.0
    );
}

#[test]
fn an_oncoming_robot_in_a_narrow_stretch_holds_the_other_short_of_it() {
    let p = leg();
    let inside = [at("r1", 15.0, 0.0, WEST)];
    // 2 m short of the stretch: brake to stop 0.8 m short of it.
    let v = cap(&p, 8.0, &inside);
    let want = (2.0 * RULE.decel_mps2 * (2.0 - RULE.standoff_m)).sqrt();
    assert!((v - want).abs() < 1e-9, "{v} against {want}");
    assert_eq!(cap(&p, 9.3, &inside), 0.0, "past the hold point: stop");
    // Once in the stretch, it is this robot's: no hold.
    assert_eq!(cap(&p, 10.5, &[at("r1", 25.0, 0.0, WEST)]), 1.0);
}

#[test]
fn of_two_robots_coming_to_a_narrow_stretch_the_nearer_goes_first() {
    let p = leg();
    // r1 is 1 m beyond the far end, this robot 1.5 m before the near end: r1 first.
    assert!(cap(&p, 8.5, &[at("r1", 21.0, 0.0, WEST)]) < 0.7);
    // r1 is 5 m beyond the far end, this robot 1 m before: this robot first.
    assert_eq!(cap(&p, 9.0, &[at("r1", 25.0, 0.0, WEST)]), 1.0);
}

#[test]
fn the_goal_is_one_robot_at_a_time_and_a_robot_ahead_is_followed() {
    let p = leg();
    // r1 at the goal (40 m): hold at its edge (32 m) less the standoff.
    let goal = [at("r1", 39.5, 0.0, WEST)];
    assert_eq!(cap(&p, 31.5, &goal), 0.0);
    assert!(cap(&p, 30.5, &goal) < 0.7);
    // A robot 2 m ahead, the same way: kept 0.8 m beyond the two outlines.
    let v = cap(&p, 22.0, &[at("r1", 24.0, 0.0, EAST)]);
    let want = (2.0 * RULE.decel_mps2 * (2.0 - 0.6 - 0.8)).sqrt();
    assert!((v - want).abs() < 1e-9, "{v} against {want}");
    // An oncoming robot beside the lane (1 m over): passed at a walking pace.
    assert_eq!(cap(&p, 22.0, &[at("r1", 24.0, 1.0, WEST)]), RULE.pass_mps);
}
