//! `ward bench-fleet`: the embedded platform with a fleet of N robots in real
//! time (one Zenoh session per service per robot, the learner training on
//! every robot's experience), for each fleet size in turn, each size in a
//! process of its own so that its memory and CPU are its own.
//!
//! For each size it reports, over a measured window after start-up:
//! - the control loop's deadlines: every `hw/state` tick must be answered by
//!   an `hw/actuation` within the 0.1 s tick, as a bus observer sees them;
//! - the operator command's path: the scripted operator's command →
//!   the teleop gateway's command (the gateway's path: one hop and the
//!   gateway), beside a raw Zenoh relay of the same shape measured in the
//!   same run (a ping and a callback's echo, between two more sessions of
//!   the mesh); and → the robot's acknowledgement, which it sends with the
//!   actuation of its first control tick after the command (so the control
//!   tick, 0–100 ms, is inside that figure);
//! - the learner's transitions in and updates per second (the process's metrics);
//! - policy published → driven by every robot it was for (from their telemetry);
//! - the process's CPU and resident memory, per robot.

mod attach;
pub mod bus;
mod report;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;
use tokio::sync::watch;
use ward_proto::{ControllerKind, Keys};
use ward_runtime::{open_session, ZenohConfig};
use ward_sim::DelayProfile;

use crate::bench_dash::process_cpu_s;
use crate::embedded;
use crate::trial::Trial;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchFleetArgs {
    /// Fleet sizes, one run each.
    #[arg(long, value_delimiter = ',', default_value = "1,5,10,20,50")]
    pub robots: Vec<usize>,
    /// Measured window of each run, s (wall clock), after start-up and `--settle-s`.
    #[arg(long, default_value_t = 120.0)]
    pub duration_s: f64,
    /// Running time before the window opens, s (sessions meet, the learner warms up).
    #[arg(long, default_value_t = 15.0)]
    pub settle_s: f64,
    /// The staged rollout's watch, s (short, so that promotions fall inside the window).
    #[arg(long, default_value_t = 20.0)]
    pub rollout_watch_s: f64,
    /// How the sessions meet: `mesh` (every session a peer of every other, as
    /// `ward up`) or `star` (every session a client of one router session).
    #[arg(long, default_value = "mesh")]
    pub topology: Topology,
    /// World seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write the figures of cost and latency against fleet size here
    /// (`fleet_cost.{svg,png}`, `fleet_latency.{svg,png}`).
    #[arg(long)]
    pub figures: Option<std::path::PathBuf>,
    /// Run nothing: print the table (and write `--figures`) of an earlier `--json` output.
    #[arg(long)]
    pub from_json: Option<std::path::PathBuf>,
    /// Run the one size given in this process and print its run as JSON (used by the parent).
    #[arg(long, hide = true)]
    pub single: bool,
    /// Start nothing: observe a running deployment of the one `--robots`
    /// size through its router, as a client with the `WARD_ZENOH_*`
    /// settings (the compose deployment's monitor), and print its run as
    /// JSON; the raw reference's echo is `--echo`, on another node.
    #[arg(long)]
    pub attach: bool,
    /// Echo the raw reference's pings through this node's router until stopped.
    #[arg(long)]
    pub echo: bool,
    /// `--attach`/`--echo`: the router(s) to connect to.
    #[arg(long, env = "WARD_ZENOH_CONNECT", value_delimiter = ',')]
    pub connect: Vec<String>,
    /// `--attach`/`--echo`: a zenoh JSON5 client config (TLS).
    #[arg(long, env = "WARD_ZENOH_CONFIG")]
    pub zenoh_config: Option<std::path::PathBuf>,
    #[arg(long, env = "WARD_ZENOH_USER")]
    pub zenoh_user: Option<String>,
    #[arg(long, env = "WARD_ZENOH_PASSWORD_FILE")]
    pub zenoh_password_file: Option<std::path::PathBuf>,
    /// `--attach`: the deployment's site.
    #[arg(long, env = "WARD_SITE", default_value = "gh1")]
    pub site: String,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Topology {
    Mesh,
    Star,
    /// A deployment's own routers (`--attach`).
    Routers,
}

/// One fleet size's figures (times in ms, CPU in % of one core; a figure
/// without samples is NaN, `null` in JSON).
#[derive(Debug, Clone, Serialize)]
pub struct Run {
    pub robots: usize,
    pub topology: Topology,
    pub sessions: usize,
    pub window_s: f64,
    /// The convoy's gap at the start, m (closer than the scenario's for a large fleet).
    pub start_gap_m: f64,
    pub ticks: u64,
    pub missed_deadlines: u64,
    pub control_step_p50_ms: f64,
    pub control_step_p99_ms: f64,
    /// Operator command → teleop gateway's command (one hop and the gateway).
    pub cmd_latency_p50_ms: f64,
    pub cmd_latency_p99_ms: f64,
    /// A raw Zenoh relay of the same shape: ping → callback echo.
    pub raw_zenoh_p50_ms: f64,
    pub raw_zenoh_p99_ms: f64,
    /// `cmd_latency_p99_ms / raw_zenoh_p99_ms`.
    pub cmd_vs_raw_p99: f64,
    /// Operator command → the robot's ack (applied at its next 10 Hz control tick).
    pub cmd_applied_p50_ms: f64,
    pub cmd_applied_p99_ms: f64,
    pub cmd_samples: usize,
    pub transitions_per_s: f64,
    pub updates_per_s: f64,
    /// Updates made per transition taken in (the learner's configured ratio is `utd_configured`).
    pub updates_per_transition: f64,
    pub utd_configured: f64,
    pub policies_published: usize,
    pub policy_to_all_p50_ms: f64,
    pub policy_to_all_p99_ms: f64,
    pub policies_not_reached: u64,
    pub cpu_total_pct: f64,
    pub cpu_pct_per_robot: f64,
    pub rss_mb: f64,
    pub rss_mb_per_robot: f64,
}

/// Resident memory of this process, MiB.
fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// `n` loopback configs in `topology`, plus, for a star, its router's config last.
fn sessions(n: usize, topology: Topology) -> anyhow::Result<Vec<ZenohConfig>> {
    match topology {
        Topology::Mesh => ZenohConfig::loopback_mesh(n),
        Topology::Star => ZenohConfig::loopback_star(n),
        Topology::Routers => anyhow::bail!("a deployment's routers are `--attach`'s"),
    }
}

fn trial(a: &BenchFleetArgs, robots: usize) -> anyhow::Result<Trial> {
    let mut t = Trial::new(a.seed, ControllerKind::Ddpg, DelayProfile::constant(0.0));
    t.lockstep = false;
    t.duration_s = None;
    t.robots = Some(robots);
    t.rollout_watch_s = a.rollout_watch_s;
    // The convoy fits on the first leg however many robots there are: their
    // usual gap, closer for a large fleet (the bench measures the platform's
    // cost, and standing robots run the same control loop as driving ones).
    if robots > 1 {
        let leg_m = t.world.mission().legs[0].path.length_m();
        let mut w = (*t.world).clone();
        w.fleet.start_gap_m = w
            .fleet
            .start_gap_m
            .min((leg_m - CONVOY_MARGIN_M) / (robots - 1) as f64);
        t.world = Arc::new(w);
    }
    let mut lc = crate::train::learner_config();
    // Train from the first transitions: the window measures a learner at work.
    lc.warmup_transitions = 100;
    t.learner_cfg = Some(lc);
    if let Some((policy, seed)) = crate::shipped::for_scenario(&t.world.name)? {
        t.policy = Some(policy);
        t.learner_seed = Some(seed);
    }
    Ok(t)
}

/// Route kept free ahead of the convoy's last robot, m.
const CONVOY_MARGIN_M: f64 = 5.0;

/// One fleet size, in this process.
pub async fn run_one(a: &BenchFleetArgs, robots: usize) -> anyhow::Result<Run> {
    let sc = trial(a, robots)?;
    let peers = embedded::peers(robots);
    // The platform's sessions, then the observer, the pinger and the echo.
    let mut cfgs = sessions(peers + 3, a.topology)?;
    let router = match a.topology {
        Topology::Star => {
            let r = cfgs.pop().context("star without a router")?;
            Some(open_session(&r).await?)
        }
        Topology::Mesh | Topology::Routers => None,
    };
    let (tx, rx) = watch::channel(false);
    let platform = {
        let (sc, cfgs) = (sc.clone(), cfgs.clone());
        tokio::spawn(async move { embedded::run_on(&sc, &cfgs, rx, false).await })
    };
    let obs = open_session(&cfgs[peers]).await?;
    let ping = open_session(&cfgs[peers + 1]).await?;
    let pong = open_session(&cfgs[peers + 2]).await?;
    let keys = Keys::new(sc.site.clone());
    let shared: bus::Shared = Arc::new(Mutex::new(bus::Bus::default()));
    let subs = bus::observe(&obs, &keys, &shared).await?;
    let echo = bus::echo(&pong).await?;
    let ping_pub = ping
        .declare_publisher(bus::PING_KEY)
        .await
        .map_err(|e| anyhow::anyhow!("ping publisher: {e}"))?;

    let ids: Vec<String> = sc.fleet_ids()?.iter().map(|r| r.to_string()).collect();
    let started = Instant::now();
    loop {
        if platform.is_finished() {
            let why = match platform.await {
                Ok(Ok(_)) => "without an error".to_string(),
                Ok(Err(e)) => format!("{e:#}"),
                Err(e) => format!("{e}"),
            };
            anyhow::bail!("the platform stopped during start-up: {why}");
        }
        anyhow::ensure!(
            started.elapsed() < Duration::from_secs(300),
            "not every robot drove within 300 s"
        );
        let all = shared
            .lock()
            .map(|b| ids.iter().all(|r| b.drives.contains_key(r)))
            .unwrap_or(false);
        if all {
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let start_up_s = started.elapsed().as_secs_f64();
    tokio::time::sleep(Duration::from_secs_f64(a.settle_s)).await;

    let m = ward_runtime::metrics::global();
    let (u0, tr0) = (m.learner_updates.get(), m.learner_transitions.get());
    let cpu0 = process_cpu_s();
    let t0 = Instant::now();
    let until = t0 + Duration::from_secs_f64(a.duration_s);
    // The raw reference at 20 Hz, a command's size (about 150 bytes).
    let mut n: u64 = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    while Instant::now() < until {
        tick.tick().await;
        let mut p = n.to_le_bytes().to_vec();
        p.resize(150, 0);
        ping_pub
            .put(p)
            .await
            .map_err(|e| anyhow::anyhow!("ping: {e}"))?;
        n += 1;
    }
    let t1 = Instant::now();
    let cpu1 = process_cpu_s();
    let (u1, tr1) = (m.learner_updates.get(), m.learner_transitions.get());
    let rss = rss_mb();
    let _ = tx.send(true);
    platform.await??;
    drop(echo);
    for s in subs {
        let _ = s.undeclare().await;
    }
    for s in [obs, ping, pong].into_iter().chain(router) {
        let _ = s.close().await;
    }
    let wall = t1.duration_since(t0).as_secs_f64();
    let b = shared.lock().map_err(|_| anyhow::anyhow!("bus lock"))?;
    let f = bus::figures(&b, &ids, t0, t1);
    let policies_published = b
        .policies
        .iter()
        .filter(|(at, _, _)| *at >= t0 && *at <= t1)
        .count();
    drop(b);
    let cpu = 100.0 * (cpu1 - cpu0) / wall;
    tracing::info!(robots, start_up_s, "bench-fleet: run done");
    Ok(Run::new(
        Window {
            robots,
            topology: a.topology,
            sessions: peers + 3 + usize::from(a.topology == Topology::Star),
            window_s: wall,
            start_gap_m: sc.world.fleet.start_gap_m,
            policies_published,
            transitions_per_s: (tr1 - tr0) as f64 / wall,
            updates_per_s: (u1 - u0) as f64 / wall,
            cpu_total_pct: cpu,
            rss_mb: rss,
        },
        f,
    ))
}

/// What a run measured beside the bus's figures.
struct Window {
    robots: usize,
    topology: Topology,
    sessions: usize,
    window_s: f64,
    start_gap_m: f64,
    policies_published: usize,
    transitions_per_s: f64,
    updates_per_s: f64,
    cpu_total_pct: f64,
    rss_mb: f64,
}

impl Run {
    fn new(w: Window, f: bus::Figures) -> Run {
        let (step50, step99) = bus::p50_p99(f.steps_ms);
        let cmd_samples = f.gateway_ms.len();
        let (cmd50, cmd99) = bus::p50_p99(f.gateway_ms);
        let (raw50, raw99) = bus::p50_p99(f.raw_ms);
        let (app50, app99) = bus::p50_p99(f.applied_ms);
        let (pol50, pol99) = bus::p50_p99(f.policy_to_all_ms);
        let n = w.robots as f64;
        Run {
            robots: w.robots,
            topology: w.topology,
            sessions: w.sessions,
            window_s: w.window_s,
            start_gap_m: w.start_gap_m,
            ticks: f.ticks,
            missed_deadlines: f.missed_deadlines,
            control_step_p50_ms: step50,
            control_step_p99_ms: step99,
            cmd_latency_p50_ms: cmd50,
            cmd_latency_p99_ms: cmd99,
            raw_zenoh_p50_ms: raw50,
            raw_zenoh_p99_ms: raw99,
            cmd_vs_raw_p99: cmd99 / raw99,
            cmd_applied_p50_ms: app50,
            cmd_applied_p99_ms: app99,
            cmd_samples,
            transitions_per_s: w.transitions_per_s,
            updates_per_s: w.updates_per_s,
            updates_per_transition: if w.transitions_per_s > 0.0 {
                w.updates_per_s / w.transitions_per_s
            } else {
                f64::NAN
            },
            utd_configured: f64::from(crate::train::learner_config().ddpg.updates_per_transition),
            policies_published: w.policies_published,
            policy_to_all_p50_ms: pol50,
            policy_to_all_p99_ms: pol99,
            policies_not_reached: f.policies_not_reached,
            cpu_total_pct: w.cpu_total_pct,
            cpu_pct_per_robot: w.cpu_total_pct / n,
            rss_mb: w.rss_mb,
            rss_mb_per_robot: w.rss_mb / n,
        }
    }
}

/// Every size of `a.robots`, each in a child process (`--single`).
pub async fn run(a: BenchFleetArgs) -> anyhow::Result<()> {
    if a.echo {
        return attach::echo(&a).await;
    }
    if a.attach {
        let r = attach::observe(&a).await?;
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    if a.single {
        let n = *a.robots.first().context("--single needs one --robots")?;
        let r = run_one(&a, n).await?;
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    if let Some(path) = &a.from_json {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{} is not bench-fleet's JSON", path.display()))?;
        let runs = v["runs"]
            .as_array()
            .with_context(|| format!("{} has no `runs`", path.display()))?;
        let cores = v["cores"].as_u64().unwrap_or(0) as usize;
        report::print_table(runs, cores);
        if let Some(dir) = &a.figures {
            report::write_figures(dir, runs)?;
        }
        return Ok(());
    }
    let exe = std::env::current_exe().context("this program's path")?;
    let mut runs = Vec::new();
    for &n in &a.robots {
        eprintln!(
            "bench-fleet: {n} robots ({:?}), {} s window",
            a.topology, a.duration_s
        );
        let topo = match a.topology {
            Topology::Mesh => "mesh",
            Topology::Star => "star",
            Topology::Routers => anyhow::bail!("`--topology routers` is `--attach`'s"),
        };
        let mut cmd = std::process::Command::new(&exe);
        cmd.args(["bench-fleet", "--single", "--robots", &n.to_string()])
            .args(["--duration-s", &a.duration_s.to_string()])
            .args(["--settle-s", &a.settle_s.to_string()])
            .args(["--rollout-watch-s", &a.rollout_watch_s.to_string()])
            .args(["--topology", topo, "--seed", &a.seed.to_string()])
            .stderr(std::process::Stdio::inherit());
        let out = tokio::task::spawn_blocking(move || cmd.output())
            .await?
            .context("start the run's process")?;
        // A size that fails is reported as such; the others still run.
        if !out.status.success() {
            eprintln!("bench-fleet: the {n}-robot run failed ({})", out.status);
            runs.push(serde_json::json!({
                "robots": n,
                "error": format!("the run's process ended with {}", out.status),
            }));
            continue;
        }
        let line = String::from_utf8_lossy(&out.stdout);
        let r: serde_json::Value = serde_json::from_str(line.lines().last().unwrap_or_default())
            .with_context(|| format!("the {n}-robot run's output: {line}"))?;
        runs.push(r);
    }
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    if let Some(dir) = &a.figures {
        report::write_figures(dir, &runs)?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&serde_json::json!({"cores": cores, "runs": runs}))?
        );
        return Ok(());
    }
    report::print_table(&runs, cores);
    Ok(())
}
