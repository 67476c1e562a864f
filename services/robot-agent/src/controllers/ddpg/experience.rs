//! [`ExperienceOutbox`]: the robot's side of the experience stream, an
//! exactly-once [`ward_runtime::reliable`] stream: every batch is sealed for
//! its number and kept (in memory, and in a spool folder when configured, so
//! a restart of the agent keeps it too) until the learner acknowledges it as
//! durable (`ExperienceAck::durable_next_seq`: in its checkpoint), and sent
//! again from the learner's `received_next_seq` when that stops short. The
//! learner takes batches strictly in order and ignores duplicates, so a
//! batch is neither lost nor trained on twice (SPEC §7).
//!
//! Beside the stream's numbered files the spool keeps `open.cbor`, the batch
//! still being filled, rewritten at each RL step so a killed agent loses no
//! step (a restart sends it as it was), and `episode`, the episode being
//! driven, so a restarted agent numbers its experience after it (the learner
//! keys steps by episode and index and takes an old key for a duplicate).

use std::path::PathBuf;

use ward_proto::{encode, experience_bound, ExperienceAck, ExperienceBatch, SealKey};
use ward_runtime::reliable::{Ack, Sender, SenderLimits};
use ward_runtime::{Counter, Outbox};

/// Send again what the learner has not received after this long without progress, s.
pub const RESEND_AFTER_S: f64 = 6.0;
/// Most batches kept waiting (at one per 5 s: about 5.7 h); beyond, the oldest
/// is dropped, counted and logged.
pub const MAX_PENDING: usize = 4096;

pub struct ExperienceOutbox {
    src: String,
    /// The robot's key: every batch is sealed, tied to its stream and number.
    key: Option<SealKey>,
    stream: Sender,
    last_log_s: f64,
}

impl ExperienceOutbox {
    /// `src` is the envelope source of the stream (`robot-agent/<robot>`).
    /// With a spool folder, batches left by a previous run are loaded (sealed
    /// again with this run's key: it may have been rotated) and the
    /// numbering goes on after them.
    pub fn new(src: String, spool: Option<PathBuf>, key: Option<SealKey>) -> Self {
        let renumber = {
            let (src, key) = (src.clone(), key.clone());
            Box::new(move |seq: u64, bytes: &[u8]| reencode(&src, seq, bytes, key.as_ref()))
        };
        let limits = SenderLimits {
            resend_after_s: RESEND_AFTER_S,
            max_pending: MAX_PENDING,
        };
        ExperienceOutbox {
            stream: Sender::new(limits, spool, renumber),
            src,
            key,
            last_log_s: f64::NEG_INFINITY,
        }
    }

    /// Batches sent and not yet acknowledged.
    pub fn pending_len(&self) -> usize {
        self.stream.pending()
    }

    /// Numbers, seals, keeps and publishes one batch.
    pub fn push(&mut self, key: &str, t_s: f64, batch: &ExperienceBatch, out: &mut Outbox) {
        let (src, seal) = (&self.src, self.key.as_ref());
        self.stream.send(key, t_s, out, |seq| {
            sealed(src, seq, t_s, batch.clone(), seal)
        });
        // Its steps are in the numbered file now.
        if let Some(dir) = self.stream.spool() {
            let _ = std::fs::remove_file(dir.join("open.cbor"));
        }
    }

    /// Takes in the learner's ack of this stream.
    pub fn on_ack(&mut self, ack: &ExperienceAck) {
        if ack.src == self.src {
            self.stream.on_ack(Ack {
                durable_next_seq: ack.durable_next_seq,
                received_next_seq: ack.received_next_seq,
            });
        }
    }

    /// Sends again what the learner has not received, if it stopped making progress.
    pub fn resend_due(&mut self, key: &str, t_s: f64, out: &mut Outbox) {
        if t_s - self.last_log_s >= 30.0 {
            self.last_log_s = t_s;
            let acked = self.stream.acked();
            tracing::info!(
                target: "ward::experience",
                produced = self.produced().get(),
                next_seq = self.stream.next_seq(),
                pending = self.stream.pending(),
                durable_next_seq = acked.durable_next_seq,
                received_next_seq = acked.received_next_seq,
                resent = self.stream.resent.get(),
                dropped = self.stream.dropped.get(),
                "robot experience out"
            );
        }
        self.stream.resend_due(key, t_s, out);
    }

    /// Batches numbered and sent (first time).
    pub fn produced(&self) -> &Counter {
        &self.stream.produced
    }

    /// Batches dropped because the outbox was full.
    pub fn dropped(&self) -> &Counter {
        &self.stream.dropped
    }

    /// Writes the batch still being filled (no-op without a spool).
    pub fn keep_open(&self, batch: &ExperienceBatch) {
        let Some(dir) = self.stream.spool() else {
            return;
        };
        let write = || -> std::io::Result<()> {
            let mut bytes = Vec::new();
            ciborium::into_writer(batch, &mut bytes).map_err(std::io::Error::other)?;
            let tmp = dir.join("open.tmp");
            std::fs::write(&tmp, bytes)?;
            std::fs::rename(&tmp, dir.join("open.cbor"))
        };
        if let Err(e) = write() {
            tracing::warn!(dir = %dir.display(), "experience open batch not kept: {e}");
        }
    }

    /// The open batch left by a killed run, taken off the spool (sent by the
    /// caller as it was: numbered like any batch, so still never lost).
    pub fn take_open(&mut self) -> Option<ExperienceBatch> {
        let dir = self.stream.spool()?;
        let path = dir.join("open.cbor");
        let bytes = std::fs::read(&path).ok()?;
        let _ = std::fs::remove_file(&path);
        match ciborium::from_reader::<ExperienceBatch, _>(bytes.as_slice()) {
            Ok(b) if !b.steps.is_empty() || !b.commands.is_empty() => Some(b),
            Ok(_) => None,
            Err(e) => {
                tracing::warn!(path = %path.display(), "experience open batch unreadable: {e}");
                None
            }
        }
    }

    /// The episode a (re)started agent drives: the one after the last it
    /// recorded (0 without a spool or on a first start); recorded at once.
    pub fn resume_episode(&mut self) -> u64 {
        let Some(dir) = self.stream.spool() else {
            return 0;
        };
        let ep = std::fs::read_to_string(dir.join("episode"))
            .ok()
            .and_then(|t| t.trim().parse::<u64>().ok())
            .map_or(0, |e| e + 1);
        self.note_episode(ep);
        ep
    }

    /// Records the episode being driven (no-op without a spool).
    pub fn note_episode(&self, episode: u64) {
        let Some(dir) = self.stream.spool() else {
            return;
        };
        let write = || -> std::io::Result<()> {
            std::fs::create_dir_all(dir)?;
            let tmp = dir.join("episode.tmp");
            std::fs::write(&tmp, episode.to_string())?;
            std::fs::rename(&tmp, dir.join("episode"))
        };
        if let Err(e) = write() {
            tracing::warn!(dir = %dir.display(), "experience episode not recorded: {e}");
        }
    }

    pub fn pending(&self) -> usize {
        self.stream.pending()
    }

    pub fn next_seq(&self) -> u64 {
        self.stream.next_seq()
    }
}

/// The envelope of `batch` as number `seq` of stream `src`, sealed with `key`.
fn sealed(
    src: &str,
    seq: u64,
    t_s: f64,
    mut batch: ExperienceBatch,
    key: Option<&SealKey>,
) -> Vec<u8> {
    match key {
        Some(k) => k.seal_bound(&mut batch, rand::random(), &experience_bound(src, seq)),
        None => batch.seal = None,
    }
    encode(src, seq, t_s, &batch)
}

/// A kept envelope renumbered as `seq` (and sealed again for that number).
fn reencode(src: &str, seq: u64, bytes: &[u8], key: Option<&SealKey>) -> Option<Vec<u8>> {
    #[derive(serde::Deserialize)]
    struct Env {
        stamp_s: f64,
        body: ExperienceBatch,
    }
    let e: Env = ciborium::from_reader(bytes).ok()?;
    Some(sealed(src, seq, e.stamp_s, e.body, key))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::{decode, Id};
    use ward_runtime::TaskId;

    const KEY: &str = "ward/gh1/robot/r1/experience";

    fn batch(episode: u64) -> ExperienceBatch {
        ExperienceBatch {
            robot: Id::new("r1").expect("id"),
            obs_layout: String::new(),
            episode,
            steps: Vec::new(),
            commands: Vec::new(),
            seal: None,
        }
    }

    fn ack(durable: u64, received: u64) -> ExperienceAck {
        ExperienceAck {
            robot: Id::new("r1").expect("id"),
            src: "robot-agent/r1".into(),
            durable_next_seq: durable,
            received_next_seq: received,
        }
    }

    fn sent(out: &mut Outbox) -> Vec<(u64, u64)> {
        out.drain()
            .map(|o| {
                let e = decode::<ExperienceBatch>(KEY, &o.payload).expect("decodes");
                (e.seq, e.body.episode)
            })
            .collect()
    }

    fn outbox() -> Outbox {
        Outbox::new(&TaskId::new("robot-agent", "r1").expect("id"))
    }

    #[test]
    fn keeps_until_durable_and_resends_what_the_learner_lacks() {
        let mut o = ExperienceOutbox::new("robot-agent/r1".into(), None, None);
        let mut out = outbox();
        for e in 0..4 {
            o.push(KEY, e as f64, &batch(e), &mut out);
        }
        assert_eq!(sent(&mut out), vec![(0, 0), (1, 1), (2, 2), (3, 3)]);
        // The learner got 0 and 1 (1 not yet durable), then a partition ate 2 and 3.
        o.on_ack(&ack(1, 2));
        assert_eq!(o.pending(), 3);
        o.resend_due(KEY, 4.0, &mut out);
        assert!(sent(&mut out).is_empty(), "no resend before RESEND_AFTER_S");
        o.resend_due(KEY, 4.0 + RESEND_AFTER_S + 0.1, &mut out);
        assert_eq!(
            sent(&mut out),
            vec![(2, 2), (3, 3)],
            "resends from received_next_seq, same seq"
        );
        o.on_ack(&ack(4, 4));
        assert_eq!(o.pending(), 0);
        o.resend_due(KEY, 100.0, &mut out);
        assert!(sent(&mut out).is_empty(), "nothing left to resend");
        assert_eq!(o.dropped().get(), 0);
    }

    #[test]
    fn batches_are_sealed_for_their_number_and_again_when_renumbered() {
        let k = SealKey::from_secret([12; 32]);
        let trusted = [k.public()];
        let mut o = ExperienceOutbox::new("robot-agent/r1".into(), None, Some(k));
        let mut out = outbox();
        o.push(KEY, 0.0, &batch(5), &mut out);
        let first = out.drain().next().expect("sent");
        let env = decode::<ExperienceBatch>(KEY, &first.payload).expect("batch");
        let at = |seq| experience_bound("robot-agent/r1", seq);
        assert!(ward_proto::seal::verify_bound(&env.body, &trusted, &at(0)).is_ok());
        assert!(ward_proto::seal::verify_bound(&env.body, &trusted, &at(7)).is_err());
        o.on_ack(&ack(7, 7));
        o.resend_due(KEY, 1.0, &mut out);
        o.resend_due(KEY, 2.0 + RESEND_AFTER_S, &mut out);
        let again = out.drain().next().expect("resent");
        let env = decode::<ExperienceBatch>(KEY, &again.payload).expect("batch");
        assert_eq!(env.seq, 7);
        assert!(ward_proto::seal::verify_bound(&env.body, &trusted, &at(7)).is_ok());
    }

    #[test]
    fn continues_after_the_learners_numbering() {
        // A restarted agent without a spool starts at 0; the learner already holds 0..7.
        let mut o = ExperienceOutbox::new("robot-agent/r1".into(), None, None);
        let mut out = outbox();
        o.push(KEY, 0.0, &batch(5), &mut out);
        let _ = sent(&mut out);
        o.on_ack(&ack(7, 7));
        assert_eq!(o.next_seq(), 8);
        o.resend_due(KEY, 1.0, &mut out);
        o.resend_due(KEY, 2.0 + RESEND_AFTER_S, &mut out);
        assert_eq!(
            sent(&mut out),
            vec![(7, 5)],
            "the waiting batch renumbered after the learner's"
        );
    }

    #[test]
    fn spool_survives_a_restart() {
        let dir = std::env::temp_dir().join(format!("ward-spool-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut out = outbox();
        {
            let mut o = ExperienceOutbox::new("robot-agent/r1".into(), Some(dir.clone()), None);
            for e in 0..3 {
                o.push(KEY, e as f64, &batch(e), &mut out);
            }
            o.on_ack(&ack(1, 1));
        }
        let _ = sent(&mut out);
        let mut o = ExperienceOutbox::new("robot-agent/r1".into(), Some(dir.clone()), None);
        assert_eq!(o.pending(), 2, "batches 1 and 2 were not durable");
        assert_eq!(o.next_seq(), 3, "numbering goes on");
        o.on_ack(&ack(1, 1));
        o.resend_due(KEY, 0.0, &mut out);
        o.resend_due(KEY, RESEND_AFTER_S + 1.0, &mut out);
        assert_eq!(sent(&mut out), vec![(1, 1), (2, 2)]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn open_batch_and_episode_survive_a_kill() {
        let dir = std::env::temp_dir().join(format!("ward-open-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut out = outbox();
        let mut open = batch(0);
        open.steps.push(ward_proto::ExperienceStep {
            index: 7,
            t_s: 3.5,
            state: vec![0.5; 3],
            action: vec![0.1],
            v_mps: 0.8,
            done: false,
        });
        {
            let mut o = ExperienceOutbox::new("robot-agent/r1".into(), Some(dir.clone()), None);
            assert_eq!(o.resume_episode(), 0, "first start");
            o.note_episode(2);
            o.keep_open(&open);
            // Killed here: nothing else written.
        }
        let mut o = ExperienceOutbox::new("robot-agent/r1".into(), Some(dir.clone()), None);
        assert_eq!(
            o.resume_episode(),
            3,
            "a new episode after the one being driven"
        );
        let got = o.take_open().expect("the open batch is back");
        assert_eq!(got, open);
        assert!(o.take_open().is_none(), "taken once");
        // Sent as a numbered batch, after which no open batch is left.
        o.keep_open(&open);
        o.push(KEY, 4.0, &got, &mut out);
        assert_eq!(sent(&mut out), vec![(0, 0)]);
        assert!(
            o.take_open().is_none(),
            "a pushed batch clears the open one"
        );
        let mut o = ExperienceOutbox::new("robot-agent/r1".into(), Some(dir.clone()), None);
        assert_eq!(o.resume_episode(), 4);
        assert_eq!(o.pending(), 1, "the numbered batch waits for the learner");
        // Without a spool: always episode 0, nothing kept.
        let mut n = ExperienceOutbox::new("robot-agent/r1".into(), None, None);
        n.keep_open(&open);
        assert_eq!((n.resume_episode(), n.take_open()), (0, None));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
