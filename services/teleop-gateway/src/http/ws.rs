//! The live channel: `GET /api/v1/ws` upgrades an authenticated request from
//! an accepted Origin to a WebSocket that carries JSON text frames — a
//! `tick` frame per telemetry frame (10 Hz) and a `slow` frame per second
//! (state, driver, lateness, sensors, presence, policy). Frames are built
//! once and shared by every client; a client too slow to keep up skips
//! frames rather than slowing anyone down. The slow frame comes in two
//! kinds: with the patients' vitals, for the roles that see them (the
//! stream's opening and closing are audited, with the frames it carried), and
//! without. The socket closes when its session ends.

use std::time::{Duration, Instant};

use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;
use serde::Serialize;
use tokio::sync::{broadcast, watch};

use super::{api, ApiError, App, Authed};
use crate::{control, dto, state};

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
    Ok(ws.on_upgrade(move |socket| client(app, a, socket)))
}

/// The once-a-second frames, on two channels: with vitals (for the roles
/// that see them) and without.
pub struct SlowFrames {
    pub public: broadcast::Sender<Utf8Bytes>,
    pub vitals: broadcast::Sender<Utf8Bytes>,
}

impl Default for SlowFrames {
    fn default() -> Self {
        SlowFrames {
            public: broadcast::channel(8).0,
            vitals: broadcast::channel(8).0,
        }
    }
}

fn vitals_note(app: &App, a: &Authed, action: &str, detail: String) {
    api::note(
        app,
        &a.user,
        Some(a.role),
        "vitals",
        action,
        detail,
        "ok".into(),
    );
}

async fn client(app: App, a: Authed, mut socket: WebSocket) {
    let vitals = control::sees_vitals(a.role);
    let mut rx = app.shared.frames.subscribe();
    let mut slow_rx = if vitals {
        app.slow.vitals.subscribe()
    } else {
        app.slow.public.subscribe()
    };
    let mut closing = app.closing.subscribe();
    let mut check = tokio::time::interval(Duration::from_secs(1));
    check.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    if vitals {
        vitals_note(
            &app,
            &a,
            "stream opened",
            "{\"via\":\"GET /api/v1/ws\"}".into(),
        );
    }
    let mut vitals_frames = 0u64;
    // Fill the page at once rather than on the next slow tick.
    let mut open = true;
    if let Some(f) = slow_frame(&app, vitals) {
        open = socket.send(Message::Text(f.into())).await.is_ok();
        vitals_frames += u64::from(vitals && open);
    }
    if open {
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
                f = slow_rx.recv() => match f {
                    Ok(text) => {
                        if socket.send(Message::Text(text)).await.is_err() {
                            break;
                        }
                        vitals_frames += u64::from(vitals);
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
                    if app.sessions().touch(&a.token, Instant::now()).is_none() {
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
    if vitals {
        vitals_note(
            &app,
            &a,
            "stream closed",
            format!("{{\"via\":\"GET /api/v1/ws\",\"frames\":{vitals_frames}}}"),
        );
    }
}

#[derive(Serialize)]
struct SlowFrame {
    #[serde(rename = "type")]
    kind: &'static str,
    state: dto::StateDto,
    sensors: Vec<dto::SensorDto>,
    presence: Vec<state::Presence>,
    policy: Option<state::PolicyPoint>,
    policy_points: usize,
    rollout: crate::rollout::RolloutSummary,
    fleet: Vec<crate::fleet::FleetRobotDto>,
    dashboards: usize,
}

fn slow_frame(app: &App, with_vitals: bool) -> Option<String> {
    let now = Instant::now();
    let st = dto::state_dto(&app.shared, now);
    let v = app.shared.view();
    let f = SlowFrame {
        kind: "slow",
        state: st,
        sensors: dto::sensors_dto(&v, now, with_vitals),
        presence: v.presence.values().cloned().collect(),
        policy: v.policy.back().cloned(),
        policy_points: v.policy.len(),
        rollout: v.rollout.summary(),
        fleet: v.fleet.dto(now, app.shared.robot.as_str()),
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
            if !app.sessions().user_has_session(&user) && app.shared.user_gone(&user) {
                tracing::info!(user, "control released: session expired");
            }
        }
        for (tx, with_vitals) in [(&app.slow.public, false), (&app.slow.vitals, true)] {
            if tx.receiver_count() > 0 {
                if let Some(f) = slow_frame(&app, with_vitals) {
                    let _ = tx.send(f.into());
                }
            }
        }
    }
}
