//! One control lease per robot, whichever dashboard drives it, over real
//! Zenoh sessions: r1's dashboard picks r2, whose own gateway (another
//! session, no dashboard) holds r2's lease and sends r2's commands. A second
//! user is refused while the first holds it, the lease is renewed while its
//! holder has a session and given back at logout, and a robot whose gateway
//! does not answer is a 503, not a hang.
mod common;

use std::time::{Duration, Instant};

use common::{get_ok, login, pw, Server};
use tokio::sync::watch;
use ward_proto::{decode, EStop, Id, OperatorCommand};
use ward_runtime::{open_session, run_task, RunOptions, ZenohConfig};
use ward_teleop_gateway::{TeleopConfig, TeleopGateway};

/// r2's own gateway, as `--no-dashboard` runs it in a deployment.
fn home_station() -> TeleopGateway {
    TeleopGateway::new(TeleopConfig {
        site: Id::new("gh1").expect("id"),
        instance: Id::new("r2").expect("id"),
        robot: Id::new("r2").expect("id"),
        via_netem: false,
        simulated_clock: false,
        scripted: false,
        operator_key: Some(ward_proto::SealKey::from_secret([11; 32])),
    })
    .expect("gateway")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dashboard_drives_another_robot_under_that_robot_s_one_lease() {
    let mesh = ZenohConfig::loopback_mesh(2).expect("mesh");
    let s = Server::start_on("drive-another", &mesh[0], |_, _| {}).await;
    let home = open_session(&mesh[1]).await.expect("session");
    let (stop, rx) = watch::channel(false);
    let h2 = home.clone();
    let station = tokio::spawn(async move {
        run_task(&h2, home_station(), RunOptions::default(), rx)
            .await
            .map(|_| ())
    });
    let (tx, sent) = std::sync::mpsc::channel::<(String, String, String)>();
    let _sub = home
        .declare_subscriber("ward/gh1/robot/r2/*")
        .callback(move |x| {
            let key = x.key_expr().as_str().to_string();
            let bytes = x.payload().to_bytes();
            if let Ok(env) = decode::<OperatorCommand>(&key, &bytes) {
                let what = format!("{:?} by {}", env.body.action, env.body.operator);
                let _ = tx.send((key, env.src, what));
            } else if let Ok(env) = decode::<EStop>(&key, &bytes) {
                let what = format!(
                    "estop {} by {} sealed {}",
                    env.body.engaged,
                    env.body.operator,
                    env.body.seal.is_some()
                );
                let _ = tx.send((key, env.src, what));
            }
        })
        .await
        .expect("subscribe");
    let http = reqwest::Client::new();
    let op = login(&http, &s, "op", pw("op")).await;
    let doc = login(&http, &s, "doc", pw("doc")).await;
    let nurse = login(&http, &s, "nurse", pw("nurse")).await;
    let post = |path: &str, cookie: &str, body: Option<serde_json::Value>| {
        let mut r = http.post(s.url(path)).header("Cookie", cookie.to_string());
        if let Some(b) = body {
            r = r.json(&b);
        }
        r.send()
    };
    // The two sessions connect in the background: until they do, r2's
    // gateway cannot answer (503).
    let deadline = Instant::now() + Duration::from_secs(20);
    let taken: serde_json::Value = loop {
        let r = post("/api/v1/control/take?robot=r2", &op, None)
            .await
            .expect("take");
        if r.status() == 200 {
            break r.json().await.expect("json");
        }
        assert_eq!(r.status(), 503, "only an unanswered relay may fail here");
        assert!(Instant::now() < deadline, "r2's gateway never answered");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(taken["robot"], "r2");
    assert_eq!(
        (
            taken["driver"]["kind"].as_str(),
            taken["driver"]["user"].as_str()
        ),
        (Some("human"), Some("op@r1")),
        "r2's gateway holds r2's lease for op at r1's station: {taken}"
    );

    let r = post("/api/v1/control/take?robot=r2", &doc, None)
        .await
        .expect("take");
    assert_eq!(r.status(), 409, "one lease per robot");
    let v: serde_json::Value = r.json().await.expect("json");
    assert_eq!(v["code"], "control_held");
    assert!(
        v["error"].as_str().is_some_and(|e| e.contains("op@r1")),
        "{v}"
    );
    let r = post("/api/v1/control/take?robot=r2", &nurse, None)
        .await
        .expect("take");
    assert_eq!(
        r.status(),
        403,
        "a viewer may not take control, there either"
    );

    let r = post(
        "/api/v1/cmd/speed?robot=r2",
        &op,
        Some(serde_json::json!({"v_mps": 0.4})),
    )
    .await
    .expect("speed");
    assert_eq!(r.status(), 202);
    let v: serde_json::Value = r.json().await.expect("json");
    assert_eq!(v["key"], "ward/gh1/robot/r2/cmd", "{v}");
    let r = post(
        "/api/v1/cmd/speed?robot=r2",
        &op,
        Some(serde_json::json!({"v_mps": 3.0})),
    )
    .await
    .expect("speed");
    assert_eq!(r.status(), 400, "out of the dashboard's range");
    let r = post("/api/v1/cmd/stop?robot=r2", &doc, None)
        .await
        .expect("stop");
    assert_eq!(r.status(), 409, "only the lease's holder drives r2");
    let r = post(
        "/api/v1/estop",
        &op,
        Some(serde_json::json!({"engaged": false, "robot": "r2", "reason": "clear"})),
    )
    .await
    .expect("release");
    assert_eq!(
        r.status(),
        202,
        "the holder releases r2's E-stop through r2's gateway"
    );

    // Renewed while op has a session: still op's well past the lapse time.
    tokio::time::sleep(Duration::from_secs_f64(
        ward_teleop_gateway::control::REMOTE_LEASE_S + 2.0,
    ))
    .await;
    let r = post("/api/v1/control/take?robot=r2", &doc, None)
        .await
        .expect("take");
    assert_eq!(
        r.status(),
        409,
        "the lease is renewed while op is logged in"
    );
    let fleet = get_ok(&http, &s, "/api/v1/state", &op).await;
    assert_eq!(fleet["robot"], "r1", "the page's own robot is unchanged");

    // Logout gives r2 back.
    let r = post("/api/v1/logout", &op, None).await.expect("logout");
    assert!(r.status().is_success(), "logout: {}", r.status());
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let r = post("/api/v1/control/take?robot=r2", &doc, None)
            .await
            .expect("take");
        if r.status() == 200 {
            let v: serde_json::Value = r.json().await.expect("json");
            assert_eq!(v["driver"]["user"], "doc@r1");
            break;
        }
        assert!(
            Instant::now() < deadline,
            "op's lease on r2 was not given back at logout: {}",
            r.status()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }

    let t0 = Instant::now();
    let r = post("/api/v1/control/take?robot=r9", &doc, None)
        .await
        .expect("take");
    assert_eq!(r.status(), 503, "no gateway of r9 answers");
    assert!(t0.elapsed() < Duration::from_secs(6), "{:?}", t0.elapsed());

    tokio::time::sleep(Duration::from_millis(300)).await;
    let got: Vec<(String, String, String)> = sent.try_iter().collect();
    assert_eq!(
        got,
        [
            (
                "ward/gh1/robot/r2/cmd".to_string(),
                "teleop-gateway/r2".to_string(),
                "Speed { v_mps: 0.4 } by op@r1".to_string()
            ),
            (
                "ward/gh1/robot/r2/estop".to_string(),
                "teleop-gateway/r2".to_string(),
                "estop false by op@r1 sealed true".to_string()
            ),
        ],
        "r2's own gateway sent what op asked, once each, under its own numbering"
    );
    let rows = get_ok(&http, &s, "/api/v1/audit?limit=1000", &doc).await;
    let actions: Vec<String> = rows
        .as_array()
        .expect("rows")
        .iter()
        .filter(|r| r["user"] == "op" || r["user"] == "doc")
        .filter_map(|r| {
            let a = r["action"].as_str()?;
            a.contains("(robot r2)").then(|| {
                format!(
                    "{} {a}: {}",
                    r["user"].as_str().unwrap_or("?"),
                    r["outcome"]
                )
            })
        })
        .collect();
    for want in [
        "op take (robot r2): \"ok\"",
        "op speed (robot r2): \"ok\"",
        "op e-stop release (robot r2): \"ok\"",
        "doc take (robot r2): \"ok\"",
    ] {
        assert!(
            actions.iter().any(|a| a == want),
            "this dashboard's trail records {want}: {actions:?}"
        );
    }
    assert!(
        actions
            .iter()
            .any(|a| a.starts_with("doc take (robot r2): \"refused")),
        "{actions:?}"
    );
    let _ = stop.send(true);
    station
        .await
        .expect("join")
        .expect("r2's gateway ran cleanly");
    home.close().await.expect("close");
    s.stop().await;
}
