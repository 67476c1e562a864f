//! `ward eval`: many trials of the closed loop, in-process and in lockstep
//! (the same tasks as deployment, without sockets), spread over threads,
//! summarised with the §5 metrics as a table or as JSON.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::Serialize;
use ward_nav::Mission;
use ward_proto::ControllerKind;
use ward_sim::DelayProfile;

use crate::metrics::{trial_metrics, Stats, TrialMetrics};
use crate::scenario::Scenario;

#[derive(Debug, Clone)]
pub struct EvalConfig {
    pub trials: usize,
    pub first_seed: u64,
    pub delay: DelayProfile,
    pub controllers: Vec<ControllerKind>,
    pub duration_s: f64,
    pub threads: usize,
    pub progress: bool,
    pub spid: ward_robot_agent::spid::SpidGains,
    /// Write every trial's trace as CSV into this folder.
    pub trace_dir: Option<std::path::PathBuf>,
    /// Before evaluating `ddpg`, train it online for this many simulated
    /// seconds on the training seed 1001 (learner + robot on the bus, exploring).
    pub train_s: Option<f64>,
}

/// `t_s,x_m,y_m,theta_rad,v_mps,v_ref_mps,collisions,clearance_m,goals_reached` per tick.
pub fn write_trace_csv(
    path: &std::path::Path,
    trace: &[ward_sim_service::TickRecord],
) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        f,
        "t_s,x_m,y_m,theta_rad,v_mps,v_ref_mps,collisions,clearance_m,goals_reached"
    )?;
    for r in trace {
        writeln!(
            f,
            "{:.1},{:.3},{:.3},{:.3},{:.4},{:.4},{},{:.3},{}",
            r.t_s,
            r.x_m,
            r.y_m,
            r.theta_rad,
            r.v_mps,
            r.v_ref_mps,
            r.collisions,
            r.clearance_m,
            r.goals_reached
        )?;
    }
    f.flush()
}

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
    pub best: Best,
    pub per_trial: Vec<TrialMetrics>,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub route_length_m: f64,
    pub delay_s: f64,
    pub delay_profile: String,
    pub trials: usize,
    pub trial_duration_s: f64,
    pub controllers: BTreeMap<String, ControllerReport>,
    pub wall_s: f64,
    pub simulated_s: f64,
    /// Simulated seconds per wall-clock second, all threads together.
    pub real_time_factor: f64,
    pub threads: usize,
    /// Simulated seconds of online training before the `ddpg` trials (0: none).
    pub training_s: f64,
    /// Version of the policy the `ddpg` trials ran (none: they fell back to SPID).
    pub policy_version: Option<u64>,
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

fn summarise(per: Vec<TrialMetrics>) -> ControllerReport {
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
        best: Best {
            n_error: minf(&|t| t.n_error),
            mean_abs_diff: minf(&|t| t.mean_abs_diff),
            std_diff: minf(&|t| t.std_diff),
        },
        per_trial: per,
    }
}

/// Runs every (controller, seed) trial and summarises them.
pub fn run(cfg: &EvalConfig) -> anyhow::Result<EvalReport> {
    let mission = Mission::embedded_ward();
    let jobs: Vec<(ControllerKind, u64)> = cfg
        .controllers
        .iter()
        .flat_map(|c| (0..cfg.trials as u64).map(move |i| (*c, cfg.first_seed + i)))
        .collect();
    let mut policy = None;
    if let (Some(train_s), true) = (cfg.train_s, cfg.controllers.contains(&ControllerKind::Ddpg)) {
        let mut sc = Scenario::new(1001, ControllerKind::Ddpg, cfg.delay.clone());
        sc.duration_s = Some(train_s);
        sc.spid = cfg.spid.clone();
        // Exploration: the paper's σ₀ in action units, decaying ξ = 0.9996 per RL step.
        sc.explore = Some((40f64.sqrt() / 100.0, 0.9996, 0.01));
        if cfg.progress {
            eprintln!("training ddpg online for {train_s:.0} simulated s ...");
        }
        policy = sc.train_inproc(Arc::clone(&mission))?;
        if cfg.progress {
            eprintln!(
                "trained: policy version {:?}",
                policy.as_ref().map(|p| p.version)
            );
        }
    }
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<(ControllerKind, TrialMetrics)>> = Mutex::new(Vec::new());
    let errors: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let started = Instant::now();
    let threads = cfg.threads.max(1).min(jobs.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(controller, seed)) = jobs.get(i) else { break };
                let mut sc = Scenario::new(seed, controller, cfg.delay.clone());
                sc.duration_s = Some(cfg.duration_s);
                sc.spid = cfg.spid.clone();
                sc.policy = policy.clone();
                match sc.run_inproc(Arc::clone(&mission)) {
                    Ok(trace) => {
                        if let Some(dir) = &cfg.trace_dir {
                            let path = dir.join(format!("trace-{}-seed{seed}.csv", controller.as_str()));
                            if let Err(e) = std::fs::create_dir_all(dir).and_then(|_| write_trace_csv(&path, &trace)) {
                                eprintln!("could not write {}: {e}", path.display());
                            }
                        }
                        let m = trial_metrics(seed, &trace);
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        if cfg.progress {
                            eprintln!(
                                "[{n:>3}/{}] {:<6} seed {seed:<4} n_error {:>3} mean {:>5.2} cm/s collisions {} goals {} ({:.1} s)",
                                jobs.len(),
                                controller.as_str(),
                                m.n_error,
                                m.mean_abs_diff,
                                m.collisions,
                                m.goals_reached,
                                started.elapsed().as_secs_f64()
                            );
                        }
                        if let Ok(mut r) = results.lock() {
                            r.push((controller, m));
                        }
                    }
                    Err(e) => {
                        if let Ok(mut errs) = errors.lock() {
                            errs.push(format!("{} seed {seed}: {e:#}", controller.as_str()));
                        }
                    }
                }
            });
        }
    });
    let errors = errors.into_inner().unwrap_or_default();
    if !errors.is_empty() {
        anyhow::bail!("trials failed: {}", errors.join("; "));
    }
    let wall_s = started.elapsed().as_secs_f64();
    let mut by: BTreeMap<String, Vec<TrialMetrics>> = BTreeMap::new();
    for (c, m) in results.into_inner().unwrap_or_default() {
        by.entry(c.as_str().to_string()).or_default().push(m);
    }
    let controllers = by
        .into_iter()
        .map(|(k, mut v)| {
            v.sort_by_key(|t| t.seed);
            (k, summarise(v))
        })
        .collect();
    let simulated_s = jobs.len() as f64 * cfg.duration_s;
    Ok(EvalReport {
        route_length_m: mission.legs[0].path.length_m(),
        delay_s: cfg.delay.base.at(0.0),
        delay_profile: cfg.delay.to_string(),
        trials: cfg.trials,
        trial_duration_s: cfg.duration_s,
        controllers,
        wall_s,
        simulated_s,
        real_time_factor: simulated_s / wall_s.max(1e-9),
        threads,
        training_s: cfg.train_s.unwrap_or(0.0),
        policy_version: policy.as_ref().map(|p| p.version),
    })
}

/// The human-readable table.
pub fn table(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Ward eval: route {:.1} m, delay {} ({:.0} s), {} trials x {:.0} s, {} threads, {:.1} s wall, real-time factor {:.0}",
        r.route_length_m, r.delay_profile, r.delay_s, r.trials, r.trial_duration_s, r.threads, r.wall_s, r.real_time_factor
    );
    let _ = writeln!(
        s,
        "|v - v_ref| in cm/s, sampled every 0.5 s; n_error = runs of >= 2 samples over 10 cm/s"
    );
    let _ = writeln!(
        s,
        "{:<8} {:>8} {:>8} {:>8} | {:>8} {:>8} | {:>8} {:>8} | {:>5} {:>5} {:>7} | {:>8} {:>8}",
        "ctrl",
        "n_error",
        "mean",
        "std",
        "n_e<30",
        "mean<30",
        "n_e>=30",
        "mean>=30",
        "coll",
        "goals",
        "clear_m",
        "best_ne",
        "best_mn"
    );
    for (name, c) in &r.controllers {
        let _ = writeln!(
            s,
            "{:<8} {:>8.3} {:>8.3} {:>8.3} | {:>8.3} {:>8.3} | {:>8.3} {:>8.3} | {:>5} {:>5} {:>7.2} | {:>8.0} {:>8.3}",
            name,
            c.n_error,
            c.mean_abs_diff,
            c.std_diff,
            c.low_speed.n_error,
            c.low_speed.mean_abs_diff,
            c.high_speed.n_error,
            c.high_speed.mean_abs_diff,
            c.collisions,
            c.goals_reached,
            c.min_clearance_m,
            c.best.n_error,
            c.best.mean_abs_diff
        );
    }
    s
}
