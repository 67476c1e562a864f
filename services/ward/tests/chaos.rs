//! The hospital chaos test (deploy/chaos/chaos.sh) against the docker-compose
//! deployment, with the `ward` binary cargo built for this test run. It needs a
//! Docker engine with compose and fails, loudly, without one: it is the
//! deployment's proof, not an optional extra. About 4 minutes; the timeline
//! and the containers' logs are kept in `<target>/artifacts/chaos/`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn target_dir(bin: &Path) -> PathBuf {
    // <target>/<profile>/ward
    bin.parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("target"))
}

#[test]
fn hospital_deployment_survives_chaos() {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_ward"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let artifacts = target_dir(&bin).join("artifacts/chaos");
    let _ = std::fs::remove_file(artifacts.join("summary.json"));
    let status = Command::new("bash")
        .arg(root.join("deploy/chaos/chaos.sh"))
        .env("WARD_BIN", &bin)
        .env("ARTIFACTS", &artifacts)
        .status()
        .expect("run deploy/chaos/chaos.sh with bash");
    assert!(
        status.success(),
        "chaos test failed ({status}); timeline and logs in {}",
        artifacts.display()
    );
    // The script asserts as it goes; the summary is checked again here so the
    // test states its claims in one place.
    let text = std::fs::read_to_string(artifacts.join("summary.json")).expect("summary.json");
    let s: serde_json::Value = serde_json::from_str(&text).expect("summary.json is JSON");
    let num = |k: &str| {
        s[k].as_f64()
            .unwrap_or_else(|| panic!("summary has no number `{k}`: {text}"))
    };
    assert_eq!(num("failures"), 0.0);
    assert_eq!(num("collisions"), 0.0, "collisions in the fleet");
    assert!(num("b_arrivals") >= 1.0, "the robot never reached B");
    assert!(
        num("driven_after_faults_m") >= 5.0,
        "the robot stopped driving"
    );
    assert_eq!(
        num("acl_sensor_cmd_acked"),
        0.0,
        "sensor gateway commanded the robot"
    );
    assert!(
        num("acl_teleop_cmd_acked") >= 1.0,
        "ACL control case failed"
    );
    assert!(
        num("acl_router_denials_logged") >= 1.0,
        "denial not counted"
    );
    assert_eq!(s["client_without_credentials"], "refused");
    assert_eq!(s["client_with_wrong_password"], "refused");
    // Every link encrypted: no plain-text listener, the services' own TLS
    // link works (the control), and the dashboard is HTTPS with HSTS and a
    // Secure cookie.
    assert_eq!(s["secrets_private"], true, "{text}");
    assert_eq!(s["client_plain_tcp"], "refused", "{text}");
    assert_eq!(s["client_tls_with_credentials"], "connected", "{text}");
    let https = &s["dashboard_https"];
    assert!(
        https["hsts"]
            .as_str()
            .is_some_and(|h| h.starts_with("max-age=")),
        "no HSTS: {text}"
    );
    assert_eq!(https["secure_cookie"], true, "{text}");
    assert!(
        https["plain_http"]
            .as_str()
            .is_some_and(|p| p.starts_with("refused")),
        "plain HTTP answered: {text}"
    );
    assert!(
        num("attack_unsealed_mode_change_refused") >= 1.0,
        "the unsealed mode changes: {text}"
    );
    assert_eq!(s["learner_resumed"], true, "learner did not resume");
    // The deployment's Prometheus scrapes every service again after the faults.
    assert_eq!(s["prom_targets_up"], 9, "Prometheus targets: {text}");
    // The fleet: r2 cut off stops, the others drive on and the learner keeps
    // learning; no promotion rests on a watch a fault at the canary fell into.
    // r1 and r3 run on; the traffic rule may hold one of them for the
    // stopped r2 (behind it, or short of a stretch it holds), not both.
    let (r1, r3) = (
        num("robot_partition_r1_driven_m"),
        num("robot_partition_r3_driven_m"),
    );
    assert!(r1.max(r3) >= 2.0, "{text}");
    assert_eq!(s["robot_partition_others_telemetry"], true, "{text}");
    assert!(num("robot_partition_r2_driven_m") < 1.5, "{text}");
    assert!(num("robot_partition_transitions") > 0.0, "{text}");
    assert_eq!(num("rollout_promoted_across_fault"), 0.0, "{text}");
    assert!(num("rollout_canary_faults") >= 2.0, "{text}");
    assert!(num("prom_control_ticks") > 0.0, "{text}");
    assert!(num("experience_numbered") > 0.0);
    assert!(
        num("experience_received") >= num("experience_numbered")
            && num("experience_durable") >= num("experience_numbered"),
        "experience lost: {text}"
    );
    assert_eq!(num("experience_dropped"), 0.0);
    for r in ["r2", "r3"] {
        let n = num(&format!("experience_{r}_numbered"));
        assert!(n > 0.0, "{r} streamed no experience: {text}");
        assert!(
            num(&format!("experience_{r}_received")) >= n
                && num(&format!("experience_{r}_durable")) >= n,
            "experience of {r} lost: {text}"
        );
        assert_eq!(num(&format!("experience_{r}_dropped")), 0.0, "{text}");
    }
    assert_eq!(num("unexpected_restarts"), 0.0, "a service died on its own");
    assert_eq!(s["audit_complete"], true, "audit records lost: {text}");
    assert!(num("audit_rows") > 0.0 && num("audit_acks_matched") > 0.0);
    // Tamper-evident: the whole chain verifies, across the gateway's kill.
    assert_eq!(s["audit_chain_ok"], true, "audit chain: {text}");
    assert!(num("audit_chain_rows") > 0.0);
    assert!(
        num("audit_human_accepted") >= 5.0,
        "too few operator commands: {text}"
    );
    let bound = num("recovery_bound_s");
    for (k, v) in s.as_object().expect("object") {
        let timed = k.starts_with("recovery_") || k.starts_with("dashboard_back_");
        if timed && k.ends_with("_s") && k != "recovery_bound_s" {
            let v = v.as_f64().unwrap_or_else(|| panic!("{k} not measured"));
            assert!(v <= bound, "{k} = {v} s > {bound} s");
        }
    }
}
