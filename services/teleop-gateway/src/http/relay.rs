//! Requests about another robot of the fleet (`?robot=<id>`, or an E-stop
//! release's `robot`): handed to the bus task, which relays them to that
//! robot's own gateway (see [`crate::task`]'s station module), and answered
//! with what that gateway did. Audited here too, as the user's own action.

use axum::extract::Query;
use axum::http::StatusCode;
use axum::Json;
use serde::Deserialize;
use tokio::sync::oneshot;
use ward_proto::{Id, StationOp};

use super::api::{note, Accepted, SUBMIT_TIMEOUT};
use super::lease::ControlDto;
use super::{ApiError, App, Authed};
use crate::control::Refusal;
use crate::state::{Input, StationDone};

/// `?robot=<id>`: the robot a control or command request is for.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotQuery {
    #[serde(default)]
    pub robot: Option<String>,
}

/// The robot named, when it is not this gateway's own.
pub fn other_robot(app: &App, robot: Option<&str>) -> Result<Option<Id>, Refusal> {
    let Some(r) = robot else { return Ok(None) };
    let id = Id::new(r).map_err(|e| Refusal::Invalid(format!("robot `{r}`: {e}")))?;
    Ok((id != app.shared.robot).then_some(id))
}

/// The `?robot=` of a request, if it names another robot than this gateway's.
pub fn robot_of(
    app: &App,
    q: Result<Query<RobotQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Option<ward_proto::Id>, ApiError> {
    let Query(q) =
        q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", e.body_text()))?;
    Ok(other_robot(app, q.robot.as_deref())?)
}

/// Relays `op` on `robot` and waits for its gateway's answer; audits it.
async fn relay(
    app: &App,
    a: &Authed,
    robot: Id,
    op: StationOp,
    kind: &'static str,
    what: &str,
    detail: String,
) -> Result<StationDone, ApiError> {
    let (tx, rx) = oneshot::channel();
    let ok = app.shared.submit(Input::Station {
        robot: robot.clone(),
        user: a.user.clone(),
        role: a.role,
        op,
        reply: tx,
    });
    if !ok {
        return Err(ApiError::unavailable("the teleop gateway is shutting down"));
    }
    let result = match tokio::time::timeout(SUBMIT_TIMEOUT, rx).await {
        Ok(Ok(r)) => r.map_err(ApiError::from),
        Ok(Err(_)) => Err(ApiError::unavailable(
            "the teleop gateway stopped before relaying",
        )),
        Err(_) => Err(ApiError::unavailable(format!(
            "robot {robot}'s gateway did not answer in time"
        ))),
    };
    let outcome = match &result {
        Ok(_) => "ok".to_string(),
        Err(e) => format!("refused: {}", e.message),
    };
    note(
        app,
        &a.user,
        Some(a.role),
        kind,
        &format!("{what} (robot {robot})"),
        detail,
        outcome,
    );
    result
}

/// Take or release another robot's lease.
pub async fn control(
    app: &App,
    a: &Authed,
    robot: Id,
    op: StationOp,
    what: &str,
) -> Result<Json<ControlDto>, ApiError> {
    let detail = serde_json::json!({ "op": op }).to_string();
    let done = relay(app, a, robot.clone(), op, "control", what, detail).await?;
    Ok(Json(ControlDto {
        robot: robot.to_string(),
        driver: done.driver,
    }))
}

/// A command or an E-stop release for another robot, sent by its gateway.
pub async fn send(
    app: &App,
    a: &Authed,
    robot: Id,
    op: StationOp,
    kind: &'static str,
    what: &str,
    detail: String,
) -> Result<(StatusCode, Json<Accepted>), ApiError> {
    let done = relay(app, a, robot, op, kind, what, detail).await?;
    let sent = done
        .sent
        .ok_or_else(|| ApiError::internal("the robot's gateway sent nothing"))?;
    Ok((
        StatusCode::ACCEPTED,
        Json(Accepted {
            sent,
            status: "sent by the robot's own gateway; it acknowledges it when it arrives (see that gateway's audit trail)",
        }),
    ))
}
