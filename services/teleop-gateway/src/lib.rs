//! The teleop gateway: the operator's side of the platform. The bus task
//! ([`task::TeleopGateway`]) sends operator commands and E-stops towards the
//! robot and keeps the operator's view of it; with a dashboard attached,
//! [`run`] also serves the authenticated HTTP/WebSocket API and the web page
//! ([`http`]), records presence from liveliness tokens, and audits every
//! command in SQLite ([`audit`]). Pure logic — roles and the control lease
//! ([`control`]), sessions and login throttling ([`auth`]), the users file
//! ([`users`]), snapshots and frames ([`state`]) — is free of I/O.

pub mod audit;
pub mod auth;
pub mod banner;
pub mod control;
pub mod dto;
pub mod fleet;
pub mod http;
pub mod predict;
pub mod rollout;
pub mod script_trail;
pub mod state;
pub mod task;
pub mod users;

use std::sync::Arc;
use std::time::Instant;

use tokio::sync::watch;
use ward_nav::Mission;
use ward_proto::{KeyKind, Keys};
use ward_runtime::{run_task, RunOptions};
use zenoh::Session;

pub use http::DashboardConfig;
pub use task::{TeleopConfig, TeleopGateway, SERVICE};

use crate::state::{unix_now_s, Presence, Shared, View, WardClock};

/// Runs the teleop task on `session` with its dashboard until `shutdown`:
/// binds the HTTP address first (so a taken port fails at once), then
/// serves the API while the task runs; flushes the audit trail on the way out.
pub async fn run(
    session: &Session,
    mut task: TeleopGateway,
    mission: Arc<Mission>,
    dash: DashboardConfig,
    opts: RunOptions,
    shutdown: watch::Receiver<bool>,
) -> anyhow::Result<TeleopGateway> {
    let cfg = task.config().clone();
    let listener = http::bind(&dash).await?;
    let run_id = format!("{:.0}-{:08x}", unix_now_s(), rand::random::<u32>());
    let (audit, writer) = audit::Audit::start(&dash.audit_db, &run_id, dash.audit_policy)?;
    tracing::info!(
        "dashboard: users {}, audit trail {} (run {run_id})",
        dash.users_file.display(),
        dash.audit_db.display()
    );
    let clock = if cfg.simulated_clock {
        WardClock::simulated()
    } else {
        WardClock::unix()
    };
    let link = Shared::new(
        cfg.site.clone(),
        cfg.robot.clone(),
        View::new(clock, cfg.scripted),
        audit,
    );
    let shared = Arc::clone(&link.shared);
    task.attach(link);
    task.predict_on(Arc::clone(&mission), false);
    let app = http::App::new(Arc::clone(&shared), mission, dash)?;

    // Presence (SPEC §7): every service's liveliness token, with history so
    // services already up are seen at once.
    let keys = Keys::new(cfg.site.clone());
    let sh = Arc::clone(&shared);
    let presence = session
        .liveliness()
        .declare_subscriber(keys.all_alive())
        .history(true)
        .callback(move |sample| {
            let Ok(p) = Keys::parse(sample.key_expr().as_str()) else {
                return;
            };
            let KeyKind::Alive { service, instance } = p.kind else {
                return;
            };
            let alive = sample.kind() == zenoh::sample::SampleKind::Put;
            let mut v = sh.view();
            v.presence.insert(
                format!("{service}/{instance}"),
                Presence {
                    service: service.to_string(),
                    instance: instance.to_string(),
                    alive,
                    since_unix_s: unix_now_s(),
                },
            );
        })
        .await
        .map_err(|e| anyhow::anyhow!("liveliness subscriber: {e}"))?;

    let server = tokio::spawn(http::serve(app, listener, shutdown.clone()));
    let started = Instant::now();
    let result = run_task(session, task, opts, shutdown).await;
    let _ = presence.undeclare().await;
    if result.is_err() {
        // The task failed: nothing left to serve.
        server.abort();
    }
    // Otherwise the server stops on the same shutdown signal.
    let served = server.await;
    drop(shared);
    let mut task = result?;
    // Dropping the last audit handle lets the writer drain its queue and end.
    task.detach();
    writer.join();
    tracing::debug!(
        "teleop gateway ran {:.0} s",
        started.elapsed().as_secs_f64()
    );
    served??;
    Ok(task)
}
