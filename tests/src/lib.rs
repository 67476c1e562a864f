//! Shared helpers for Ward's cross-service tests (the tests live in `tests/tests/`).

use ward_proto::{ControllerKind, Id};
use ward_sim::DelayProfile;

pub fn id(s: &str) -> Id {
    Id::new(s).expect("valid id")
}

/// A scenario with the shipped tuned gains.
pub fn scenario(
    seed: u64,
    controller: ControllerKind,
    delay_s: f64,
    duration_s: f64,
) -> ward::trial::Trial {
    let mut s = ward::trial::Trial::new(seed, controller, DelayProfile::constant(delay_s));
    s.duration_s = Some(duration_s);
    s.spid = ward_robot_agent::tuned_spid_gains();
    s
}

/// A fresh directory `ward-<name>-<pid>` under the temp dir, a users file in
/// it holding `users` (name, role, password), and a dashboard on a free
/// localhost port with its audit trail beside them: the platform's
/// dashboard as the real-time tests run it.
pub fn dashboard(
    name: &str,
    users: &[(&str, ward_teleop_gateway::control::Role, &str)],
) -> (std::path::PathBuf, ward_teleop_gateway::DashboardConfig) {
    let dir = std::env::temp_dir().join(format!("ward-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let users_file = dir.join("users.toml");
    let mut file = ward_teleop_gateway::users::Users::default();
    for (user, role, password) in users {
        file.upsert(user, *role, password).expect("user");
    }
    file.save(&users_file).expect("save");
    let dash = ward_teleop_gateway::DashboardConfig::new(
        "127.0.0.1:0".parse().expect("addr"),
        users_file,
        dir.join("audit.db"),
    );
    (dir, dash)
}

/// `ward up`'s shape in real time: the busy ward at `delay_s` each way,
/// `ddpg` from the policy and learner seed shipped for it, every service on
/// its own Zenoh session and the dashboard `dash`. Returns the running
/// platform, the switch that stops it, and the dashboard's address once it
/// listens.
pub async fn ward_up(
    seed: u64,
    delay_s: f64,
    dash: ward_teleop_gateway::DashboardConfig,
) -> (
    tokio::task::JoinHandle<anyhow::Result<ward::embedded::Outcome>>,
    tokio::sync::watch::Sender<bool>,
    std::net::SocketAddr,
) {
    let bound = dash.bound.clone();
    let mut sc = scenario(seed, ControllerKind::Ddpg, delay_s, 1.0e6);
    let (policy, learner_seed) = ward::shipped::for_scenario(&sc.world.name)
        .expect("manifest")
        .expect("a policy is shipped for the busy ward");
    sc.policy = Some(policy);
    sc.learner_seed = Some(learner_seed);
    sc.lockstep = false;
    sc.duration_s = None;
    sc.dashboard = Some(dash);
    let (stop, rx) = tokio::sync::watch::channel(false);
    let mesh = ward_runtime::ZenohConfig::loopback_mesh(ward::embedded::PEERS).expect("ports");
    let platform = tokio::spawn(async move { ward::embedded::run_on(&sc, &mesh, rx, false).await });
    let t0 = std::time::Instant::now();
    let addr = loop {
        assert!(
            !platform.is_finished(),
            "the platform stopped during start-up"
        );
        if let Some(a) = bound.get() {
            break *a;
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(60),
            "dashboard not listening"
        );
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    };
    (platform, stop, addr)
}

/// The dashboard's API as one logged-in user: an HTTP client and the
/// session cookie it got at login.
pub struct DashApi {
    pub http: reqwest::Client,
    /// `http://HOST:PORT`.
    pub base: String,
    /// `ward_session=…`, for a `Cookie` header.
    pub cookie: String,
}

impl DashApi {
    /// Logs in (the login must succeed).
    pub async fn login(base: String, user: &str, password: &str) -> DashApi {
        let http = reqwest::Client::new();
        let r = http
            .post(format!("{base}/api/v1/login"))
            .json(&serde_json::json!({"username": user, "password": password}))
            .send()
            .await
            .expect("login");
        assert!(r.status().is_success(), "login {user}: {}", r.status());
        let cookie = r
            .headers()
            .get(reqwest::header::SET_COOKIE)
            .and_then(|c| c.to_str().ok())
            .and_then(|c| c.split(';').next())
            .expect("session cookie")
            .to_string();
        DashApi { http, base, cookie }
    }

    /// POSTs `body` to `path`: the status and the JSON answer (null if none).
    pub async fn send(&self, path: &str, body: serde_json::Value) -> (u16, serde_json::Value) {
        let r = self
            .http
            .post(format!("{}{path}", self.base))
            .header(reqwest::header::COOKIE, &self.cookie)
            .json(&body)
            .send()
            .await
            .expect("post");
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(serde_json::Value::Null))
    }

    /// POSTs `body` to `path`, which must succeed; the JSON answer.
    pub async fn post(&self, path: &str, body: serde_json::Value) -> serde_json::Value {
        let (status, v) = self.send(path, body).await;
        assert!((200..300).contains(&status), "POST {path}: {status} {v}");
        v
    }

    /// GETs `path` as JSON (which must succeed).
    pub async fn get(&self, path: &str) -> serde_json::Value {
        let r = self
            .http
            .get(format!("{}{path}", self.base))
            .header(reqwest::header::COOKIE, &self.cookie)
            .send()
            .await
            .expect("get");
        assert!(r.status().is_success(), "GET {path}: {}", r.status());
        r.json().await.expect("json")
    }

    pub async fn state(&self) -> serde_json::Value {
        self.get("/api/v1/state").await
    }
}

/// In a Prometheus text scrape: the values of the samples `name` whose
/// labels include every pair of `labels`.
pub fn metric_samples(text: &str, name: &str, labels: &[(&str, &str)]) -> Vec<f64> {
    text.lines()
        .filter_map(|l| {
            let rest = l.strip_prefix(name)?;
            let (lbl, value) = match rest.strip_prefix('{') {
                Some(r) => r.split_once("} ")?,
                None => ("", rest.strip_prefix(' ')?),
            };
            labels
                .iter()
                .all(|(k, v)| lbl.split(',').any(|p| p == format!("{k}=\"{v}\"")))
                .then(|| value.trim().parse().ok())
                .flatten()
        })
        .collect()
}

/// The first such sample's value.
pub fn metric_sample(text: &str, name: &str, labels: &[(&str, &str)]) -> Option<f64> {
    metric_samples(text, name, labels).first().copied()
}
