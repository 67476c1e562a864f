//! `ward`: one binary for every Ward service. `ward up` runs them all in one
//! process (the embedded default); `ward <service>` runs one of them, for a
//! deployment across nodes; `ward eval` evaluates controllers in simulation;
//! `ward router` is a node's Zenoh router and `ward probe` the deployment's
//! health checks and test instrument.

use std::sync::Arc;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use tokio::sync::watch;
use ward::embedded;
use ward::eval::{self, EvalConfig};
use ward::probe::{self, ProbeCmd};
use ward::trial::Trial;

use ward_proto::{ControllerKind, Id};
use ward_runtime::{open_session, run_task, RunOptions, ZenohConfig};
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::DelayProfile;

#[derive(Parser)]
#[command(
    name = "ward",
    version,
    about = "Ward: delay-compensated telepresence robot platform over Zenoh"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// The command line, with the settings of `--config FILE` (or `WARD_CONFIG`)
/// put in where neither a flag nor a variable gives them.
fn parse_cli() -> Cli {
    use clap::{CommandFactory, FromArgMatches};
    let argv: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let first = Cli::parse_from(&argv);
    let file = match &first.cmd {
        Cmd::Up(a) => a.common.config.file.clone(),
        Cmd::Sim(a) | Cmd::SensorGateway(a) | Cmd::RobotAgent(a) | Cmd::Learner(a) => {
            a.common.config.file.clone()
        }
        Cmd::TeleopGateway(a) => a.service.common.config.file.clone(),
        Cmd::Router(a) => a.config.file.clone(),
        _ => None,
    };
    let Some(file) = file else {
        return first;
    };
    let full = match ward::config_file::apply(&Cli::command(), &argv, &file, |v| {
        std::env::var_os(v).is_some()
    }) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let mut cmd = Cli::command();
    match cmd
        .try_get_matches_from_mut(&full)
        .and_then(|m| Cli::from_arg_matches(&m))
    {
        Ok(cli) => cli,
        Err(e) => {
            eprintln!("(settings from {} are flags here)", file.display());
            e.format(&mut cmd).exit()
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Run every service in this process, each on its own Zenoh session (embedded default).
    Up(UpArgs),
    /// Evaluate controllers over many simulated trials (SPEC §5).
    Eval(EvalArgs),
    /// Train `ddpg` online in the loop for some episodes; print the per-episode curve.
    Train(TrainArgs),
    /// Re-run the SPID gain search on the training scenario and write the gains.
    TuneSpid(TuneArgs),
    /// Run the simulator service alone (world, scripted operator, network emulator).
    Sim(ServiceArgs),
    /// Run the sensor gateway alone.
    SensorGateway(ServiceArgs),
    /// Run the teleop gateway alone (with the operator dashboard).
    TeleopGateway(TeleopArgs),
    /// Run the robot agent alone.
    RobotAgent(ServiceArgs),
    /// Run the learner alone (trains DDPG from the robots' experience, streams weights).
    Learner(ServiceArgs),
    /// Run a Zenoh router (one per hospital node; TLS, ACL and links from its config file).
    Router(RouterArgs),
    /// Look at a running deployment over Zenoh: health checks, waits, the chaos test's monitor.
    Probe(ProbeArgs),
    /// Manage dashboard users (the users file with argon2 hashes and roles).
    User(UserArgs),
    /// Check the audit trail: sequence-number accounting of every command stream.
    Audit(AuditArgs),
    /// Benchmark: many dashboard clients on the WebSocket while the control loop runs.
    BenchDashboard(ward::bench_dash::BenchArgs),
}

#[derive(Args, Clone)]
struct DashArgs {
    /// Address the operator dashboard listens on.
    #[arg(long, env = "WARD_HTTP_LISTEN", default_value = "127.0.0.1:8080")]
    http_listen: std::net::SocketAddr,
    /// Do not serve the dashboard.
    #[arg(long, env = "WARD_NO_DASHBOARD")]
    no_dashboard: bool,
    /// Dashboard users file (TOML, argon2 hashes; see `ward user`).
    #[arg(long, env = "WARD_USERS_FILE", default_value = "ward-data/users.toml")]
    users_file: std::path::PathBuf,
    /// Audit trail database (SQLite).
    #[arg(long, env = "WARD_AUDIT_DB", default_value = "ward-data/audit.db")]
    audit_db: std::path::PathBuf,
    /// Further origins the dashboard accepts (e.g. a reverse proxy's https://host); repeatable.
    #[arg(long, env = "WARD_HTTP_ALLOWED_ORIGINS", value_delimiter = ',')]
    http_allowed_origin: Vec<String>,
    /// Mark the session cookie Secure (when served behind TLS).
    #[arg(long, env = "WARD_HTTP_SECURE_COOKIE")]
    http_secure_cookie: bool,
}

impl DashArgs {
    /// The dashboard's config; creates the first admin (printing its password once) if there are no users.
    fn config(&self) -> anyhow::Result<Option<ward_teleop_gateway::DashboardConfig>> {
        if self.no_dashboard {
            return Ok(None);
        }
        // Fail before starting anything if the port is taken.
        drop(std::net::TcpListener::bind(self.http_listen).with_context(|| {
            format!(
                "dashboard: cannot listen on {} (choose another with --http-listen or WARD_HTTP_LISTEN, or --no-dashboard)",
                self.http_listen
            )
        })?);
        if let Some(pw) = ward_teleop_gateway::users::bootstrap_admin(&self.users_file)? {
            println!(
                "Dashboard first start: created user `admin` with password  {pw}\n  (shown only this once; stored as an argon2 hash in {}; change it with `ward user add admin --role admin`)",
                self.users_file.display()
            );
        }
        println!("Dashboard: http://{}/", self.http_listen);
        let mut c = ward_teleop_gateway::DashboardConfig::new(
            self.http_listen,
            self.users_file.clone(),
            self.audit_db.clone(),
        );
        c.allowed_origins = self.http_allowed_origin.clone();
        c.secure_cookie = self.http_secure_cookie;
        Ok(Some(c))
    }
}

#[derive(Args)]
struct TeleopArgs {
    #[command(flatten)]
    service: ServiceArgs,
    #[command(flatten)]
    dash: DashArgs,
}

#[derive(Args)]
struct UserArgs {
    #[command(subcommand)]
    cmd: UserCmd,
    /// Dashboard users file.
    #[arg(
        long,
        env = "WARD_USERS_FILE",
        default_value = "ward-data/users.toml",
        global = true
    )]
    users_file: std::path::PathBuf,
}

#[derive(Subcommand)]
enum UserCmd {
    /// Add a user, or set a user's password and role.
    Add {
        name: String,
        /// viewer, operator or admin.
        #[arg(long, default_value = "operator")]
        role: ward_teleop_gateway::control::Role,
        /// Read the password from this environment variable (otherwise: prompt, or one line of stdin).
        #[arg(long)]
        password_env: Option<String>,
    },
    /// Remove a user (their sessions end).
    Remove { name: String },
    /// List users and roles.
    List,
}

#[derive(Args)]
struct AuditArgs {
    #[command(subcommand)]
    cmd: AuditCmd,
    /// Audit trail database (SQLite; may be in use by a running gateway).
    #[arg(
        long,
        env = "WARD_AUDIT_DB",
        default_value = "ward-data/audit.db",
        global = true
    )]
    audit_db: std::path::PathBuf,
}

#[derive(Subcommand)]
enum AuditCmd {
    /// One JSON line: per gateway run and key, rows, first/last sequence number,
    /// missing and doubled numbers, rows the robot's ack filled. Exit 1 if any
    /// stream has a gap or a double, or an ack in `--acks` has no row.
    Check {
        /// `ward probe watch` output (JSON lines): each robot ack of a command
        /// whose source starts with `teleop-gateway/` must have a row.
        #[arg(long)]
        acks: Option<std::path::PathBuf>,
    },
}

fn audit_cmd(a: AuditArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.audit_db.exists(),
        "no audit database at {}",
        a.audit_db.display()
    );
    match a.cmd {
        AuditCmd::Check { acks } => {
            let r = ward_teleop_gateway::audit::AuditReader::open(&a.audit_db, "")?;
            let streams = r.accounting()?;
            let mut complete = streams.iter().all(|s| s.complete());
            let mut out = serde_json::json!({"streams": streams});
            if let Some(path) = acks {
                let acked = gateway_acks(&path)?;
                let lost = r.acks_without_row(&acked)?;
                complete &= lost.is_empty();
                out["acks_checked"] = acked.len().into();
                out["acks_without_row"] = serde_json::to_value(&lost)?;
            }
            out["complete"] = complete.into();
            println!("{out}");
            if !complete {
                std::process::exit(1);
            }
        }
    }
    Ok(())
}

/// The distinct (seq, issued_at_s) of the teleop gateway's commands the robot
/// acknowledged, from `ward probe watch` lines (`new_acks`); other lines are skipped.
fn gateway_acks(path: &std::path::Path) -> anyhow::Result<Vec<(u64, f64)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    let mut seen = std::collections::BTreeSet::new();
    for line in text.lines().filter(|l| l.starts_with('{')) {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        for a in v["new_acks"].as_array().into_iter().flatten() {
            let (Some(src), Some(seq), Some(at)) = (a[0].as_str(), a[1].as_u64(), a[2].as_f64())
            else {
                continue;
            };
            if src.starts_with("teleop-gateway/") {
                seen.insert((seq, at.to_bits()));
            }
        }
    }
    Ok(seen
        .into_iter()
        .map(|(s, b)| (s, f64::from_bits(b)))
        .collect())
}

fn read_password(env: &Option<String>) -> anyhow::Result<String> {
    if let Some(var) = env {
        return std::env::var(var)
            .with_context(|| format!("environment variable {var} is not set"));
    }
    if std::io::IsTerminal::is_terminal(&std::io::stdin()) {
        let a = rpassword::prompt_password("Password: ")?;
        let b = rpassword::prompt_password("Again: ")?;
        anyhow::ensure!(a == b, "the passwords differ");
        Ok(a)
    } else {
        let mut line = String::new();
        std::io::stdin().read_line(&mut line)?;
        Ok(line.trim_end_matches(['\r', '\n']).to_string())
    }
}

fn user_cmd(a: UserArgs) -> anyhow::Result<()> {
    use ward_teleop_gateway::users::Users;
    let path = &a.users_file;
    let mut users = Users::load(path)?;
    match a.cmd {
        UserCmd::Add {
            name,
            role,
            password_env,
        } => {
            let pw = read_password(&password_env)?;
            let new = users.upsert(&name, role, &pw)?;
            users.save(path)?;
            println!(
                "{} user `{name}` ({role}) in {}",
                if new { "added" } else { "updated" },
                path.display()
            );
        }
        UserCmd::Remove { name } => {
            anyhow::ensure!(
                users.remove(&name),
                "no user `{name}` in {}",
                path.display()
            );
            users.save(path)?;
            println!("removed user `{name}` from {}", path.display());
        }
        UserCmd::List => {
            println!("{:<24} role", "user");
            for u in &users.users {
                println!("{:<24} {}", u.name, u.role);
            }
        }
    }
    Ok(())
}

/// `--config FILE`, on the subcommands that run a service.
#[derive(Args, Clone)]
struct ConfigArg {
    /// Settings file (TOML): every flag is a key (`http-listen =
    /// "0.0.0.0:8080"`), a `[subcommand]` table applies to that one alone;
    /// flags and WARD_* variables win over it (deploy/ward.example.toml).
    #[arg(long = "config", env = "WARD_CONFIG")]
    file: Option<std::path::PathBuf>,
}

#[derive(Args, Clone)]
struct Common {
    #[command(flatten)]
    config: ConfigArg,
    /// World scenario: a shipped one (busy, paper) or a TOML file (sim/scenarios/README.md).
    #[arg(long, env = "WARD_SCENARIO", default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    scenario: String,
    /// Site id (first key chunk after `ward/`).
    #[arg(long, env = "WARD_SITE", default_value = "gh1")]
    site: Id,
    /// Robot id.
    #[arg(long, env = "WARD_ROBOT", default_value = "r1")]
    robot: Id,
    /// Seed of the simulated world.
    #[arg(long, env = "WARD_SEED", default_value_t = 1)]
    seed: u64,
    /// Speed controller: naive, spid, ddpg or oracle.
    #[arg(long, env = "WARD_CONTROLLER", default_value = "spid")]
    controller: ControllerKind,
    /// Uplink/downlink delay profile, e.g. `30`, `ramp:0:30:600,jitter:0.5,loss:0.2`.
    #[arg(long, env = "WARD_DELAY", default_value = "30")]
    delay: DelayProfile,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long, env = "WARD_DURATION_S")]
    duration_s: Option<f64>,
    /// SPID gains file (TOML); default: the tuned gains shipped in the binary.
    #[arg(long, env = "WARD_SPID_GAINS")]
    spid_gains: Option<std::path::PathBuf>,
    /// Learner checkpoint file: saved every 1000 updates, resumed from at start.
    #[arg(long, env = "WARD_LEARNER_CHECKPOINT")]
    learner_checkpoint: Option<std::path::PathBuf>,
    /// Robot agent state folder (last good policy, unacknowledged experience), kept across restarts.
    #[arg(long, env = "WARD_AGENT_STATE_DIR")]
    agent_state_dir: Option<std::path::PathBuf>,
    /// Learner: publish the actor every this many gradient updates.
    #[arg(long, env = "WARD_PUBLISH_EVERY_UPDATES", default_value_t = 200)]
    publish_every_updates: u64,
    /// Learner: transitions to collect before the first update (default: the paper's 1000,
    /// 500 s of driving; the chaos test lowers it so faults hit a robot driving `ddpg`).
    #[arg(long, env = "WARD_LEARNER_WARMUP_TRANSITIONS")]
    learner_warmup_transitions: Option<u64>,
}

#[derive(Args)]
struct UpArgs {
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    dash: DashArgs,
    /// Where other Zenoh clients (another language's, `ward probe`) join the
    /// running services, e.g. `tcp/0.0.0.0:7447`; repeatable; `none`: no
    /// door, the services talk only among themselves.
    #[arg(
        long,
        env = "WARD_ZENOH_LISTEN",
        value_delimiter = ',',
        default_value = ward::embedded::CLIENT_ENDPOINT
    )]
    zenoh_listen: Vec<String>,
}

#[derive(Args)]
struct ServiceArgs {
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Args)]
struct RouterArgs {
    #[command(flatten)]
    config: ConfigArg,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Args)]
struct ProbeArgs {
    /// Site id.
    #[arg(long, env = "WARD_SITE", default_value = "gh1")]
    site: Id,
    /// Robot id.
    #[arg(long, env = "WARD_ROBOT", default_value = "r1")]
    robot: Id,
    #[command(flatten)]
    zenoh: ZenohArgs,
    #[command(subcommand)]
    cmd: ProbeCmd,
}

#[derive(Args)]
struct ZenohArgs {
    /// Zenoh mode: peer, client or router.
    #[arg(long, env = "WARD_ZENOH_MODE", default_value = "peer")]
    mode: String,
    /// Endpoints to listen on (e.g. tcp/0.0.0.0:7447); repeatable.
    #[arg(long, env = "WARD_ZENOH_LISTEN", value_delimiter = ',')]
    listen: Vec<String>,
    /// Endpoints to connect to (e.g. tcp/router:7447); repeatable.
    #[arg(long, env = "WARD_ZENOH_CONNECT", value_delimiter = ',')]
    connect: Vec<String>,
    /// A zenoh JSON5 config file (TLS, ACL, ...); the flags above override it.
    #[arg(long, env = "WARD_ZENOH_CONFIG")]
    zenoh_config: Option<std::path::PathBuf>,
    /// Zenoh user name (user/password authentication to the router).
    #[arg(long, env = "WARD_ZENOH_USER")]
    zenoh_user: Option<String>,
    /// File holding the Zenoh password (first line).
    #[arg(long, env = "WARD_ZENOH_PASSWORD_FILE")]
    zenoh_password_file: Option<std::path::PathBuf>,
}

impl ZenohArgs {
    fn config(self, mode: Option<&str>) -> ZenohConfig {
        ZenohConfig {
            mode: mode.map_or(self.mode, str::to_string),
            listen: self.listen,
            connect: self.connect,
            multicast_scouting: false,
            config_file: self.zenoh_config,
            user: self.zenoh_user,
            password_file: self.zenoh_password_file,
        }
    }
}

#[derive(Args)]
struct EvalArgs {
    /// World scenario: a shipped one (busy, paper) or a TOML file (sim/scenarios/README.md).
    #[arg(long, default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    scenario: String,
    /// Trials (default: the scenario's `trial.trials`).
    #[arg(long)]
    trials: Option<usize>,
    /// Delay profile of uplink and downlink (see `ward up --help`).
    #[arg(long, default_value = "30")]
    delay: DelayProfile,
    /// Comma-separated controllers.
    #[arg(long, value_delimiter = ',', default_value = "naive,spid,oracle")]
    controllers: Vec<ControllerKind>,
    /// Simulated length of each trial (default: the scenario's `trial.duration_s`).
    #[arg(long)]
    duration_s: Option<f64>,
    /// First seed; trial i uses seed + i.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// Also write the JSON report to this file (the table still goes to stdout).
    #[arg(long)]
    json_out: Option<std::path::PathBuf>,
    #[arg(long)]
    spid_gains: Option<std::path::PathBuf>,
    /// Write every trial's trace as CSV into this folder.
    #[arg(long)]
    trace_dir: Option<std::path::PathBuf>,
    /// Train `ddpg` online in the loop for this many episodes (mission legs)
    /// before evaluating it (learner and robot agent as deployed, exploring).
    #[arg(long)]
    train_episodes: Option<u32>,
    /// Training worlds: `ddpg` is trained once per seed, each policy evaluated
    /// on every trial, and reported as the mean (and min-max) over them.
    #[arg(long, value_delimiter = ',', default_values_t = ward::train::TRAIN_SEEDS)]
    train_seeds: Vec<u64>,
    /// Gradient updates per transition while training.
    #[arg(long, default_value_t = ward_rl::ddpg::UPDATES_PER_TRANSITION)]
    updates_per_transition: f32,
    /// Table 2: also train with plain replay and evaluate it as `ddpg-plain`.
    #[arg(long)]
    replay_study: bool,
    /// Noise-decay study: train once per ξ, e.g. `0.999,0.9996,0.9999,0.99999`.
    #[arg(long, value_delimiter = ',')]
    noise_study: Vec<f64>,
    /// Write the paper's figures (SVG + PNG) into this folder.
    #[arg(long)]
    plots_dir: Option<std::path::PathBuf>,
    /// Evaluate `ddpg` with this policy file (from `ward train --policy-out`).
    #[arg(long)]
    policy: Option<std::path::PathBuf>,
}

#[derive(Args)]
struct TrainArgs {
    /// World scenario: a shipped one (busy, paper) or a TOML file.
    #[arg(long, default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    scenario: String,
    /// Training episodes (mission legs, ~2 min simulated each).
    #[arg(long, default_value_t = 60)]
    episodes: u32,
    #[arg(long, default_value = "30")]
    delay: DelayProfile,
    #[arg(long, default_value_t = ward::train::TRAIN_SEED)]
    seed: u64,
    /// Per-RL-step decay ξ of the exploration std (paper: 0.9996).
    #[arg(long, default_value_t = ward_rl::ddpg::PAPER_NOISE_DECAY)]
    noise_decay: f64,
    /// Initial exploration std σ₀ in action units (paper: √40/100 ≈ 0.063).
    #[arg(long)]
    sigma0: Option<f64>,
    /// Replay weighting: algorithm1, eq10 or none.
    #[arg(long, default_value = "algorithm1", value_parser = parse_weighting)]
    weighting: ward_rl::Weighting,
    /// Gradient updates per transition.
    #[arg(long, default_value_t = ward_rl::ddpg::UPDATES_PER_TRANSITION)]
    updates_per_transition: f32,
    /// TD3 options on top of DDPG (twin critics, target smoothing, delayed actor).
    #[arg(long)]
    td3: bool,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// Write the last published policy (JSON, checksummed) here.
    #[arg(long)]
    policy_out: Option<std::path::PathBuf>,
    #[arg(long)]
    spid_gains: Option<std::path::PathBuf>,
}

/// A policy file (`PolicyWeights` JSON), checked like a received policy.
fn load_policy(path: &std::path::Path) -> anyhow::Result<ward_proto::PolicyUpdate> {
    let text = std::fs::read(path).with_context(|| format!("read {}", path.display()))?;
    let w: ward_rl::PolicyWeights =
        serde_json::from_slice(&text).with_context(|| format!("parse {}", path.display()))?;
    w.validate()
        .with_context(|| format!("check {}", path.display()))?;
    Ok(w.to_update(ward_proto::TrainingStats::default()))
}

fn parse_weighting(s: &str) -> Result<ward_rl::Weighting, String> {
    match s.to_ascii_lowercase().as_str() {
        "algorithm1" | "alg1" | "weighted" => Ok(ward_rl::Weighting::Algorithm1),
        "eq10" => Ok(ward_rl::Weighting::Eq10),
        "none" | "plain" => Ok(ward_rl::Weighting::None),
        _ => Err(format!("unknown weighting {s:?}: algorithm1, eq10 or none")),
    }
}

#[derive(Args)]
struct TuneArgs {
    /// World scenario to tune on (its training seeds 1001..).
    #[arg(long, default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    scenario: String,
    /// Training seeds (1001, 1002, ...).
    #[arg(long, default_value_t = 6)]
    seeds: usize,
    #[arg(long, default_value_t = 600.0)]
    duration_s: f64,
    #[arg(long)]
    threads: Option<usize>,
    /// Where to write the winning gains (default: the shipped file of that
    /// scenario, `services/robot-agent/spid_gains[_NAME].toml`).
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

fn threads(n: Option<usize>) -> usize {
    n.unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()))
}

/// SPID's gains: from `path`, else those tuned for the scenario, else the busy ward's.
fn spid_gains(
    path: &Option<std::path::PathBuf>,
    world: &WorldScenario,
) -> anyhow::Result<ward_robot_agent::spid::SpidGains> {
    match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("read {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("parse SPID gains {}", p.display()))
        }
        None => Ok(match ward_robot_agent::tuned_spid_gains_for(&world.name) {
            Some(g) => g,
            None => {
                tracing::info!(
                    scenario = world.name,
                    "no SPID gains tuned for this scenario: the busy ward's (`ward tune-spid --scenario ...` tunes them)"
                );
                ward_robot_agent::tuned_spid_gains()
            }
        }),
    }
}

fn load_world(name_or_path: &str) -> anyhow::Result<Arc<WorldScenario>> {
    Ok(WorldScenario::load(name_or_path)?)
}

fn scenario(c: &Common, lockstep: bool) -> anyhow::Result<Trial> {
    let mut s = Trial::new(c.seed, c.controller, c.delay.clone());
    s.world = load_world(&c.scenario)?;
    s.site = c.site.clone();
    s.robot = c.robot.clone();
    s.lockstep = lockstep;
    s.duration_s = c.duration_s;
    s.spid = spid_gains(&c.spid_gains, &s.world)?;
    s.learner_checkpoint = c.learner_checkpoint.clone();
    s.agent_state_dir = c.agent_state_dir.clone();
    let mut lc = ward::train::learner_config();
    lc.publish_every_updates = c.publish_every_updates;
    if let Some(n) = c.learner_warmup_transitions {
        lc.warmup_transitions = n;
    }
    s.learner_cfg = Some(lc);
    Ok(s)
}

/// Turns true on Ctrl-C or SIGTERM (`docker stop`: a container's PID 1 gets
/// no default signal handling, so without this it would be killed after 10 s).
fn shutdown_on_ctrl_c() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    tokio::spawn(async move {
        #[cfg(unix)]
        let term = async {
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(_) => std::future::pending::<()>().await,
            }
        };
        #[cfg(not(unix))]
        let term = std::future::pending::<()>();
        tokio::select! {
            r = tokio::signal::ctrl_c() => if r.is_err() { return },
            _ = term => {}
        }
        tracing::info!("signal: shutting down");
        let _ = tx.send(true);
    });
    rx
}

async fn run_service(
    which: &str,
    a: ServiceArgs,
    dash: Option<ward_teleop_gateway::DashboardConfig>,
) -> anyhow::Result<()> {
    let sc = scenario(&a.common, false)?;
    let mission = sc.world.mission();
    let tasks = sc.build(Arc::clone(&mission))?;
    let zc = a.zenoh.config(None);
    let session = open_session(&zc).await?;
    let stop = shutdown_on_ctrl_c();
    let o = RunOptions::default();
    match which {
        "sim" => run_task(&session, tasks.sim, o, stop).await.map(|_| ())?,
        "sensor-gateway" => run_task(&session, tasks.sensors, o, stop)
            .await
            .map(|_| ())?,
        "teleop-gateway" => match dash {
            Some(d) => ward_teleop_gateway::run(&session, tasks.teleop, mission, d, o, stop)
                .await
                .map(|_| ())?,
            None => run_task(&session, tasks.teleop, o, stop)
                .await
                .map(|_| ())?,
        },
        "learner" => run_task(&session, sc.learner()?, o, stop)
            .await
            .map(|_| ())?,
        _ => run_task(&session, tasks.agent, o, stop).await.map(|_| ())?,
    }
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("close: {e}"))?;
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let cli = parse_cli();
    // In one process every endpoint is in-process: zenoh 1.10's start-up
    // bookkeeping misses a loopback link whose declarations arrive before its
    // connector learns the peer's id, waits out the scouting delay and warns
    // though the link is up. `ward up` keeps that module to errors, so a
    // warning in its log always means something is wrong; services that
    // connect across a network keep its warnings (a router not reached).
    let default_filter = match cli.cmd {
        Cmd::Up(_) => "info,zenoh=warn,zenoh::net::runtime::orchestrator=error",
        _ => "info,zenoh=warn",
    };
    let filter = || {
        tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter))
    };
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    {
        use tracing_subscriber::prelude::*;
        // A router also counts the access-control denials zenoh reports (at trace level).
        let denials = matches!(cli.cmd, Cmd::Router(_)).then(ward::router::DenialCounter::layer);
        tracing_subscriber::registry()
            .with(fmt.with_filter(filter()))
            .with(denials)
            .init();
    }
    match cli.cmd {
        Cmd::Eval(a) => {
            let world = load_world(&a.scenario)?;
            let mut train = a.train_episodes.map(|n| {
                let mut t = ward::train::TrainConfig::paper(n, a.delay.clone());
                t.world = world.clone();
                t.learner.ddpg.updates_per_transition = a.updates_per_transition;
                t.progress = true;
                t
            });
            let spid = spid_gains(&a.spid_gains, &world)?;
            if let Some(t) = train.as_mut() {
                t.spid = spid.clone();
            }
            let report = eval::run(&EvalConfig {
                trials: a.trials.unwrap_or(world.trial.trials),
                world: world.clone(),
                first_seed: a.seed,
                delay: a.delay.clone(),
                controllers: a.controllers,
                duration_s: a.duration_s.unwrap_or(world.trial.duration_s),
                threads: threads(a.threads),
                progress: true,
                spid,
                trace_dir: a.trace_dir,
                train,
                train_seeds: a.train_seeds,
                replay_study: a.replay_study,
                noise_study: a.noise_study,
                plots_dir: a.plots_dir,
                policy: match &a.policy {
                    Some(p) => Some(load_policy(p)?),
                    None => None,
                },
            })?;
            if let Some(path) = &a.json_out {
                std::fs::write(path, serde_json::to_vec_pretty(&report)?)
                    .with_context(|| format!("write {}", path.display()))?;
            }
            if a.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                print!("{}", ward::tables::table(&report));
            }
            Ok(())
        }
        Cmd::User(a) => user_cmd(a),
        Cmd::Audit(a) => audit_cmd(a),
        Cmd::Train(a) => {
            let mut cfg = ward::train::TrainConfig::paper(a.episodes, a.delay);
            cfg.world = load_world(&a.scenario)?;
            cfg.seed = a.seed;
            cfg.spid = spid_gains(&a.spid_gains, &cfg.world)?;
            cfg.learner.ddpg.noise.decay = a.noise_decay;
            if let Some(s0) = a.sigma0 {
                cfg.learner.ddpg.noise.sigma0 = s0;
            }
            cfg.learner.weighting = a.weighting;
            cfg.learner.ddpg.updates_per_transition = a.updates_per_transition;
            cfg.td3 = a.td3;
            cfg.progress = true;
            let (report, policy) = ward::train::train(&cfg)?;
            if let (Some(path), Some(p)) = (&a.policy_out, &policy) {
                let w = ward_rl::PolicyWeights::from_update(p)?;
                std::fs::write(path, serde_json::to_vec(&w)?)
                    .with_context(|| format!("write {}", path.display()))?;
            }
            if a.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                print!("{}", ward::train::table(&report));
            }
            Ok(())
        }
        Cmd::TuneSpid(a) => {
            let world = load_world(&a.scenario)?;
            let base = ward_robot_agent::spid::SpidGains::default();
            let (cands, best) =
                ward::tune::tune(&world, a.seeds, a.duration_s, threads(a.threads), &base)?;
            let text = toml::to_string_pretty(&best)?;
            let out = a.out.unwrap_or_else(|| {
                std::path::PathBuf::from(ward_robot_agent::spid_gains_file(&world.name))
            });
            let header = format!(
                "# SPID gains chosen by `ward tune-spid --scenario {} --seeds {} --duration-s {}` (grid search on training seeds 1001..; see services/ward/src/tune.rs).\n# Scenario sha256 {}\n# Best: {}\n",
                world.name,
                a.seeds,
                a.duration_s,
                world.sha256,
                cands.first().map(|c| serde_json::to_string(c).unwrap_or_default()).unwrap_or_default()
            );
            std::fs::write(&out, header + &text)
                .with_context(|| format!("write {}", out.display()))?;
            println!("wrote {}", out.display());
            Ok(())
        }
        cmd => {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()?;
            rt.block_on(async move {
                match cmd {
                    Cmd::Up(a) => {
                        let doors: Vec<String> =
                            a.zenoh_listen.into_iter().filter(|e| e != "none").collect();
                        embedded::check_free(&doors)?;
                        let mut sc = scenario(&a.common, false)?;
                        sc.dashboard = a.dash.config()?;
                        tracing::info!(
                            "ward up: site {} robot {} controller {} delay {} (Ctrl-C to stop)",
                            sc.site,
                            sc.robot,
                            sc.controller.as_str(),
                            a.common.delay
                        );
                        let stop = shutdown_on_ctrl_c();
                        let out = embedded::run_with_clients(&sc, &doors, stop, true).await?;
                        tracing::info!("stopped cleanly after {} control ticks", out.agent_ticks);
                        Ok(())
                    }
                    Cmd::Sim(a) => run_service("sim", a, None).await,
                    Cmd::SensorGateway(a) => run_service("sensor-gateway", a, None).await,
                    Cmd::TeleopGateway(a) => {
                        let d = a.dash.config()?;
                        run_service("teleop-gateway", a.service, d).await
                    }
                    Cmd::RobotAgent(a) => run_service("robot-agent", a, None).await,
                    Cmd::Learner(a) => run_service("learner", a, None).await,
                    Cmd::BenchDashboard(a) => ward::bench_dash::run(a).await,
                    Cmd::Router(a) => {
                        let stop = shutdown_on_ctrl_c();
                        ward::router::run(&a.zenoh.config(Some("router")), stop).await
                    }
                    Cmd::Probe(a) => {
                        let code = probe::run(
                            &a.zenoh.config(None),
                            a.site,
                            a.robot,
                            a.cmd,
                            shutdown_on_ctrl_c(),
                        )
                        .await?;
                        std::process::exit(code)
                    }
                    Cmd::Eval(_)
                    | Cmd::TuneSpid(_)
                    | Cmd::Train(_)
                    | Cmd::User(_)
                    | Cmd::Audit(_) => {
                        unreachable!("handled above")
                    }
                }
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// `deploy/ward.example.toml` loads for every service subcommand, its
    /// values parse as their flags, and it names every flag of every one.
    #[test]
    fn the_example_config_documents_every_flag_and_loads_for_every_service() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/ward.example.toml");
        let text = std::fs::read_to_string(&path).expect("deploy/ward.example.toml");
        let table: toml::Table = text.parse().expect("TOML");
        let cli = Cli::command();
        let mut missing = Vec::new();
        for name in ward::config_file::SERVICE_COMMANDS {
            let sub = cli.find_subcommand(name).expect("subcommand");
            for arg in sub.get_arguments() {
                let Some(long) = arg.get_long() else { continue };
                if ["config", "help", "version"].contains(&long) {
                    continue;
                }
                // Documented at the top or in any subcommand's table.
                let somewhere = table.contains_key(long)
                    || table
                        .values()
                        .any(|v| v.as_table().is_some_and(|t| t.contains_key(long)));
                if !somewhere {
                    missing.push(format!("{name} --{long}"));
                }
            }
            let argv: Vec<std::ffi::OsString> = ["ward", name].iter().map(Into::into).collect();
            let full = ward::config_file::apply_text(&cli, &argv, "example", &text, |_| false)
                .unwrap_or_else(|e| panic!("ward {name}: {e}"));
            assert!(full.len() > 2, "ward {name}: nothing set from the example");
            if let Err(e) = Cli::try_parse_from(&full) {
                panic!("ward {name} with the example's settings {full:?}: {e}");
            }
        }
        assert!(
            missing.is_empty(),
            "flags the example does not document: {missing:?}"
        );
    }

    /// Each node's file of the compose deployment loads for every service
    /// that node runs (its tables), each with a Zenoh user of its own.
    #[test]
    fn the_deployment_node_files_load_for_their_services() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/nodes");
        let cli = Cli::command();
        for node in ["ops", "ward", "compute"] {
            let text =
                std::fs::read_to_string(dir.join(format!("{node}.toml"))).expect("node file");
            let table: toml::Table = text.parse().expect("TOML");
            let services: Vec<&String> = table
                .iter()
                .filter(|(_, v)| v.is_table())
                .map(|(k, _)| k)
                .collect();
            assert!(
                services.iter().any(|s| *s == "router"),
                "{node}: no [router]"
            );
            for svc in services {
                let argv: Vec<std::ffi::OsString> =
                    ["ward", svc.as_str()].iter().map(Into::into).collect();
                let full = ward::config_file::apply_text(&cli, &argv, node, &text, |_| false)
                    .unwrap_or_else(|e| panic!("{node} {svc}: {e}"));
                let user = if svc == "router" {
                    format!("--zenoh-user=router-{node}")
                } else {
                    format!("--zenoh-user={svc}")
                };
                assert!(
                    full.iter().any(|a| a.to_str() == Some(user.as_str())),
                    "{node} {svc}: not {user} in {full:?}"
                );
                if let Err(e) = Cli::try_parse_from(&full) {
                    panic!("{node} {svc} with {full:?}: {e}");
                }
            }
        }
    }
}
