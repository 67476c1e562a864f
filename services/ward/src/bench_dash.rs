//! `ward bench-dashboard`: the embedded platform in real time with its
//! dashboard, first with no dashboard client (the reference), then with N
//! WebSocket clients receiving the live frames. It reports, for each phase,
//! the control loop's deadlines (every `hw/state` tick must be answered by an
//! `hw/actuation` within the 0.1 s tick, as seen by a bus observer), the
//! CPU used (server and clients apart: clients run on their own named
//! threads), and for the clients the latency from the robot's telemetry
//! publication (observed on the bus) to each client's receipt of that tick's
//! frame, and the frame rate each client got.
//!
//! The clients are WebSocket clients in this process (tokio-tungstenite),
//! parsing every frame as JSON as the page does, not browsers.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio::sync::watch;
use ward_proto::{decode, Actuation, ControllerKind, HwState, Keys, Telemetry};
use ward_runtime::{open_session, ZenohConfig};
use ward_sim::DelayProfile;

use crate::embedded;
use crate::trial::Trial;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Dashboard clients in the loaded phase.
    #[arg(long, default_value_t = 50)]
    pub clients: usize,
    /// Length of each phase, s (wall clock).
    #[arg(long, default_value_t = 30.0)]
    pub phase_s: f64,
    /// Network delay profile of the simulated link (0: measure the system itself).
    #[arg(long, default_value = "0")]
    pub delay: DelayProfile,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Default, Clone, Serialize)]
pub struct Phase {
    pub name: String,
    pub clients: usize,
    pub wall_s: f64,
    /// CPU of the whole process (services, dashboard server, bench), % of one core.
    pub cpu_total_pct: f64,
    /// CPU of the client threads alone, % of one core.
    pub cpu_clients_pct: f64,
    /// `cpu_total_pct − cpu_clients_pct`: what serving the platform and the dashboard costs.
    pub cpu_server_pct: f64,
    pub ticks: u64,
    /// Ticks whose actuation came later than the 0.1 s tick or never.
    pub missed_deadlines: u64,
    pub step_p50_ms: f64,
    pub step_p99_ms: f64,
    pub step_max_ms: f64,
    /// Frames received per client per second (min and mean over clients).
    pub frames_hz_min: f64,
    pub frames_hz_mean: f64,
    /// Robot telemetry publish (bus) → client receipt of that tick, ms.
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub latency_max_ms: f64,
    pub latency_samples: usize,
}

#[derive(Default)]
struct Bus {
    state_at: HashMap<u64, Instant>,
    act_at: HashMap<u64, Instant>,
    tel_at: HashMap<u64, Instant>,
}

pub(crate) fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let i = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    v[i.min(v.len() - 1)]
}

/// CPU time (user + system) in a `/proc/.../stat` line, s.
fn stat_cpu_s(stat: &str) -> f64 {
    // Fields after the parenthesised name: state is field 3; utime 14, stime 15.
    let Some(rest) = stat.rfind(')').map(|i| &stat[i + 2..]) else {
        return 0.0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let u: f64 = f.get(11).and_then(|x| x.parse().ok()).unwrap_or(0.0);
    let s: f64 = f.get(12).and_then(|x| x.parse().ok()).unwrap_or(0.0);
    // USER_HZ is 100 on Linux.
    (u + s) / 100.0
}

/// CPU time (user + system) of the whole process, s.
pub(crate) fn process_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/self/stat").map_or(0.0, |s| stat_cpu_s(&s))
}

/// CPU time (user + system) of the process and of its threads whose name starts with `prefix`, s.
fn cpu_s(prefix: &str) -> (f64, f64) {
    let mut part = 0.0;
    if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
        for e in dir.flatten() {
            let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
            if comm.trim_end().starts_with(prefix) {
                part +=
                    std::fs::read_to_string(e.path().join("stat")).map_or(0.0, |s| stat_cpu_s(&s));
            }
        }
    }
    (process_cpu_s(), part)
}

const CLIENT_THREAD: &str = "bench-client";

struct ClientStats {
    frames: u64,
    latencies_ms: Vec<f64>,
}

async fn login(addr: std::net::SocketAddr, user: &str, pw: &str) -> anyhow::Result<String> {
    let r = reqwest::Client::new()
        .post(format!("http://{addr}/api/v1/login"))
        .json(&serde_json::json!({"username": user, "password": pw}))
        .send()
        .await?;
    anyhow::ensure!(r.status().is_success(), "login: {}", r.status());
    let cookie = r
        .headers()
        .get(reqwest::header::SET_COOKIE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .context("no session cookie")?
        .to_string();
    Ok(cookie)
}

async fn client(
    addr: std::net::SocketAddr,
    cookie: String,
    bus: Arc<Mutex<Bus>>,
    until: Instant,
) -> anyhow::Result<ClientStats> {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://{addr}/api/v1/ws").into_client_request()?;
    req.headers_mut().insert("Cookie", cookie.parse()?);
    req.headers_mut()
        .insert("Origin", format!("http://{addr}").parse()?);
    let (mut ws, _) = tokio_tungstenite::connect_async(req).await?;
    let mut st = ClientStats {
        frames: 0,
        latencies_ms: Vec::new(),
    };
    loop {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        let msg = match tokio::time::timeout(left, ws.next()).await {
            Err(_) => break,
            Ok(None) => anyhow::bail!("server closed the socket"),
            Ok(Some(m)) => m?,
        };
        let now = Instant::now();
        if let tokio_tungstenite::tungstenite::Message::Text(t) = msg {
            let v: serde_json::Value = serde_json::from_str(t.as_str())?;
            if v["type"] == "tick" {
                st.frames += 1;
                if let Some(tick) = v["tick"].as_u64() {
                    if let Some(at) = bus.lock().ok().and_then(|b| b.tel_at.get(&tick).copied()) {
                        st.latencies_ms
                            .push(now.saturating_duration_since(at).as_secs_f64() * 1e3);
                    }
                }
            }
        }
    }
    let _ = ws.close(None).await;
    let _ = ws.flush().await;
    Ok(st)
}

fn deadlines(bus: &Bus, from: Instant, to: Instant) -> (u64, u64, Vec<f64>) {
    let tick = Duration::from_secs_f64(ward_sim::TICK_S);
    let (mut n, mut missed) = (0, 0);
    let mut steps = Vec::new();
    for (k, s) in &bus.state_at {
        // Only ticks whose deadline lies inside the phase.
        if *s < from || *s + tick > to {
            continue;
        }
        n += 1;
        match bus.act_at.get(k) {
            Some(a) => {
                let d = a.saturating_duration_since(*s);
                steps.push(d.as_secs_f64() * 1e3);
                if d > tick {
                    missed += 1;
                }
            }
            None => missed += 1,
        }
    }
    (n, missed, steps)
}

async fn phase(
    name: &str,
    n: usize,
    secs: f64,
    addr: std::net::SocketAddr,
    cookie: &str,
    bus: &Arc<Mutex<Bus>>,
) -> anyhow::Result<Phase> {
    let (cpu0, _) = cpu_s(CLIENT_THREAD);
    let t0 = Instant::now();
    let until = t0 + Duration::from_secs_f64(secs);
    let (stats, client_cpu_s): (Vec<ClientStats>, f64) = if n == 0 {
        tokio::time::sleep_until(until.into()).await;
        (Vec::new(), 0.0)
    } else {
        let cookie = cookie.to_string();
        let bus = Arc::clone(bus);
        // The clients get their own runtime on named threads so their CPU can be told apart.
        tokio::task::spawn_blocking(move || -> anyhow::Result<(Vec<ClientStats>, f64)> {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .thread_name(CLIENT_THREAD)
                .enable_all()
                .build()?;
            let (_, c0) = cpu_s(CLIENT_THREAD);
            let out = rt.block_on(async move {
                let hs: Vec<_> = (0..n)
                    .map(|_| tokio::spawn(client(addr, cookie.clone(), Arc::clone(&bus), until)))
                    .collect();
                let mut out = Vec::new();
                for h in hs {
                    out.push(h.await??);
                }
                anyhow::Ok(out)
            })?;
            // Read the client threads' CPU while they still exist.
            let (_, c1) = cpu_s(CLIENT_THREAD);
            Ok((out, c1 - c0))
        })
        .await??
    };
    let t1 = Instant::now();
    let (cpu1, _) = cpu_s(CLIENT_THREAD);
    let wall = t1.duration_since(t0).as_secs_f64();
    let (ticks, missed, mut steps) = {
        let b = bus.lock().map_err(|_| anyhow::anyhow!("bus lock"))?;
        deadlines(&b, t0, t1)
    };
    let mut lat: Vec<f64> = stats
        .iter()
        .flat_map(|s| s.latencies_ms.iter().copied())
        .collect();
    let hz: Vec<f64> = stats.iter().map(|s| s.frames as f64 / wall).collect();
    let total = 100.0 * (cpu1 - cpu0) / wall;
    let clients = 100.0 * client_cpu_s / wall;
    Ok(Phase {
        name: name.into(),
        clients: n,
        wall_s: wall,
        cpu_total_pct: total,
        cpu_clients_pct: clients,
        cpu_server_pct: total - clients,
        ticks,
        missed_deadlines: missed,
        step_p50_ms: pct(&mut steps, 50.0),
        step_p99_ms: pct(&mut steps, 99.0),
        step_max_ms: pct(&mut steps, 100.0),
        frames_hz_min: hz.iter().copied().fold(f64::NAN, f64::min),
        frames_hz_mean: if hz.is_empty() {
            f64::NAN
        } else {
            hz.iter().sum::<f64>() / hz.len() as f64
        },
        latency_samples: lat.len(),
        latency_p50_ms: pct(&mut lat, 50.0),
        latency_p99_ms: pct(&mut lat, 99.0),
        latency_max_ms: pct(&mut lat, 100.0),
    })
}

pub async fn run(a: BenchArgs) -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("ward-bench-dash-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let users_file = dir.join("users.toml");
    let pw = ward_teleop_gateway::users::random_password();
    let mut users = ward_teleop_gateway::users::Users::default();
    users.upsert("bench", ward_teleop_gateway::control::Role::Viewer, &pw)?;
    users.save(&users_file)?;
    let dash = ward_teleop_gateway::DashboardConfig::new(
        "127.0.0.1:0".parse()?,
        users_file,
        dir.join("audit.db"),
    );
    let bound = Arc::clone(&dash.bound);
    let mut sc = Trial::new(1, ControllerKind::Spid, a.delay.clone());
    sc.lockstep = false;
    sc.duration_s = None;
    sc.dashboard = Some(dash);
    let mesh = ZenohConfig::loopback_mesh(embedded::PEERS + 1)?;
    let (tx, rx) = watch::channel(false);
    let sc2 = sc.clone();
    let mesh2 = mesh.clone();
    let platform = tokio::spawn(async move { embedded::run_on(&sc2, &mesh2, rx, false).await });

    // The bus observer: when each tick's state, actuation and telemetry appear.
    let obs = open_session(&mesh[embedded::PEERS]).await?;
    let keys = Keys::new(sc.site.clone());
    let bus = Arc::new(Mutex::new(Bus::default()));
    let mut subs = Vec::new();
    for (key, which) in [
        (keys.hw_state(&sc.robot), 0u8),
        (keys.hw_actuation(&sc.robot), 1),
        (keys.robot_telemetry(&sc.robot), 2),
    ] {
        let b = Arc::clone(&bus);
        let k2 = key.clone();
        subs.push(
            obs.declare_subscriber(key)
                .callback(move |s| {
                    let now = Instant::now();
                    let p = s.payload().to_bytes();
                    let tick = match which {
                        0 => decode::<HwState>(&k2, &p).map(|e| e.body.tick).ok(),
                        1 => decode::<Actuation>(&k2, &p).map(|e| e.body.tick).ok(),
                        _ => decode::<Telemetry>(&k2, &p).map(|e| e.body.tick).ok(),
                    };
                    if let (Some(t), Ok(mut b)) = (tick, b.lock()) {
                        let m = match which {
                            0 => &mut b.state_at,
                            1 => &mut b.act_at,
                            _ => &mut b.tel_at,
                        };
                        m.entry(t).or_insert(now);
                    }
                })
                .await
                .map_err(|e| anyhow::anyhow!("observer: {e}"))?,
        );
    }
    // Wait for the dashboard and for telemetry to flow.
    let t0 = Instant::now();
    let addr = loop {
        anyhow::ensure!(
            !platform.is_finished(),
            "the platform stopped during start-up"
        );
        anyhow::ensure!(
            t0.elapsed() < Duration::from_secs(60),
            "no telemetry after 60 s"
        );
        let flowing = bus.lock().map(|b| b.tel_at.len() > 20).unwrap_or(false);
        if let (Some(a), true) = (bound.get(), flowing) {
            break *a;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let cookie = login(addr, "bench", &pw).await?;
    eprintln!(
        "bench-dashboard: platform up, dashboard on http://{addr}/; phase 1: 0 clients for {} s, phase 2: {} clients for {} s",
        a.phase_s, a.clients, a.phase_s
    );
    let reference = phase("reference (0 clients)", 0, a.phase_s, addr, &cookie, &bus).await?;
    let loaded = phase(
        &format!("{} clients", a.clients),
        a.clients,
        a.phase_s,
        addr,
        &cookie,
        &bus,
    )
    .await?;
    let _ = tx.send(true);
    let out = platform.await??;
    for s in subs {
        let _ = s.undeclare().await;
    }
    obs.close()
        .await
        .map_err(|e| anyhow::anyhow!("close: {e}"))?;
    let _ = std::fs::remove_dir_all(&dir);
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&serde_json::json!({
                "cores": cores, "delay": a.delay.to_string(), "agent_ticks": out.agent_ticks,
                "phases": [reference, loaded],
            }))?
        );
    } else {
        println!(
            "bench-dashboard on {cores} cores, link delay `{}`, {} control ticks in total",
            a.delay, out.agent_ticks
        );
        println!(
            "{:<22} {:>6} {:>7} {:>7} {:>7} {:>6} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8}",
            "phase",
            "ticks",
            "missed",
            "step50",
            "step99",
            "cpu%",
            "server%",
            "client%",
            "Hz min",
            "Hz mean",
            "lat p50",
            "lat p99",
            "lat max"
        );
        for p in [&reference, &loaded] {
            let f = |x: f64, unit: &str| {
                if x.is_finite() {
                    format!("{x:.2}{unit}")
                } else {
                    "-".into()
                }
            };
            println!(
                "{:<22} {:>6} {:>7} {:>7} {:>7} {:>6.1} {:>7.1} {:>7.1} {:>7} {:>8} {:>8} {:>8} {:>8}",
                p.name, p.ticks, p.missed_deadlines, f(p.step_p50_ms, "ms"), f(p.step_p99_ms, "ms"), p.cpu_total_pct,
                p.cpu_server_pct, p.cpu_clients_pct, f(p.frames_hz_min, ""), f(p.frames_hz_mean, ""),
                f(p.latency_p50_ms, "ms"), f(p.latency_p99_ms, "ms"), f(p.latency_max_ms, "ms")
            );
        }
        println!(
            "(cpu% = % of one core over the phase; step = hw/state → hw/actuation on the bus, deadline {} ms; lat = robot telemetry on the bus → WebSocket client receipt)",
            ward_sim::TICK_S * 1e3
        );
    }
    Ok(())
}
