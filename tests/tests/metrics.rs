//! The process's Prometheus metrics as hospital IT scrapes them: `ward up`'s
//! shape in real time (every service on its own Zenoh session, the shipped
//! policy, 0.5 s of delay each way, the dashboard), a doctor who takes
//! control and sets a speed through the API, then `GET /metrics`. The text
//! must pass `promtool check metrics` (Prometheus's own linter, Debian's
//! `prometheus` package) and show what happened: the control ticks and
//! their timing, the messages each service took, the measured uplink delay,
//! the policy version, the experience backlog, and the dashboard's requests
//! by route and status.

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ward_teleop_gateway::control::Role;
use ward_tests::{metric_sample as sample, metric_samples as samples};

const DELAY_S: f64 = 0.5;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_metrics_pass_promtool_and_show_the_ticks_the_delay_and_the_requests() {
    let (dir, dash) =
        ward_tests::dashboard("metrics", &[("doc", Role::Operator, "doctor-password")]);
    let (platform, stop, addr) = ward_tests::ward_up(3, DELAY_S, dash).await;
    let listener = ward::metrics_endpoint::bind("127.0.0.1:0".parse().expect("addr"))
        .await
        .expect("metrics listener");
    let metrics_at = listener.local_addr().expect("bound");
    let endpoint = tokio::spawn(ward::metrics_endpoint::serve(listener, stop.subscribe()));
    let api = ward_tests::DashApi::login(format!("http://{addr}"), "doc", "doctor-password").await;
    // Until the robot reports, driving the learned policy.
    let t0 = Instant::now();
    while api.state().await["telemetry"]["policy_version"]
        .as_u64()
        .is_none()
    {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the robot never reported"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    api.post("/api/v1/control/take", serde_json::json!({}))
        .await;
    // Speeds set every half second for a few seconds: commands cross the
    // emulated uplink and the robot measures how late they arrive.
    for i in 0..8 {
        api.post(
            "/api/v1/cmd/speed",
            serde_json::json!({"v_mps": 0.3 + 0.02 * f64::from(i)}),
        )
        .await;
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    tokio::time::sleep(Duration::from_secs(1)).await;

    let resp = reqwest::get(format!("http://{metrics_at}/metrics"))
        .await
        .expect("scrape");
    assert_eq!(resp.status(), 200);
    let ctype = resp
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_string();
    assert!(ctype.starts_with("text/plain; version=0.0.4"), "{ctype}");
    let text = resp.text().await.expect("body");
    let _ = stop.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(30), platform).await;
    let _ = endpoint.await;
    let _ = std::fs::remove_dir_all(&dir);

    // Prometheus's own linter on the scrape.
    let mut promtool = Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("promtool (Debian package `prometheus`; ./test.sh installs it)");
    promtool
        .stdin
        .take()
        .expect("stdin")
        .write_all(text.as_bytes())
        .expect("feed promtool");
    let out = promtool.wait_with_output().expect("promtool ran");
    assert!(
        out.status.success(),
        "promtool check metrics: {}{}\n--- scrape ---\n{text}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );

    let r1 = [("robot", "r1")];
    let ticks = sample(&text, "ward_control_step_duration_seconds_count", &r1)
        .expect("control step histogram");
    assert!(ticks >= 50.0, "{ticks} control ticks timed\n{text}");
    let misses = sample(&text, "ward_control_deadline_misses_total", &r1)
        .expect("deadline misses reported from the first tick, 0 or more");
    eprintln!("{ticks} control ticks, {misses} over the 0.1 s deadline");
    let hw = sample(
        &text,
        "ward_messages_received_total",
        &[("service", "robot-agent"), ("key_kind", "hw_state")],
    )
    .expect("the robot's state messages counted");
    assert!(hw >= ticks, "{hw} body states for {ticks} ticks");
    let delay = sample(&text, "ward_uplink_delay_seconds", &r1).expect("uplink delay");
    // A dashboard command is stamped with the gateway's simulated clock,
    // extrapolated on the wall clock between the sim's stamps: on a loaded
    // machine, where the sim's ticks run late, it reads up to a control tick
    // (0.1 s) ahead, and the command then looks that much less late.
    assert!(
        (DELAY_S - 0.1..DELAY_S + 0.5).contains(&delay),
        "measured uplink delay {delay} s with {DELAY_S} s emulated"
    );
    let version = sample(&text, "ward_policy_version", &r1).expect("policy version");
    assert!(
        version >= 1.0,
        "the shipped policy drives: version {version}"
    );
    assert!(
        sample(&text, "ward_experience_backlog", &r1).is_some(),
        "experience backlog\n{text}"
    );
    // Every one answered 2xx (the client checks): counted by route, whatever the status.
    let sent: f64 = samples(
        &text,
        "ward_http_requests_total",
        &[("method", "POST"), ("route", "/api/v1/cmd/speed")],
    )
    .iter()
    .sum();
    assert_eq!(sent, 8.0, "speed requests counted by route, 8 sent\n{text}");
    assert!(
        sample(
            &text,
            "ward_handler_duration_seconds_count",
            &[("service", "sim")]
        )
        .is_some_and(|n| n > 0.0),
        "the sim's handlers timed"
    );
}
