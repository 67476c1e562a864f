//! The Zenoh runner: one real Zenoh session per task, subscribers feeding the
//! task's bounded, prioritized [`Inbox`] (one FIFO lane in lockstep runs, so
//! arrival order is kept across keys there), declared publishers with
//! the QoS of [`crate::qos`], and a liveliness token for presence (SPEC §7).

use std::collections::HashMap;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use serde::{Deserialize, Serialize};
use tokio::sync::watch;
use zenoh::qos::{CongestionControl, Priority as ZPriority};
use zenoh::Session;

use crate::inbox::Inbox;
use crate::qos::{Priority, Qos};
use crate::task::{Outbox, Task};

/// How to open a session. Defaults are the embedded ones: peer mode on
/// loopback, multicast scouting off, only explicit endpoints.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct ZenohConfig {
    /// `peer`, `client` or `router`.
    pub mode: String,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: bool,
    /// A full zenoh JSON5 config file (TLS, ACL, link tuning); the fields
    /// above override it, `listen`/`connect` only when not empty.
    pub config_file: Option<std::path::PathBuf>,
    /// User name for zenoh's user/password authentication (`transport/auth/usrpwd`).
    pub user: Option<String>,
    /// File holding that user's password (first line), so the secret stays
    /// out of command lines and environments.
    pub password_file: Option<std::path::PathBuf>,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        ZenohConfig {
            mode: "peer".into(),
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            config_file: None,
            user: None,
            password_file: None,
        }
    }
}

impl ZenohConfig {
    /// `n` peer configs forming a full mesh on loopback: peer i listens on its
    /// own free port and connects to every peer before it.
    pub fn loopback_mesh(n: usize) -> anyhow::Result<Vec<ZenohConfig>> {
        let mut ports = Vec::with_capacity(n);
        let mut holds = Vec::with_capacity(n);
        for _ in 0..n {
            // Bind to port 0 to be handed a free port; all are held until every
            // port is chosen so two peers cannot draw the same one.
            let l = std::net::TcpListener::bind("127.0.0.1:0").context("pick a free port")?;
            ports.push(l.local_addr()?.port());
            holds.push(l);
        }
        drop(holds);
        Ok((0..n)
            .map(|i| ZenohConfig {
                listen: vec![format!("tcp/127.0.0.1:{}", ports[i])],
                connect: ports[..i]
                    .iter()
                    .map(|p| format!("tcp/127.0.0.1:{p}"))
                    .collect(),
                ..ZenohConfig::default()
            })
            .collect())
    }

    /// `n` client configs on loopback and, last, the config of the router
    /// they all connect to (open it first: a client needs its router).
    pub fn loopback_star(n: usize) -> anyhow::Result<Vec<ZenohConfig>> {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .context("pick a free port")?
            .local_addr()?
            .port();
        let at = format!("tcp/127.0.0.1:{port}");
        let mut v: Vec<ZenohConfig> = (0..n)
            .map(|_| ZenohConfig {
                mode: "client".into(),
                connect: vec![at.clone()],
                ..ZenohConfig::default()
            })
            .collect();
        v.push(ZenohConfig {
            mode: "router".into(),
            listen: vec![at],
            ..ZenohConfig::default()
        });
        Ok(v)
    }

    fn to_zenoh(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = match &self.config_file {
            Some(p) => zenoh::Config::from_file(p)
                .map_err(|e| anyhow!("zenoh config {}: {e}", p.display()))?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v)
                .map_err(|e| anyhow!("zenoh config {k}={v}: {e}"))
        };
        set(&mut c, "mode", serde_json::to_string(&self.mode)?)?;
        // Without a file the endpoints are exactly the fields (no zenoh default
        // listener); with one, empty fields leave the file's endpoints alone.
        let file = self.config_file.is_some();
        if !file || !self.listen.is_empty() {
            set(
                &mut c,
                "listen/endpoints",
                serde_json::to_string(&self.listen)?,
            )?;
        }
        if !file || !self.connect.is_empty() {
            set(
                &mut c,
                "connect/endpoints",
                serde_json::to_string(&self.connect)?,
            )?;
        }
        if let Some(u) = &self.user {
            set(
                &mut c,
                "transport/auth/usrpwd/user",
                serde_json::to_string(u)?,
            )?;
        }
        if let Some(p) = &self.password_file {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("zenoh password file {}", p.display()))?;
            let pw = text.lines().next().unwrap_or("").trim();
            anyhow::ensure!(
                !pw.is_empty(),
                "zenoh password file {} is empty",
                p.display()
            );
            set(
                &mut c,
                "transport/auth/usrpwd/password",
                serde_json::to_string(pw)?,
            )?;
        }
        set(
            &mut c,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        Ok(c)
    }
}

pub async fn open_session(cfg: &ZenohConfig) -> anyhow::Result<Session> {
    zenoh::open(cfg.to_zenoh()?)
        .await
        .map_err(|e| anyhow!("open zenoh session: {e}"))
}

/// How a task is run over Zenoh.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Force every publication into one FIFO lane (see [`Qos::LOCKSTEP`]).
    pub lockstep: bool,
    /// Liveliness keys that must be present before `on_start` is called.
    pub await_alive: Vec<String>,
    /// Extra settle time after those tokens appear, so declarations between
    /// the other peers have propagated too.
    pub settle: Duration,
}

fn zprio(p: Priority) -> ZPriority {
    match p {
        Priority::RealTime => ZPriority::RealTime,
        Priority::InteractiveHigh => ZPriority::InteractiveHigh,
        Priority::DataHigh => ZPriority::DataHigh,
        Priority::Data => ZPriority::Data,
    }
}

/// [`run_task`] on an OS thread of its own, with a one-worker tokio runtime
/// of its own, for a task whose handlers compute for long (the learner's
/// training): the process's tokio workers stay free for the control loop,
/// and the OS, not a worker's queue, shares the cores between them. The
/// handle gives the task back.
pub fn spawn_task_thread<T: Task + Send + 'static>(
    name: &str,
    session: Session,
    task: T,
    opts: RunOptions,
    shutdown: watch::Receiver<bool>,
) -> anyhow::Result<tokio::task::JoinHandle<anyhow::Result<T>>> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let worker = format!("{name}-rt");
    std::thread::Builder::new()
        .name(name.to_string())
        .spawn(move || {
            // Multi-threaded (of one worker): zenoh blocks in place at times,
            // which a current-thread runtime forbids.
            let ran = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .thread_name(worker)
                .enable_all()
                .build()
                .map_err(anyhow::Error::from)
                .and_then(|rt| rt.block_on(run_task(&session, task, opts, shutdown)));
            let _ = tx.send(ran);
        })
        .map_err(|e| anyhow!("spawn thread {name}: {e}"))?;
    let name = name.to_string();
    Ok(tokio::spawn(async move {
        rx.await
            .map_err(|_| anyhow!("thread {name} ended without a result"))?
    }))
}

/// Runs `task` on `session` until `shutdown` turns true or the task finishes;
/// gives the task back.
pub async fn run_task<T: Task + 'static>(
    session: &Session,
    mut task: T,
    opts: RunOptions,
    mut shutdown: watch::Receiver<bool>,
) -> anyhow::Result<T> {
    let service = task.id().service.to_string();
    let inbox = Inbox::for_service(opts.lockstep, &service);
    let mut subs = Vec::new();
    for ke in task.subscriptions() {
        let inbox = inbox.clone();
        let sub = session
            .declare_subscriber(ke.clone())
            .callback(move |sample| {
                inbox.push(
                    sample.key_expr().as_str().to_string(),
                    sample.payload().to_bytes().into_owned(),
                );
            })
            .await
            .map_err(|e| anyhow!("subscribe {ke}: {e}"))?;
        subs.push(sub);
    }
    let id = task.id().clone();
    let keys = ward_proto::Keys::new(site_of(&task)?);
    let alive_key = keys.alive(&id.service, &id.instance);
    let _token = session
        .liveliness()
        .declare_token(alive_key.clone())
        .await
        .map_err(|e| anyhow!("liveliness {alive_key}: {e}"))?;
    tracing::info!(service = %id.service, instance = %id.instance, "up");

    if !opts.await_alive.is_empty() {
        wait_alive(session, &opts.await_alive, &mut shutdown).await?;
        tokio::time::sleep(opts.settle).await;
    }

    let mut out = Outbox::new(&id);
    let mut pubs: HashMap<String, zenoh::pubsub::Publisher<'static>> = HashMap::new();
    task.on_start(&mut out);
    flush(session, &mut out, &mut pubs, opts.lockstep).await?;

    let started = Instant::now();
    let period = task.timer_period_s().map(Duration::from_secs_f64);
    let mut timer = period.map(|p| {
        let mut t = tokio::time::interval(p);
        t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        t
    });
    let wake = task.wake();
    let metrics = crate::metrics::global();
    let handler_seconds =
        metrics
            .handler_seconds
            .get_or_create_owned(&crate::metrics::ServiceLabel {
                service: service.clone(),
            });
    let mut received = MessageCounters::new(&service);
    while !task.finished() {
        let mut handled = None;
        tokio::select! {
            // Completes in the poll that pops the sample: nothing is lost when another branch wins.
            (key, payload) = inbox.next() => {
                handled = Some(Instant::now());
                received.count(&key);
                task.on_message(&key, &payload, &mut out);
            }
            _ = async { match timer.as_mut() { Some(t) => { t.tick().await; } None => std::future::pending().await } } => {
                handled = Some(Instant::now());
                task.on_timer(started.elapsed().as_secs_f64(), &mut out);
            }
            _ = async { match wake.as_ref() { Some(n) => n.notified().await, None => std::future::pending().await } } => {
                handled = Some(Instant::now());
                task.on_wake(&mut out);
            }
            _ = shutdown.changed() => {
                if *shutdown.borrow() { break; }
            }
        }
        flush(session, &mut out, &mut pubs, opts.lockstep).await?;
        if let Some(t0) = handled {
            handler_seconds.observe(t0.elapsed().as_secs_f64());
        }
    }
    for (_, p) in pubs.drain() {
        let _ = p.undeclare().await;
    }
    for s in subs {
        let _ = s.undeclare().await;
    }
    tracing::info!(
        service = %id.service,
        instance = %id.instance,
        inbox_dropped = inbox.dropped().get(),
        inbox_superseded = inbox.superseded().get(),
        "down"
    );
    Ok(task)
}

/// Messages a task took, by kind of key: each key's counter looked up once.
struct MessageCounters {
    service: String,
    by_key: HashMap<String, prometheus_client::metrics::counter::Counter>,
}

/// Keys whose counters are kept at hand; beyond that, each message looks its counter up.
const COUNTED_KEYS: usize = 4096;

impl MessageCounters {
    fn new(service: &str) -> Self {
        MessageCounters {
            service: service.to_string(),
            by_key: HashMap::new(),
        }
    }

    fn count(&mut self, key: &str) {
        if let Some(c) = self.by_key.get(key) {
            c.inc();
            return;
        }
        let c =
            crate::metrics::global()
                .messages
                .get_or_create_owned(&crate::metrics::KindLabels {
                    service: self.service.clone(),
                    key_kind: crate::metrics::key_kind(key),
                });
        c.inc();
        if self.by_key.len() < COUNTED_KEYS {
            self.by_key.insert(key.to_string(), c);
        }
    }
}

fn site_of<T: Task>(task: &T) -> anyhow::Result<ward_proto::Id> {
    // Every task subscribes to keys of its own site; the site is the second chunk.
    let subs = task.subscriptions();
    let first = subs
        .first()
        .ok_or_else(|| anyhow!("task {:?} subscribes to nothing", task.id()))?;
    let site = first
        .split('/')
        .nth(1)
        .ok_or_else(|| anyhow!("bad key {first}"))?;
    ward_proto::Id::new(site).map_err(|e| anyhow!("site of {first}: {e}"))
}

async fn flush(
    session: &Session,
    out: &mut Outbox,
    pubs: &mut HashMap<String, zenoh::pubsub::Publisher<'static>>,
    lockstep: bool,
) -> anyhow::Result<()> {
    for o in out.drain() {
        if !pubs.contains_key(&o.key) {
            let qos: Qos = if lockstep { Qos::LOCKSTEP } else { o.qos };
            let p = session
                .declare_publisher(o.key.clone())
                .priority(zprio(qos.priority))
                .express(qos.express)
                .congestion_control(if qos.block {
                    CongestionControl::Block
                } else {
                    CongestionControl::Drop
                })
                .await
                .map_err(|e| anyhow!("publisher {}: {e}", o.key))?;
            pubs.insert(o.key.clone(), p);
        }
        if let Some(p) = pubs.get(&o.key) {
            p.put(o.payload)
                .await
                .map_err(|e| anyhow!("put {}: {e}", o.key))?;
        }
    }
    Ok(())
}

/// Waits until every key in `keys` has a live liveliness token.
pub async fn wait_alive(
    session: &Session,
    keys: &[String],
    shutdown: &mut watch::Receiver<bool>,
) -> anyhow::Result<()> {
    loop {
        let mut missing = Vec::new();
        for k in keys {
            let replies = session
                .liveliness()
                .get(k.clone())
                .timeout(Duration::from_millis(500))
                .await
                .map_err(|e| anyhow!("liveliness get {k}: {e}"))?;
            let mut found = false;
            while let Ok(r) = replies.recv_async().await {
                if r.result().is_ok() {
                    found = true;
                }
            }
            if !found {
                missing.push(k.clone());
            }
        }
        if missing.is_empty() {
            return Ok(());
        }
        tracing::debug!(?missing, "waiting for peers");
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            _ = shutdown.changed() => {
                if *shutdown.borrow() { anyhow::bail!("shut down while waiting for {missing:?}"); }
            }
        }
    }
}
