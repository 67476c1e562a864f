//! The robot agent driven alone, message by message, as the bus would: what
//! reaches the safety layer from the ward's sensors shows in its outputs.

use std::sync::Arc;

use ward_nav::Mission;
use ward_proto::{
    decode, encode, Actuation, ControllerKind, HwState, Id, IotReading, IotValue, Keys, Pose2,
    SafetyLimit, SensorKind, Telemetry,
};
use ward_robot_agent::drive_model::DriveModel;
use ward_robot_agent::{AgentConfig, RobotAgent};
use ward_runtime::{Outbox, Task};

fn id(s: &str) -> Id {
    Id::new(s).expect("id")
}

/// The body's state at tick `tick` (0.1 s ticks from 100 s): at `s_m` on
/// `leg`, facing along it, the wheels turning for `v_mps`, a clear front range.
fn hw_on_leg(mission: &Mission, leg: usize, s_m: f64, v_mps: f64, tick: u64) -> HwState {
    let path = &mission.legs[leg].path;
    let p = path.point_at(s_m);
    let wheel = v_mps / DriveModel::default().wheel_radius_m;
    HwState {
        robot: id("r1"),
        tick,
        t_s: 100.0 + tick as f64 * 0.1,
        pose: Pose2 {
            x_m: p[0],
            y_m: p[1],
            theta_rad: path.heading_at(s_m),
        },
        wheel_radps: [wheel, wheel],
        wheel_angle_rad: [0.0, 0.0],
        yaw_rate_radps: 0.0,
        front_range_m: 8.0,
        person_range_m: 100.0,
        battery_v: 25.0,
    }
}

/// An agent at `s_m` on `leg`, facing along it and cruising at `v_mps`, with
/// a clear front range; `beacon` (if any) reported before the tick. Returns
/// the tick's safety limit and whether the actuation brakes.
fn tick_with_beacon(
    mission: &Arc<Mission>,
    leg: usize,
    s_m: f64,
    beacon: Option<IotReading>,
) -> (SafetyLimit, bool) {
    let keys = Keys::new(id("gh1"));
    let mut agent = RobotAgent::new(
        AgentConfig::new(id("gh1"), id("r1"), ControllerKind::Spid),
        mission.clone(),
    )
    .expect("agent");
    let mut out = Outbox::new(agent.id());
    let hw = |tick: u64| hw_on_leg(mission, leg, s_m, 0.5, tick);
    let hw_key = keys.hw_state(&id("r1"));
    // Two ticks to settle the estimate, then the beacon, then the tick looked at.
    for k in 0..2 {
        agent.on_message(&hw_key, &encode("sim/main", k, 0.0, &hw(k)), &mut out);
    }
    if let Some(r) = beacon {
        let key = keys.iot(SensorKind::Range, &r.sensor);
        agent.on_message(&key, &encode("sensor-gateway/main", 0, 100.1, &r), &mut out);
    }
    out.drain().for_each(drop);
    agent.on_message(&hw_key, &encode("sim/main", 2, 0.0, &hw(2)), &mut out);
    let (mut limit, mut brake) = (None, None);
    for o in out.drain() {
        if o.key == keys.robot_telemetry(&id("r1")) {
            limit = Some(
                decode::<Telemetry>(&o.key, &o.payload)
                    .expect("telemetry")
                    .body
                    .safety,
            );
        } else if o.key == keys.hw_actuation(&id("r1")) {
            brake = Some(
                decode::<Actuation>(&o.key, &o.payload)
                    .expect("actuation")
                    .body
                    .brake,
            );
        }
    }
    (
        limit.expect("telemetry sent"),
        brake.expect("actuation sent"),
    )
}

fn range(sensor: &str, range_m: f64, measured_at_s: f64) -> IotReading {
    IotReading {
        sensor: id(sensor),
        measured_at_s,
        value: IotValue::Range {
            range_m,
            max_range_m: 10.0,
        },
    }
}

#[test]
fn a_corridor_beacon_ahead_stops_and_slows_the_robot_through_the_agent() {
    let mission = Mission::embedded_ward();
    // beacon_c1 hangs in the corridor looking along +x, the way leg 0 (A → B) drives.
    let b = mission
        .layout
        .beacons
        .iter()
        .find(|b| b.id == "beacon_c1")
        .expect("beacon_c1 in the ward");
    let s_b = mission.legs[0].path.project(b.pos_m, None);
    assert!(
        ward_robot_agent::pursuit::wrap_pi(mission.legs[0].path.heading_at(s_b) - b.dir_rad).abs()
            < 0.3
    );
    let t = 100.2;

    // Nothing in the beacon's beam, or no beacon: the robot cruises on.
    let (clear, _) = tick_with_beacon(&mission, 0, s_b - 0.3, None);
    assert!(
        !matches!(clear, SafetyLimit::RangeStop | SafetyLimit::RangeSlow),
        "{clear:?}"
    );
    let (nothing, _) = tick_with_beacon(&mission, 0, s_b - 0.3, Some(range("beacon_c1", 10.0, t)));
    assert_eq!(nothing, clear, "a beacon at its max range sees nothing");

    // A person 0.1 m past the beacon, 0.3 m ahead of the robot's position: 0.4 m, stop.
    let (limit, brake) = tick_with_beacon(&mission, 0, s_b - 0.3, Some(range("beacon_c1", 0.1, t)));
    assert_eq!(limit, SafetyLimit::RangeStop);
    assert!(brake);
    // 0.9 m ahead of the robot: between the stop and slow ranges, slow.
    let (limit, brake) = tick_with_beacon(&mission, 0, s_b - 0.3, Some(range("beacon_c1", 0.6, t)));
    assert_eq!(limit, SafetyLimit::RangeSlow);
    assert!(!brake);

    // A stale reading (the sensor gateway went quiet) is no obstacle.
    let (stale, _) = tick_with_beacon(
        &mission,
        0,
        s_b - 0.3,
        Some(range("beacon_c1", 0.1, t - 5.0)),
    );
    assert_eq!(stale, clear);
    // Driving back (leg 1, B → A) the same beacon looks at the robot: its
    // nearest body may be the robot itself, so it is left out.
    let s_back = mission.legs[1].path.project(b.pos_m, None);
    let (back_clear, _) = tick_with_beacon(&mission, 1, s_back - 0.3, None);
    let (back, _) = tick_with_beacon(&mission, 1, s_back - 0.3, Some(range("beacon_c1", 0.1, t)));
    assert_eq!(back, back_clear);
}

/// A depth frame from the robot's camera: `n` beams all reading `range_m`.
fn depth(tick: u64, t_s: f64, n: usize, range_m: f32) -> ward_proto::DepthScan {
    ward_proto::DepthScan {
        robot: id("r1"),
        tick,
        t_s,
        mount_ahead_m: 0.25,
        angle_min_rad: -0.76,
        angle_step_rad: 0.0175,
        range_max_m: 8.0,
        ranges_m: vec![range_m; n],
    }
}

#[test]
fn depth_frames_are_checked_counted_and_watched() {
    let mission = Mission::embedded_ward();
    let keys = Keys::new(id("gh1"));
    let mut agent = RobotAgent::new(
        AgentConfig::new(id("gh1"), id("r1"), ControllerKind::Spid),
        mission.clone(),
    )
    .expect("agent");
    assert!(
        agent.subscriptions().contains(&keys.hw_depth(&id("r1"))),
        "the agent listens to its camera"
    );
    let mut out = Outbox::new(agent.id());
    let t0 = 100.0;
    let hw = |tick: u64| hw_on_leg(&mission, 0, 20.0, 0.9, tick);
    let (hw_key, depth_key) = (keys.hw_state(&id("r1")), keys.hw_depth(&id("r1")));
    let send = |agent: &mut RobotAgent, out: &mut Outbox, key: &str, bytes: Vec<u8>| {
        agent.on_message(key, &bytes, out);
    };
    // Does the tick's telemetry report the camera's watchdog?
    let safety = |out: &mut Outbox| {
        out.drain()
            .filter(|o| o.key == keys.robot_telemetry(&id("r1")))
            .map(|o| {
                let t = decode::<Telemetry>(&o.key, &o.payload)
                    .expect("telemetry")
                    .body;
                (t.safety, t.v_target_mps)
            })
            .last()
            .expect("telemetry sent")
    };
    for k in 0..10u64 {
        let f = depth(k, t0 + k as f64 * 0.1, 88, 8.0);
        send(
            &mut agent,
            &mut out,
            &depth_key,
            encode("sim/main", k, 0.0, &f),
        );
        send(
            &mut agent,
            &mut out,
            &hw_key,
            encode("sim/main", k, 0.0, &hw(k)),
        );
    }
    assert_eq!(agent.perception().frames(), 10);
    assert_eq!(agent.rejections.total(), 0);
    assert_ne!(safety(&mut out).0, SafetyLimit::StaleSensors);

    // A NaN beam, a beam past the max range, no beams, an old frame, a repeat,
    // one beam short: each refused and counted.
    let t9 = t0 + 0.9;
    let mut nan = depth(10, t9 + 0.1, 88, 3.0);
    nan.ranges_m[40] = f32::NAN;
    let bad = [
        nan,
        depth(10, t9 + 0.1, 88, 9.0),
        depth(10, t9 + 0.1, 0, 3.0),
        depth(3, t9 - 0.7, 88, 3.0),
        depth(9, t9, 88, 3.0),
        depth(10, t9 + 0.1, 87, 3.0),
    ];
    for (i, f) in bad.iter().enumerate() {
        send(
            &mut agent,
            &mut out,
            &depth_key,
            encode("sim/main", 20 + i as u64, 0.0, f),
        );
    }
    assert_eq!(agent.rejections.total(), 6, "every bad frame counted");
    let wrong_robot = ward_proto::DepthScan {
        robot: id("r2"),
        ..depth(10, t9 + 0.1, 88, 3.0)
    };
    send(
        &mut agent,
        &mut out,
        &depth_key,
        encode("sim/main", 30, 0.0, &wrong_robot),
    );
    assert_eq!(agent.rejections.total(), 7, "a frame for another robot");
    assert_eq!(agent.perception().frames(), 10, "none of them taken in");

    // The camera falls silent: after 0.5 s the speed is capped at 0.5 m/s.
    let mut last = (SafetyLimit::None, 0.0);
    for k in 10..17u64 {
        send(
            &mut agent,
            &mut out,
            &hw_key,
            encode("sim/main", k, 0.0, &hw(k)),
        );
        last = safety(&mut out);
        if k <= 13 {
            assert_ne!(last.0, SafetyLimit::StaleSensors, "tick {k}: still fresh");
        }
    }
    assert_eq!(last.0, SafetyLimit::StaleSensors);
    assert!(last.1 <= 0.5 + 1e-9, "target {} m/s", last.1);
    // A fresh frame lifts it.
    let f = depth(17, t0 + 1.7, 88, 8.0);
    send(
        &mut agent,
        &mut out,
        &depth_key,
        encode("sim/main", 40, 0.0, &f),
    );
    send(
        &mut agent,
        &mut out,
        &hw_key,
        encode("sim/main", 17, 0.0, &hw(17)),
    );
    assert_ne!(safety(&mut out).0, SafetyLimit::StaleSensors);
}

/// A frame from the body at `pose` that sees one person of radius 0.25 m at
/// `person` and nothing else within range (every other beam at the maximum).
fn frame_with_person(tick: u64, t_s: f64, pose: Pose2, person: [f64; 2]) -> ward_proto::DepthScan {
    let mut f = depth(tick, t_s, 88, 8.0);
    let o = [
        pose.x_m + f.mount_ahead_m * pose.theta_rad.cos(),
        pose.y_m + f.mount_ahead_m * pose.theta_rad.sin(),
    ];
    for i in 0..f.ranges_m.len() {
        let th = pose.theta_rad + f.angle_min_rad + f.angle_step_rad * i as f64;
        let d = [th.cos(), th.sin()];
        let oc = [person[0] - o[0], person[1] - o[1]];
        let b = oc[0] * d[0] + oc[1] * d[1];
        let disc = b * b - (oc[0] * oc[0] + oc[1] * oc[1] - 0.25 * 0.25);
        if b > 0.0 && disc >= 0.0 {
            f.ranges_m[i] = (b - disc.sqrt()) as f32;
        }
    }
    f
}

#[test]
fn with_separation_on_a_person_the_camera_sees_in_the_way_caps_the_speed() {
    let mission = Mission::embedded_ward();
    let keys = Keys::new(id("gh1"));
    let (hw_key, depth_key) = (keys.hw_state(&id("r1")), keys.hw_depth(&id("r1")));
    let run = |separation: bool| {
        let mut cfg = AgentConfig::new(id("gh1"), id("r1"), ControllerKind::Spid);
        cfg.separation.enabled = separation;
        let mut agent = RobotAgent::new(cfg, mission.clone()).expect("agent");
        let mut out = Outbox::new(agent.id());
        let mut last = None;
        // Long enough for the speed target to ramp down to the cap.
        for k in 0..20u64 {
            let hw = hw_on_leg(&mission, 0, 40.0, 0.5, k);
            // Someone standing 0.85 m ahead of the robot's centre, in its way:
            // 5 cm to go before the 0.25 m stop distance.
            let (c, s) = (hw.pose.theta_rad.cos(), hw.pose.theta_rad.sin());
            let person = [hw.pose.x_m + 0.85 * c, hw.pose.y_m + 0.85 * s];
            let f = frame_with_person(k, hw.t_s, hw.pose, person);
            agent.on_message(&depth_key, &encode("sim/main", k, 0.0, &f), &mut out);
            agent.on_message(&hw_key, &encode("sim/main", k, 0.0, &hw), &mut out);
            last = out
                .drain()
                .filter(|o| o.key == keys.robot_telemetry(&id("r1")))
                .map(|o| {
                    decode::<Telemetry>(&o.key, &o.payload)
                        .expect("telemetry")
                        .body
                })
                .last();
        }
        assert_eq!(agent.rejections.total(), 0);
        assert!(
            !agent.perception().bodies().is_empty(),
            "the person is tracked"
        );
        last.expect("telemetry sent")
    };
    let (on, off) = (run(true), run(false));
    assert_eq!(on.safety, SafetyLimit::PersonNear);
    assert_ne!(off.safety, SafetyLimit::PersonNear);
    // The body still reports 0.5 m/s, so the target ramps down from there.
    assert!(
        on.v_target_mps < 0.3 && on.v_target_mps < off.v_target_mps - 0.1,
        "with separation {} m/s, without {} m/s",
        on.v_target_mps,
        off.v_target_mps
    );
}
