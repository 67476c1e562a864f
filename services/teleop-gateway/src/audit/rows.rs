//! What each event becomes in the trail, and how a row is appended: the
//! rows of commands, notes, script windows and summaries, robot acks matched
//! to what they acknowledge, seals, and the pruning of sealed segments. Runs
//! inside the writer's transaction ([`super::writer`]).

use std::time::Instant;

use rusqlite::{params, OptionalExtension, Transaction};

use super::chain::{link, Hash, Record, Seal};
use super::reader::WINDOW_OF;
use super::AuditEvent;
use crate::state::unix_now_s;
use crate::task::SCRIPT_USER;

/// Who the trail names for rows the gateway writes on its own (seals).
const GATEWAY_USER: &str = "gateway";
/// Who the trail names for the robot's acks.
const ROBOT_USER: &str = "robot";

/// Where the chain stands: the next row's id and what it links to.
#[derive(Debug, Clone, Copy)]
pub(super) struct Chain {
    pub(super) next_id: i64,
    pub(super) head: Hash,
    pub(super) segment: i64,
    pub(super) segment_first_id: i64,
    pub(super) segment_rows: u64,
    pub(super) segment_since_unix_s: f64,
}

/// The robot's acks of one window of scripted commands, not yet written.
#[derive(Debug, Clone)]
pub(super) struct Tally {
    pub(super) key: Option<String>,
    pub(super) first_seen: Instant,
    pub(super) n: u64,
    pub(super) applied: u64,
    pub(super) seq_min: u64,
    pub(super) seq_max: u64,
    pub(super) delay_min_s: f64,
    pub(super) delay_max_s: f64,
    pub(super) delay_sum_s: f64,
}

/// An ack matched to a window inside a transaction, tallied once it commits.
pub(super) struct WindowAck {
    pub(super) window: i64,
    pub(super) key: Option<String>,
    pub(super) seq: u64,
    pub(super) delay_s: f64,
    pub(super) applied: bool,
}

#[derive(Default)]
pub(super) struct Applied {
    pub(super) written: u64,
    pub(super) matched: u64,
    pub(super) unmatched: u64,
    pub(super) window_acks: Vec<WindowAck>,
}

/// Appends `r` to the chain (its id, segment and hashes set here).
pub(super) fn insert(
    tx: &Transaction<'_>,
    chain: &mut Chain,
    mut r: Record,
) -> rusqlite::Result<()> {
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
pub(super) fn insert_seal(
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
pub(super) fn prune(tx: &Transaction<'_>, cutoff_unix_s: f64) -> rusqlite::Result<u64> {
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

/// The summary row of one window's tallied acks.
pub(super) fn tally_record(run: &str, window: i64, t: &Tally, wall: f64) -> Record {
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

/// Writes the rows event `e` becomes; acks of script windows are only
/// matched here (into `out`), to be tallied once the transaction commits.
pub(super) fn apply(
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
            key: Some(key.clone()),
            seq: Some(*seq as i64),
            sent_at_s: Some(*sent_at_s),
            outcome: "sent".into(),
            ..by_person(user, role, kind, action, detail, *wall_unix_s)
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
            outcome: outcome.clone(),
            ..by_person(user, role, kind, action, detail, *wall_unix_s)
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

/// The part of a row every person's action has.
fn by_person(
    user: &str,
    role: &Option<String>,
    kind: &str,
    action: &str,
    detail: &str,
    wall_unix_s: f64,
) -> Record {
    Record {
        wall_unix_s,
        user: user.to_string(),
        role: role.clone(),
        kind: kind.to_string(),
        action: action.to_string(),
        detail: Some(detail.to_string()),
        ..Record::default()
    }
}
