//! The live channel: `GET /api/v1/ws` upgrades an authenticated request from
//! an accepted Origin to a WebSocket that carries JSON text frames — a
//! `tick` frame per telemetry frame (10 Hz) and a `slow` frame per second
//! (state, driver, lateness, sensors, presence, policy). Frames are built
//! once and shared by every client; a client too slow to keep up skips
//! frames rather than slowing anyone down. The socket closes when its
//! session ends.

use std::time::{Duration, Instant};

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;
use serde::Serialize;
use tokio::sync::{broadcast, watch};

use super::{api, ApiError, App, Authed};
use crate::state;

pub async fn upgrade(
    State(app): State<App>,
    a: Authed,
    headers: HeaderMap,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let origin = api::origin(&headers).ok_or_else(|| {
        ApiError::new(
            StatusCode::FORBIDDEN,
            "bad_origin",
            "a WebSocket request needs an Origin header",
        )
    })?;
    if !app.origin_ok(origin, &headers) {
        return Err(ApiError::bad_origin(origin));
    }
    let ws = ws.map_err(|e| ApiError::new(e.status(), "not_websocket", e.body_text()))?;
    Ok(ws.on_upgrade(move |socket| client(app, a.token, socket)))
}

async fn client(app: App, token: String, mut socket: WebSocket) {
    let mut rx = app.shared.frames.subscribe();
    let mut closing = app.closing.subscribe();
    let mut check = tokio::time::interval(Duration::from_secs(1));
    check.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // Fill the page at once rather than on the next slow tick.
    if let Some(f) = slow_frame(&app) {
        if socket.send(Message::Text(f.into())).await.is_err() {
            return;
        }
    }
    loop {
        tokio::select! {
            f = rx.recv() => match f {
                Ok(text) => {
                    if socket.send(Message::Text(text)).await.is_err() {
                        break;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(_)) => continue,
                Err(broadcast::error::RecvError::Closed) => break,
            },
            m = socket.recv() => match m {
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => break,
                // Pings are answered by axum; the page sends nothing else.
                Some(Ok(_)) => {}
            },
            _ = check.tick() => {
                if app.sessions().touch(&token, Instant::now()).is_none() {
                    let _ = socket
                        .send(Message::Close(Some(CloseFrame { code: 4401, reason: "session ended".into() })))
                        .await;
                    break;
                }
            }
            _ = closing.changed() => {
                let _ = socket
                    .send(Message::Close(Some(CloseFrame { code: 1001, reason: "server shutting down".into() })))
                    .await;
                break;
            }
        }
    }
}

#[derive(Serialize)]
struct SlowFrame {
    #[serde(rename = "type")]
    kind: &'static str,
    state: state::StateDto,
    sensors: Vec<state::SensorDto>,
    presence: Vec<state::Presence>,
    policy: Option<state::PolicyPoint>,
    policy_points: usize,
    dashboards: usize,
}

fn slow_frame(app: &App) -> Option<String> {
    let now = Instant::now();
    let st = state::state_dto(&app.shared, now);
    let v = app.shared.view();
    let f = SlowFrame {
        kind: "slow",
        state: st,
        sensors: state::sensors_dto(&v, now),
        presence: v.presence.values().cloned().collect(),
        policy: v.policy.back().cloned(),
        policy_points: v.policy.len(),
        dashboards: app.shared.frames.receiver_count(),
    };
    serde_json::to_string(&f).ok()
}

/// Once a second: expire sessions (releasing their control) and send every
/// dashboard the slow frame.
pub async fn slow_ticker(app: App, mut shutdown: watch::Receiver<bool>) {
    let mut t = tokio::time::interval(Duration::from_secs(1));
    t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = t.tick() => {}
            _ = shutdown.changed() => {
                if *shutdown.borrow() { return; }
            }
        }
        let gone = app.sessions().sweep(Instant::now());
        for user in gone {
            if !app.sessions().user_has_session(&user) && app.shared.control().drop_user(&user) {
                tracing::info!(user, "control released: session expired");
            }
        }
        if app.shared.frames.receiver_count() > 0 {
            if let Some(f) = slow_frame(&app) {
                let _ = app.shared.frames.send(f.into());
            }
        }
    }
}
