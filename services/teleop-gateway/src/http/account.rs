//! The account's own routes: login, logout, who am I, and changing one's
//! password. A user whose password was given to them (the first admin's, or
//! one set with `ward user add --temporary`) must choose their own before
//! anything else; [`super::Authed`] enforces that on every other route.

use std::net::{IpAddr, SocketAddr};
use std::time::Instant;

use axum::extract::{ConnectInfo, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;

use super::api::note;
use super::bodies::{LoginReq, PasswordReq};
use super::{ApiError, App, Authed, Body};
use crate::auth::{Gate, COOKIE, LIFETIME};
use crate::control::Role;
use crate::users::{self, Users};

#[derive(Debug, Serialize)]
pub struct Me {
    pub user: String,
    pub role: Role,
    pub driver: bool,
    pub robot: String,
    pub site: String,
    /// The user must choose a new password before doing anything else.
    pub must_change_password: bool,
    /// The role may see patients' vitals.
    pub sees_vitals: bool,
}

fn me_of(app: &App, user: &str, role: Role, must_change_password: bool) -> Me {
    Me {
        user: user.to_string(),
        role,
        driver: app.shared.control().is_driver(user),
        robot: app.shared.robot.to_string(),
        site: app.shared.site.to_string(),
        must_change_password,
        sees_vitals: crate::control::sees_vitals(role),
    }
}

fn session_cookie(app: &App, token: &str) -> Result<HeaderValue, ApiError> {
    let cookie = format!(
        "{COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/; Max-Age={}{}",
        LIFETIME.as_secs(),
        if app.cfg.secure_cookie || app.cfg.tls.is_some() {
            "; Secure"
        } else {
            ""
        }
    );
    HeaderValue::from_str(&cookie).map_err(|e| ApiError::internal(e.to_string()))
}

/// Waits out the login limiter for (`ip`, `user`), or says how long to wait.
async fn pass_limiter(app: &App, ip: IpAddr, user: &str) -> Result<Instant, ApiError> {
    let now = Instant::now();
    let gate = app.limiter().attempt(ip, user, now);
    match gate {
        Gate::Check { wait } => {
            tokio::time::sleep(wait).await;
            Ok(now)
        }
        // Counted, not written one row each: a flood must not grow the trail.
        Gate::Throttled { retry_after } => {
            app.shared.view().counts.login_throttled += 1;
            let mut e = ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                "rate_limited",
                format!(
                    "too many login attempts from this address; try again in {} s",
                    retry_after.as_secs()
                ),
            );
            e.retry_after_s = Some(retry_after.as_secs().max(1));
            Err(e)
        }
    }
}

/// The user's role, password hash and must-change flag if `password` is
/// theirs (argon2 is deliberately slow: off the async threads).
async fn check_password(
    users: Users,
    user: &str,
    password: String,
) -> Result<Option<(Role, String, bool)>, ApiError> {
    let name = user.to_string();
    tokio::task::spawn_blocking(move || {
        users.authenticate(&name, &password).map(|role| {
            let u = users.get(&name);
            (
                role,
                u.map(|u| u.hash.clone()).unwrap_or_default(),
                u.is_some_and(|u| u.must_change),
            )
        })
    })
    .await
    .map_err(|e| ApiError::internal(format!("password check failed: {e}")))
}

pub async fn login(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    Body(req): Body<LoginReq>,
) -> Result<Response, ApiError> {
    if let Err(why) = req.check() {
        return Err(ApiError::new(StatusCode::BAD_REQUEST, "invalid_body", why));
    }
    let now = pass_limiter(&app, peer.ip(), &req.username).await?;
    let from = format!("{{\"from\":\"{}\"}}", peer.ip());
    let Some((role, credential, must_change)) =
        check_password(app.users(), &req.username, req.password).await?
    else {
        app.limiter().failed(peer.ip(), &req.username, now);
        note(
            &app,
            &req.username,
            None,
            "login",
            "login",
            from,
            "failed".into(),
        );
        return Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "bad_credentials",
            "wrong username or password",
        ));
    };
    app.limiter().succeeded(peer.ip(), &req.username);
    let token = app.sessions().create(&req.username, role, &credential, now);
    let outcome = if must_change {
        "ok; must change password"
    } else {
        "ok"
    };
    note(
        &app,
        &req.username,
        Some(role),
        "login",
        "login",
        from,
        outcome.into(),
    );
    let mut r = Json(me_of(&app, &req.username, role, must_change)).into_response();
    r.headers_mut()
        .insert(header::SET_COOKIE, session_cookie(&app, &token)?);
    Ok(r)
}

pub async fn logout(State(app): State<App>, a: Authed) -> Response {
    app.sessions().remove(&a.token);
    let still = app.sessions().user_has_session(&a.user);
    if !still && app.shared.user_gone(&a.user) {
        note(
            &app,
            &a.user,
            Some(a.role),
            "control",
            "release (logout)",
            String::new(),
            "ok".into(),
        );
    }
    note(
        &app,
        &a.user,
        Some(a.role),
        "login",
        "logout",
        String::new(),
        "ok".into(),
    );
    let mut r = StatusCode::NO_CONTENT.into_response();
    r.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static("ward_session=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"),
    );
    r
}

pub async fn me(State(app): State<App>, a: Authed) -> Json<Me> {
    Json(me_of(&app, &a.user, a.role, a.must_change))
}

/// Sets the caller's password after checking their current one (through the
/// login limiter: a stolen session cannot guess it faster than a login could).
/// Every session of the user ends, the caller's included; the answer carries
/// a fresh session cookie for the caller.
pub async fn change_password(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    a: Authed,
    Body(req): Body<PasswordReq>,
) -> Result<Response, ApiError> {
    let invalid = |why: String| {
        note(
            &app,
            &a.user,
            Some(a.role),
            "login",
            "change password",
            String::new(),
            format!("refused: {why}"),
        );
        ApiError::new(StatusCode::BAD_REQUEST, "invalid_body", why)
    };
    req.check().map_err(|why| invalid(why.to_string()))?;
    users::check_password(&req.new).map_err(|e| invalid(e.to_string()))?;
    let now = pass_limiter(&app, peer.ip(), &a.user).await?;
    let Some((role, _, _)) = check_password(app.users(), &a.user, req.current).await? else {
        app.limiter().failed(peer.ip(), &a.user, now);
        note(
            &app,
            &a.user,
            Some(a.role),
            "login",
            "change password",
            String::new(),
            "failed: wrong current password".into(),
        );
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "bad_credentials",
            "the current password is wrong",
        ));
    };
    app.limiter().succeeded(peer.ip(), &a.user);
    let (path, user, new) = (app.cfg.users_file.clone(), a.user.clone(), req.new);
    let credential = tokio::task::spawn_blocking(move || set_password(&path, &user, &new))
        .await
        .map_err(|e| ApiError::internal(format!("password change failed: {e}")))?
        .map_err(|e| ApiError::internal(format!("password change failed: {e}")))?;
    // Reloading the file ends every session made with the old password.
    let _ = app.users();
    let token = app
        .sessions()
        .create(&a.user, role, &credential, Instant::now());
    note(
        &app,
        &a.user,
        Some(role),
        "login",
        "change password",
        String::new(),
        "ok".into(),
    );
    let mut r = Json(me_of(&app, &a.user, role, false)).into_response();
    r.headers_mut()
        .insert(header::SET_COOKIE, session_cookie(&app, &token)?);
    Ok(r)
}

/// Writes `user`'s new password to the users file (read fresh, so edits made
/// by `ward user` meanwhile are kept); returns the new hash.
fn set_password(
    path: &std::path::Path,
    user: &str,
    new: &str,
) -> Result<String, users::UsersError> {
    let mut all = Users::load(path)?;
    let u = all
        .users
        .iter_mut()
        .find(|u| u.name == user)
        .ok_or_else(|| users::UsersError::Invalid(format!("user `{user}` was removed")))?;
    u.hash = users::hash_password(new)?;
    u.must_change = false;
    let hash = u.hash.clone();
    all.save(path)?;
    Ok(hash)
}
