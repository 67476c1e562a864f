//! The operator's part in sharing the ward with other robots: the fleet's
//! traffic rule ([`ward_nav::traffic`]) applied to the robots the operator
//! sees, with the operator's own habits (their standoff, braking and
//! walking pace). With one robot in the ward it never applies.

use ward_nav::traffic::{OnLeg, Other, TrafficRule};
use ward_proto::{Id, Truth};

use super::ScriptedOperator;

impl ScriptedOperator {
    /// `v` capped by the other robots of `truth`, for robot `me` at `pos`
    /// heading `heading` on its current leg.
    pub(super) fn fleet_limit(
        &self,
        truth: &Truth,
        me: &Id,
        pos: [f64; 2],
        heading: f64,
        v: f64,
    ) -> f64 {
        let others: Vec<Other> = truth
            .robots
            .iter()
            .filter(|o| &o.robot != me)
            .map(|o| Other {
                id: o.robot.as_str(),
                xy_m: [o.pose.x_m, o.pose.y_m],
                theta_rad: o.pose.theta_rad,
            })
            .collect();
        let rule = TrafficRule {
            robot_radius_m: self.mission.layout.robot_radius_m,
            ahead_m: self.p.people_ahead_m,
            pass_lateral_m: self.p.people_lateral_m,
            pass_mps: self.p.people_slow_mps,
            standoff_m: self.p.door_gap_m,
            decel_mps2: self.p.stop_decel_mps2,
            look_m: self.p.door_look_m,
        };
        let me = OnLeg {
            id: me.as_str(),
            path: &self.mission.legs[self.leg].path,
            narrow: &self.narrow[self.leg],
            s_m: self.s_m,
            xy_m: pos,
            heading_rad: heading,
        };
        rule.limit(&me, &others, v)
    }
}
