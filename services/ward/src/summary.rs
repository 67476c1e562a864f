//! A controller's summary over its trials (SPEC §5): the metrics' means,
//! per speed class, the best trial and the totals; for a learned controller
//! trained on several worlds, the mean over its policies.

use serde::Serialize;

use crate::display_error::DisplayError;
use crate::drivers::Drivers;
use crate::metrics::{RobotMetrics, Stats, TrialMetrics};

#[derive(Debug, Clone, Serialize)]
pub struct SpeedClass {
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Best {
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ControllerReport {
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
    pub low_speed: SpeedClass,
    pub high_speed: SpeedClass,
    /// Total over all trials.
    pub collisions: u32,
    /// Total over all trials.
    pub goals_reached: u32,
    pub min_clearance_m: f64,
    /// Mean time per trial within 0.5 m of a person, s.
    pub near_person_s: f64,
    /// The operator's predictive display against the truth, over every trial's predictions.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub display: Option<DisplayError>,
    /// Who drove, the mean over trials (a controller that shares control).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drivers: Option<Drivers>,
    pub best: Best,
    /// Total over all trials: contacts between robots (a fleet).
    pub robot_collisions: u32,
    /// Smallest gap between two robots over all trials, m (1e6: one robot).
    pub min_robot_clearance_m: f64,
    /// A fleet: each robot's figures over the trials (mean indices, total
    /// collisions and goals, smallest clearances).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub per_robot: Vec<RobotMetrics>,
    pub per_trial: Vec<TrialMetrics>,
    /// The training world of the evaluated policy (one arm of a learned controller).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_seed: Option<u64>,
    /// A learned controller trained on several worlds: each policy's report
    /// (same keys); this report is then their mean.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub per_train_seed: Vec<ControllerReport>,
}

/// Mean, smallest and largest over training seeds.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct MinMeanMax {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

impl MinMeanMax {
    /// None when there are none, or when one of them is none.
    pub fn of(xs: &[Option<u32>]) -> Option<Self> {
        let v: Option<Vec<f64>> = xs.iter().map(|x| x.map(f64::from)).collect();
        let v = v.filter(|v| !v.is_empty())?;
        Some(MinMeanMax {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = xs.collect();
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn class(per: &[TrialMetrics], f: impl Fn(&TrialMetrics) -> Stats) -> SpeedClass {
    SpeedClass {
        n_error: mean(per.iter().map(|t| f(t).n_error)),
        mean_abs_diff: mean(per.iter().map(|t| f(t).mean_abs_diff)),
        std_diff: mean(per.iter().map(|t| f(t).std_diff)),
    }
}

pub(crate) fn summarise(per: Vec<TrialMetrics>, train_seed: Option<u64>) -> ControllerReport {
    let minf = |f: &dyn Fn(&TrialMetrics) -> f64| per.iter().map(f).fold(f64::INFINITY, f64::min);
    ControllerReport {
        n_error: mean(per.iter().map(|t| t.n_error)),
        mean_abs_diff: mean(per.iter().map(|t| t.mean_abs_diff)),
        std_diff: mean(per.iter().map(|t| t.std_diff)),
        low_speed: class(&per, |t| t.low_speed),
        high_speed: class(&per, |t| t.high_speed),
        collisions: per.iter().map(|t| t.collisions).sum(),
        goals_reached: per.iter().map(|t| t.goals_reached).sum(),
        min_clearance_m: minf(&|t| t.min_clearance_m),
        near_person_s: mean(per.iter().map(|t| t.near_person_s)),
        display: DisplayError::of(per.iter().flat_map(|t| &t.display_errors)),
        drivers: Drivers::mean(per.iter().filter_map(|t| t.drivers.as_ref())),
        best: Best {
            n_error: minf(&|t| t.n_error),
            mean_abs_diff: minf(&|t| t.mean_abs_diff),
            std_diff: minf(&|t| t.std_diff),
        },
        robot_collisions: per.iter().map(|t| t.robot_collisions).sum(),
        min_robot_clearance_m: minf(&|t| t.min_robot_clearance_m),
        per_robot: per_robot(&per),
        per_trial: per,
        train_seed,
        per_train_seed: Vec::new(),
    }
}

/// Each robot's figures over the trials of a fleet (none: one robot).
fn per_robot(per: &[TrialMetrics]) -> Vec<RobotMetrics> {
    let robots = per.first().map_or(0, |t| t.robots.len());
    (0..robots)
        .map(|i| {
            let all = || per.iter().filter_map(move |t| t.robots.get(i));
            let minf =
                |f: &dyn Fn(&RobotMetrics) -> f64| all().map(f).fold(f64::INFINITY, f64::min);
            RobotMetrics {
                robot: all().next().map(|r| r.robot.clone()).unwrap_or_default(),
                n_error: mean(all().map(|r| r.n_error)),
                mean_abs_diff: mean(all().map(|r| r.mean_abs_diff)),
                std_diff: mean(all().map(|r| r.std_diff)),
                collisions: all().map(|r| r.collisions).sum(),
                robot_collisions: all().map(|r| r.robot_collisions).sum(),
                goals_reached: all().map(|r| r.goals_reached).sum(),
                min_clearance_m: minf(&|r| r.min_clearance_m),
                min_robot_clearance_m: minf(&|r| r.min_robot_clearance_m),
                distance_m: mean(all().map(|r| r.distance_m)),
            }
        })
        .collect()
}

/// The mean over training seeds of arms evaluated once per seed: per trial
/// (evaluation seed) the mean of each index over the policies; collisions and
/// goals summed over every run, the best and the clearance over every run.
pub(crate) fn mean_over_train_seeds(per_seed: Vec<ControllerReport>) -> ControllerReport {
    let n = per_seed.len().max(1) as f64;
    let trials = per_seed.first().map_or(0, |r| r.per_trial.len());
    let avg = |f: &dyn Fn(&TrialMetrics) -> f64, i: usize| {
        per_seed.iter().map(|r| f(&r.per_trial[i])).sum::<f64>() / n
    };
    let avg_stats = |f: &dyn Fn(&TrialMetrics) -> Stats, i: usize| Stats {
        n_error: avg(&|t| f(t).n_error, i),
        mean_abs_diff: avg(&|t| f(t).mean_abs_diff, i),
        std_diff: avg(&|t| f(t).std_diff, i),
        samples: per_seed.first().map_or(0, |r| f(&r.per_trial[i]).samples),
    };
    let per_trial: Vec<TrialMetrics> = (0..trials)
        .map(|i| {
            let all = per_seed.iter().map(|r| &r.per_trial[i]);
            TrialMetrics {
                seed: per_seed[0].per_trial[i].seed,
                n_error: avg(&|t| t.n_error, i),
                mean_abs_diff: avg(&|t| t.mean_abs_diff, i),
                std_diff: avg(&|t| t.std_diff, i),
                low_speed: avg_stats(&|t| t.low_speed, i),
                high_speed: avg_stats(&|t| t.high_speed, i),
                collisions: all.clone().map(|t| t.collisions).sum(),
                goals_reached: all.clone().map(|t| t.goals_reached).sum(),
                min_clearance_m: all
                    .clone()
                    .map(|t| t.min_clearance_m)
                    .fold(f64::INFINITY, f64::min),
                near_person_s: avg(&|t| t.near_person_s, i),
                samples: per_seed[0].per_trial[i].samples,
                distance_m: avg(&|t| t.distance_m, i),
                display: None,
                display_errors: Vec::new(),
                drivers: None,
                robot_collisions: all.clone().map(|t| t.robot_collisions).sum(),
                min_robot_clearance_m: all
                    .clone()
                    .map(|t| t.min_robot_clearance_m)
                    .fold(f64::INFINITY, f64::min),
                robots: Vec::new(),
            }
        })
        .collect();
    let mut mean = summarise(per_trial, None);
    let minf =
        |f: &dyn Fn(&ControllerReport) -> f64| per_seed.iter().map(f).fold(f64::INFINITY, f64::min);
    mean.best = Best {
        n_error: minf(&|r| r.best.n_error),
        mean_abs_diff: minf(&|r| r.best.mean_abs_diff),
        std_diff: minf(&|r| r.best.std_diff),
    };
    mean.min_clearance_m = minf(&|r| r.min_clearance_m);
    mean.min_robot_clearance_m = minf(&|r| r.min_robot_clearance_m);
    let every_run: Vec<TrialMetrics> = per_seed
        .iter()
        .flat_map(|r| r.per_trial.iter().cloned())
        .collect();
    mean.per_robot = per_robot(&every_run);
    let displays: Option<Vec<DisplayError>> = per_seed.iter().map(|r| r.display).collect();
    mean.display = displays.and_then(|d| DisplayError::mean(&d));
    mean.drivers = Drivers::mean(per_seed.iter().filter_map(|r| r.drivers.as_ref()));
    mean.per_train_seed = per_seed;
    mean
}
