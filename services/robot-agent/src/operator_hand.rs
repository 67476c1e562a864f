//! How this operator's hand follows the plan, identified online from the
//! late commands and the robot's own log of its model.
//!
//! A doctor reads the planned speed off the video a reaction time late and
//! moves the slider at their own pace, slower down than a planner brakes or
//! faster; so where the plan falls before a door, their command stays above
//! it for a second. The robot logs its model of this operator (pace times
//! the plan) every tick; every [`FIT_EVERY_S`] it replays the last
//! [`FIT_WINDOW_S`] under each candidate hand (a lag and two ramp rates) and
//! keeps the one whose speeds come closest to the commands, if it beats the
//! plain model. The present is then the model as that hand would follow it.

use std::collections::VecDeque;

use crate::operator_pace::value_at;
use crate::replay::{
    keep_best, mean_error, LateCommands, FIT_EVERY_S, FIT_WINDOW_S, KEEP_S, MIN_SAMPLES, SAMPLE_S,
};

/// Samples where the command and the model both stand still say nothing of the hand, m/s.
const STILL_MPS: f64 = 0.05;
/// For this long after the model last stood still the robot is leaving a
/// standstill, which is the start model's to shape: the hand passes the model
/// through and those samples are not fitted, s.
const DEPARTURE_S: f64 = 8.0;

const LAG_S: [f64; 5] = [0.0, 0.3, 0.6, 0.9, 1.2];
const DOWN_MPS2: [f64; 5] = [0.3, 0.45, 0.6, 0.9, f64::INFINITY];
const UP_MPS2: [f64; 4] = [0.25, 0.4, 0.6, f64::INFINITY];

/// One candidate hand: the model `lag_s` late, ramped at most at these rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hand {
    pub lag_s: f64,
    pub down_mps2: f64,
    pub up_mps2: f64,
}

impl Hand {
    /// The plain model: no lag, no ramps.
    pub const NONE: Hand = Hand {
        lag_s: 0.0,
        down_mps2: f64::INFINITY,
        up_mps2: f64::INFINITY,
    };

    fn ramp(&self, from: f64, to: f64, dt_s: f64) -> f64 {
        if to < from {
            (from - self.down_mps2 * dt_s).max(to)
        } else {
            (from + self.up_mps2 * dt_s).min(to)
        }
    }
}

fn candidates() -> impl Iterator<Item = Hand> {
    LAG_S.into_iter().flat_map(|lag_s| {
        DOWN_MPS2.into_iter().flat_map(move |down_mps2| {
            UP_MPS2.into_iter().map(move |up_mps2| Hand {
                lag_s,
                down_mps2,
                up_mps2,
            })
        })
    })
}

#[derive(Debug, Clone, Default)]
pub struct HandModel {
    /// (robot time, the model's speed) every tick, oldest first.
    log: VecDeque<(f64, f64)>,
    commands: LateCommands,
    hand: Option<Hand>,
    /// Mean |error| of the plain model and of the kept hand at the last fit, m/s.
    pub last_fit: Option<(f64, f64)>,
    last_fit_s: Option<f64>,
    out: Option<(f64, f64)>,
    /// When the model last stood still, s.
    still_s: Option<f64>,
}

impl HandModel {
    /// The hand identified so far, if it predicts this operator better than the plain model.
    pub fn hand(&self) -> Option<Hand> {
        self.hand
    }

    pub fn on_command(&mut self, issued_at_s: f64, v_mps: f64) {
        self.commands.push(issued_at_s, v_mps, KEEP_S);
    }

    /// Forget the operator (another takes over).
    pub fn reset(&mut self) {
        *self = HandModel::default();
    }

    /// This tick's model speed as this operator's hand would follow it, m/s.
    pub fn reference(&mut self, t_s: f64, model_mps: f64) -> f64 {
        if self.log.back().is_some_and(|&(t, _)| t_s < t) {
            // The clock went back (a new world): start over.
            self.reset();
        }
        self.log.push_back((t_s, model_mps));
        while self.log.front().is_some_and(|&(t, _)| t < t_s - KEEP_S) {
            self.log.pop_front();
        }
        if self.last_fit_s.is_none_or(|f| t_s - f >= FIT_EVERY_S) {
            self.last_fit_s = Some(t_s);
            self.fit();
        }
        if model_mps < STILL_MPS {
            self.still_s = Some(t_s);
        }
        let departing = self.still_s.is_some_and(|s| t_s - s < DEPARTURE_S);
        let h = self.hand.filter(|_| !departing).unwrap_or(Hand::NONE);
        let target = value_at(&self.log, t_s - h.lag_s).unwrap_or(model_mps);
        let v = match self.out {
            Some((t_prev, v_prev)) => h.ramp(v_prev, target, (t_s - t_prev).max(0.0)),
            None => target,
        };
        self.out = Some((t_s, v));
        v
    }

    fn fit(&mut self) {
        let Some(newest) = self.commands.newest_s() else {
            return;
        };
        let from = newest - FIT_WINDOW_S;
        let start = self
            .log
            .partition_point(|&(t, _)| t < from - LAG_S[LAG_S.len() - 1]);
        let ticks: Vec<(f64, f64)> = self
            .log
            .range(start..)
            .copied()
            .filter(|&(t, _)| t <= newest)
            .collect();
        let samples = self.commands.samples(from, SAMPLE_S);
        if ticks.len() < 2 || samples.len() < MIN_SAMPLES {
            return;
        }
        // Ticks within DEPARTURE_S of the model standing still.
        let mut still = f64::NEG_INFINITY;
        let departing: Vec<bool> = ticks
            .iter()
            .map(|&(t, m)| {
                if m < STILL_MPS {
                    still = t;
                }
                t - still < DEPARTURE_S
            })
            .collect();
        let score = |h: &Hand| -> f64 {
            let mut lag_i = 0usize;
            let mut v = ticks[0].1;
            let speeds = ticks.iter().enumerate().map(|(i, &(t, m))| {
                if departing[i] {
                    v = m;
                    return (t, v);
                }
                while lag_i < i && ticks[lag_i + 1].0 <= t - h.lag_s + 1e-9 {
                    lag_i += 1;
                }
                let target = if ticks[lag_i].0 <= t - h.lag_s + 1e-9 {
                    ticks[lag_i].1
                } else {
                    m
                };
                let dt = if i == 0 { 0.0 } else { t - ticks[i - 1].0 };
                v = h.ramp(v, target, dt);
                (t, v)
            });
            let counts = |i: usize, asked: f64| {
                let (t, m) = ticks[i];
                t >= from && !departing[i] && !(asked < STILL_MPS && m < STILL_MPS)
            };
            mean_error(speeds, &samples, counts)
        };
        let (kept, fit) = keep_best(score(&Hand::NONE), candidates().map(|h| (score(&h), h)));
        self.hand = kept;
        self.last_fit = Some(fit);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan that steps between 1.0 and 0.5 m/s every 10 s, and an operator
    /// who follows it 0.6 s late at 0.6 m/s² down and 0.4 m/s² up; their
    /// commands arrive `delay_s` late. Returns the model after `secs`.
    fn drive(secs: f64, delay_s: f64, operator: Hand) -> HandModel {
        let plan = |t: f64| if (t % 20.0) < 10.0 { 1.0 } else { 0.5 };
        let mut m = HandModel::default();
        let mut op_v = 1.0;
        let mut sent: VecDeque<(f64, f64)> = VecDeque::new();
        for k in 0..(secs * 10.0) as usize {
            let t = k as f64 * 0.1;
            op_v = operator.ramp(op_v, plan((t - operator.lag_s).max(0.0)), 0.1);
            sent.push_back((t, op_v));
            while sent.front().is_some_and(|&(s, _)| s <= t - delay_s) {
                let (s, v) = sent.pop_front().expect("front");
                m.on_command(s, v);
            }
            m.reference(t, plan(t));
        }
        m
    }

    #[test]
    fn finds_the_operators_lag_and_ramps_from_late_commands() {
        let truth = Hand {
            lag_s: 0.6,
            down_mps2: 0.6,
            up_mps2: 0.4,
        };
        let m = drive(300.0, 30.0, truth);
        assert_eq!(m.hand(), Some(truth), "{:?}", m.last_fit);
        let (base, best) = m.last_fit.expect("fitted");
        assert!(best < 0.05 * base, "{base} -> {best}");
    }

    #[test]
    fn an_operator_on_the_plan_keeps_the_plain_model() {
        let m = drive(300.0, 30.0, Hand::NONE);
        assert_eq!(m.hand(), None, "{:?}", m.last_fit);
    }

    #[test]
    fn the_present_follows_the_plan_as_that_hand_would() {
        let hand = Hand {
            lag_s: 0.6,
            down_mps2: 0.6,
            up_mps2: 0.4,
        };
        // Up to 289.9 s the plan is 1.0 m/s; at 290 s it falls to 0.5 m/s.
        let mut m = drive(290.0, 30.0, hand);
        let at = |m: &mut HandModel, t: f64| m.reference(t, if t < 290.0 { 1.0 } else { 0.5 });
        for k in 0..=5 {
            let v = at(&mut m, 290.0 + 0.1 * f64::from(k));
            assert!((v - 1.0).abs() < 1e-9, "still 1.0 at +{k} ticks: {v}");
        }
        let mut v = 1.0;
        for k in 6..=20 {
            v = at(&mut m, 290.0 + 0.1 * f64::from(k));
        }
        assert!((v - 0.5).abs() < 1e-9, "{v}");
    }
}
