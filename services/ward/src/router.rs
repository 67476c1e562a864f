//! `ward router`: a hospital node's Zenoh router, our own binary in router
//! mode (zenohd is neither pullable nor cheap to build here). Its config file
//! carries the TLS, user/password authentication, access control and link
//! tuning (`deploy/zenoh/router.json5`).
//!
//! Zenoh reports each access-control decision only as a trace-level event. The
//! router installs [`DenialCounter`], which counts the denials (and keeps the
//! first few) without turning on trace logging for everything, and logs the
//! count whenever it moves: a hospital's IT team and the deployment tests
//! read denials from the router's log as `acl denials total=N`.
//!
//! What is counted: messages dropped on a key expression the client declared
//! (zenoh then decides from its per-key cache and says "Using cached result:
//! … is unauthorized to …"). Every Ward publisher and subscriber declares its
//! keys. Not counted: the decisions zenoh computes while filling that cache
//! (they are logged with the same words when a key is declared, whether or
//! not a message is ever sent on it), hence also drops on undeclared keys.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use anyhow::anyhow;
use tokio::sync::watch;
use tracing::field::{Field, Visit};
use tracing_subscriber::layer::{Context, Filter, Layer};
use ward_runtime::{open_session, ZenohConfig};

/// Where zenoh's ACL enforcer logs its decisions.
pub const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

static DENIALS: AtomicU64 = AtomicU64::new(0);
static FIRST: Mutex<Vec<String>> = Mutex::new(Vec::new());
/// Denial messages kept verbatim for the log (the rest are only counted).
const KEEP: usize = 20;

/// Access-control denials counted since the router started.
pub fn denials() -> u64 {
    DENIALS.load(Ordering::Relaxed)
}

/// A tracing layer counting zenoh's "… is unauthorized to …" decisions.
pub struct DenialCounter;

struct Msg(String);
impl Visit for Msg {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

/// Passes only the ACL enforcer's events, at every level.
struct AclOnly;
impl<S> Filter<S> for AclOnly {
    fn enabled(&self, meta: &tracing::Metadata<'_>, _cx: &Context<'_, S>) -> bool {
        meta.target().starts_with(ACL_TARGET)
    }
    fn max_level_hint(&self) -> Option<tracing::level_filters::LevelFilter> {
        Some(tracing::level_filters::LevelFilter::TRACE)
    }
}

impl<S: tracing::Subscriber> Layer<S> for DenialCounter {
    fn on_event(&self, event: &tracing::Event<'_>, _cx: Context<'_, S>) {
        let mut m = Msg(String::new());
        event.record(&mut m);
        // One message dropped (see the module doc for what is not counted).
        if m.0.starts_with("Using cached result:") && m.0.contains("is unauthorized to") {
            let n = DENIALS.fetch_add(1, Ordering::Relaxed) + 1;
            if n as usize <= KEEP {
                if let Ok(mut f) = FIRST.lock() {
                    f.push(m.0);
                }
            }
        }
    }
}

impl DenialCounter {
    /// The layer with its filter, ready for `registry().with(...)`.
    pub fn layer<S>() -> impl Layer<S> + Send + Sync
    where
        S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
    {
        DenialCounter.with_filter(AclOnly)
    }
}

/// Runs the router until `stop`; logs ACL denials as they are counted.
pub async fn run(cfg: &ZenohConfig, mut stop: watch::Receiver<bool>) -> anyhow::Result<()> {
    let session = open_session(cfg).await?;
    tracing::info!(zid = %session.zid(), listen = ?cfg.listen, connect = ?cfg.connect, "router up");
    let mut logged = 0u64;
    let mut shown = 0usize;
    let mut tick = tokio::time::interval(Duration::from_secs(2));
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = stop.changed() => if *stop.borrow() { break },
        }
        let n = denials();
        if n != logged {
            if let Ok(f) = FIRST.lock() {
                for m in f.iter().skip(shown) {
                    tracing::warn!("acl denial: {m}");
                }
                shown = f.len();
            }
            tracing::warn!("acl denials total={n}");
            logged = n;
        }
    }
    session
        .close()
        .await
        .map_err(|e| anyhow!("close router session: {e}"))?;
    tracing::info!("router down");
    Ok(())
}
