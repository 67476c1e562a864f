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
use crate::train::{TrainConfig, TrainReport};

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
    /// Before evaluating `ddpg`, train it online in the loop (learner + robot
    /// on the bus, exploring) for this many episodes on the training seed.
    pub train: Option<TrainConfig>,
    /// Table 2: also train with plain (unweighted) replay and evaluate that
    /// policy as `ddpg-plain`.
    pub replay_study: bool,
    /// The noise-decay study: train once per ξ (training curves only).
    pub noise_study: Vec<f64>,
    /// Write the figures (SVG + PNG) here.
    pub plots_dir: Option<std::path::PathBuf>,
    /// Evaluate `ddpg` with this policy (instead of training one).
    pub policy: Option<ward_proto::PolicyUpdate>,
}

/// `t_s,x_m,y_m,theta_rad,v_mps,v_ref_mps,v_plan_mps,collisions,clearance_m,goals_reached` per tick.
pub fn write_trace_csv(
    path: &std::path::Path,
    trace: &[ward_sim_service::TickRecord],
) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        f,
        "t_s,x_m,y_m,theta_rad,v_mps,v_ref_mps,v_plan_mps,collisions,clearance_m,goals_reached"
    )?;
    for r in trace {
        writeln!(
            f,
            "{:.1},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{},{:.3},{}",
            r.t_s,
            r.x_m,
            r.y_m,
            r.theta_rad,
            r.v_mps,
            r.v_ref_mps,
            r.v_plan_mps,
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
    /// Episodes `ddpg` was trained for before evaluation (none: no training here).
    pub training_episodes: Option<u32>,
    /// See [`crate::train::episodes_to_converge`].
    pub episodes_to_converge: Option<u32>,
    /// The training curve of the evaluated `ddpg` policy.
    pub training: Option<TrainReport>,
    /// Table 2's plain-replay training (`ddpg-plain`).
    pub training_plain: Option<TrainReport>,
    /// One training run per ξ of the noise-decay study.
    pub noise_study: Vec<TrainReport>,
    /// Figures written (SVG and PNG paths).
    pub plots: Vec<String>,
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
    let wants_ddpg = cfg.controllers.contains(&ControllerKind::Ddpg);
    let mut policy = cfg.policy.clone();
    let mut training = None;
    let mut training_plain = None;
    let mut plain_policy = None;
    let mut noise_study = Vec::new();
    if let (Some(tc), true) = (&cfg.train, wants_ddpg) {
        let run_one = |tc: &TrainConfig,
                       what: &str|
         -> anyhow::Result<(TrainReport, Option<ward_proto::PolicyUpdate>)> {
            if cfg.progress {
                eprintln!(
                    "training ddpg ({what}) online for {} episodes, weighting {:?}, xi {} ...",
                    tc.episodes, tc.learner.weighting, tc.learner.ddpg.noise.decay
                );
            }
            let (rep, pol) = crate::train::train(tc, Arc::clone(&mission))?;
            if cfg.progress {
                eprintln!(
                    "trained ({what}): {} episodes in {:.1} s wall, policy {:?}, converged after {:?}",
                    rep.training_episodes, rep.wall_s, rep.policy_version, rep.episodes_to_converge
                );
            }
            Ok((rep, pol))
        };
        let (rep, pol) = run_one(tc, "weighted replay")?;
        policy = pol;
        training = Some(rep);
        if cfg.replay_study {
            let mut plain = tc.clone();
            plain.learner.weighting = ward_rl::Weighting::None;
            let (rep, pol) = run_one(&plain, "plain replay")?;
            plain_policy = pol;
            training_plain = Some(rep);
        }
        for &xi in &cfg.noise_study {
            let mut t = tc.clone();
            t.learner.ddpg.noise.decay = xi;
            t.progress = false;
            noise_study.push(run_one(&t, &format!("noise study xi {xi}"))?.0);
        }
    }
    // (label, controller, policy) × seeds.
    let mut arms: Vec<(String, ControllerKind, Option<ward_proto::PolicyUpdate>)> = cfg
        .controllers
        .iter()
        .map(|c| (c.as_str().to_string(), *c, policy.clone()))
        .collect();
    if plain_policy.is_some() {
        arms.push(("ddpg-plain".into(), ControllerKind::Ddpg, plain_policy));
    }
    let jobs: Vec<(usize, u64)> = (0..arms.len())
        .flat_map(|a| (0..cfg.trials as u64).map(move |i| (a, cfg.first_seed + i)))
        .collect();
    let fig7: Mutex<Option<Vec<ward_sim_service::TickRecord>>> = Mutex::new(None);
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<(String, TrialMetrics)>> = Mutex::new(Vec::new());
    let errors: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let started = Instant::now();
    let threads = cfg.threads.max(1).min(jobs.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(arm, seed)) = jobs.get(i) else { break };
                let (label, controller, pol) = &arms[arm];
                let controller = *controller;
                let mut sc = Scenario::new(seed, controller, cfg.delay.clone());
                sc.duration_s = Some(cfg.duration_s);
                sc.spid = cfg.spid.clone();
                sc.policy = pol.clone();
                match sc.run_inproc(Arc::clone(&mission)) {
                    Ok(trace) => {
                        if let Some(dir) = &cfg.trace_dir {
                            let path = dir.join(format!("trace-{label}-seed{seed}.csv"));
                            if let Err(e) = std::fs::create_dir_all(dir).and_then(|_| write_trace_csv(&path, &trace)) {
                                eprintln!("could not write {}: {e}", path.display());
                            }
                        }
                        let m = trial_metrics(seed, &trace);
                        if label == "ddpg" && seed == cfg.first_seed {
                            if let Ok(mut f) = fig7.lock() {
                                *f = Some(trace.clone());
                            }
                        }
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        if cfg.progress {
                            eprintln!(
                                "[{n:>3}/{}] {:<10} seed {seed:<4} n_error {:>3} mean {:>5.2} cm/s collisions {} goals {} ({:.1} s)",
                                jobs.len(),
                                label,
                                m.n_error,
                                m.mean_abs_diff,
                                m.collisions,
                                m.goals_reached,
                                started.elapsed().as_secs_f64()
                            );
                        }
                        if let Ok(mut r) = results.lock() {
                            r.push((label.clone(), m));
                        }
                    }
                    Err(e) => {
                        if let Ok(mut errs) = errors.lock() {
                            errs.push(format!("{label} seed {seed}: {e:#}"));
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
        by.entry(c).or_default().push(m);
    }
    let controllers = by
        .into_iter()
        .map(|(k, mut v)| {
            v.sort_by_key(|t| t.seed);
            (k, summarise(v))
        })
        .collect();
    let simulated_s = jobs.len() as f64 * cfg.duration_s;
    let fig7 = fig7.into_inner().unwrap_or_default();
    let plots = match &cfg.plots_dir {
        Some(dir) => {
            crate::figures::write_all(dir, training.as_ref(), &noise_study, fig7.as_deref())?
        }
        None => Vec::new(),
    };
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
        training_s: training.as_ref().map_or(0.0, |t| t.simulated_s),
        policy_version: policy.as_ref().map(|p| p.version),
        training_episodes: training.as_ref().map(|t| t.training_episodes),
        episodes_to_converge: training.as_ref().and_then(|t| t.episodes_to_converge),
        training,
        training_plain,
        noise_study,
        plots,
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
    s.push_str(&paper_tables(r));
    s
}

/// Tables 2, 3 and 4 of the paper, in its layout, for whichever arms ran.
pub fn paper_tables(r: &EvalReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let c = &r.controllers;
    if let (Some(plain), Some(opt)) = (c.get("ddpg-plain"), c.get("ddpg")) {
        let _ = writeln!(
            s,
            "\nTable 2. Effect of optimization (weighted replay, Algorithm 1)."
        );
        let _ = writeln!(
            s,
            "{:<22} {:>20} {:>16}",
            "Parameters", "Non-Optimized Mean", "Optimized Mean"
        );
        let n = plain.per_trial.len();
        let _ = writeln!(s, "{:<22} {:>20} {:>16}", "N_exp", n, opt.per_trial.len());
        let rows: [(&str, fn(&ControllerReport) -> f64); 6] = [
            ("N_error, v<30", |c| c.low_speed.n_error),
            ("N_error, v>30", |c| c.high_speed.n_error),
            ("Mean_diff, v<30", |c| c.low_speed.mean_abs_diff),
            ("Mean_diff, v>30", |c| c.high_speed.mean_abs_diff),
            ("Std_diff, v<30", |c| c.low_speed.std_diff),
            ("Std_diff, v>30", |c| c.high_speed.std_diff),
        ];
        for (name, f) in rows {
            let _ = writeln!(s, "{:<22} {:>20.3} {:>16.3}", name, f(plain), f(opt));
        }
    }
    if let (Some(spid), Some(ddpg)) = (c.get("spid"), c.get("ddpg")) {
        let _ = writeln!(
            s,
            "\nTable 3. Comparison of mean value of DDPG with other algorithms."
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10} {:>10} {:>10} {:>10}",
            "Parameters", "SPID Mean", "DDPG Mean", "SPID Best", "DDPG Best"
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10} {:>10} {:>10} {:>10}",
            "N_exp",
            spid.per_trial.len(),
            ddpg.per_trial.len(),
            "-",
            "-"
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10.3} {:>10.3} {:>10.0} {:>10.0}",
            "N_error", spid.n_error, ddpg.n_error, spid.best.n_error, ddpg.best.n_error
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
            "Mean_diff",
            spid.mean_abs_diff,
            ddpg.mean_abs_diff,
            spid.best.mean_abs_diff,
            ddpg.best.mean_abs_diff
        );
        let _ = writeln!(
            s,
            "{:<12} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
            "Std_diff", spid.std_diff, ddpg.std_diff, spid.best.std_diff, ddpg.best.std_diff
        );
        let _ = writeln!(s, "\nTable 4. Comparison of DDPG error, mean, and standard deviation with other algorithms.");
        let _ = writeln!(
            s,
            "{:<8} {:>8} {:>8} {:>10} {:>10} {:>10} {:>10}",
            "seed", "SPID", "DDPG", "SPID", "DDPG", "SPID", "DDPG"
        );
        let _ = writeln!(
            s,
            "{:<8} {:>8} {:>8} {:>10} {:>10} {:>10} {:>10}",
            "", "N_error", "N_error", "Mean_diff", "Mean_diff", "Std_diff", "Std_diff"
        );
        for (a, b) in spid.per_trial.iter().zip(&ddpg.per_trial) {
            let _ = writeln!(
                s,
                "{:<8} {:>8.0} {:>8.0} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
                a.seed,
                a.n_error,
                b.n_error,
                a.mean_abs_diff,
                b.mean_abs_diff,
                a.std_diff,
                b.std_diff
            );
        }
        let _ = writeln!(
            s,
            "{:<8} {:>8.3} {:>8.3} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
            "Average",
            spid.n_error,
            ddpg.n_error,
            spid.mean_abs_diff,
            ddpg.mean_abs_diff,
            spid.std_diff,
            ddpg.std_diff
        );
        let ratio = if ddpg.n_error > 0.0 {
            spid.n_error / ddpg.n_error
        } else {
            f64::INFINITY
        };
        let _ = writeln!(s, "n_error(spid) / n_error(ddpg) = {ratio:.2}");
    }
    if let Some(e) = r.training_episodes {
        let _ = writeln!(
            s,
            "training: {e} episodes, converged after {}",
            r.episodes_to_converge
                .map_or_else(|| "-".to_string(), |x| x.to_string())
        );
    }
    for p in &r.plots {
        let _ = writeln!(s, "wrote {p}");
    }
    s
}
