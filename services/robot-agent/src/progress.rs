//! [`MissionProgress`]: where the robot is on the mission — the leg (A → B or
//! B → A), the arc length along it, and whether it is driving or dwelling at
//! the end — and the rules that move it on: arrive when stopped at the end of
//! a leg, then leave once turned toward the next leg and the dwell is over.
//! Pure: the agent feeds it the pursuit's projection and the clock.

use ward_nav::{Mission, SpeedProfile};
use ward_proto::{Goal, Pose2};

use crate::pursuit::wrap_pi;

/// The planned speed is read this far ahead of the robot's position, m, so a
/// robot at rest at the start of a leg has a non-zero plan to follow.
pub const PLAN_LOOKAHEAD_M: f64 = 0.25;
/// Within this distance of a leg's end, stopped, the robot has arrived, m.
pub const ARRIVE_TOL_M: f64 = 0.4;
/// Below this speed the robot counts as stopped for arriving, m/s.
pub const ARRIVE_SPEED_MPS: f64 = 0.05;
/// Facing the next leg within this, the robot may leave, rad.
pub const TURNED_TOL_RAD: f64 = 0.15;
/// An operator-driven robot leaves once the operator asks for more than this, m/s…
pub const OPERATOR_GO_MPS: f64 = 0.05;
/// …and not before it has dwelt this long (an operator's stop is not a go), s.
pub const OPERATOR_MIN_DWELL_S: f64 = 1.0;
/// A pose this close to the start of the first leg is a fresh mission, m.
const FRESH_START_RADIUS_M: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Driving,
    /// At the end of a leg: turn toward the next leg, then wait.
    Dwelling {
        since_s: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct MissionProgress {
    leg: usize,
    s_m: f64,
    phase: Phase,
}

impl Default for MissionProgress {
    fn default() -> Self {
        MissionProgress {
            leg: 0,
            s_m: 0.0,
            phase: Phase::Driving,
        }
    }
}

impl MissionProgress {
    /// Index of the leg being driven (or just finished, while dwelling).
    pub fn leg(&self) -> usize {
        self.leg
    }

    /// Arc length along the leg, m.
    pub fn s_m(&self) -> f64 {
        self.s_m
    }

    pub fn dwelling(&self) -> bool {
        matches!(self.phase, Phase::Dwelling { .. })
    }

    pub fn goal(&self) -> Goal {
        match self.leg {
            0 => Goal::B,
            _ => Goal::A,
        }
    }

    /// The operator sends the robot to `goal`: a new leg from its start.
    pub fn set_goal(&mut self, goal: Goal) {
        let want = match goal {
            Goal::B => 0,
            Goal::A => 1,
        };
        if want != self.leg {
            self.leg = want;
            self.s_m = 0.0;
            self.phase = Phase::Driving;
        }
    }

    /// Picks the leg and arc length the pose is on: the nearest point of either
    /// leg, preferring the leg whose direction the robot faces.
    pub fn relocalise(&mut self, mission: &Mission, pose: Pose2) {
        let p = [pose.x_m, pose.y_m];
        if !(p[0].is_finite() && p[1].is_finite()) {
            return;
        }
        // At the start of the first leg (a fresh mission): nothing to find.
        let start = mission.legs[0].path.point_at(0.0);
        if ((p[0] - start[0]).powi(2) + (p[1] - start[1]).powi(2)).sqrt() < FRESH_START_RADIUS_M {
            return;
        }
        let mut best: Option<(f64, usize, f64)> = None;
        for (l, leg) in mission.legs.iter().enumerate() {
            let s = leg.path.project(p, None);
            let q = leg.path.point_at(s);
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            let facing = wrap_pi(leg.path.heading_at(s) - pose.theta_rad).abs();
            // A metre of distance weighs like ~60° of heading: both legs share
            // the corridor, so the heading is what tells them apart.
            let cost = d + facing;
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, l, s));
            }
        }
        if let Some((_, l, s)) = best {
            if l != self.leg || s > 1.0 {
                tracing::info!(leg = l, s_m = s, "relocalised on the route");
            }
            self.leg = l;
            self.s_m = s;
        }
    }

    /// The pursuit's projection of the robot onto the leg this tick.
    pub fn advance_to(&mut self, s_m: f64) {
        self.s_m = s_m;
    }

    /// Stopped within [`ARRIVE_TOL_M`] of the leg's end (`leg_len_m`) while
    /// driving: the robot arrives and starts dwelling. True when it arrives now.
    pub fn arrive(&mut self, leg_len_m: f64, v_mps: f64, t_s: f64) -> bool {
        let arrived = self.phase == Phase::Driving
            && self.s_m >= leg_len_m - ARRIVE_TOL_M
            && v_mps.abs() < ARRIVE_SPEED_MPS;
        if arrived {
            self.phase = Phase::Dwelling { since_s: t_s };
        }
        arrived
    }

    /// Dwelling, turned toward the next leg: leave when the operator says go
    /// (`operator_mps`, for a robot that follows the operator) or, following
    /// the plan, once the mission's `dwell_s` is over. True when it leaves now
    /// (on the next leg, from its start).
    pub fn depart(
        &mut self,
        turned: bool,
        operator_mps: Option<f64>,
        dwell_s: f64,
        t_s: f64,
    ) -> bool {
        let Phase::Dwelling { since_s } = self.phase else {
            return false;
        };
        let go = match operator_mps {
            Some(v) => turned && v > OPERATOR_GO_MPS && t_s - since_s > OPERATOR_MIN_DWELL_S,
            None => turned && t_s - since_s >= dwell_s,
        };
        if go {
            self.leg = Mission::next_leg(self.leg);
            self.s_m = 0.0;
            self.phase = Phase::Driving;
        }
        go
    }

    /// The planned speed the robot should track now: the leg's profile just
    /// ahead ([`PLAN_LOOKAHEAD_M`]), 0 while dwelling, m/s.
    pub fn v_plan_mps(&self, profile: &SpeedProfile) -> f64 {
        if self.dwelling() {
            0.0
        } else {
            profile.at(self.s_m + PLAN_LOOKAHEAD_M)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrives_stopped_at_the_end_then_leaves_on_the_timetable_or_the_operator() {
        let mut p = MissionProgress::default();
        p.advance_to(94.8);
        assert!(!p.arrive(95.0, 0.3, 10.0), "still moving");
        assert!(p.arrive(95.0, 0.01, 11.0));
        assert!(p.dwelling() && !p.arrive(95.0, 0.0, 11.1), "arrives once");
        // Following the plan: the dwell timetable, and only once turned.
        let mut plan = p.clone();
        assert!(!plan.depart(false, None, 20.0, 40.0), "not turned yet");
        assert!(!plan.depart(true, None, 20.0, 30.9));
        assert!(plan.depart(true, None, 20.0, 31.0));
        assert_eq!((plan.leg(), plan.s_m(), plan.goal()), (1, 0.0, Goal::A));
        assert!(!plan.dwelling());
        // Following the operator: a go after a short pause.
        let mut op = p.clone();
        assert!(
            !op.depart(true, Some(0.0), 20.0, 15.0),
            "the operator's stop"
        );
        assert!(!op.depart(true, Some(0.5), 20.0, 11.5), "too soon");
        assert!(op.depart(true, Some(0.5), 20.0, 12.5));
        assert_eq!(op.leg(), 1);
    }

    #[test]
    fn a_goal_starts_its_leg_and_the_plan_is_zero_while_dwelling() {
        let mut p = MissionProgress::default();
        p.advance_to(50.0);
        p.set_goal(Goal::B);
        assert_eq!(p.s_m(), 50.0, "already going there");
        p.set_goal(Goal::A);
        assert_eq!((p.leg(), p.s_m()), (1, 0.0));
        let flat = SpeedProfile {
            ds_m: 100.0,
            s_m: vec![0.0, 100.0],
            v_mps: vec![0.8, 0.8],
            limit_mps: vec![1.0, 1.0],
            accel_limit_mps2: vec![0.5, 0.5],
        };
        p.advance_to(50.0);
        assert_eq!(p.v_plan_mps(&flat), 0.8);
        assert!(p.arrive(50.2, 0.0, 1.0));
        assert_eq!(p.v_plan_mps(&flat), 0.0);
    }
}
