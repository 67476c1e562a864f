//! The seal check on tampered releases: a genuine sealed E-stop release, its
//! encoded envelope changed at fuzzer-chosen places. Whatever still decodes
//! with a body other than the genuine one must not verify under the
//! operator's key, and nothing may panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

use ward_proto::{decode, encode, seal, EStop, Id, Keys, PublicKey, SealKey};

/// The genuine release, its encoded envelope, and the key it trusts (made once).
fn genuine() -> &'static (EStop, Vec<u8>, [PublicKey; 1]) {
    static G: OnceLock<(EStop, Vec<u8>, [PublicKey; 1])> = OnceLock::new();
    G.get_or_init(|| {
        let key = SealKey::from_secret([7; 32]);
        let mut release = EStop {
            robot: Id::new("r1").expect("id"),
            engaged: false,
            operator: "nurse".into(),
            issued_at_s: 120.5,
            reason: "cleared".into(),
            seal: None,
        };
        key.seal(&mut release, [3; 16]);
        let bytes = encode("teleop-gateway/main", 4, 120.5, &release);
        (release, bytes, [key.public()])
    })
}

fuzz_target!(|edits: &[u8]| {
    let (release, genuine_bytes, trusted) = genuine();
    let mut bytes = genuine_bytes.clone();
    // Each (position, value) pair overwrites one byte; a trailing byte is appended.
    for pair in edits.chunks(2) {
        match pair {
            [at, v] => {
                let i = usize::from(*at) % bytes.len();
                bytes[i] = *v;
            }
            [v] => bytes.push(*v),
            _ => {}
        }
    }
    let k = Keys::new(Id::new("gh1").expect("id")).robot_estop(&Id::new("r1").expect("id"));
    if let Ok(env) = decode::<EStop>(&k, &bytes) {
        let ok = seal::verify(&env.body, trusted).is_ok();
        if env.body != *release {
            assert!(!ok, "an altered release verified: {:?}", env.body);
        } else {
            assert!(ok, "the genuine release did not verify");
        }
    }
});
