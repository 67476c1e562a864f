//! The writer and reader against a real SQLite file.

use std::time::Duration;

use super::chain::Problem;
use super::*;

/// A fresh directory for one test's database.
fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ward-audit-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn sent(seq: u64, at: f64) -> AuditEvent {
    AuditEvent::Sent {
        user: "ann".into(),
        role: Some("operator".into()),
        kind: "command",
        action: "speed".into(),
        detail: "{}".into(),
        key: "k".into(),
        seq,
        sent_at_s: at,
        wall_unix_s: crate::state::unix_now_s(),
    }
}

fn ack(seq: u64, at: f64) -> AuditEvent {
    AuditEvent::Ack {
        seq,
        issued_at_s: at,
        applied_at_s: at + 20.0,
        acked_at_s: at + 40.0,
        outcome: "applied".into(),
    }
}

fn start(path: &Path, run: &str) -> (Audit, AuditWriter) {
    Audit::start(path, run, AuditPolicy::default()).expect("start")
}

#[test]
fn an_ack_fills_the_row_of_the_run_that_sent_it() {
    let d = dir("runs");
    let path = d.join("a.db");
    let (a, w) = start(&path, "run1");
    assert!(a.record_durable(sent(7, 50.0)));
    drop(a);
    w.join();
    // The gateway restarted; the robot's ack of run 1's command arrives now.
    let (b, w) = start(&path, "run2");
    assert!(b.record_durable(sent(7, 90.0)));
    b.record(ack(7, 50.0));
    b.record(ack(7, 90.0));
    b.record(ack(7, 60.0));
    let (c, reader) = (b.counters.clone(), b.reader());
    drop(b);
    w.join();
    assert_eq!((c.acks_matched.get(), c.acks_unmatched.get()), (2, 1));
    let acc = reader.accounting().expect("accounting");
    assert_eq!(
        acc.iter()
            .map(|s| (s.run.as_str(), s.acked))
            .collect::<Vec<_>>(),
        vec![("run1", 1), ("run2", 1)]
    );
    // Two runs, one chain across them.
    let v = reader.verify(None).expect("verify");
    assert!(v.ok && v.rows == 4, "{v:?}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sent_then_ack_gives_the_delay() {
    let d = dir("delay");
    let path = d.join("a.db");
    let (a, w) = start(&path, "run1");
    a.record(AuditEvent::Note {
        user: "ann".into(),
        role: Some("operator".into()),
        kind: "login",
        action: "login".into(),
        detail: String::new(),
        outcome: "ok".into(),
        wall_unix_s: crate::state::unix_now_s(),
    });
    // Durable means readable now, before the writer is even asked to stop.
    assert!(a.record_durable(AuditEvent::Sent {
        user: "ann".into(),
        role: Some("operator".into()),
        kind: "command",
        action: "speed 0.50 m/s".into(),
        detail: "{}".into(),
        key: "ward/gh1/robot/r1/cmd".into(),
        seq: 3,
        sent_at_s: 100.25,
        wall_unix_s: crate::state::unix_now_s(),
    }));
    assert!(a.reader().find_sent(3, 100.25).expect("q").is_some());
    a.record(AuditEvent::Ack {
        seq: 3,
        issued_at_s: 100.25,
        applied_at_s: 130.3,
        acked_at_s: 160.4,
        outcome: "applied".into(),
    });
    // An ack of something never sent is counted, not invented.
    a.record(ack(4, 1.0));
    let (reader, c) = (a.reader(), a.counters.clone());
    drop(a);
    w.join();
    let rows = reader.recent(10, None, false).expect("rows");
    // The ack is its own row in the chain, merged into its command's here.
    assert_eq!(rows.len(), 2);
    assert_eq!(reader.recent(10, None, true).expect("rows").len(), 2);
    let cmd = &rows[0];
    assert_eq!(
        (cmd.kind.as_str(), cmd.outcome.as_str()),
        ("command", "applied")
    );
    assert!((cmd.delay_s.expect("delay") - 30.05).abs() < 1e-9);
    assert_eq!(cmd.acked_at_s, Some(160.4));
    assert_eq!((c.acks_matched.get(), c.acks_unmatched.get()), (1, 1));
    assert_eq!((c.written.get(), c.durable_timeouts.get()), (2, 0));
    assert!(reader
        .recent(10, Some("nobody"), false)
        .expect("rows")
        .is_empty());
    let found = reader.find_sent(3, 100.25).expect("q").expect("row");
    assert_eq!(found.id, cmd.id);
    assert_eq!(
        reader
            .acks_without_row(&[(3, 100.25), (3, 100.25 + 1e-12), (5, 7.0), (3, 100.3)])
            .expect("q"),
        vec![(5, 7.0), (3, 100.3)]
    );
    // Only seq 3 was written: the trail is missing 0, 1 and 2 of that stream.
    let acc = reader.accounting().expect("accounting");
    assert_eq!(acc.len(), 1);
    assert_eq!((acc[0].rows, acc[0].acked), (1, 1));
    assert_eq!(acc[0].missing_seqs, vec![0, 1, 2]);
    assert!(reader.verify(None).expect("verify").ok);
    let _ = std::fs::remove_dir_all(&d);
}

fn window(seq: u64, at: f64) -> AuditEvent {
    AuditEvent::ScriptWindow {
        key: "k".into(),
        seq,
        first_at_s: at,
        max_commands: 100,
        max_span_s: 10.0,
        wall_unix_s: crate::state::unix_now_s(),
    }
}

#[test]
fn scripted_commands_are_windows_and_their_acks_one_summary() {
    let d = dir("script");
    let path = d.join("a.db");
    let policy = AuditPolicy {
        ack_summary_after: Duration::from_millis(200),
        ..AuditPolicy::default()
    };
    let (a, w) = Audit::start(&path, "run1", policy).expect("start");
    // 0..=49 scripted at 10 Hz, then a person's 50, then the script again.
    assert!(a.record_durable(window(0, 10.0)));
    a.record(AuditEvent::ScriptSummary {
        key: "k".into(),
        seq: 0,
        seq_last: 49,
        sent_last_s: 14.9,
        count: 50,
        detail: "{}".into(),
        wall_unix_s: crate::state::unix_now_s(),
    });
    assert!(a.record_durable(sent(50, 15.0)));
    assert!(a.record_durable(window(51, 15.1)));
    for s in 0..50 {
        a.record(ack(s, 10.0 + s as f64 * 0.1));
    }
    a.record(ack(50, 15.0));
    a.record(ack(60, 16.0));
    // Not from the closed window's stamps, nor the open one's numbers.
    a.record(ack(20, 30.0));
    std::thread::sleep(Duration::from_millis(1500));
    let (reader, c) = (a.reader(), a.counters.clone());
    let acc = reader.accounting().expect("accounting");
    assert_eq!(acc.len(), 1);
    // 51 for certain; the open window may stand for up to 100 more.
    assert!(acc[0].complete(), "{acc:?}");
    assert_eq!((acc[0].rows, acc[0].open_max), (51, 100));
    assert_eq!(acc[0].acked, 52);
    assert_eq!((c.acks_matched.get(), c.acks_unmatched.get()), (52, 1));
    let rows = reader.recent(20, None, false).expect("rows");
    let tallies: Vec<_> = rows
        .iter()
        .filter(|r| r.kind == "ack" && r.action == "script acks")
        .map(|r| (r.count, r.seq, r.seq_last))
        .collect();
    assert_eq!(tallies.len(), 2, "{rows:#?}");
    assert!(tallies.contains(&(Some(50), Some(0), Some(49))));
    assert!(tallies.contains(&(Some(1), Some(60), Some(60))));
    assert_eq!(
        reader
            .acks_without_row(&[(10, 11.0), (55, 15.6), (49, 20.0), (200, 16.0)])
            .expect("q"),
        vec![(49, 20.0), (200, 16.0)]
    );
    drop(a);
    w.join();
    assert!(reader.verify(None).expect("verify").ok);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn old_segments_are_sealed_and_pruned_and_the_rest_still_verifies() {
    let d = dir("retention");
    let path = d.join("a.db");
    let policy = AuditPolicy {
        segment_s: 0.3,
        retention_s: 1.0,
        ack_summary_after: Duration::from_secs(60),
    };
    let (a, w) = Audit::start(&path, "run1", policy).expect("start");
    let mut seq = 0;
    let t0 = std::time::Instant::now();
    while t0.elapsed() < Duration::from_millis(3500) {
        assert!(a.record_durable(sent(seq, seq as f64)));
        seq += 1;
        std::thread::sleep(Duration::from_millis(50));
    }
    let (reader, c, head) = (a.reader(), a.counters.clone(), a.head());
    drop(a);
    w.join();
    let v = reader.verify(None).expect("verify");
    assert!(v.ok, "{v:?}");
    assert!(c.pruned.get() > 0, "nothing pruned");
    let chain::Start::Sealed { seal_id, .. } = v.start else {
        panic!("the trail should start at a seal: {v:?}");
    };
    assert_eq!(v.first_id, Some(seal_id));
    // What is left is about the retention's worth, not all of it.
    assert!(v.rows < seq, "{} rows of {seq}", v.rows);
    let (id, hex) = head.expect("head");
    let want = chain::parse_head(&format!("{id}:{hex}")).expect("head");
    assert!(reader.verify(Some(want)).expect("verify").ok);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn tampering_with_the_file_is_found_where_it_was_done() {
    let d = dir("tamper");
    let path = d.join("a.db");
    let (a, w) = start(&path, "run1");
    for s in 0..10 {
        assert!(a.record_durable(sent(s, s as f64)));
    }
    assert!(a.record_durable(ack(4, 4.0)));
    let reader = a.reader();
    let head = a.head().expect("head");
    drop(a);
    w.join();
    let head = chain::parse_head(&format!("{}:{}", head.0, head.1)).expect("head");
    assert!(reader.verify(Some(head)).expect("verify").ok);
    let c = Connection::open(&path).expect("open");
    let problems = |c: &Connection, sql: &str| {
        c.execute_batch(sql).expect("tamper");
        reader.verify(Some(head)).expect("verify").problems
    };
    // An ack's outcome changed: a rejected command made to look applied.
    let p = problems(
        &c,
        "UPDATE audit SET outcome = 'rejected: no' WHERE kind = 'ack'",
    );
    assert_eq!(p, vec![Problem::Edited { id: 11 }]);
    c.execute_batch("UPDATE audit SET outcome = 'applied' WHERE kind = 'ack'")
        .expect("undo");
    let p = problems(&c, "DELETE FROM audit WHERE id = 6");
    assert_eq!(
        p,
        vec![
            Problem::Gap { after_id: 5, id: 7 },
            Problem::Unlinked { id: 7, after_id: 5 }
        ]
    );
    // Two rows' contents swapped.
    let p = problems(
        &c,
        "UPDATE audit SET seq = CASE id WHEN 2 THEN 2 WHEN 3 THEN 1 END,
                          sent_at_s = CASE id WHEN 2 THEN 2.0 WHEN 3 THEN 1.0 END
         WHERE id IN (2, 3)",
    );
    assert!(
        p.starts_with(&[Problem::Edited { id: 2 }, Problem::Edited { id: 3 }]),
        "{p:?}"
    );
    // The tail cut off: only the head kept elsewhere shows it.
    let p = problems(&c, "DELETE FROM audit WHERE id = 11");
    assert!(
        matches!(
            p.last(),
            Some(Problem::HeadMismatch {
                id: 11,
                found: None,
                ..
            })
        ),
        "{p:?}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
