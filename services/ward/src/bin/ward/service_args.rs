//! The flags of the subcommands that run services (`up`, each service,
//! `router`, `probe`) and how they become a trial and a running service.

use std::sync::Arc;

use anyhow::Context;
use clap::Args;
use tokio::sync::watch;
use ward::probe::ProbeCmd;
use ward::trial::Trial;
use ward_proto::{ControllerKind, Id};
use ward_runtime::{open_session, run_task, RunOptions, ZenohConfig};
use ward_sim::DelayProfile;

use crate::study_args::{load_world, spid_gains};

#[derive(Args, Clone)]
pub(crate) struct DashArgs {
    /// Address the operator dashboard listens on.
    #[arg(long, env = "WARD_HTTP_LISTEN", default_value = "127.0.0.1:8080")]
    pub(crate) http_listen: std::net::SocketAddr,
    /// Do not serve the dashboard.
    #[arg(long, env = "WARD_NO_DASHBOARD")]
    pub(crate) no_dashboard: bool,
    /// Dashboard users file (TOML, argon2 hashes; see `ward user`).
    #[arg(long, env = "WARD_USERS_FILE", default_value = "ward-data/users.toml")]
    pub(crate) users_file: std::path::PathBuf,
    /// Audit trail database (SQLite).
    #[arg(long, env = "WARD_AUDIT_DB", default_value = "ward-data/audit.db")]
    pub(crate) audit_db: std::path::PathBuf,
    /// Days the audit trail keeps a sealed (daily) segment before deleting it
    /// whole; what remains still verifies (`ward audit verify`).
    #[arg(long, env = "WARD_AUDIT_RETENTION_DAYS", default_value_t = 90.0,
          value_parser = retention_days)]
    pub(crate) audit_retention_days: f64,
    /// Further origins the dashboard accepts (e.g. a reverse proxy's https://host); repeatable.
    #[arg(long, env = "WARD_HTTP_ALLOWED_ORIGINS", value_delimiter = ',')]
    pub(crate) http_allowed_origin: Vec<String>,
    /// Host names the dashboard answers to besides IP addresses and localhost
    /// (e.g. `ward.hospital.local`); a request for any other `Host` gets 421
    /// (the guard against DNS rebinding); repeatable.
    #[arg(long, env = "WARD_HTTP_ALLOWED_HOSTS", value_delimiter = ',')]
    pub(crate) http_allowed_host: Vec<String>,
    /// Mark the session cookie Secure (when served behind a TLS-terminating
    /// proxy; implied by --http-tls-cert).
    #[arg(long, env = "WARD_HTTP_SECURE_COOKIE")]
    pub(crate) http_secure_cookie: bool,
    /// Serve the dashboard over HTTPS with this certificate chain (PEM, leaf
    /// first; the deployment's from deploy/certs.sh, or the hospital's own);
    /// needs --http-tls-key. The cookie is then Secure and every answer carries HSTS.
    #[arg(long, env = "WARD_HTTP_TLS_CERT", requires = "http_tls_key")]
    pub(crate) http_tls_cert: Option<std::path::PathBuf>,
    /// The private key of --http-tls-cert (PEM).
    #[arg(long, env = "WARD_HTTP_TLS_KEY", requires = "http_tls_cert")]
    pub(crate) http_tls_key: Option<std::path::PathBuf>,
}

impl DashArgs {
    /// The dashboard's config; creates the first admin (its password in an owner-only file) if there are no users.
    pub(crate) fn config(&self) -> anyhow::Result<Option<ward_teleop_gateway::DashboardConfig>> {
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
        if let Some(file) = ward_teleop_gateway::users::bootstrap_admin(&self.users_file)? {
            // The password goes to an owner-only file, never to a log (`docker logs` keeps stdout).
            println!(
                "Dashboard first start: created user `admin`; its password is in {} (owner-only).\n  The dashboard asks for a new one at the first login; then delete that file.",
                file.display()
            );
        }
        let scheme = if self.http_tls_cert.is_some() {
            "https"
        } else {
            "http"
        };
        println!("Dashboard: {scheme}://{}/", self.http_listen);
        let mut c = ward_teleop_gateway::DashboardConfig::new(
            self.http_listen,
            self.users_file.clone(),
            self.audit_db.clone(),
        );
        c.audit_policy = ward_teleop_gateway::audit::AuditPolicy::days(self.audit_retention_days);
        c.allowed_origins = self.http_allowed_origin.clone();
        c.allowed_hosts = self.http_allowed_host.clone();
        c.secure_cookie = self.http_secure_cookie;
        if let (Some(cert), Some(key)) = (&self.http_tls_cert, &self.http_tls_key) {
            let files = ward_teleop_gateway::http::tls::TlsFiles {
                cert: cert.clone(),
                key: key.clone(),
            };
            // A bad certificate stops the start here, with the file named.
            ward_teleop_gateway::http::tls::acceptor(&files)?;
            c.tls = Some(files);
        }
        Ok(Some(c))
    }
}

/// A retention of at least one day (a segment is a day), at most 100 years.
fn retention_days(s: &str) -> Result<f64, String> {
    let d: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    if (1.0..=36_500.0).contains(&d) {
        Ok(d)
    } else {
        Err(format!(
            "{d} days: the retention must be between 1 and 36500 days"
        ))
    }
}

#[derive(Args)]
pub(crate) struct TeleopArgs {
    #[command(flatten)]
    pub(crate) service: ServiceArgs,
    #[command(flatten)]
    pub(crate) dash: DashArgs,
}

/// `--config FILE`, on the subcommands that run a service.
#[derive(Args, Clone)]
pub(crate) struct ConfigArg {
    /// Settings file (TOML): every flag is a key (`http-listen =
    /// "0.0.0.0:8080"`), a `[subcommand]` table applies to that one alone;
    /// flags and WARD_* variables win over it (deploy/ward.example.toml).
    #[arg(long = "config", env = "WARD_CONFIG")]
    pub(crate) file: Option<std::path::PathBuf>,
}

#[derive(Args, Clone)]
pub(crate) struct Common {
    #[command(flatten)]
    pub(crate) config: ConfigArg,
    /// World scenario: a shipped one (busy, paper) or a TOML file (sim/scenarios/README.md).
    #[arg(long, env = "WARD_SCENARIO", default_value = ward_sim::scenario::DEFAULT_SCENARIO)]
    pub(crate) scenario: String,
    /// Site id (first key chunk after `ward/`).
    #[arg(long, env = "WARD_SITE", default_value = "gh1")]
    pub(crate) site: Id,
    /// Robot id: the robot this service is for (`ward up`: the dashboard's;
    /// in a fleet of r1…rN, any of them).
    #[arg(long, env = "WARD_ROBOT", default_value = "r1")]
    pub(crate) robot: Id,
    /// Robots in the ward (default: the scenario's `[fleet] robots`, 1 unless
    /// it says): `r1`, `r2`, … `ward up` runs a teleop gateway, a robot agent
    /// and a Zenoh session for each; in a deployment the simulator drives them
    /// all, the learner learns from all of them, and each robot's agent and
    /// teleop gateway run apart (`--robot`).
    #[arg(long, env = "WARD_ROBOTS", value_parser = clap::value_parser!(u32).range(1..=50))]
    pub(crate) robots: Option<u32>,
    /// Seed of the simulated world.
    #[arg(long, env = "WARD_SEED", default_value_t = 1)]
    pub(crate) seed: u64,
    /// Speed controller: ddpg (the learned one, from the policy shipped for
    /// the scenario), spid (the baseline), predictor (the model-based
    /// compensator), naive or oracle.
    #[arg(long, env = "WARD_CONTROLLER", default_value = "ddpg")]
    pub(crate) controller: ControllerKind,
    /// Uplink/downlink delay profile, e.g. `30`, `ramp:0:30:600,jitter:0.5,loss:0.2`.
    #[arg(long, env = "WARD_DELAY", default_value = "30")]
    pub(crate) delay: DelayProfile,
    /// Where the operator link's delay comes from: `emulated` (the sim's
    /// network emulator carries commands and reports, with `--delay`) or
    /// `direct` (the bus itself: a robot on the hospital's own network).
    #[arg(long, env = "WARD_NETWORK", value_enum, default_value = "emulated")]
    pub(crate) network: ward::deployment::Network,
    /// Who drives a robot no one at a dashboard holds: `scripted` (the
    /// sim's scripted operator) or `people` (no one: only the dashboard drives).
    #[arg(long, env = "WARD_OPERATORS", value_enum, default_value = "scripted")]
    pub(crate) operators: ward::deployment::Operators,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long, env = "WARD_DURATION_S")]
    pub(crate) duration_s: Option<f64>,
    /// SPID gains file (TOML); default: the tuned gains shipped in the binary.
    #[arg(long, env = "WARD_SPID_GAINS")]
    pub(crate) spid_gains: Option<std::path::PathBuf>,
    /// Learner checkpoint file: saved every 1000 updates, resumed from at start.
    #[arg(long, env = "WARD_LEARNER_CHECKPOINT")]
    pub(crate) learner_checkpoint: Option<std::path::PathBuf>,
    /// Robot agent state folder (last good policy, unacknowledged experience), kept across restarts.
    #[arg(long, env = "WARD_AGENT_STATE_DIR")]
    pub(crate) agent_state_dir: Option<std::path::PathBuf>,
    /// Learner: publish the actor every this many gradient updates.
    #[arg(long, env = "WARD_PUBLISH_EVERY_UPDATES", default_value_t = 200)]
    pub(crate) publish_every_updates: u64,
    /// Learner: transitions to collect before the first update (default: the paper's 1000,
    /// 500 s of driving; the chaos test lowers it so faults hit a robot driving `ddpg`).
    #[arg(long, env = "WARD_LEARNER_WARMUP_TRANSITIONS")]
    pub(crate) learner_warmup_transitions: Option<u64>,
    /// Robot agent: keep clear of the people the camera tracks (walking pace within
    /// 1 m of a person ahead, a stop 0.25 m short of one in the way).
    #[arg(long, env = "WARD_SEPARATION")]
    pub(crate) separation: bool,
    /// Learner: stage each new policy version at this robot first, and give
    /// it to the rest of the fleet only after the canary drove it
    /// --rollout-watch-s without a regression or a stall (default: the first
    /// robot of a fleet; one robot: no staging).
    #[arg(long, env = "WARD_ROLLOUT_CANARY")]
    pub(crate) rollout_canary: Option<Id>,
    /// Learner: how long the canary drives a new version before the rest get it, s.
    #[arg(long, env = "WARD_ROLLOUT_WATCH_S", default_value_t = 300.0)]
    pub(crate) rollout_watch_s: f64,
    /// Teleop gateway: the operator key (PKCS#8 PEM, `ward keys new`) that seals
    /// E-stop releases and mode changes. With neither this nor
    /// --trusted-operator-keys (`ward up`), a key is made at start and the
    /// in-process robot trusts it.
    #[arg(long, env = "WARD_OPERATOR_KEY")]
    pub(crate) operator_key: Option<std::path::PathBuf>,
    /// Robot agent: the folder of operator public keys (`*.pub`, `ward keys
    /// trust`) whose seal releases the E-stop and changes the mode.
    #[arg(long, env = "WARD_TRUSTED_OPERATOR_KEYS")]
    pub(crate) trusted_operator_keys: Option<std::path::PathBuf>,
    /// Learner: the key (PKCS#8 PEM) that seals every policy it publishes.
    #[arg(long, env = "WARD_LEARNER_KEY")]
    pub(crate) learner_key: Option<std::path::PathBuf>,
    /// Robot agent: the folder of learner public keys (`*.pub`) whose seal a
    /// policy from the bus must carry.
    #[arg(long, env = "WARD_TRUSTED_LEARNER_KEYS")]
    pub(crate) trusted_learner_keys: Option<std::path::PathBuf>,
    /// Robot agent: the robot's key (PKCS#8 PEM) that seals its experience.
    #[arg(long, env = "WARD_ROBOT_KEY")]
    pub(crate) robot_key: Option<std::path::PathBuf>,
    /// Learner: the folder of the fleet's robot public keys, one `<robot>.pub`
    /// per robot id; a batch is taken only under its own robot's key.
    #[arg(long, env = "WARD_TRUSTED_ROBOT_KEYS")]
    pub(crate) trusted_robot_keys: Option<std::path::PathBuf>,
}

#[derive(Args)]
pub(crate) struct UpArgs {
    #[command(flatten)]
    pub(crate) common: Common,
    #[command(flatten)]
    pub(crate) dash: DashArgs,
    /// Where other Zenoh clients (another language's, `ward probe`) join the
    /// running services, e.g. `tcp/0.0.0.0:7447`; repeatable; `none`: no
    /// door, the services talk only among themselves.
    #[arg(
        long,
        env = "WARD_ZENOH_LISTEN",
        value_delimiter = ',',
        default_value = ward::embedded::CLIENT_ENDPOINT
    )]
    pub(crate) zenoh_listen: Vec<String>,
    /// Where the whole process's Prometheus metrics are served
    /// (`GET /metrics`); `none`: nowhere.
    #[arg(long, env = "WARD_METRICS_LISTEN", default_value = ward::metrics_endpoint::DEFAULT_LISTEN)]
    pub(crate) metrics_listen: String,
}

#[derive(Args)]
pub(crate) struct ServiceArgs {
    #[command(flatten)]
    pub(crate) common: Common,
    #[command(flatten)]
    pub(crate) zenoh: ZenohArgs,
    /// Where this service's Prometheus metrics are served (`GET /metrics`),
    /// e.g. 0.0.0.0:9464; none by default.
    #[arg(long, env = "WARD_METRICS_LISTEN", default_value = "none")]
    pub(crate) metrics_listen: String,
}

#[derive(Args)]
pub(crate) struct RouterArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArg,
    #[command(flatten)]
    pub(crate) zenoh: ZenohArgs,
}

#[derive(Args)]
pub(crate) struct ProbeArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArg,
    /// Site id.
    #[arg(long, env = "WARD_SITE", default_value = "gh1")]
    pub(crate) site: Id,
    /// Robot id.
    #[arg(long, env = "WARD_ROBOT", default_value = "r1")]
    pub(crate) robot: Id,
    #[command(flatten)]
    pub(crate) zenoh: ZenohArgs,
    #[command(subcommand)]
    pub(crate) cmd: ProbeCmd,
}

#[derive(Args)]
pub(crate) struct ZenohArgs {
    /// Zenoh mode: peer, client or router.
    #[arg(long, env = "WARD_ZENOH_MODE", default_value = "peer")]
    pub(crate) mode: String,
    /// Endpoints to listen on (e.g. tcp/0.0.0.0:7447); repeatable.
    #[arg(long, env = "WARD_ZENOH_LISTEN", value_delimiter = ',')]
    pub(crate) listen: Vec<String>,
    /// Endpoints to connect to (e.g. tcp/router:7447); repeatable.
    #[arg(long, env = "WARD_ZENOH_CONNECT", value_delimiter = ',')]
    pub(crate) connect: Vec<String>,
    /// A zenoh JSON5 config file (TLS, ACL, ...); the flags above override it.
    #[arg(long, env = "WARD_ZENOH_CONFIG")]
    pub(crate) zenoh_config: Option<std::path::PathBuf>,
    /// Zenoh user name (user/password authentication to the router).
    #[arg(long, env = "WARD_ZENOH_USER")]
    pub(crate) zenoh_user: Option<String>,
    /// File holding the Zenoh password (first line).
    #[arg(long, env = "WARD_ZENOH_PASSWORD_FILE")]
    pub(crate) zenoh_password_file: Option<std::path::PathBuf>,
}

impl ZenohArgs {
    pub(crate) fn config(self, mode: Option<&str>) -> ZenohConfig {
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

pub(crate) fn scenario(c: &Common, lockstep: bool) -> anyhow::Result<Trial> {
    let mut s = Trial::new(c.seed, c.controller, c.delay.clone());
    s.world = load_world(&c.scenario)?;
    s.site = c.site.clone();
    s.robot = c.robot.clone();
    s.robots = c.robots.map(|n| n as usize);
    s.lockstep = lockstep;
    s.network = c.network;
    s.operators = c.operators;
    s.duration_s = c.duration_s;
    s.spid = spid_gains(&c.spid_gains, &s.world)?;
    s.learner_checkpoint = c.learner_checkpoint.clone();
    s.agent_state_dir = c.agent_state_dir.clone();
    s.separation = c.separation;
    s.rollout_canary = c.rollout_canary.clone();
    s.rollout_watch_s = c.rollout_watch_s;
    let t = &mut s.trust;
    let key = |f: &Option<std::path::PathBuf>| f.as_deref().map(ward::keys::load_key).transpose();
    let folder = |d: &Option<std::path::PathBuf>, what: &str| {
        d.as_deref()
            .map(|d| {
                let keys = ward::keys::load_trusted(d)?;
                tracing::info!(dir = %d.display(), keys = keys.len(), "{what} keys trusted");
                anyhow::Ok(keys)
            })
            .transpose()
    };
    t.operator_key = key(&c.operator_key)?;
    t.learner_key = key(&c.learner_key)?;
    t.robot_key = key(&c.robot_key)?;
    t.trusted_operators = folder(&c.trusted_operator_keys, "operator")?;
    t.trusted_learners = folder(&c.trusted_learner_keys, "learner")?;
    t.trusted_robots = c
        .trusted_robot_keys
        .as_deref()
        .map(ward::keys::load_trusted_robots)
        .transpose()?;
    let mut lc = ward::train::learner_config();
    lc.publish_every_updates = c.publish_every_updates;
    if let Some(n) = c.learner_warmup_transitions {
        lc.warmup_transitions = n;
    }
    s.learner_cfg = Some(lc);
    // The learned controller starts from the policy shipped for this world
    // (the learner from its seed) when there is one; without, SPID drives
    // until the learner's first policy.
    if c.controller == ControllerKind::Ddpg {
        match ward::shipped::for_scenario(&s.world.name)? {
            Some((policy, seed)) => {
                s.policy = Some(policy);
                s.learner_seed = Some(seed);
            }
            None => tracing::info!(
                scenario = s.world.name,
                "no policy shipped for this scenario: SPID drives until the learner's first"
            ),
        }
    }
    Ok(s)
}

/// Turns true on Ctrl-C or SIGTERM (`docker stop`: a container's PID 1 gets
/// no default signal handling, so without this it would be killed after 10 s).
pub(crate) fn shutdown_on_ctrl_c() -> watch::Receiver<bool> {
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

pub(crate) async fn run_service(
    which: &str,
    a: ServiceArgs,
    dash: Option<ward_teleop_gateway::DashboardConfig>,
) -> anyhow::Result<()> {
    let sc = scenario(&a.common, false)?;
    let mission = sc.world.mission();
    let zc = a.zenoh.config(None);
    let stop = shutdown_on_ctrl_c();
    if let Some(addr) = ward::metrics_endpoint::parse_listen(&a.metrics_listen)? {
        ward::metrics_endpoint::start(addr, stop.clone()).await?;
    }
    let session = open_session(&zc).await?;
    let o = RunOptions::default();
    // Each service builds only its own task.
    match which {
        "sim" => {
            // The world and, beside it, the emulated network, which stops with it.
            let world = sc.world_task(sc.driven(Arc::clone(&mission)))?;
            let (net_stop, net_rx) = watch::channel(false);
            let netem = sc.netem_task()?.map(|n| {
                let (s, o) = (session.clone(), o.clone());
                tokio::spawn(async move { run_task(&s, n, o, net_rx).await.map(|_| ()) })
            });
            let ran = run_task(&session, world, o, stop).await.map(|_| ());
            let _ = net_stop.send(true);
            if let Some(n) = netem {
                n.await??;
            }
            ran?
        }
        "sensor-gateway" => run_task(&session, sc.sensor_task(Arc::clone(&mission))?, o, stop)
            .await
            .map(|_| ())?,
        "teleop-gateway" => {
            let teleop = sc.teleop_task(sc.own_index()?, &sc.robot)?;
            match dash {
                Some(d) => {
                    ward_teleop_gateway::run(&session, teleop.into_inner(), mission, d, o, stop)
                        .await
                        .map(|_| ())?
                }
                None => run_task(&session, teleop, o, stop).await.map(|_| ())?,
            }
        }
        "learner" => run_task(&session, sc.learner()?, o, stop)
            .await
            .map(|_| ())?,
        _ => {
            let agent = sc.agent_task(sc.own_index()?, &sc.robot, sc.driven(mission))?;
            run_task(&session, agent, o, stop).await.map(|_| ())?
        }
    }
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("close: {e}"))?;
    Ok(())
}
