//! The audit trail (SPEC §7): every command and E-stop the gateway sends, who
//! sent it and when, updated with when the robot applied it once its ack
//! comes back over Zenoh, so each row shows the command's real delay; plus
//! logins, control changes and refused requests. SQLite (WAL), written by one
//! thread in batched transactions. A command's row is committed before the
//! command leaves the gateway ([`Audit::record_durable`]: the task publishes
//! after its handler returns), so a crashed gateway never sent a command the
//! trail does not hold; the wait is one small transaction (WAL, synchronous
//! NORMAL: no fsync, durable against a process crash, not a power cut) and is
//! bounded by [`DURABLE_WAIT`] so a stalled disk cannot hold an E-stop back.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

/// Longest a command waits for its row to be committed; past it the command
/// goes anyway and the miss is counted (`Audit::durable_timeouts`).
pub const DURABLE_WAIT: Duration = Duration::from_millis(250);

/// One event for the writer, with whom to tell once it is committed.
struct Job {
    event: AuditEvent,
    committed: Option<mpsc::SyncSender<bool>>,
}

use rusqlite::{params, Connection};
use serde::Serialize;
use ward_runtime::Counter;

/// What the gateway records. Times `*_at_s` are on the Ward clock; `wall_unix_s` is Unix time.
#[derive(Debug, Clone, PartialEq)]
pub enum AuditEvent {
    /// A command or E-stop published towards the robot.
    Sent {
        user: String,
        role: Option<String>,
        kind: &'static str,
        action: String,
        detail: String,
        key: String,
        seq: u64,
        sent_at_s: f64,
        wall_unix_s: f64,
    },
    /// The robot's acknowledgement of (`seq`, `issued_at_s`).
    Ack {
        seq: u64,
        issued_at_s: f64,
        applied_at_s: f64,
        acked_at_s: f64,
        outcome: String,
    },
    /// Anything else: login, logout, control, a refused request.
    Note {
        user: String,
        role: Option<String>,
        kind: &'static str,
        action: String,
        detail: String,
        outcome: String,
        wall_unix_s: f64,
    },
}

/// One row as the API returns it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AuditRow {
    pub id: i64,
    pub run: String,
    pub wall_unix_s: f64,
    pub user: String,
    pub role: Option<String>,
    pub kind: String,
    pub action: String,
    pub detail: Option<String>,
    pub key: Option<String>,
    pub seq: Option<i64>,
    pub sent_at_s: Option<f64>,
    pub applied_at_s: Option<f64>,
    pub acked_at_s: Option<f64>,
    /// `applied_at_s − sent_at_s`: how late the robot applied it, s.
    pub delay_s: Option<f64>,
    pub outcome: String,
}

#[derive(Debug, thiserror::Error)]
pub enum AuditError {
    #[error("audit database {path}: {source}")]
    Db {
        path: PathBuf,
        source: rusqlite::Error,
    },
    #[error("audit database {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("audit writer thread: {0}")]
    Thread(String),
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS audit (
    id INTEGER PRIMARY KEY,
    run TEXT NOT NULL,
    wall_unix_s REAL NOT NULL,
    user TEXT NOT NULL,
    role TEXT,
    kind TEXT NOT NULL,
    action TEXT NOT NULL,
    detail TEXT,
    key TEXT,
    seq INTEGER,
    sent_at_s REAL,
    applied_at_s REAL,
    acked_at_s REAL,
    outcome TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS audit_ack ON audit(run, seq, sent_at_s);
CREATE INDEX IF NOT EXISTS audit_seq ON audit(seq, sent_at_s);
";

fn open(path: &Path) -> Result<Connection, AuditError> {
    let db = |source| AuditError::Db {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| AuditError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    }
    let c = Connection::open(path).map_err(&db)?;
    c.busy_timeout(Duration::from_secs(5)).map_err(&db)?;
    c.pragma_update(None, "journal_mode", "WAL").map_err(&db)?;
    c.pragma_update(None, "synchronous", "NORMAL")
        .map_err(&db)?;
    c.execute_batch(SCHEMA).map_err(&db)?;
    Ok(c)
}

/// Handle on the writer: cheap to clone, sends never block.
#[derive(Debug, Clone)]
pub struct Audit {
    tx: mpsc::Sender<Job>,
    path: PathBuf,
    run: String,
    pub written: Counter,
    pub acks_matched: Counter,
    pub acks_unmatched: Counter,
    pub failures: Counter,
    /// Commands sent before their row was committed (the writer was slower than [`DURABLE_WAIT`]).
    pub durable_timeouts: Counter,
}

/// Owns the writer thread; dropping every [`Audit`] and calling
/// [`AuditWriter::join`] flushes what is queued.
pub struct AuditWriter {
    thread: Option<std::thread::JoinHandle<()>>,
}

impl AuditWriter {
    pub fn join(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Audit {
    /// Opens (creating) the database and starts the writer. `run` tags this
    /// gateway run's rows: envelope sequence numbers restart with each run.
    pub fn start(path: &Path, run: &str) -> Result<(Audit, AuditWriter), AuditError> {
        let conn = open(path)?;
        let (tx, rx) = mpsc::channel();
        let a = Audit {
            tx,
            path: path.to_path_buf(),
            run: run.to_string(),
            written: Counter::default(),
            acks_matched: Counter::default(),
            acks_unmatched: Counter::default(),
            failures: Counter::default(),
            durable_timeouts: Counter::default(),
        };
        let w = a.clone_counters();
        let run = run.to_string();
        let thread = std::thread::Builder::new()
            .name("audit-writer".into())
            .spawn(move || writer(conn, rx, &run, w))
            .map_err(|e| AuditError::Thread(e.to_string()))?;
        Ok((
            a,
            AuditWriter {
                thread: Some(thread),
            },
        ))
    }

    fn clone_counters(&self) -> [Counter; 4] {
        [
            self.written.clone(),
            self.acks_matched.clone(),
            self.acks_unmatched.clone(),
            self.failures.clone(),
        ]
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn run(&self) -> &str {
        &self.run
    }

    /// Reads this database (holds no writer handle, so the writer can finish).
    pub fn reader(&self) -> AuditReader {
        AuditReader {
            path: self.path.clone(),
            run: self.run.clone(),
        }
    }

    pub fn record(&self, e: AuditEvent) {
        self.send(e, None);
    }

    /// Records `e` and returns once it is committed (true), or after
    /// [`DURABLE_WAIT`] or a write failure (false, counted).
    pub fn record_durable(&self, e: AuditEvent) -> bool {
        let (tx, rx) = mpsc::sync_channel(1);
        if !self.send(e, Some(tx)) {
            return false;
        }
        match rx.recv_timeout(DURABLE_WAIT) {
            Ok(true) => true,
            Ok(false) => false,
            Err(_) => {
                self.durable_timeouts.inc();
                tracing::warn!(
                    "audit row not committed within {DURABLE_WAIT:?}: command sent before its row"
                );
                false
            }
        }
    }

    fn send(&self, event: AuditEvent, committed: Option<mpsc::SyncSender<bool>>) -> bool {
        if self.tx.send(Job { event, committed }).is_err() {
            // Only after shutdown; say so rather than lose it silently.
            self.failures.inc();
            tracing::error!("audit writer is gone; event not recorded");
            return false;
        }
        true
    }
}

/// Reads the audit trail (its own connection per call).
#[derive(Debug, Clone)]
pub struct AuditReader {
    path: PathBuf,
    run: String,
}

impl AuditReader {
    /// Reads `path`; `run` names the run [`AuditReader::find_sent`] looks in.
    pub fn open(path: &Path, run: &str) -> Result<AuditReader, AuditError> {
        open(path)?;
        Ok(AuditReader {
            path: path.to_path_buf(),
            run: run.to_string(),
        })
    }

    /// The newest `limit` rows (newest first), optionally of one user, or of
    /// people only (`humans`: not the scripted operator's 10 Hz stream).
    /// Blocking: call off the async threads.
    pub fn recent(
        &self,
        limit: usize,
        user: Option<&str>,
        humans: bool,
    ) -> Result<Vec<AuditRow>, AuditError> {
        self.select(
            "WHERE (?1 IS NULL OR user = ?1) AND (?3 = 0 OR user != ?4) ORDER BY id DESC LIMIT ?2",
            params![user, limit as i64, humans as i64, crate::task::SCRIPT_USER],
        )
    }

    /// The row of this run's message (`seq`, `sent_at_s`), if written yet. Blocking.
    pub fn find_sent(&self, seq: u64, sent_at_s: f64) -> Result<Option<AuditRow>, AuditError> {
        Ok(self
            .select(
                "WHERE run = ?1 AND seq = ?2 AND sent_at_s = ?3",
                params![self.run, seq as i64, sent_at_s],
            )?
            .into_iter()
            .next())
    }

    /// Maps a query's error to this database's [`AuditError`].
    fn db_err(&self) -> impl Fn(rusqlite::Error) -> AuditError + '_ {
        |source| AuditError::Db {
            path: self.path.clone(),
            source,
        }
    }

    fn select(&self, tail: &str, p: impl rusqlite::Params) -> Result<Vec<AuditRow>, AuditError> {
        let c = open(&self.path)?;
        let db = self.db_err();
        let mut st = c
            .prepare(&format!(
                "SELECT id, run, wall_unix_s, user, role, kind, action, detail, key, seq, sent_at_s,
                        applied_at_s, acked_at_s, outcome FROM audit {tail}"
            ))
            .map_err(&db)?;
        let rows = st
            .query_map(p, |r| {
                let sent: Option<f64> = r.get(10)?;
                let applied: Option<f64> = r.get(11)?;
                Ok(AuditRow {
                    id: r.get(0)?,
                    run: r.get(1)?,
                    wall_unix_s: r.get(2)?,
                    user: r.get(3)?,
                    role: r.get(4)?,
                    kind: r.get(5)?,
                    action: r.get(6)?,
                    detail: r.get(7)?,
                    key: r.get(8)?,
                    seq: r.get(9)?,
                    sent_at_s: sent,
                    applied_at_s: applied,
                    acked_at_s: r.get(12)?,
                    delay_s: sent.zip(applied).map(|(s, a)| a - s),
                    outcome: r.get(13)?,
                })
            })
            .map_err(&db)?;
        rows.collect::<Result<Vec<_>, _>>().map_err(&db)
    }
}

/// Sequence-number accounting of one numbered stream (one gateway run, one
/// key): the gateway numbers what it publishes 0, 1, 2, … per key, so a
/// complete trail holds each number exactly once from 0 up.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct StreamAccount {
    pub run: String,
    pub key: String,
    pub rows: u64,
    pub first_seq: u64,
    pub last_seq: u64,
    /// Numbers in `0..=last_seq` with no row (records lost).
    pub missing: u64,
    /// The first few of them.
    pub missing_seqs: Vec<u64>,
    /// Rows beyond the first for one number (records doubled).
    pub duplicates: u64,
    /// Rows the robot's ack has filled (`applied_at_s` known).
    pub acked: u64,
}

impl StreamAccount {
    pub fn complete(&self) -> bool {
        self.missing == 0 && self.duplicates == 0
    }
}

/// Accounts `(run, key, seq, acked)` rows, which must come sorted by run, key, seq.
pub fn account<I>(rows: I) -> Vec<StreamAccount>
where
    I: IntoIterator<Item = (String, String, u64, bool)>,
{
    const SHOW: usize = 10;
    let mut out: Vec<StreamAccount> = Vec::new();
    // The next number each stream expects.
    let mut next = 0u64;
    for (run, key, seq, acked) in rows {
        let same = out.last().is_some_and(|a| a.run == run && a.key == key);
        if !same {
            out.push(StreamAccount {
                run,
                key,
                rows: 0,
                first_seq: seq,
                last_seq: seq,
                missing: 0,
                missing_seqs: Vec::new(),
                duplicates: 0,
                acked: 0,
            });
            next = 0;
        }
        let Some(a) = out.last_mut() else { continue };
        a.rows += 1;
        a.acked += acked as u64;
        if a.rows > 1 && seq == a.last_seq {
            a.duplicates += 1;
            continue;
        }
        if seq > next {
            a.missing += seq - next;
            a.missing_seqs
                .extend((next..seq).take(SHOW.saturating_sub(a.missing_seqs.len())));
        }
        a.last_seq = seq;
        next = seq + 1;
    }
    out
}

impl AuditReader {
    /// The commands among `acks` — (seq, issued_at_s) the robot acknowledged —
    /// that have no row in any run (records lost). Blocking. Stamps match
    /// within 1 µs: `acks` usually come through JSON, whose float parsing
    /// (serde_json's default) may be one ulp off, and the gateway never issues
    /// two commands that close together.
    pub fn acks_without_row(&self, acks: &[(u64, f64)]) -> Result<Vec<(u64, f64)>, AuditError> {
        let c = open(&self.path)?;
        let db = self.db_err();
        let mut st = c
            .prepare(
                "SELECT 1 FROM audit WHERE seq = ?1 AND sent_at_s BETWEEN ?2 - 1e-6 AND ?2 + 1e-6 LIMIT 1",
            )
            .map_err(&db)?;
        let mut lost = Vec::new();
        for &(seq, at) in acks {
            if !st.exists(params![seq as i64, at]).map_err(&db)? {
                lost.push((seq, at));
            }
        }
        Ok(lost)
    }

    /// [`account`] over every numbered row (commands and E-stops) of every run. Blocking.
    pub fn accounting(&self) -> Result<Vec<StreamAccount>, AuditError> {
        let c = open(&self.path)?;
        let db = self.db_err();
        let mut st = c
            .prepare(
                "SELECT run, key, seq, applied_at_s IS NOT NULL FROM audit
                 WHERE seq IS NOT NULL AND key IS NOT NULL ORDER BY run, key, seq",
            )
            .map_err(&db)?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, i64>(2)?.max(0) as u64,
                    r.get::<_, bool>(3)?,
                ))
            })
            .map_err(&db)?
            .collect::<Result<Vec<_>, _>>()
            .map_err(&db)?;
        Ok(account(rows))
    }
}

fn apply(tx: &rusqlite::Transaction<'_>, run: &str, e: &AuditEvent) -> rusqlite::Result<usize> {
    match e {
        AuditEvent::Sent {
            user,
            role,
            kind,
            action,
            detail,
            key,
            seq,
            sent_at_s,
            wall_unix_s,
        } => tx.execute(
            "INSERT INTO audit (run, wall_unix_s, user, role, kind, action, detail, key, seq, sent_at_s, outcome)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, 'sent')",
            params![run, wall_unix_s, user, role, kind, action, detail, key, *seq as i64, sent_at_s],
        ),
        AuditEvent::Ack {
            seq,
            issued_at_s,
            applied_at_s,
            acked_at_s,
            outcome,
        } => tx.execute(
            // Any run's row: after a restart of the gateway the robot still
            // acknowledges the previous run's commands that were on their way
            // (seq restarts per run; with the stamp it names one command).
            "UPDATE audit SET applied_at_s = ?1, acked_at_s = ?2, outcome = ?3
             WHERE id = (SELECT id FROM audit WHERE seq = ?4 AND sent_at_s = ?5
                         AND applied_at_s IS NULL ORDER BY id DESC LIMIT 1)",
            params![applied_at_s, acked_at_s, outcome, *seq as i64, issued_at_s],
        ),
        AuditEvent::Note {
            user,
            role,
            kind,
            action,
            detail,
            outcome,
            wall_unix_s,
        } => tx.execute(
            "INSERT INTO audit (run, wall_unix_s, user, role, kind, action, detail, outcome)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            params![run, wall_unix_s, user, role, kind, action, detail, outcome],
        ),
    }
}

fn writer(mut conn: Connection, rx: mpsc::Receiver<Job>, run: &str, c: [Counter; 4]) {
    let [written, matched, unmatched, failures] = c;
    let mut batch = Vec::with_capacity(256);
    // Blocks for the first event, then takes whatever else is queued: one
    // transaction per burst keeps 10 Hz of commands and acks cheap.
    while let Ok(first) = rx.recv() {
        batch.push(first);
        while batch.len() < 1024 {
            match rx.try_recv() {
                Ok(e) => batch.push(e),
                Err(_) => break,
            }
        }
        let mut tries = 0;
        loop {
            tries += 1;
            let res = (|| -> rusqlite::Result<(u64, u64, u64)> {
                let tx = conn.transaction()?;
                let (mut w, mut m, mut u) = (0, 0, 0);
                for Job { event: e, .. } in &batch {
                    let n = apply(&tx, run, e)?;
                    match e {
                        AuditEvent::Ack { .. } if n > 0 => m += 1,
                        AuditEvent::Ack { .. } => u += 1,
                        _ => w += 1,
                    }
                }
                tx.commit()?;
                Ok((w, m, u))
            })();
            match res {
                Ok((w, m, u)) => {
                    written.add(w);
                    matched.add(m);
                    unmatched.add(u);
                    tell(&batch, true);
                    break;
                }
                Err(e) if tries < 5 => {
                    tracing::warn!("audit write failed (try {tries}), retrying: {e}");
                    std::thread::sleep(Duration::from_millis(100 * tries));
                }
                Err(e) => {
                    // Still not lost: every event goes to the log in full.
                    failures.add(batch.len() as u64);
                    for Job { event: ev, .. } in &batch {
                        tracing::error!(event = ?ev, "audit write failed: {e}");
                    }
                    tell(&batch, false);
                    break;
                }
            }
        }
        batch.clear();
    }
}

/// Tells the waiting senders of `batch` whether it was committed.
fn tell(batch: &[Job], ok: bool) {
    for j in batch {
        if let Some(c) = &j.committed {
            // The sender may have stopped waiting (timeout): nothing to tell.
            let _ = c.try_send(ok);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ack_fills_the_row_of_the_run_that_sent_it() {
        let dir = std::env::temp_dir().join(format!("ward-audit-runs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("a.db");
        let sent = |seq, at| AuditEvent::Sent {
            user: "script".into(),
            role: None,
            kind: "command",
            action: "speed".into(),
            detail: "{}".into(),
            key: "k".into(),
            seq,
            sent_at_s: at,
            wall_unix_s: 0.0,
        };
        let ack = |seq, at| AuditEvent::Ack {
            seq,
            issued_at_s: at,
            applied_at_s: at + 20.0,
            acked_at_s: at + 40.0,
            outcome: "applied".into(),
        };
        let (a, w) = Audit::start(&path, "run1").expect("start");
        assert!(a.record_durable(sent(7, 50.0)));
        drop(a);
        w.join();
        // The gateway restarted; the robot's ack of run 1's command arrives now.
        let (b, w) = Audit::start(&path, "run2").expect("restart");
        assert!(b.record_durable(sent(7, 90.0)));
        b.record(ack(7, 50.0));
        b.record(ack(7, 90.0));
        b.record(ack(7, 60.0));
        let (matched, unmatched, reader) =
            (b.acks_matched.clone(), b.acks_unmatched.clone(), b.reader());
        drop(b);
        w.join();
        assert_eq!((matched.get(), unmatched.get()), (2, 1));
        let acc = reader.accounting().expect("accounting");
        assert_eq!(
            acc.iter()
                .map(|s| (s.run.as_str(), s.acked))
                .collect::<Vec<_>>(),
            vec![("run1", 1), ("run2", 1)]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn row(run: &str, key: &str, seq: u64, acked: bool) -> (String, String, u64, bool) {
        (run.into(), key.into(), seq, acked)
    }

    #[test]
    fn accounting_finds_gaps_and_doubles_per_stream() {
        let a = account(vec![
            row("r1", "cmd", 0, true),
            row("r1", "cmd", 1, false),
            row("r1", "cmd", 2, true),
            row("r1", "estop", 0, false),
            row("r2", "cmd", 0, true),
            row("r2", "cmd", 3, false),
            row("r2", "cmd", 3, false),
            row("r2", "cmd", 4, true),
            row("r3", "cmd", 2, false),
        ]);
        assert_eq!(a.len(), 4);
        assert!(a[0].complete() && a[1].complete());
        assert_eq!(
            (a[0].rows, a[0].first_seq, a[0].last_seq, a[0].acked),
            (3, 0, 2, 2)
        );
        assert_eq!((a[1].key.as_str(), a[1].rows), ("estop", 1));
        assert_eq!((a[2].missing, a[2].duplicates), (2, 1));
        assert_eq!(a[2].missing_seqs, vec![1, 2]);
        assert_eq!((a[2].rows, a[2].last_seq, a[2].acked), (4, 4, 2));
        assert!(!a[2].complete());
        // A stream must start at 0: a trail that begins at 2 lost 0 and 1.
        assert_eq!((a[3].first_seq, a[3].missing), (2, 2));
        assert!(account(Vec::new()).is_empty());
    }

    #[test]
    fn sent_then_ack_gives_the_delay() {
        let dir = std::env::temp_dir().join(format!("ward-audit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("a.db");
        let (a, w) = Audit::start(&path, "run1").expect("start");
        a.record(AuditEvent::Note {
            user: "ann".into(),
            role: Some("operator".into()),
            kind: "login",
            action: "login".into(),
            detail: String::new(),
            outcome: "ok".into(),
            wall_unix_s: 1.0,
        });
        let committed = a.record_durable(AuditEvent::Sent {
            user: "ann".into(),
            role: Some("operator".into()),
            kind: "command",
            action: "speed 0.50 m/s".into(),
            detail: "{}".into(),
            key: "ward/gh1/robot/r1/cmd".into(),
            seq: 3,
            sent_at_s: 100.25,
            wall_unix_s: 2.0,
        });
        // Durable means readable now, before the writer is even asked to stop.
        assert!(committed);
        assert!(a.reader().find_sent(3, 100.25).expect("q").is_some());
        assert_eq!(a.durable_timeouts.get(), 0);
        a.record(AuditEvent::Ack {
            seq: 3,
            issued_at_s: 100.25,
            applied_at_s: 130.3,
            acked_at_s: 160.4,
            outcome: "applied".into(),
        });
        // An ack of something this run never sent is counted, not invented.
        a.record(AuditEvent::Ack {
            seq: 4,
            issued_at_s: 1.0,
            applied_at_s: 2.0,
            acked_at_s: 3.0,
            outcome: "applied".into(),
        });
        let reader = a.reader();
        let (matched, unmatched, written) = (
            a.acks_matched.clone(),
            a.acks_unmatched.clone(),
            a.written.clone(),
        );
        drop(a);
        w.join();
        let rows = reader.recent(10, None, false).expect("rows");
        assert_eq!(
            reader.recent(10, None, true).expect("rows").len(),
            2,
            "no script rows here"
        );
        assert_eq!(rows.len(), 2);
        let cmd = &rows[0];
        assert_eq!(cmd.kind, "command");
        assert_eq!(cmd.outcome, "applied");
        assert!((cmd.delay_s.expect("delay") - 30.05).abs() < 1e-9);
        assert_eq!(cmd.acked_at_s, Some(160.4));
        assert_eq!(matched.get(), 1);
        assert_eq!(unmatched.get(), 1);
        assert_eq!(written.get(), 2);
        assert_eq!(
            reader
                .recent(10, Some("nobody"), false)
                .expect("rows")
                .len(),
            0
        );
        let found = reader.find_sent(3, 100.25).expect("q").expect("row");
        assert_eq!(found.id, cmd.id);
        // The robot's ack of seq 3 has its row; one of a command never sent has none.
        assert_eq!(
            reader
                .acks_without_row(&[(3, 100.25), (3, 100.25 + 1e-12), (5, 7.0), (3, 100.3)])
                .expect("q"),
            vec![(5, 7.0), (3, 100.3)]
        );
        // Only seq 3 was written: the trail is missing 0, 1 and 2 of that stream.
        let acc = reader.accounting().expect("accounting");
        assert_eq!(acc.len(), 1);
        assert_eq!(
            (acc[0].run.as_str(), acc[0].rows, acc[0].acked),
            ("run1", 1, 1)
        );
        assert_eq!(acc[0].missing_seqs, vec![0, 1, 2]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
