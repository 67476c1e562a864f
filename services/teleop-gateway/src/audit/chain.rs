//! The audit trail's hash chain: what one row holds ([`Record`]), how it is
//! linked to the row before it ([`link`]), and how a whole trail is checked
//! ([`verify`]). Pure: the writer and `ward audit verify` share it.
//!
//! Each row stores the hash of the row before (`prev_hash`) and its own
//! (`hash` = SHA-256 over a domain tag, `prev_hash` and the row's CBOR). An
//! edited row no longer gives its hash; a deleted, inserted or moved row
//! breaks the link of the row after it; ids are consecutive, so a deletion
//! that someone re-hashed over still shows as a gap. Old segments are pruned
//! whole, after a seal row (the first of the next segment) has recorded their
//! head: a trail that starts anywhere but the genesis or such a seal has lost
//! its beginning. What the chain cannot see alone is a cut tail or a trail
//! rewritten from the start: for those, compare a head recorded elsewhere
//! (the gateway logs it at every seal and shows it in its state).

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub type Hash = [u8; 32];

/// What the first row of a trail links to.
pub const GENESIS: Hash = [0; 32];

const DOMAIN: &[u8] = b"ward-audit-row-v1";

/// One row's content, all of it hashed. Times `*_at_s` are on the Ward clock;
/// `wall_unix_s` is Unix time.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Record {
    pub id: i64,
    pub run: String,
    /// The retention segment the row belongs to.
    pub segment: i64,
    pub wall_unix_s: f64,
    pub user: String,
    pub role: Option<String>,
    pub kind: String,
    pub action: String,
    pub detail: Option<String>,
    pub key: Option<String>,
    /// The envelope sequence number (of a command; the first of a window).
    pub seq: Option<i64>,
    /// The last sequence number a window of scripted commands covers.
    pub seq_last: Option<i64>,
    pub sent_at_s: Option<f64>,
    /// The stamp of the last command a window covers.
    pub sent_last_s: Option<f64>,
    pub applied_at_s: Option<f64>,
    pub acked_at_s: Option<f64>,
    /// How many commands (or acks) a summary row stands for.
    pub count: Option<i64>,
    /// The row an ack or a summary refers to.
    pub ref_id: Option<i64>,
    pub outcome: String,
}

/// The hash of `r` linked after `prev`.
pub fn link(prev: &Hash, r: &Record) -> Hash {
    let mut body = Vec::with_capacity(256);
    // Strings, numbers and options into a Vec: CBOR encoding cannot fail.
    ciborium::into_writer(r, &mut body).expect("an audit record encodes to CBOR");
    Sha256::new()
        .chain_update(DOMAIN)
        .chain_update(prev)
        .chain_update(&body)
        .finalize()
        .into()
}

/// What a seal row (kind `seal`) says about the segment it closes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Seal {
    pub sealed_segment: i64,
    pub first_id: i64,
    pub last_id: i64,
    pub rows: u64,
    /// The closed segment's last hash (hex): the seal row links to it.
    pub head: String,
}

/// One finding of [`verify`], naming the row where it is.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "problem", rename_all = "snake_case")]
pub enum Problem {
    /// The row's content no longer gives its hash: it was edited.
    Edited { id: i64 },
    /// The row does not link to the row before it: rows between were
    /// deleted or inserted, or rows were moved.
    Unlinked { id: i64, after_id: i64 },
    /// Ids jump from `after_id` to `id`: the rows between were deleted.
    Gap { after_id: i64, id: i64 },
    /// The first row links to neither the genesis nor a seal: the trail's
    /// beginning was deleted.
    StartsMidway { id: i64 },
    /// A seal row that does not describe the segment before it.
    BadSeal { id: i64 },
    /// The head the caller holds is not in the trail: it was cut or rewritten.
    HeadMismatch {
        id: i64,
        expected: String,
        found: Option<String>,
    },
}

/// Where a verified trail begins.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Start {
    /// At the very first row ever written.
    Genesis,
    /// After pruned segments, at the seal of the last one.
    Sealed {
        seal_id: i64,
        pruned_through_segment: i64,
    },
    /// Nowhere valid (see [`Problem::StartsMidway`]); or the trail is empty.
    None,
}

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    pub ok: bool,
    pub rows: u64,
    pub first_id: Option<i64>,
    pub last_id: Option<i64>,
    /// The last row's hash (hex).
    pub head: Option<String>,
    pub start: Start,
    pub segments: u64,
    /// The first [`Verdict::SHOW`] problems, in row order.
    pub problems: Vec<Problem>,
    pub problems_total: u64,
}

impl Verdict {
    pub const SHOW: usize = 100;
}

/// One stored row: its content and the two hashes stored beside it.
#[derive(Debug, Clone, PartialEq)]
pub struct Stored {
    pub record: Record,
    pub prev_hash: Hash,
    pub hash: Hash,
}

/// Checks a trail given in id order; `head` is an `(id, hash)` recorded
/// elsewhere that must still be in it.
pub fn verify<I>(rows: I, head: Option<(i64, Hash)>) -> Verdict
where
    I: IntoIterator<Item = Stored>,
{
    let mut v = Verdict {
        ok: true,
        rows: 0,
        first_id: None,
        last_id: None,
        head: None,
        start: Start::None,
        segments: 0,
        problems: Vec::new(),
        problems_total: 0,
    };
    let add = |v: &mut Verdict, p: Problem| {
        v.problems_total += 1;
        if v.problems.len() < Verdict::SHOW {
            v.problems.push(p);
        }
    };
    let mut prev: Option<(i64, Hash, i64)> = None;
    let mut head_found: Option<Hash> = None;
    for s in rows {
        let r = &s.record;
        v.rows += 1;
        if link(&s.prev_hash, r) != s.hash {
            add(&mut v, Problem::Edited { id: r.id });
        }
        let seal = (r.kind == "seal")
            .then(|| r.detail.as_deref())
            .flatten()
            .and_then(|d| serde_json::from_str::<Seal>(d).ok());
        if r.kind == "seal" && seal.is_none() {
            add(&mut v, Problem::BadSeal { id: r.id });
        }
        match prev {
            None => {
                v.first_id = Some(r.id);
                v.start = if s.prev_hash == GENESIS {
                    Start::Genesis
                } else if let Some(sl) = seal
                    .as_ref()
                    .filter(|sl| sl.head == hex::encode(s.prev_hash) && sl.last_id + 1 == r.id)
                {
                    Start::Sealed {
                        seal_id: r.id,
                        pruned_through_segment: sl.sealed_segment,
                    }
                } else {
                    add(&mut v, Problem::StartsMidway { id: r.id });
                    Start::None
                };
                v.segments = 1;
            }
            Some((pid, phash, pseg)) => {
                if r.id != pid + 1 {
                    add(
                        &mut v,
                        Problem::Gap {
                            after_id: pid,
                            id: r.id,
                        },
                    );
                }
                if s.prev_hash != phash {
                    add(
                        &mut v,
                        Problem::Unlinked {
                            id: r.id,
                            after_id: pid,
                        },
                    );
                }
                if let Some(sl) = &seal {
                    if sl.head != hex::encode(phash)
                        || sl.last_id != pid
                        || sl.sealed_segment != pseg
                    {
                        add(&mut v, Problem::BadSeal { id: r.id });
                    }
                }
                if r.segment != pseg {
                    v.segments += 1;
                }
            }
        }
        if head.is_some_and(|(hid, _)| hid == r.id) {
            head_found = Some(s.hash);
        }
        prev = Some((r.id, s.hash, r.segment));
    }
    if let Some((pid, phash, _)) = prev {
        v.last_id = Some(pid);
        v.head = Some(hex::encode(phash));
    }
    if let Some((id, want)) = head {
        if head_found != Some(want) {
            add(
                &mut v,
                Problem::HeadMismatch {
                    id,
                    expected: hex::encode(want),
                    found: head_found.map(hex::encode),
                },
            );
        }
    }
    v.ok = v.problems_total == 0;
    v
}

/// Parses a head `ID:HEX` (as the gateway logs it).
pub fn parse_head(s: &str) -> Result<(i64, Hash), String> {
    let (id, h) = s
        .split_once(':')
        .ok_or_else(|| format!("head {s:?}: expected ID:HASH"))?;
    let id = id
        .parse::<i64>()
        .map_err(|e| format!("head {s:?}: id: {e}"))?;
    let bytes = hex::decode(h).map_err(|e| format!("head {s:?}: hash: {e}"))?;
    let hash: Hash = bytes
        .try_into()
        .map_err(|_| format!("head {s:?}: hash: not 32 bytes"))?;
    Ok((id, hash))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chained trail of `n` rows from id 1 (segment 0).
    fn trail(n: i64) -> Vec<Stored> {
        let mut out = Vec::new();
        let mut prev = GENESIS;
        for id in 1..=n {
            let record = Record {
                id,
                run: "r".into(),
                user: "ann".into(),
                kind: "command".into(),
                action: format!("speed {id}"),
                seq: Some(id - 1),
                sent_at_s: Some(id as f64),
                outcome: "sent".into(),
                ..Record::default()
            };
            let hash = link(&prev, &record);
            out.push(Stored {
                record,
                prev_hash: prev,
                hash,
            });
            prev = hash;
        }
        out
    }

    fn problems(rows: Vec<Stored>) -> Vec<Problem> {
        verify(rows, None).problems
    }

    #[test]
    fn an_intact_trail_verifies_from_the_genesis() {
        let t = trail(5);
        let head = (5, t[4].hash);
        let v = verify(t, Some(head));
        assert!(v.ok, "{v:?}");
        assert_eq!((v.rows, v.first_id, v.last_id), (5, Some(1), Some(5)));
        assert_eq!(v.start, Start::Genesis);
    }

    #[test]
    fn an_edit_is_found_at_its_row() {
        let mut t = trail(5);
        t[2].record.outcome = "applied".into();
        assert_eq!(problems(t), vec![Problem::Edited { id: 3 }]);
    }

    #[test]
    fn a_deletion_is_found_between_the_rows_around_it() {
        let mut t = trail(5);
        t.remove(2);
        assert_eq!(
            problems(t),
            vec![
                Problem::Gap { after_id: 2, id: 4 },
                Problem::Unlinked { id: 4, after_id: 2 }
            ]
        );
    }

    #[test]
    fn swapped_contents_are_found_at_both_rows() {
        let mut t = trail(5);
        // Swap what rows 2 and 3 say, each keeping its place and hashes.
        let (a, b) = (t[1].record.clone(), t[2].record.clone());
        t[1].record = Record { id: 2, ..b };
        t[2].record = Record { id: 3, ..a };
        assert_eq!(
            problems(t),
            vec![Problem::Edited { id: 2 }, Problem::Edited { id: 3 }]
        );
        // Rows moved whole (ids with them): the links break instead.
        let mut t = trail(5);
        t.swap(1, 2);
        let p = problems(t);
        assert!(
            p.contains(&Problem::Unlinked { id: 3, after_id: 1 }),
            "{p:?}"
        );
    }

    #[test]
    fn a_rehashed_deletion_still_shows_as_a_gap_and_a_cut_tail_against_the_head() {
        let t = trail(5);
        let head = (5, t[4].hash);
        // Delete row 3 and re-hash everything after it.
        let mut forged = Vec::new();
        let mut prev = GENESIS;
        for s in t.into_iter().filter(|s| s.record.id != 3) {
            let hash = link(&prev, &s.record);
            forged.push(Stored {
                record: s.record,
                prev_hash: prev,
                hash,
            });
            prev = hash;
        }
        let v = verify(forged.clone(), Some(head));
        assert!(v.problems.contains(&Problem::Gap { after_id: 2, id: 4 }));
        assert!(matches!(
            v.problems.last(),
            Some(Problem::HeadMismatch { id: 5, .. })
        ));
        // The last row cut off: only the head held elsewhere shows it.
        forged.truncate(2);
        let v = verify(forged, Some(head));
        assert_eq!(v.problems_total, 1);
        assert!(matches!(
            v.problems[0],
            Problem::HeadMismatch { found: None, .. }
        ));
    }

    #[test]
    fn a_trail_pruned_to_a_seal_verifies_and_one_cut_elsewhere_does_not() {
        let mut t = trail(4);
        let seal = Seal {
            sealed_segment: 0,
            first_id: 1,
            last_id: 4,
            rows: 4,
            head: hex::encode(t[3].hash),
        };
        let record = Record {
            id: 5,
            segment: 1,
            user: "gateway".into(),
            kind: "seal".into(),
            action: "seal segment 0".into(),
            detail: Some(serde_json::to_string(&seal).expect("json")),
            outcome: "sealed".into(),
            ..Record::default()
        };
        let hash = link(&t[3].hash, &record);
        t.push(Stored {
            record,
            prev_hash: t[3].hash,
            hash,
        });
        let v = verify(t.clone(), None);
        assert!(v.ok && v.segments == 2, "{v:?}");
        // Segment 0 pruned: the trail starts at its seal.
        let pruned: Vec<Stored> = t[4..].to_vec();
        let v = verify(pruned, None);
        assert!(v.ok, "{v:?}");
        assert_eq!(
            v.start,
            Start::Sealed {
                seal_id: 5,
                pruned_through_segment: 0
            }
        );
        // The first rows deleted without a seal: the start is lost.
        assert_eq!(
            problems(t[2..].to_vec()),
            vec![Problem::StartsMidway { id: 3 }]
        );
    }

    #[test]
    fn heads_parse_as_the_gateway_logs_them() {
        let h = format!("12:{}", hex::encode([7u8; 32]));
        assert_eq!(parse_head(&h), Ok((12, [7u8; 32])));
        assert!(parse_head("12").is_err());
        assert!(parse_head("x:00").is_err());
        assert!(parse_head("1:abcd").is_err());
    }
}
