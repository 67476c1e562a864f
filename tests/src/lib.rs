//! Shared helpers for Ward's cross-service tests (the tests live in `tests/tests/`).

use ward_proto::{ControllerKind, Id};
use ward_sim::DelayProfile;

pub fn id(s: &str) -> Id {
    Id::new(s).expect("valid id")
}

/// A scenario with the shipped tuned gains.
pub fn scenario(
    seed: u64,
    controller: ControllerKind,
    delay_s: f64,
    duration_s: f64,
) -> ward::trial::Trial {
    let mut s = ward::trial::Trial::new(seed, controller, DelayProfile::constant(delay_s));
    s.duration_s = Some(duration_s);
    s.spid = ward_robot_agent::tuned_spid_gains();
    s
}
