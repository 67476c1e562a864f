//! Sequence-number accounting of the numbered streams (one gateway run, one
//! key): the gateway numbers what it publishes 0, 1, 2, … per key, so a
//! complete trail covers each number exactly once from 0 up — a person's
//! command by its own row, the scripted operator's by the window row that
//! declared it before it left. Pure.

use serde::Serialize;

/// The numbers one record covers: a command's own (`first == last`), or a
/// window's. `open`: a window whose summary was never written (the gateway
/// stopped or is still sending), covering at most its declared range.
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    pub run: String,
    pub key: String,
    pub first: u64,
    pub last: u64,
    pub open: bool,
    /// Robot acks recorded against it.
    pub acked: u64,
}

/// One stream's account.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct StreamAccount {
    pub run: String,
    pub key: String,
    /// Commands the trail holds for certain (rows and closed windows).
    pub rows: u64,
    /// Further commands an open window may stand for (up to its declared end).
    pub open_max: u64,
    pub first_seq: u64,
    pub last_seq: u64,
    /// Numbers in `0..=last_seq` no record covers (records lost).
    pub missing: u64,
    /// The first few of them.
    pub missing_seqs: Vec<u64>,
    /// Numbers covered more than once (records doubled).
    pub duplicates: u64,
    /// Robot acks recorded.
    pub acked: u64,
}

impl StreamAccount {
    pub fn complete(&self) -> bool {
        self.missing == 0 && self.duplicates == 0
    }
}

/// Accounts spans, which must come sorted by run, key, first.
pub fn account<I>(spans: I) -> Vec<StreamAccount>
where
    I: IntoIterator<Item = Span>,
{
    const SHOW: usize = 10;
    let mut out: Vec<StreamAccount> = Vec::new();
    // The next number the stream expects.
    let mut next = 0u64;
    for s in spans {
        let same = out.last().is_some_and(|a| a.run == s.run && a.key == s.key);
        if !same {
            out.push(StreamAccount {
                run: s.run.clone(),
                key: s.key.clone(),
                rows: 0,
                open_max: 0,
                first_seq: s.first,
                last_seq: s.first,
                missing: 0,
                missing_seqs: Vec::new(),
                duplicates: 0,
                acked: 0,
            });
            next = 0;
        }
        let Some(a) = out.last_mut() else { continue };
        let last = s.last.max(s.first);
        let width = last - s.first + 1;
        if s.open {
            a.open_max += width;
        } else {
            a.rows += width;
        }
        a.acked += s.acked;
        if s.first < next {
            a.duplicates += next.min(last + 1) - s.first;
        } else if s.first > next {
            a.missing += s.first - next;
            a.missing_seqs
                .extend((next..s.first).take(SHOW.saturating_sub(a.missing_seqs.len())));
        }
        a.last_seq = a.last_seq.max(last);
        next = next.max(last + 1);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(run: &str, key: &str, seq: u64, acked: u64) -> Span {
        window(run, key, seq, seq, false, acked)
    }

    fn window(run: &str, key: &str, first: u64, last: u64, open: bool, acked: u64) -> Span {
        Span {
            run: run.into(),
            key: key.into(),
            first,
            last,
            open,
            acked,
        }
    }

    #[test]
    fn accounting_finds_gaps_and_doubles_per_stream() {
        let a = account(vec![
            one("r1", "cmd", 0, 1),
            one("r1", "cmd", 1, 0),
            one("r1", "cmd", 2, 1),
            one("r1", "estop", 0, 0),
            one("r2", "cmd", 0, 1),
            one("r2", "cmd", 3, 0),
            one("r2", "cmd", 3, 0),
            one("r2", "cmd", 4, 1),
            one("r3", "cmd", 2, 0),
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
    fn windows_cover_their_ranges_and_an_open_one_only_may() {
        let a = account(vec![
            window("r1", "cmd", 0, 99, false, 97),
            one("r1", "cmd", 100, 1),
            window("r1", "cmd", 101, 150, false, 0),
            // Still sending: declared up to 250.
            window("r1", "cmd", 151, 250, true, 0),
        ]);
        assert_eq!(a.len(), 1);
        assert!(a[0].complete(), "{a:?}");
        assert_eq!((a[0].rows, a[0].open_max, a[0].acked), (151, 100, 98));
        // A window overlapping a person's command doubles it; one starting
        // late leaves a gap.
        let b = account(vec![
            window("r1", "cmd", 0, 9, false, 0),
            one("r1", "cmd", 9, 0),
            window("r1", "cmd", 12, 20, false, 0),
        ]);
        assert_eq!((b[0].duplicates, b[0].missing), (1, 2));
        assert_eq!(b[0].missing_seqs, vec![10, 11]);
    }
}
