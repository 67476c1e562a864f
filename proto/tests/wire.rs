//! Round trips and rejections through the one decode path.

use ward_proto::*;

fn id(s: &str) -> Id {
    Id::new(s).expect("valid id")
}

fn keys() -> Keys {
    Keys::new(id("gh1"))
}

fn cmd(v: f64) -> OperatorCommand {
    OperatorCommand {
        robot: id("r1"),
        operator: "script".into(),
        issued_at_s: 12.5,
        action: Action::Speed { v_mps: v },
        seal: None,
    }
}

fn hw() -> HwState {
    HwState {
        robot: id("r1"),
        tick: 7,
        t_s: 0.7,
        pose: Pose2 {
            x_m: 1.0,
            y_m: 2.0,
            theta_rad: 0.5,
        },
        wheel_radps: [3.0, 3.1],
        wheel_angle_rad: [10.0, 10.5],
        yaw_rate_radps: 0.01,
        front_range_m: 4.0,
        person_range_m: 100.0,
        battery_v: 24.1,
    }
}

#[test]
fn messages_round_trip() {
    let k = keys();
    let bytes = encode("teleop-gateway/main", 3, 12.5, &cmd(0.8));
    let env: Envelope<OperatorCommand> = decode(&k.robot_cmd(&id("r1")), &bytes).expect("decodes");
    assert_eq!(env.v, SCHEMA_VERSION);
    assert_eq!(env.seq, 3);
    assert_eq!(env.body, cmd(0.8));

    let bytes = encode("sim/main", 7, 0.7, &hw());
    let env: Envelope<HwState> = decode(&k.hw_state(&id("r1")), &bytes).expect("decodes");
    assert_eq!(env.body, hw());

    let reading = IotReading {
        sensor: id("door-1"),
        measured_at_s: 3.0,
        value: IotValue::Door { open_frac: 0.25 },
    };
    let bytes = encode("sensor-gateway/main", 0, 3.0, &reading);
    let env: Envelope<IotReading> =
        decode(&k.iot(SensorKind::Door, &id("door-1")), &bytes).expect("decodes");
    assert_eq!(env.body, reading);

    let truth = Truth {
        tick: 1,
        t_s: 0.1,
        robots: vec![RobotTruth {
            robot: id("r1"),
            pose: Pose2::default(),
            v_mps: 0.5,
            omega_radps: 0.0,
            collisions: 0,
            min_clearance_m: 3.0,
            near_person_s: 1.5,
            robot_collisions: 0,
            min_robot_clearance_m: 2.0,
        }],
        people: vec![PersonTruth {
            id: 1,
            x_m: 3.0,
            y_m: 4.0,
            vx_mps: 0.5,
            vy_mps: 0.0,
        }],
        doors: vec![DoorTruth {
            door: id("d1"),
            open_frac: 1.0,
        }],
    };
    let bytes = encode("sim/main", 1, 0.1, &truth);
    let env: Envelope<Truth> = decode(&k.sim_truth(), &bytes).expect("decodes");
    assert_eq!(env.body, truth);
}

#[test]
fn garbage_is_malformed() {
    let k = keys();
    for junk in [&b""[..], b"\xff\xff\xff", b"hello world", &[0x80u8; 40]] {
        let err = decode::<OperatorCommand>(&k.robot_cmd(&id("r1")), junk).expect_err("rejected");
        assert_eq!(err.reason(), RejectReason::Malformed, "{err}");
    }
}

#[test]
fn unknown_version_is_rejected_before_shape() {
    #[derive(serde::Serialize)]
    struct Future {
        v: u16,
        src: &'static str,
        seq: u64,
        stamp_s: f64,
        body: &'static str,
    }
    let mut bytes = Vec::new();
    ciborium::into_writer(
        &Future {
            v: 99,
            src: "x",
            seq: 0,
            stamp_s: 0.0,
            body: "a body this version cannot read",
        },
        &mut bytes,
    )
    .expect("encodes");
    let err =
        decode::<OperatorCommand>(&keys().robot_cmd(&id("r1")), &bytes).expect_err("rejected");
    assert_eq!(err.reason(), RejectReason::UnknownVersion);
    // Same version, wrong body: a shape error, not a version error.
    let mut bytes = Vec::new();
    ciborium::into_writer(
        &Future {
            v: SCHEMA_VERSION,
            src: "x",
            seq: 0,
            stamp_s: 0.0,
            body: "nope",
        },
        &mut bytes,
    )
    .expect("encodes");
    let err =
        decode::<OperatorCommand>(&keys().robot_cmd(&id("r1")), &bytes).expect_err("rejected");
    assert_eq!(err.reason(), RejectReason::WrongShape);
}

#[test]
fn non_finite_and_out_of_range_are_rejected() {
    let k = keys();
    let key = k.robot_cmd(&id("r1"));
    let err =
        decode::<OperatorCommand>(&key, &encode("t", 0, 1.0, &cmd(f64::NAN))).expect_err("nan");
    assert_eq!(err.reason(), RejectReason::NonFinite);
    let err =
        decode::<OperatorCommand>(&key, &encode("t", 0, 1.0, &cmd(-1.0))).expect_err("negative");
    assert_eq!(err.reason(), RejectReason::OutOfRange);
    let err = decode::<OperatorCommand>(&key, &encode("t", 0, f64::INFINITY, &cmd(1.0)))
        .expect_err("stamp");
    assert_eq!(err.reason(), RejectReason::NonFinite);
    let mut h = hw();
    h.pose.x_m = f64::NEG_INFINITY;
    let err = decode::<HwState>(&k.hw_state(&id("r1")), &encode("s", 0, 0.0, &h)).expect_err("inf");
    assert_eq!(err.reason(), RejectReason::NonFinite);
    let act = Actuation {
        robot: id("r1"),
        tick: 0,
        duty: [1.5, 0.0],
        brake: false,
    };
    let err = decode::<Actuation>(&k.hw_actuation(&id("r1")), &encode("r", 0, 0.0, &act))
        .expect_err("duty");
    assert_eq!(err.reason(), RejectReason::OutOfRange);
}

#[test]
fn oversized_is_rejected_without_parsing() {
    let mut bytes = encode("t", 0, 1.0, &cmd(1.0));
    bytes.resize(<OperatorCommand as Message>::MAX_BYTES + 1, 0);
    let err = decode::<OperatorCommand>(&keys().robot_cmd(&id("r1")), &bytes).expect_err("big");
    assert_eq!(err.reason(), RejectReason::Oversized);
}

#[test]
fn mismatched_keys_are_rejected() {
    let k = keys();
    let bytes = encode("t", 0, 1.0, &cmd(1.0));
    // Another robot's key.
    let err = decode::<OperatorCommand>(&k.robot_cmd(&id("r2")), &bytes).expect_err("robot");
    assert_eq!(err.reason(), RejectReason::KeyMismatch);
    // A key of another kind.
    let err = decode::<OperatorCommand>(&k.robot_estop(&id("r1")), &bytes).expect_err("kind");
    assert_eq!(err.reason(), RejectReason::KeyMismatch);
    // Not a Ward key at all.
    let err = decode::<OperatorCommand>("elsewhere/x", &bytes).expect_err("foreign");
    assert_eq!(err.reason(), RejectReason::KeyMismatch);
    // An IoT reading whose id differs from its key.
    let reading = IotReading {
        sensor: id("door-1"),
        measured_at_s: 3.0,
        value: IotValue::Door { open_frac: 0.25 },
    };
    let bytes = encode("g", 0, 3.0, &reading);
    let err =
        decode::<IotReading>(&k.iot(SensorKind::Door, &id("door-2")), &bytes).expect_err("id");
    assert_eq!(err.reason(), RejectReason::KeyMismatch);
    let err =
        decode::<IotReading>(&k.iot(SensorKind::Range, &id("door-1")), &bytes).expect_err("kind");
    assert_eq!(err.reason(), RejectReason::KeyMismatch);
}

#[test]
fn ids_in_bodies_are_validated() {
    // A body whose robot id would widen a key expression never decodes.
    #[derive(serde::Serialize)]
    struct Body {
        robot: &'static str,
        operator: &'static str,
        issued_at_s: f64,
        action: Action,
    }
    let bytes = encode_raw(&Body {
        robot: "r1/**",
        operator: "x",
        issued_at_s: 1.0,
        action: Action::Stop,
    });
    let err = decode::<OperatorCommand>(&keys().robot_cmd(&id("r1")), &bytes).expect_err("id");
    assert_eq!(err.reason(), RejectReason::WrongShape);
}

fn encode_raw<T: serde::Serialize>(body: &T) -> Vec<u8> {
    #[derive(serde::Serialize)]
    struct Out<'a, T> {
        v: u16,
        src: &'a str,
        seq: u64,
        stamp_s: f64,
        body: &'a T,
    }
    let mut buf = Vec::new();
    ciborium::into_writer(
        &Out {
            v: SCHEMA_VERSION,
            src: "x",
            seq: 0,
            stamp_s: 0.0,
            body,
        },
        &mut buf,
    )
    .expect("encodes");
    buf
}
