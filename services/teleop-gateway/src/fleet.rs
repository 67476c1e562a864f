//! Every robot of the fleet as the dashboard shows it: each one's latest
//! telemetry as it reached this gateway (where it is, its state, controller
//! and policy version) and how late it was. Robot ids come from the bus, so
//! the view holds at most [`MAX_FLEET`] of them and counts the rest.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::Serialize;
use ward_proto::{ControllerKind, Goal, Mode, Pose2, SafetyLimit, Telemetry, MAX_FLEET};

#[derive(Debug, Clone)]
struct Entry {
    tel: Telemetry,
    received: Instant,
    downlink_delay_s: Option<f64>,
}

#[derive(Debug, Clone, Default)]
pub struct FleetView {
    robots: BTreeMap<String, Entry>,
    /// Telemetry from robots past the first [`MAX_FLEET`], not shown.
    pub ignored: u64,
    /// Robots another station holds the lease of for a user of this
    /// dashboard: robot → user.
    pub held_here: BTreeMap<String, String>,
}

/// One robot's line in the fleet view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FleetRobotDto {
    pub robot: String,
    /// The robot's stamp on its latest telemetry (Ward clock), s.
    pub t_s: f64,
    pub pose: Pose2,
    pub v_mps: f64,
    pub controller: ControllerKind,
    pub mode: Mode,
    pub goal: Goal,
    pub estop: bool,
    pub safety: SafetyLimit,
    pub policy_version: Option<u64>,
    /// How late that telemetry arrived: Ward-clock arrival minus its stamp, s.
    pub downlink_delay_s: Option<f64>,
    /// Since it arrived, s.
    pub received_ago_s: f64,
    /// The robot this gateway drives (the others have gateways of their own).
    pub this_gateway: bool,
    /// The user of this dashboard who holds the robot's lease, taken through
    /// its own gateway; none for this gateway's robot (see `/api/v1/state`).
    pub held_here_by: Option<String>,
}

impl FleetView {
    /// Takes a robot's telemetry, unless an earlier stamp than what is held
    /// (a late copy) or a robot past the bound.
    pub fn observe(&mut self, tel: &Telemetry, received: Instant, downlink_delay_s: Option<f64>) {
        let entry = Entry {
            tel: tel.clone(),
            received,
            downlink_delay_s,
        };
        let full = self.robots.len() >= MAX_FLEET;
        match self.robots.get_mut(tel.robot.as_str()) {
            Some(e) if tel.t_s < e.tel.t_s => {}
            Some(e) => *e = entry,
            None if full => self.ignored += 1,
            None => {
                self.robots.insert(tel.robot.to_string(), entry);
            }
        }
    }

    /// The robots in the view, by id.
    pub fn robots(&self) -> impl Iterator<Item = &ward_proto::Id> {
        self.robots.values().map(|e| &e.tel.robot)
    }

    pub fn len(&self) -> usize {
        self.robots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    /// Every robot, by id; `own` is the one this gateway drives.
    pub fn dto(&self, now: Instant, own: &str) -> Vec<FleetRobotDto> {
        self.robots
            .iter()
            .map(|(id, e)| FleetRobotDto {
                robot: id.clone(),
                t_s: e.tel.t_s,
                pose: e.tel.pose,
                v_mps: e.tel.v_mps,
                controller: e.tel.controller,
                mode: e.tel.mode,
                goal: e.tel.goal,
                estop: e.tel.estop,
                safety: e.tel.safety,
                policy_version: e.tel.policy_version,
                downlink_delay_s: e.downlink_delay_s,
                received_ago_s: now.saturating_duration_since(e.received).as_secs_f64(),
                this_gateway: id == own,
                held_here_by: self.held_here.get(id).cloned(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::Id;

    fn tel(robot: &str, t_s: f64, policy: Option<u64>) -> Telemetry {
        Telemetry {
            robot: Id::new(robot).expect("id"),
            tick: 0,
            t_s,
            pose: Pose2::default(),
            v_mps: 0.3,
            v_target_mps: 0.3,
            v_plan_mps: 0.5,
            controller: ControllerKind::Ddpg,
            mode: Mode::Assisted,
            goal: Goal::B,
            route_s_m: 0.0,
            route_len_m: 95.0,
            last_cmd: None,
            estop: false,
            safety: SafetyLimit::None,
            policy_version: policy,
            cmd_gaps: 0,
            rejected: 0,
            arbitration: None,
            run_started_s: 0.0,
        }
    }

    #[test]
    fn each_robot_keeps_its_newest_report_and_the_view_is_bounded() {
        let now = Instant::now();
        let mut f = FleetView::default();
        f.observe(&tel("r2", 5.0, Some(3)), now, Some(0.4));
        f.observe(&tel("r1", 5.0, Some(2)), now, None);
        f.observe(&tel("r2", 4.0, Some(1)), now, Some(9.0));
        let d = f.dto(now, "r1");
        assert_eq!(
            d.iter()
                .map(|r| (r.robot.as_str(), r.policy_version, r.this_gateway))
                .collect::<Vec<_>>(),
            [("r1", Some(2), true), ("r2", Some(3), false)],
            "by id, the late copy left out"
        );
        assert_eq!(d[1].downlink_delay_s, Some(0.4));
        for i in 0..MAX_FLEET + 5 {
            f.observe(&tel(&format!("x{i}"), 1.0, None), now, None);
        }
        assert_eq!(f.len(), MAX_FLEET);
        assert_eq!(f.ignored, 7);
    }
}
