//! `ward up`, the embedded default: every service in one process, each with
//! its own real Zenoh session (peer mode, loopback, multicast scouting off,
//! explicit endpoints in a full mesh). The same function runs a lockstep
//! trial over Zenoh for the equivalence test.

use std::time::Duration;

use tokio::sync::watch;
use ward_proto::{decode, Id, Keys, Telemetry};
use ward_runtime::{
    open_session, run_task, Outbox, Rejections, RunOptions, Task, TaskId, ZenohConfig,
};
use ward_sim_service::TickRecord;

use crate::trial::Trial;

/// Handles on what the services count, readable while they run.
#[derive(Debug, Clone)]
pub struct Handles {
    pub sim: Rejections,
    pub sensors: Rejections,
    pub teleop: Rejections,
    pub agent: Rejections,
    /// The first robot's ground truth.
    pub trace: ward_sim_service::Trace,
    /// Every robot's, in the fleet's order.
    pub traces: Vec<ward_sim_service::Trace>,
}

/// What a finished run leaves behind.
pub struct Outcome {
    /// The first robot's ground truth.
    pub trace: Vec<TickRecord>,
    /// Every robot's, in the fleet's order.
    pub traces: Vec<Vec<TickRecord>>,
    pub handles: Handles,
    pub agent_ticks: u64,
}

/// Logs a one-line status of the robot every `every` telemetry frames.
struct Monitor {
    id: TaskId,
    key: String,
    every: u64,
    n: u64,
}

impl Task for Monitor {
    fn id(&self) -> &TaskId {
        &self.id
    }
    fn subscriptions(&self) -> Vec<String> {
        vec![self.key.clone()]
    }
    fn on_message(&mut self, key: &str, payload: &[u8], _out: &mut Outbox) {
        self.n += 1;
        if self.n % self.every != 0 {
            return;
        }
        if let Ok(env) = decode::<Telemetry>(&Keys::strip_netem(key), payload) {
            let t = env.body;
            let age = t
                .last_cmd
                .map_or_else(|| "none".to_string(), |c| format!("{:.1}s", c.age_s));
            tracing::info!(
                target: "ward::status",
                "t={:.0}s robot={} ({:.1},{:.1}) v={:.2} m/s target={:.2} plan={:.2} controller={} goal={:?} leg {:.0}/{:.0} m last_cmd_age={} safety={:?} estop={} policy={}",
                t.t_s, t.robot, t.pose.x_m, t.pose.y_m, t.v_mps, t.v_target_mps, t.v_plan_mps,
                t.controller.as_str(), t.goal, t.route_s_m, t.route_len_m, age, t.safety, t.estop,
                t.policy_version.map_or_else(|| "none".to_string(), |v| format!("v{v}"))
            );
        }
    }
}

/// Runs the scenario's five services (plus a status monitor) on their own
/// Zenoh sessions until `shutdown` or, with a duration, the end of the trial.
pub async fn run(
    scenario: &Trial,
    shutdown: watch::Receiver<bool>,
    log_status: bool,
) -> anyhow::Result<Outcome> {
    run_with_clients(scenario, &[], shutdown, log_status).await
}

/// Where `ward up` lets other Zenoh clients in by default (`proto/README.md`).
pub const CLIENT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Like [`run`], with the status monitor's session also listening on
/// `client_endpoints`: the door for clients outside the process (peers or
/// clients of any language), which then reach every service through it.
pub async fn run_with_clients(
    scenario: &Trial,
    client_endpoints: &[String],
    shutdown: watch::Receiver<bool>,
    log_status: bool,
) -> anyhow::Result<Outcome> {
    let mut mesh = ZenohConfig::loopback_mesh(peers(scenario.fleet_size()))?;
    mesh[MONITOR_PEER]
        .listen
        .extend(client_endpoints.iter().cloned());
    run_on(scenario, &mesh, shutdown, log_status).await
}

/// Fails with a clear error if a `tcp/HOST:PORT` endpoint's port is taken
/// (zenoh's own error names neither the port nor the likely cause).
pub fn check_free(endpoints: &[String]) -> anyhow::Result<()> {
    for e in endpoints {
        let Some(addr) = e.strip_prefix("tcp/") else {
            continue;
        };
        let addr = addr.split('#').next().unwrap_or(addr);
        if let Err(err) = std::net::TcpListener::bind(addr) {
            anyhow::bail!(
                "cannot listen for Zenoh clients on {e}: {err} (is another `ward up` or a zenohd running? \
                 --zenoh-listen tcp/127.0.0.1:PORT picks another port, --zenoh-listen none opens none)"
            );
        }
    }
    Ok(())
}

/// Index in the mesh of the status monitor's session (the one clients join).
const MONITOR_PEER: usize = 4;

/// Sessions `run` opens for one robot: sim, sensor gateway, teleop gateway,
/// robot agent, status monitor, learner.
pub const PEERS: usize = 6;

/// Sessions `run` opens for a fleet of `robots`: [`PEERS`], then a teleop
/// gateway and a robot agent for each robot after the first.
pub fn peers(robots: usize) -> usize {
    PEERS + 2 * robots.saturating_sub(1)
}

/// Like [`run`] on the first [`PEERS`] configs of `mesh` (a test may keep more
/// configs of the same mesh for sessions of its own).
pub async fn run_on(
    scenario: &Trial,
    mesh: &[ZenohConfig],
    shutdown: watch::Receiver<bool>,
    log_status: bool,
) -> anyhow::Result<Outcome> {
    run_observed(scenario, mesh, shutdown, log_status, |_| ()).await
}

/// Like [`run_on`], handing `observe` the services' counters before they
/// start, so that a caller can read them while the services run.
pub async fn run_observed(
    scenario: &Trial,
    mesh: &[ZenohConfig],
    mut shutdown: watch::Receiver<bool>,
    log_status: bool,
    observe: impl FnOnce(&Handles),
) -> anyhow::Result<Outcome> {
    let fleet = scenario.fleet_size();
    anyhow::ensure!(
        mesh.len() >= peers(fleet),
        "need {} zenoh configs for {fleet} robots, got {}",
        peers(fleet),
        mesh.len()
    );
    let mut tasks = scenario.build(scenario.world.mission())?;
    // The dashboard draws the route the robots drive (a fleet's: its lanes).
    let mission = match fleet {
        1 => scenario.world.mission(),
        _ => scenario.world.mission().fleet_lanes(),
    };
    let others = std::mem::take(&mut tasks.others);
    let netem = tasks.netem.take();
    let learner_task = scenario.learner()?;
    let handles = Handles {
        sim: tasks.sim.rejections.clone(),
        sensors: tasks.sensors.rejections.clone(),
        teleop: tasks.teleop.rejections.clone(),
        agent: tasks.agent.rejections.clone(),
        trace: tasks.sim.trace(),
        traces: tasks.sim.traces(),
    };
    observe(&handles);
    let mut sessions = Vec::new();
    for cfg in &mesh[..PEERS] {
        sessions.push(open_session(cfg).await?);
    }
    let mut fleet_sessions = Vec::new();
    for cfg in &mesh[PEERS..peers(fleet)] {
        fleet_sessions.push(open_session(cfg).await?);
    }
    let keys = Keys::new(scenario.site.clone());
    let main = Id::new("main")?;
    let teleop_service = Id::new(ward_teleop_gateway::SERVICE)?;
    let agent_service = Id::new(ward_robot_agent::SERVICE)?;
    let mut awaited = vec![
        keys.alive(&Id::new(ward_sensor_gateway::SERVICE)?, &main),
        keys.alive(&teleop_service, &tasks.teleop.id().instance),
        keys.alive(&agent_service, &scenario.robot),
    ];
    if let Some(n) = &netem {
        awaited.push(keys.alive(&n.id().service, &n.id().instance));
    }
    for (teleop, agent) in &others {
        awaited.push(keys.alive(&teleop_service, &teleop.id().instance));
        awaited.push(keys.alive(&agent_service, &agent.id().instance));
    }
    let lock = scenario.lockstep;
    let plain = RunOptions {
        lockstep: lock,
        ..RunOptions::default()
    };
    // The sim starts the clock only once every other service is listening.
    let sim_opts = RunOptions {
        lockstep: lock,
        await_alive: awaited,
        settle: Duration::from_millis(300),
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let s0 = sessions[0].clone();
    let s1 = sessions[1].clone();
    let s2 = sessions[2].clone();
    let s3 = sessions[3].clone();
    let s4 = sessions[4].clone();
    let s5 = sessions[5].clone();
    // The learner trains in its handlers: on a thread of its own, so that
    // training never holds a worker the control tasks wait for.
    let learner = ward_runtime::zenoh_rt::spawn_task_thread(
        "ward-learner",
        s5,
        learner_task,
        plain.clone(),
        stop_rx.clone(),
    )?;
    let sensors = tokio::spawn({
        let rx = stop_rx.clone();
        let o = plain.clone();
        async move { run_task(&s1, tasks.sensors, o, rx).await.map(|_| ()) }
    });
    let dashboard = scenario.dashboard.clone();
    let mut teleop = tokio::spawn({
        let rx = stop_rx.clone();
        let o = plain.clone();
        async move {
            match dashboard {
                Some(d) if !lock => {
                    ward_teleop_gateway::run(&s2, tasks.teleop.into_inner(), mission, d, o, rx)
                        .await
                        .map(|_| ())
                }
                _ => run_task(&s2, tasks.teleop, o, rx).await.map(|_| ()),
            }
        }
    });
    let agent = tokio::spawn({
        let rx = stop_rx.clone();
        let o = plain.clone();
        async move { run_task(&s3, tasks.agent, o, rx).await }
    });
    // The fleet's other robots: a teleop gateway and an agent each, on their own sessions.
    let mut fleet_tasks = Vec::new();
    for (k, (teleop, agent)) in others.into_iter().enumerate() {
        let (st, sa) = (
            fleet_sessions[2 * k].clone(),
            fleet_sessions[2 * k + 1].clone(),
        );
        let (rx, o) = (stop_rx.clone(), plain.clone());
        fleet_tasks.push(tokio::spawn(async move {
            run_task(&st, teleop, o, rx).await.map(|_| ())
        }));
        let (rx, o) = (stop_rx.clone(), plain.clone());
        fleet_tasks.push(tokio::spawn(async move {
            run_task(&sa, agent, o, rx).await.map(|_| ())
        }));
    }
    let monitor = tokio::spawn({
        let rx = stop_rx.clone();
        // The robot's own view, live (the operator's copy arrives a downlink delay later).
        let key = keys.robot_telemetry(&scenario.robot);
        let m = Monitor {
            id: TaskId::new("monitor", "main")?,
            key,
            every: if log_status { 50 } else { u64::MAX },
            n: 0,
        };
        async move {
            run_task(&s4, m, RunOptions::default(), rx)
                .await
                .map(|_| ())
        }
    });
    // The network emulator beside the world, on its session.
    let netem = netem.map(|n| {
        let (rx, o, s) = (stop_rx.clone(), plain.clone(), s0.clone());
        tokio::spawn(async move { run_task(&s, n, o, rx).await.map(|_| ()) })
    });
    let mut sim = tokio::spawn({
        let rx = stop_rx.clone();
        async move { run_task(&s0, tasks.sim, sim_opts, rx).await.map(|_| ()) }
    });
    // Until the trial ends, we are told to stop, or the teleop gateway fails
    // (e.g. its dashboard cannot listen): the sim would wait for it forever.
    let mut teleop_early = None;
    let sim_result = tokio::select! {
        r = &mut sim => Some(r),
        r = &mut teleop => { teleop_early = Some(r); None }
        _ = async { while shutdown.changed().await.is_ok() { if *shutdown.borrow() { break; } } } => None,
    };
    let _ = stop_tx.send(true);
    let teleop_result = match teleop_early {
        Some(r) => r,
        None => teleop.await,
    };
    teleop_result??;
    let sim_result = match sim_result {
        Some(r) => r,
        None => sim.await,
    };
    sim_result??;
    sensors.await??;
    if let Some(n) = netem {
        n.await??;
    }
    let agent = agent.await??;
    for t in fleet_tasks {
        t.await??;
    }
    monitor.await??;
    learner.await??;
    for s in sessions.into_iter().chain(fleet_sessions) {
        s.close()
            .await
            .map_err(|e| anyhow::anyhow!("close session: {e}"))?;
    }
    let trace = handles
        .trace
        .lock()
        .map_err(|_| anyhow::anyhow!("trace lock poisoned"))?
        .clone();
    let mut traces = Vec::with_capacity(handles.traces.len());
    for t in &handles.traces {
        traces.push(
            t.lock()
                .map_err(|_| anyhow::anyhow!("trace lock poisoned"))?
                .clone(),
        );
    }
    Ok(Outcome {
        trace,
        traces,
        agent_ticks: agent.ticks,
        handles,
    })
}
