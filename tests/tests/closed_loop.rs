//! The closed loop in-process (lockstep): the robot reaches B safely under a
//! 30 s delay with SPID, the zero-delay oracle is the floor, and the E-stop
//! stops the robot from the first tick after it arrives.

use ward::metrics::trial_metrics;
use ward_nav::Mission;
use ward_proto::{encode, ControllerKind, EStop, Keys};
use ward_tests::{id, scenario};

#[test]
fn spid_reaches_b_without_collisions_over_15_seeds() {
    let mission = Mission::embedded_ward();
    for seed in 1..=15 {
        let trace = scenario(seed, ControllerKind::Spid, 30.0, 400.0)
            .run_inproc(mission.clone())
            .expect("trial runs");
        let m = trial_metrics(seed, &trace);
        let last = trace.last().expect("non-empty trace");
        let b = mission.layout.goal_b_m;
        let reached_b = trace.iter().any(|r| {
            ((r.x_m - b[0]).powi(2) + (r.y_m - b[1]).powi(2)).sqrt() < 0.6 && r.v_mps.abs() < 0.05
        });
        assert!(
            reached_b,
            "seed {seed}: never stopped at B (last at {:.1},{:.1})",
            last.x_m, last.y_m
        );
        assert!(
            m.goals_reached >= 1,
            "seed {seed}: the operator never saw the robot arrive"
        );
        assert_eq!(m.collisions, 0, "seed {seed}: collisions");
    }
}

#[test]
fn oracle_has_the_lowest_errors() {
    let mission = Mission::embedded_ward();
    let mut sums = std::collections::BTreeMap::new();
    for c in [
        ControllerKind::Naive,
        ControllerKind::Spid,
        ControllerKind::Oracle,
    ] {
        for seed in 1..=3 {
            let trace = scenario(seed, c, 30.0, 900.0)
                .run_inproc(mission.clone())
                .expect("trial runs");
            let m = trial_metrics(seed, &trace);
            let e = sums.entry(c.as_str()).or_insert((0.0, 0.0));
            e.0 += m.n_error;
            e.1 += m.mean_abs_diff;
        }
    }
    let (o_err, o_mean) = sums["oracle"];
    for other in ["naive", "spid"] {
        let (err, mean) = sums[other];
        assert!(
            o_err < err,
            "oracle n_error {o_err} not below {other}'s {err}"
        );
        assert!(
            o_mean < mean,
            "oracle mean |diff| {o_mean} not below {other}'s {mean}"
        );
    }
}

#[test]
fn estop_stops_the_robot_on_the_next_tick_whatever_the_controller() {
    use ward_runtime::{Outbox, Task};
    let mission = Mission::embedded_ward();
    for c in [
        ControllerKind::Naive,
        ControllerKind::Spid,
        ControllerKind::Oracle,
        ControllerKind::Ddpg,
    ] {
        // Drive the agent alone with a body that reports cruising at 0.8 m/s.
        let keys = Keys::new(id("gh1"));
        let mut agent = ward_robot_agent::RobotAgent::new(
            ward_robot_agent::AgentConfig::new(id("gh1"), id("r1"), c),
            mission.clone(),
        )
        .expect("agent");
        let mut out = Outbox::new(agent.id());
        let leg = &mission.legs[0];
        let s = 30.0;
        let p = leg.path.point_at(s);
        let wheel = 0.8 / ward_robot_agent::drive_model::DriveModel::default().wheel_radius_m;
        let hw = |tick: u64| ward_proto::HwState {
            robot: id("r1"),
            tick,
            t_s: 100.0 + tick as f64 * 0.1,
            pose: ward_proto::Pose2 {
                x_m: p[0],
                y_m: p[1],
                theta_rad: leg.path.heading_at(s),
            },
            wheel_radps: [wheel, wheel],
            wheel_angle_rad: [0.0, 0.0],
            yaw_rate_radps: 0.0,
            front_range_m: 8.0,
            person_range_m: 100.0,
            battery_v: 25.0,
        };
        let cmd = ward_proto::OperatorCommand {
            robot: id("r1"),
            operator: "t".into(),
            issued_at_s: 99.0,
            action: ward_proto::Action::Speed { v_mps: 0.8 },
            seal: None,
        };
        agent.on_message(
            &keys.robot_cmd(&id("r1")),
            &encode("teleop-gateway/main", 0, 99.0, &cmd),
            &mut out,
        );
        for k in 0..3 {
            agent.on_message(
                &keys.hw_state(&id("r1")),
                &encode("sim/main", k, 0.0, &hw(k)),
                &mut out,
            );
        }
        let acts: Vec<_> = out
            .drain()
            .filter(|o| o.key.ends_with("hw/actuation"))
            .collect();
        let last: ward_proto::Envelope<ward_proto::Actuation> =
            ward_proto::decode(&acts[acts.len() - 1].key, &acts[acts.len() - 1].payload)
                .expect("actuation");
        assert!(!last.body.brake, "{c:?}: braking before any E-stop");
        let stop = EStop {
            robot: id("r1"),
            engaged: true,
            operator: "t".into(),
            issued_at_s: 100.3,
            reason: "test".into(),
            seal: None,
        };
        agent.on_message(
            &keys.robot_estop(&id("r1")),
            &encode("teleop-gateway/main", 0, 100.3, &stop),
            &mut out,
        );
        agent.on_message(
            &keys.hw_state(&id("r1")),
            &encode("sim/main", 3, 0.0, &hw(3)),
            &mut out,
        );
        let acts: Vec<_> = out
            .drain()
            .filter(|o| o.key.ends_with("hw/actuation"))
            .collect();
        assert_eq!(acts.len(), 1);
        let a: ward_proto::Envelope<ward_proto::Actuation> =
            ward_proto::decode(&acts[0].key, &acts[0].payload).expect("actuation");
        assert!(
            a.body.brake,
            "{c:?}: first tick after the E-stop does not brake"
        );
        assert_eq!(a.body.duty, [0.0, 0.0], "{c:?}: duty under E-stop");
    }
}

#[test]
fn estop_brings_the_simulated_robot_to_rest() {
    // The whole loop in-process: an E-stop lands mid-corridor; the robot stops and stays stopped.
    let mission = Mission::embedded_ward();
    let sc = scenario(3, ControllerKind::Spid, 30.0, 200.0);
    let tasks = sc.build(mission.clone()).expect("tasks");
    let trace = tasks.sim.trace();
    let mut bus = tasks.into_bus();
    bus.start();
    // Run until the robot cruises.
    bus.run_until(|| {
        trace
            .lock()
            .map(|t| t.last().is_some_and(|r| r.t_s > 20.0 && r.v_mps > 0.4))
            .unwrap_or(true)
    });
    let t_stop = trace.lock().expect("trace").last().expect("records").t_s;
    let keys = Keys::new(id("gh1"));
    let stop = EStop {
        robot: id("r1"),
        engaged: true,
        operator: "t".into(),
        issued_at_s: t_stop,
        reason: "test".into(),
        seal: None,
    };
    bus.inject(
        &keys.robot_estop(&id("r1")),
        encode("teleop-gateway/main", 0, t_stop, &stop),
    );
    bus.run();
    let trace = trace.lock().expect("trace").clone();
    let after: Vec<_> = trace.iter().filter(|r| r.t_s > t_stop).collect();
    let stopped_at = after
        .iter()
        .find(|r| r.v_mps.abs() < 0.01)
        .expect("robot stops")
        .t_s;
    assert!(
        stopped_at - t_stop < 1.5,
        "took {:.2} s to stop",
        stopped_at - t_stop
    );
    assert!(
        after
            .iter()
            .filter(|r| r.t_s > stopped_at + 0.5)
            .all(|r| r.v_mps.abs() < 0.02),
        "robot moved again under E-stop"
    );
    assert_eq!(after.last().expect("records").collisions, 0);
}
