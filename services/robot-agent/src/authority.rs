//! [`Authority`]: the robot decides who may give it motion back.
//!
//! Stopping is always safe, so an E-stop engage is obeyed from anyone who can
//! reach the robot's E-stop key, and it latches. What gives motion authority
//! back — the release, a mode change — is taken only when it is sealed by an
//! operator key pinned in the robot's config, was issued after the newest
//! engage, and carries a nonce never seen before. Anything else is refused,
//! and the agent counts and acknowledges the refusal.
//!
//! "After the engage" is on the engage's own stamp, clamped to the robot's
//! clock when it arrived: a release the operator issued after pressing stop
//! frees the robot even when the stop reached it late, and an engage stamped
//! in the future cannot make every release look early. Nonces are kept for the
//! messages taken; when too many are kept, the oldest go and nothing issued at
//! or before them is taken again, so a replay stays refused with the memory
//! bounded. The latch (and that floor) survive a restart of the agent when it
//! has a state folder.

use std::collections::{BTreeSet, HashSet};
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use thiserror::Error;
use ward_proto::seal::{self, NONCE_BYTES};
use ward_proto::{PublicKey, SealError, Sealable};

/// Nonces kept of the sealed messages taken.
pub const MAX_NONCES: usize = 4096;

/// Why a message that gives motion back was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Refusal {
    #[error("{0}")]
    Seal(#[from] SealError),
    #[error("issued at {issued_at_s:.3} s, not after the E-stop engaged at {engaged_at_s:.3} s")]
    BeforeEngage { issued_at_s: f64, engaged_at_s: f64 },
    #[error("replayed: this seal's nonce was already used")]
    Replayed,
    #[error("issued at {issued_at_s:.3} s, at or before {floor_s:.3} s, older than the nonces remembered")]
    TooOld { issued_at_s: f64, floor_s: f64 },
}

/// What is kept across a restart of the agent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
struct Latch {
    engaged: bool,
    /// The newest engage, Ward clock s.
    engaged_at_s: Option<f64>,
    /// Nothing sealed issued at or before this is taken.
    floor_s: Option<f64>,
    /// The newest sealed message taken: after a restart, which forgets the
    /// nonces, the floor rises to it.
    #[serde(default)]
    taken_s: Option<f64>,
}

#[derive(Debug)]
pub struct Authority {
    trusted: Vec<PublicKey>,
    latch: Latch,
    /// Nonces of the sealed messages taken, by issue stamp (bits of the f64,
    /// which order like the stamps for the non-negative times the wire allows).
    by_stamp: BTreeSet<(u64, [u8; NONCE_BYTES])>,
    nonces: HashSet<[u8; NONCE_BYTES]>,
    store: Option<PathBuf>,
    /// Sealed messages refused since start.
    pub refused: u64,
}

impl Authority {
    /// Trusts `trusted`; keeps the latch in `store` (and starts from it) when given.
    pub fn new(trusted: Vec<PublicKey>, store: Option<PathBuf>) -> Self {
        let latch = store
            .as_deref()
            .and_then(|p| std::fs::read(p).ok())
            .and_then(|b| serde_json::from_slice::<Latch>(&b).ok())
            .map(|l: Latch| Latch {
                floor_s: match (l.floor_s, l.taken_s) {
                    (Some(f), Some(t)) => Some(f.max(t)),
                    (f, t) => f.or(t),
                },
                ..l
            })
            .unwrap_or_default();
        if latch.engaged {
            tracing::warn!(
                "E-stop latched before the restart: the robot stays stopped until a sealed release"
            );
        }
        if trusted.is_empty() {
            tracing::warn!("no operator key is pinned: an E-stop can be engaged but never released remotely, and the mode never changes");
        }
        Authority {
            trusted,
            latch,
            by_stamp: BTreeSet::new(),
            nonces: HashSet::new(),
            store,
            refused: 0,
        }
    }

    pub fn engaged(&self) -> bool {
        self.latch.engaged
    }

    /// An engage issued at `issued_at_s`, arrived when the robot's clock read `now_s`.
    pub fn engage(&mut self, issued_at_s: f64, now_s: f64) {
        let at = issued_at_s.min(now_s);
        self.latch.engaged = true;
        self.latch.engaged_at_s = Some(self.latch.engaged_at_s.map_or(at, |t| t.max(at)));
        self.save();
    }

    /// A release: frees the robot when sealed, fresh and issued after the engage.
    /// A valid release while not engaged changes nothing (and is not refused).
    pub fn release<T: Sealable>(&mut self, msg: &T, issued_at_s: f64) -> Result<(), Refusal> {
        let was = self.latch.engaged;
        // Saved with the nonce when the release is taken.
        self.latch.engaged = false;
        self.take(msg, issued_at_s)
            .inspect_err(|_| self.latch.engaged = was)
    }

    /// A message that hands motion authority over (a mode change).
    pub fn grant<T: Sealable>(&mut self, msg: &T, issued_at_s: f64) -> Result<(), Refusal> {
        self.take(msg, issued_at_s)
    }

    fn take<T: Sealable>(&mut self, msg: &T, issued_at_s: f64) -> Result<(), Refusal> {
        let r = self.check(msg, issued_at_s);
        match &r {
            Ok(()) => {
                self.latch.taken_s = Some(
                    self.latch
                        .taken_s
                        .map_or(issued_at_s, |t| t.max(issued_at_s)),
                );
                self.save();
            }
            // Logged, rate-limited, where the agent counts it.
            Err(_) => self.refused += 1,
        }
        r
    }

    fn check<T: Sealable>(&mut self, msg: &T, issued_at_s: f64) -> Result<(), Refusal> {
        let nonce = seal::verify(msg, &self.trusted)?;
        if let Some(engaged_at_s) = self.latch.engaged_at_s {
            if issued_at_s <= engaged_at_s {
                return Err(Refusal::BeforeEngage {
                    issued_at_s,
                    engaged_at_s,
                });
            }
        }
        if let Some(floor_s) = self.latch.floor_s {
            if issued_at_s <= floor_s {
                return Err(Refusal::TooOld {
                    issued_at_s,
                    floor_s,
                });
            }
        }
        if !self.nonces.insert(nonce) {
            return Err(Refusal::Replayed);
        }
        self.by_stamp
            .insert((issued_at_s.max(0.0).to_bits(), nonce));
        while self.by_stamp.len() > MAX_NONCES {
            if let Some((t, n)) = self.by_stamp.pop_first() {
                self.nonces.remove(&n);
                let t = f64::from_bits(t);
                self.latch.floor_s = Some(self.latch.floor_s.map_or(t, |f| f.max(t)));
            }
        }
        Ok(())
    }

    fn save(&self) {
        let Some(path) = &self.store else { return };
        let tmp = path.with_extension("tmp");
        let res = serde_json::to_vec(&self.latch)
            .map_err(std::io::Error::other)
            .and_then(|b| std::fs::write(&tmp, b))
            .and_then(|()| std::fs::rename(&tmp, path));
        if let Err(e) = res {
            tracing::error!(error = %e, path = %path.display(), "could not keep the E-stop latch: it holds until this agent restarts");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::{EStop, Id, SealKey};

    fn release(at: f64) -> EStop {
        EStop {
            robot: Id::new("r1").expect("id"),
            engaged: false,
            operator: "nurse".into(),
            issued_at_s: at,
            reason: String::new(),
            seal: None,
        }
    }

    fn sealed(k: &SealKey, at: f64, nonce: u8) -> EStop {
        let mut m = release(at);
        k.seal(&mut m, [nonce; NONCE_BYTES]);
        m
    }

    #[test]
    fn a_latched_stop_is_freed_only_by_a_fresh_sealed_release_issued_after_it() {
        let k = SealKey::from_secret([3; 32]);
        let rogue = SealKey::from_secret([4; 32]);
        let mut a = Authority::new(vec![k.public()], None);
        a.engage(100.0, 130.0);
        let unsigned = release(140.0);
        assert_eq!(
            a.release(&unsigned, 140.0),
            Err(Refusal::Seal(SealError::Unsigned))
        );
        let forged = sealed(&rogue, 140.0, 1);
        assert!(matches!(
            a.release(&forged, 140.0),
            Err(Refusal::Seal(SealError::UnknownKey(_)))
        ));
        // Sealed before the stop was pressed (captured earlier, say).
        let early = sealed(&k, 99.0, 2);
        assert!(matches!(
            a.release(&early, 99.0),
            Err(Refusal::BeforeEngage { .. })
        ));
        assert!(a.engaged());
        assert_eq!(a.refused, 3);
        // Issued after the press, even though the press reached the robot later.
        let good = sealed(&k, 110.0, 3);
        assert_eq!(a.release(&good, 110.0), Ok(()));
        assert!(!a.engaged());
        // A nurse's stop issued before that release but arriving after it:
        // the robot stops, and replaying the release does not free it.
        a.engage(105.0, 150.0);
        assert!(a.engaged());
        assert_eq!(a.release(&good, 110.0), Err(Refusal::Replayed));
        assert!(a.engaged());
        assert_eq!(a.release(&sealed(&k, 151.0, 4), 151.0), Ok(()));
    }

    #[test]
    fn an_engage_stamped_in_the_future_counts_from_its_arrival() {
        let k = SealKey::from_secret([3; 32]);
        let mut a = Authority::new(vec![k.public()], None);
        a.engage(1.0e9, 50.0);
        assert_eq!(a.release(&sealed(&k, 51.0, 1), 51.0), Ok(()));
    }

    #[test]
    fn nonces_are_bounded_and_old_seals_stay_refused() {
        let k = SealKey::from_secret([5; 32]);
        let mut a = Authority::new(vec![k.public()], None);
        let mut first = None;
        for i in 0..(MAX_NONCES + 10) {
            let mut m = release(1.0 + i as f64);
            let mut nonce = [0u8; NONCE_BYTES];
            nonce[..8].copy_from_slice(&(i as u64).to_le_bytes());
            k.seal(&mut m, nonce);
            assert_eq!(a.grant(&m, m.issued_at_s), Ok(()));
            first.get_or_insert(m);
        }
        assert_eq!((a.nonces.len(), a.by_stamp.len()), (MAX_NONCES, MAX_NONCES));
        let first = first.expect("one");
        assert!(matches!(
            a.grant(&first, first.issued_at_s),
            Err(Refusal::TooOld { .. })
        ));
    }

    #[test]
    fn the_latch_survives_a_restart() {
        let dir = std::env::temp_dir().join(format!("ward-latch-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("estop.json");
        let _ = std::fs::remove_file(&path);
        let k = SealKey::from_secret([6; 32]);
        let mut a = Authority::new(vec![k.public()], Some(path.clone()));
        a.engage(10.0, 10.0);
        drop(a);
        let mut b = Authority::new(vec![k.public()], Some(path.clone()));
        assert!(b.engaged());
        assert!(matches!(
            b.release(&sealed(&k, 9.0, 1), 9.0),
            Err(Refusal::BeforeEngage { .. })
        ));
        assert_eq!(b.release(&sealed(&k, 11.0, 2), 11.0), Ok(()));
        let c = Authority::new(vec![k.public()], Some(path));
        assert!(!c.engaged());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
