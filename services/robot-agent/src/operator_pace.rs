//! This operator's pace on the plan, identified online from the late commands
//! and the robot's own log of the plan.
//!
//! An operator drives a little above or below the planned speed, the same way
//! leg after leg (their personal pace). A command is late, but the robot
//! remembers what the plan asked when it was issued, so the ratio of the two
//! is this operator's pace whatever the delay. Only commands issued in a
//! steady stretch of the plan count: during a rise or a fall the hand lags the
//! plan, and a command far from it (a reaction to a person, a door, a pause)
//! says nothing about the pace. The estimate forgets with a time constant of
//! issue time, so a new operator takes over within a minute or two.

use std::collections::VecDeque;

/// How long the plan is remembered, s: longer than any delay the robot copes with.
pub const PACE_LOG_S: f64 = 120.0;
/// Time constant of the estimate, s of command issue time; until this much has been
/// accepted, the estimate is the running mean of the ratios.
pub const PACE_TAU_S: f64 = 60.0;
/// The plan's own pace (1) counts as this much issue time of evidence, s.
const PACE_PRIOR_S: f64 = 5.0;
/// One command stands for at most this much issue time (a gap is not evidence), s.
const PACE_CMD_MAX_S: f64 = 1.0;
/// Commands issued while the plan is below this say little (the hand is quantised), m/s.
const PACE_MIN_PLAN_MPS: f64 = 0.2;
/// The plan must have held within this for [`PACE_STEADY_S`] either side of the command, m/s.
const PACE_STEADY_TOL_MPS: f64 = 1e-3;
const PACE_STEADY_S: f64 = 1.0;
/// Ratios outside this are reactions, not a pace; the estimate also stays inside it.
pub const PACE_RANGE: [f64; 2] = [0.9, 1.1];

/// The value a per-tick log `(time, value)`, oldest first, held at `t_s`
/// (the last entry at or before it), if the log covers `t_s`.
pub fn value_at(log: &VecDeque<(f64, f64)>, t_s: f64) -> Option<f64> {
    let (first, last) = (log.front()?.0, log.back()?.0);
    if !(first..=last).contains(&t_s) {
        return None;
    }
    let i = log.partition_point(|&(t, _)| t <= t_s);
    log.get(i.checked_sub(1)?).map(|&(_, v)| v)
}

/// Online estimate of the operator's pace (command ÷ plan at issue time).
#[derive(Debug, Clone)]
pub struct OperatorPace {
    /// (robot time, planned speed) of every recorded tick, oldest first.
    log: VecDeque<(f64, f64)>,
    pace: f64,
    /// Issue time of the last accepted command, s.
    last_issued_s: Option<f64>,
    /// Issue time the estimate rests on (prior included), s.
    span_s: f64,
    accepted: u64,
}

impl Default for OperatorPace {
    fn default() -> Self {
        OperatorPace {
            log: VecDeque::new(),
            pace: 1.0,
            last_issued_s: None,
            span_s: PACE_PRIOR_S,
            accepted: 0,
        }
    }
}

impl OperatorPace {
    /// The pace to scale the plan by (1 until commands say otherwise).
    pub fn pace(&self) -> f64 {
        self.pace
    }

    /// Commands that moved the estimate.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// The plan the robot tracks at `t_s` (robot clock, the clock commands are stamped in).
    pub fn record(&mut self, t_s: f64, v_plan_mps: f64) {
        if !(t_s.is_finite() && v_plan_mps.is_finite()) {
            return;
        }
        if self.log.back().is_some_and(|&(t, _)| t_s < t) {
            // The clock went back (a new world): what was logged is another timeline.
            self.log.clear();
        }
        self.log.push_back((t_s, v_plan_mps));
        while self.log.front().is_some_and(|&(t, _)| t < t_s - PACE_LOG_S) {
            self.log.pop_front();
        }
    }

    /// A command issued at `issued_at_s` asked for `v_mps`.
    pub fn on_command(&mut self, issued_at_s: f64, v_mps: f64) {
        if !(issued_at_s.is_finite() && v_mps.is_finite()) {
            return;
        }
        let Some(plan) = self.steady_plan_at(issued_at_s) else {
            return;
        };
        if plan < PACE_MIN_PLAN_MPS {
            return;
        }
        let ratio = v_mps / plan;
        let [lo, hi] = PACE_RANGE;
        if !(lo..=hi).contains(&ratio) {
            return;
        }
        // A command stands for the issue time since the previous one (the
        // first for one control tick): a running mean, forgetting after τ.
        let dt = self
            .last_issued_s
            .map_or(0.1, |l| (issued_at_s - l).clamp(0.0, PACE_CMD_MAX_S));
        self.last_issued_s = Some(issued_at_s);
        self.span_s = (self.span_s + dt).min(PACE_TAU_S);
        let w = dt / self.span_s;
        self.pace = (self.pace + w * (ratio - self.pace)).clamp(lo, hi);
        self.accepted += 1;
    }

    /// The plan the robot tracked at `t_s`, if the log covers it.
    pub fn plan_at(&self, t_s: f64) -> Option<f64> {
        value_at(&self.log, t_s)
    }

    /// The plan at `t_s` if it held within tolerance for [`PACE_STEADY_S`] either side
    /// and the log covers that whole window.
    fn steady_plan_at(&self, t_s: f64) -> Option<f64> {
        let (first, last) = (self.log.front()?.0, self.log.back()?.0);
        if t_s - PACE_STEADY_S < first || t_s + PACE_STEADY_S > last {
            return None;
        }
        let mut plan = None;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let from = self.log.partition_point(|&(t, _)| t < t_s - PACE_STEADY_S);
        for &(t, v) in self.log.range(from..) {
            if t > t_s + PACE_STEADY_S {
                break;
            }
            if t <= t_s {
                plan = Some(v);
            }
            lo = lo.min(v);
            hi = hi.max(v);
        }
        (hi - lo <= PACE_STEADY_TOL_MPS).then_some(plan?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan of 0.6 m/s for 60 s, then a fall to 0.3 m/s.
    fn plan(t: f64) -> f64 {
        if t < 60.0 {
            0.6
        } else {
            0.3
        }
    }

    #[test]
    fn late_commands_on_a_steady_plan_give_the_operators_pace() {
        let mut p = OperatorPace::default();
        let delay_s = 30.0;
        for k in 0..1800 {
            let t = f64::from(k) * 0.1;
            p.record(t, plan(t));
            // The command issued `delay_s` ago: 1 % above the plan then.
            let issued = t - delay_s;
            if issued >= 0.0 {
                p.on_command(issued, 1.01 * plan(issued));
            }
        }
        assert!((p.pace() - 1.01).abs() < 1e-3, "pace {}", p.pace());
        // The commands issued within 1 s of the fall were not steady: left out.
        assert!(p.accepted() < 1500 - 15, "accepted {}", p.accepted());
    }

    #[test]
    fn reactions_low_plans_and_unknown_times_leave_it_alone() {
        let mut p = OperatorPace::default();
        for k in 0..600 {
            let t = f64::from(k) * 0.1;
            p.record(t, if t < 30.0 { 0.6 } else { 0.1 });
        }
        p.on_command(10.0, 0.3); // slowed for a person: ratio 0.5
        p.on_command(40.0, 0.11); // the plan is below 0.2 m/s
        p.on_command(200.0, 0.6); // not in the log
        p.on_command(f64::NAN, 0.6);
        p.on_command(10.0, f64::INFINITY);
        assert_eq!((p.pace(), p.accepted()), (1.0, 0));
        // A command in the steady part moves it, within the range.
        p.on_command(10.0, 0.63);
        assert!(p.pace() > 1.0 && p.pace() <= PACE_RANGE[1], "{}", p.pace());
        assert_eq!(p.accepted(), 1);
    }

    #[test]
    fn the_log_stays_bounded_and_a_clock_reset_starts_over() {
        let mut p = OperatorPace::default();
        for k in 0..20_000 {
            p.record(f64::from(k) * 0.1, 0.6);
        }
        assert!(
            p.log.len() <= (PACE_LOG_S / 0.1) as usize + 2,
            "{}",
            p.log.len()
        );
        p.record(0.0, 0.6);
        assert_eq!(p.log.len(), 1);
    }
}
