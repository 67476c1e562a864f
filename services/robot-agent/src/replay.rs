//! What the operator models identified from the late commands share: the
//! commands kept for a fit, sampled as the metric samples them, and the
//! score of a candidate's speeds over a logged stretch against them.

use std::collections::VecDeque;

/// The stretch each fit replays, s.
pub const FIT_WINDOW_S: f64 = 120.0;
/// How long logs and commands are kept, s: the fit's window plus the longest delay.
pub const KEEP_S: f64 = FIT_WINDOW_S + 60.0;
/// A fit every this often, s: what is fitted is a trait of the operator, not
/// of the moment, and each fit replays every candidate.
pub const FIT_EVERY_S: f64 = 20.0;
/// Commands are compared every this often, s (the metric's own period).
pub const SAMPLE_S: f64 = 0.5;
/// Fewer samples than this in the window: nothing is kept.
pub const MIN_SAMPLES: usize = 40;
/// A candidate is kept only if it lowers the mean error by this fraction.
pub const MIN_GAIN: f64 = 0.02;

/// This operator's speed commands by issue time, oldest first.
#[derive(Debug, Clone, Default)]
pub struct LateCommands {
    q: VecDeque<(f64, f64)>,
}

impl LateCommands {
    /// Takes a command issued at `issued_at_s` unless it is not newer than the
    /// newest (or not finite); forgets those issued more than `keep_s` before it.
    pub fn push(&mut self, issued_at_s: f64, v_mps: f64, keep_s: f64) {
        if !(issued_at_s.is_finite() && v_mps.is_finite())
            || self.q.back().is_some_and(|&(t, _)| issued_at_s <= t)
        {
            return;
        }
        self.q.push_back((issued_at_s, v_mps));
        while self
            .q
            .front()
            .is_some_and(|&(t, _)| t < issued_at_s - keep_s)
        {
            self.q.pop_front();
        }
    }

    /// The command in effect at `t_s` (the newest issued by then), while
    /// `t_s` is within the commands kept.
    pub fn at(&self, t_s: f64) -> Option<f64> {
        crate::operator_pace::value_at(&self.q, t_s)
    }

    /// Issue time of the newest command, s.
    pub fn newest_s(&self) -> Option<f64> {
        self.q.back().map(|&(t, _)| t)
    }

    /// `(issue time, asked)` from `from_s` on, at most one per `every_s`.
    pub fn samples(&self, from_s: f64, every_s: f64) -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        let mut next = from_s;
        for &(t, v) in self.q.iter().filter(|c| c.0 >= from_s) {
            if t >= next {
                out.push((t, v));
                next = t + every_s;
            }
        }
        out
    }
}

/// Mean |speed − asked| over `samples` (time order), each compared with the
/// candidate's speed at the last tick at or before it. `ticks` yields the
/// candidate's `(time, speed)` tick by tick in time order; a sample counts
/// only if `counts(tick index, asked)`. Infinite when none counts.
pub fn mean_error(
    ticks: impl Iterator<Item = (f64, f64)>,
    samples: &[(f64, f64)],
    mut counts: impl FnMut(usize, f64) -> bool,
) -> f64 {
    let mut ticks = ticks.enumerate().peekable();
    let (mut k, mut err, mut n) = (0usize, 0.0, 0usize);
    while let Some((i, (t, v))) = ticks.next() {
        let until = ticks
            .peek()
            .map_or(f64::INFINITY, |(_, (t_next, _))| *t_next);
        while k < samples.len() && samples[k].0 < until {
            let (ts, asked) = samples[k];
            if ts >= t && counts(i, asked) {
                err += (v - asked).abs();
                n += 1;
            }
            k += 1;
        }
    }
    if n == 0 {
        f64::INFINITY
    } else {
        err / n as f64
    }
}

/// The best of `scored` (error, candidate) if it beats `base_err` by
/// [`MIN_GAIN`], and `(base_err, best error)` for the record.
pub fn keep_best<C>(
    base_err: f64,
    scored: impl Iterator<Item = (f64, C)>,
) -> (Option<C>, (f64, f64)) {
    let best = scored.min_by(|a, b| a.0.total_cmp(&b.0));
    let best_err = best.as_ref().map_or(base_err, |b| b.0);
    let kept = best
        .filter(|(e, _)| *e < base_err * (1.0 - MIN_GAIN))
        .map(|b| b.1);
    (kept, (base_err, best_err))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_and_scores() {
        let mut c = LateCommands::default();
        for k in 0..50 {
            c.push(f64::from(k) * 0.1, 1.0, 3.0);
        }
        c.push(1.0, 9.0, 3.0);
        c.push(f64::NAN, 1.0, 3.0);
        assert_eq!(c.newest_s(), Some(4.9));
        let s = c.samples(2.0, 0.5);
        assert_eq!(s.len(), 6, "{s:?}");
        assert!((s[0].0 - 2.0).abs() < 1e-9 && s.iter().all(|&(_, v)| v == 1.0));
        // A candidate 0.2 m/s off everywhere scores 0.2; one on the mark 0.
        let ticks = || (0..50).map(|k| (f64::from(k) * 0.1, 1.2));
        assert!((mean_error(ticks(), &s, |_, _| true) - 0.2).abs() < 1e-9);
        let exact = (0..50).map(|k| (f64::from(k) * 0.1, 1.0));
        assert_eq!(mean_error(exact, &s, |_, _| true), 0.0);
        assert_eq!(mean_error(ticks(), &s, |_, _| false), f64::INFINITY);
    }
}
