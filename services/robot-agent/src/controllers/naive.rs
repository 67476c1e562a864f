//! `naive` (SPEC §3): apply each operator command when it arrives. The
//! reference is the latest command received, however late it is.

use ward_proto::ControllerKind;
use ward_runtime::Outbox;

use super::{SpeedController, TickContext};

#[derive(Debug, Default)]
pub struct NaiveController;

impl SpeedController for NaiveController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Naive
    }

    fn operator_speed_mps(&self, command_mps: f64) -> Option<f64> {
        Some(command_mps)
    }

    fn reference(&mut self, tick: &TickContext, _out: &mut Outbox) -> f64 {
        tick.command_mps
    }
}
