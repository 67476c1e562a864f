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

/// A fresh directory `ward-<name>-<pid>` under the temp dir, a users file in
/// it holding `users` (name, role, password), and a dashboard on a free
/// localhost port with its audit trail beside them: the platform's
/// dashboard as the real-time tests run it.
pub fn dashboard(
    name: &str,
    users: &[(&str, ward_teleop_gateway::control::Role, &str)],
) -> (std::path::PathBuf, ward_teleop_gateway::DashboardConfig) {
    let dir = std::env::temp_dir().join(format!("ward-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let users_file = dir.join("users.toml");
    let mut file = ward_teleop_gateway::users::Users::default();
    for (user, role, password) in users {
        file.upsert(user, *role, password).expect("user");
    }
    file.save(&users_file).expect("save");
    let dash = ward_teleop_gateway::DashboardConfig::new(
        "127.0.0.1:0".parse().expect("addr"),
        users_file,
        dir.join("audit.db"),
    );
    (dir, dash)
}
