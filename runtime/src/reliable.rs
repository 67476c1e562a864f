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

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};

use crate::{Counter, Outbox};

/// A receiver's word on one stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ack {
    /// The receiver keeps everything below this past a restart: the sender may forget it.
    pub durable_next_seq: u64,
    /// The receiver holds everything below this: the sender resends from here.
    pub received_next_seq: u64,
}

/// Encodes a kept message again as another number (`None`: it no longer decodes).
pub type Renumber = Box<dyn Fn(u64, &[u8]) -> Option<Vec<u8>> + Send>;

/// How a [`Sender`] paces itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SenderLimits {
    /// Send again what the receiver lacks after this long without progress, s.
    pub resend_after_s: f64,
    /// Most messages kept waiting; beyond, the oldest is dropped, counted and logged.
    pub max_pending: usize,
}

pub struct Sender {
    limits: SenderLimits,
    spool: Option<PathBuf>,
    renumber: Renumber,
    /// `(seq, bytes as sent)`, oldest first.
    pending: VecDeque<(u64, Vec<u8>)>,
    next_seq: u64,
    /// The receiver's latest word, if any.
    acked: Option<Ack>,
    /// When `received_next_seq` last moved or we last (re)sent, s.
    last_progress_s: Option<f64>,
    pub produced: Counter,
    pub resent: Counter,
    pub dropped: Counter,
}

fn seq_file(dir: &Path, seq: u64) -> PathBuf {
    dir.join(format!("{seq:020}.cbor"))
}

impl Sender {
    /// A sender whose messages `renumber` can encode afresh. With a spool
    /// folder, messages a previous run left there are loaded (renumbered
    /// as themselves, e.g. to seal them with this run's key) and the
    /// numbering goes on after them.
    pub fn new(limits: SenderLimits, spool: Option<PathBuf>, renumber: Renumber) -> Self {
        let mut s = Sender {
            limits,
            spool,
            renumber,
            pending: VecDeque::new(),
            next_seq: 0,
            acked: None,
            last_progress_s: None,
            produced: Counter::default(),
            resent: Counter::default(),
            dropped: Counter::default(),
        };
        if let Some(dir) = s.spool.clone() {
            if let Err(e) = s.load_spool(&dir) {
                tracing::warn!(dir = %dir.display(), "stream spool not loaded: {e}");
            }
        }
        s
    }

    fn load_spool(&mut self, dir: &Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        let mut found = Vec::new();
        for e in std::fs::read_dir(dir)? {
            let p = e?.path();
            let seq = p
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_suffix(".cbor"))
                .and_then(|n| n.parse::<u64>().ok());
            if let Some(seq) = seq {
                found.push((seq, p));
            }
        }
        found.sort();
        for (seq, p) in found {
            match std::fs::read(&p) {
                Ok(bytes) => match (self.renumber)(seq, &bytes) {
                    Some(b) => self.pending.push_back((seq, b)),
                    None => {
                        tracing::warn!(path = %p.display(), "spooled message undecodable; dropped")
                    }
                },
                Err(e) => tracing::warn!(path = %p.display(), "spooled message unreadable: {e}"),
            }
        }
        let next = std::fs::read_to_string(dir.join("next_seq"))
            .ok()
            .and_then(|t| t.trim().parse::<u64>().ok())
            .unwrap_or(0);
        self.next_seq = next.max(self.pending.back().map_or(0, |m| m.0 + 1));
        if !self.pending.is_empty() || self.next_seq > 0 {
            tracing::info!(
                dir = %dir.display(),
                pending = self.pending.len(),
                next_seq = self.next_seq,
                "stream spool loaded"
            );
        }
        Ok(())
    }

    fn spool_write(&self, seq: u64, bytes: &[u8]) {
        let Some(dir) = &self.spool else { return };
        let write = || -> std::io::Result<()> {
            let f = seq_file(dir, seq);
            let tmp = f.with_extension("tmp");
            std::fs::write(&tmp, bytes)?;
            std::fs::rename(&tmp, &f)?;
            let ntmp = dir.join("next_seq.tmp");
            std::fs::write(&ntmp, (seq + 1).to_string())?;
            std::fs::rename(&ntmp, dir.join("next_seq"))
        };
        if let Err(e) = write() {
            tracing::warn!(dir = %dir.display(), seq, "stream spool write failed: {e}");
        }
    }

    fn spool_remove(&self, seq: u64) {
        if let Some(dir) = &self.spool {
            let _ = std::fs::remove_file(seq_file(dir, seq));
        }
    }

    /// The spool folder (the caller may keep its own files beside the messages).
    pub fn spool(&self) -> Option<&Path> {
        self.spool.as_deref()
    }

    /// Numbers the next message (`encode` makes its bytes for that number),
    /// keeps it and publishes it on `key`.
    pub fn send(
        &mut self,
        key: &str,
        t_s: f64,
        out: &mut Outbox,
        encode: impl FnOnce(u64) -> Vec<u8>,
    ) {
        let seq = self.next_seq;
        self.next_seq += 1;
        let bytes = encode(seq);
        self.spool_write(seq, &bytes);
        out.forward(key.to_string(), bytes.clone());
        self.pending.push_back((seq, bytes));
        self.produced.inc();
        while self.pending.len() > self.limits.max_pending {
            if let Some((s, _)) = self.pending.pop_front() {
                self.spool_remove(s);
                self.dropped.inc();
                tracing::warn!(seq = s, "stream outbox full: oldest message dropped");
            }
        }
        if self.last_progress_s.is_none() {
            self.last_progress_s = Some(t_s);
        }
    }

    /// Takes in the receiver's word: forgets what is durable there.
    pub fn on_ack(&mut self, ack: Ack) {
        if ack.received_next_seq > self.next_seq {
            // The receiver holds more of this stream than this process ever
            // numbered: an earlier run without a spool. Go on after it,
            // renumbering what waits, so the receiver takes it.
            let base = ack.received_next_seq;
            tracing::info!(
                from = self.next_seq,
                to = base,
                "stream numbering continues after the receiver's"
            );
            let old: Vec<_> = self.pending.drain(..).collect();
            self.next_seq = base;
            for (s, bytes) in old {
                self.spool_remove(s);
                if let Some(b) = (self.renumber)(self.next_seq, &bytes) {
                    self.spool_write(self.next_seq, &b);
                    self.pending.push_back((self.next_seq, b));
                    self.next_seq += 1;
                }
            }
            self.last_progress_s = None;
        }
        let moved = self
            .acked
            .is_none_or(|a| ack.received_next_seq > a.received_next_seq);
        self.acked = Some(ack);
        if moved {
            self.last_progress_s = None;
        }
        while let Some(&(s, _)) = self.pending.front() {
            if s >= ack.durable_next_seq {
                break;
            }
            self.pending.pop_front();
            self.spool_remove(s);
        }
    }

    /// Sends again, on `key`, what the receiver lacks if it stopped making
    /// progress; returns how many messages went again.
    pub fn resend_due(&mut self, key: &str, t_s: f64, out: &mut Outbox) -> u64 {
        let received = self.acked.map_or(0, |a| a.received_next_seq);
        if !self.pending.iter().any(|(s, _)| *s >= received) {
            self.last_progress_s = None;
            return 0;
        }
        let since = *self.last_progress_s.get_or_insert(t_s);
        if t_s - since < self.limits.resend_after_s {
            return 0;
        }
        let mut n = 0;
        for (_, bytes) in self.pending.iter().filter(|(s, _)| *s >= received) {
            out.forward(key.to_string(), bytes.clone());
            n += 1;
        }
        self.resent.add(n);
        self.last_progress_s = Some(t_s);
        tracing::info!(from = received, messages = n, "stream resent");
        n
    }

    /// Messages sent and not yet durable at the receiver.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// The receiver's latest word (none yet: zeros).
    pub fn acked(&self) -> Ack {
        self.acked.unwrap_or_default()
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TaskId;

    const KEY: &str = "ward/gh1/robot/r1/experience";

    fn limits() -> SenderLimits {
        SenderLimits {
            resend_after_s: 6.0,
            max_pending: 3,
        }
    }

    /// Messages are their number as text, so renumbering is visible.
    fn sender(spool: Option<PathBuf>) -> Sender {
        Sender::new(
            limits(),
            spool,
            Box::new(|seq, _| Some(seq.to_string().into_bytes())),
        )
    }

    fn outbox() -> Outbox {
        Outbox::new(&TaskId::new("robot-agent", "r1").expect("id"))
    }

    fn sent(out: &mut Outbox) -> Vec<String> {
        out.drain()
            .map(|o| String::from_utf8(o.payload).expect("text"))
            .collect()
    }

    fn send(s: &mut Sender, t_s: f64, out: &mut Outbox) {
        s.send(KEY, t_s, out, |seq| seq.to_string().into_bytes());
    }

    /// A sender and a receiver over a bus that loses what `lose` says: every
    /// message ends at the receiver exactly once and in order. (The first one
    /// arrives: a stream starts at the first number its receiver hears.)
    #[test]
    fn a_lossy_bus_delivers_each_message_once_in_order() {
        let mut s = Sender::new(
            SenderLimits {
                resend_after_s: 6.0,
                max_pending: 100,
            },
            None,
            Box::new(|seq, _| Some(seq.to_string().into_bytes())),
        );
        let mut r = Receiver::default();
        let mut out = outbox();
        let mut taken = Vec::new();
        // A third of all messages lost, at random (xorshift).
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut lose = |t: u64| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            t > 0 && rng % 3 == 0
        };
        for t in 0..200u64 {
            if t < 40 {
                send(&mut s, t as f64, &mut out);
            }
            s.resend_due(KEY, t as f64, &mut out);
            for m in out.drain() {
                if lose(t) {
                    continue;
                }
                let seq: u64 = String::from_utf8(m.payload)
                    .expect("text")
                    .parse()
                    .expect("n");
                if r.arrive("a", seq) == Arrival::Next {
                    taken.push(seq);
                }
                if t % 5 == 0 {
                    r.persisted();
                }
                s.on_ack(r.ack("a"));
            }
        }
        assert_eq!(taken, (0..40).collect::<Vec<_>>());
        assert!(s.resent.get() > 0, "losses were made good by resending");
        assert!(r.missing.get() > 0 && r.duplicates.get() + r.out_of_order.get() > 0);
    }

    #[test]
    fn keeps_until_durable_and_resends_what_the_receiver_lacks() {
        let mut s = sender(None);
        let mut out = outbox();
        for t in 0..3 {
            send(&mut s, t as f64, &mut out);
        }
        assert_eq!(sent(&mut out), ["0", "1", "2"]);
        s.on_ack(Ack {
            durable_next_seq: 1,
            received_next_seq: 2,
        });
        assert_eq!(s.pending(), 2);
        assert_eq!(
            s.resend_due(KEY, 4.0, &mut out),
            0,
            "not before resend_after_s"
        );
        assert_eq!(s.resend_due(KEY, 10.5, &mut out), 1);
        assert_eq!(sent(&mut out), ["2"], "from received_next_seq, same number");
        // A fourth and a fifth: the oldest waiting one is dropped and counted.
        send(&mut s, 11.0, &mut out);
        send(&mut s, 12.0, &mut out);
        assert_eq!((s.pending(), s.dropped.get()), (3, 1));
    }

    #[test]
    fn continues_after_the_receivers_numbering() {
        let mut s = sender(None);
        let mut out = outbox();
        send(&mut s, 0.0, &mut out);
        let _ = sent(&mut out);
        s.on_ack(Ack {
            durable_next_seq: 7,
            received_next_seq: 7,
        });
        assert_eq!(s.next_seq(), 8);
        s.resend_due(KEY, 1.0, &mut out);
        s.resend_due(KEY, 8.0, &mut out);
        assert_eq!(sent(&mut out), ["7"], "the waiting message renumbered");
    }

    #[test]
    fn the_spool_survives_a_restart() {
        let dir = std::env::temp_dir().join(format!("ward-reliable-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut out = outbox();
        {
            let mut s = sender(Some(dir.clone()));
            for t in 0..3 {
                send(&mut s, t as f64, &mut out);
            }
            s.on_ack(Ack {
                durable_next_seq: 1,
                received_next_seq: 1,
            });
        }
        let _ = sent(&mut out);
        let mut s = sender(Some(dir.clone()));
        assert_eq!((s.pending(), s.next_seq()), (2, 3));
        s.on_ack(Ack {
            durable_next_seq: 1,
            received_next_seq: 1,
        });
        s.resend_due(KEY, 0.0, &mut out);
        s.resend_due(KEY, 7.0, &mut out);
        assert_eq!(sent(&mut out), ["1", "2"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_receiver_takes_in_order_counts_gaps_once_and_acks_what_is_durable() {
        let mut r = Receiver::resume(BTreeMap::from([("a".to_string(), 5)]), true);
        assert_eq!(r.arrive("a", 4), Arrival::Duplicate);
        assert_eq!(r.arrive("a", 5), Arrival::Next);
        assert_eq!(
            r.arrive("a", 8),
            Arrival::Ahead {
                expected: 6,
                first: true
            }
        );
        assert_eq!(
            r.arrive("a", 9),
            Arrival::Ahead {
                expected: 6,
                first: false
            }
        );
        assert_eq!(
            r.arrive("b", 3),
            Arrival::Next,
            "a new stream starts where it is"
        );
        assert_eq!((r.missing.get(), r.out_of_order.get()), (2, 2));
        assert_eq!(
            r.ack("a"),
            Ack {
                durable_next_seq: 5,
                received_next_seq: 6
            }
        );
        r.persisted();
        assert_eq!(r.ack("a").durable_next_seq, 6);
        assert_eq!(r.ack("b").durable_next_seq, 4);
    }
}
