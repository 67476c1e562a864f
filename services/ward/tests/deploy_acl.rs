//! The deployment's Zenoh security, without Docker: a real router built from
//! `deploy/zenoh/router.json5` (its user/password auth and access control; on
//! loopback TCP, so without the TLS backbone) and real client sessions with
//! `ward`'s own ZenohConfig. Checks that the files parse, that a client
//! without credentials or with a wrong password cannot connect, and that a
//! robot command is delivered from the teleop gateway but dropped from a
//! sensor gateway, and that a robot's agent publishes its own robot's keys
//! only. The chaos test checks the same against the compose
//! deployment, with mutual TLS between nodes.

use std::path::{Path, PathBuf};
use std::time::Duration;

use ward_runtime::{open_session, ZenohConfig};
use zenoh::Wait;

fn deploy(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy")
        .join(p)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

struct Fixture {
    dir: PathBuf,
    endpoint: String,
}

impl Fixture {
    fn new(tag: &str) -> Fixture {
        let dir = std::env::temp_dir().join(format!("ward-acl-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("tmp dir");
        let users = [
            ("router-ward", "pw-router"),
            ("sensor-gateway", "pw-sensor"),
            ("teleop-gateway", "pw-teleop"),
            ("robot-r1", "pw-agent"),
            ("robot-r2", "pw-agent-r2"),
            ("sim", "pw-sim"),
            ("monitor", "pw-monitor"),
            ("learner", "pw-learner"),
        ];
        let dict: String = users.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
        std::fs::write(dir.join("users.txt"), dict).expect("users");
        for (u, p) in users {
            std::fs::write(dir.join(u), p).expect("pw");
        }
        std::fs::write(dir.join("wrong"), "not-the-password").expect("pw");
        Fixture {
            endpoint: format!("tcp/127.0.0.1:{}", free_port()),
            dir,
        }
    }

    fn router_config(&self) -> zenoh::Config {
        let mut c =
            zenoh::Config::from_file(deploy("zenoh/router.json5")).expect("router.json5 parses");
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v).unwrap_or_else(|e| panic!("{k}: {e}"))
        };
        set(
            &mut c,
            "listen/endpoints",
            format!("[\"{}\"]", self.endpoint),
        );
        set(&mut c, "connect/endpoints", "[]".into());
        set(
            &mut c,
            "transport/auth/usrpwd/dictionary_file",
            format!("\"{}\"", self.dir.join("users.txt").display()),
        );
        c
    }

    fn client(&self, user: Option<&str>, pw: Option<&str>) -> ZenohConfig {
        ZenohConfig {
            mode: "client".into(),
            connect: vec![self.endpoint.clone()],
            user: user.map(str::to_string),
            password_file: pw.map(|p| self.dir.join(p)),
            ..ZenohConfig::default()
        }
    }
}

#[test]
fn client_config_parses() {
    zenoh::Config::from_file(deploy("zenoh/client.json5")).expect("client.json5 parses");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_refuses_clients_without_valid_credentials() {
    let f = Fixture::new("auth");
    let router = zenoh::open(f.router_config()).await.expect("router opens");
    assert!(
        open_session(&f.client(None, None)).await.is_err(),
        "a client without credentials connected"
    );
    assert!(
        open_session(&f.client(Some("sensor-gateway"), Some("wrong")))
            .await
            .is_err(),
        "a client with a wrong password connected"
    );
    let ok = open_session(&f.client(Some("sensor-gateway"), Some("sensor-gateway")))
        .await
        .expect("a client with its credentials connects");
    ok.close().await.expect("close");
    router.close().await.expect("close");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn acl_drops_a_sensor_gateways_robot_command() {
    let f = Fixture::new("acl");
    let router = zenoh::open(f.router_config()).await.expect("router opens");
    let agent = open_session(&f.client(Some("robot-r1"), Some("robot-r1")))
        .await
        .expect("agent");
    let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
    let _sub = agent
        .declare_subscriber("ward/gh1/robot/r1/cmd")
        .callback(move |s| {
            let _ = tx.send(s.payload().to_bytes().into_owned());
        })
        .await
        .expect("subscribe");
    let sensor = open_session(&f.client(Some("sensor-gateway"), Some("sensor-gateway")))
        .await
        .expect("sensor");
    let teleop = open_session(&f.client(Some("teleop-gateway"), Some("teleop-gateway")))
        .await
        .expect("teleop");
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..3 {
        sensor
            .put("ward/gh1/robot/r1/cmd", b"from-sensor".to_vec())
            .await
            .expect("put");
        teleop
            .put("ward/gh1/robot/r1/cmd", b"from-teleop".to_vec())
            .await
            .expect("put");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(700)).await;
    let got: Vec<Vec<u8>> = rx.try_iter().collect();
    let from = |w: &[u8]| got.iter().filter(|g| g.as_slice() == w).count();
    assert_eq!(
        from(b"from-sensor"),
        0,
        "the sensor gateway's command arrived"
    );
    assert_eq!(
        from(b"from-teleop"),
        3,
        "the teleop gateway's commands (the control) did not all arrive"
    );
    for s in [sensor, teleop, agent, router] {
        s.close().await.expect("close");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robots_identity_publishes_only_its_own_robots_keys() {
    let f = Fixture::new("per-robot");
    let router = zenoh::open(f.router_config()).await.expect("router opens");
    let monitor = open_session(&f.client(Some("monitor"), Some("monitor")))
        .await
        .expect("monitor");
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let _sub = monitor
        .declare_subscriber("ward/gh1/robot/**")
        .callback(move |s| {
            let _ = tx.send(s.key_expr().as_str().to_string());
        })
        .await
        .expect("subscribe");
    let r1 = open_session(&f.client(Some("robot-r1"), Some("robot-r1")))
        .await
        .expect("robot r1's agent");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let own = [
        "ward/gh1/robot/r1/telemetry",
        "ward/gh1/robot/r1/hw/actuation",
    ];
    let other = [
        "ward/gh1/robot/r2/telemetry",
        "ward/gh1/robot/r2/hw/actuation",
        "ward/gh1/robot/r1/cmd",
        "ward/gh1/robot/r1/estop",
    ];
    for _ in 0..3 {
        for k in own.iter().chain(other.iter()) {
            r1.put(*k, b"x".to_vec()).await.expect("put");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(700)).await;
    let got: Vec<String> = rx.try_iter().collect();
    let n = |k: &str| got.iter().filter(|g| g.as_str() == k).count();
    for k in own {
        assert_eq!(
            n(k),
            3,
            "{k}: robot r1's own key (the control) did not arrive: {got:?}"
        );
    }
    for k in other {
        assert_eq!(n(k), 0, "{k}: robot r1 published a key not its own");
    }
    for s in [r1, monitor, router] {
        s.close().await.expect("close");
    }
}

/// Patients' vitals reach the dashboard's gateway only: neither a robot's
/// identity nor the monitor receives them, though both hear the other IoT kinds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vitals_reach_only_the_dashboards_gateway() {
    let f = Fixture::new("vitals");
    let router = zenoh::open(f.router_config()).await.expect("router opens");
    let (tx, rx) = std::sync::mpsc::channel::<(&'static str, String)>();
    let mut sessions = Vec::new();
    let mut subs = Vec::new();
    for (who, keys) in [
        ("teleop-gateway", &["ward/gh1/iot/**"][..]),
        ("monitor", &["ward/gh1/iot/**"][..]),
        (
            "robot-r1",
            &["ward/gh1/iot/door/*", "ward/gh1/iot/vitals/*"][..],
        ),
    ] {
        let s = open_session(&f.client(Some(who), Some(who)))
            .await
            .unwrap_or_else(|e| panic!("{who}: {e}"));
        for k in keys {
            let tx = tx.clone();
            // A declaration the ACL refuses is dropped by the router: nothing arrives on it.
            if let Ok(sub) = s
                .declare_subscriber(*k)
                .callback(move |x| {
                    let _ = tx.send((who, x.key_expr().as_str().to_string()));
                })
                .await
            {
                subs.push(sub);
            }
        }
        sessions.push(s);
    }
    let sensor = open_session(&f.client(Some("sensor-gateway"), Some("sensor-gateway")))
        .await
        .expect("sensor gateway");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (vitals, door) = ("ward/gh1/iot/vitals/bed-b", "ward/gh1/iot/door/d1");
    for _ in 0..3 {
        for k in [vitals, door] {
            sensor.put(k, b"x".to_vec()).await.expect("put");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(700)).await;
    let got: Vec<(&str, String)> = rx.try_iter().collect();
    let n = |who: &str, k: &str| got.iter().filter(|(w, g)| *w == who && g == k).count();
    assert_eq!(
        n("teleop-gateway", vitals),
        3,
        "the dashboard's gateway gets the vitals: {got:?}"
    );
    for who in ["teleop-gateway", "monitor", "robot-r1"] {
        assert_eq!(
            n(who, door),
            3,
            "{who} hears the doors (the control): {got:?}"
        );
    }
    for who in ["monitor", "robot-r1"] {
        assert_eq!(n(who, vitals), 0, "{who} received a patient's vitals");
    }
    drop(subs);
    sensor.close().await.expect("close");
    for s in sessions {
        s.close().await.expect("close");
    }
    router.close().await.expect("close");
}

/// The learner's staged rollout reaches the dashboard's gateway, and only
/// the learner's identity may publish it (a robot's may not forge a step).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_learner_publishes_rollout_steps_and_the_dashboards_gateway_hears_them() {
    let f = Fixture::new("rollout");
    let router = zenoh::open(f.router_config()).await.expect("router opens");
    let teleop = open_session(&f.client(Some("teleop-gateway"), Some("teleop-gateway")))
        .await
        .expect("teleop gateway");
    let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
    let _sub = teleop
        .declare_subscriber("ward/gh1/learner/rollout")
        .callback(move |s| {
            let _ = tx.send(s.payload().to_bytes().to_vec());
        })
        .await
        .expect("subscribe");
    let learner = open_session(&f.client(Some("learner"), Some("learner")))
        .await
        .expect("learner");
    let r1 = open_session(&f.client(Some("robot-r1"), Some("robot-r1")))
        .await
        .expect("robot r1's agent");
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..3 {
        for (s, who) in [(&learner, b"learner".to_vec()), (&r1, b"robot-r1".to_vec())] {
            s.put("ward/gh1/learner/rollout", who).await.expect("put");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(700)).await;
    let got: Vec<Vec<u8>> = rx.try_iter().collect();
    let n = |who: &[u8]| got.iter().filter(|g| g.as_slice() == who).count();
    assert_eq!(
        n(b"learner"),
        3,
        "the learner's steps reach the dashboard's gateway"
    );
    assert_eq!(
        n(b"robot-r1"),
        0,
        "a robot's identity published a rollout step"
    );
    for s in [r1, learner, teleop, router] {
        s.close().await.expect("close");
    }
}

/// A fleet: each robot's identity hears its own robot's commands and fleet
/// view (the simulator's, of the other robots) and never another robot's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_robot_hears_its_own_commands_and_fleet_view_only() {
    let f = Fixture::new("fleet");
    let router = zenoh::open(f.router_config()).await.expect("router opens");
    let (tx, rx) = std::sync::mpsc::channel::<(&'static str, String)>();
    let keys = |r: &str| {
        [
            format!("ward/gh1/robot/{r}/cmd"),
            format!("ward/gh1/robot/{r}/hw/fleet"),
        ]
    };
    let mut sessions = Vec::new();
    let mut subs = Vec::new();
    for who in ["robot-r1", "robot-r2"] {
        let s = open_session(&f.client(Some(who), Some(who)))
            .await
            .unwrap_or_else(|e| panic!("{who}: {e}"));
        // Each declares both robots' keys: the other's must stay silent.
        for k in keys("r1").into_iter().chain(keys("r2")) {
            let tx = tx.clone();
            subs.push(
                s.declare_subscriber(k)
                    .callback(move |x| {
                        let _ = tx.send((who, x.key_expr().as_str().to_string()));
                    })
                    .await
                    .expect("subscribe"),
            );
        }
        sessions.push(s);
    }
    let teleop = open_session(&f.client(Some("teleop-gateway"), Some("teleop-gateway")))
        .await
        .expect("teleop gateway");
    let sim = open_session(&f.client(Some("sim"), Some("sim")))
        .await
        .expect("sim");
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..3 {
        for r in ["r1", "r2"] {
            let [cmd, fleet] = keys(r);
            teleop.put(cmd, b"x".to_vec()).await.expect("put");
            sim.put(fleet, b"x".to_vec()).await.expect("put");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(700)).await;
    let got: Vec<(&str, String)> = rx.try_iter().collect();
    let n = |who: &str, k: &str| got.iter().filter(|(w, g)| *w == who && g == k).count();
    for (who, own, other) in [("robot-r1", "r1", "r2"), ("robot-r2", "r2", "r1")] {
        for k in keys(own) {
            assert_eq!(n(who, &k), 3, "{who} did not hear its own {k}: {got:?}");
        }
        for k in keys(other) {
            assert_eq!(n(who, &k), 0, "{who} heard {k}, another robot's");
        }
    }
    drop(subs);
    for s in sessions.into_iter().chain([teleop, sim, router]) {
        s.close().await.expect("close");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_teleop_gateways_relay_station_requests_between_them() {
    let f = Fixture::new("station");
    let router = zenoh::open(f.router_config()).await.expect("router opens");
    let home = open_session(&f.client(Some("teleop-gateway"), Some("teleop-gateway")))
        .await
        .expect("r2's gateway");
    let asking = open_session(&f.client(Some("teleop-gateway"), Some("teleop-gateway")))
        .await
        .expect("r1's gateway");
    let robot = open_session(&f.client(Some("robot-r1"), Some("robot-r1")))
        .await
        .expect("agent");
    let heard = |s: &zenoh::Session, key: &'static str| {
        let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
        let sub = s
            .declare_subscriber(key)
            .callback(move |x| {
                let _ = tx.send(x.payload().to_bytes().into_owned());
            })
            .wait()
            .expect("subscribe");
        (sub, rx)
    };
    let (_h, at_home) = heard(&home, "ward/gh1/robot/r2/station/request");
    let (_a, at_asker) = heard(&asking, "ward/gh1/robot/r1/station/reply");
    let (_r, at_robot) = heard(&robot, "ward/gh1/robot/*/station/*");
    tokio::time::sleep(Duration::from_millis(500)).await;
    for _ in 0..3 {
        for (s, key, what) in [
            (&asking, "ward/gh1/robot/r2/station/request", &b"ask"[..]),
            (&home, "ward/gh1/robot/r1/station/reply", b"answer"),
            (&robot, "ward/gh1/robot/r2/station/request", b"forged"),
        ] {
            s.put(key, what.to_vec()).await.expect("put");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(700)).await;
    let home_got: Vec<Vec<u8>> = at_home.try_iter().collect();
    assert_eq!(
        home_got,
        vec![b"ask".to_vec(); 3],
        "r2's gateway hears the other gateway's requests, never a robot's"
    );
    assert_eq!(
        at_asker.try_iter().count(),
        3,
        "the asker hears its answers"
    );
    // Its own forged puts reach its own subscriber inside its session.
    assert_eq!(
        at_robot.try_iter().filter(|m| m != b"forged").count(),
        0,
        "a robot hears no station traffic"
    );
    for s in [home, asking, robot, router] {
        s.close().await.expect("close");
    }
}
