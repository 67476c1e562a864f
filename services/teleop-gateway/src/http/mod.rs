//! The dashboard's HTTP side (axum): the router, the server's state, the
//! session-cookie extractor every API route and the WebSocket use, and the
//! Origin rule. Routes live in [`account`] (login, password), [`api`]
//! (REST), [`ws`] (live frames) and [`assets`] (the page, embedded in the
//! binary, and the floor map).

pub mod account;
pub mod api;
pub mod assets;
pub mod bodies;
pub mod error;
pub mod host;
pub mod lease;
pub mod observe;
pub mod relay;
pub mod tls;
pub mod ws;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Instant, SystemTime};

use axum::extract::{DefaultBodyLimit, FromRequestParts};
use axum::http::request::Parts;
use axum::http::{header, HeaderMap, Method};
use axum::routing::{get, post, MethodRouter};
use axum::Router;
use tokio::sync::watch;
use ward_nav::Mission;

use crate::auth::{LoginLimiter, Session, Sessions, COOKIE};
use crate::control::Role;
use crate::state::Shared;
use crate::users::Users;
pub use error::{ApiError, Body};

/// Where and how the dashboard is served.
#[derive(Debug, Clone)]
pub struct DashboardConfig {
    pub listen: SocketAddr,
    pub users_file: PathBuf,
    pub audit_db: PathBuf,
    /// Origins accepted besides the server's own (`http://<Host>`), e.g. a
    /// reverse proxy's `https://ward.example.org`.
    pub allowed_origins: Vec<String>,
    /// Mark the cookie `Secure` (behind a TLS-terminating proxy; always with [`Self::tls`]).
    pub secure_cookie: bool,
    /// Serve HTTPS with this certificate and key (then the cookie is
    /// `Secure` and every answer carries `Strict-Transport-Security`).
    pub tls: Option<tls::TlsFiles>,
    /// Host names the dashboard answers to besides IP addresses and
    /// `localhost` ([`host`]: the guard against DNS rebinding).
    pub allowed_hosts: Vec<String>,
    /// Filled with the address actually bound (port 0 picks a free one).
    pub bound: Arc<OnceLock<SocketAddr>>,
    /// How the audit trail is sealed and pruned.
    pub audit_policy: crate::audit::AuditPolicy,
}

impl DashboardConfig {
    pub fn new(listen: SocketAddr, users_file: PathBuf, audit_db: PathBuf) -> Self {
        DashboardConfig {
            listen,
            users_file,
            audit_db,
            allowed_origins: Vec::new(),
            secure_cookie: false,
            tls: None,
            allowed_hosts: Vec::new(),
            bound: Arc::new(OnceLock::new()),
            audit_policy: crate::audit::AuditPolicy::default(),
        }
    }
}

struct UsersCache {
    users: Users,
    stamp: Option<SystemTime>,
}

pub struct AppInner {
    pub shared: Arc<Shared>,
    pub mission: Arc<Mission>,
    pub cfg: DashboardConfig,
    sessions: Mutex<Sessions>,
    limiter: Mutex<LoginLimiter>,
    users: Mutex<UsersCache>,
    map_png: OnceLock<Vec<u8>>,
    /// The once-a-second frames, with vitals and without.
    pub slow: ws::SlowFrames,
    /// Turns true when the server shuts down; open WebSockets close on it.
    pub closing: watch::Sender<bool>,
}

/// The server's state, cheap to clone into every handler.
#[derive(Clone)]
pub struct App(pub Arc<AppInner>);

impl std::ops::Deref for App {
    type Target = AppInner;
    fn deref(&self) -> &AppInner {
        &self.0
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl App {
    pub fn new(
        shared: Arc<Shared>,
        mission: Arc<Mission>,
        cfg: DashboardConfig,
    ) -> anyhow::Result<App> {
        let users = Users::load(&cfg.users_file)?;
        let stamp = mtime(&cfg.users_file);
        Ok(App(Arc::new(AppInner {
            shared,
            mission,
            sessions: Mutex::new(Sessions::default()),
            limiter: Mutex::new(LoginLimiter::default()),
            users: Mutex::new(UsersCache { users, stamp }),
            map_png: OnceLock::new(),
            slow: ws::SlowFrames::default(),
            closing: watch::channel(false).0,
            cfg,
        })))
    }

    pub fn sessions(&self) -> std::sync::MutexGuard<'_, Sessions> {
        lock(&self.sessions)
    }

    pub fn limiter(&self) -> std::sync::MutexGuard<'_, LoginLimiter> {
        lock(&self.limiter)
    }

    /// The users as the file says now (re-read when it changed); sessions
    /// of users removed or given another role or password end, and so does their control.
    pub fn users(&self) -> Users {
        let stamp = mtime(&self.cfg.users_file);
        let mut c = lock(&self.users);
        if stamp != c.stamp {
            match Users::load(&self.cfg.users_file) {
                Ok(u) => {
                    c.users = u;
                    c.stamp = stamp;
                    let users = c.users.clone();
                    let gone = self
                        .sessions()
                        .revoke_changed(|name| users.get(name).map(|u| (u.role, u.hash.clone())));
                    for user in gone {
                        if self.shared.user_gone(&user) {
                            tracing::info!(user, "control released: user removed or role changed");
                        }
                    }
                }
                // Keep serving the last good file rather than locking everyone out.
                Err(e) => tracing::error!("users file changed but does not load: {e}"),
            }
        }
        c.users.clone()
    }

    pub fn map_png(&self) -> &[u8] {
        self.map_png
            .get_or_init(|| assets::grid_png(&self.mission.grid))
    }

    /// Is `origin` this server's own (same host as the request) or an allowed one?
    pub fn origin_ok(&self, origin: &str, headers: &HeaderMap) -> bool {
        if self.cfg.allowed_origins.iter().any(|o| o == origin) {
            return true;
        }
        let Some(host) = headers.get(header::HOST).and_then(|h| h.to_str().ok()) else {
            return false;
        };
        origin == format!("http://{host}") || origin == format!("https://{host}")
    }
}

fn mtime(p: &std::path::Path) -> Option<SystemTime> {
    std::fs::metadata(p).and_then(|m| m.modified()).ok()
}

/// The session token in the request's cookies.
pub fn session_token(headers: &HeaderMap) -> Option<String> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == COOKIE)
        .map(|(_, v)| v.to_string())
}

/// A request with a live session. State-changing requests that carry an
/// `Origin` must come from an accepted origin (with SameSite=Strict cookies,
/// a second line against cross-site requests). A user who must change their
/// password reaches only [`WHILE_MUST_CHANGE`] (403 `password_change_required`
/// elsewhere).
#[derive(Debug, Clone)]
pub struct Authed {
    pub token: String,
    pub user: String,
    pub role: Role,
    pub session: Session,
    /// The user's password was given to them and not yet changed.
    pub must_change: bool,
}

/// The routes a user who must change their password may use: who am I, the
/// change itself, logging out, and the E-stop (engaging is always allowed;
/// the handler refuses a release).
pub const WHILE_MUST_CHANGE: &[&str] = &[
    "/api/v1/me",
    "/api/v1/password",
    "/api/v1/logout",
    "/api/v1/estop",
];

impl FromRequestParts<App> for Authed {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, app: &App) -> Result<Self, Self::Rejection> {
        let token = session_token(&parts.headers).ok_or_else(ApiError::unauthenticated)?;
        // Picks up users removed or changed since the session began.
        let users = app.users();
        let session = app
            .sessions()
            .touch(&token, Instant::now())
            .ok_or_else(ApiError::unauthenticated)?;
        let must_change = users.get(&session.user).is_some_and(|u| u.must_change);
        if must_change && !WHILE_MUST_CHANGE.contains(&parts.uri.path()) {
            return Err(ApiError::new(
                axum::http::StatusCode::FORBIDDEN,
                "password_change_required",
                "choose a new password first (POST /api/v1/password)",
            ));
        }
        if !matches!(parts.method, Method::GET | Method::HEAD) {
            if let Some(o) = parts
                .headers
                .get(header::ORIGIN)
                .and_then(|o| o.to_str().ok())
            {
                if !app.origin_ok(o, &parts.headers) {
                    return Err(ApiError::bad_origin(o));
                }
            }
        }
        Ok(Authed {
            token,
            user: session.user.clone(),
            role: session.role,
            session,
            must_change,
        })
    }
}

/// Every route of the dashboard, as (method, path, handler). The router is
/// built from exactly this table; `openapi.yaml` documents it (a test checks
/// both ways).
fn table() -> Vec<(Method, &'static str, MethodRouter<App>)> {
    vec![
        (Method::GET, "/", get(assets::index)),
        (Method::GET, "/assets/{file}", get(assets::asset)),
        (Method::GET, "/healthz", get(api::healthz)),
        (Method::POST, "/api/v1/login", post(account::login)),
        (Method::POST, "/api/v1/logout", post(account::logout)),
        (Method::GET, "/api/v1/me", get(account::me)),
        (
            Method::POST,
            "/api/v1/password",
            post(account::change_password),
        ),
        (Method::GET, "/api/v1/state", get(api::state)),
        (Method::GET, "/api/v1/map", get(api::map)),
        (Method::GET, "/api/v1/map.png", get(assets::map_png)),
        (Method::GET, "/api/v1/sensors", get(api::sensors)),
        (Method::GET, "/api/v1/presence", get(api::presence)),
        (Method::GET, "/api/v1/policy", get(api::policy)),
        (Method::GET, "/api/v1/fleet", get(api::fleet)),
        (Method::GET, "/api/v1/audit", get(api::audit)),
        (
            Method::POST,
            "/api/v1/control/take",
            post(lease::take_control),
        ),
        (
            Method::POST,
            "/api/v1/control/release",
            post(lease::release_control),
        ),
        (Method::POST, "/api/v1/cmd/speed", post(api::cmd_speed)),
        (Method::POST, "/api/v1/cmd/stop", post(api::cmd_stop)),
        (Method::POST, "/api/v1/cmd/mode", post(api::cmd_mode)),
        (Method::POST, "/api/v1/cmd/goal", post(api::cmd_goal)),
        (Method::POST, "/api/v1/estop", post(api::estop)),
        (Method::GET, "/api/v1/ws", get(ws::upgrade)),
    ]
}

/// (method, path) of every route the server has.
pub fn routes() -> Vec<(Method, &'static str)> {
    table().into_iter().map(|(m, p, _)| (m, p)).collect()
}

pub fn router(app: App) -> Router {
    let mut r = Router::new();
    for (_, path, handler) in table() {
        r = r.route(path, handler);
    }
    let https = app.cfg.tls.is_some();
    let r = r
        .fallback(api::fallback)
        .layer(DefaultBodyLimit::max(16 * 1024))
        .layer(axum::middleware::from_fn_with_state(
            app.clone(),
            host::guard,
        ));
    let r = if https {
        r.layer(axum::middleware::from_fn(tls::hsts))
    } else {
        r
    };
    r.layer(axum::middleware::from_fn(observe::observe))
        .with_state(app)
}

/// Binds the dashboard's address (a clear error when it is taken).
pub async fn bind(cfg: &DashboardConfig) -> anyhow::Result<tokio::net::TcpListener> {
    let listener = tokio::net::TcpListener::bind(cfg.listen).await.map_err(|e| {
        anyhow::anyhow!(
            "dashboard: cannot listen on {}: {e} (choose another with --http-listen or WARD_HTTP_LISTEN)",
            cfg.listen
        )
    })?;
    let addr = listener.local_addr()?;
    let _ = cfg.bound.set(addr);
    Ok(listener)
}

/// Serves until `shutdown`, with the 1 Hz housekeeping (slow frames for
/// dashboards, session expiry).
pub async fn serve(
    app: App,
    listener: tokio::net::TcpListener,
    mut shutdown: watch::Receiver<bool>,
) -> anyhow::Result<()> {
    // Checked before anything is served: a bad certificate is a start-up error.
    let acceptor = app.cfg.tls.as_ref().map(tls::acceptor).transpose()?;
    let scheme = if acceptor.is_some() { "https" } else { "http" };
    tracing::info!("dashboard on {scheme}://{}/", listener.local_addr()?);
    let ticker = tokio::spawn(ws::slow_ticker(app.clone(), shutdown.clone()));
    let closing = app.closing.clone();
    let stop = async move {
        while shutdown.changed().await.is_ok() {
            if *shutdown.borrow() {
                break;
            }
        }
        let _ = closing.send(true);
    };
    let svc = router(app).into_make_service_with_connect_info::<SocketAddr>();
    match acceptor {
        None => {
            axum::serve(listener, svc)
                .with_graceful_shutdown(stop)
                .await?
        }
        Some(acceptor) => {
            // tap_io: the client's address reaches handlers as for plain TCP.
            use axum::serve::ListenerExt;
            let tls = tls::listener(listener, acceptor).tap_io(|_| {});
            axum::serve(tls, svc).with_graceful_shutdown(stop).await?
        }
    }
    ticker.abort();
    Ok(())
}
