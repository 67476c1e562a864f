//! `ward eval`: many trials of the closed loop, in-process and in lockstep
//! (the same tasks as deployment, without sockets), spread over threads,
//! summarised with the §5 metrics as a table or as JSON.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use serde::Serialize;
use ward_proto::ControllerKind;
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::{DelayProfile, ScenarioId};

use crate::metrics::{fleet_metrics, TrialMetrics};
use crate::summary::{mean_over_train_seeds, summarise};
pub use crate::summary::{Best, ControllerReport, MinMeanMax, SpeedClass};
use crate::train::{TrainConfig, TrainReport};
use crate::trial::Trial;

#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// The world every trial (and the training) runs in.
    pub world: Arc<WorldScenario>,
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
    /// on the bus, exploring), once per training seed.
    pub train: Option<TrainConfig>,
    /// Training worlds: one policy is trained per seed and evaluated on every
    /// trial; `ddpg` is reported as the mean over them.
    pub train_seeds: Vec<u64>,
    /// Table 2: also train with plain (unweighted) replay and evaluate that
    /// policy as `ddpg-plain`.
    pub replay_study: bool,
    /// The noise-decay study: train once per ξ (training curves only).
    pub noise_study: Vec<f64>,
    /// Write the figures (SVG + PNG) here.
    pub plots_dir: Option<std::path::PathBuf>,
    /// Evaluate `ddpg` with this policy (instead of training one).
    pub policy: Option<ward_proto::PolicyUpdate>,
    /// What `ddpg` identifies of the operator (the robot agent's default: all);
    /// a training run has its own setting (`TrainConfig::operator`).
    pub operator: ward_robot_agent::config::OperatorModel,
    /// The robot keeps clear of people (`ward_robot_agent::separation`).
    pub separation: bool,
    /// Robots in the ward (none: the scenario's `[fleet]`).
    pub robots: Option<usize>,
}

/// `t_s,x_m,y_m,theta_rad,v_mps,v_ref_mps,v_plan_mps,collisions,clearance_m,near_person_s,goals_reached` per tick.
pub fn write_trace_csv(
    path: &std::path::Path,
    trace: &[ward_sim_service::TickRecord],
) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        f,
        "t_s,x_m,y_m,theta_rad,v_mps,v_ref_mps,v_plan_mps,collisions,clearance_m,near_person_s,goals_reached"
    )?;
    for r in trace {
        writeln!(
            f,
            "{:.1},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{},{:.3},{:.1},{}",
            r.t_s,
            r.x_m,
            r.y_m,
            r.theta_rad,
            r.v_mps,
            r.v_ref_mps,
            r.v_plan_mps,
            r.collisions,
            r.clearance_m,
            r.near_person_s,
            r.goals_reached
        )?;
    }
    f.flush()
}

#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// The world scenario: its name and the SHA-256 of its file.
    pub scenario: ScenarioId,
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
    /// Simulated seconds of online training before the `ddpg` trials, all seeds (0: none).
    pub training_s: f64,
    /// The training worlds of the evaluated `ddpg` policies (empty: no training here).
    pub train_seeds: Vec<u64>,
    /// Version of the policy file the `ddpg` trials ran (`--policy`).
    pub policy_version: Option<u64>,
    /// Episodes `ddpg` was trained for before evaluation (none: no training here).
    pub training_episodes: Option<u32>,
    /// See [`crate::train::episodes_to_converge`], over the training seeds
    /// (none: no training, or a seed whose curve never settled).
    pub episodes_to_converge: Option<MinMeanMax>,
    /// The training curve of each evaluated `ddpg` policy, one per training seed.
    pub training: Vec<TrainReport>,
    /// Table 2's plain-replay training (`ddpg-plain`), one per training seed.
    pub training_plain: Vec<TrainReport>,
    /// One training run per ξ of the noise-decay study.
    pub noise_study: Vec<TrainReport>,
    /// Figures written (SVG and PNG paths).
    pub plots: Vec<String>,
}

/// One trained policy and the training run that made it.
struct Trained {
    train_seed: u64,
    report: TrainReport,
    policy: Option<ward_proto::PolicyUpdate>,
}

/// An evaluated arm: a label, a controller, the policy it drives (`ddpg`)
/// and the training world that policy came from.
struct Arm {
    label: String,
    controller: ControllerKind,
    policy: Option<ward_proto::PolicyUpdate>,
    train_seed: Option<u64>,
}

/// Trains `tc` once per training seed, up to `cfg.threads` at a time (each
/// training is its own in-process world; the results come in seed order).
fn train_per_seed(cfg: &EvalConfig, tc: &TrainConfig, what: &str) -> anyhow::Result<Vec<Trained>> {
    let train_one = |&seed: &u64| -> anyhow::Result<Trained> {
        let mut t = tc.clone();
        t.seed = seed;
        if cfg.progress {
            eprintln!(
                "training ddpg ({what}, training seed {seed}) online for {} episodes, weighting {:?}{}, sigma0 {:.4}, xi {} ...",
                t.episodes, t.learner.weighting,
                if t.learner.ddpg.priority.is_some() { " (prioritised)" } else { "" },
                t.learner.ddpg.noise.sigma0, t.learner.ddpg.noise.decay
            );
        }
        let (report, policy) = crate::train::train(&t)?;
        if cfg.progress {
            eprintln!(
                "trained ({what}, training seed {seed}): {} episodes in {:.1} s wall, policy {:?}, converged after {:?}",
                report.training_episodes, report.wall_s, report.policy_version, report.episodes_to_converge
            );
        }
        Ok(Trained {
            train_seed: seed,
            report,
            policy,
        })
    };
    par_map(&cfg.train_seeds, cfg.threads, train_one)
        .into_iter()
        .collect()
}

/// `f` over `items` on up to `threads` scoped threads, each taking the next
/// item when it finishes one; the results in the order of `items`.
fn par_map<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<(usize, R)>> = Mutex::new(Vec::with_capacity(items.len()));
    std::thread::scope(|s| {
        for _ in 0..threads.max(1).min(items.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                let r = f(item);
                out.lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .push((i, r));
            });
        }
    });
    let mut out = out.into_inner().unwrap_or_else(PoisonError::into_inner);
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, r)| r).collect()
}

/// The policies an evaluation runs: trained here (once per training seed),
/// or none (then `ddpg` drives `cfg.policy`).
pub struct Training {
    trained: Vec<Trained>,
    trained_plain: Vec<Trained>,
    noise_study: Vec<TrainReport>,
}

impl Training {
    /// Trains what `cfg` asks for (nothing unless `ddpg` is evaluated and
    /// `cfg.train` is set), at the training run's own delay.
    pub fn prepare(cfg: &EvalConfig) -> anyhow::Result<Self> {
        let mut t = Training {
            trained: Vec::new(),
            trained_plain: Vec::new(),
            noise_study: Vec::new(),
        };
        let wants_ddpg = cfg.controllers.contains(&ControllerKind::Ddpg);
        if let (Some(tc), true) = (&cfg.train, wants_ddpg) {
            t.trained = train_per_seed(cfg, tc, "weighted replay")?;
            if cfg.replay_study {
                let mut plain = tc.clone();
                plain.learner.weighting = ward_rl::Weighting::None;
                t.trained_plain = train_per_seed(cfg, &plain, "plain replay")?;
            }
            for &xi in &cfg.noise_study {
                let mut tn = tc.clone();
                tn.learner.ddpg.noise.decay = xi;
                tn.progress = false;
                let runs = train_per_seed(cfg, &tn, &format!("noise study xi {xi}"))?;
                t.noise_study.extend(runs.into_iter().map(|r| r.report));
            }
        }
        Ok(t)
    }

    /// The training curves of the evaluated `ddpg` policies, one per seed.
    pub fn reports(&self) -> Vec<TrainReport> {
        self.trained.iter().map(|t| t.report.clone()).collect()
    }

    /// One arm per controller, a learned one once per trained policy.
    fn arms(&self, cfg: &EvalConfig) -> Vec<Arm> {
        let mut arms: Vec<Arm> = Vec::new();
        for &c in &cfg.controllers {
            if c == ControllerKind::Ddpg && !self.trained.is_empty() {
                arms.extend(self.trained.iter().map(|t| Arm {
                    label: c.as_str().to_string(),
                    controller: c,
                    policy: t.policy.clone(),
                    train_seed: Some(t.train_seed),
                }));
            } else {
                arms.push(Arm {
                    label: c.as_str().to_string(),
                    controller: c,
                    policy: cfg.policy.clone(),
                    train_seed: None,
                });
            }
        }
        arms.extend(self.trained_plain.iter().map(|t| Arm {
            label: "ddpg-plain".into(),
            controller: ControllerKind::Ddpg,
            policy: t.policy.clone(),
            train_seed: Some(t.train_seed),
        }));
        arms
    }
}

/// Every arm's trials at one delay, summarised per controller.
pub struct Evaluated {
    pub controllers: BTreeMap<String, ControllerReport>,
    pub wall_s: f64,
    pub simulated_s: f64,
    pub threads: usize,
    /// The first trial of the (first) `ddpg` arm, for Fig. 7.
    pub fig7: Option<Vec<ward_sim_service::TickRecord>>,
}

/// Runs every (arm, evaluation seed) trial at `delay`.
pub fn evaluate(
    cfg: &EvalConfig,
    training: &Training,
    delay: &DelayProfile,
) -> anyhow::Result<Evaluated> {
    let mission = cfg.world.mission();
    let arms = training.arms(cfg);
    let jobs: Vec<(usize, u64)> = (0..arms.len())
        .flat_map(|a| (0..cfg.trials as u64).map(move |i| (a, cfg.first_seed + i)))
        .collect();
    let fig7: Mutex<Option<Vec<ward_sim_service::TickRecord>>> = Mutex::new(None);
    let fig7_arm = arms.iter().position(|a| a.label == "ddpg");
    let done = AtomicUsize::new(0);
    let started = Instant::now();
    let threads = cfg.threads.max(1).min(jobs.len().max(1));
    let outcomes = par_map(&jobs, threads, |&(arm_i, seed)| {
        let arm = &arms[arm_i];
        let label = match arm.train_seed {
            Some(ts) => format!("{}@{ts}", arm.label),
            None => arm.label.clone(),
        };
        let mut sc = Trial::new(seed, arm.controller, delay.clone());
        sc.world = cfg.world.clone();
        sc.duration_s = Some(cfg.duration_s);
        sc.spid = cfg.spid.clone();
        sc.policy = arm.policy.clone();
        sc.operator = cfg.operator;
        sc.separation = cfg.separation;
        sc.robots = cfg.robots;
        let run = sc
            .run_inproc_observed(Arc::clone(&mission), true)
            .map_err(|e| format!("{label} seed {seed} delay {delay}: {e:#}"))?;
        let (trace, predictions) = (run.trace.clone(), run.predictions);
        if let Some(dir) = &cfg.trace_dir {
            for (i, (robot, t)) in run.fleet.iter().enumerate() {
                // One robot: the name it has always had; a fleet: one file per robot.
                let name = match i {
                    0 if run.fleet.len() == 1 => format!("trace-{label}-seed{seed}.csv"),
                    _ => format!("trace-{label}-seed{seed}-{robot}.csv"),
                };
                let path = dir.join(name);
                if let Err(e) = std::fs::create_dir_all(dir).and_then(|_| write_trace_csv(&path, t))
                {
                    eprintln!("could not write {}: {e}", path.display());
                }
            }
        }
        let mut m = fleet_metrics(seed, &run.fleet);
        m.display_errors = crate::display_error::errors(&trace, &predictions);
        m.display = crate::display_error::DisplayError::of(&m.display_errors);
        m.drivers = run.drivers;
        if Some(arm_i) == fig7_arm && seed == cfg.first_seed {
            if let Ok(mut f) = fig7.lock() {
                *f = Some(trace.clone());
            }
        }
        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
        if cfg.progress {
            eprintln!(
                "[{n:>3}/{}] {:<15} seed {seed:<4} delay {delay}: n_error {:>3} mean {:>5.2} cm/s collisions {} goals {} ({:.1} s)",
                jobs.len(),
                label,
                m.n_error,
                m.mean_abs_diff,
                m.collisions,
                m.goals_reached,
                started.elapsed().as_secs_f64()
            );
        }
        Ok((arm_i, m))
    });
    let mut results: Vec<(usize, TrialMetrics)> = Vec::new();
    let mut errors: Vec<String> = Vec::new();
    for o in outcomes {
        match o {
            Ok(r) => results.push(r),
            Err(e) => errors.push(e),
        }
    }
    if !errors.is_empty() {
        anyhow::bail!("trials failed: {}", errors.join("; "));
    }
    let wall_s = started.elapsed().as_secs_f64();
    let mut by_arm: Vec<Vec<TrialMetrics>> = vec![Vec::new(); arms.len()];
    for (a, m) in results {
        by_arm[a].push(m);
    }
    let mut grouped: BTreeMap<String, Vec<ControllerReport>> = BTreeMap::new();
    for (arm, mut per) in arms.iter().zip(by_arm) {
        per.sort_by_key(|t| t.seed);
        grouped
            .entry(arm.label.clone())
            .or_default()
            .push(summarise(per, arm.train_seed));
    }
    let controllers = grouped
        .into_iter()
        .map(|(k, mut v)| {
            let r = if v.len() == 1 && v[0].train_seed.is_none() {
                v.remove(0)
            } else {
                mean_over_train_seeds(v)
            };
            (k, r)
        })
        .collect();
    Ok(Evaluated {
        controllers,
        wall_s,
        simulated_s: jobs.len() as f64 * cfg.duration_s,
        threads,
        fig7: fig7.into_inner().unwrap_or_default(),
    })
}

/// Trains what `cfg` asks for, runs every (controller, seed) trial at
/// `cfg.delay` and summarises them.
pub fn run(cfg: &EvalConfig) -> anyhow::Result<EvalReport> {
    let mission = cfg.world.mission();
    let prepared = Training::prepare(cfg)?;
    let ev = evaluate(cfg, &prepared, &cfg.delay)?;
    let Training {
        trained,
        trained_plain,
        noise_study,
    } = prepared;
    let training: Vec<TrainReport> = trained.into_iter().map(|t| t.report).collect();
    let training_plain: Vec<TrainReport> = trained_plain.into_iter().map(|t| t.report).collect();
    let plots = match &cfg.plots_dir {
        Some(dir) => crate::figures::write_all(dir, &training, &noise_study, ev.fig7.as_deref())?,
        None => Vec::new(),
    };
    let converge: Vec<Option<u32>> = training.iter().map(|t| t.episodes_to_converge).collect();
    Ok(EvalReport {
        scenario: cfg.world.id(),
        route_length_m: mission.legs[0].path.length_m(),
        delay_s: cfg.delay.base.at(0.0),
        delay_profile: cfg.delay.to_string(),
        trials: cfg.trials,
        trial_duration_s: cfg.duration_s,
        controllers: ev.controllers,
        wall_s: ev.wall_s,
        simulated_s: ev.simulated_s,
        real_time_factor: ev.simulated_s / ev.wall_s.max(1e-9),
        threads: ev.threads,
        training_s: training.iter().map(|t| t.simulated_s).sum(),
        train_seeds: if training.is_empty() {
            Vec::new()
        } else {
            cfg.train_seeds.clone()
        },
        policy_version: cfg.policy.as_ref().map(|p| p.version),
        training_episodes: training.first().map(|t| t.training_episodes),
        episodes_to_converge: MinMeanMax::of(&converge),
        training,
        training_plain,
        noise_study,
        plots,
    })
}
