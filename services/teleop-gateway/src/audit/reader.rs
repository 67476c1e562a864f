//! Reading the audit trail: the API's rows (a command with its robot ack
//! merged in), the stream accounting, the acks without a record, and the
//! chain check. Each call opens its own connection and blocks: call it off
//! the async threads.

use std::path::{Path, PathBuf};

use rusqlite::{params, Connection};

use super::account::{account, Span, StreamAccount};
use super::chain::{self, Hash, Record, Stored, Verdict};
use super::{open_existing, AuditError, AuditRow};

/// The window of scripted commands that covers command (`?1` seq, `?2`
/// stamp): the last window opened at or before the stamp (windows never
/// overlap in time: one gateway runs at a time), if its declared range, or
/// what its summary says it held, includes both. Stamps match within 1 µs
/// (see [`AuditReader::acks_without_row`]).
pub(super) const WINDOW_OF: &str = "
SELECT w.id, w.key FROM (
    SELECT id, key, seq, seq_last, sent_last_s FROM audit
    WHERE kind = 'script' AND action = 'window' AND sent_at_s <= ?2 + 1e-6
    ORDER BY sent_at_s DESC LIMIT 1) w
LEFT JOIN audit e ON e.ref_id = w.id AND e.kind = 'script' AND e.action = 'summary'
WHERE w.seq <= ?1 AND ?1 <= COALESCE(e.seq_last, w.seq_last)
  AND ?2 <= COALESCE(e.sent_last_s, w.sent_last_s) + 1e-6";

/// The columns of a [`Record`], in its field order, then the two hashes.
pub(super) const RECORD_COLUMNS: &str = "id, run, segment, wall_unix_s, user, role, kind, action,
    detail, key, seq, seq_last, sent_at_s, sent_last_s, applied_at_s, acked_at_s, count, ref_id,
    outcome, prev_hash, hash";

/// Reads the audit trail.
#[derive(Debug, Clone)]
pub struct AuditReader {
    pub(super) path: PathBuf,
    pub(super) run: String,
}

impl AuditReader {
    /// Reads `path`; `run` names the run [`AuditReader::find_sent`] looks in.
    pub fn open(path: &Path, run: &str) -> Result<AuditReader, AuditError> {
        open_existing(path)?;
        Ok(AuditReader {
            path: path.to_path_buf(),
            run: run.to_string(),
        })
    }

    fn conn(&self) -> Result<Connection, AuditError> {
        open_existing(&self.path)
    }

    /// Maps a query's error to this database's [`AuditError`].
    fn db_err(&self) -> impl Fn(rusqlite::Error) -> AuditError + '_ {
        |source| AuditError::Db {
            path: self.path.clone(),
            source,
        }
    }

    /// The newest `limit` rows (newest first), optionally of one user, or of
    /// people only (`humans`: not the scripted operator's summaries). A
    /// command's ack is merged into its row rather than listed.
    pub fn recent(
        &self,
        limit: usize,
        user: Option<&str>,
        humans: bool,
    ) -> Result<Vec<AuditRow>, AuditError> {
        self.select(
            "(?1 IS NULL OR s.user = ?1) AND (?3 = 0 OR s.user != ?4)",
            "ORDER BY s.id DESC LIMIT ?2",
            params![user, limit as i64, humans as i64, crate::task::SCRIPT_USER],
        )
    }

    /// The row of this run's message (`seq`, `sent_at_s`), if written yet.
    pub fn find_sent(&self, seq: u64, sent_at_s: f64) -> Result<Option<AuditRow>, AuditError> {
        Ok(self
            .select(
                "s.run = ?1 AND s.seq = ?2 AND s.sent_at_s = ?3 AND s.kind IN ('command', 'estop')",
                "",
                params![self.run, seq as i64, sent_at_s],
            )?
            .into_iter()
            .next())
    }

    /// The API's rows that meet `cond` (on `s`), then `rest` (order, limit).
    fn select(
        &self,
        cond: &str,
        rest: &str,
        p: impl rusqlite::Params,
    ) -> Result<Vec<AuditRow>, AuditError> {
        let c = self.conn()?;
        let db = self.db_err();
        let mut st = c
            .prepare(&format!(
                "SELECT s.id, s.run, s.wall_unix_s, s.user, s.role, s.kind, s.action, s.detail,
                        s.key, s.seq, s.sent_at_s, a.applied_at_s, a.acked_at_s,
                        COALESCE(a.outcome, s.outcome), s.seq_last, s.count
                 FROM audit s
                 LEFT JOIN audit a ON a.id = (SELECT MAX(x.id) FROM audit x
                                              WHERE x.ref_id = s.id AND x.kind = 'ack'
                                                AND x.action = 'ack')
                 WHERE NOT (s.kind = 'ack' AND s.action = 'ack') AND {cond} {rest}"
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
                    seq_last: r.get(14)?,
                    count: r.get(15)?,
                })
            })
            .map_err(&db)?;
        rows.collect::<Result<Vec<_>, _>>().map_err(&db)
    }

    /// The commands among `acks` — (seq, issued_at_s) the robot acknowledged —
    /// that no record of any run covers (records lost). Stamps match within
    /// 1 µs: `acks` usually come through JSON, whose float parsing
    /// (serde_json's default) may be one ulp off, and the gateway never issues
    /// two commands that close together.
    pub fn acks_without_row(&self, acks: &[(u64, f64)]) -> Result<Vec<(u64, f64)>, AuditError> {
        let c = self.conn()?;
        let db = self.db_err();
        let mut own = c
            .prepare(
                "SELECT 1 FROM audit WHERE kind IN ('command', 'estop') AND seq = ?1
                   AND sent_at_s BETWEEN ?2 - 1e-6 AND ?2 + 1e-6 LIMIT 1",
            )
            .map_err(&db)?;
        let mut window = c.prepare(WINDOW_OF).map_err(&db)?;
        let mut lost = Vec::new();
        for &(seq, at) in acks {
            let p = params![seq as i64, at];
            if !own.exists(p).map_err(&db)? && !window.exists(p).map_err(&db)? {
                lost.push((seq, at));
            }
        }
        Ok(lost)
    }

    /// [`account`] over every numbered record (commands, E-stops, windows of
    /// scripted commands) of every run.
    pub fn accounting(&self) -> Result<Vec<StreamAccount>, AuditError> {
        let c = self.conn()?;
        let db = self.db_err();
        let mut st = c
            .prepare(
                "SELECT s.run, s.key, s.seq, COALESCE(e.seq_last, s.seq_last, s.seq),
                        s.kind = 'script' AND e.id IS NULL,
                        (SELECT COALESCE(SUM(COALESCE(a.count, 1)), 0) FROM audit a
                         WHERE a.ref_id = s.id AND a.kind = 'ack')
                 FROM audit s
                 LEFT JOIN audit e ON e.ref_id = s.id AND e.kind = 'script' AND e.action = 'summary'
                 WHERE s.seq IS NOT NULL AND s.key IS NOT NULL
                   AND (s.kind IN ('command', 'estop') OR (s.kind = 'script' AND s.action = 'window'))
                 ORDER BY s.run, s.key, s.seq",
            )
            .map_err(&db)?;
        let spans = st
            .query_map([], |r| {
                Ok(Span {
                    run: r.get(0)?,
                    key: r.get(1)?,
                    first: r.get::<_, i64>(2)?.max(0) as u64,
                    last: r.get::<_, i64>(3)?.max(0) as u64,
                    open: r.get(4)?,
                    acked: r.get::<_, i64>(5)?.max(0) as u64,
                })
            })
            .map_err(&db)?
            .collect::<Result<Vec<_>, _>>()
            .map_err(&db)?;
        Ok(account(spans))
    }

    /// Checks the hash chain of the whole trail (and that `head`, an
    /// `(id, hash)` recorded elsewhere, is still in it).
    pub fn verify(&self, head: Option<(i64, Hash)>) -> Result<Verdict, AuditError> {
        let c = self.conn()?;
        let db = self.db_err();
        let mut st = c
            .prepare(&format!("SELECT {RECORD_COLUMNS} FROM audit ORDER BY id"))
            .map_err(&db)?;
        let mut failed = None;
        let rows = st.query_map([], stored).map_err(&db)?;
        let verdict = chain::verify(
            rows.map_while(|r| r.map_err(|e| failed = Some(e)).ok()),
            head,
        );
        match failed {
            Some(e) => Err(db(e)),
            None => Ok(verdict),
        }
    }
}

/// A row read with [`RECORD_COLUMNS`]; a hash column of the wrong size
/// reads as all ones, which never verifies.
pub(super) fn stored(r: &rusqlite::Row<'_>) -> rusqlite::Result<Stored> {
    let hash = |i: usize| -> rusqlite::Result<Hash> {
        let b: Vec<u8> = r.get(i)?;
        Ok(b.try_into().unwrap_or([0xff; 32]))
    };
    Ok(Stored {
        record: Record {
            id: r.get(0)?,
            run: r.get(1)?,
            segment: r.get(2)?,
            wall_unix_s: r.get(3)?,
            user: r.get(4)?,
            role: r.get(5)?,
            kind: r.get(6)?,
            action: r.get(7)?,
            detail: r.get(8)?,
            key: r.get(9)?,
            seq: r.get(10)?,
            seq_last: r.get(11)?,
            sent_at_s: r.get(12)?,
            sent_last_s: r.get(13)?,
            applied_at_s: r.get(14)?,
            acked_at_s: r.get(15)?,
            count: r.get(16)?,
            ref_id: r.get(17)?,
            outcome: r.get(18)?,
        },
        prev_hash: hash(19)?,
        hash: hash(20)?,
    })
}
