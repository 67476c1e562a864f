//! [`Reaction`]: how this operator reacts to something the robot senses,
//! identified online from the late commands and the robot's own log.
//!
//! An operator slows for what they see on the video (a person close ahead, a
//! closed door), a human reaction time later, the hand ramping down and back
//! up. Every tick the robot logs its own model of the operator and what it
//! senses (`C::Seen`); every [`FIT_EVERY_S`] it replays the last
//! [`FIT_WINDOW_S`] under each candidate reaction `C` and keeps the one whose
//! speeds come closest to the commands, or none if none beats the model
//! alone. The present is then capped as the kept reaction would cap it for
//! what the robot senses now: the command that arrives 30 s from now is
//! predicted from what is in front of the robot today.

use std::collections::VecDeque;

use crate::replay::{
    keep_best, mean_error, LateCommands, FIT_EVERY_S, FIT_WINDOW_S, KEEP_S, MIN_SAMPLES, SAMPLE_S,
};

/// How fast the hand ramps down for what it reacts to and back up, m/s² (a
/// slider's pace; the rise never lags the operator model's own rise).
const RAMP_DOWN_MPS2: f64 = 0.6;
const RAMP_UP_MPS2: f64 = 0.4;

/// One candidate reaction.
pub trait Candidate: Copy + PartialEq + std::fmt::Debug {
    /// What the robot logs each tick for it.
    type Seen: Copy + std::fmt::Debug;
    /// How long after the robot sensed something the hand reacts, s.
    fn lag_s(&self) -> f64;
    /// The speed this reaction holds the operator to for `seen`, if any, m/s.
    fn limit_mps(&self, seen: Self::Seen) -> Option<f64>;
    /// Every candidate tried: a grid over the range of human drivers.
    fn all() -> Vec<Self>;
}

#[derive(Debug, Clone, Copy)]
struct Logged<S> {
    t_s: f64,
    model_mps: f64,
    seen: S,
}

/// The hand's cap: it ramps down from the speed it caps to the limit while
/// the limit holds, and back up once it does not, never lagging the model's
/// own rise. The speed is the model under the cap, so with nothing to react
/// to it is the model exactly.
#[derive(Debug, Clone, Copy)]
struct Cap {
    cap_mps: f64,
    model_prev_mps: f64,
}

impl Cap {
    fn new(model_mps: f64) -> Self {
        Cap {
            cap_mps: f64::INFINITY,
            model_prev_mps: model_mps,
        }
    }

    fn step(&mut self, model_mps: f64, limit: Option<f64>, dt_s: f64) -> f64 {
        let rise = (model_mps - self.model_prev_mps).max(0.0);
        self.model_prev_mps = model_mps;
        self.cap_mps = match limit {
            Some(l) => (self.cap_mps.min(model_mps) - RAMP_DOWN_MPS2 * dt_s).max(l),
            None if self.cap_mps >= model_mps => f64::INFINITY,
            None => self.cap_mps + (RAMP_UP_MPS2 * dt_s).max(rise),
        };
        model_mps.min(self.cap_mps)
    }
}

#[derive(Debug, Clone)]
pub struct Reaction<C: Candidate> {
    candidates: Vec<C>,
    log: VecDeque<Logged<C::Seen>>,
    commands: LateCommands,
    chosen: Option<C>,
    /// Mean |error| of the model alone and with the kept reaction, at the last fit, m/s.
    pub last_fit: Option<(f64, f64)>,
    last_fit_s: Option<f64>,
    cap: Cap,
}

impl<C: Candidate> Default for Reaction<C> {
    fn default() -> Self {
        Reaction {
            candidates: C::all(),
            log: VecDeque::new(),
            commands: LateCommands::default(),
            chosen: None,
            last_fit: None,
            last_fit_s: None,
            cap: Cap::new(0.0),
        }
    }
}

impl<C: Candidate> Reaction<C> {
    /// The reaction identified so far, if one predicts this operator better than none.
    pub fn chosen(&self) -> Option<C> {
        self.chosen
    }

    /// The cap the hand holds now (infinite: none), m/s.
    pub fn cap_mps(&self) -> f64 {
        self.cap.cap_mps
    }

    pub fn on_command(&mut self, issued_at_s: f64, v_mps: f64) {
        self.commands.push(issued_at_s, v_mps, KEEP_S);
    }

    /// Forget the operator (another takes over).
    pub fn reset(&mut self) {
        *self = Reaction::default();
    }

    /// This tick: the operator model's speed and what the robot senses.
    /// Returns the speed with this operator's reaction, and refits every
    /// [`FIT_EVERY_S`].
    pub fn reference(&mut self, t_s: f64, dt_s: f64, model_mps: f64, seen: C::Seen) -> f64 {
        self.log.push_back(Logged {
            t_s,
            model_mps,
            seen,
        });
        while self.log.front().is_some_and(|l| l.t_s < t_s - KEEP_S) {
            self.log.pop_front();
        }
        if self.last_fit_s.is_none_or(|f| t_s - f >= FIT_EVERY_S) {
            self.last_fit_s = Some(t_s);
            self.fit();
        }
        let limit = self.chosen.and_then(|c| {
            let i = self.log.partition_point(|l| l.t_s <= t_s - c.lag_s());
            c.limit_mps(self.log.get(i.checked_sub(1)?)?.seen)
        });
        self.cap.step(model_mps, limit, dt_s.max(0.0))
    }

    /// Replays the window under each candidate; keeps the best if it clearly
    /// beats the model alone.
    fn fit(&mut self) {
        let Some(newest) = self.commands.newest_s() else {
            return;
        };
        let from = newest - FIT_WINDOW_S;
        let start = self.log.partition_point(|l| l.t_s < from);
        let ticks: Vec<Logged<C::Seen>> = self
            .log
            .range(start..)
            .filter(|l| l.t_s <= newest)
            .copied()
            .collect();
        let samples = self.commands.samples(from, SAMPLE_S);
        if samples.len() < MIN_SAMPLES || ticks.len() < 2 {
            return;
        }
        let score = |c: Option<&C>| -> f64 {
            let mut cap = Cap::new(ticks[0].model_mps);
            let mut lag_i = 0usize;
            let speeds = ticks.iter().enumerate().map(|(i, l)| {
                let limit = c.and_then(|c| {
                    let at = l.t_s - c.lag_s();
                    while lag_i < i && ticks[lag_i + 1].t_s <= at {
                        lag_i += 1;
                    }
                    let seen = ticks[lag_i];
                    if seen.t_s <= at + 1e-9 {
                        c.limit_mps(seen.seen)
                    } else {
                        None
                    }
                });
                let dt = if i == 0 {
                    0.0
                } else {
                    l.t_s - ticks[i - 1].t_s
                };
                (l.t_s, cap.step(l.model_mps, limit, dt))
            });
            mean_error(speeds, &samples, |_, _| true)
        };
        let scored = self.candidates.iter().map(|c| (score(Some(c)), *c));
        let (kept, fit) = keep_best(score(None), scored);
        self.chosen = kept;
        self.last_fit = Some(fit);
    }
}

/// The hand of a test operator: the same cap, for scripting one.
#[cfg(test)]
pub(crate) fn test_hand(model_mps: f64) -> impl FnMut(f64, Option<f64>, f64) -> f64 {
    let mut cap = Cap::new(model_mps);
    move |m, limit, dt| cap.step(m, limit, dt)
}
