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

use rusqlite::{Connection, OptionalExtension};

use super::chain::{Hash, GENESIS};
use super::rows::{
    apply, insert, insert_seal, prune, tally_record, Applied, Chain, Tally, WindowAck,
};
use super::{AuditPolicy, Counters, Job, SharedHead};
use crate::state::unix_now_s;
/// Most windows with acks being tallied at once; past it the oldest is written.
const MAX_TALLIES: usize = 256;
/// How often the checkpointer moves the WAL into the database.
const CHECKPOINT_EVERY: Duration = Duration::from_secs(5);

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
