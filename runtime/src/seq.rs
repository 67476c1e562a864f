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

/// Most (source, key) streams tracked: sources are named by the bus, so a
/// flood of new names must not grow the map. Beyond, the stream heard from
/// longest ago is forgotten (if it speaks again, it starts afresh).
pub const MAX_STREAMS: usize = 4096;

#[derive(Debug, Default, Clone)]
pub struct SeqTracker {
    /// Per stream: the next number expected, and when it was last heard (in observations).
    next: HashMap<(String, String), (u64, u64)>,
    heard: u64,
    pub gaps: u64,
    pub missing: u64,
    pub stale: u64,
    /// Streams forgotten to stay within [`MAX_STREAMS`].
    pub forgotten: u64,
}

impl SeqTracker {
    pub fn observe(&mut self, src: &str, key: &str, seq: u64) -> SeqEvent {
        self.heard += 1;
        let id = (src.to_string(), key.to_string());
        if self.next.len() >= MAX_STREAMS && !self.next.contains_key(&id) {
            let oldest = self
                .next
                .iter()
                .min_by_key(|(_, (_, at))| *at)
                .map(|(k, _)| k.clone());
            if let Some(k) = oldest {
                self.next.remove(&k);
                self.forgotten += 1;
            }
        }
        let heard = self.heard;
        let (slot, at) = self.next.entry(id).or_insert((seq, heard));
        *at = heard;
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
            .insert((src.to_string(), key.to_string()), (seq + 1, self.heard));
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

    #[test]
    fn a_flood_of_new_sources_is_bounded_and_forgets_the_quietest() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe("gateway", "k", 0), SeqEvent::InOrder);
        for i in 0..MAX_STREAMS {
            t.observe(&format!("flood/{i}"), "k", 0);
            if i % 100 == 0 {
                t.observe("gateway", "k", (i / 100 + 1) as u64);
            }
        }
        assert_eq!(t.next.len(), MAX_STREAMS);
        assert_eq!(t.forgotten, 1, "one flood stream made room");
        let n = (MAX_STREAMS / 100 + 1) as u64;
        assert_eq!(
            t.observe("gateway", "k", n + 1),
            SeqEvent::InOrder,
            "the live stream kept its place"
        );
    }
}
