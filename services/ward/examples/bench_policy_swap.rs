//! `cargo run --release -p ward --example bench_policy_swap -- [seconds] [rate_hz]`
//!
//! Weight publish → in use at the robot agent, over real Zenoh sessions.
//! The closed loop runs in real time as in `ward up` (sim,
//! sensor gateway, teleop gateway and a `ddpg` robot agent, each on its own
//! peer session over loopback TCP); a publisher session streams complete
//! actor networks on `learner/policy` at `rate_hz` (default 5, 25× the
//! learner's cadence in `ward up`). The real agent, wrapped so its handlers
//! can be timed, validates each one (checksum, shape, version) and swaps it in
//! between control ticks; it keeps each validated one on disk (fsync) when it
//! arrives, outside the control step.
//!
//! Printed, each beside its reference:
//! * publish → validated and waiting at the agent (p50/p99/max, ms): the
//!   transport + decode + check, the "visible at the agent";
//! * publish → in use (swapped in at the start of a control tick) — bounded by
//!   the 0.1 s tick the swap waits for by design (never mid-tick);
//! * the control step (handling one `hw/state`: controller, safety, outputs)
//!   with and without a swap in it (p50/p99/max, µs) against its 100 ms
//!   deadline, and the number of steps that missed it.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::watch;
use ward::trial::Trial;
use ward_nav::Mission;
use ward_proto::{encode, ControllerKind, Keys, TrainingStats};
use ward_robot_agent::RobotAgent;
use ward_runtime::{open_session, run_task, Outbox, RunOptions, Task, TaskId, ZenohConfig};
use ward_sim::DelayProfile;

#[derive(Default)]
struct Log {
    published: HashMap<u64, Instant>,
    validated: HashMap<u64, Instant>,
    in_use: HashMap<u64, Instant>,
    step_us: Vec<f64>,
    swap_step_us: Vec<f64>,
}

/// The real agent, its handlers timed.
struct Timed {
    id: TaskId,
    hw_key: String,
    inner: RobotAgent,
    log: Arc<Mutex<Log>>,
}

impl Task for Timed {
    fn id(&self) -> &TaskId {
        &self.id
    }
    fn subscriptions(&self) -> Vec<String> {
        self.inner.subscriptions()
    }
    fn on_start(&mut self, out: &mut Outbox) {
        self.inner.on_start(out);
    }
    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        let swaps = self.inner.policy().map_or(0, |p| p.swaps);
        let t0 = Instant::now();
        self.inner.on_message(key, payload, out);
        let dt_us = t0.elapsed().as_secs_f64() * 1e6;
        let now = Instant::now();
        let Ok(mut log) = self.log.lock() else { return };
        if let Some(v) = self.inner.policy().and_then(|p| p.pending_version()) {
            log.validated.entry(v).or_insert(now);
        }
        if key == self.hw_key {
            if self.inner.policy().map_or(0, |p| p.swaps) > swaps {
                log.swap_step_us.push(dt_us);
                if let Some(v) = self.inner.policy().and_then(|p| p.version()) {
                    log.in_use.entry(v).or_insert(now);
                }
            } else {
                log.step_us.push(dt_us);
            }
        }
    }
}

fn pct(xs: &mut [f64], p: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_by(f64::total_cmp);
    let i = ((xs.len() as f64 - 1.0) * p).round() as usize;
    xs[i.min(xs.len() - 1)]
}

fn latencies_ms(log: &Log, what: &HashMap<u64, Instant>) -> Vec<f64> {
    log.published
        .iter()
        .filter_map(|(v, t)| {
            what.get(v)
                .map(|u| u.duration_since(*t).as_secs_f64() * 1e3)
        })
        .collect()
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let secs: f64 = args.get(1).map_or(Ok(30.0), |s| s.parse())?;
    let rate_hz: f64 = args.get(2).map_or(Ok(5.0), |s| s.parse())?;
    let store = std::env::temp_dir().join(format!(
        "ward-swap-bench-{}/policy.json",
        std::process::id()
    ));

    let mut sc = Trial::new(1, ControllerKind::Ddpg, DelayProfile::constant(30.0));
    sc.lockstep = false;
    sc.duration_s = None;
    sc.policy_store = Some(store.clone());
    let mission = tokio::task::spawn_blocking(Mission::embedded_ward).await?;
    let tasks = sc.build(mission)?;
    let keys = Keys::new(sc.site.clone());
    let log = Arc::new(Mutex::new(Log::default()));
    let agent = Timed {
        id: tasks.agent.id().clone(),
        hw_key: keys.hw_state(&sc.robot),
        inner: tasks.agent.into_inner(),
        log: log.clone(),
    };

    let mesh = ZenohConfig::loopback_mesh(5)?;
    let mut sessions = Vec::new();
    for c in &mesh {
        sessions.push(open_session(c).await?);
    }
    let (stop_tx, stop_rx) = watch::channel(false);
    let o = RunOptions::default();
    let mut handles = Vec::new();
    {
        let (s, rx, o) = (sessions[0].clone(), stop_rx.clone(), o.clone());
        handles.push(tokio::spawn(async move {
            run_task(&s, tasks.sim, o, rx).await.map(|_| ())
        }));
    }
    if let Some(n) = tasks.netem {
        let (s, rx, o) = (sessions[0].clone(), stop_rx.clone(), o.clone());
        handles.push(tokio::spawn(async move {
            run_task(&s, n, o, rx).await.map(|_| ())
        }));
    }
    {
        let (s, rx, o) = (sessions[1].clone(), stop_rx.clone(), o.clone());
        handles.push(tokio::spawn(async move {
            run_task(&s, tasks.sensors, o, rx).await.map(|_| ())
        }));
    }
    {
        let (s, rx, o) = (sessions[2].clone(), stop_rx.clone(), o.clone());
        handles.push(tokio::spawn(async move {
            run_task(&s, tasks.teleop, o, rx).await.map(|_| ())
        }));
    }
    {
        let (s, rx, o) = (sessions[3].clone(), stop_rx.clone(), o.clone());
        handles.push(tokio::spawn(async move {
            run_task(&s, agent, o, rx).await.map(|_| ())
        }));
    }
    // Let every session find the others before the first weights go out.
    tokio::time::sleep(Duration::from_secs(2)).await;

    let publisher = sessions[4]
        .declare_publisher(keys.learner_policy())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(|e| anyhow::anyhow!("publisher: {e}"))?;
    let trainer_cfg = ward_rl::DdpgConfig::paper(
        ward_robot_agent::ddpg::STATE_DIM,
        ward_robot_agent::ddpg::ACTION_DIM,
    );
    let n = (secs * rate_hz).max(1.0) as u64;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
    for version in 1..=n {
        tick.tick().await;
        // A fresh actor each time (a different seed): the bytes differ, the checksum must be recomputed.
        let mut c = trainer_cfg.clone();
        c.seed = version;
        let d = ward_rl::Ddpg::new(c)?;
        let update = d
            .policy_weights(version, ward_robot_agent::ddpg::OBS_LAYOUT)
            .to_update(TrainingStats::default());
        let payload = encode("learner/bench", version, 0.0, &update);
        if let Ok(mut l) = log.lock() {
            l.published.insert(version, Instant::now());
        }
        publisher
            .put(payload)
            .await
            .map_err(|e| anyhow::anyhow!("put: {e}"))?;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let _ = stop_tx.send(true);
    for h in handles {
        h.await??;
    }
    for s in sessions {
        let _ = s.close().await;
    }
    let _ = std::fs::remove_dir_all(store.parent().unwrap_or(&store));

    let mut log = log.lock().map_err(|_| anyhow::anyhow!("log poisoned"))?;
    let mut val = latencies_ms(&log, &log.validated);
    let mut use_ = latencies_ms(&log, &log.in_use);
    let published = log.published.len();
    let deadline_us = ward_sim::TICK_S * 1e6;
    let missed = log
        .step_us
        .iter()
        .chain(log.swap_step_us.iter())
        .filter(|&&x| x > deadline_us)
        .count();
    let (steps, swaps) = (log.step_us.len(), log.swap_step_us.len());
    println!("policy swap over Zenoh: {published} actors published at {rate_hz} Hz for {secs} s; actor {:?}", [ward_robot_agent::ddpg::STATE_DIM, 40, 40, 1]);
    println!(
        "publish -> validated at agent: n {} p50 {:.2} ms p99 {:.2} ms max {:.2} ms (target p99 <= 10 ms)",
        val.len(),
        pct(&mut val, 0.5),
        pct(&mut val, 0.99),
        pct(&mut val, 1.0)
    );
    println!(
        "publish -> in use (next tick): n {} p50 {:.1} ms p99 {:.1} ms max {:.1} ms (reference: tick period {:.0} ms)",
        use_.len(),
        pct(&mut use_, 0.5),
        pct(&mut use_, 0.99),
        pct(&mut use_, 1.0),
        ward_sim::TICK_S * 1e3
    );
    let (sp50, sp99, smax) = (
        pct(&mut log.step_us, 0.5),
        pct(&mut log.step_us, 0.99),
        pct(&mut log.step_us, 1.0),
    );
    let (wp50, wp99, wmax) = (
        pct(&mut log.swap_step_us, 0.5),
        pct(&mut log.swap_step_us, 0.99),
        pct(&mut log.swap_step_us, 1.0),
    );
    println!(
        "control step without swap: n {steps} p50 {sp50:.0} us p99 {sp99:.0} us max {smax:.0} us"
    );
    println!(
        "control step with swap: n {swaps} p50 {wp50:.0} us p99 {wp99:.0} us max {wmax:.0} us"
    );
    println!(
        "missed control deadlines ({:.0} ms): {missed} of {}; worst step with swap = {:.2}% of the deadline",
        deadline_us / 1e3,
        steps + swaps,
        wmax / deadline_us * 100.0
    );
    Ok(())
}
