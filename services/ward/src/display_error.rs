//! How far the operator's predictive display is from the truth: each
//! prediction the teleop gateway logged (once a second, for the time it was
//! made) against the simulated robot's true position at that time, beside
//! the same for the pose as last reported (what a display without
//! prediction shows), the reference it must beat.

use serde::Serialize;
use ward_sim_service::TickRecord;
use ward_teleop_gateway::predict::Prediction;

/// The display's error over a run, m, and how far ahead it predicted, s.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct DisplayError {
    pub p50_m: f64,
    pub p95_m: f64,
    pub max_m: f64,
    /// The pose as last reported, against the same truth.
    pub reported_p50_m: f64,
    pub reported_p95_m: f64,
    /// Mean time between the report predicted from and the time predicted for.
    pub mean_ahead_s: f64,
    pub predictions: usize,
}

/// One logged prediction against the truth at its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judged {
    /// The prediction's distance from the truth, m.
    pub predicted_m: f64,
    /// The reported pose's distance from the same truth, m.
    pub reported_m: f64,
    pub ahead_s: f64,
}

/// Each prediction against the truth at its time (the trace's record at or
/// just before it).
pub fn errors(trace: &[TickRecord], predictions: &[Prediction]) -> Vec<Judged> {
    predictions
        .iter()
        .filter_map(|p| {
            let i = trace.partition_point(|r| r.t_s <= p.at_s + 1e-9);
            let r = trace.get(i.checked_sub(1)?)?;
            let off = |q: &ward_proto::Pose2| (q.x_m - r.x_m).hypot(q.y_m - r.y_m);
            Some(Judged {
                predicted_m: off(&p.pose),
                reported_m: off(&p.reported_pose),
                ahead_s: p.ahead_s,
            })
        })
        .collect()
}

/// Nearest-rank percentile of sorted `xs`, `q` in (0, 1].
fn percentile(xs: &[f64], q: f64) -> f64 {
    let k = ((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len());
    xs[k - 1]
}

impl DisplayError {
    /// Over every judged prediction; none without any.
    pub fn of<'a>(judged: impl IntoIterator<Item = &'a Judged>) -> Option<Self> {
        let judged: Vec<&Judged> = judged.into_iter().collect();
        if judged.is_empty() {
            return None;
        }
        let sorted = |f: fn(&Judged) -> f64| {
            let mut v: Vec<f64> = judged.iter().map(|j| f(j)).collect();
            v.sort_by(f64::total_cmp);
            v
        };
        let (e, r) = (sorted(|j| j.predicted_m), sorted(|j| j.reported_m));
        Some(DisplayError {
            p50_m: percentile(&e, 0.5),
            p95_m: percentile(&e, 0.95),
            max_m: e[e.len() - 1],
            reported_p50_m: percentile(&r, 0.5),
            reported_p95_m: percentile(&r, 0.95),
            mean_ahead_s: judged.iter().map(|j| j.ahead_s).sum::<f64>() / judged.len() as f64,
            predictions: e.len(),
        })
    }

    /// The mean of each figure over several runs (e.g. training seeds).
    pub fn mean(xs: &[DisplayError]) -> Option<Self> {
        let n = xs.len() as f64;
        let avg = |f: fn(&DisplayError) -> f64| xs.iter().map(f).sum::<f64>() / n;
        (!xs.is_empty()).then(|| DisplayError {
            p50_m: avg(|x| x.p50_m),
            p95_m: avg(|x| x.p95_m),
            max_m: xs.iter().map(|x| x.max_m).fold(0.0, f64::max),
            reported_p50_m: avg(|x| x.reported_p50_m),
            reported_p95_m: avg(|x| x.reported_p95_m),
            mean_ahead_s: avg(|x| x.mean_ahead_s),
            predictions: xs.iter().map(|x| x.predictions).sum(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::{Goal, Pose2};

    fn rec(t_s: f64, x_m: f64) -> TickRecord {
        TickRecord {
            tick: (t_s * 20.0) as u64,
            t_s,
            x_m,
            y_m: 0.0,
            theta_rad: 0.0,
            v_mps: 1.0,
            v_ref_mps: 1.0,
            v_plan_mps: 1.0,
            collisions: 0,
            clearance_m: 1.0,
            near_person_s: 0.0,
            goals_reached: 0,
            robot_collisions: 0,
            robot_clearance_m: 1.0e6,
        }
    }

    fn at_x(x_m: f64) -> Pose2 {
        Pose2 {
            x_m,
            y_m: 0.0,
            theta_rad: 0.0,
        }
    }

    /// Predicted for `at_s` at `x_m`, from a report 30 s old.
    fn pred(at_s: f64, x_m: f64) -> Prediction {
        Prediction {
            at_s,
            ahead_s: 30.0,
            pose: at_x(x_m),
            reported_pose: at_x(at_s - 30.0),
            v_mps: 1.0,
            goal: Goal::B,
            route_s_m: x_m,
            dwelling: false,
        }
    }

    #[test]
    fn each_prediction_is_judged_against_the_truth_at_its_time() {
        // The robot drives x = t; predictions off by 0, 1, …, 19 m; the
        // reports are 30 s (30 m) behind.
        let trace: Vec<TickRecord> = (0..=800)
            .map(|k| rec(0.05 * k as f64, 0.05 * k as f64))
            .collect();
        let preds: Vec<Prediction> = (0..20).map(|k| pred(k as f64, 2.0 * k as f64)).collect();
        let e = errors(&trace, &preds);
        assert_eq!(e.len(), 20);
        for (k, j) in e.iter().enumerate() {
            assert!((j.predicted_m - k as f64).abs() < 1e-6, "{k}: {j:?}");
            assert!((j.reported_m - 30.0).abs() < 1e-6, "{k}: {j:?}");
            assert_eq!(j.ahead_s, 30.0);
        }
        let d = DisplayError::of(&e).expect("errors");
        assert_eq!(d.p50_m, 9.0, "{d:?}");
        assert_eq!(d.p95_m, 18.0, "{d:?}");
        assert_eq!(d.max_m, 19.0);
        assert!((d.reported_p50_m - 30.0).abs() < 1e-6, "{d:?}");
        assert_eq!(d.predictions, 20);
        assert_eq!(DisplayError::of(&[]), None);
        let m = DisplayError::mean(&[d, d]).expect("mean");
        assert_eq!((m.p50_m, m.predictions), (9.0, 40));
        // A prediction before the trace has no truth to be judged against.
        assert!(errors(&trace[100..], &[pred(0.0, 0.0)]).is_empty());
    }
}
