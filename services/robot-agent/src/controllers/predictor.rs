//! `predictor`: the model-based compensator a learned one is measured
//! against. Its plant is the operator: from the late commands and the
//! robot's own log of the plan it identifies this operator's pace on the
//! plan ([`crate::operator_pace`]), how late and how fast their hand follows
//! it ([`crate::operator_hand`]), how they leave a standstill
//! ([`crate::operator_start`]) and how they slow for the people the camera
//! sees ([`crate::operator_people`]), and drives the present on that
//! model. Where
//! this operator's own commands show that their newest command, as late as
//! the link makes it now, is the better guess of what they want, the command
//! drives instead, departures included ([`crate::shared_control`]); where
//! the model corrected by the newest command's residual (a Smith predictor's
//! correction) misses least, that drives, departures on the dwell schedule.
//! So at a small delay it is `naive` or the corrected model, at a large one
//! the model.

use ward_proto::{CommandSample, ControllerKind};
use ward_runtime::Outbox;

use super::{SpeedController, TickContext};
use crate::operator_hand::HandModel;
use crate::operator_pace::OperatorPace;
use crate::operator_people::{boxes, PeopleReaction};
use crate::operator_start::StartModel;
use crate::shared_control::SharedControl;

#[derive(Debug, Clone, Default)]
pub struct PredictorController {
    pace: OperatorPace,
    hand: HandModel,
    start: StartModel,
    people: PeopleReaction,
    shared: SharedControl,
}

impl PredictorController {
    /// The operator model's speed now, before the newest command's residual.
    fn model(&mut self, tick: &TickContext) -> f64 {
        let t = tick.hw.t_s;
        self.pace.record(t, tick.v_plan_mps);
        let base = self.hand.reference(t, self.pace.pace() * tick.v_plan_mps);
        self.start.on_tick(tick.dwelling, t, true);
        let m = self.start.reference(t, base, tick.v_mps).unwrap_or(base);
        let seen = tick.perception.relative(tick.hw.pose, t);
        self.people.reference(
            t,
            tick.dt_s,
            m,
            boxes(seen.into_iter().map(|(a, l, _)| (a, l))),
        )
    }
}

impl SpeedController for PredictorController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Predictor
    }

    /// The operator says when to leave while their command drives.
    fn operator_speed_mps(&self, command_mps: f64) -> Option<f64> {
        self.shared.follows().then_some(command_mps)
    }

    /// Built with SPID's tracker: the reference is shaped from the plan.
    fn follows_operator(&self) -> bool {
        false
    }

    /// The command drives: tracked as the operator's steps.
    fn tracks_operator_now(&self) -> bool {
        self.shared.follows()
    }

    fn arbitration(&self) -> Option<ward_proto::Arbitration> {
        Some(self.shared.arbitration())
    }

    /// Shared control judges each operator's hand on its own.
    fn on_new_operator(&mut self) {
        self.shared.new_operator();
        self.people.reset();
        self.hand.reset();
    }

    fn on_speed_command(&mut self, cmd: CommandSample) {
        self.pace.on_command(cmd.issued_at_s, cmd.v_mps);
        let going_to = self
            .pace
            .plan_at(cmd.issued_at_s)
            .map(|p| self.pace.pace() * p);
        self.start
            .operator
            .on_command(cmd.issued_at_s, cmd.v_mps, going_to);
        self.people.on_command(cmd.issued_at_s, cmd.v_mps);
        self.hand.on_command(cmd.issued_at_s, cmd.v_mps);
        self.shared.on_command(cmd);
    }

    fn on_tick_start(&mut self, t_s: f64, _out: &mut Outbox) {
        self.shared.on_tick_start(t_s);
    }

    fn reference(&mut self, tick: &TickContext, _out: &mut Outbox) -> f64 {
        let m = self.model(tick);
        self.shared.reference(tick.hw.t_s, m)
    }
}
