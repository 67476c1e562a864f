//! What the operator tests share: the world as the operator sees it with one
//! robot on the route and nobody else about.

use ward_nav::Path;
use ward_proto::{Id, Pose2, RobotTruth, Truth};

/// Ground truth with the one robot at arc length `s_m` of `path`, facing
/// along it at `v_mps`; no people, no doors.
pub fn robot_on_path(tick: u64, t_s: f64, path: &Path, s_m: f64, v_mps: f64) -> Truth {
    let [x, y] = path.point_at(s_m);
    Truth {
        tick,
        t_s,
        robots: vec![RobotTruth {
            robot: Id::new("r1").expect("id"),
            pose: Pose2 {
                x_m: x,
                y_m: y,
                theta_rad: path.heading_at(s_m),
            },
            v_mps,
            omega_radps: 0.0,
            collisions: 0,
            min_clearance_m: f64::INFINITY,
            near_person_s: 0.0,
            robot_collisions: 0,
            min_robot_clearance_m: 1.0e6,
        }],
        people: vec![],
        doors: vec![],
    }
}
