//! The audit trail (SPEC §7): every command and E-stop the gateway sends, who
//! sent it and when, and the robot's ack of it once that comes back over
//! Zenoh, so each command shows its real delay; plus logins, control changes,
//! reads of patient data and refused requests. SQLite (WAL), appended by one
//! thread ([`writer`]) in batched transactions; rows are never updated.
//!
//! A person's command's row is committed before the command leaves the
//! gateway ([`Audit::record_durable`]: the task publishes after its handler
//! returns), so a crashed gateway never sent a command the trail does not
//! hold; the wait is one small transaction (WAL, synchronous NORMAL: no
//! fsync, durable against a process crash, not a power cut) and is bounded by
//! [`DURABLE_WAIT`] so a stalled disk cannot hold an E-stop back. The scripted
//! operator's 10 Hz stream is recorded by windows instead: a window row,
//! committed the same way before its first command leaves, declares the
//! numbers and stamps it may cover; a summary row closes it with what it held.
//!
//! Tamper-evident ([`chain`]): each row carries the hash of the one before, and
//! [`AuditReader::verify`] finds any edit, deletion or reordering. Bounded: a
//! seal row closes each segment ([`AuditPolicy::segment_s`]), and segments
//! sealed longer ago than the retention are deleted whole, so what remains
//! still verifies from the seal it starts at.

pub mod account;
pub mod chain;
mod reader;
mod rows;
mod writer;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use rusqlite::Connection;
use serde::Serialize;
use ward_runtime::Counter;

pub use account::StreamAccount;
pub use reader::AuditReader;

/// Longest a command waits for its row to be committed; past it the command
/// goes anyway and the miss is counted (`Audit::durable_timeouts`).
pub const DURABLE_WAIT: Duration = Duration::from_millis(250);

/// One event for the writer, with whom to tell once it is committed.
struct Job {
    event: AuditEvent,
    committed: Option<mpsc::SyncSender<bool>>,
}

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
    /// A window of the scripted operator's commands on `key` opens: its first
    /// command (`seq`, stamped `first_at_s`) is about to leave. It covers at
    /// most `max_commands` numbers from `seq`, stamped within `max_span_s`.
    ScriptWindow {
        key: String,
        seq: u64,
        first_at_s: f64,
        max_commands: u64,
        max_span_s: f64,
        wall_unix_s: f64,
    },
    /// The window opened at `seq` on `key` closes: what it held.
    ScriptSummary {
        key: String,
        seq: u64,
        seq_last: u64,
        sent_last_s: f64,
        count: u64,
        detail: String,
        wall_unix_s: f64,
    },
}

/// One row as the API returns it (a command with its ack merged in).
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
    /// The last number a window of scripted commands (or its acks) covers.
    pub seq_last: Option<i64>,
    /// How many commands (or acks) a summary stands for.
    pub count: Option<i64>,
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

/// How the trail is bounded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AuditPolicy {
    /// How long one segment collects rows before it is sealed, s.
    pub segment_s: f64,
    /// How long a sealed segment is kept, s.
    pub retention_s: f64,
    /// How long the robot's acks of one window of scripted commands are
    /// tallied before their summary row is written.
    pub ack_summary_after: Duration,
}

impl AuditPolicy {
    pub const DAY_S: f64 = 86_400.0;

    /// Daily segments, kept `retention_days`.
    pub fn days(retention_days: f64) -> AuditPolicy {
        AuditPolicy {
            retention_s: retention_days * Self::DAY_S,
            ..AuditPolicy::default()
        }
    }
}

impl Default for AuditPolicy {
    fn default() -> Self {
        AuditPolicy {
            segment_s: Self::DAY_S,
            retention_s: 90.0 * Self::DAY_S,
            ack_summary_after: Duration::from_secs(60),
        }
    }
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS audit (
    id INTEGER PRIMARY KEY,
    run TEXT NOT NULL,
    segment INTEGER NOT NULL,
    wall_unix_s REAL NOT NULL,
    user TEXT NOT NULL,
    role TEXT,
    kind TEXT NOT NULL,
    action TEXT NOT NULL,
    detail TEXT,
    key TEXT,
    seq INTEGER,
    seq_last INTEGER,
    sent_at_s REAL,
    sent_last_s REAL,
    applied_at_s REAL,
    acked_at_s REAL,
    count INTEGER,
    ref_id INTEGER,
    outcome TEXT NOT NULL,
    prev_hash BLOB NOT NULL,
    hash BLOB NOT NULL
);
CREATE INDEX IF NOT EXISTS audit_chain_seq ON audit(seq, sent_at_s);
CREATE INDEX IF NOT EXISTS audit_chain_window ON audit(kind, action, sent_at_s);
CREATE INDEX IF NOT EXISTS audit_chain_ref ON audit(ref_id);
";

fn db_err(path: &Path) -> impl Fn(rusqlite::Error) -> AuditError + '_ {
    move |source| AuditError::Db {
        path: path.to_path_buf(),
        source,
    }
}

/// A connection to an existing trail.
fn open_existing(path: &Path) -> Result<Connection, AuditError> {
    let db = db_err(path);
    let c = Connection::open(path).map_err(&db)?;
    c.busy_timeout(Duration::from_secs(5)).map_err(&db)?;
    Ok(c)
}

/// Opens (creating) the trail for writing. A trail from before the hash
/// chain is kept beside it, renamed, and a new chain begins.
fn open_for_writing(path: &Path) -> Result<Connection, AuditError> {
    let db = db_err(path);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| AuditError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    }
    let c = open_existing(path)?;
    // Only takes effect on a new file: lets pruning give pages back.
    c.pragma_update(None, "auto_vacuum", "INCREMENTAL")
        .map_err(&db)?;
    c.pragma_update(None, "journal_mode", "WAL").map_err(&db)?;
    c.pragma_update(None, "synchronous", "NORMAL")
        .map_err(&db)?;
    // Commits never checkpoint: a thread of its own does, every few seconds
    // (`writer::checkpointer`); the WAL is truncated back to 1 MiB after.
    c.pragma_update(None, "wal_autocheckpoint", 0)
        .map_err(&db)?;
    c.pragma_update(None, "journal_size_limit", 1 << 20)
        .map_err(&db)?;
    let unchained: bool = c
        .query_row(
            "SELECT EXISTS (SELECT 1 FROM sqlite_master WHERE name = 'audit')
                AND NOT EXISTS (SELECT 1 FROM pragma_table_info('audit') WHERE name = 'hash')",
            [],
            |r| r.get(0),
        )
        .map_err(&db)?;
    if unchained {
        let old = format!("audit_unchained_{:.0}", crate::state::unix_now_s());
        tracing::warn!(
            "audit trail {} predates the hash chain: kept as table {old}, a new chain begins",
            path.display()
        );
        c.execute_batch(&format!("ALTER TABLE audit RENAME TO {old}"))
            .map_err(&db)?;
    }
    c.execute_batch(SCHEMA).map_err(&db)?;
    Ok(c)
}

/// The writer's counters, shared with every [`Audit`] handle.
#[derive(Debug, Clone, Default)]
pub struct Counters {
    pub written: Counter,
    pub acks_matched: Counter,
    pub acks_unmatched: Counter,
    pub failures: Counter,
    /// Commands sent before their row was committed (the writer was slower than [`DURABLE_WAIT`]).
    pub durable_timeouts: Counter,
    /// Rows deleted past the retention.
    pub pruned: Counter,
    /// Robot acks of scripted commands tallied, and how many of them are in
    /// a summary row written since: the difference waits to be written.
    pub acks_tallied: Counter,
    pub acks_tallies_written: Counter,
}

impl Counters {
    /// Acks matched to a window whose summary row is not written yet.
    pub fn acks_pending(&self) -> u64 {
        self.acks_tallied
            .get()
            .saturating_sub(self.acks_tallies_written.get())
    }
}

/// The chain's last row (id, hash), as the writer last committed it.
type SharedHead = Arc<Mutex<Option<(i64, chain::Hash)>>>;

/// Handle on the writer: cheap to clone, sends never block.
#[derive(Debug, Clone)]
pub struct Audit {
    tx: mpsc::Sender<Job>,
    path: PathBuf,
    run: String,
    pub counters: Counters,
    head: SharedHead,
}

/// Owns the writer thread; dropping every [`Audit`] and calling
/// [`AuditWriter::join`] flushes what is queued.
pub struct AuditWriter {
    thread: Option<std::thread::JoinHandle<()>>,
    checkpointer: Option<(Arc<AtomicBool>, std::thread::JoinHandle<()>)>,
}

impl AuditWriter {
    pub fn join(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some((stop, t)) = self.checkpointer.take() {
            stop.store(true, Ordering::Relaxed);
            let _ = t.join();
        }
    }
}

impl Drop for AuditWriter {
    /// Not joined: the checkpointer still stops (the writer ends with its senders).
    fn drop(&mut self) {
        if let Some((stop, _)) = &self.checkpointer {
            stop.store(true, Ordering::Relaxed);
        }
    }
}

impl Audit {
    /// Opens (creating) the database and starts the writer. `run` tags this
    /// gateway run's rows: envelope sequence numbers restart with each run.
    pub fn start(
        path: &Path,
        run: &str,
        policy: AuditPolicy,
    ) -> Result<(Audit, AuditWriter), AuditError> {
        let conn = open_for_writing(path)?;
        let (tx, rx) = mpsc::channel();
        let a = Audit {
            tx,
            path: path.to_path_buf(),
            run: run.to_string(),
            counters: Counters::default(),
            head: Arc::new(Mutex::new(None)),
        };
        let w = writer::Writer::new(conn, run, policy, a.counters.clone(), a.head.clone())
            .map_err(db_err(path))?;
        let thread = std::thread::Builder::new()
            .name("audit-writer".into())
            .spawn(move || w.run(rx))
            .map_err(|e| AuditError::Thread(e.to_string()))?;
        let stop = Arc::new(AtomicBool::new(false));
        let conn = open_existing(path)?;
        let s = stop.clone();
        let checkpointer = std::thread::Builder::new()
            .name("audit-checkpoint".into())
            .spawn(move || writer::checkpointer(conn, s))
            .map_err(|e| AuditError::Thread(e.to_string()))?;
        Ok((
            a,
            AuditWriter {
                thread: Some(thread),
                checkpointer: Some((stop, checkpointer)),
            },
        ))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn run(&self) -> &str {
        &self.run
    }

    /// The chain's last committed row: its id and hash (hex), to keep
    /// elsewhere and check with `ward audit verify --head`.
    pub fn head(&self) -> Option<(i64, String)> {
        let h = *self.head.lock().ok()?;
        h.map(|(id, hash)| (id, hex::encode(hash)))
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
                self.counters.durable_timeouts.inc();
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
            self.counters.failures.inc();
            tracing::error!("audit writer is gone; event not recorded");
            return false;
        }
        true
    }
}

#[cfg(test)]
mod tests;
