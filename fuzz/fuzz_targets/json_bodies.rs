//! The dashboard's JSON request bodies on arbitrary bytes, through the same
//! parse and checks the API applies (the very files it builds from): the
//! first byte picks the body. Nothing may panic, and whatever the checks let
//! through is in range.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../services/teleop-gateway/src/http/bodies.rs"]
mod bodies;
#[path = "../../services/teleop-gateway/src/control.rs"]
#[allow(dead_code)]
mod control;

use ward_proto::Action;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, json)) = data.split_first() else {
        return;
    };
    match pick % 6 {
        0 => {
            if let Ok(r) = serde_json::from_slice::<bodies::LoginReq>(json) {
                if r.check().is_ok() {
                    assert!(r.username.len() <= bodies::MAX_USERNAME);
                    assert!(r.password.len() <= bodies::MAX_PASSWORD);
                }
            }
        }
        1 => {
            if let Ok(r) = serde_json::from_slice::<bodies::SpeedReq>(json) {
                if let Ok(Action::Speed { v_mps }) = control::speed_action(r.v_mps) {
                    assert!((0.0..=control::MAX_CMD_SPEED_MPS).contains(&v_mps));
                }
            }
        }
        2 => {
            if let Ok(r) = serde_json::from_slice::<bodies::ModeReq>(json) {
                let _ = control::mode_action(&r.mode);
            }
        }
        3 => {
            if let Ok(r) = serde_json::from_slice::<bodies::GoalReq>(json) {
                let _ = control::goal_action(&r.goal);
            }
        }
        4 => {
            if let Ok(r) = serde_json::from_slice::<bodies::PasswordReq>(json) {
                if r.check().is_ok() {
                    assert!(r.current.len() <= bodies::MAX_PASSWORD);
                    assert!(r.new.len() <= bodies::MAX_PASSWORD);
                    assert_ne!(r.current, r.new);
                }
            }
        }
        _ => {
            if let Ok(r) = serde_json::from_slice::<bodies::EStopReq>(json) {
                if let Ok(reason) = control::estop_reason(r.reason.as_deref()) {
                    assert!(reason.len() <= ward_proto::MAX_TEXT);
                    assert!(!reason.chars().any(char::is_control));
                }
            }
        }
    }
});
