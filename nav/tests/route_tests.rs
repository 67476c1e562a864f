//! The shipped ward: the A→B route, its zones, doors, lanes and beacons, plus the A*
//! planner's error cases, path geometry and the speed profile.

use ward_nav::{
    plan, Layout, OccupancyGrid, Path, PlanError, Rect, SpeedProfile, ZoneKind,
    DEFAULT_ROBOT_RADIUS_M,
};

fn ward() -> (OccupancyGrid, Layout) {
    (OccupancyGrid::embedded_ward(), Layout::embedded_ward())
}

fn route() -> (OccupancyGrid, Layout, Path) {
    let (map, layout) = ward();
    let inflated = map.inflate(layout.robot_radius_m);
    let t = std::time::Instant::now();
    let path = plan(&inflated, layout.start_a_m, layout.goal_b_m).expect("route A->B");
    println!("A* on the ward map: {:?}", t.elapsed());
    (map, layout, path)
}

fn samples(path: &Path, ds: f64) -> impl Iterator<Item = (f64, [f64; 2])> + '_ {
    let n = (path.length_m() / ds).ceil() as usize;
    (0..=n).map(move |i| {
        let s = (i as f64 * ds).min(path.length_m());
        (s, path.point_at(s))
    })
}

#[test]
fn route_a_to_b_is_95_m() {
    let (_, layout, path) = route();
    let len = path.length_m();
    println!("route A->B: {len:.3} m, {} points", path.points_m.len());
    assert!((93.0..=97.0).contains(&len), "route length {len}");
    assert!(
        path.points_m.len() < 40,
        "shortcutting leaves a short polyline"
    );
    assert_eq!(path.points_m[0], layout.start_a_m);
    assert_eq!(*path.points_m.last().unwrap(), layout.goal_b_m);
    assert_eq!(layout.robot_radius_m, DEFAULT_ROBOT_RADIUS_M);
}

#[test]
fn return_leg_b_to_a_plans_too() {
    let (map, layout) = ward();
    let inflated = map.inflate(layout.robot_radius_m);
    let back = plan(&inflated, layout.goal_b_m, layout.start_a_m).expect("route B->A");
    assert!(
        (93.0..=97.0).contains(&back.length_m()),
        "return leg {}",
        back.length_m()
    );
}

#[test]
fn route_is_collision_free_on_the_raw_map() {
    let (map, layout, path) = route();
    for (s, p) in samples(&path, 0.02) {
        assert!(
            !map.circle_collides(p[0], p[1], layout.robot_radius_m),
            "collision at s={s:.2} {p:?}"
        );
    }
}

#[test]
fn every_route_point_is_in_a_zone() {
    let (_, layout, path) = route();
    let mut kinds = std::collections::HashSet::new();
    for (s, p) in samples(&path, 0.05) {
        let z = layout
            .zone_at(p)
            .unwrap_or_else(|| panic!("no zone at s={s:.2} {p:?}"));
        kinds.insert(z.kind);
    }
    for k in [
        ZoneKind::Entrance,
        ZoneKind::Lobby,
        ZoneKind::Corridor,
        ZoneKind::Doorway,
        ZoneKind::NurseStation,
        ZoneKind::Ward,
    ] {
        assert!(kinds.contains(&k), "route passes a {k:?} zone");
    }
    assert_eq!(
        layout.zone_at(layout.start_a_m).unwrap().kind,
        ZoneKind::Entrance
    );
    assert_eq!(
        layout.zone_at(layout.goal_b_m).unwrap().kind,
        ZoneKind::Ward
    );
}

#[test]
fn doors_cross_the_route_and_span_the_passage() {
    let (map, layout, path) = route();
    assert!((2..=3).contains(&layout.doors.len()));
    for door in &layout.doors {
        assert!(
            samples(&path, 0.02).any(|(_, p)| door.rect.contains(p)),
            "door {} not on the route",
            door.id
        );
        let [x0, y0] = door.rect.min_m;
        let [x1, y1] = door.rect.max_m;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let eps = 0.01;
        // The leaf runs along its longer side; just past both ends is wall, inside is free.
        let (inside, beyond) = if x1 - x0 < y1 - y0 {
            (
                [[cx, y0 + eps], [cx, y1 - eps]],
                [[cx, y0 - eps], [cx, y1 + eps]],
            )
        } else {
            (
                [[x0 + eps, cy], [x1 - eps, cy]],
                [[x0 - eps, cy], [x1 + eps, cy]],
            )
        };
        for p in inside {
            assert!(
                !map.occupied_at(p[0], p[1]),
                "door {} interior {p:?} is free",
                door.id
            );
        }
        for p in beyond {
            assert!(
                map.occupied_at(p[0], p[1]),
                "door {} ends at a wall {p:?}",
                door.id
            );
        }
    }
}

#[test]
fn lanes_beacons_and_fixtures_are_in_free_space() {
    let (map, layout, path) = route();
    assert!(!layout.people_lanes.is_empty());
    for lane in &layout.people_lanes {
        for p in &lane.points_m {
            assert!(!map.occupied_at(p[0], p[1]), "lane {} point {p:?}", lane.id);
        }
        for w in lane.points_m.windows(2) {
            assert!(
                map.segment_free(w[0], w[1]),
                "lane {} segment {w:?}",
                lane.id
            );
        }
    }
    // Corridor lanes run beside the robot; lobby lanes cross its route.
    let corridor_lane = layout
        .people_lanes
        .iter()
        .find(|l| l.id == "corridor_east")
        .unwrap();
    for p in &corridor_lane.points_m {
        let s = path.project(*p, None);
        let q = path.point_at(s);
        let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
        assert!((0.6..=1.0).contains(&d), "corridor lane offset {d}");
    }
    let crossing = layout
        .people_lanes
        .iter()
        .find(|l| l.id == "lobby_cross_w")
        .unwrap();
    let (a, b) = (crossing.points_m[0], crossing.points_m[1]);
    assert!(
        samples(&path, 0.05).any(|(_, p)| (p[0] - a[0]).abs() < 0.05 && p[1] > a[1] && p[1] < b[1])
    );

    assert!(layout.beacons.len() >= 6);
    for b in &layout.beacons {
        assert!(!map.occupied_at(b.pos_m[0], b.pos_m[1]), "beacon {}", b.id);
        assert!(
            layout.zone_at(b.pos_m).is_some(),
            "beacon {} in a zone",
            b.id
        );
        let range = map.raycast(b.pos_m[0], b.pos_m[1], b.dir_rad, b.max_range_m);
        assert!(
            range > 3.0,
            "beacon {} looks along the corridor, sees {range}",
            b.id
        );
    }
    assert!(!map.occupied_at(layout.nurse_station_m[0], layout.nurse_station_m[1]));
    let bed = layout.vitals_bed.pos_m;
    let d_bed =
        ((bed[0] - layout.goal_b_m[0]).powi(2) + (bed[1] - layout.goal_b_m[1]).powi(2)).sqrt();
    assert!(d_bed < 4.0, "vitals bed near B");
    for name in &layout.occupancy_zones {
        assert!(layout.zone_named(name).is_some());
    }
}

#[test]
fn layout_round_trips_and_rejects_bad_input() {
    let layout = Layout::embedded_ward();
    let text = layout.to_yaml_string().unwrap();
    assert_eq!(Layout::from_yaml_str(&text).unwrap(), layout);
    assert!(matches!(
        Layout::from_yaml_str("robot_radius_m: [oops"),
        Err(ward_nav::LayoutError::Yaml(_))
    ));
    let negative = text.replace("robot_radius_m: 0.3", "robot_radius_m: -0.3");
    assert!(matches!(
        Layout::from_yaml_str(&negative),
        Err(ward_nav::LayoutError::Invalid(_))
    ));
    let bad_kind = text.replace("kind: lobby", "kind: cafeteria");
    assert!(Layout::from_yaml_str(&bad_kind).is_err());
}

#[test]
fn zone_at_prefers_the_smallest_zone() {
    let layout = Layout::embedded_ward();
    let door = &layout.doors[0];
    let z = layout.zone_at(door.rect.centre_m()).unwrap();
    assert_eq!(z.kind, ZoneKind::Doorway);
    assert!(layout.zone_at([-5.0, -5.0]).is_none());
    let r = Rect::new([0.0, 0.0], [1.0, 2.0]);
    assert!(r.contains([1.0, 2.0]) && !r.contains([1.01, 1.0]));
}

#[test]
fn planner_errors() {
    let mut g = OccupancyGrid::new_free(40, 40, 0.1, [0.0, 0.0]);
    g.fill_rect([2.0, 0.0], [2.1, 4.0], true); // wall splitting the map
    assert_eq!(plan(&g, [1.0, 1.0], [3.0, 1.0]), Err(PlanError::NoPath));
    assert_eq!(
        plan(&g, [-1.0, 1.0], [1.0, 1.0]),
        Err(PlanError::StartOutside(-1.0, 1.0))
    );
    assert_eq!(
        plan(&g, [1.0, 1.0], [9.0, 1.0]),
        Err(PlanError::GoalOutside(9.0, 1.0))
    );
    assert_eq!(
        plan(&g, [2.05, 1.0], [1.0, 1.0]),
        Err(PlanError::StartOccupied(2.05, 1.0))
    );
    assert_eq!(
        plan(&g, [1.0, 1.0], [2.05, 1.0]),
        Err(PlanError::GoalOccupied(2.05, 1.0))
    );
    assert!(plan(&g, [f64::NAN, 1.0], [1.0, 1.0]).is_err());
    // An open map gives the straight line.
    let open = OccupancyGrid::new_free(40, 40, 0.1, [0.0, 0.0]);
    let p = plan(&open, [0.5, 0.5], [3.5, 2.5]).unwrap();
    assert_eq!(p.points_m.len(), 2);
    assert!((p.length_m() - 13f64.sqrt()).abs() < 1e-9);
}

#[test]
fn path_geometry() {
    let p = Path::new(vec![[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [4.0, 3.0]]);
    assert_eq!(p.points_m.len(), 3, "repeated points dropped");
    assert!((p.length_m() - 7.0).abs() < 1e-12);
    assert_eq!(p.point_at(5.0), [4.0, 1.0]);
    assert_eq!(p.point_at(-1.0), [0.0, 0.0]);
    assert_eq!(p.point_at(99.0), [4.0, 3.0]);
    assert!((p.heading_at(1.0)).abs() < 1e-12);
    assert!((p.heading_at(6.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert_eq!(p.lookahead_point(3.0, 2.0), [4.0, 1.0]);
    // 90 degrees spread over 1 m at the corner; nothing far from it.
    assert!((p.curvature_at(4.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    assert_eq!(p.curvature_at(1.0), 0.0);
    let r = p.reversed();
    assert!((r.length_m() - 7.0).abs() < 1e-12);
    assert_eq!(r.point_at(0.0), [4.0, 3.0]);
    let dense = p.resample(0.1);
    assert!((dense.length_m() - 7.0).abs() < 1e-9);
    assert!(dense.points_m.len() >= 71);
    assert!(dense.cum_s_m.windows(2).all(|w| w[1] - w[0] <= 0.1 + 1e-9));
}

#[test]
fn project_inverts_point_at() {
    let (_, _, path) = route();
    let dense = path.resample(0.5);
    for (s, p) in samples(&path, 0.37) {
        let back = path.project(p, None);
        assert!((back - s).abs() < 1e-6, "project(point_at({s})) = {back}");
        let hinted = path.project(p, Some(s + 1.5));
        assert!(
            (hinted - s).abs() < 1e-6,
            "hinted projection {hinted} vs {s}"
        );
        assert!((dense.project(p, Some(s)) - s).abs() < 1e-6);
    }
    // Off-path points project to the foot of the perpendicular.
    let straight = Path::new(vec![[0.0, 0.0], [10.0, 0.0]]);
    assert!((straight.project([3.0, 0.8], Some(2.0)) - 3.0).abs() < 1e-12);
    assert_eq!(straight.project([-3.0, 0.0], None), 0.0);
}

#[test]
fn speed_profile_respects_ends_limits_and_accel() {
    let (_, layout, path) = route();
    let prof = SpeedProfile::plan(&path, &layout);
    assert_eq!(prof.len(), (path.length_m() / 0.1).ceil() as usize + 1);
    assert_eq!(prof.at(0.0), 0.0);
    assert_eq!(prof.at(path.length_m()), 0.0);
    assert_eq!(prof.v_mps[0], 0.0);
    assert_eq!(*prof.v_mps.last().unwrap(), 0.0);
    let mut s = 0.0;
    while s <= path.length_m() {
        let v = prof.at(s);
        let zone = layout.zone_at(path.point_at(s)).expect("zone");
        assert!(v <= prof.limit_at(s) + 1e-9, "speed {v} above limit at {s}");
        assert!(
            v <= zone.speed_limit_mps + 1e-9,
            "speed {v} above zone {} limit at {s}",
            zone.name
        );
        assert!(v >= 0.0);
        s += 0.013;
    }
    for i in 1..prof.len() {
        let ds = prof.s_m[i] - prof.s_m[i - 1];
        if ds <= 0.0 {
            continue;
        }
        let a = (prof.v_mps[i].powi(2) - prof.v_mps[i - 1].powi(2)) / (2.0 * ds);
        let a_max = prof.accel_limit_mps2[i].min(prof.accel_limit_mps2[i - 1]);
        assert!(
            a.abs() <= a_max + 1e-9,
            "accel {a} above {a_max} at s={}",
            prof.s_m[i]
        );
    }
    let cruise = prof.v_mps.iter().copied().fold(0.0, f64::max);
    assert!(
        cruise > 0.85 && cruise <= 1.0,
        "reaches corridor preferred speed, got {cruise}"
    );
    let mean = prof.v_mps.iter().sum::<f64>() / prof.len() as f64;
    println!(
        "profile: {} samples, max {cruise:.2} m/s, mean {mean:.2} m/s",
        prof.len()
    );
}

#[test]
fn mission_legs_are_95_m_and_clear_of_walls() {
    // The route the robot and the scripted operator actually use (planned with
    // the extra planning margin) is the paper's 95 m, both ways.
    let m = ward_nav::Mission::embedded_ward();
    for leg in &m.legs {
        let len = leg.path.length_m();
        println!("mission leg to {:?}: {len:.2} m", leg.to);
        assert!((93.0..=97.0).contains(&len), "leg length {len:.2} m");
        let mut s = 0.0;
        while s <= len {
            let p = leg.path.point_at(s);
            assert!(
                !m.grid
                    .circle_collides(p[0], p[1], m.layout.robot_radius_m + 0.1),
                "route passes within 0.1 m of a wall at s = {s:.1} m"
            );
            s += 0.05;
        }
    }
}

#[test]
fn a_fleet_keeps_right_and_oncoming_lanes_pass_apart() {
    let mission = ward_nav::Mission::embedded_ward();
    let lanes = mission.fleet_lanes();
    let r = mission.layout.robot_radius_m;
    let inflated = mission
        .grid
        .inflate(r + ward_nav::mission::PLANNING_MARGIN_M);
    let (ab, ba) = (&lanes.legs[0].path, &lanes.legs[1].path);
    for (leg, lane) in [ab, ba].into_iter().enumerate() {
        let route = &mission.legs[leg].path;
        let ratio = lane.length_m() / route.length_m();
        assert!(
            (0.95..1.08).contains(&ratio),
            "leg {leg}: length ratio {ratio:.3}"
        );
        for (s, p) in samples(lane, 0.1) {
            assert!(
                !mission.grid.circle_collides(p[0], p[1], r),
                "leg {leg}: the lane at {s:.1} m puts the robot into a wall"
            );
        }
        // The planner's margin kept almost everywhere (corners may shave it).
        let tight = samples(lane, 0.1)
            .filter(|(_, p)| inflated.occupied_at(p[0], p[1]))
            .count();
        assert!(
            tight < 20,
            "leg {leg}: {tight} points inside the planner's margin"
        );
    }
    // Along the east corridor (2.4 m wide) each direction keeps to its wall,
    // 1.2 m or more apart centre to centre (0.6 m between two robots), but
    // where the corridor narrows by the nurse station: there the lanes merge
    // and the fleet takes it one robot at a time.
    let corridor: Vec<f64> = samples(ab, 0.5)
        .filter(|(_, p)| (30.0..70.0).contains(&p[0]) && p[1] < 11.4)
        .map(|(_, p)| {
            let q = ba.point_at(ba.project(p, None));
            (p[0] - q[0]).hypot(p[1] - q[1])
        })
        .collect();
    let wide = corridor.iter().filter(|&&d| d >= 1.2).count();
    assert!(
        corridor.len() > 50,
        "the east corridor was sampled: {}",
        corridor.len()
    );
    assert!(
        wide * 4 >= corridor.len() * 3,
        "lanes 1.2 m apart along {wide} of {} samples",
        corridor.len()
    );
    // Each lane is to the right of its direction of travel.
    let s = ab.project([35.0, 10.2], None);
    let (p, th) = (ab.point_at(s), ab.heading_at(s));
    let right = (p[0] - 35.0) * th.sin() - (p[1] - 10.2) * th.cos();
    assert!(
        right > 0.3,
        "A->B lane {right:.2} m right of the corridor's middle"
    );
}
