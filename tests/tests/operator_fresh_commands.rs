//! `ward up --controller ddpg` at 0.5 s of delay each way obeys the doctor:
//! the whole platform in real time (every service on its own Zenoh session,
//! the busy ward, the shipped policy), a doctor logs in through the API,
//! takes control and sets a speed below the robot's, and the measured speed
//! the dashboard's API shows comes within 0.1 m/s (the metric's error
//! threshold) of it within 1.5 s of the request. The setpoint then holds
//! with no further command: the telemetry says the operator's command
//! drives, and so does the banner, which also says whether the learned gain
//! or the identified model under it makes the prediction.

use std::time::{Duration, Instant};

use ward_teleop_gateway::control::Role;

const DELAY_S: f64 = 0.5;
/// How soon the speed set must show in the measured speed, s.
const WITHIN_S: f64 = 1.5;
/// How long the setpoint must then hold with no further command, s.
const HOLD_S: u64 = 5;
/// How far below the robot's speed the doctor sets theirs, m/s.
const STEP_DOWN_MPS: f64 = 0.2;

fn num(v: &serde_json::Value, path: &[&str]) -> Option<f64> {
    path.iter().try_fold(v, |v, k| v.get(k))?.as_f64()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_speed_set_on_the_dashboard_shows_in_the_measured_speed_within_1_5_s() {
    let (dir, dash) =
        ward_tests::dashboard("fresh-cmd", &[("doc", Role::Operator, "doctor-password")]);
    // `ward up --controller ddpg --delay 0.5`: the busy ward, the shipped policy and seed.
    let (platform, stop, addr) = ward_tests::ward_up(3, DELAY_S, dash).await;
    let api = ward_tests::DashApi::login(format!("http://{addr}"), "doc", "doctor-password").await;

    // Wait for the robot to cruise on the learned policy, away from the route's ends.
    let t0 = Instant::now();
    let cruising = loop {
        let st = api.state().await;
        let tel = &st["telemetry"];
        let ok = num(tel, &["v_mps"]).is_some_and(|v| v > 0.5)
            && tel["policy_version"].as_u64().is_some()
            && num(tel, &["route_s_m"])
                .zip(num(tel, &["route_len_m"]))
                .is_some_and(|(s, l)| s > 5.0 && s < l - 25.0);
        if ok {
            break num(tel, &["v_mps"]).expect("speed");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the robot never cruised: {st}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };

    api.post("/api/v1/control/take", serde_json::json!({}))
        .await;
    let set = ((cruising - STEP_DOWN_MPS) * 100.0).round() / 100.0;
    let sent = Instant::now();
    api.post("/api/v1/cmd/speed", serde_json::json!({"v_mps": set}))
        .await;
    let mut seen = Vec::new();
    let shown = loop {
        let st = api.state().await;
        let v = num(&st["telemetry"], &["v_mps"]).expect("telemetry");
        let at = sent.elapsed().as_secs_f64();
        seen.push((at, v));
        if (v - set).abs() <= 0.1 {
            break at;
        }
        assert!(
            at < 3.0 * WITHIN_S,
            "set {set:.2} m/s (robot at {cruising:.2}); measured speeds since: {seen:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    eprintln!(
        "set {set:.2} m/s with the robot at {cruising:.2}: shown within 0.1 m/s after {shown:.2} s"
    );
    assert!(
        shown <= WITHIN_S,
        "the speed set showed after {shown:.2} s (> {WITHIN_S} s): {seen:?}"
    );

    // The setpoint holds while the doctor sends nothing more (it ages, the
    // link stays fast): the robot says the operator's command drives, the
    // banner says so, and the speed stays at it.
    let t0 = Instant::now();
    let mut diffs = Vec::new();
    while t0.elapsed() < Duration::from_secs(HOLD_S) {
        let st = api.state().await;
        let drives = st["telemetry"]["arbitration"]["operator_drives"].as_bool();
        let banner = st["lateness"]["message"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        // The learned controller also says whether its gain or the model under it predicts.
        let learned = st["telemetry"]["arbitration"]["learned"]["gain_drives"].as_bool();
        assert!(
            drives == Some(true)
                && banner.contains("on the operator's newest command")
                && learned.is_some()
                && banner.contains("drives the prediction"),
            "{:.1} s after the speed showed: arbitration {:?}, banner {banner:?}",
            t0.elapsed().as_secs_f64(),
            st["telemetry"]["arbitration"]
        );
        diffs.push((num(&st["telemetry"], &["v_mps"]).expect("speed") - set).abs());
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    diffs.sort_by(f64::total_cmp);
    let median = diffs[diffs.len() / 2];
    eprintln!(
        "held for {HOLD_S} s: median |v - set| {median:.3} m/s over {} polls",
        diffs.len()
    );
    assert!(median <= 0.1, "the setpoint did not hold: {diffs:?}");
    let _ = stop.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(30), platform).await;
    let _ = std::fs::remove_dir_all(&dir);
}
