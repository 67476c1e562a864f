//! The process's Prometheus metrics over HTTP (`GET /metrics`, text format
//! 0.0.4), for hospital IT's scraper: `ward up` serves them on
//! [`DEFAULT_LISTEN`], each service on its `--metrics-listen`.

use std::net::SocketAddr;

use axum::http::header::CONTENT_TYPE;
use axum::routing::get;
use axum::Router;
use tokio::sync::watch;

/// Where `ward up` serves its metrics unless told otherwise (loopback only:
/// a scraper elsewhere needs `--metrics-listen 0.0.0.0:9464`).
pub const DEFAULT_LISTEN: &str = "127.0.0.1:9464";

/// `none` (no endpoint) or an address to serve on.
pub fn parse_listen(s: &str) -> anyhow::Result<Option<SocketAddr>> {
    if s == "none" {
        return Ok(None);
    }
    s.parse().map(Some).map_err(|e| {
        anyhow::anyhow!("--metrics-listen `{s}`: {e} (an address like 127.0.0.1:9464, or none)")
    })
}

/// Binds `addr` (a clear error when it is taken).
pub async fn bind(addr: SocketAddr) -> anyhow::Result<tokio::net::TcpListener> {
    tokio::net::TcpListener::bind(addr).await.map_err(|e| {
        anyhow::anyhow!(
            "metrics: cannot listen on {addr}: {e} (choose another with --metrics-listen or WARD_METRICS_LISTEN, or none)"
        )
    })
}

fn router() -> Router {
    Router::new().route(
        "/metrics",
        get(|| async {
            (
                [(CONTENT_TYPE, ward_runtime::metrics::CONTENT_TYPE)],
                ward_runtime::metrics::encode(),
            )
        }),
    )
}

/// Serves `GET /metrics` on `listener` until `shutdown` turns true.
pub async fn serve(
    listener: tokio::net::TcpListener,
    mut shutdown: watch::Receiver<bool>,
) -> anyhow::Result<()> {
    let stop = async move {
        while shutdown.changed().await.is_ok() {
            if *shutdown.borrow() {
                break;
            }
        }
    };
    axum::serve(listener, router())
        .with_graceful_shutdown(stop)
        .await?;
    Ok(())
}

/// Binds `addr`, says where at start, and serves in the background.
pub async fn start(
    addr: SocketAddr,
    shutdown: watch::Receiver<bool>,
) -> anyhow::Result<tokio::task::JoinHandle<()>> {
    let listener = bind(addr).await?;
    println!(
        "Metrics (Prometheus): http://{}/metrics",
        listener.local_addr()?
    );
    Ok(tokio::spawn(async move {
        if let Err(e) = serve(listener, shutdown).await {
            tracing::error!("metrics endpoint stopped: {e:#}");
        }
    }))
}
