//! [`Sender`]: numbers, keeps (and spools) and resends one stream's messages
//! until the receiver acknowledges them as durable.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use super::Ack;
use crate::{Counter, Outbox};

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
