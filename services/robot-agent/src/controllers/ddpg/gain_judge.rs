//! Whether the policy's gain earns its place, judged from this operator's
//! own late commands.
//!
//! The policy's gain scales a base that is already the identified operator
//! model (gain 1: `predictor`'s reference). A policy trained in a few dozen
//! episodes on other worlds can be worse than that base for this operator,
//! and the robot can measure it the way shared control measures the late
//! command ([`crate::shared_control`]): it logs both references every tick,
//! the policy's and the base's, and over the last [`JUDGE_WINDOW_S`] of issue
//! time counts how often each missed what the operator asked by more than
//! the metric's 10 cm/s. The policy drives unless the base missed clearly
//! less often ([`HYSTERESIS`]); until there are [`JUDGE_MIN_SAMPLES`], the
//! policy drives. Only outside training: exploring, the policy always
//! drives (it is what is being learnt).

use std::collections::VecDeque;

use ward_proto::CommandSample;

use crate::operator_pace::value_at;
use crate::replay::{LateCommands, KEEP_S};
use crate::shared_control::{
    ERROR_MPS, HYSTERESIS, JUDGE_EVERY_S, JUDGE_MIN_SAMPLES, JUDGE_SAMPLE_S, JUDGE_WINDOW_S,
};

/// The last judgement: the share of samples each reference missed by more
/// than [`ERROR_MPS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainJudgement {
    pub policy_miss: f64,
    pub base_miss: f64,
    pub samples: usize,
}

#[derive(Debug, Clone)]
pub struct GainJudge {
    /// (robot time, the policy's reference) per tick, oldest first.
    policy: VecDeque<(f64, f64)>,
    /// (robot time, the base's reference) per tick.
    base: VecDeque<(f64, f64)>,
    /// Commands received, by issue time.
    commands: LateCommands,
    policy_drives: bool,
    next_judge_s: f64,
    judged: Option<GainJudgement>,
}

impl Default for GainJudge {
    fn default() -> Self {
        GainJudge {
            policy: VecDeque::new(),
            base: VecDeque::new(),
            commands: LateCommands::default(),
            policy_drives: true,
            next_judge_s: 0.0,
            judged: None,
        }
    }
}

impl GainJudge {
    /// The policy's gain drives now (else the base, gain 1).
    pub fn policy_drives(&self) -> bool {
        self.policy_drives
    }

    /// The last judgement (none: no history yet).
    pub fn judgement(&self) -> Option<GainJudgement> {
        self.judged
    }

    /// As telemetry reports it.
    pub fn report(&self) -> ward_proto::LearnedGain {
        let j = self.judged.filter(|j| j.samples >= JUDGE_MIN_SAMPLES);
        ward_proto::LearnedGain {
            gain_drives: self.policy_drives,
            gain_miss: j.map(|j| j.policy_miss),
            base_miss: j.map(|j| j.base_miss),
        }
    }

    /// A command received; out-of-order and non-finite ones are dropped.
    pub fn on_command(&mut self, cmd: CommandSample) {
        self.commands.push(cmd.issued_at_s, cmd.v_mps, KEEP_S);
    }

    /// Another operator: their hand is judged afresh (the logs are the robot's own).
    pub fn new_operator(&mut self) {
        self.commands = LateCommands::default();
        self.judged = None;
        self.policy_drives = true;
        self.next_judge_s = 0.0;
    }

    /// This tick's two references; judges again every [`JUDGE_EVERY_S`].
    pub fn record(&mut self, t_s: f64, policy_mps: f64, base_mps: f64) {
        if !(t_s.is_finite() && policy_mps.is_finite() && base_mps.is_finite()) {
            return;
        }
        if self.policy.back().is_some_and(|&(t, _)| t_s < t) {
            // The clock went back (a new world): another timeline.
            *self = GainJudge::default();
        }
        for (log, v) in [(&mut self.policy, policy_mps), (&mut self.base, base_mps)] {
            log.push_back((t_s, v));
            while log.front().is_some_and(|&(t, _)| t < t_s - KEEP_S) {
                log.pop_front();
            }
        }
        if t_s >= self.next_judge_s {
            self.next_judge_s = t_s + JUDGE_EVERY_S;
            self.judged = self.judge();
            if let Some(j) = self.judged.filter(|j| j.samples >= JUDGE_MIN_SAMPLES) {
                self.policy_drives = if self.policy_drives {
                    j.policy_miss <= j.base_miss + HYSTERESIS
                } else {
                    j.policy_miss + HYSTERESIS < j.base_miss
                };
            }
        }
    }

    fn judge(&self) -> Option<GainJudgement> {
        let newest = self.commands.newest_s()?;
        let (mut policy, mut base, mut n) = (0usize, 0usize, 0usize);
        let mut s = newest;
        while s >= newest - JUDGE_WINDOW_S {
            if let (Some(truth), Some(p), Some(b)) = (
                self.commands.at(s),
                value_at(&self.policy, s),
                value_at(&self.base, s),
            ) {
                n += 1;
                policy += usize::from((p - truth).abs() > ERROR_MPS);
                base += usize::from((b - truth).abs() > ERROR_MPS);
            }
            s -= JUDGE_SAMPLE_S;
        }
        (n > 0).then(|| GainJudgement {
            policy_miss: policy as f64 / n as f64,
            base_miss: base as f64 / n as f64,
            samples: n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 0.1 s ticks from `t0` over `secs`: the policy and the base say
    /// `policy(t)` and `base(t)`, the operator asks `hand(t)`, received 30 s late.
    fn run(
        j: &mut GainJudge,
        t0: f64,
        secs: u32,
        policy: impl Fn(f64) -> f64,
        base: impl Fn(f64) -> f64,
        hand: impl Fn(f64) -> f64,
    ) {
        for k in 0..secs * 10 {
            let t = t0 + f64::from(k) * 0.1;
            if t >= 30.0 {
                let issued = t - 30.0;
                j.on_command(CommandSample {
                    issued_at_s: issued,
                    v_mps: hand(issued),
                });
            }
            j.record(t, policy(t), base(t));
        }
    }

    /// An operator who slows to 0.5 m/s for 20 s in every minute.
    fn slowing(t: f64) -> f64 {
        if (t / 20.0) as u32 % 3 == 0 {
            0.5
        } else {
            0.8
        }
    }

    #[test]
    fn the_base_takes_over_from_a_gain_that_misses_more_and_hands_back_when_it_does_not() {
        let mut j = GainJudge::default();
        assert!(
            j.policy_drives(),
            "the policy drives before anything is judged"
        );
        // The policy asks 0.5 m/s, the base 0.8, the operator 0.8: the base wins.
        run(&mut j, 0.0, 200, |_| 0.5, |_| 0.8, |_| 0.8);
        let g = j.judgement().expect("judged");
        assert!(g.samples >= JUDGE_MIN_SAMPLES, "{g:?}");
        assert_eq!((g.policy_miss, g.base_miss), (1.0, 0.0));
        assert!(!j.policy_drives());
        // The operator now slows at times and the policy slows with them: it drives again.
        run(&mut j, 200.0, 300, slowing, |_| 0.8, slowing);
        let g = j.judgement().expect("judged");
        assert!(g.policy_miss + HYSTERESIS < g.base_miss, "{g:?}");
        assert!(j.policy_drives());
        // Equal references: a tie keeps whoever drives.
        let mut tie = GainJudge::default();
        run(&mut tie, 0.0, 200, |_| 0.7, |_| 0.7, |_| 0.7);
        assert!(tie.policy_drives());
        // A new operator is judged afresh: the policy drives at first.
        run(&mut tie, 200.0, 200, |_| 0.5, |_| 0.8, |_| 0.8);
        assert!(!tie.policy_drives());
        tie.new_operator();
        assert!(tie.policy_drives() && tie.judgement().is_none());
    }

    #[test]
    fn bad_input_changes_nothing_and_a_new_timeline_starts_afresh() {
        let mut j = GainJudge::default();
        run(&mut j, 0.0, 200, |_| 0.5, |_| 0.8, |_| 0.8);
        let g = j.judgement().expect("judged");
        j.record(f64::NAN, 0.1, 0.2);
        j.record(300.0, f64::INFINITY, 0.2);
        j.on_command(CommandSample {
            issued_at_s: f64::INFINITY,
            v_mps: 0.3,
        });
        j.on_command(CommandSample {
            issued_at_s: 1.0,
            v_mps: 0.3,
        });
        assert_eq!(j.judgement(), Some(g));
        assert!(!j.policy_drives());
        // The clock going back is another world: nothing of this one is judged there.
        j.record(0.0, 0.5, 0.8);
        assert!(j.policy_drives() && j.judgement().is_none());
    }
}
