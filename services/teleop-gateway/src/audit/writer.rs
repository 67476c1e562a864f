//! The writer thread: the one connection that appends to the trail. It takes
//! whatever events are queued as one transaction, links each new row to the
//! one before ([`super::chain`]), matches the robot's acks to what they
//! acknowledge (a person's command gets an ack row; the scripted operator's
//! acks are tallied per window and written as one summary row), and keeps the
//! trail bounded: a seal row closes each segment, and segments sealed longer
//! ago than the retention are deleted whole.

use std::collections::BTreeMap;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use rusqlite::{params, Connection, OptionalExtension, Transaction};

use super::chain::{link, Hash, Record, Seal, GENESIS};
use super::reader::WINDOW_OF;
use super::{AuditEvent, AuditPolicy, Counters, Job, SharedHead};
use crate::state::unix_now_s;
use crate::task::SCRIPT_USER;

/// Who the trail names for rows the gateway writes on its own (seals).
const GATEWAY_USER: &str = "gateway";
/// Who the trail names for the robot's acks.
const ROBOT_USER: &str = "robot";
/// Most windows with acks being tallied at once; past it the oldest is written.
const MAX_TALLIES: usize = 256;
/// How often the checkpointer moves the WAL into the database.
const CHECKPOINT_EVERY: Duration = Duration::from_secs(5);

/// Where the chain stands: the next row's id and what it links to.
#[derive(Debug, Clone, Copy)]
struct Chain {
    next_id: i64,
    head: Hash,
    segment: i64,
    segment_first_id: i64,
    segment_rows: u64,
    segment_since_unix_s: f64,
}

/// The robot's acks of one window of scripted commands, not yet written.
#[derive(Debug, Clone)]
struct Tally {
    key: Option<String>,
    first_seen: Instant,
    n: u64,
    applied: u64,
    seq_min: u64,
    seq_max: u64,
    delay_min_s: f64,
    delay_max_s: f64,
    delay_sum_s: f64,
}

/// An ack matched to a window inside a transaction, tallied once it commits.
struct WindowAck {
    window: i64,
    key: Option<String>,
    seq: u64,
    delay_s: f64,
    applied: bool,
}

#[derive(Default)]
struct Applied {
    written: u64,
    matched: u64,
    unmatched: u64,
    window_acks: Vec<WindowAck>,
}

pub(super) struct Writer {
    conn: Connection,
    run: String,
    policy: AuditPolicy,
    chain: Chain,
    tallies: BTreeMap<i64, Tally>,
    c: Counters,
    head: SharedHead,
}

impl Writer {
    pub(super) fn new(
        conn: Connection,
        run: &str,
        policy: AuditPolicy,
        c: Counters,
        head: SharedHead,
    ) -> rusqlite::Result<Writer> {
        let last: Option<(i64, Vec<u8>, i64)> = conn
            .query_row(
                "SELECT id, hash, segment FROM audit ORDER BY id DESC LIMIT 1",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .optional()?;
        let chain = match last {
            None => Chain {
                next_id: 1,
                head: GENESIS,
                segment: 0,
                segment_first_id: 1,
                segment_rows: 0,
                segment_since_unix_s: unix_now_s(),
            },
            Some((id, hash, segment)) => {
                let (first, rows, since): (i64, i64, f64) = conn.query_row(
                    "SELECT MIN(id), COUNT(*), MIN(wall_unix_s) FROM audit WHERE segment = ?1",
                    [segment],
                    |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
                )?;
                Chain {
                    next_id: id + 1,
                    // A damaged head still chains on; `ward audit verify` reports it.
                    head: hash.try_into().unwrap_or([0xff; 32]),
                    segment,
                    segment_first_id: first,
                    segment_rows: rows.max(0) as u64,
                    segment_since_unix_s: since,
                }
            }
        };
        let w = Writer {
            conn,
            run: run.to_string(),
            policy,
            chain,
            tallies: BTreeMap::new(),
            c,
            head,
        };
        w.publish_head();
        Ok(w)
    }

    /// Blocks for the first event, then takes whatever else is queued: one
    /// transaction per burst keeps commands and acks cheap. Wakes every
    /// second for the tallies and the retention.
    pub(super) fn run(mut self, rx: mpsc::Receiver<Job>) {
        let mut batch = Vec::with_capacity(256);
        loop {
            match rx.recv_timeout(Duration::from_secs(1)) {
                Ok(first) => batch.push(first),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
            while batch.len() < 1024 {
                match rx.try_recv() {
                    Ok(e) => batch.push(e),
                    Err(_) => break,
                }
            }
            if !batch.is_empty() {
                self.write(&batch);
                batch.clear();
            }
            self.maintain(false);
        }
        self.maintain(true);
        let (id, hash) = self.chain_head();
        tracing::info!("audit trail closed; head {id}:{}", hex::encode(hash));
    }

    fn chain_head(&self) -> (i64, Hash) {
        (self.chain.next_id - 1, self.chain.head)
    }

    fn publish_head(&self) {
        if let Ok(mut h) = self.head.lock() {
            *h = Some(self.chain_head());
        }
    }

    fn write(&mut self, batch: &[Job]) {
        let mut tries = 0;
        loop {
            tries += 1;
            let mut chain = self.chain;
            let res = (|| -> rusqlite::Result<Applied> {
                let tx = self.conn.transaction()?;
                let mut out = Applied::default();
                for Job { event, .. } in batch {
                    apply(&tx, &self.run, &mut chain, event, &mut out)?;
                }
                tx.commit()?;
                Ok(out)
            })();
            match res {
                Ok(out) => {
                    self.chain = chain;
                    self.publish_head();
                    self.c.written.add(out.written);
                    self.c.acks_matched.add(out.matched);
                    self.c.acks_unmatched.add(out.unmatched);
                    self.c.acks_tallied.add(out.window_acks.len() as u64);
                    for a in out.window_acks {
                        self.tally(a);
                    }
                    tell(batch, true);
                    return;
                }
                Err(e) if tries < 5 => {
                    tracing::warn!("audit write failed (try {tries}), retrying: {e}");
                    std::thread::sleep(Duration::from_millis(100 * tries));
                }
                Err(e) => {
                    // Still not lost: every event goes to the log in full.
                    self.c.failures.add(batch.len() as u64);
                    for Job { event, .. } in batch {
                        tracing::error!(event = ?event, "audit write failed: {e}");
                    }
                    tell(batch, false);
                    return;
                }
            }
        }
    }

    fn tally(&mut self, a: WindowAck) {
        let t = self.tallies.entry(a.window).or_insert_with(|| Tally {
            key: a.key.clone(),
            first_seen: Instant::now(),
            n: 0,
            applied: 0,
            seq_min: a.seq,
            seq_max: a.seq,
            delay_min_s: f64::INFINITY,
            delay_max_s: f64::NEG_INFINITY,
            delay_sum_s: 0.0,
        });
        t.n += 1;
        t.applied += a.applied as u64;
        t.seq_min = t.seq_min.min(a.seq);
        t.seq_max = t.seq_max.max(a.seq);
        t.delay_min_s = t.delay_min_s.min(a.delay_s);
        t.delay_max_s = t.delay_max_s.max(a.delay_s);
        t.delay_sum_s += a.delay_s;
    }

    /// Writes the tallies that are due (all of them when `closing`), seals
    /// the segment when it is old enough, and prunes what retention allows.
    fn maintain(&mut self, closing: bool) {
        let now = Instant::now();

        let mut due: Vec<i64> = self
            .tallies
            .iter()
            .filter(|(_, t)| {
                closing || now.duration_since(t.first_seen) >= self.policy.ack_summary_after
            })
            .map(|(id, _)| *id)
            .collect();
        // Bounded: past the cap, the oldest windows are written early.
        let excess = self.tallies.len().saturating_sub(MAX_TALLIES);
        due.extend(self.tallies.keys().take(excess).copied());
        due.sort_unstable();
        due.dedup();
        let wall = unix_now_s();
        let seal = !closing
            && self.chain.segment_rows > 0
            && wall - self.chain.segment_since_unix_s >= self.policy.segment_s;
        if due.is_empty() && !seal {
            return;
        }
        let mut chain = self.chain;
        let res = (|| -> rusqlite::Result<u64> {
            let tx = self.conn.transaction()?;
            for id in &due {
                if let Some(t) = self.tallies.get(id) {
                    insert(&tx, &mut chain, tally_record(&self.run, *id, t, wall))?;
                }
            }
            let mut pruned = 0;
            if seal {
                insert_seal(&tx, &mut chain, &self.run, wall)?;
                pruned = prune(&tx, wall - self.policy.retention_s)?;
            }
            tx.commit()?;
            Ok(pruned)
        })();
        match res {
            Ok(pruned) => {
                self.chain = chain;
                self.publish_head();
                self.c.written.add(due.len() as u64);
                for id in &due {
                    if let Some(t) = self.tallies.remove(id) {
                        self.c.acks_tallies_written.add(t.n);
                    }
                }
                if seal {
                    let (id, hash) = self.chain_head();
                    tracing::info!(
                        "audit segment {} sealed, {pruned} rows past retention pruned; head {id}:{}",
                        self.chain.segment - 1,
                        hex::encode(hash)
                    );
                    self.c.pruned.add(pruned);
                    if pruned > 0 {
                        // Returns the freed pages to the file system.
                        if let Err(e) = self.conn.execute_batch("PRAGMA incremental_vacuum") {
                            tracing::warn!("audit vacuum: {e}");
                        }
                    }
                }
            }
            Err(e) => {
                // Tried again on the next wake; nothing is lost meanwhile.
                tracing::warn!("audit maintenance failed: {e}");
            }
        }
    }
}

/// Appends `r` to the chain (its id, segment and hashes set here).
fn insert(tx: &Transaction<'_>, chain: &mut Chain, mut r: Record) -> rusqlite::Result<()> {
    r.id = chain.next_id;
    r.segment = chain.segment;
    let hash = link(&chain.head, &r);
    tx.execute(
        "INSERT INTO audit (id, run, segment, wall_unix_s, user, role, kind, action, detail, key,
                            seq, seq_last, sent_at_s, sent_last_s, applied_at_s, acked_at_s,
                            count, ref_id, outcome, prev_hash, hash)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17,
                 ?18, ?19, ?20, ?21)",
        params![
            r.id,
            r.run,
            r.segment,
            r.wall_unix_s,
            r.user,
            r.role,
            r.kind,
            r.action,
            r.detail,
            r.key,
            r.seq,
            r.seq_last,
            r.sent_at_s,
            r.sent_last_s,
            r.applied_at_s,
            r.acked_at_s,
            r.count,
            r.ref_id,
            r.outcome,
            chain.head.as_slice(),
            hash.as_slice(),
        ],
    )?;
    chain.next_id += 1;
    chain.head = hash;
    chain.segment_rows += 1;
    Ok(())
}

/// Closes the current segment: the seal is the next segment's first row.
fn insert_seal(
    tx: &Transaction<'_>,
    chain: &mut Chain,
    run: &str,
    wall: f64,
) -> rusqlite::Result<()> {
    let seal = Seal {
        sealed_segment: chain.segment,
        first_id: chain.segment_first_id,
        last_id: chain.next_id - 1,
        rows: chain.segment_rows,
        head: hex::encode(chain.head),
    };
    let sealed = chain.segment;
    chain.segment += 1;
    chain.segment_first_id = chain.next_id;
    chain.segment_rows = 0;
    chain.segment_since_unix_s = wall;
    insert(
        tx,
        chain,
        Record {
            run: run.to_string(),
            wall_unix_s: wall,
            user: GATEWAY_USER.into(),
            kind: "seal".into(),
            action: format!("seal segment {sealed}"),
            detail: serde_json::to_string(&seal).ok(),
            outcome: "sealed".into(),
            ..Record::default()
        },
    )
}

/// Deletes every segment before the newest seal written before
/// `cutoff_unix_s`: every row before that seal (ids are in segment order).
fn prune(tx: &Transaction<'_>, cutoff_unix_s: f64) -> rusqlite::Result<u64> {
    let keep_from: Option<i64> = tx.query_row(
        "SELECT MAX(id) FROM audit WHERE kind = 'seal' AND wall_unix_s < ?1",
        [cutoff_unix_s],
        |r| r.get(0),
    )?;
    match keep_from {
        Some(id) => Ok(tx.execute("DELETE FROM audit WHERE id < ?1", [id])? as u64),
        None => Ok(0),
    }
}

fn tally_record(run: &str, window: i64, t: &Tally, wall: f64) -> Record {
    let mean = t.delay_sum_s / t.n.max(1) as f64;
    Record {
        run: run.to_string(),
        wall_unix_s: wall,
        user: SCRIPT_USER.into(),
        kind: "ack".into(),
        action: "script acks".into(),
        detail: Some(
            serde_json::json!({
                "applied": t.applied,
                "rejected": t.n - t.applied,
                "delay_min_s": t.delay_min_s,
                "delay_mean_s": mean,
                "delay_max_s": t.delay_max_s,
            })
            .to_string(),
        ),
        key: t.key.clone(),
        seq: Some(t.seq_min as i64),
        seq_last: Some(t.seq_max as i64),
        count: Some(t.n as i64),
        ref_id: Some(window),
        outcome: format!("applied {}, rejected {}", t.applied, t.n - t.applied),
        ..Record::default()
    }
}

fn apply(
    tx: &Transaction<'_>,
    run: &str,
    chain: &mut Chain,
    e: &AuditEvent,
    out: &mut Applied,
) -> rusqlite::Result<()> {
    let r = match e {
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
        } => Record {
            wall_unix_s: *wall_unix_s,
            user: user.clone(),
            role: role.clone(),
            kind: kind.to_string(),
            action: action.clone(),
            detail: Some(detail.clone()),
            key: Some(key.clone()),
            seq: Some(*seq as i64),
            sent_at_s: Some(*sent_at_s),
            outcome: "sent".into(),
            ..Record::default()
        },
        AuditEvent::Note {
            user,
            role,
            kind,
            action,
            detail,
            outcome,
            wall_unix_s,
        } => Record {
            wall_unix_s: *wall_unix_s,
            user: user.clone(),
            role: role.clone(),
            kind: kind.to_string(),
            action: action.clone(),
            detail: Some(detail.clone()),
            outcome: outcome.clone(),
            ..Record::default()
        },
        AuditEvent::ScriptWindow {
            key,
            seq,
            first_at_s,
            max_commands,
            max_span_s,
            wall_unix_s,
        } => Record {
            wall_unix_s: *wall_unix_s,
            user: SCRIPT_USER.into(),
            kind: "script".into(),
            action: "window".into(),
            key: Some(key.clone()),
            seq: Some(*seq as i64),
            seq_last: Some((seq + (*max_commands).max(1) - 1) as i64),
            sent_at_s: Some(*first_at_s),
            sent_last_s: Some(first_at_s + max_span_s),
            outcome: "sending".into(),
            ..Record::default()
        },
        AuditEvent::ScriptSummary {
            key,
            seq,
            seq_last,
            sent_last_s,
            count,
            detail,
            wall_unix_s,
        } => {
            let window: Option<i64> = tx
                .query_row(
                    "SELECT id FROM audit WHERE run = ?1 AND key = ?2 AND kind = 'script'
                       AND action = 'window' AND seq = ?3 ORDER BY id DESC LIMIT 1",
                    params![run, key, *seq as i64],
                    |r| r.get(0),
                )
                .optional()?;
            if window.is_none() {
                tracing::warn!(
                    "audit: summary of a script window from {seq} on {key} that has no row"
                );
            }
            Record {
                wall_unix_s: *wall_unix_s,
                user: SCRIPT_USER.into(),
                kind: "script".into(),
                action: "summary".into(),
                detail: Some(detail.clone()),
                key: Some(key.clone()),
                seq: Some(*seq as i64),
                seq_last: Some(*seq_last as i64),
                sent_last_s: Some(*sent_last_s),
                count: Some(*count as i64),
                ref_id: window,
                outcome: "sent".into(),
                ..Record::default()
            }
        }
        AuditEvent::Ack {
            seq,
            issued_at_s,
            applied_at_s,
            acked_at_s,
            outcome,
        } => {
            // Any run's row: after a restart of the gateway the robot still
            // acknowledges the previous run's commands that were on their way
            // (seq restarts per run; with the stamp it names one command).
            let own: Option<(i64, Option<String>)> = tx
                .query_row(
                    "SELECT s.id, s.key FROM audit s
                     WHERE s.seq = ?1 AND s.sent_at_s = ?2 AND s.kind IN ('command', 'estop')
                       AND NOT EXISTS (SELECT 1 FROM audit a WHERE a.ref_id = s.id
                                       AND a.kind = 'ack' AND a.action = 'ack')
                     ORDER BY s.id DESC LIMIT 1",
                    params![*seq as i64, issued_at_s],
                    |r| Ok((r.get(0)?, r.get(1)?)),
                )
                .optional()?;
            let Some((id, key)) = own else {
                let window: Option<(i64, Option<String>)> = tx
                    .query_row(WINDOW_OF, params![*seq as i64, issued_at_s], |r| {
                        Ok((r.get(0)?, r.get(1)?))
                    })
                    .optional()?;
                match window {
                    Some((window, key)) => {
                        out.matched += 1;
                        out.window_acks.push(WindowAck {
                            window,
                            key,
                            seq: *seq,
                            delay_s: applied_at_s - issued_at_s,
                            applied: outcome == "applied",
                        });
                    }
                    None => out.unmatched += 1,
                }
                return Ok(());
            };
            out.matched += 1;
            insert(
                tx,
                chain,
                Record {
                    run: run.to_string(),
                    wall_unix_s: unix_now_s(),
                    user: ROBOT_USER.into(),
                    kind: "ack".into(),
                    action: "ack".into(),
                    key,
                    seq: Some(*seq as i64),
                    sent_at_s: Some(*issued_at_s),
                    applied_at_s: Some(*applied_at_s),
                    acked_at_s: Some(*acked_at_s),
                    ref_id: Some(id),
                    outcome: outcome.clone(),
                    ..Record::default()
                },
            )?;
            return Ok(());
        }
    };
    out.written += 1;
    insert(
        tx,
        chain,
        Record {
            run: run.to_string(),
            ..r
        },
    )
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

/// Moves the WAL into the database every [`CHECKPOINT_EVERY`] on its own
/// connection, beside the writer (WAL checkpoints run alongside commits), so
/// no command waits for one; ends once `stop` is set.
pub(super) fn checkpointer(conn: Connection, stop: std::sync::Arc<std::sync::atomic::AtomicBool>) {
    use std::sync::atomic::Ordering;
    let tick = Duration::from_millis(100);
    let mut since = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(tick);
        if since.elapsed() < CHECKPOINT_EVERY {
            continue;
        }
        since = Instant::now();
        // PASSIVE: never waits for the writer or a reader; what it cannot move now goes next time.
        if let Err(e) = conn.execute_batch("PRAGMA wal_checkpoint(PASSIVE)") {
            tracing::warn!("audit checkpoint: {e}");
        }
    }
}
