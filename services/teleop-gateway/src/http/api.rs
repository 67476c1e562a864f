//! REST handlers: state, map, sensors, presence, policy, audit, control,
//! driving commands and the E-stop (the account's own routes are in
//! [`super::account`]). Order of checks on every
//! driving route: session (401) → role (403) → body and range (400) →
//! control lease (409); every refusal past the session check is audited.

use std::time::{Duration, Instant};

use axum::extract::{Query, State};
use axum::http::{header, HeaderMap, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use tokio::sync::oneshot;
use ward_proto::{Action, StationOp};

use super::bodies::{EStopReq, GoalReq, ModeReq, SpeedReq};
use super::relay::{self, robot_of, RobotQuery};
use super::{ApiError, App, Authed, Body};
use crate::audit::AuditEvent;
use crate::control::{self, Refusal, Role};
use crate::dto;
use crate::state::{self, unix_now_s, Input, Sent};

/// How long a handler waits for the task to take its command.
pub(super) const SUBMIT_TIMEOUT: Duration = Duration::from_secs(5);

pub async fn healthz() -> &'static str {
    "ok"
}

pub async fn fallback(uri: Uri) -> ApiError {
    ApiError::not_found(uri.path())
}

pub(super) fn note(
    app: &App,
    user: &str,
    role: Option<Role>,
    kind: &'static str,
    action: &str,
    detail: String,
    outcome: String,
) {
    app.shared.audit.record(AuditEvent::Note {
        user: user.to_string(),
        role: role.map(|r| r.as_str().to_string()),
        kind,
        action: action.to_string(),
        detail,
        outcome,
        wall_unix_s: unix_now_s(),
    });
}

pub async fn state(State(app): State<App>, _a: Authed) -> Json<dto::StateDto> {
    Json(dto::state_dto(&app.shared, Instant::now()))
}

#[derive(Debug, Serialize)]
pub struct MapDto<'a> {
    pub image: &'static str,
    pub resolution_m: f64,
    pub width_px: usize,
    pub height_px: usize,
    pub origin_m: [f64; 2],
    pub width_m: f64,
    pub height_m: f64,
    /// The A → B route (the way back is the same path reversed), map frame, m.
    pub route_m: Vec<[f64; 2]>,
    pub route_len_m: f64,
    pub layout: &'a ward_nav::Layout,
}

pub async fn map(State(app): State<App>, _a: Authed) -> Response {
    let g = &app.mission.grid;
    let path = &app.mission.legs[0].path;
    let route = path.points_m.clone();
    Json(MapDto {
        image: "/api/v1/map.png",
        resolution_m: g.resolution_m,
        width_px: g.width,
        height_px: g.height,
        origin_m: g.origin_m,
        width_m: g.width_m(),
        height_m: g.height_m(),
        route_m: route,
        route_len_m: path.length_m(),
        layout: &app.mission.layout,
    })
    .into_response()
}

/// The sensor table; a role that sees vitals gets their values, and the read is audited.
pub async fn sensors(State(app): State<App>, a: Authed) -> Json<Vec<dto::SensorDto>> {
    let vitals = control::sees_vitals(a.role);
    let rows = dto::sensors_dto(&app.shared.view(), Instant::now(), vitals);
    if vitals {
        let n = rows.iter().filter(|r| r.kind == "vitals").count();
        if n > 0 {
            note(
                &app,
                &a.user,
                Some(a.role),
                "vitals",
                "read",
                format!("{{\"via\":\"GET /api/v1/sensors\",\"sensors\":{n}}}"),
                "ok".into(),
            );
        }
    }
    Json(rows)
}

pub async fn presence(State(app): State<App>, _a: Authed) -> Json<Vec<state::Presence>> {
    Json(app.shared.view().presence.values().cloned().collect())
}

#[derive(Debug, Serialize)]
pub struct PolicyDto {
    pub version: Option<u64>,
    pub history: Vec<state::PolicyPoint>,
    /// The learner's staged rollout (empty without one).
    pub rollout: crate::rollout::RolloutView,
}

pub async fn policy(State(app): State<App>, _a: Authed) -> Json<PolicyDto> {
    let v = app.shared.view();
    Json(PolicyDto {
        version: v.policy.back().map(|p| p.version),
        history: v.policy.iter().cloned().collect(),
        rollout: v.rollout.clone(),
    })
}

pub async fn fleet(State(app): State<App>, _a: Authed) -> Json<Vec<crate::fleet::FleetRobotDto>> {
    let v = app.shared.view();
    Json(v.fleet.dto(Instant::now(), app.shared.robot.as_str()))
}

#[derive(Debug, Deserialize)]
pub struct AuditQuery {
    pub limit: Option<usize>,
    pub user: Option<String>,
    /// Leave out the scripted operator's rows.
    #[serde(default)]
    pub humans: bool,
}

pub async fn audit(
    State(app): State<App>,
    a: Authed,
    q: Result<Query<AuditQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<Vec<crate::audit::AuditRow>>, ApiError> {
    if !control::may_read_audit(a.role) {
        return Err(ApiError::forbidden(format!(
            "role `{}` may not read the audit trail",
            a.role
        )));
    }
    let Query(q) =
        q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", e.body_text()))?;
    let limit = q.limit.unwrap_or(100);
    if !(1..=10_000).contains(&limit) {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "invalid_query",
            "limit must be 1 … 10000",
        ));
    }
    let audit = app.shared.audit.reader();
    let rows =
        tokio::task::spawn_blocking(move || audit.recent(limit, q.user.as_deref(), q.humans))
            .await
            .map_err(|e| ApiError::internal(e.to_string()))?
            .map_err(|e| ApiError::internal(e.to_string()))?;
    Ok(Json(rows))
}

/// Answer to an accepted command: it is on its way (202), not yet applied.
#[derive(Debug, Serialize)]
pub struct Accepted {
    #[serde(flatten)]
    pub sent: Sent,
    pub status: &'static str,
}

fn refuse(
    app: &App,
    a: &Authed,
    kind: &'static str,
    what: &str,
    detail: String,
    r: Refusal,
) -> ApiError {
    note(
        app,
        &a.user,
        Some(a.role),
        kind,
        what,
        detail,
        format!("refused: {r}"),
    );
    r.into()
}

async fn send(
    app: &App,
    a: &Authed,
    robot: Option<ward_proto::Id>,
    action: Result<Action, Refusal>,
    what: &str,
    detail: String,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    if a.role < Role::Operator {
        return Err(refuse(
            app,
            a,
            "command",
            what,
            detail,
            Refusal::Forbidden {
                role: a.role,
                what: "drive",
            },
        ));
    }
    let action = action.map_err(|r| refuse(app, a, "command", what, detail.clone(), r))?;
    if let Some(robot) = robot {
        let op = StationOp::Command { action };
        return relay::send(app, a, robot, op, "command", what, detail).await;
    }
    let (tx, rx) = oneshot::channel();
    let ok = app.shared.submit(Input::Command {
        user: a.user.clone(),
        role: a.role,
        action,
        reply: tx,
    });
    wait_sent(ok, rx).await
}

async fn wait_sent(
    ok: bool,
    rx: oneshot::Receiver<Result<Sent, Refusal>>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    if !ok {
        return Err(ApiError::unavailable("the teleop gateway is shutting down"));
    }
    match tokio::time::timeout(SUBMIT_TIMEOUT, rx).await {
        Ok(Ok(Ok(sent))) => Ok((
            StatusCode::ACCEPTED,
            Json(Accepted {
                sent,
                status: "sent; the robot acknowledges it when it arrives (see the audit trail)",
            }),
        )),
        // The task audited the refusal itself.
        Ok(Ok(Err(r))) => Err(r.into()),
        Ok(Err(_)) => Err(ApiError::unavailable(
            "the teleop gateway stopped before sending",
        )),
        Err(_) => Err(ApiError::unavailable(
            "the teleop gateway did not take the command in time",
        )),
    }
}

pub async fn cmd_speed(
    State(app): State<App>,
    a: Authed,
    q: Result<Query<RobotQuery>, axum::extract::rejection::QueryRejection>,
    Body(r): Body<SpeedReq>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    send(
        &app,
        &a,
        robot_of(&app, q)?,
        control::speed_action(r.v_mps),
        "speed",
        format!("{{\"v_mps\":{}}}", r.v_mps),
    )
    .await
}

pub async fn cmd_stop(
    State(app): State<App>,
    a: Authed,
    q: Result<Query<RobotQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let robot = robot_of(&app, q)?;
    send(&app, &a, robot, Ok(Action::Stop), "stop", String::new()).await
}

pub async fn cmd_mode(
    State(app): State<App>,
    a: Authed,
    q: Result<Query<RobotQuery>, axum::extract::rejection::QueryRejection>,
    Body(r): Body<ModeReq>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let robot = robot_of(&app, q)?;
    let d = serde_json::json!({"mode": r.mode}).to_string();
    send(&app, &a, robot, control::mode_action(&r.mode), "mode", d).await
}

pub async fn cmd_goal(
    State(app): State<App>,
    a: Authed,
    q: Result<Query<RobotQuery>, axum::extract::rejection::QueryRejection>,
    Body(r): Body<GoalReq>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let robot = robot_of(&app, q)?;
    let d = serde_json::json!({"goal": r.goal}).to_string();
    send(&app, &a, robot, control::goal_action(&r.goal), "goal", d).await
}

pub async fn estop(
    State(app): State<App>,
    a: Authed,
    Body(r): Body<EStopReq>,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let what = if r.engaged {
        "e-stop engage"
    } else {
        "e-stop release"
    };
    let detail =
        serde_json::json!({"engaged": r.engaged, "reason": r.reason, "robot": r.robot}).to_string();
    if a.must_change && !r.engaged {
        note(
            &app,
            &a.user,
            Some(a.role),
            "estop",
            what,
            detail,
            "refused: password change required".into(),
        );
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "password_change_required",
            "choose a new password before releasing an E-stop (POST /api/v1/password)",
        ));
    }
    if a.role < Role::Operator {
        return Err(refuse(
            &app,
            &a,
            "estop",
            what,
            detail,
            Refusal::Forbidden {
                role: a.role,
                what: "use the E-stop",
            },
        ));
    }
    let reason = control::estop_reason(r.reason.as_deref())
        .map_err(|e| refuse(&app, &a, "estop", what, detail.clone(), e))?;
    let scope = control::estop_scope(r.robot.as_deref())
        .map_err(|e| refuse(&app, &a, "estop", what, detail.clone(), e))?;
    // A release of another robot is that robot's gateway's to seal and send.
    if let (false, control::EStopScope::Robot(robot)) = (r.engaged, &scope) {
        if *robot != app.shared.robot {
            let op = StationOp::EStopRelease { reason };
            return relay::send(&app, &a, robot.clone(), op, "estop", what, detail).await;
        }
    }
    let (tx, rx) = oneshot::channel();
    let ok = app.shared.submit(Input::EStop {
        user: a.user.clone(),
        role: a.role,
        engaged: r.engaged,
        scope,
        reason,
        reply: tx,
    });
    wait_sent(ok, rx).await
}

/// Reads the `Origin` header, if any.
pub fn origin(headers: &HeaderMap) -> Option<&str> {
    headers.get(header::ORIGIN).and_then(|o| o.to_str().ok())
}
