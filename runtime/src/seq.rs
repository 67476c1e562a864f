//! Sequence-number accounting per (source, key): detects gaps (lost
//! messages), duplicates and reordering, so nothing is lost silently (SPEC §7).

use std::collections::HashMap;

/// What one received sequence number means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The next expected number (or the first seen from this source).
    InOrder,
    /// Newer than expected: `missing` numbers were skipped (lost or still in flight).
    Gap { missing: u64 },
    /// Older than the newest seen: a late (reordered) or duplicated message.
    Stale,
}

#[derive(Debug, Default, Clone)]
pub struct SeqTracker {
    next: HashMap<(String, String), u64>,
    pub gaps: u64,
    pub missing: u64,
    pub stale: u64,
}

impl SeqTracker {
    pub fn observe(&mut self, src: &str, key: &str, seq: u64) -> SeqEvent {
        let slot = self
            .next
            .entry((src.to_string(), key.to_string()))
            .or_insert(seq);
        let expected = *slot;
        if seq == expected {
            *slot = seq + 1;
            SeqEvent::InOrder
        } else if seq > expected {
            *slot = seq + 1;
            self.gaps += 1;
            self.missing += seq - expected;
            SeqEvent::Gap {
                missing: seq - expected,
            }
        } else {
            self.stale += 1;
            SeqEvent::Stale
        }
    }

    /// The last [`SeqEvent::Stale`] for (`src`, `key`) was the source
    /// numbering from the start again (it restarted), not a late message:
    /// `seq` is its newest number now.
    pub fn rebase(&mut self, src: &str, key: &str, seq: u64) {
        self.next
            .insert((src.to_string(), key.to_string()), seq + 1);
        self.stale = self.stale.saturating_sub(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detects_gaps_and_stale() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe("a", "k", 5), SeqEvent::InOrder);
        assert_eq!(t.observe("a", "k", 6), SeqEvent::InOrder);
        assert_eq!(t.observe("a", "k", 9), SeqEvent::Gap { missing: 2 });
        assert_eq!(t.observe("a", "k", 7), SeqEvent::Stale);
        assert_eq!(t.observe("b", "k", 0), SeqEvent::InOrder);
        assert_eq!((t.gaps, t.missing, t.stale), (1, 2, 1));
        // "a" restarts and numbers from 0 again.
        assert_eq!(t.observe("a", "k", 0), SeqEvent::Stale);
        t.rebase("a", "k", 0);
        assert_eq!(t.observe("a", "k", 1), SeqEvent::InOrder);
        assert_eq!((t.gaps, t.stale), (1, 1));
    }
}
