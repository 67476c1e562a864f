//! `ward audit verify` and `ward audit check` on a real trail, as an
//! operator runs them: an intact trail passes; a row edited, deleted or moved
//! with the file's own database engine fails, and the JSON names the row.

use std::path::{Path, PathBuf};
use std::process::Command;

use ward_teleop_gateway::audit::{Audit, AuditEvent, AuditPolicy};

fn ward(args: &[&str]) -> (i32, serde_json::Value) {
    let out = Command::new(env!("CARGO_BIN_EXE_ward"))
        .args(args)
        .output()
        .expect("run ward");
    let text = String::from_utf8_lossy(&out.stdout);
    let json = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "ward {args:?}: not one JSON line ({e}): {text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.code().unwrap_or(-1), json)
}

/// A trail of ten operator commands on one key, the fifth acknowledged;
/// returns its head as `ID:HASH`.
fn trail(path: &Path) -> String {
    let (a, w) = Audit::start(path, "run1", AuditPolicy::default()).expect("start");
    for seq in 0..10u64 {
        assert!(a.record_durable(AuditEvent::Sent {
            user: "ann".into(),
            role: Some("operator".into()),
            kind: "command",
            action: format!("speed 0.{seq} m/s"),
            detail: "{}".into(),
            key: "ward/gh1/robot/r1/cmd".into(),
            seq,
            sent_at_s: 100.0 + seq as f64,
            wall_unix_s: 1.8e9,
        }));
    }
    assert!(a.record_durable(AuditEvent::Ack {
        seq: 4,
        issued_at_s: 104.0,
        applied_at_s: 130.0,
        acked_at_s: 160.0,
        outcome: "rejected: e-stop engaged".into(),
    }));
    let (id, hash) = a.head().expect("head");
    drop(a);
    w.join();
    format!("{id}:{hash}")
}

fn fresh(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ward-audit-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d.join("audit.db")
}

#[test]
fn verify_passes_an_intact_trail_and_names_each_tampered_row() {
    let db = fresh("verify");
    let head = trail(&db);
    let dbs = db.to_str().expect("utf-8 path");
    let verify = |head: &str| ward(&["audit", "verify", "--audit-db", dbs, "--head", head]);
    let (code, v) = verify(&head);
    assert_eq!(code, 0, "{v}");
    assert_eq!(
        (v["ok"].as_bool(), v["rows"].as_u64()),
        (Some(true), Some(11))
    );
    assert_eq!(v["start"], "genesis");
    let (code, c) = ward(&["audit", "check", "--audit-db", dbs]);
    assert_eq!((code, c["complete"].as_bool()), (0, Some(true)), "{c}");

    let sql = rusqlite::Connection::open(&db).expect("open");
    // The robot refused command 4; someone makes it look applied.
    sql.execute_batch("UPDATE audit SET outcome = 'applied' WHERE kind = 'ack'")
        .expect("edit");
    let (code, v) = verify(&head);
    assert_eq!(code, 1);
    assert_eq!(v["problems"][0]["problem"], "edited", "{v}");
    assert_eq!(v["problems"][0]["id"], 11);
    sql.execute_batch("UPDATE audit SET outcome = 'rejected: e-stop engaged' WHERE kind = 'ack'")
        .expect("undo");
    assert_eq!(verify(&head).0, 0);

    // Command 6 (row 7) deleted.
    sql.execute_batch("DELETE FROM audit WHERE id = 7")
        .expect("delete");
    let (code, v) = verify(&head);
    assert_eq!(code, 1);
    assert_eq!(v["problems"][0]["problem"], "gap", "{v}");
    assert_eq!(
        (
            v["problems"][0]["after_id"].as_i64(),
            v["problems"][0]["id"].as_i64()
        ),
        (Some(6), Some(8))
    );
    let (code, c) = ward(&["audit", "check", "--audit-db", dbs]);
    assert_eq!(code, 1, "the stream lost number 6: {c}");
    assert_eq!(c["streams"][0]["missing_seqs"][0], 6);

    // Rows 2 and 3 moved: each takes the other's id.
    sql.execute_batch(
        "UPDATE audit SET id = -2 WHERE id = 2; UPDATE audit SET id = 2 WHERE id = 3;
         UPDATE audit SET id = 3 WHERE id = -2",
    )
    .expect("move");
    let (code, v) = verify(&head);
    assert_eq!(code, 1);
    let found: Vec<(String, i64)> = v["problems"]
        .as_array()
        .expect("problems")
        .iter()
        .map(|p| {
            (
                p["problem"].as_str().unwrap_or("").to_string(),
                p["id"].as_i64().unwrap_or(0),
            )
        })
        .collect();
    assert!(
        found.contains(&("edited".into(), 2)) && found.contains(&("edited".into(), 3)),
        "{v}"
    );

    // The last row cut off: the chain alone cannot see it, the head can.
    let db2 = fresh("tail");
    let head2 = trail(&db2);
    let sql2 = rusqlite::Connection::open(&db2).expect("open");
    sql2.execute_batch("DELETE FROM audit WHERE id = 11")
        .expect("cut");
    let dbs2 = db2.to_str().expect("utf-8 path");
    let (code, v) = ward(&["audit", "verify", "--audit-db", dbs2]);
    assert_eq!(code, 0, "{v}");
    let (code, v) = ward(&["audit", "verify", "--audit-db", dbs2, "--head", &head2]);
    assert_eq!(code, 1);
    assert_eq!(v["problems"][0]["problem"], "head_mismatch", "{v}");
    for d in [&db, &db2] {
        let _ = std::fs::remove_dir_all(d.parent().expect("dir"));
    }
}
