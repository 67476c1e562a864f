//! [`FleetAwareness`]: the robot's side of the fleet's traffic rule
//! ([`ward_nav::traffic`]). The ward's other robots arrive on `hw/fleet`
//! from the fleet's local network, without the operator's delay, and cap
//! this robot's reference the way its operator would: hold short of a
//! narrow stretch or the goal's last stretch while another robot has it,
//! follow a robot ahead at a standoff, pass an oncoming one at a walking
//! pace. So a robot whose controller does not follow the operator's hold
//! (the plan-tracking baseline, a late command) keeps the rule all the same.

use ward_nav::traffic::{narrow_stretches, OnLeg, Other, TrafficRule};
use ward_nav::Mission;
use ward_proto::{FleetView, Id, Pose2};

/// The robot's own habits on the rule (a careful operator's: the busy
/// ward's scripted operator keeps the same).
pub fn robot_rule(robot_radius_m: f64) -> TrafficRule {
    TrafficRule {
        robot_radius_m,
        ahead_m: 4.0,
        pass_lateral_m: 1.3,
        pass_mps: 0.3,
        standoff_m: 0.8,
        decel_mps2: 0.3,
        look_m: 5.0,
    }
}

pub struct FleetAwareness {
    rule: TrafficRule,
    narrow: [Vec<(f64, f64)>; 2],
    others: Vec<(Id, Pose2)>,
}

impl FleetAwareness {
    pub fn new(mission: &Mission) -> Self {
        FleetAwareness {
            rule: robot_rule(mission.layout.robot_radius_m),
            narrow: [0, 1].map(|leg| narrow_stretches(mission, leg)),
            others: Vec::new(),
        }
    }

    /// The newest view of the other robots.
    pub fn on_view(&mut self, v: FleetView) {
        self.others = v.others.into_iter().map(|m| (m.robot, m.pose)).collect();
    }

    /// `v_mps` capped for robot `me` at `pose`, `s_m` along leg `leg` of `mission`.
    pub fn limit(
        &self,
        me: &Id,
        mission: &Mission,
        leg: usize,
        s_m: f64,
        pose: Pose2,
        v_mps: f64,
    ) -> f64 {
        let others: Vec<Other> = self
            .others
            .iter()
            .map(|(id, p)| Other {
                id: id.as_str(),
                xy_m: [p.x_m, p.y_m],
                theta_rad: p.theta_rad,
            })
            .collect();
        let on = OnLeg {
            id: me.as_str(),
            path: &mission.legs[leg].path,
            narrow: &self.narrow[leg],
            s_m,
            xy_m: [pose.x_m, pose.y_m],
            heading_rad: pose.theta_rad,
        };
        self.rule.limit(&on, &others, v_mps)
    }
}
