//! The control lease's endpoints: take it (an admin may force it) and give
//! it back, for this gateway's robot or, with `?robot=`, another robot of the
//! fleet through its own gateway ([`super::relay`]). Every attempt is audited.

use axum::extract::{Query, State};
use axum::http::StatusCode;
use axum::Json;
use serde::{Deserialize, Serialize};
use ward_proto::StationOp;

use super::api::note;
use super::relay::{self, other_robot, robot_of, RobotQuery};
use super::{ApiError, App, Authed};
use crate::state::{self, unix_now_s};

#[derive(Debug, Deserialize)]
pub struct TakeQuery {
    #[serde(default)]
    pub force: bool,
    /// Another robot of the fleet, taken through its own gateway.
    #[serde(default)]
    pub robot: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct ControlDto {
    pub robot: String,
    pub driver: state::Driver,
}

fn control_dto(app: &App) -> ControlDto {
    let scripted = app.shared.view().scripted;
    ControlDto {
        robot: app.shared.robot.to_string(),
        driver: state::driver(&app.shared.control(), scripted),
    }
}

pub async fn take_control(
    State(app): State<App>,
    a: Authed,
    q: Result<Query<TakeQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<ControlDto>, ApiError> {
    let Query(q) =
        q.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", e.body_text()))?;
    if let Some(robot) = other_robot(&app, q.robot.as_deref())? {
        let op = StationOp::Take { force: q.force };
        return relay::control(&app, &a, robot, op, "take").await;
    }
    let before = app.shared.control().holder().cloned();
    let r = app
        .shared
        .control()
        .take(&a.user, a.role, q.force, unix_now_s());
    let detail = format!(
        "{{\"force\":{},\"from\":{:?}}}",
        q.force,
        before.map(|h| h.user)
    );
    match r {
        Ok(()) => {
            note(
                &app,
                &a.user,
                Some(a.role),
                "control",
                "take",
                detail,
                "ok".into(),
            );
            Ok(Json(control_dto(&app)))
        }
        Err(e) => {
            note(
                &app,
                &a.user,
                Some(a.role),
                "control",
                "take",
                detail,
                format!("refused: {e}"),
            );
            Err(e.into())
        }
    }
}

pub async fn release_control(
    State(app): State<App>,
    a: Authed,
    q: Result<Query<RobotQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<ControlDto>, ApiError> {
    if let Some(robot) = robot_of(&app, q)? {
        return relay::control(&app, &a, robot, StationOp::Release, "release").await;
    }
    let r = app.shared.control().release(&a.user, a.role);
    match r {
        Ok(()) => {
            note(
                &app,
                &a.user,
                Some(a.role),
                "control",
                "release",
                String::new(),
                "ok".into(),
            );
            Ok(Json(control_dto(&app)))
        }
        Err(e) => {
            note(
                &app,
                &a.user,
                Some(a.role),
                "control",
                "release",
                String::new(),
                format!("refused: {e}"),
            );
            Err(e.into())
        }
    }
}
