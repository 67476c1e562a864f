//! Shared control across the delay: who drives, the operator's newest
//! command or the controller's own model, judged online from this
//! operator's own commands at the delay the link has now.
//!
//! A command issued d seconds ago is what the operator wanted then. Whether
//! it beats the model as a guess of what they want now depends on the delay
//! and on the operator: a hand that follows people and doors the robot
//! cannot see stays closer to its own value of d seconds ago than to any
//! plan when d is small, and drifts away from it as d grows. The robot can
//! measure that. It logs the reference its model gave at every tick and
//! keeps the commands it received, so over the last [`JUDGE_WINDOW_S`] of
//! issue time it knows, sample by sample, what the operator asked (the
//! truth), what the model said then, and what following the command d
//! seconds older would have given. A third candidate is the model corrected
//! by the newest command's residual, as a Smith predictor closes its loop
//! through the delayed measurement: the model now, plus how far the
//! operator's command stood from the model when it was issued. It keeps the
//! model's timing (a ramp the model starts, it starts now) and the hand's
//! level (where the operator really was). The candidate that more often came
//! within the metric's 10 cm/s ([`ERROR_MPS`]) drives; until there is enough
//! history, the newest command drives when it arrived at most
//! [`FRESH_GO_S`] late. (Share of samples, not the metric's own error runs:
//! two minutes hold too few runs to judge by.)
//!
//! A controller that hands over to the operator also lets the operator end
//! a dwell (their go), and tracks with the gains for steps. Two delays are
//! measured, both on the robot's clock (commands are stamped in it, SPEC §4):
//! the uplink delay, how late the newest command was when it arrived, and
//! the newest command's age now. The judgement is made at the age, so a
//! link gone silent (an outage) counts as late. Without enough history, and
//! whatever the judgement, only the uplink delay decides whether a command
//! may drive: a dashboard user sets a speed and holds it, so a held setpoint
//! ages while the link stays fast. A command that arrived more than
//! [`MAX_FOLLOW_DELAY_S`] late never drives. A new operator (another name on
//! the commands) starts a new judgement: it is this operator's hand that is
//! judged.

use std::collections::VecDeque;

use ward_proto::CommandSample;

/// Until the judgement has [`JUDGE_MIN_SAMPLES`]: the newest command drives
/// when it arrived at most this late, s. Between the delays where following
/// beats the model on the busy ward (0.5 s) and where it does not (1 s).
pub const FRESH_GO_S: f64 = 0.75;
/// A command that arrived later than this never drives, nor corrects the
/// model, whatever the judgement says of the hand's past, s.
pub const MAX_FOLLOW_DELAY_S: f64 = 5.0;
/// Issue time judged over, s.
pub const JUDGE_WINDOW_S: f64 = 120.0;
/// The judgement's sampling period, s (the metrics' own).
pub const JUDGE_SAMPLE_S: f64 = 0.5;
/// Samples needed before the judgement is trusted over [`FRESH_GO_S`].
pub const JUDGE_MIN_SAMPLES: usize = 40;
/// The judgement is redone this often, s of robot time.
pub const JUDGE_EVERY_S: f64 = 1.0;
/// A guess further than this from the operator's command is an error, m/s.
pub const ERROR_MPS: f64 = 0.1;
/// What is kept: the window plus the longest delay judged, s.
const KEEP_S: f64 = JUDGE_WINDOW_S + 60.0;

/// The outcome of the last judgement: the share of samples each candidate
/// missed by more than [`ERROR_MPS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judgement {
    /// The delay judged at, s.
    pub delay_s: f64,
    /// Share of samples following the command this late would have missed.
    pub follow_miss: f64,
    /// Share of samples the model missed.
    pub model_miss: f64,
    /// Share of samples the model corrected by the late residual missed.
    pub corrected_miss: f64,
    pub samples: usize,
}

impl Judgement {
    fn miss(&self, d: Driver) -> f64 {
        match d {
            Driver::Model => self.model_miss,
            Driver::Command => self.follow_miss,
            Driver::Corrected => self.corrected_miss,
        }
    }
}

/// What drives a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Driver {
    /// The controller's own model of the operator.
    #[default]
    Model,
    /// The operator's newest command, as it is.
    Command,
    /// The model plus the newest command's residual against it.
    Corrected,
}

/// The other candidate must miss less by this share of samples to take over
/// (a near tie does not flip who drives from one second to the next).
pub const HYSTERESIS: f64 = 0.01;

/// The newest commands, the model's log, and who drives.
#[derive(Debug, Clone, Default)]
pub struct SharedControl {
    /// (robot time, the model's reference) per tick, oldest first.
    log: VecDeque<(f64, f64)>,
    /// Commands received, by issue time.
    commands: VecDeque<CommandSample>,
    now_s: Option<f64>,
    /// How late the newest command was at the first tick after it arrived, s.
    uplink_s: Option<f64>,
    /// A command arrived since the last tick.
    arrived: bool,
    driver: Driver,
    next_judge_s: f64,
    judged: Option<Judgement>,
}

impl SharedControl {
    /// A command received (the agent drops stale and out-of-order ones).
    pub fn on_command(&mut self, cmd: CommandSample) {
        if !(cmd.issued_at_s.is_finite() && cmd.v_mps.is_finite()) {
            return;
        }
        if self
            .commands
            .back()
            .is_some_and(|n| cmd.issued_at_s < n.issued_at_s)
        {
            return;
        }
        self.commands.push_back(cmd);
        self.arrived = true;
        while self
            .commands
            .front()
            .is_some_and(|c| c.issued_at_s < cmd.issued_at_s - KEEP_S)
        {
            self.commands.pop_front();
        }
    }

    /// Age of the newest command at `t_s` (none received: none), s.
    pub fn delay_s(&self, t_s: f64) -> Option<f64> {
        self.commands.back().map(|c| (t_s - c.issued_at_s).max(0.0))
    }

    /// How late the newest command was when it arrived, s.
    pub fn uplink_s(&self) -> Option<f64> {
        self.uplink_s
    }

    /// Commands from now on are another operator's: their hand is judged
    /// afresh (the model's log, the robot's own, is kept).
    pub fn new_operator(&mut self) {
        self.commands.clear();
        self.uplink_s = None;
        self.arrived = false;
        self.driver = Driver::Model;
        self.judged = None;
        self.next_judge_s = 0.0;
    }

    /// The newest command drives this tick.
    pub fn follows(&self) -> bool {
        self.driver == Driver::Command
    }

    /// What drives this tick.
    pub fn driver(&self) -> Driver {
        self.driver
    }

    /// The newest command received.
    pub fn newest(&self) -> Option<CommandSample> {
        self.commands.back().copied()
    }

    /// The newest command's speed while it drives, m/s.
    pub fn command_driving(&self) -> Option<f64> {
        self.commands
            .back()
            .filter(|_| self.follows())
            .map(|c| c.v_mps.max(0.0))
    }

    /// Who drives and why, as telemetry reports it.
    pub fn arbitration(&self) -> ward_proto::Arbitration {
        let j = self.judged.filter(|j| j.samples >= JUDGE_MIN_SAMPLES);
        ward_proto::Arbitration {
            operator_drives: self.follows(),
            corrected_drives: self.driver == Driver::Corrected,
            corrected_miss: j.map(|j| j.corrected_miss),
            command_miss: j.map(|j| j.follow_miss),
            model_miss: j.map(|j| j.model_miss),
            learned: None,
        }
    }

    /// The last judgement (none: not enough history yet).
    pub fn judgement(&self) -> Option<Judgement> {
        self.judged
    }

    /// The clock of the coming tick: decides who drives it.
    pub fn on_tick_start(&mut self, t_s: f64) {
        if !t_s.is_finite() {
            return;
        }
        if self.now_s.is_some_and(|n| t_s < n) {
            // The clock went back (a new world): another timeline.
            *self = SharedControl::default();
        }
        self.now_s = Some(t_s);
        let Some(d) = self.delay_s(t_s) else {
            self.driver = Driver::Model;
            return;
        };
        if std::mem::take(&mut self.arrived) {
            self.uplink_s = Some(d);
        }
        let uplink = self.uplink_s.unwrap_or(d);
        if t_s >= self.next_judge_s {
            self.next_judge_s = t_s + JUDGE_EVERY_S;
            self.judged = self.judge(d);
        }
        self.driver = if uplink > MAX_FOLLOW_DELAY_S {
            Driver::Model
        } else {
            match self.judged {
                Some(j) if j.samples >= JUDGE_MIN_SAMPLES => {
                    // The best candidate takes over only by a clear margin.
                    [Driver::Model, Driver::Command, Driver::Corrected]
                        .into_iter()
                        .filter(|&c| j.miss(c) + HYSTERESIS < j.miss(self.driver))
                        .min_by(|&a, &b| j.miss(a).total_cmp(&j.miss(b)))
                        .unwrap_or(self.driver)
                }
                _ if uplink <= FRESH_GO_S => Driver::Command,
                _ => Driver::Model,
            }
        };
    }

    /// The command in effect at `t_s` (the newest issued by then).
    fn command_at(&self, t_s: f64) -> Option<f64> {
        let i = self.commands.partition_point(|c| c.issued_at_s <= t_s);
        self.commands.get(i.checked_sub(1)?).map(|c| c.v_mps)
    }

    /// The model's reference at `t_s` as logged, if the log covers it.
    pub fn model_at(&self, t_s: f64) -> Option<f64> {
        crate::operator_pace::value_at(&self.log, t_s)
    }

    /// Both candidates over the window of issue time, at delay `d_s`.
    fn judge(&self, d_s: f64) -> Option<Judgement> {
        let newest = self.commands.back()?.issued_at_s;
        let (mut follow, mut model, mut corrected, mut n) = (0usize, 0usize, 0usize, 0usize);
        let miss = |guess: f64, truth: f64| usize::from((guess - truth).abs() > ERROR_MPS);
        let mut s = newest;
        while s >= newest - JUDGE_WINDOW_S {
            if let (Some(truth), Some(m), Some(late), Some(m_late)) = (
                self.command_at(s),
                self.model_at(s),
                self.command_at(s - d_s),
                self.model_at(s - d_s),
            ) {
                n += 1;
                follow += miss(late, truth);
                model += miss(m, truth);
                corrected += miss(corrected_mps(m, late, m_late), truth);
            }
            s -= JUDGE_SAMPLE_S;
        }
        (n > 0).then(|| Judgement {
            delay_s: d_s,
            follow_miss: follow as f64 / n as f64,
            model_miss: model as f64 / n as f64,
            corrected_miss: corrected as f64 / n as f64,
            samples: n,
        })
    }

    /// Logs the model's reference `model_mps` at `t_s` and returns what to
    /// drive: the newest command while it drives, the model corrected by its
    /// residual while that drives, else the model.
    pub fn reference(&mut self, t_s: f64, model_mps: f64) -> f64 {
        if t_s.is_finite() && model_mps.is_finite() {
            self.log.push_back((t_s, model_mps));
            while self.log.front().is_some_and(|&(t, _)| t < t_s - KEEP_S) {
                self.log.pop_front();
            }
        }
        match (self.command_driving(), self.residual_driving()) {
            (Some(v), _) => v,
            (None, Some(r)) => (model_mps + r).max(0.0),
            (None, None) => model_mps,
        }
    }

    /// While the corrected model drives: the newest command's residual, how
    /// far it stood from the model when it was issued, m/s.
    pub fn residual_driving(&self) -> Option<f64> {
        let c = self.newest().filter(|_| self.driver == Driver::Corrected)?;
        Some(c.v_mps - self.model_at(c.issued_at_s)?)
    }
}

/// The model now corrected by the residual of a late command: `model_mps`
/// plus how far the command `late_mps` stood from the model `model_then_mps`
/// when it was issued. Never below a standstill.
fn corrected_mps(model_mps: f64, late_mps: f64, model_then_mps: f64) -> f64 {
    (model_mps + late_mps - model_then_mps).max(0.0)
}

#[cfg(test)]
mod tests;
