//! Pure-pursuit lateral control on a `ward_nav::Path`: project the robot onto the path, aim
//! at a point one lookahead distance further along, and command the arc through it
//! (`κ = 2·y_local / d²`). The lookahead grows with speed and shrinks ahead of corners so a
//! robot rounding a 90° corridor corner stays close to the planned line.

use serde::{Deserialize, Serialize};
use ward_nav::Path;
use ward_proto::Pose2;

/// Pure-pursuit gains. Every field is documented with the reason for its default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PurePursuit {
    /// Shortest lookahead on straight path, m: shorter than ~0.5 m makes a 0.4 m-track robot
    /// weave around the line at the encoder/localisation noise level.
    pub lookahead_min_m: f64,
    /// Lookahead growth with speed, s (distance travelled in 1 s): keeps the closed loop's
    /// damping roughly constant with speed.
    pub lookahead_gain_s: f64,
    /// Longest lookahead, m: beyond 2 m the robot cuts corridor corners noticeably.
    pub lookahead_max_m: f64,
    /// Lookahead floor near corners, m: the robot can turn on a ~0.3 m radius, so a 0.35 m
    /// aim point still gives a reachable arc while keeping the corner cut below ~0.1 m.
    pub corner_lookahead_min_m: f64,
    /// How strongly path curvature ahead shortens the lookahead, m (L / (1 + gain·κ_max)):
    /// a 90° corner reads κ ≈ 1.57 1/m (spread over 1 m), so at 0.8 m/s the 1.3 m lookahead
    /// drops to ≈0.39 m while the corner is within reach.
    pub corner_shrink_gain_m: f64,
    /// Steering output limit, 1/m: the tightest arc worth commanding (0.25 m radius, about the
    /// robot's own half-track plus margin); the safety/drive layer limits yaw rate further.
    pub max_curvature_1pm: f64,
    /// Heading error above which a leg starts with a turn in place, rad (50°): beyond it a
    /// pursuit arc would swing the robot's 0.5 m body wide of the path.
    pub rotate_in_place_rad: f64,
}

impl Default for PurePursuit {
    fn default() -> Self {
        Self {
            lookahead_min_m: 0.5,
            lookahead_gain_s: 1.0,
            lookahead_max_m: 2.0,
            corner_lookahead_min_m: 0.35,
            corner_shrink_gain_m: 1.5,
            max_curvature_1pm: 4.0,
            rotate_in_place_rad: 50f64.to_radians(),
        }
    }
}

/// One pure-pursuit decision.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Steer {
    /// Arc length of the robot's projection onto the path, m (use as the next hint).
    pub s_m: f64,
    /// Commanded path curvature, 1/m (CCW positive); yaw rate = v · curvature.
    pub curvature_1pm: f64,
    /// Path heading at `s_m` minus robot heading, wrapped to (−π, π], rad.
    pub heading_error_rad: f64,
    /// Signed distance of the robot from the path, m (positive = left of the path).
    pub lateral_error_m: f64,
    /// Lookahead distance used, m.
    pub lookahead_m: f64,
}

/// Wrap an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let mut x = a % std::f64::consts::TAU;
    if x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    } else if x <= -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    }
    x
}

impl PurePursuit {
    /// Lookahead distance for speed `v_mps`, before the corner shrink, m.
    pub fn lookahead_for_speed(&self, v_mps: f64) -> f64 {
        let v = if v_mps.is_finite() { v_mps.abs() } else { 0.0 };
        let lo = self.lookahead_min_m.max(0.0);
        (lo + self.lookahead_gain_s * v).clamp(lo, self.lookahead_max_m.max(lo))
    }

    /// Pure-pursuit steering for the robot at `pose` on `path`, projected near `s_hint_m`
    /// (a non-finite hint searches the whole path). An empty or degenerate path, or a
    /// non-finite pose, gives a zero command.
    pub fn steer(&self, pose: Pose2, path: &Path, s_hint_m: f64, v_mps: f64) -> Steer {
        let finite = pose.x_m.is_finite() && pose.y_m.is_finite() && pose.theta_rad.is_finite();
        if path.points_m.len() < 2 || !finite {
            return Steer::default();
        }
        let p = [pose.x_m, pose.y_m];
        let hint = if s_hint_m.is_finite() {
            Some(s_hint_m)
        } else {
            None
        };
        let s = path.project(p, hint);

        // Lateral and heading error at the projection.
        let q = path.point_at(s);
        let h = path.heading_at(s);
        let lateral = -(p[0] - q[0]) * h.sin() + (p[1] - q[1]) * h.cos();
        let heading_error = wrap_pi(h - pose.theta_rad);

        // Lookahead: speed-scheduled, shortened by the sharpest curvature within reach.
        let base = self.lookahead_for_speed(v_mps);
        let mut kappa_max: f64 = 0.0;
        let samples = 8;
        for k in 0..=samples {
            let sk = s + base * k as f64 / samples as f64;
            kappa_max = kappa_max.max(path.curvature_at(sk));
        }
        let shrink = 1.0 + self.corner_shrink_gain_m.max(0.0) * kappa_max;
        let lookahead = (base / shrink).max(self.corner_lookahead_min_m.min(base));

        let target = path.lookahead_point(s, lookahead);
        let (dx, dy) = (target[0] - p[0], target[1] - p[1]);
        let (c, sn) = (pose.theta_rad.cos(), pose.theta_rad.sin());
        let y_local = -sn * dx + c * dy;
        let d2 = dx * dx + dy * dy;
        let kmax = self.max_curvature_1pm.abs();
        let curvature = if d2 > 1e-6 {
            (2.0 * y_local / d2).clamp(-kmax, kmax)
        } else {
            0.0
        };
        Steer {
            s_m: s,
            curvature_1pm: curvature,
            heading_error_rad: heading_error,
            lateral_error_m: lateral,
            lookahead_m: lookahead,
        }
    }

    /// Whether the heading error is large enough (> `rotate_in_place_rad`) that the robot
    /// should turn in place before driving, as at the start of each leg at A and B.
    pub fn rotate_in_place_needed(&self, heading_error_rad: f64) -> bool {
        heading_error_rad.is_finite() && wrap_pi(heading_error_rad).abs() > self.rotate_in_place_rad
    }
}
