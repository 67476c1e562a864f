//! [`Receiver`]: takes each stream strictly in order and says how far it has
//! received and how far that is durable.

use std::collections::BTreeMap;

use super::Ack;
use crate::Counter;

/// What a [`Receiver`] makes of one numbered message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// The next of its stream (or the first ever seen of it): the caller takes it.
    Next,
    /// Already held (resent after an ack was lost): ignored.
    Duplicate,
    /// Ahead of `expected`, which is missing: dropped until the sender resends
    /// from there. `first` the first time this gap is seen (count and log once).
    Ahead { expected: u64, first: bool },
}

#[derive(Debug, Default)]
pub struct Receiver {
    /// Per stream: the next `seq` to accept (what a checkpoint keeps).
    received: BTreeMap<String, u64>,
    /// Per stream: the next `seq` of what is durable.
    durable: BTreeMap<String, u64>,
    /// Per stream: the `expected` at which a gap was last seen.
    gap_seen: BTreeMap<String, u64>,
    /// Messages taken, in order.
    pub accepted: Counter,
    /// Numbers found missing when a later one came first (detections: the
    /// sender resends them, so this is not final loss).
    pub missing: Counter,
    /// Messages ahead of a gap, dropped until it is resent.
    pub out_of_order: Counter,
    pub duplicates: Counter,
}

impl Receiver {
    /// A receiver that already holds `received` of each stream (resumed from
    /// a checkpoint); `durable`: that much is durable too.
    pub fn resume(received: BTreeMap<String, u64>, durable: bool) -> Self {
        Receiver {
            durable: if durable {
                received.clone()
            } else {
                BTreeMap::new()
            },
            received,
            ..Receiver::default()
        }
    }

    /// Number `seq` of stream `src` arrived. A stream never seen starts where it is.
    pub fn arrive(&mut self, src: &str, seq: u64) -> Arrival {
        let expected = *self.received.entry(src.to_string()).or_insert(seq);
        if seq < expected {
            self.duplicates.inc();
            return Arrival::Duplicate;
        }
        if seq > expected {
            let first = self.gap_seen.get(src) != Some(&expected);
            if first {
                self.missing.add(seq - expected);
                self.gap_seen.insert(src.to_string(), expected);
            }
            self.out_of_order.inc();
            return Arrival::Ahead { expected, first };
        }
        self.received.insert(src.to_string(), expected + 1);
        self.accepted.inc();
        Arrival::Next
    }

    /// Everything received so far is durable now (checkpointed, or nothing
    /// more durable is to be had).
    pub fn persisted(&mut self) {
        self.durable = self.received.clone();
    }

    /// The word for stream `src`.
    pub fn ack(&self, src: &str) -> Ack {
        let received = self.received.get(src).copied().unwrap_or(0);
        Ack {
            durable_next_seq: self.durable.get(src).copied().unwrap_or(0).min(received),
            received_next_seq: received,
        }
    }

    /// Per stream: the next `seq` to accept.
    pub fn received(&self) -> &BTreeMap<String, u64> {
        &self.received
    }

    /// Per stream: the next `seq` of what is durable.
    pub fn durable(&self) -> &BTreeMap<String, u64> {
        &self.durable
    }
}
