//! `spid` (SPEC §3): the segmented PID tracking the route's planned speed.
//! The reference is the plan; the agent's tracker is the SPID loop with the
//! gains `ward tune-spid` chose (`AgentConfig::spid`).

use ward_proto::ControllerKind;
use ward_runtime::Outbox;

use super::{SpeedController, TickContext};

#[derive(Debug, Default)]
pub struct SpidController;

impl SpeedController for SpidController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Spid
    }

    fn reference(&mut self, tick: &TickContext, _out: &mut Outbox) -> f64 {
        tick.v_plan_mps
    }
}
