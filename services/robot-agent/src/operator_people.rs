//! How this operator slows for people, identified online from the late
//! commands and the robot's own log of what its camera showed.
//!
//! A doctor watching the video slows the robot to a walking pace while
//! someone is close ahead: within some distance ahead and some distance
//! aside, seen a human reaction time earlier, with the hand ramping down
//! and back up. Each operator has their own box and pace. The robot logs,
//! every tick, its own model of the operator (pace on the plan, departures)
//! and the bodies its camera sees ahead; once the late commands of a stretch
//! have arrived it replays that stretch under each candidate reaction and
//! keeps the one that predicts the commands best, or none if none beats
//! the model alone. The present is then driven with the kept reaction
//! applied to what the camera sees now: the command that will arrive 30 s
//! from now is predicted from the person in front of the robot today.

use std::collections::VecDeque;

use crate::replay::{mean_error, LateCommands};

/// How long the log and the commands are kept, s: the fit's window plus the longest delay.
const KEEP_S: f64 = FIT_WINDOW_S + 60.0;
/// The stretch each fit replays, s.
pub const FIT_WINDOW_S: f64 = 120.0;
/// A fit every this often, s.
pub const FIT_EVERY_S: f64 = 20.0;
/// Commands are compared every this often, s (the metric's own period).
const SAMPLE_S: f64 = 0.5;
/// Fewer samples than this in the window: no reaction is kept.
const MIN_SAMPLES: usize = 40;
/// A reaction is kept only if it lowers the mean error by this fraction.
const MIN_GAIN: f64 = 0.02;
/// How fast the hand ramps down for a person and back up, m/s² (a slider's pace;
/// the rise never lags the operator model's own rise).
const RAMP_DOWN_MPS2: f64 = 0.6;
const RAMP_UP_MPS2: f64 = 0.4;

/// The boxes tried, ahead × aside, m.
const AHEAD_M: [f64; 5] = [2.0, 3.0, 4.0, 5.0, 6.0];
const LATERAL_M: [f64; 5] = [0.8, 1.1, 1.3, 1.6, 2.0];
const SLOW_MPS: [f64; 4] = [0.2, 0.3, 0.4, 0.5];
const LAG_S: [f64; 3] = [0.3, 0.6, 0.9];

/// One candidate reaction: slow to `slow_mps` while a body was within
/// `ahead_m` ahead and `lateral_m` aside `lag_s` ago.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reaction {
    pub ahead_m: f64,
    pub lateral_m: f64,
    pub slow_mps: f64,
    pub lag_s: f64,
    /// The box's bit in a logged tick's [`Logged::boxes`].
    bit: u32,
}

/// Every candidate, a grid over the range of human drivers.
fn candidates() -> impl Iterator<Item = Reaction> {
    (0..AHEAD_M.len()).flat_map(|i| {
        (0..LATERAL_M.len()).flat_map(move |j| {
            SLOW_MPS.into_iter().flat_map(move |slow_mps| {
                LAG_S.into_iter().map(move |lag_s| Reaction {
                    ahead_m: AHEAD_M[i],
                    lateral_m: LATERAL_M[j],
                    slow_mps,
                    lag_s,
                    bit: 1 << (i * LATERAL_M.len() + j),
                })
            })
        })
    })
}

/// Which of the boxes hold one of `bodies` (ahead, |aside|): one bit each.
fn boxes(bodies: impl Iterator<Item = (f64, f64)>) -> u32 {
    let mut bits = 0;
    for (a, l) in bodies {
        for (i, &ahead) in AHEAD_M.iter().enumerate() {
            for (j, &lateral) in LATERAL_M.iter().enumerate() {
                if a > 0.0 && a < ahead && l.abs() < lateral {
                    bits |= 1 << (i * LATERAL_M.len() + j);
                }
            }
        }
    }
    bits
}

/// One logged tick.
#[derive(Debug, Clone, Copy)]
struct Logged {
    t_s: f64,
    model_mps: f64,
    /// The boxes a body was in ([`boxes`]).
    boxes: u32,
}

/// The hand's cap for a person: it ramps down from the speed it caps to the
/// slow pace while someone is in the box, and back up once nobody is, never
/// lagging the model's own rise. The speed is the model under the cap, so
/// with nobody about it is the model exactly.
#[derive(Debug, Clone, Copy)]
struct Hand {
    cap_mps: f64,
    model_prev_mps: f64,
}

impl Default for Hand {
    fn default() -> Self {
        Hand {
            cap_mps: f64::INFINITY,
            model_prev_mps: 0.0,
        }
    }
}

impl Hand {
    fn step(&mut self, model_mps: f64, slowed: Option<f64>, dt_s: f64) -> f64 {
        let rise = (model_mps - self.model_prev_mps).max(0.0);
        self.model_prev_mps = model_mps;
        self.cap_mps = match slowed {
            Some(slow) => (self.cap_mps.min(model_mps) - RAMP_DOWN_MPS2 * dt_s).max(slow),
            None if self.cap_mps >= model_mps => f64::INFINITY,
            None => self.cap_mps + (RAMP_UP_MPS2 * dt_s).max(rise),
        };
        model_mps.min(self.cap_mps)
    }
}

#[derive(Debug, Clone, Default)]
pub struct PeopleReaction {
    log: VecDeque<Logged>,
    commands: LateCommands,
    reaction: Option<Reaction>,
    /// Mean |error| of the model alone and with the kept reaction, at the last fit, m/s.
    pub last_fit: Option<(f64, f64)>,
    last_fit_s: Option<f64>,
    hand: Hand,
}

impl PeopleReaction {
    /// The reaction identified so far, if one predicts this operator better than none.
    pub fn reaction(&self) -> Option<Reaction> {
        self.reaction
    }

    /// The cap the hand holds now for people (infinite: none), m/s.
    pub fn cap_mps(&self) -> f64 {
        self.hand.cap_mps
    }

    pub fn on_command(&mut self, issued_at_s: f64, v_mps: f64) {
        self.commands.push(issued_at_s, v_mps, KEEP_S);
    }

    /// Forget the operator (another takes over).
    pub fn reset(&mut self) {
        *self = PeopleReaction::default();
    }

    /// This tick: the operator model's speed and the bodies ahead as
    /// `(ahead, aside)` m. Returns the speed with this operator's reaction
    /// to them, and refits every [`FIT_EVERY_S`].
    pub fn reference(
        &mut self,
        t_s: f64,
        dt_s: f64,
        model_mps: f64,
        bodies: impl Iterator<Item = (f64, f64)>,
    ) -> f64 {
        self.log.push_back(Logged {
            t_s,
            model_mps,
            boxes: boxes(bodies),
        });
        while self.log.front().is_some_and(|l| l.t_s < t_s - KEEP_S) {
            self.log.pop_front();
        }
        if self.last_fit_s.is_none_or(|f| t_s - f >= FIT_EVERY_S) {
            self.last_fit_s = Some(t_s);
            self.fit();
        }
        let slowed = self.reaction.and_then(|r| {
            let seen = self.log_at(t_s - r.lag_s)?;
            (seen.boxes & r.bit != 0).then_some(r.slow_mps)
        });
        self.hand.step(model_mps, slowed, dt_s.max(0.0))
    }

    fn log_at(&self, t_s: f64) -> Option<&Logged> {
        let i = self.log.partition_point(|l| l.t_s <= t_s);
        self.log.get(i.checked_sub(1)?)
    }

    /// Replays the window under each candidate; keeps the best if it clearly
    /// beats the model alone.
    fn fit(&mut self) {
        let Some(newest) = self.commands.newest_s() else {
            return;
        };
        let from = newest - FIT_WINDOW_S;
        let start = self.log.partition_point(|l| l.t_s < from);
        let ticks: Vec<Logged> = self
            .log
            .range(start..)
            .filter(|l| l.t_s <= newest)
            .copied()
            .collect();
        let samples = self.commands.samples(from, SAMPLE_S);
        if samples.len() < MIN_SAMPLES || ticks.len() < 2 {
            return;
        }
        let score = |r: Option<&Reaction>| -> f64 {
            let mut hand = Hand {
                model_prev_mps: ticks[0].model_mps,
                ..Hand::default()
            };
            let mut lag_i = 0usize;
            let speeds = ticks.iter().enumerate().map(|(i, l)| {
                let slowed = r.and_then(|r| {
                    while lag_i < i && ticks[lag_i + 1].t_s <= l.t_s - r.lag_s {
                        lag_i += 1;
                    }
                    let seen = ticks[lag_i];
                    (seen.t_s <= l.t_s - r.lag_s + 1e-9 && seen.boxes & r.bit != 0)
                        .then_some(r.slow_mps)
                });
                let dt = if i == 0 {
                    0.0
                } else {
                    l.t_s - ticks[i - 1].t_s
                };
                (l.t_s, hand.step(l.model_mps, slowed, dt))
            });
            mean_error(speeds, &samples, |_, _| true)
        };
        let base = score(None);
        let best = candidates()
            .map(|r| (score(Some(&r)), r))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        self.reaction = best
            .filter(|(e, _)| *e < base * (1.0 - MIN_GAIN))
            .map(|b| b.1);
        self.last_fit = Some((base, best.map_or(base, |b| b.0)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A corridor at 1 m/s where a person stands 3 m ahead, 0.5 m aside, for
    /// 6 s of every 20; the operator slows to 0.3 m/s for them 0.6 s after
    /// seeing them. Returns the identified reaction after `secs`.
    fn drive(secs: f64, delay_s: f64, reacts: bool) -> PeopleReaction {
        let truth = candidates()
            .find(|r| (r.ahead_m, r.lateral_m, r.slow_mps, r.lag_s) == (4.0, 1.3, 0.3, 0.6))
            .expect("a candidate");
        let mut p = PeopleReaction::default();
        let mut op = Hand {
            model_prev_mps: 1.0,
            ..Hand::default()
        };
        let mut seen_log: VecDeque<(f64, Vec<(f64, f64)>)> = VecDeque::new();
        let mut sent: VecDeque<(f64, f64)> = VecDeque::new();
        for k in 0..(secs * 10.0) as usize {
            let t = k as f64 * 0.1;
            let phase = t % 20.0;
            let bodies = if (10.0..16.0).contains(&phase) {
                vec![(3.0, 0.5)]
            } else {
                vec![(7.0, 0.3), (3.0, 2.2)]
            };
            seen_log.push_back((t, bodies.clone()));
            let lagged = seen_log
                .iter()
                .rev()
                .find(|(s, _)| *s <= t - truth.lag_s + 1e-9)
                .map(|(_, b)| b.clone())
                .unwrap_or_default();
            let slowed =
                (reacts && boxes(lagged.into_iter()) & truth.bit != 0).then_some(truth.slow_mps);
            sent.push_back((t, op.step(1.0, slowed, 0.1)));
            while sent.front().is_some_and(|&(s, _)| s <= t - delay_s) {
                let (s, v) = sent.pop_front().expect("front");
                p.on_command(s, v);
            }
            p.reference(t, 0.1, 1.0, bodies.into_iter());
        }
        p
    }

    #[test]
    fn finds_the_operators_box_and_pace_from_late_commands() {
        let p = drive(240.0, 30.0, true);
        let r = p.reaction().expect("a reaction identified");
        assert_eq!(r.slow_mps, 0.3, "{r:?}");
        assert!(r.ahead_m > 3.0 && r.ahead_m < 7.0, "{r:?}");
        assert!(r.lateral_m > 0.5 && r.lateral_m < 2.2, "{r:?}");
        let (base, best) = p.last_fit.expect("fitted");
        assert!(best < 0.2 * base, "{base} → {best}");
    }

    #[test]
    fn an_operator_who_ignores_people_gets_no_reaction() {
        let p = drive(240.0, 30.0, false);
        assert_eq!(p.reaction(), None, "{:?}", p.last_fit);
    }

    #[test]
    fn the_present_is_slowed_for_the_person_in_front_now() {
        let mut p = drive(240.0, 30.0, true);
        // Nobody ahead: the model's speed.
        let free = p.reference(240.0, 0.1, 1.0, [(7.0, 0.0)].into_iter());
        assert!((free - 1.0).abs() < 1e-9, "{free}");
        // Someone 2 m ahead from now on: down to 0.3 m/s after the lag, at the hand's ramp.
        let mut v = 1.0;
        for k in 1..=40 {
            v = p.reference(
                240.0 + 0.1 * f64::from(k),
                0.1,
                1.0,
                [(2.0, 0.2)].into_iter(),
            );
        }
        assert!((v - 0.3).abs() < 1e-9, "{v}");
    }
}
