//! Every wire decoder on arbitrary bytes: the first byte picks the message
//! kind, the rest is the payload. `decode` must never panic; what it takes
//! must encode and decode back to the same envelope (nothing accepted that
//! the sender side could not have produced).
#![no_main]

use libfuzzer_sys::fuzz_target;
use ward_proto::{
    decode, encode, Actuation, CommandAck, DepthScan, EStop, ExperienceAck, ExperienceBatch,
    HwState, Id, IotReading, Keys, Message, OperatorCommand, PolicyUpdate, SensorKind, Telemetry,
    Truth, Watermark,
};

fn round_trip<T: Message + PartialEq + std::fmt::Debug>(key: &str, bytes: &[u8]) {
    if let Ok(env) = decode::<T>(key, bytes) {
        let again = encode(&env.src, env.seq, env.stamp_s, &env.body);
        let back = decode::<T>(key, &again).expect("what was taken re-encodes and decodes");
        assert_eq!(back, env, "round trip changed the message");
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, payload)) = data.split_first() else {
        return;
    };
    let keys = Keys::new(Id::new("gh1").expect("id"));
    let r1 = Id::new("r1").expect("id");
    match pick % 13 {
        0 => round_trip::<OperatorCommand>(&keys.robot_cmd(&r1), payload),
        1 => round_trip::<EStop>(&keys.robot_estop(&r1), payload),
        2 => round_trip::<CommandAck>(&keys.robot_ack(&r1), payload),
        3 => round_trip::<Telemetry>(&keys.robot_telemetry(&r1), payload),
        4 => round_trip::<HwState>(&keys.hw_state(&r1), payload),
        5 => round_trip::<Actuation>(&keys.hw_actuation(&r1), payload),
        6 => round_trip::<DepthScan>(&keys.hw_depth(&r1), payload),
        7 => round_trip::<ExperienceBatch>(&keys.robot_experience(&r1), payload),
        8 => round_trip::<ExperienceAck>(&keys.learner_ack(&r1), payload),
        9 => round_trip::<PolicyUpdate>(&keys.learner_policy(), payload),
        10 => round_trip::<IotReading>(
            &keys.iot(SensorKind::Door, &Id::new("door_fire").expect("id")),
            payload,
        ),
        11 => round_trip::<Truth>(&keys.sim_truth(), payload),
        _ => round_trip::<Watermark>(
            &keys.sync(&Id::new("sim").expect("id"), &Id::new("main").expect("id")),
            payload,
        ),
    }
});
