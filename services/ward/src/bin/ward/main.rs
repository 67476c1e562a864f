//! `ward`: one binary for every Ward service. `ward up` runs them all in one
//! process (the embedded default); `ward <service>` runs one of them, for a
//! deployment across nodes; `ward eval` evaluates controllers in simulation;
//! `ward router` is a node's Zenoh router and `ward probe` the deployment's
//! health checks and test instrument.

mod admin;
mod service_args;
mod study_args;

use anyhow::Context;
use clap::{Parser, Subcommand};
use ward::embedded;
use ward::eval::{self, EvalConfig};
use ward::probe;

use admin::{audit_cmd, keys_cmd, user_cmd, AuditArgs, KeysCmd, UserArgs};
use service_args::{
    run_service, scenario, shutdown_on_ctrl_c, ProbeArgs, RouterArgs, ServiceArgs, TeleopArgs,
    UpArgs,
};
use study_args::{load_policy, load_world, spid_gains, threads, EvalArgs, TrainArgs, TuneArgs};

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
        Cmd::Probe(a) => a.config.file.clone(),
        Cmd::User(a) => a.config.file.clone(),
        Cmd::Audit(a) => a.config.file.clone(),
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
    /// Operator keys: make them, and register their public halves with a robot.
    #[command(subcommand)]
    Keys(KeysCmd),
    /// Benchmark: many dashboard clients on the WebSocket while the control loop runs.
    BenchDashboard(ward::bench_dash::BenchArgs),
    /// Benchmark: the platform's deadlines, latencies, learner rate and cost for each fleet size.
    BenchFleet(ward::bench_fleet::BenchFleetArgs),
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
        Cmd::Up(_) | Cmd::BenchFleet(_) => {
            "info,zenoh=warn,zenoh::net::runtime::orchestrator=error"
        }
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
                let mut t = ward::train::TrainConfig::paper(n, a.train_delay.clone());
                t.world = world.clone();
                a.learner.apply(&mut t);
                t.progress = true;
                t
            });
            let spid = spid_gains(&a.spid_gains, &world)?;
            if let Some(t) = train.as_mut() {
                t.spid = spid.clone();
            }
            let cfg = EvalConfig {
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
                operator: a.learner.operator(),
                separation: a.separation,
                robots: a.robots.map(|n| n as usize),
            };
            if a.delay_sweep.is_empty() {
                let report = eval::run(&cfg)?;
                emit(&report, &a.json_out, a.json, ward::tables::table)
            } else {
                let report = ward::sweep::sweep(&cfg, &a.delay_sweep)?;
                emit(&report, &a.json_out, a.json, ward::sweep::table)
            }
        }
        Cmd::User(a) => user_cmd(a),
        Cmd::Audit(a) => audit_cmd(a),
        Cmd::Keys(c) => keys_cmd(c),
        Cmd::Train(a) => {
            let mut cfg = ward::train::TrainConfig::paper(a.episodes, a.delay);
            cfg.world = load_world(&a.scenario)?;
            cfg.seed = a.seed;
            cfg.spid = spid_gains(&a.spid_gains, &cfg.world)?;
            cfg.learner.ddpg.noise.decay = a.noise_decay;
            a.learner.apply(&mut cfg);
            cfg.learner.weighting = a.weighting;
            cfg.progress = true;
            let (report, policy) = match &a.learner_out {
                Some(path) => {
                    let (report, last, seed) = ward::train::train_seeded(&cfg)?;
                    std::fs::write(path, &seed)
                        .with_context(|| format!("write {}", path.display()))?;
                    (report, Some(last))
                }
                None => ward::train::train(&cfg)?,
            };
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
                        let metrics = ward::metrics_endpoint::parse_listen(&a.metrics_listen)?;
                        let mut sc = scenario(&a.common, false)?;
                        sc.dashboard = a.dash.config()?;
                        tracing::info!(
                            "ward up: site {} robots {} controller {} delay {} (Ctrl-C to stop)",
                            sc.site,
                            sc.fleet_ids()?
                                .iter()
                                .map(|r| r.as_str())
                                .collect::<Vec<_>>()
                                .join(","),
                            sc.controller.as_str(),
                            a.common.delay
                        );
                        let stop = shutdown_on_ctrl_c();
                        if let Some(addr) = metrics {
                            ward::metrics_endpoint::start(addr, stop.clone()).await?;
                        }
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
                    Cmd::BenchFleet(a) => ward::bench_fleet::run(a).await,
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
                    | Cmd::Audit(_)
                    | Cmd::Keys(_) => {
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

    /// `argv` of subcommand `name` parses, with a nested subcommand where
    /// `name` needs one.
    fn parses(name: &str, mut argv: Vec<std::ffi::OsString>) -> Result<Cli, clap::Error> {
        match name {
            "probe" => argv.push("wait".into()),
            "user" => argv.push("list".into()),
            "audit" => argv.push("check".into()),
            _ => {}
        }
        Cli::try_parse_from(argv)
    }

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
            if let Err(e) = parses(name, full.clone()) {
                panic!("ward {name} with the example's settings {full:?}: {e}");
            }
        }
        assert!(
            missing.is_empty(),
            "flags the example does not document: {missing:?}"
        );
    }

    /// Each node's file of the compose deployment loads for every service
    /// that node runs and for its health probe, and points them at the
    /// node's router.
    #[test]
    fn the_deployment_node_files_load_for_their_services() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/nodes");
        let cli = Cli::command();
        let nodes: [(&str, &[&str]); 3] = [
            (
                "ops",
                &["router", "teleop-gateway", "probe", "user", "audit"],
            ),
            (
                "ward",
                &["router", "sim", "sensor-gateway", "robot-agent", "probe"],
            ),
            ("compute", &["router", "learner", "probe"]),
        ];
        for (node, services) in nodes {
            let text =
                std::fs::read_to_string(dir.join(format!("{node}.toml"))).expect("node file");
            for svc in services {
                let argv: Vec<std::ffi::OsString> = ["ward", svc].iter().map(Into::into).collect();
                let full = ward::config_file::apply_text(&cli, &argv, node, &text, |_| false)
                    .unwrap_or_else(|e| panic!("{node} {svc}: {e}"));
                let want = match *svc {
                    "router" => "--zenoh-config=/etc/ward/zenoh/router.json5",
                    "user" => "--users-file=/var/lib/ward/audit/users.toml",
                    "audit" => "--audit-db=/var/lib/ward/audit/audit.db",
                    _ => "--zenoh-config=/etc/ward/zenoh/client.json5",
                };
                assert!(
                    full.iter().any(|a| a.to_str() == Some(want)),
                    "{node} {svc}: not {want} in {full:?}"
                );
                if let Err(e) = parses(svc, full.clone()) {
                    panic!("{node} {svc} with {full:?}: {e}");
                }
            }
        }
    }
}

/// A study's report: pretty JSON to `json_out` if asked, then one JSON line
/// on stdout (`json`) or the table for people.
fn emit<R: serde::Serialize>(
    report: &R,
    json_out: &Option<std::path::PathBuf>,
    json: bool,
    table: impl FnOnce(&R) -> String,
) -> anyhow::Result<()> {
    if let Some(path) = json_out {
        std::fs::write(path, serde_json::to_vec_pretty(report)?)
            .with_context(|| format!("write {}", path.display()))?;
    }
    if json {
        println!("{}", serde_json::to_string(report)?);
    } else {
        print!("{}", table(report));
    }
    Ok(())
}
