//! How this operator slows for people: a [`Reaction`] to the bodies the
//! camera sees ahead. A doctor watching the video slows the robot to a
//! walking pace while someone is close ahead, within some distance ahead
//! and some distance aside, a reaction time after seeing them; each
//! operator has their own box and pace. The robot logs, every tick, which
//! of the candidate boxes hold a body ([`boxes`]), and the fit picks the box,
//! the pace and the lag that predict this operator's late commands best.

use crate::reaction::{Candidate, Reaction};

/// The boxes tried, ahead × aside, m.
const AHEAD_M: [f64; 5] = [2.0, 3.0, 4.0, 5.0, 6.0];
const LATERAL_M: [f64; 5] = [0.8, 1.1, 1.3, 1.6, 2.0];
const SLOW_MPS: [f64; 4] = [0.2, 0.3, 0.4, 0.5];
const LAG_S: [f64; 3] = [0.3, 0.6, 0.9];

/// One candidate: slow to `slow_mps` while a body was within `ahead_m` ahead
/// and `lateral_m` aside `lag_s` ago.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeopleBox {
    pub ahead_m: f64,
    pub lateral_m: f64,
    pub slow_mps: f64,
    pub lag_s: f64,
    /// The box's bit in [`boxes`].
    bit: u32,
}

impl Candidate for PeopleBox {
    /// The boxes a body is in, one bit each ([`boxes`]).
    type Seen = u32;

    fn lag_s(&self) -> f64 {
        self.lag_s
    }

    fn limit_mps(&self, seen: u32) -> Option<f64> {
        (seen & self.bit != 0).then_some(self.slow_mps)
    }

    fn all() -> Vec<Self> {
        let mut out = Vec::new();
        for (i, &ahead_m) in AHEAD_M.iter().enumerate() {
            for (j, &lateral_m) in LATERAL_M.iter().enumerate() {
                for slow_mps in SLOW_MPS {
                    for lag_s in LAG_S {
                        out.push(PeopleBox {
                            ahead_m,
                            lateral_m,
                            slow_mps,
                            lag_s,
                            bit: 1 << (i * LATERAL_M.len() + j),
                        });
                    }
                }
            }
        }
        out
    }
}

/// How this operator slows for people.
pub type PeopleReaction = Reaction<PeopleBox>;

/// Which of the boxes hold one of `bodies` (ahead, aside), m: one bit each.
pub fn boxes(bodies: impl Iterator<Item = (f64, f64)>) -> u32 {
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    /// A corridor at 1 m/s where a person stands 3 m ahead, 0.5 m aside, for
    /// 6 s of every 20; the operator slows to 0.3 m/s for them 0.6 s after
    /// seeing them. Returns the identified reaction after `secs`.
    fn drive(secs: f64, delay_s: f64, reacts: bool) -> PeopleReaction {
        let truth = PeopleBox::all()
            .into_iter()
            .find(|r| (r.ahead_m, r.lateral_m, r.slow_mps, r.lag_s) == (4.0, 1.3, 0.3, 0.6))
            .expect("a candidate");
        let mut p = PeopleReaction::default();
        let mut op = crate::reaction::test_hand(1.0);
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
            sent.push_back((t, op(1.0, slowed, 0.1)));
            while sent.front().is_some_and(|&(s, _)| s <= t - delay_s) {
                let (s, v) = sent.pop_front().expect("front");
                p.on_command(s, v);
            }
            p.reference(t, 0.1, 1.0, boxes(bodies.into_iter()));
        }
        p
    }

    #[test]
    fn finds_the_operators_box_and_pace_from_late_commands() {
        let p = drive(240.0, 30.0, true);
        let r = p.chosen().expect("a reaction identified");
        assert_eq!(r.slow_mps, 0.3, "{r:?}");
        assert!(r.ahead_m > 3.0 && r.ahead_m < 7.0, "{r:?}");
        assert!(r.lateral_m > 0.5 && r.lateral_m < 2.2, "{r:?}");
        let (base, best) = p.last_fit.expect("fitted");
        assert!(best < 0.2 * base, "{base} → {best}");
    }

    #[test]
    fn an_operator_who_ignores_people_gets_no_reaction() {
        let p = drive(240.0, 30.0, false);
        assert_eq!(p.chosen(), None, "{:?}", p.last_fit);
    }

    #[test]
    fn the_present_is_slowed_for_the_person_in_front_now() {
        let mut p = drive(240.0, 30.0, true);
        // Nobody ahead: the model's speed.
        let free = p.reference(240.0, 0.1, 1.0, boxes([(7.0, 0.0)].into_iter()));
        assert!((free - 1.0).abs() < 1e-9, "{free}");
        // Someone 2 m ahead from now on: down to 0.3 m/s after the lag, at the hand's ramp.
        let mut v = 1.0;
        for k in 1..=40 {
            v = p.reference(
                240.0 + 0.1 * f64::from(k),
                0.1,
                1.0,
                boxes([(2.0, 0.2)].into_iter()),
            );
        }
        assert!((v - 0.3).abs() < 1e-9, "{v}");
    }
}
