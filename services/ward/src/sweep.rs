//! `ward eval --delay-sweep`: every controller at every constant delay, on
//! the same evaluation seeds, with the learned policies trained once before
//! the sweep (at the training run's own delay); a table, the JSON report and
//! the figure (n_error and mean |diff| against the delay, log x).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use ward_sim::{DelayProfile, ScenarioId};

use crate::eval::{evaluate, ControllerReport, EvalConfig, MinMeanMax, Training};
use crate::plots::{write_chart, Chart, Series};

/// Where a delay of 0 s is drawn on the log axis (the axis label says so).
pub const ZERO_DRAWN_AT_S: f64 = 0.1;

/// One controller at one delay.
#[derive(Debug, Clone, Serialize)]
pub struct SweepEntry {
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
    /// Total over all trials (and training seeds).
    pub collisions: u32,
    pub min_clearance_m: f64,
    /// Mean time per trial within 0.5 m of a person, s.
    pub near_person_s: f64,
    /// A learned controller: its n_error over the training seeds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub n_error_over_train_seeds: Option<MinMeanMax>,
    /// A learned controller: its mean |diff| over the training seeds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_abs_diff_over_train_seeds: Option<MinMeanMax>,
    /// The operator's predictive display against the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub display: Option<crate::display_error::DisplayError>,
    /// Who drove (a controller that shares control).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drivers: Option<crate::drivers::Drivers>,
}

impl SweepEntry {
    fn of(c: &ControllerReport) -> Self {
        let spread = |f: fn(&ControllerReport) -> f64| {
            if c.per_train_seed.is_empty() {
                return None;
            }
            let v: Vec<f64> = c.per_train_seed.iter().map(f).collect();
            Some(MinMeanMax {
                mean: v.iter().sum::<f64>() / v.len() as f64,
                min: v.iter().copied().fold(f64::INFINITY, f64::min),
                max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            })
        };
        SweepEntry {
            n_error: c.n_error,
            mean_abs_diff: c.mean_abs_diff,
            std_diff: c.std_diff,
            collisions: c.collisions,
            min_clearance_m: c.min_clearance_m,
            near_person_s: c.near_person_s,
            n_error_over_train_seeds: spread(|r| r.n_error),
            mean_abs_diff_over_train_seeds: spread(|r| r.mean_abs_diff),
            display: c.display,
            drivers: c.drivers,
        }
    }
}

/// Every controller at one delay.
#[derive(Debug, Clone, Serialize)]
pub struct SweepPoint {
    pub delay_s: f64,
    pub controllers: BTreeMap<String, SweepEntry>,
    pub wall_s: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SweepReport {
    pub scenario: ScenarioId,
    pub trials: usize,
    pub first_seed: u64,
    pub trial_duration_s: f64,
    /// The delay the learned policies were trained at (none: no training here).
    pub train_delay_profile: Option<String>,
    pub train_seeds: Vec<u64>,
    pub training_episodes: Option<u32>,
    pub policy_version: Option<u64>,
    pub sweep: Vec<SweepPoint>,
    /// Training and every delay's trials.
    pub wall_s: f64,
    pub threads: usize,
    pub plots: Vec<String>,
}

/// Trains once (if `cfg.train`), then evaluates every controller of `cfg`
/// at each constant delay of `delays_s`, on `cfg`'s evaluation seeds.
pub fn sweep(cfg: &EvalConfig, delays_s: &[f64]) -> anyhow::Result<SweepReport> {
    let started = Instant::now();
    let mut profiles = Vec::with_capacity(delays_s.len());
    for &d in delays_s {
        let p = DelayProfile::constant(d);
        p.validate()
            .map_err(|e| anyhow::anyhow!("delay {d} s in the sweep: {e}"))?;
        profiles.push(p);
    }
    let training = Training::prepare(cfg)?;
    let reports = training.reports();
    let mut points = Vec::with_capacity(profiles.len());
    let mut threads = cfg.threads;
    for (p, &d) in profiles.iter().zip(delays_s) {
        let ev = evaluate(cfg, &training, p)?;
        threads = ev.threads;
        points.push(SweepPoint {
            delay_s: d,
            controllers: ev
                .controllers
                .iter()
                .map(|(k, c)| (k.clone(), SweepEntry::of(c)))
                .collect(),
            wall_s: ev.wall_s,
        });
    }
    let mut report = SweepReport {
        scenario: cfg.world.id(),
        trials: cfg.trials,
        first_seed: cfg.first_seed,
        trial_duration_s: cfg.duration_s,
        train_delay_profile: cfg
            .train
            .as_ref()
            .filter(|_| !reports.is_empty())
            .map(|t| t.delay.to_string()),
        train_seeds: reports.iter().map(|t| t.train_seed).collect(),
        training_episodes: reports.first().map(|t| t.training_episodes),
        policy_version: cfg.policy.as_ref().map(|p| p.version),
        sweep: points,
        wall_s: 0.0,
        threads,
        plots: Vec::new(),
    };
    if let Some(dir) = &cfg.plots_dir {
        report.plots = write_plots(dir, &report)?;
    }
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// The controllers of a sweep, in the order of its first point.
fn names(r: &SweepReport) -> Vec<String> {
    r.sweep
        .first()
        .map(|p| p.controllers.keys().cloned().collect())
        .unwrap_or_default()
}

/// `sweep_n_error` and `sweep_mean_abs_diff` (SVG + PNG) in `dir`.
pub fn write_plots(dir: &Path, r: &SweepReport) -> anyhow::Result<Vec<String>> {
    let names = names(r);
    let x = |d: f64| if d > 0.0 { d } else { ZERO_DRAWN_AT_S };
    let series = |f: fn(&SweepEntry) -> f64| -> Vec<Series> {
        names
            .iter()
            .map(|n| Series {
                name: n,
                points: r
                    .sweep
                    .iter()
                    .filter_map(|p| p.controllers.get(n).map(|e| (x(p.delay_s), f(e))))
                    .collect(),
            })
            .collect()
    };
    let x_label = format!("delay (s), log scale; 0 s drawn at {ZERO_DRAWN_AT_S} s");
    let title_ne = format!("{}: n_error per trial against the delay", r.scenario.name);
    let title_mn = format!(
        "{}: mean |v - v_ref| (cm/s) against the delay",
        r.scenario.name
    );
    let mut out = Vec::new();
    for (stem, title, y_label, s) in [
        (
            "sweep_n_error",
            &title_ne,
            "n_error per trial",
            series(|e| e.n_error),
        ),
        (
            "sweep_mean_abs_diff",
            &title_mn,
            "mean |diff| (cm/s)",
            series(|e| e.mean_abs_diff),
        ),
    ] {
        let files = write_chart(
            &dir.join(stem),
            &Chart {
                title,
                x_label: &x_label,
                y_label,
                series: s,
                log_x: true,
            },
        )?;
        out.extend(files.iter().map(|p| p.display().to_string()));
    }
    Ok(out)
}

/// The sweep for people: per delay, each controller's n_error and mean |diff|.
pub fn table(r: &SweepReport) -> String {
    use std::fmt::Write;
    let names = names(r);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Ward delay sweep: scenario {} ({}), {} trials x {:.0} s from seed {}, {} threads, {:.1} s wall{}",
        r.scenario.name,
        &r.scenario.sha256[..12.min(r.scenario.sha256.len())],
        r.trials,
        r.trial_duration_s,
        r.first_seed,
        r.threads,
        r.wall_s,
        match (&r.train_delay_profile, r.training_episodes) {
            (Some(d), Some(n)) => format!(
                "; learned policies trained once at delay {d}, {n} episodes, seeds {:?}",
                r.train_seeds
            ),
            _ => String::new(),
        }
    );
    let _ = writeln!(
        s,
        "n_error / mean |v - v_ref| (cm/s) per trial; coll = collisions over all trials"
    );
    let _ = write!(s, "{:>8}", "delay_s");
    for n in &names {
        let _ = write!(s, " | {n:>17}");
    }
    let _ = writeln!(s, " | coll");
    for p in &r.sweep {
        let _ = write!(s, "{:>8}", p.delay_s);
        let mut coll = 0;
        for n in &names {
            match p.controllers.get(n) {
                Some(e) => {
                    coll += e.collisions;
                    let _ = write!(s, " | {:>8.3} {:>8.3}", e.n_error, e.mean_abs_diff);
                }
                None => {
                    let _ = write!(s, " | {:>17}", "-");
                }
            }
        }
        let _ = writeln!(s, " | {coll}");
    }
    for n in &names {
        let spread: Vec<String> = r
            .sweep
            .iter()
            .filter_map(|p| {
                let e = p.controllers.get(n)?;
                let ne = e.n_error_over_train_seeds?;
                Some(format!("{}: {:.3}-{:.3}", p.delay_s, ne.min, ne.max))
            })
            .collect();
        if !spread.is_empty() {
            let _ = writeln!(
                s,
                "{n}: n_error min-max over training seeds per delay: {}",
                spread.join(", ")
            );
        }
    }
    for n in &names {
        let shares: Vec<String> = r
            .sweep
            .iter()
            .filter_map(|p| {
                let d = p.controllers.get(n)?.drivers?;
                Some(format!("{}: {}", p.delay_s, crate::drivers::shares(&d)))
            })
            .collect();
        if !shares.is_empty() {
            let _ = writeln!(s, "{n}: who drove per delay: {}", shares.join("; "));
        }
    }
    s
}
