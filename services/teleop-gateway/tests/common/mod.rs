//! A teleop gateway with its dashboard on a real Zenoh session (deployment
//! shape: no simulator, Unix clock, commands straight to the robot's keys),
//! four users (one per role), and an HTTP client that carries cookies by hand.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::sync::watch;
use ward_proto::Id;
use ward_runtime::{open_session, RunOptions, ZenohConfig};
use ward_teleop_gateway::control::Role;
use ward_teleop_gateway::users::Users;
use ward_teleop_gateway::{DashboardConfig, TeleopConfig, TeleopGateway};

pub const USERS: [(&str, Role, &str); 4] = [
    ("adm", Role::Admin, "admin-password-1"),
    ("op", Role::Operator, "operator-password-1"),
    ("nurse", Role::Viewer, "viewer-password-1"),
    ("doc", Role::Clinician, "clinician-password-1"),
];

pub struct Server {
    pub addr: SocketAddr,
    pub dir: PathBuf,
    pub audit_db: PathBuf,
    stop: watch::Sender<bool>,
    handle: tokio::task::JoinHandle<anyhow::Result<TeleopGateway>>,
    session: zenoh::Session,
}

impl Server {
    pub async fn start(name: &str) -> Server {
        Server::start_with(name, |_, _| {}).await
    }

    /// Starts with the dashboard's settings changed by `tune` (given the
    /// settings and the server's own temporary folder).
    pub async fn start_with(
        name: &str,
        tune: impl FnOnce(&mut DashboardConfig, &std::path::Path),
    ) -> Server {
        Server::start_on(name, &ZenohConfig::default(), tune).await
    }

    /// [`Server::start_with`] on a Zenoh session of the given configuration
    /// (to reach other sessions).
    pub async fn start_on(
        name: &str,
        zenoh: &ZenohConfig,
        tune: impl FnOnce(&mut DashboardConfig, &std::path::Path),
    ) -> Server {
        let dir = std::env::temp_dir().join(format!(
            "ward-{name}-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos())
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        let users_file = dir.join("users.toml");
        let mut u = Users::default();
        for (n, r, p) in USERS {
            u.upsert(n, r, p).expect("user");
        }
        u.save(&users_file).expect("save users");
        let audit_db = dir.join("audit.db");
        let session = open_session(zenoh).await.expect("zenoh session");
        let task = TeleopGateway::new(TeleopConfig {
            site: Id::new("gh1").expect("id"),
            instance: Id::new("main").expect("id"),
            robot: Id::new("r1").expect("id"),
            via_netem: false,
            simulated_clock: false,
            scripted: false,
            operator_key: Some(ward_proto::SealKey::from_secret([11; 32])),
        })
        .expect("gateway");
        let mut dash = DashboardConfig::new(
            "127.0.0.1:0".parse().expect("addr"),
            users_file,
            audit_db.clone(),
        );
        tune(&mut dash, &dir);
        let bound = dash.bound.clone();
        let mission = tokio::task::spawn_blocking(ward_nav::Mission::embedded_ward)
            .await
            .expect("mission");
        let (stop, rx) = watch::channel(false);
        let s2 = session.clone();
        let handle = tokio::spawn(async move {
            ward_teleop_gateway::run(&s2, task, mission, dash, RunOptions::default(), rx).await
        });
        let t0 = Instant::now();
        let addr = loop {
            if let Some(a) = bound.get() {
                break *a;
            }
            assert!(!handle.is_finished(), "gateway stopped during start-up");
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "dashboard never bound"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        };
        Server {
            addr,
            dir,
            audit_db,
            stop,
            handle,
            session,
        }
    }

    /// The gateway's own Zenoh session (to publish what a sensor would).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    pub async fn stop(self) {
        let _ = self.stop.send(true);
        tokio::time::timeout(Duration::from_secs(20), self.handle)
            .await
            .expect("gateway stops in time")
            .expect("join")
            .expect("gateway ran cleanly");
        self.session.close().await.expect("close session");
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Logs in and returns the `Cookie` header value.
pub async fn login(http: &reqwest::Client, s: &Server, user: &str, pw: &str) -> String {
    let r = http
        .post(s.url("/api/v1/login"))
        .json(&serde_json::json!({"username": user, "password": pw}))
        .send()
        .await
        .expect("login request");
    assert_eq!(r.status(), 200, "login {user}");
    let set = r
        .headers()
        .get(reqwest::header::SET_COOKIE)
        .and_then(|v| v.to_str().ok())
        .expect("Set-Cookie")
        .to_string();
    assert!(set.contains("HttpOnly"), "{set}");
    assert!(set.contains("SameSite=Strict"), "{set}");
    set.split(';').next().expect("cookie").to_string()
}

pub fn pw(user: &str) -> &'static str {
    USERS
        .iter()
        .find(|u| u.0 == user)
        .map(|u| u.2)
        .expect("known user")
}

/// `GET path` with the session `cookie`: the status and the JSON body (null if none).
pub async fn get_json(
    http: &reqwest::Client,
    s: &Server,
    path: &str,
    cookie: &str,
) -> (u16, serde_json::Value) {
    let r = http
        .get(s.url(path))
        .header("Cookie", cookie)
        .send()
        .await
        .expect("request");
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(serde_json::Value::Null))
}

/// [`get_json`] that must answer 200.
pub async fn get_ok(
    http: &reqwest::Client,
    s: &Server,
    path: &str,
    cookie: &str,
) -> serde_json::Value {
    let (status, v) = get_json(http, s, path, cookie).await;
    assert_eq!(status, 200, "GET {path}: {v}");
    v
}
