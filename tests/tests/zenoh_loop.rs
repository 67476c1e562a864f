//! The closed loop over real Zenoh sessions: a lockstep run gives exactly the
//! in-process trajectory for the same seed, and `ward up`'s real-time shape
//! keeps driving while every subscribed key is fed garbage, counting each
//! rejection by reason.

use std::time::Duration;

use tokio::sync::watch;
use ward::embedded;
use ward_nav::Mission;
use ward_proto::*;
use ward_runtime::inbox::{lane_for, Lane};
use ward_runtime::{open_session, ZenohConfig};
use ward_tests::{id, scenario};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn zenoh_lockstep_matches_inprocess_trajectory() {
    let sc = scenario(7, ControllerKind::Spid, 30.0, 60.0);
    let inproc = {
        let sc = sc.clone();
        tokio::task::spawn_blocking(move || sc.run_inproc(Mission::embedded_ward()))
            .await
            .expect("join")
            .expect("in-process run")
    };
    let (_tx, rx) = watch::channel(false);
    let over_zenoh = tokio::time::timeout(Duration::from_secs(240), embedded::run(&sc, rx, false))
        .await
        .expect("lockstep run over zenoh finishes")
        .expect("zenoh run");
    assert_eq!(inproc.len(), 600, "60 s at 10 Hz");
    assert_eq!(over_zenoh.trace.len(), inproc.len(), "same number of ticks");
    for (a, b) in inproc.iter().zip(&over_zenoh.trace) {
        assert_eq!(a, b, "trajectories diverge at tick {}", a.tick);
    }
    let moved = inproc.last().map_or(0.0, |r| r.x_m) - inproc[0].x_m;
    assert!(
        moved.abs() > 5.0,
        "the robot drove (moved {moved:.1} m), so the comparison means something"
    );
}

/// `ward up --robots 3`'s shape in lockstep: three teleop gateways and three
/// agents, each on its own Zenoh session beside the sim, sensor gateway,
/// learner and monitor, drive exactly the in-process fleet's trajectories.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_over_zenoh_matches_the_inprocess_fleet() {
    let mut sc = scenario(5, ControllerKind::Oracle, 1.0, 60.0);
    sc.robots = Some(3);
    let inproc = {
        let sc = sc.clone();
        tokio::task::spawn_blocking(move || sc.run_inproc_observed(sc.world.mission(), false))
            .await
            .expect("join")
            .expect("in-process run")
    };
    let (_tx, rx) = watch::channel(false);
    let over_zenoh = tokio::time::timeout(Duration::from_secs(240), embedded::run(&sc, rx, false))
        .await
        .expect("the fleet's lockstep run over zenoh finishes")
        .expect("zenoh run");
    assert_eq!(over_zenoh.traces.len(), 3);
    for ((robot, a), b) in inproc.fleet.iter().zip(&over_zenoh.traces) {
        assert_eq!(a.len(), 600, "{robot}: 60 s at 10 Hz");
        assert_eq!(a, b, "{robot}: the trajectories diverge");
        let moved = (a[599].x_m - a[0].x_m).hypot(a[599].y_m - a[0].y_m);
        assert!(moved > 5.0, "{robot} drove ({moved:.1} m)");
    }
}

fn wrong_version() -> Vec<u8> {
    #[derive(serde::Serialize)]
    struct Env {
        v: u16,
        src: &'static str,
        seq: u64,
        stamp_s: f64,
        body: u8,
    }
    let mut b = Vec::new();
    ciborium::into_writer(
        &Env {
            v: 99,
            src: "attacker",
            seq: 0,
            stamp_s: 0.0,
            body: 0,
        },
        &mut b,
    )
    .expect("cbor");
    b
}

/// One valid-looking message with a NaN in it, for each kind a service decodes.
fn nan_payload(keys: &Keys, key: &str) -> Vec<u8> {
    let r = id("r1");
    let nan = f64::NAN;
    let p = Pose2 {
        x_m: nan,
        y_m: 0.0,
        theta_rad: 0.0,
    };
    if key == keys.hw_actuation(&r) {
        encode(
            "x",
            0,
            0.0,
            &Actuation {
                robot: r,
                tick: 0,
                duty: [nan, 0.0],
                brake: false,
            },
        )
    } else if key == keys.hw_state(&r) {
        encode(
            "x",
            0,
            0.0,
            &HwState {
                robot: r,
                tick: 0,
                t_s: 0.0,
                pose: p,
                wheel_radps: [0.0; 2],
                wheel_angle_rad: [0.0; 2],
                yaw_rate_radps: 0.0,
                front_range_m: 1.0,
                person_range_m: 100.0,
                battery_v: 24.0,
            },
        )
    } else if key.ends_with("/cmd") || key == keys.sim_operator(&r) {
        encode(
            "x",
            0,
            0.0,
            &OperatorCommand {
                robot: r,
                operator: "x".into(),
                issued_at_s: 0.0,
                action: Action::Speed { v_mps: nan },
                seal: None,
            },
        )
    } else if key.ends_with("/estop") {
        encode(
            "x",
            0,
            0.0,
            &EStop {
                robot: r,
                engaged: false,
                operator: "x".into(),
                issued_at_s: nan,
                reason: String::new(),
                seal: None,
            },
        )
    } else if key.contains("/iot/") {
        encode(
            "x",
            0,
            0.0,
            &IotReading {
                sensor: id("door_fire"),
                measured_at_s: 0.0,
                value: IotValue::Door { open_frac: nan },
            },
        )
    } else if key == keys.sim_truth() {
        encode(
            "x",
            0,
            0.0,
            &Truth {
                tick: 0,
                t_s: nan,
                robots: vec![],
                people: vec![],
                doors: vec![],
            },
        )
    } else {
        // Telemetry, direct or through the emulated downlink.
        encode(
            "x",
            0,
            0.0,
            &Telemetry {
                robot: r,
                tick: 0,
                t_s: 0.0,
                pose: p,
                v_mps: 0.0,
                v_target_mps: 0.0,
                v_plan_mps: 0.0,
                controller: ControllerKind::Spid,
                mode: Mode::Assisted,
                goal: Goal::B,
                route_s_m: 0.0,
                route_len_m: 0.0,
                last_cmd: None,
                estop: false,
                safety: SafetyLimit::None,
                policy_version: None,
                cmd_gaps: 0,
                rejected: 0,
                arbitration: None,
                run_started_s: 0.0,
            },
        )
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn services_survive_and_count_bad_input_on_every_key() {
    let mut sc = scenario(5, ControllerKind::Spid, 0.0, 1.0e6);
    sc.lockstep = false;
    sc.duration_s = None;
    // One more peer in the same mesh: the attacker.
    let mesh = ZenohConfig::loopback_mesh(embedded::PEERS + 1).expect("ports");
    let attacker_cfg = mesh[embedded::PEERS].clone();
    let (tx, rx) = watch::channel(false);
    let sc2 = sc.clone();
    let mesh2 = mesh.clone();
    let (htx, hrx) = tokio::sync::oneshot::channel();
    let run = tokio::spawn(async move {
        embedded::run_observed(&sc2, &mesh2, rx, false, |h| {
            let _ = htx.send(h.clone());
        })
        .await
    });
    let live = hrx.await.expect("the run hands out its counters");
    let rejected = |h: &embedded::Handles| {
        h.sim.total() + h.sensors.total() + h.teleop.total() + h.agent.total()
    };
    let attacker = open_session(&attacker_cfg).await.expect("attacker session");
    let keys = Keys::new(id("gh1"));
    let r = id("r1");
    // Wait until every service is up.
    for svc in [
        "sim/main",
        "sensor-gateway/main",
        "teleop-gateway/main",
        "robot-agent/r1",
    ] {
        let (s, i) = svc.split_once('/').expect("pair");
        let k = keys.alive(&id(s), &id(i));
        let mut up = false;
        for _ in 0..100 {
            let replies = attacker
                .liveliness()
                .get(k.clone())
                .await
                .expect("liveliness get");
            if replies.recv_async().await.is_ok() {
                up = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(up, "{svc} never came up");
    }
    tokio::time::sleep(Duration::from_secs(1)).await;

    let cmd = keys.robot_cmd(&r);
    let targets = vec![
        keys.hw_actuation(&r),                                        // sim decodes
        keys.robot_telemetry(&r), // sim forwards down, teleop decodes
        keys.robot_ack(&r),       // sim forwards down, nobody decodes
        keys.netem_up(&cmd).expect("in site"), // sim forwards up, robot decodes
        keys.sim_truth(),         // sensor gateway decodes
        keys.sim_operator(&r),    // teleop decodes
        keys.netem_down(&keys.robot_telemetry(&r)).expect("in site"), // teleop decodes
        keys.hw_state(&r),        // robot decodes
        cmd.clone(),              // robot decodes
        keys.robot_estop(&r),     // robot decodes
        keys.iot(SensorKind::Door, &id("door_fire")), // robot decodes
    ];
    assert!(!run.is_finished(), "services stopped before the attack");
    for key in &targets {
        let decoded = *key != keys.robot_ack(&r);
        // On telemetry-like keys an inbox keeps only the newest sample: a
        // service's own frame may replace a bad one before it is looked at.
        // Only there may a payload go unseen and be sent again.
        let latest = lane_for(key) == Lane::Latest;
        for payload in [
            b"\xde\xad\xbe\xef not cbor".to_vec(),
            wrong_version(),
            nan_payload(&keys, key),
            vec![0u8; 70_000],
        ] {
            let before = rejected(&live);
            for sent in 1.. {
                attacker
                    .put(key.clone(), payload.clone())
                    .await
                    .expect("put");
                if !decoded {
                    tokio::time::sleep(Duration::from_millis(30)).await;
                    break;
                }
                let mut counted = false;
                for _ in 0..200 {
                    if rejected(&live) > before {
                        counted = true;
                        break;
                    }
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
                if counted {
                    break;
                }
                assert!(
                    latest && sent < 5,
                    "{key}: a bad payload was not counted within 2 s (sent {sent} times)"
                );
            }
        }
    }
    // Expected rejections per reason (one payload of each kind per decoding key).
    let expect = [("sim", 1u64), ("sensors", 1), ("teleop", 3), ("agent", 5)];
    let reasons = [
        RejectReason::Malformed,
        RejectReason::UnknownVersion,
        RejectReason::NonFinite,
        RejectReason::Oversized,
    ];
    // After the attack the robot keeps publishing telemetry at its 10 Hz tick.
    let frames = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let f2 = frames.clone();
    let _sub = attacker
        .declare_subscriber(keys.robot_telemetry(&r))
        .callback(move |_| {
            f2.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .await
        .expect("subscribe");
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert!(!run.is_finished(), "a service died under bad input");
    let after = frames.load(std::sync::atomic::Ordering::Relaxed);
    assert!(
        after >= 15,
        "only {after} telemetry frames in 3 s after the attack"
    );
    let _ = tx.send(true);
    let out = run
        .await
        .expect("join")
        .expect("services shut down cleanly");
    let h = &out.handles;
    for (name, n) in expect {
        let rej = match name {
            "sim" => &h.sim,
            "sensors" => &h.sensors,
            "teleop" => &h.teleop,
            _ => &h.agent,
        };
        for reason in reasons {
            assert_eq!(
                rej.get(reason),
                n,
                "{name}: {reason:?} count (all: {:?})",
                rej.snapshot()
            );
        }
        assert_eq!(
            rej.total(),
            4 * n,
            "{name}: nothing else rejected ({:?})",
            rej.snapshot()
        );
    }
    // The process's metrics count the same rejections, by service, kind of
    // key and reason (this binary's other test is lockstep: it rejects nothing).
    let text = ward_runtime::metrics::encode();
    for (name, n) in expect {
        let service = match name {
            "sim" => "sim",
            "sensors" => "sensor-gateway",
            "teleop" => "teleop-gateway",
            _ => "robot-agent",
        };
        for reason in reasons {
            let counted: f64 = ward_tests::metric_samples(
                &text,
                "ward_messages_rejected_total",
                &[("service", service), ("reason", reason.as_str())],
            )
            .iter()
            .sum();
            assert_eq!(
                counted, n as f64,
                "{service} {reason:?} in the metrics:\n{text}"
            );
        }
    }
    assert_eq!(
        ward_tests::metric_sample(
            &text,
            "ward_messages_rejected_total",
            &[
                ("service", "robot-agent"),
                ("key_kind", "robot_cmd"),
                ("reason", "malformed")
            ]
        ),
        Some(2.0),
        "garbage on the command key, direct and through the emulated uplink"
    );
    // The robot agent answered (nearly) every tick the body sent.
    let ticks = out.trace.len() as u64;
    assert!(
        out.agent_ticks + 2 >= ticks,
        "robot agent skipped ticks: {} of {ticks}",
        out.agent_ticks
    );
    attacker.close().await.expect("close");
}
