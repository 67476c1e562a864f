//! The paper's evaluation indices (eq. 11–13, SPEC §5) over a recorded trace:
//! sample every 0.5 s, |v − v_ref| in cm/s, its mean and standard deviation,
//! and `n_error`, the number of maximal runs of ≥ 2 consecutive samples with
//! |v − v_ref| > 10 cm/s — each split by v_ref below / at or above 30 cm/s.

use serde::Serialize;
use ward_sim_service::TickRecord;

pub const SAMPLE_PERIOD_S: f64 = 0.5;
pub const ERROR_THRESHOLD_CMPS: f64 = 10.0;
pub const LOW_SPEED_CMPS: f64 = 30.0;
/// A control error is a run of at least this many samples over the threshold.
pub const ERROR_MIN_RUN: usize = 2;

#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Stats {
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
    pub samples: usize,
}

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct TrialMetrics {
    pub seed: u64,
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
    pub low_speed: Stats,
    pub high_speed: Stats,
    pub collisions: u32,
    pub goals_reached: u32,
    pub min_clearance_m: f64,
    /// Time within `NEAR_PERSON_M` (0.5 m) of a person's outline, s.
    pub near_person_s: f64,
    pub samples: usize,
    pub distance_m: f64,
    /// The operator's predictive display against the truth (evaluation runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub display: Option<crate::display_error::DisplayError>,
    /// Each logged prediction judged, for pooling over trials.
    #[serde(skip)]
    pub display_errors: Vec<crate::display_error::Judged>,
    /// Who drove (evaluation runs of a controller that shares control).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drivers: Option<crate::drivers::Drivers>,
    /// Of `collisions`, contacts between two robots (each robot counts its own).
    pub robot_collisions: u32,
    /// Smallest gap between two robots' outlines, m (1e6: one robot, or none came near).
    pub min_robot_clearance_m: f64,
    /// A fleet trial: each robot's own figures. The fields above are then the
    /// fleet's: the indices are the mean over robots (so they compare with
    /// one robot's), collisions, goals and distance the totals, clearances the smallest.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub robots: Vec<RobotMetrics>,
}

/// One robot's figures in a fleet trial.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RobotMetrics {
    pub robot: String,
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
    pub collisions: u32,
    pub robot_collisions: u32,
    pub goals_reached: u32,
    pub min_clearance_m: f64,
    pub min_robot_clearance_m: f64,
    pub distance_m: f64,
}

/// The records sampled every 0.5 s. The sample at t = 0 is the trivial
/// standstill; eq. 11 sums i = 1..3600.
fn sampled(trace: &[TickRecord]) -> impl Iterator<Item = &TickRecord> {
    let mut next_t = SAMPLE_PERIOD_S;
    trace.iter().filter(move |r| {
        let take = r.t_s + 1e-9 >= next_t;
        if take {
            next_t += SAMPLE_PERIOD_S;
        }
        take
    })
}

/// One sample: (|v − v_ref| cm/s, v_ref cm/s).
fn sample(r: &TickRecord) -> (f64, f64) {
    ((r.v_mps - r.v_ref_mps).abs() * 100.0, r.v_ref_mps * 100.0)
}

fn samples(trace: &[TickRecord]) -> Vec<(f64, f64)> {
    sampled(trace).map(sample).collect()
}

fn stats<'a>(diffs: impl Iterator<Item = &'a (f64, f64)> + Clone, errors: usize) -> Stats {
    let n = diffs.clone().count();
    if n == 0 {
        return Stats::default();
    }
    let mean = diffs.clone().map(|d| d.0).sum::<f64>() / n as f64;
    let var = diffs.map(|d| (d.0 - mean).powi(2)).sum::<f64>() / n as f64;
    Stats {
        n_error: errors as f64,
        mean_abs_diff: mean,
        std_diff: var.sqrt(),
        samples: n,
    }
}

/// Error runs; each is attributed to the speed class of the sample that starts it.
fn error_runs(s: &[(f64, f64)]) -> (usize, usize) {
    let (mut low, mut high) = (0, 0);
    let mut run = 0usize;
    let mut run_low = false;
    let close = |run: usize, run_low: bool, low: &mut usize, high: &mut usize| {
        if run >= ERROR_MIN_RUN {
            if run_low {
                *low += 1;
            } else {
                *high += 1;
            }
        }
    };
    for &(d, vref) in s {
        if d > ERROR_THRESHOLD_CMPS {
            if run == 0 {
                run_low = vref < LOW_SPEED_CMPS;
            }
            run += 1;
        } else {
            close(run, run_low, &mut low, &mut high);
            run = 0;
        }
    }
    close(run, run_low, &mut low, &mut high);
    (low, high)
}

pub fn trial_metrics(seed: u64, trace: &[TickRecord]) -> TrialMetrics {
    let s = samples(trace);
    let (el, eh) = error_runs(&s);
    let all = stats(s.iter(), el + eh);
    let low = stats(s.iter().filter(|x| x.1 < LOW_SPEED_CMPS), el);
    let high = stats(s.iter().filter(|x| x.1 >= LOW_SPEED_CMPS), eh);
    let last = trace.last().copied();
    let distance_m = trace
        .windows(2)
        .map(|w| ((w[1].x_m - w[0].x_m).powi(2) + (w[1].y_m - w[0].y_m).powi(2)).sqrt())
        .sum();
    TrialMetrics {
        seed,
        n_error: all.n_error,
        mean_abs_diff: all.mean_abs_diff,
        std_diff: all.std_diff,
        low_speed: low,
        high_speed: high,
        collisions: last.map_or(0, |r| r.collisions),
        goals_reached: last.map_or(0, |r| r.goals_reached),
        min_clearance_m: last.map_or(0.0, |r| r.clearance_m),
        near_person_s: last.map_or(0.0, |r| r.near_person_s),
        samples: all.samples,
        distance_m,
        display: None,
        display_errors: Vec::new(),
        drivers: None,
        robot_collisions: last.map_or(0, |r| r.robot_collisions),
        min_robot_clearance_m: last
            .map_or(ward_sim::world::CLEARANCE_NONE_M, |r| r.robot_clearance_m),
        robots: Vec::new(),
    }
}

/// A fleet trial's figures from every robot's trace (`(robot id, trace)`,
/// in the fleet's order): each robot's, and the fleet's (see
/// [`TrialMetrics::robots`]). One robot: exactly [`trial_metrics`].
pub fn fleet_metrics(seed: u64, traces: &[(String, Vec<TickRecord>)]) -> TrialMetrics {
    let per: Vec<TrialMetrics> = traces.iter().map(|(_, t)| trial_metrics(seed, t)).collect();
    let Some(first) = per.first() else {
        return trial_metrics(seed, &[]);
    };
    if per.len() == 1 {
        return first.clone();
    }
    let n = per.len() as f64;
    let avg = |f: &dyn Fn(&TrialMetrics) -> f64| per.iter().map(f).sum::<f64>() / n;
    let avg_stats = |f: &dyn Fn(&TrialMetrics) -> Stats| Stats {
        n_error: avg(&|t| f(t).n_error),
        mean_abs_diff: avg(&|t| f(t).mean_abs_diff),
        std_diff: avg(&|t| f(t).std_diff),
        samples: per.iter().map(|t| f(t).samples).sum(),
    };
    let minf = |f: &dyn Fn(&TrialMetrics) -> f64| per.iter().map(f).fold(f64::INFINITY, f64::min);
    TrialMetrics {
        seed,
        n_error: avg(&|t| t.n_error),
        mean_abs_diff: avg(&|t| t.mean_abs_diff),
        std_diff: avg(&|t| t.std_diff),
        low_speed: avg_stats(&|t| t.low_speed),
        high_speed: avg_stats(&|t| t.high_speed),
        collisions: per.iter().map(|t| t.collisions).sum(),
        goals_reached: per.iter().map(|t| t.goals_reached).sum(),
        min_clearance_m: minf(&|t| t.min_clearance_m),
        near_person_s: avg(&|t| t.near_person_s),
        samples: per.iter().map(|t| t.samples).sum(),
        distance_m: per.iter().map(|t| t.distance_m).sum(),
        display: None,
        display_errors: Vec::new(),
        drivers: None,
        robot_collisions: per.iter().map(|t| t.robot_collisions).sum(),
        min_robot_clearance_m: minf(&|t| t.min_robot_clearance_m),
        robots: traces
            .iter()
            .zip(&per)
            .map(|((id, _), t)| RobotMetrics {
                robot: id.clone(),
                n_error: t.n_error,
                mean_abs_diff: t.mean_abs_diff,
                std_diff: t.std_diff,
                collisions: t.collisions,
                robot_collisions: t.robot_collisions,
                goals_reached: t.goals_reached,
                min_clearance_m: t.min_clearance_m,
                min_robot_clearance_m: t.min_robot_clearance_m,
                distance_m: t.distance_m,
            })
            .collect(),
    }
}

/// The indices of one training episode: the ticks between two goals.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct EpisodeMetrics {
    /// 0 for the first leg (A → B), 1 for the way back, …
    pub episode: u32,
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
    pub duration_s: f64,
}

/// [`trial_metrics`]' indices per episode, the trace cut at every goal
/// (`goals_reached` counts up as the operator arrives). The 0.5 s sampling
/// runs over the whole trace, so the episodes' samples are exactly the trial's.
pub fn episode_metrics(trace: &[TickRecord]) -> Vec<EpisodeMetrics> {
    let mut out = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut ep = trace.first().map_or(0, |r| r.goals_reached);
    let mut t0 = trace.first().map_or(0.0, |r| r.t_s);
    let mut close = |ep: u32, cur: &mut Vec<(f64, f64)>, dur: f64| {
        let (el, eh) = error_runs(cur);
        let st = stats(cur.iter(), el + eh);
        out.push(EpisodeMetrics {
            episode: ep,
            n_error: st.n_error,
            mean_abs_diff: st.mean_abs_diff,
            std_diff: st.std_diff,
            duration_s: dur,
        });
        cur.clear();
    };
    // Episodes are cut at the tick the goal count changes (exact durations);
    // samples follow the trial's 0.5 s grid. The last, unfinished episode is
    // not reported.
    let mut next_t = SAMPLE_PERIOD_S;
    for r in trace {
        if r.goals_reached != ep {
            close(ep, &mut cur, r.t_s - t0);
            ep = r.goals_reached;
            t0 = r.t_s;
        }
        if r.t_s + 1e-9 >= next_t {
            cur.push(sample(r));
            next_t += SAMPLE_PERIOD_S;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(t_s: f64, v: f64, vref: f64) -> TickRecord {
        TickRecord {
            tick: (t_s * 10.0).round() as u64,
            t_s,
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: 0.0,
            v_mps: v,
            v_ref_mps: vref,
            v_plan_mps: vref,
            collisions: 0,
            clearance_m: 1.0,
            near_person_s: 0.0,
            goals_reached: 0,
            robot_collisions: 0,
            robot_clearance_m: 1.0e6,
        }
    }

    #[test]
    fn counts_runs_of_two_or_more_once() {
        // Samples at 0.5 s: diffs (cm/s) 0, 20, 0, 20, 20, 20, 0, 15, 15.
        let diffs = [0.0, 20.0, 0.0, 20.0, 20.0, 20.0, 0.0, 15.0, 15.0];
        let trace: Vec<_> = diffs
            .iter()
            .enumerate()
            .flat_map(|(i, d)| {
                let t0 = 0.5 * (i as f64 + 1.0);
                (0..5).map(move |j| rec(t0 + 0.1 * j as f64, 0.5 + d / 100.0, 0.5))
            })
            .collect();
        let m = trial_metrics(1, &trace);
        assert_eq!(m.samples, 9);
        assert_eq!(
            m.n_error, 2.0,
            "a single-sample excursion is not an error; two runs are"
        );
        assert!((m.mean_abs_diff - 110.0 / 9.0).abs() < 1e-9);
        assert_eq!(m.high_speed.n_error, 2.0);
        assert_eq!(m.low_speed.samples, 0);
    }

    #[test]
    fn episodes_are_cut_at_goals_and_keep_the_trials_samples() {
        // 10 s in episode 0 (all exact), 10 s in episode 1 (diff 20 cm/s), then 2 s of a third.
        let trace: Vec<_> = (1..=220)
            .map(|i| {
                let t = 0.1 * i as f64;
                let mut r = rec(t, 0.5, 0.5);
                r.goals_reached = (t / 10.0 - 1e-9).floor() as u32;
                if r.goals_reached == 1 {
                    r.v_mps = 0.7;
                }
                r
            })
            .collect();
        let eps = episode_metrics(&trace);
        assert_eq!(eps.len(), 2, "the unfinished third episode is not reported");
        assert_eq!(eps[0].episode, 0);
        assert_eq!(eps[0].n_error, 0.0);
        assert_eq!(eps[1].n_error, 1.0);
        assert!((eps[1].mean_abs_diff - 20.0).abs() < 1e-9);
        assert!((eps[0].duration_s - 10.0).abs() < 0.11);
    }

    #[test]
    fn splits_by_reference_speed() {
        let trace: Vec<_> = (1..=40)
            .map(|i| {
                let t = 0.5 * i as f64;
                let vref = if i <= 20 { 0.2 } else { 0.8 };
                rec(t, vref + if i > 30 { 0.15 } else { 0.0 }, vref)
            })
            .collect();
        let m = trial_metrics(1, &trace);
        assert_eq!(m.low_speed.samples, 20);
        assert_eq!(m.high_speed.samples, 20);
        assert_eq!(m.low_speed.n_error, 0.0);
        assert_eq!(m.high_speed.n_error, 1.0);
        assert!((m.high_speed.mean_abs_diff - 7.5).abs() < 1e-9);
    }
}
