//! Several robots in one world: they see each other, touch each other
//! (counted), and a world that could not start them is refused.

use ward_nav::Mission;
use ward_proto::Id;
use ward_sim::dynamics::DriveInput;
use ward_sim::world::{RobotStart, WorldError};
use ward_sim::{World, WorldConfig};

fn id(s: &str) -> Id {
    Id::new(s).expect("id")
}

/// The ward with nobody about and every door held open: only robots and walls.
fn world(starts: &[(&str, f64)]) -> Result<World, WorldError> {
    let mut wc = WorldConfig::new(7, id("r1"));
    wc.robots = starts
        .iter()
        .map(|&(r, s)| RobotStart {
            id: id(r),
            start_s_m: s,
        })
        .collect();
    let mut mission = (*Mission::embedded_ward()).clone();
    let mut layout = (*mission.layout).clone();
    layout.people_lanes.clear();
    layout.doors.clear();
    mission.layout = std::sync::Arc::new(layout);
    wc.camera.enabled = true;
    World::new(wc, std::sync::Arc::new(mission))
}

const FULL: DriveInput = DriveInput {
    duty_l: 0.6,
    duty_r: 0.6,
    brake: false,
};

#[test]
fn a_robot_ahead_is_an_obstacle_to_the_ranger_and_the_camera() {
    let alone = world(&[("r1", 0.0)]).expect("world");
    let mut two = world(&[("r1", 0.0), ("r2", 3.0)]).expect("world");
    let r = 0.3;
    let (a, b) = (two.pose(0), two.pose(1));
    let gap = (a.x_m - b.x_m).hypot(a.y_m - b.y_m) - 2.0 * r;
    let seen = two.front_range_m(0);
    // Off the centre line the beam meets r2's outline a little further on.
    assert!(
        seen >= gap - 0.05 && seen <= gap + 0.3,
        "r1 sees r2 {seen:.2} m ahead; the gap is {gap:.2} m"
    );
    assert!(
        alone.front_range_m(0) > seen + 1.0,
        "without r2 the way is clear"
    );
    // r2 faces away from r1: nothing of r1 ahead of it.
    assert!(two.front_range_m(1) > seen + 1.0);
    let scan = two.depth_scan(0).expect("a frame at tick 0");
    let centre = scan.ranges_m[scan.ranges_m.len() / 2];
    let centre = f64::from(centre);
    assert!(
        centre >= gap - 0.15 && centre <= gap + 0.35,
        "the camera's middle beam reads {centre} m, the gap is {gap:.2} m"
    );
    let truth = two.truth();
    assert_eq!(truth.robots.len(), 2);
    assert_eq!(truth.robots[1].robot, id("r2"));
}

#[test]
fn robots_that_touch_count_a_collision_each_once() {
    let mut w = world(&[("r1", 0.0), ("r2", 2.0)]).expect("world");
    let mut ticks = 0;
    while w.collisions(0) == 0 && ticks < 200 {
        // r1 drives into r2, which stands still.
        w.step(&[FULL, DriveInput::default()]);
        ticks += 1;
    }
    assert!(ticks < 200, "r1 never reached r2");
    for _ in 0..20 {
        w.step(&[FULL, DriveInput::default()]);
    }
    let t = w.truth();
    for r in &t.robots {
        assert_eq!(
            r.collisions, 1,
            "{}: one contact, however long it lasts",
            r.robot
        );
        assert_eq!(r.robot_collisions, 1, "{}", r.robot);
        assert_eq!(r.min_robot_clearance_m, 0.0);
        assert!(r.min_clearance_m >= 1.0e6 - 1.0, "nobody else about");
    }
}

#[test]
fn robots_apart_keep_their_clearance_and_no_contact() {
    let mut w = world(&[("r1", 0.0), ("r2", 6.0)]).expect("world");
    for _ in 0..30 {
        w.step(&[DriveInput::default(), DriveInput::default()]);
    }
    let t = w.truth();
    for r in &t.robots {
        assert_eq!(r.collisions, 0);
        assert!(
            (4.0..6.0).contains(&r.min_robot_clearance_m),
            "{}: {}",
            r.robot,
            r.min_robot_clearance_m
        );
    }
}

#[test]
fn a_world_that_cannot_start_its_robots_is_refused() {
    assert!(matches!(world(&[]), Err(WorldError::NoRobot)));
    assert!(matches!(
        world(&[("r1", 0.0), ("r1", 5.0)]),
        Err(WorldError::DuplicateRobot(_))
    ));
    assert!(matches!(
        world(&[("r1", 0.0), ("r2", 0.4)]),
        Err(WorldError::StartsOverlap { .. })
    ));
    assert!(matches!(
        world(&[("r1", 0.0), ("r2", 1.0e4)]),
        Err(WorldError::StartOffRoute { .. })
    ));
    assert!(matches!(
        world(&[("r1", f64::NAN)]),
        Err(WorldError::StartOffRoute { .. })
    ));
}

#[test]
fn the_first_robot_of_a_fleet_reads_the_same_noise_as_a_robot_alone() {
    let mut alone = world(&[("r1", 0.0)]).expect("world");
    let mut fleet = world(&[("r1", 0.0), ("r2", 30.0)]).expect("world");
    for _ in 0..50 {
        let (a, b) = (alone.hw_state(0), fleet.hw_state(0));
        assert_eq!(a.pose, b.pose);
        assert_eq!(a.wheel_radps, b.wheel_radps);
        alone.step(&[FULL]);
        fleet.step(&[FULL, FULL]);
    }
}
