//! How this operator leaves a standstill, identified online from the late
//! commands: the rate at which their hand rises at a departure, and when it
//! starts to rise against the robot's own departure.
//!
//! A careful operator eases the robot off the mark more gently than the robot
//! can accelerate (the paper's start phases, where its errors emerge). The
//! commands of a departure arrive a delay late, but the robot logged when it
//! departed, so each departure's rise gives a rate that holds for the next
//! ones: from the first command above [`RISE_FROM_MPS`] to the first at
//! [`RISE_TO_FRAC`] of where the hand was going (this operator's pace on the
//! plan at issue time, [`crate::operator_pace`]). Only rises that begin within
//! [`DEPARTURE_MATCH_S`] of one of the robot's departures count: a rise after
//! a stop for a person is a reaction, not a start. Where the timed rise meets
//! zero, against the robot's departure it matched, is the operator's offset:
//! their dwell and the robot's end a little apart (each judges the arrival
//! its own way).
//!
//! Until a departure has been seen, there is no model: the first start of a
//! session is the controller's own.

use std::collections::VecDeque;

/// At or below this a command holds the robot still, m/s.
pub const STOP_MPS: f64 = 0.02;
/// A rise is timed from the first command at or above this, m/s (clear of the hand's dead zone).
pub const RISE_FROM_MPS: f64 = 0.05;
/// ... to the first command at this fraction of where the hand was going.
pub const RISE_TO_FRAC: f64 = 0.75;
/// A rise shorter than this (issue time) is a step, not a ramp: not timed, s.
const RISE_MIN_S: f64 = 0.3;
/// A rise counts as a departure's if it begins this close to one, s.
pub const DEPARTURE_MATCH_S: f64 = 5.0;
/// Departures are remembered this long: longer than any delay the robot copes with, s.
const DEPARTURE_LOG_S: f64 = 120.0;
/// Rates outside this are not a hand easing off the mark, m/s².
pub const START_RATE_RANGE: [f64; 2] = [0.02, 2.0];
/// A rise that falls back this far below its peak was interrupted (a
/// reaction on the way): not timed, m/s.
const RISE_SETBACK_MPS: f64 = 0.02;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Hand {
    /// Holding still.
    Still,
    /// Rising: the first command at or above [`RISE_FROM_MPS`] (issue time,
    /// speed), and the highest command since, m/s.
    Rising(Option<(f64, f64)>, f64),
    /// Driving on; the next rise begins at the next standstill.
    Moving,
}

/// Online estimate of the operator's departure rate and offset (the means over the departures seen).
#[derive(Debug, Clone)]
pub struct OperatorStart {
    departures: VecDeque<f64>,
    hand: Hand,
    last_issued_s: f64,
    sum_rate: f64,
    /// Sum of the operator's rise start minus the robot's departure, s.
    sum_offset_s: f64,
    rises: u64,
}

impl Default for OperatorStart {
    fn default() -> Self {
        OperatorStart {
            departures: VecDeque::new(),
            hand: Hand::Moving,
            last_issued_s: f64::NEG_INFINITY,
            sum_rate: 0.0,
            sum_offset_s: 0.0,
            rises: 0,
        }
    }
}

impl OperatorStart {
    /// The operator's rate off the mark, m/s²; `None` until a departure's rise was timed.
    pub fn rate_mps2(&self) -> Option<f64> {
        (self.rises > 0).then(|| self.sum_rate / self.rises as f64)
    }

    /// When the operator's hand starts to rise, against the robot's departure
    /// (negative: before it), s; `None` until a departure's rise was timed.
    pub fn offset_s(&self) -> Option<f64> {
        (self.rises > 0).then(|| self.sum_offset_s / self.rises as f64)
    }

    /// Departures' rises timed so far.
    pub fn rises(&self) -> u64 {
        self.rises
    }

    /// The robot left a standstill at `t_s` (robot clock).
    pub fn on_departure(&mut self, t_s: f64) {
        if !t_s.is_finite() {
            return;
        }
        if self.departures.back().is_some_and(|&t| t_s < t) {
            // The clock went back (a new world): another timeline.
            self.departures.clear();
            self.hand = Hand::Moving;
            self.last_issued_s = f64::NEG_INFINITY;
        }
        self.departures.push_back(t_s);
        while self
            .departures
            .front()
            .is_some_and(|&t| t < t_s - DEPARTURE_LOG_S)
        {
            self.departures.pop_front();
        }
    }

    /// A command issued at `issued_at_s` asked for `v_mps`; `going_to_mps` is
    /// where the hand was heading then (pace × plan at issue time), if known.
    pub fn on_command(&mut self, issued_at_s: f64, v_mps: f64, going_to_mps: Option<f64>) {
        if !(issued_at_s.is_finite() && v_mps.is_finite()) || issued_at_s < self.last_issued_s {
            // Out of order: the rise is read in issue order only.
            return;
        }
        self.last_issued_s = issued_at_s;
        if v_mps <= STOP_MPS {
            self.hand = Hand::Still;
            return;
        }
        match self.hand {
            Hand::Still => {
                self.hand = Hand::Rising(None, v_mps);
                self.on_rising(issued_at_s, v_mps, going_to_mps);
            }
            Hand::Rising(..) => self.on_rising(issued_at_s, v_mps, going_to_mps),
            Hand::Moving => {}
        }
    }

    fn on_rising(&mut self, t: f64, v: f64, going_to: Option<f64>) {
        let Hand::Rising(from, peak) = self.hand else {
            return;
        };
        if v < peak - RISE_SETBACK_MPS {
            self.hand = Hand::Moving;
            return;
        }
        let peak = peak.max(v);
        self.hand = Hand::Rising(from, peak);
        let Some((t0, v0)) = from else {
            if v >= RISE_FROM_MPS {
                self.hand = Hand::Rising(Some((t, v)), peak);
            }
            return;
        };
        let Some(to) = going_to.filter(|g| g.is_finite() && *g > RISE_FROM_MPS / RISE_TO_FRAC)
        else {
            return;
        };
        if v < RISE_TO_FRAC * to {
            return;
        }
        self.hand = Hand::Moving;
        let dt = t - t0;
        let departure = self
            .departures
            .iter()
            .copied()
            .filter(|&d| (t0 - d).abs() <= DEPARTURE_MATCH_S)
            .min_by(|a, b| (t0 - a).abs().total_cmp(&(t0 - b).abs()));
        let Some(departed_s) = departure.filter(|_| dt >= RISE_MIN_S) else {
            return;
        };
        let rate = (v - v0) / dt;
        let [lo, hi] = START_RATE_RANGE;
        if (lo..=hi).contains(&rate) {
            self.sum_rate += rate;
            let offset = t0 - v0 / rate - departed_s;
            self.sum_offset_s += offset.clamp(-DEPARTURE_MATCH_S, DEPARTURE_MATCH_S);
            self.rises += 1;
        }
    }
}

/// Drives each departure on the operator's rate, once one is known: the
/// estimate, when the robot departed, and the rise in progress.
#[derive(Debug, Clone)]
pub struct StartModel {
    pub operator: OperatorStart,
    was_dwelling: bool,
    /// The departure in progress rises on the model: (when the operator's hand
    /// is expected to start, s; rate, m/s²).
    rise: Option<(f64, f64)>,
}

impl Default for StartModel {
    fn default() -> Self {
        StartModel {
            operator: OperatorStart::default(),
            // A session begins at a standstill: its first driving tick is a departure.
            was_dwelling: true,
            rise: None,
        }
    }
}

impl StartModel {
    /// Every control tick: the robot dwells or drives at `t_s`. A departure
    /// rises on the model if one is known by then and `drive` allows it.
    pub fn on_tick(&mut self, dwelling: bool, t_s: f64, drive: bool) {
        if dwelling {
            self.rise = None;
        } else if self.was_dwelling {
            let o = &self.operator;
            self.rise = o
                .rate_mps2()
                .zip(o.offset_s())
                .filter(|_| drive)
                .map(|(r, off)| (t_s + off, r));
            self.operator.on_departure(t_s);
        }
        self.was_dwelling = dwelling;
    }

    /// Where the operator's hand is expected at `t_s` while the model drives this departure, m/s.
    pub fn expected_at(&self, t_s: f64) -> Option<f64> {
        self.rise.map(|(t0, r)| r * (t_s - t0).max(0.0))
    }

    /// The reference while the model drives this departure (below `base_mps`,
    /// what gain 1 asks): the operator's expected speed, plus as much again as
    /// a robot at `v_mps` lags it (one that left after the operator catches up). `None` once
    /// the rise reaches the base, which ends it for this departure.
    pub fn reference(&mut self, t_s: f64, base_mps: f64, v_mps: f64) -> Option<f64> {
        let v = self.expected_at(t_s)?;
        if v >= base_mps {
            self.rise = None;
            return None;
        }
        let lag = if v_mps.is_finite() {
            (v - v_mps).max(0.0)
        } else {
            0.0
        };
        Some((v + lag).min(base_mps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_known_rate_drives_the_next_departure_until_it_reaches_the_base() {
        let mut m = StartModel::default();
        // The first departure: nothing known yet, the controller drives.
        m.on_tick(false, 0.0, true);
        assert_eq!(m.reference(0.0, 0.4, 0.0), None);
        // The operator's hand starts 0.5 s before the robot moves off.
        m.operator.on_command(-1.0, 0.0, Some(0.4));
        for k in -4..=30 {
            let t = f64::from(k) * 0.1;
            m.operator.on_command(t, hand(t, -0.5, 0.2), Some(0.4));
        }
        let off = m.operator.offset_s().expect("timed");
        assert!((off + 0.5).abs() < 1e-6, "{off}");
        m.on_tick(true, 100.0, true);
        // The next one rises at 0.2 m/s² from 0.5 s before the robot's
        // departure; a robot behind is asked for more.
        m.on_tick(false, 120.0, true);
        let on_track = m.reference(120.5, 0.4, 0.2).expect("model drives");
        assert!((on_track - 0.2).abs() < 1e-6, "{on_track}");
        let behind = m.reference(120.5, 0.4, 0.1).expect("model drives");
        assert!((behind - 0.3).abs() < 1e-6, "{behind}");
        assert_eq!(
            m.reference(121.0, 0.4, 0.0),
            Some(0.4),
            "capped at the base"
        );
        assert_eq!(m.reference(121.5, 0.4, 0.4), None, "reached the base");
        assert_eq!(m.reference(121.6, 0.4, 0.4), None, "and stays ended");
        // Not allowed (exploring): the controller drives.
        m.on_tick(true, 200.0, false);
        m.on_tick(false, 220.0, false);
        assert_eq!(m.expected_at(221.0), None);
    }

    /// An operator departing at `t_dep` who eases off at `rate` to 0.4 m/s.
    fn hand(t: f64, t_dep: f64, rate: f64) -> f64 {
        (rate * (t - t_dep)).clamp(0.0, 0.4)
    }

    #[test]
    fn a_departures_late_rise_gives_the_rate_for_the_next() {
        let mut s = OperatorStart::default();
        let delay_s = 30.0;
        s.on_departure(20.0);
        assert_eq!(s.rate_mps2(), None, "no model before a rise is seen");
        for k in 0..800 {
            let t = f64::from(k) * 0.1;
            let issued = t - delay_s;
            if issued >= 0.0 {
                s.on_command(issued, hand(issued, 20.0, 0.15), Some(0.4));
            }
        }
        let r = s.rate_mps2().expect("timed");
        assert!((r - 0.15).abs() < 0.01, "rate {r}");
        let off = s.offset_s().expect("timed");
        assert!(
            off.abs() < 0.1,
            "the hand rose as the robot departed: {off}"
        );
        assert_eq!(s.rises(), 1);
    }

    #[test]
    fn a_rise_far_from_a_departure_is_a_reaction_and_is_not_timed() {
        let mut s = OperatorStart::default();
        s.on_departure(20.0);
        // Drove off at 20 s at full rate; stopped for a person at 60 s, went on at 70 s.
        for k in 0..1000 {
            let t = f64::from(k) * 0.1;
            let v = if (60.0..70.0).contains(&t) {
                0.0
            } else if t >= 70.0 {
                hand(t, 70.0, 0.5)
            } else {
                hand(t, 20.0, 0.5)
            };
            s.on_command(t, v, Some(0.4));
        }
        assert_eq!(s.rises(), 1, "the departure, not the reaction");
        assert!((s.rate_mps2().expect("timed") - 0.5).abs() < 0.05);
    }

    #[test]
    fn a_rise_interrupted_on_the_way_is_not_timed() {
        let mut s = OperatorStart::default();
        s.on_departure(0.0);
        s.on_command(0.0, 0.0, Some(0.4));
        s.on_command(0.5, 0.1, Some(0.4));
        s.on_command(1.0, 0.2, Some(0.4));
        s.on_command(1.5, 0.1, Some(0.4)); // slowed for someone
        s.on_command(4.0, 0.35, Some(0.4));
        assert_eq!(s.rises(), 0);
    }

    #[test]
    fn steps_unknown_targets_bad_numbers_and_late_arrivals_are_left_out() {
        let mut s = OperatorStart::default();
        s.on_departure(10.0);
        s.on_command(9.9, 0.0, Some(0.4));
        s.on_command(10.0, 0.4, Some(0.4));
        s.on_command(10.1, 0.4, Some(0.4)); // a step: 0.1 s of rise
        s.on_command(f64::NAN, 0.1, Some(0.4));
        s.on_command(11.0, f64::INFINITY, Some(0.4));
        assert_eq!(s.rises(), 0);
        s.on_departure(20.0);
        s.on_command(20.0, 0.0, Some(0.4));
        s.on_command(20.5, 0.1, None);
        s.on_command(21.5, 0.3, None); // where it was going is unknown
        s.on_command(15.0, 0.0, Some(0.4)); // out of order: ignored
        s.on_command(22.0, 0.35, Some(0.4));
        assert_eq!(s.rises(), 1);
        assert!((s.rate_mps2().expect("timed") - 0.25 / 1.5).abs() < 1e-9);
        // A new world (the clock went back) keeps what was learnt of the operator.
        s.on_departure(1.0);
        assert_eq!(s.rises(), 1);
    }
}
