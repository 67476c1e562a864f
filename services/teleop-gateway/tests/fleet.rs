//! The fleet on the dashboard, over a real Zenoh session: every robot's
//! latest report in the fleet view (this gateway's robot marked), and the
//! learner's staged rollout in the audit trail (every step a row by
//! `learner`) and on the policy endpoint (what the fleet drives and what is
//! on trial); a message that does not validate is refused and shows nowhere.
mod common;

use std::time::{Duration, Instant};

use common::{get_ok as get, login, pw, Server};
use ward_proto::{
    encode, ControllerKind, Goal, Id, Keys, Mode, Pose2, RolloutStep, RolloutStepKind, SafetyLimit,
    Telemetry, MAX_ROLLOUT_DETAIL,
};

fn step(t_s: f64, version: u64, kind: RolloutStepKind, detail: &str) -> RolloutStep {
    let promoted = matches!(kind, RolloutStepKind::Promoted);
    RolloutStep {
        t_s,
        version,
        canary: Id::new("r1").expect("id"),
        step: kind,
        detail: detail.into(),
        fleet_version: Some(if promoted { version } else { version - 1 }),
        candidate: (!promoted).then_some(version),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_rollout_step_is_audited_and_shown_with_where_the_fleet_stands() {
    let s = Server::start("rollout").await;
    let http = reqwest::Client::new();
    let key = Keys::new(Id::new("gh1").expect("id")).learner_rollout();
    let nurse = login(&http, &s, "nurse", pw("nurse")).await;
    let adm = login(&http, &s, "adm", pw("adm")).await;
    let too_long = step(
        5.0,
        9,
        RolloutStepKind::Offered,
        &"x".repeat(MAX_ROLLOUT_DETAIL + 1),
    );
    let steps = [
        step(10.0, 7, RolloutStepKind::Offered, "to the canary"),
        step(11.0, 7, RolloutStepKind::InUse, "the canary drives it"),
        step(71.0, 7, RolloutStepKind::Promoted, "no regression"),
        step(80.0, 8, RolloutStepKind::Offered, "to the canary"),
    ];
    // Until the gateway's subscription is matched, puts may go nowhere:
    // publish the whole sequence again until the last step is shown.
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut seq = 0;
    let policy = loop {
        seq += 1;
        s.session()
            .put(&key, encode("learner/main", seq, 5.0, &too_long))
            .await
            .expect("put");
        for st in &steps {
            seq += 1;
            s.session()
                .put(&key, encode("learner/main", seq, st.t_s, st))
                .await
                .expect("put");
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
        let p = get(&http, &s, "/api/v1/policy", &nurse).await;
        if p["rollout"]["candidate"] == 8 || Instant::now() > deadline {
            break p;
        }
    };
    let r = &policy["rollout"];
    assert_eq!(
        (
            r["canary"].clone(),
            r["fleet_version"].clone(),
            r["candidate"].clone()
        ),
        ("r1".into(), 7.into(), 8.into()),
        "a viewer sees where the rollout stands: {r}"
    );
    let listed: Vec<&str> = r["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .filter_map(|s| s["step"].as_str())
        .collect();
    assert!(
        listed.ends_with(&["offered", "in_use", "promoted", "offered"]),
        "{listed:?}"
    );
    assert!(
        !r.to_string().contains("xxxx"),
        "the step that does not validate is refused"
    );
    let rows = get(&http, &s, "/api/v1/audit?limit=1000", &adm).await;
    let rollout_rows: Vec<&serde_json::Value> = rows
        .as_array()
        .expect("rows")
        .iter()
        .filter(|row| row["kind"] == "rollout")
        .collect();
    for (action, why) in [
        ("offered v7", "to the canary"),
        ("in_use v7", "the canary drives it"),
        ("promoted v7", "no regression"),
        ("offered v8", "to the canary"),
    ] {
        let row = rollout_rows
            .iter()
            .find(|row| row["action"] == action)
            .unwrap_or_else(|| panic!("a row for {action}: {rollout_rows:?}"));
        assert_eq!(row["user"], "learner");
        let detail: serde_json::Value =
            serde_json::from_str(row["detail"].as_str().expect("detail")).expect("detail json");
        assert_eq!(
            (detail["why"].as_str(), detail["canary"].as_str()),
            (Some(why), Some("r1"))
        );
    }
    assert!(
        rollout_rows.iter().all(|row| row["action"] != "offered v9"),
        "no row for the refused step"
    );
    s.stop().await;
}

fn telemetry(robot: &str, x_m: f64, policy_version: Option<u64>, estop: bool) -> Telemetry {
    let t_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    Telemetry {
        robot: Id::new(robot).expect("id"),
        tick: 1,
        t_s,
        pose: Pose2 {
            x_m,
            y_m: 2.0,
            theta_rad: 0.0,
        },
        v_mps: 0.4,
        v_target_mps: 0.4,
        v_plan_mps: 0.5,
        controller: ControllerKind::Ddpg,
        mode: Mode::Assisted,
        goal: Goal::B,
        route_s_m: x_m,
        route_len_m: 95.0,
        last_cmd: None,
        estop,
        safety: SafetyLimit::None,
        policy_version,
        cmd_gaps: 0,
        rejected: 0,
        arbitration: None,
        run_started_s: 0.0,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_view_shows_every_robot_s_latest_report_and_marks_the_one_driven_here() {
    let s = Server::start("fleet").await;
    let http = reqwest::Client::new();
    let keys = Keys::new(Id::new("gh1").expect("id"));
    let nurse = login(&http, &s, "nurse", pw("nurse")).await;
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut seq = 0;
    let fleet = loop {
        // Stamped now, each round: the view gives each report's lateness.
        let reports = [
            ("r1", telemetry("r1", 10.0, Some(4), false)),
            ("r2", telemetry("r2", 30.0, Some(5), false)),
            ("r3", telemetry("r3", 50.0, None, true)),
        ];
        // A report whose robot is not its key's: refused, so neither r9 nor
        // r4 ever shows. (On a key of its own: telemetry keeps only the
        // newest report per key, which on r2's key could be the real one.)
        let forged = telemetry("r9", 70.0, None, false);
        for (robot, tel) in &reports {
            seq += 1;
            s.session()
                .put(
                    keys.robot_telemetry(&Id::new(*robot).expect("id")),
                    encode(&format!("robot-agent/{robot}"), seq, tel.t_s, tel),
                )
                .await
                .expect("put");
        }
        s.session()
            .put(
                keys.robot_telemetry(&Id::new("r4").expect("id")),
                encode("robot-agent/r4", seq, forged.t_s, &forged),
            )
            .await
            .expect("put");
        tokio::time::sleep(Duration::from_millis(200)).await;
        let f = get(&http, &s, "/api/v1/fleet", &nurse).await;
        if f.as_array().is_some_and(|a| a.len() >= 3) || Instant::now() > deadline {
            break f;
        }
    };
    let rows = fleet.as_array().expect("fleet rows");
    let line: Vec<(String, f64, Option<u64>, bool, bool)> = rows
        .iter()
        .map(|r| {
            (
                r["robot"].as_str().unwrap_or_default().to_string(),
                r["pose"]["x_m"].as_f64().unwrap_or(f64::NAN),
                r["policy_version"].as_u64(),
                r["estop"].as_bool().unwrap_or_default(),
                r["this_gateway"].as_bool().unwrap_or_default(),
            )
        })
        .collect();
    assert_eq!(
        line,
        [
            ("r1".to_string(), 10.0, Some(4), false, true),
            ("r2".to_string(), 30.0, Some(5), false, false),
            ("r3".to_string(), 50.0, None, true, false),
        ],
        "{fleet}"
    );
    assert!(
        rows.iter().all(|r| r["downlink_delay_s"]
            .as_f64()
            .is_some_and(|d| (-1.0..5.0).contains(&d))),
        "each report's lateness on the gateway's clock: {fleet}"
    );
    s.stop().await;
}

/// Publishes reports of `robots` until the fleet view holds them all.
async fn until_the_fleet_view_holds(
    s: &Server,
    http: &reqwest::Client,
    cookie: &str,
    robots: &[&str],
) {
    let keys = Keys::new(Id::new("gh1").expect("id"));
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut seq = 0;
    loop {
        for (i, robot) in robots.iter().enumerate() {
            seq += 1;
            let tel = telemetry(robot, 10.0 + 20.0 * i as f64, None, false);
            s.session()
                .put(
                    keys.robot_telemetry(&Id::new(*robot).expect("id")),
                    encode(&format!("robot-agent/{robot}"), seq, tel.t_s, &tel),
                )
                .await
                .expect("put");
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
        let f = get(http, s, "/api/v1/fleet", cookie).await;
        let held = f.as_array().map_or(0, |a| a.len());
        if held >= robots.len() {
            return;
        }
        assert!(Instant::now() < deadline, "the fleet view holds {f}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_stops_one_robot_of_the_fleet_or_all_of_them_and_releases_only_their_own() {
    let s = Server::start("estop-fleet").await;
    let http = reqwest::Client::new();
    let op = login(&http, &s, "op", pw("op")).await;
    let adm = login(&http, &s, "adm", pw("adm")).await;
    let (tx, rx) = std::sync::mpsc::channel::<(String, ward_proto::EStop)>();
    let _sub = s
        .session()
        .declare_subscriber("ward/gh1/robot/*/estop")
        .callback(move |x| {
            let key = x.key_expr().as_str().to_string();
            if let Ok(env) = ward_proto::decode::<ward_proto::EStop>(&key, &x.payload().to_bytes())
            {
                let _ = tx.send((key, env.body));
            }
        })
        .await
        .expect("subscribe");
    until_the_fleet_view_holds(&s, &http, &op, &["r1", "r2", "r3"]).await;
    let estop = |cookie: &str, body: serde_json::Value| {
        http.post(s.url("/api/v1/estop"))
            .header("Cookie", cookie.to_string())
            .json(&body)
            .send()
    };
    let all = estop(
        &op,
        serde_json::json!({"engaged": true, "robot": "all", "reason": "fire door"}),
    )
    .await
    .expect("estop all");
    assert_eq!(all.status(), 202, "an operator stops the whole fleet");
    let one = estop(&op, serde_json::json!({"engaged": true, "robot": "r2"}))
        .await
        .expect("estop r2");
    assert_eq!(
        one.status(),
        202,
        "an operator stops one robot of the fleet"
    );
    for (body, what) in [
        (
            serde_json::json!({"engaged": false, "robot": "all"}),
            "a release of all",
        ),
        (
            serde_json::json!({"engaged": true, "robot": "r9"}),
            "a robot not in the fleet view",
        ),
        (
            serde_json::json!({"engaged": true, "robot": "r 1"}),
            "a malformed robot id",
        ),
    ] {
        let r = estop(&adm, body).await.expect("estop");
        assert_eq!(r.status(), 400, "{what} is refused");
        let v: serde_json::Value = r.json().await.expect("json");
        assert_eq!(v["code"], "invalid_command", "{what}: {v}");
    }
    let r = estop(&adm, serde_json::json!({"engaged": false, "robot": "r2"}))
        .await
        .expect("release r2");
    assert_eq!(
        r.status(),
        503,
        "a release of another robot is relayed to that robot's own gateway, which does not run here"
    );
    let own = estop(&adm, serde_json::json!({"engaged": false, "robot": "r1"}))
        .await
        .expect("release r1");
    assert_eq!(
        own.status(),
        202,
        "the admin releases the robot driven here"
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    let got: Vec<(String, ward_proto::EStop)> = rx.try_iter().collect();
    let seen: Vec<(String, bool, bool)> = got
        .iter()
        .map(|(k, e)| {
            (
                e.robot.to_string(),
                e.engaged,
                k.ends_with(&format!("/{}/estop", e.robot)),
            )
        })
        .collect();
    assert_eq!(
        seen,
        [
            ("r1".to_string(), true, true),
            ("r2".to_string(), true, true),
            ("r3".to_string(), true, true),
            ("r2".to_string(), true, true),
            ("r1".to_string(), false, true),
        ],
        "each robot's E-stop on its own key, the robot driven here first"
    );
    assert!(got[4].1.seal.is_some(), "the release is sealed");
    assert!(
        got[..4].iter().all(|(_, e)| e.seal.is_none()),
        "an engage needs no seal"
    );
    let rows = get(&http, &s, "/api/v1/audit?limit=1000", &adm).await;
    let (refused, sent): (Vec<&serde_json::Value>, Vec<&serde_json::Value>) = rows
        .as_array()
        .expect("rows")
        .iter()
        .filter(|r| r["kind"] == "estop")
        .partition(|r| {
            r["outcome"]
                .as_str()
                .is_some_and(|o| o.starts_with("refused"))
        });
    let sent: Vec<&str> = sent.iter().filter_map(|r| r["key"].as_str()).collect();
    for (robot, n) in [("r1", 2), ("r2", 2), ("r3", 1)] {
        let k = format!("ward/gh1/robot/{robot}/estop");
        assert_eq!(
            sent.iter().filter(|s| **s == k).count(),
            n,
            "one audit row per E-stop sent to {robot}: {sent:?}"
        );
    }
    let refused = refused.len();
    assert!(refused >= 4, "each refused E-stop is audited: {rows}");
    s.stop().await;
}
