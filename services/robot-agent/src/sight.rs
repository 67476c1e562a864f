//! What the robot sees beyond its body's own sensors, and what it does with
//! it: depth frames checked and made into tracked bodies ([`Perception`]), and
//! how near they are to the robot (for the safety layer's separation rule).
//! Every body the camera tracks off the map is taken for a person: the ward
//! has no other moving thing, and a parked trolley deserves the same care.

use std::sync::Arc;

use ward_nav::Mission;
use ward_proto::{DepthScan, Pose2, RejectReason};

use crate::config::AgentConfig;
use crate::perception::Perception;
use crate::separation::{Approach, PersonNear};

#[derive(Debug)]
pub struct Sight {
    perception: Perception,
    /// The newest depth frame, waiting for the next tick's pose.
    pending: Option<DepthScan>,
    robot_radius_m: f64,
    /// The people tracked, as of this tick.
    people: Vec<PersonNear>,
    /// Keep clear of them (else only perception runs).
    separation: bool,
}

impl Sight {
    pub fn new(mission: &Arc<Mission>, cfg: &AgentConfig) -> Self {
        Sight {
            perception: Perception::new(mission, cfg.perception.clone()),
            pending: None,
            robot_radius_m: mission.layout.robot_radius_m,
            people: Vec::new(),
            separation: cfg.separation.enabled,
        }
    }

    pub fn perception(&self) -> &Perception {
        &self.perception
    }

    /// A depth frame: kept for the next tick unless it has another beam count
    /// than the camera's first frame, or is not newer than the newest one taken,
    /// or older than the body's newest state (`last_hw_s`) by more than the stale age.
    pub fn on_depth(
        &mut self,
        scan: DepthScan,
        last_hw_s: Option<f64>,
    ) -> Result<(), (RejectReason, &'static str)> {
        let t = scan.t_s;
        if self
            .perception
            .beams()
            .is_some_and(|b| b != scan.ranges_m.len())
        {
            return Err((
                RejectReason::WrongShape,
                "depth frame with another beam count than the camera's",
            ));
        }
        let newest = self
            .pending
            .as_ref()
            .map(|s| s.t_s)
            .or(self.perception.last_frame_s());
        if newest.is_some_and(|n| t <= n) {
            return Err((
                RejectReason::Sequence,
                "depth frame not newer than the last one",
            ));
        }
        if last_hw_s.is_some_and(|h| t + self.perception.config().stale_s < h) {
            return Err((RejectReason::Sequence, "stale depth frame"));
        }
        self.pending = Some(scan);
        Ok(())
    }

    /// The tick's view: the pending frame taken from this tick's pose, and (with
    /// separation on) the tracked bodies carried to `t_s` (none when the view is stale).
    pub fn on_tick(&mut self, pose: Pose2, t_s: f64) {
        if let Some(scan) = self.pending.take() {
            self.perception.on_frame(&scan, pose);
        }
        if !self.separation {
            return;
        }
        let radius_m = self.perception.config().body_radius_m;
        self.people = self
            .perception
            .positions_at(t_s)
            .into_iter()
            .map(|pos_m| PersonNear { pos_m, radius_m })
            .collect();
    }

    /// How near the people tracked this tick are to a robot at `pose` that
    /// must stay `stop_m` clear of them.
    pub fn approach(&self, pose: Pose2, stop_m: f64) -> Approach {
        if !self.separation {
            return Approach::NONE;
        }
        Approach::of(pose, self.robot_radius_m, stop_m, &self.people)
    }
}
