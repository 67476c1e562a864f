//! Exactly-once delivery of a numbered stream over a bus that may lose,
//! repeat or reorder messages (SPEC §7): a [`Sender`] numbers every message,
//! keeps it (in memory, and in a spool folder when given one, so that a
//! restart keeps it too) until the receiver acknowledges it as durable, and
//! sends again from where the receiver stopped when it stops making
//! progress; a [`Receiver`] takes each stream strictly in order, counts what
//! it skips and repeats, and says per stream how far it has received and how
//! far that is durable (kept by the receiver past a restart).
//!
//! The message bytes are the caller's: the sender only needs them encoded
//! once per number (and again, renumbered, when the receiver already holds
//! more of the stream than this sender ever numbered).
//!
//! Spool layout: one file `<seq, 20 digits>.cbor` per message as sent,
//! written to `.tmp` and renamed (never torn), removed once durable at the
//! receiver, and `next_seq`, the number after the last one ever sent.

mod receiver;
mod sender;
#[cfg(test)]
mod tests;

pub use receiver::{Arrival, Receiver};
pub use sender::{Renumber, Sender, SenderLimits};

/// A receiver's word on one stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ack {
    /// The receiver keeps everything below this past a restart: the sender may forget it.
    pub durable_next_seq: u64,
    /// The receiver holds everything below this: the sender resends from here.
    pub received_next_seq: u64,
}
