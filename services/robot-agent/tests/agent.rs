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
    let path = &mission.legs[leg].path;
    let p = path.point_at(s_m);
    let wheel = 0.5 / DriveModel::default().wheel_radius_m;
    let hw = |tick: u64| HwState {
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
    };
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
