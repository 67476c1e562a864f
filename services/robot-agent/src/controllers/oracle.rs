//! `oracle` (SPEC §3): the zero-delay operator, the floor for every metric.
//! Only simulation has an undelayed operator to read: the sim publishes the
//! scripted operator's intent on `sim/operator/<robot>`, and the reference is
//! its latest speed.

use ward_proto::{decode, Action, ControllerKind, OperatorCommand};
use ward_runtime::{Outbox, Rejections};

use super::{SpeedController, TickContext};
use crate::agent::SERVICE;

#[derive(Debug)]
pub struct OracleController {
    k_intent: String,
    rejections: Rejections,
    /// The operator's speed now, m/s.
    intent_mps: f64,
}

impl OracleController {
    /// Reads the intent on `k_intent`; bad messages are counted in `rejections`.
    pub fn new(k_intent: String, rejections: Rejections) -> Self {
        OracleController {
            k_intent,
            rejections,
            intent_mps: 0.0,
        }
    }
}

impl SpeedController for OracleController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Oracle
    }

    fn operator_speed_mps(&self, _command_mps: f64) -> Option<f64> {
        Some(self.intent_mps)
    }

    fn subscriptions(&self) -> Vec<String> {
        vec![self.k_intent.clone()]
    }

    fn on_message(&mut self, key: &str, payload: &[u8]) -> bool {
        if key != self.k_intent {
            return false;
        }
        match decode::<OperatorCommand>(key, payload) {
            Ok(env) => {
                if let Action::Speed { v_mps } = env.body.action {
                    self.intent_mps = v_mps;
                }
            }
            Err(e) => self.rejections.reject(SERVICE, key, &e),
        }
        true
    }

    fn reference(&mut self, _tick: &TickContext, _out: &mut Outbox) -> f64 {
        self.intent_mps
    }
}
