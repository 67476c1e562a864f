//! Pedestrian behaviour and geometry.

use ward_nav::{Lane, Layout, OccupancyGrid};
use ward_sim::crowd::*;
use ward_sim::rng::stream;

const DT_S: f64 = 0.05;

fn lane(id: &str, points: &[[f64; 2]], people: u32, speed: f64) -> Lane {
    Lane {
        id: id.into(),
        points_m: points.to_vec(),
        people,
        speed_mps: speed,
    }
}

fn lanes() -> Vec<Lane> {
    vec![
        lane("straight", &[[0.0, 0.0], [10.0, 0.0]], 3, 1.1),
        lane(
            "bent",
            &[[0.0, 5.0], [4.0, 5.0], [4.0, 9.0], [8.0, 12.0]],
            2,
            1.0,
        ),
    ]
}

fn dist_to_polyline(p: [f64; 2], pts: &[[f64; 2]]) -> f64 {
    pts.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let l2 = ab[0] * ab[0] + ab[1] * ab[1];
            let u = if l2 > 0.0 {
                (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p[0] - a[0] - u * ab[0]).hypot(p[1] - a[1] - u * ab[1])
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn same_seed_same_trajectory() {
    let run = |seed| {
        let mut rng = stream(seed, "crowd");
        let mut c = Crowd::new(&lanes(), &mut rng).expect("valid lanes");
        let mut out = Vec::new();
        for i in 0..2000 {
            let robot = [f64::from(i) * 0.005, 0.3];
            c.step(DT_S, &[robot], &mut rng);
            out.extend(c.people().iter().map(|p| p.pos_m));
        }
        out
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

#[test]
fn counts_speeds_and_lane_membership() {
    let mut rng = stream(1, "crowd");
    let ls = lanes();
    let mut c = Crowd::new(&ls, &mut rng).expect("valid lanes");
    assert_eq!(c.people().len(), 5);
    let mut max_speed = [0.0f64; 2];
    let mut moved = [false; 5];
    let start: Vec<[f64; 2]> = c.people().iter().map(|p| p.pos_m).collect();
    for _ in 0..12_000 {
        c.step(DT_S, &[[100.0, 100.0]], &mut rng);
        for p in c.people() {
            let li = c.lane_of(p.id).expect("lane");
            assert!(
                dist_to_polyline(p.pos_m, &ls[li].points_m) < 1e-9,
                "person {} left lane",
                p.id
            );
            assert_eq!(p.radius_m, 0.25);
            let s = p.vel_mps[0].hypot(p.vel_mps[1]);
            max_speed[li] = max_speed[li].max(s);
            if p.pos_m != start[p.id as usize] {
                moved[p.id as usize] = true;
            }
        }
    }
    assert!(moved.iter().all(|m| *m));
    // Lane speed ± 20 % (small slack for corner cutting in the finite difference).
    assert!(max_speed[0] <= 1.1 * 1.2 + 1e-9 && max_speed[0] >= 1.1 * 0.8);
    assert!(max_speed[1] <= 1.0 * 1.2 + 1e-9);
}

#[test]
fn person_stops_for_a_stationary_robot() {
    // One person per seed, walking a long lane through a robot parked on it.
    for seed in 0..20 {
        let mut rng = stream(seed, "crowd");
        let ls = vec![lane("l", &[[0.0, 0.0], [40.0, 0.0]], 1, 1.4)];
        let robot = [20.0, 0.0];
        let mut c = Crowd::with_keep_clear(&ls, CrowdParams::default(), &[(robot, 1.5)], &mut rng)
            .expect("lane");
        let robot_radius_m = 0.3;
        let mut min_clear = f64::INFINITY;
        for _ in 0..4000 {
            c.step(DT_S, &[robot], &mut rng);
            min_clear = min_clear.min(c.nearest_distance(robot) - robot_radius_m);
        }
        assert!(min_clear > 0.3, "seed {seed}: clearance {min_clear}");
        assert!(
            min_clear < 1.0,
            "seed {seed}: never approached the robot ({min_clear})"
        );
    }
}

#[test]
fn person_ahead_waits_then_turns_back() {
    let mut rng = stream(3, "crowd");
    let ls = vec![lane("l", &[[0.0, 0.0], [40.0, 0.0]], 1, 1.0)];
    let mut c = Crowd::new(&ls, &mut rng).expect("lane");
    // Put the robot just ahead of the person, wherever they started.
    c.step(DT_S, &[[1e3, 1e3]], &mut rng);
    let p = c.people()[0];
    let dir = if p.vel_mps[0] >= 0.0 { 1.0 } else { -1.0 };
    let robot = [p.pos_m[0] + dir * 1.0, 0.0];
    c.step(DT_S, &[robot], &mut rng);
    let stopped_at = c.people()[0].pos_m;
    assert_eq!(c.people()[0].vel_mps, [0.0, 0.0]);
    for _ in 0..20 {
        c.step(DT_S, &[robot], &mut rng);
    }
    assert_eq!(
        c.people()[0].pos_m,
        stopped_at,
        "walked on toward the robot"
    );
    // Eventually they give up and walk away (or a pause ends): never closer.
    for _ in 0..400 {
        c.step(DT_S, &[robot], &mut rng);
        let d = (c.people()[0].pos_m[0] - robot[0]).abs();
        assert!(d >= 0.999, "approached to {d}");
    }
    assert!(
        (c.people()[0].pos_m[0] - robot[0]).abs() > 2.0,
        "never turned back"
    );
}

#[test]
fn raycast_hits_a_person_ahead() {
    let mut rng = stream(4, "crowd");
    let ls = vec![lane("l", &[[5.0, -1.0], [5.0, 1.0]], 1, 0.0)];
    let c = Crowd::new(&ls, &mut rng).expect("lane");
    let p = c.people()[0];
    assert_eq!(p.pos_m[0], 5.0);
    let bearing = p.pos_m[1].atan2(5.0);
    let r = c.raycast(0.0, 0.0, bearing, 20.0);
    let expected = p.pos_m[0].hypot(p.pos_m[1]) - 0.25;
    assert!(
        (r - expected).abs() < 1e-9,
        "range {r}, expected {expected}"
    );
    assert_eq!(
        c.raycast(0.0, 0.0, bearing + std::f64::consts::PI, 20.0),
        20.0
    );
    assert_eq!(c.raycast(0.0, 0.0, bearing, 2.0), 2.0);
    assert_eq!(c.raycast(p.pos_m[0], p.pos_m[1], 0.3, 20.0), 0.0);
    assert!((c.nearest_distance([0.0, p.pos_m[1]]) - 4.75).abs() < 1e-9);
}

#[test]
fn invalid_lanes_are_rejected() {
    let mut rng = stream(0, "crowd");
    assert!(Crowd::new(&[lane("one", &[[0.0, 0.0]], 1, 1.0)], &mut rng).is_err());
    assert!(Crowd::new(
        &[lane("nan", &[[0.0, 0.0], [f64::NAN, 1.0]], 1, 1.0)],
        &mut rng
    )
    .is_err());
    assert!(Crowd::new(&[lane("neg", &[[0.0, 0.0], [1.0, 1.0]], 1, -1.0)], &mut rng).is_err());
    // Degenerate (zero-length) lane: people just stand there, no NaN.
    let mut c =
        Crowd::new(&[lane("dot", &[[1.0, 1.0], [1.0, 1.0]], 2, 1.0)], &mut rng).expect("dot");
    c.step(DT_S, &[[0.0, 0.0]], &mut rng);
    assert!(c.people().iter().all(|p| p.pos_m == [1.0, 1.0]));
}

#[test]
fn embedded_ward_lanes_are_free_and_walkable() {
    let layout = Layout::embedded_ward();
    let grid = OccupancyGrid::embedded_ward();
    Crowd::validate_against(&layout.people_lanes, &grid).expect("lanes free");
    let mut rng = stream(7, "crowd");
    let mut c = Crowd::new(&layout.people_lanes, &mut rng).expect("lanes valid");
    let expected: u32 = layout.people_lanes.iter().map(|l| l.people).sum();
    assert_eq!(c.people().len() as u32, expected);
    for _ in 0..2000 {
        c.step(DT_S, &[layout.start_a_m], &mut rng);
        for p in c.people() {
            assert!(
                !grid.occupied_at(p.pos_m[0], p.pos_m[1]),
                "person {} in a wall",
                p.id
            );
        }
    }
}
