//! Separation from people, in the spirit of ISO 13482 (personal care
//! robots): how near the people the depth camera tracks are to the robot, as
//! the safety layer's separation rule needs it ([`crate::safety`]: a walking
//! pace near a person ahead, and a stop short of one in the way). Pure: the
//! agent hands in the tracks.

use serde::{Deserialize, Serialize};
use ward_proto::Pose2;

/// Separation settings.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SeparationConfig {
    /// On: the tracked people cap the speed (`SafetyConfig::ssm_*`). Off by
    /// default: the cap costs tracking errors against an operator who passes
    /// people closer (BENCHMARKS.md, "Clearance to people"); the body's people
    /// detector slows the robot either way.
    pub enabled: bool,
}

/// A person as the separation rules see them: map position now and radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonNear {
    pub pos_m: [f64; 2],
    pub radius_m: f64,
}

/// How near the people ahead of a robot are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// Outline-to-outline distance to the nearest person whose centre is ahead
    /// of the robot's, m (infinite with nobody).
    pub gap_m: f64,
    /// How far the robot can drive straight on before some person's outline is
    /// within `stop_m` of its own, m (infinite when nobody is in its way; 0 when
    /// one already is).
    pub path_m: f64,
}

impl Approach {
    pub const NONE: Approach = Approach {
        gap_m: f64::INFINITY,
        path_m: f64::INFINITY,
    };

    /// For a robot at `pose` (outline radius `robot_radius_m`) among `people`.
    /// People behind its centre are left out: driving forward opens their gap.
    pub fn of(pose: Pose2, robot_radius_m: f64, stop_m: f64, people: &[PersonNear]) -> Self {
        let (c, s) = (pose.theta_rad.cos(), pose.theta_rad.sin());
        let mut out = Approach::NONE;
        for p in people {
            let d = [p.pos_m[0] - pose.x_m, p.pos_m[1] - pose.y_m];
            let (along, lateral) = (d[0] * c + d[1] * s, -d[0] * s + d[1] * c);
            if along <= 0.0 {
                continue;
            }
            let reach = robot_radius_m + p.radius_m;
            out.gap_m = out.gap_m.min((along.hypot(lateral) - reach).max(0.0));
            // Driving on, the centres come within `reach + stop` after this far.
            let keep = reach + stop_m.max(0.0);
            if lateral.abs() < keep {
                let path = along - (keep * keep - lateral * lateral).sqrt();
                out.path_m = out.path_m.min(path.max(0.0));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_approach_measures_outlines_and_the_straight_path_to_people_ahead() {
        let pose = Pose2 {
            x_m: 1.0,
            y_m: 2.0,
            theta_rad: std::f64::consts::FRAC_PI_2,
        };
        let person = |x: f64, y: f64| PersonNear {
            pos_m: [x, y],
            radius_m: 0.25,
        };
        let of = |people: &[PersonNear]| Approach::of(pose, 0.3, 0.25, people);
        assert_eq!(of(&[]), Approach::NONE);
        // Behind (the robot faces +y): near, but driving on opens the gap.
        assert_eq!(of(&[person(1.0, 1.0)]), Approach::NONE);
        // Beside the way at 0.9 m, 2 m ahead: near, never in the way.
        let a = of(&[person(0.1, 4.0)]);
        assert!((a.gap_m - (2.0f64.hypot(0.9) - 0.55)).abs() < 1e-12);
        assert_eq!(a.path_m, f64::INFINITY);
        // Straight ahead 2 m: 2 − 0.8 m to go.
        let a = of(&[person(1.0, 1.0), person(1.0, 4.0)]);
        assert!((a.gap_m - 1.45).abs() < 1e-12 && (a.path_m - 1.2).abs() < 1e-12);
        // 0.6 m aside, 1 m ahead: the centres reach 0.8 m apart √(0.64 − 0.36) sooner.
        let a = of(&[person(0.4, 3.0)]);
        assert!((a.path_m - (1.0 - 0.28f64.sqrt())).abs() < 1e-12, "{a:?}");
        // Inside the robot: 0, not negative.
        assert_eq!(
            of(&[person(1.0, 2.1)]),
            Approach {
                gap_m: 0.0,
                path_m: 0.0
            }
        );
    }
}
