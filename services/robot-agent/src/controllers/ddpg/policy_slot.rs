//! [`PolicySlot`]: the robot's policy, the one in use and one waiting to be
//! swapped in between control ticks. A policy from the bus must carry the seal
//! of a learner key the robot pins and a version newer than, but not
//! implausibly far ahead of, the one it has; every policy is checked
//! (observation layout, version, shape, finite, checksum) before it may drive
//! (SPEC §7), and the last good one is kept on disk, beside the version the
//! stall guard benched, so a restarted agent goes on with it. A policy the
//! robot starts with (shipped, or its own store) is local, not from the bus,
//! and needs no seal.

use std::path::PathBuf;

use ward_proto::{PolicyUpdate, PublicKey, SealError};
use ward_rl::{Mlp, PolicyError, PolicyWeights};

use super::observation::{ACTION_DIM, OBS_LAYOUT, STATE_DIM};

/// Why a received policy was not taken.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PolicyRejected {
    #[error("{}", layout_mismatch(got))]
    Layout { got: String },
    #[error("invalid weights: {0}")]
    Invalid(#[from] PolicyError),
    #[error("network maps {got_in} → {got_out}, this robot needs {STATE_DIM} → {ACTION_DIM}")]
    Shape { got_in: usize, got_out: usize },
    #[error("version {got} is not newer than the one in use ({have})")]
    Old { got: u64, have: u64 },
    #[error("version {got} is implausibly far ahead of the one in use ({have}; at most {MAX_VERSION_AHEAD} ahead)")]
    FarAhead { got: u64, have: u64 },
    #[error("not from a trusted learner: {0}")]
    Seal(SealError),
}

/// How far ahead of the robot's version a policy from the bus may be: a
/// version beyond it (`u64::MAX`, say) would block every later update. At the
/// learner's default pace (a policy every 200 updates) this is 2·10⁸ updates.
pub const MAX_VERSION_AHEAD: u64 = 1_000_000;

fn layout_mismatch(got: &str) -> String {
    if got.is_empty() {
        format!("the weights name no observation layout (written before layouts were named); this robot reads `{OBS_LAYOUT}`: train the policy again")
    } else {
        format!("the weights were trained on observation layout `{got}`; this robot reads `{OBS_LAYOUT}`")
    }
}

/// Refuses weights for an observation layout other than this robot's, before anything else
/// is looked at: a network of the right width would read another layout without complaint.
fn check_layout(got: &str) -> Result<(), PolicyRejected> {
    if got == OBS_LAYOUT {
        Ok(())
    } else {
        Err(PolicyRejected::Layout { got: got.into() })
    }
}

/// The robot's policy: the one in use, and one waiting to be swapped in
/// between control ticks.
#[derive(Debug, Default)]
pub struct PolicySlot {
    active: Option<(u64, Mlp)>,
    pending: Option<(u64, Mlp, PolicyWeights)>,
    /// Where the last good policy is kept across restarts.
    pub store: Option<PathBuf>,
    /// The learner keys whose seal a policy from the bus must carry; none: the
    /// robot takes no policy from the bus.
    pub learners: Vec<PublicKey>,
    pub swaps: u64,
    pub rejected: u64,
}

impl PolicySlot {
    pub fn new(store: Option<PathBuf>) -> Self {
        let mut slot = PolicySlot {
            store,
            ..PolicySlot::default()
        };
        slot.load_stored();
        slot
    }

    fn load_stored(&mut self) {
        let Some(path) = &self.store else { return };
        let Ok(text) = std::fs::read(path) else {
            return;
        };
        match serde_json::from_slice::<PolicyWeights>(&text)
            .map_err(|e| e.to_string())
            .and_then(|w| {
                check_layout(&w.obs_layout)
                    .map(|_| w)
                    .map_err(|e| e.to_string())
            })
            .and_then(|w| w.validate().map(|_| w).map_err(|e| e.to_string()))
            .and_then(|w| {
                w.to_mlp()
                    .map(|m| (w.version, m))
                    .map_err(|e| e.to_string())
            }) {
            Ok((v, m)) if m.input_dim() == STATE_DIM && m.output_dim() == ACTION_DIM => {
                tracing::info!(version = v, path = %path.display(), "loaded last good policy");
                self.active = Some((v, m));
            }
            Ok(_) => {
                tracing::warn!(path = %path.display(), "stored policy has the wrong shape; ignored")
            }
            Err(e) => tracing::warn!(path = %path.display(), "stored policy unusable: {e}"),
        }
    }

    pub fn version(&self) -> Option<u64> {
        self.active.as_ref().map(|(v, _)| *v)
    }

    fn benched_file(&self) -> Option<PathBuf> {
        self.store.as_ref().map(|p| p.with_extension("benched"))
    }

    /// Remembers beside the stored policy that `version` was benched (a
    /// restarted agent must not drive it again).
    pub fn remember_benched(&self, version: u64) {
        let Some(path) = self.benched_file() else {
            return;
        };
        let tmp = path.with_extension("benched.tmp");
        let res =
            std::fs::write(&tmp, version.to_string()).and_then(|()| std::fs::rename(&tmp, &path));
        if let Err(e) = res {
            tracing::warn!(path = %path.display(), "benched policy version not kept: {e}");
        }
    }

    /// The version a previous run benched, if any.
    pub fn benched(&self) -> Option<u64> {
        let text = std::fs::read_to_string(self.benched_file()?).ok()?;
        text.trim().parse().ok()
    }

    /// Version validated and waiting for the next tick's swap, if any.
    pub fn pending_version(&self) -> Option<u64> {
        self.pending.as_ref().map(|p| p.0)
    }

    pub fn actor(&self) -> Option<&Mlp> {
        self.active.as_ref().map(|(_, m)| m)
    }

    /// Checks a policy from the bus: sealed by a pinned learner, not too far
    /// ahead, then as [`PolicySlot::offer`].
    pub fn offer_received(&mut self, u: &PolicyUpdate) -> Result<u64, PolicyRejected> {
        let have = self.newest();
        let res = ward_proto::seal::verify(u, &self.learners)
            .map_err(PolicyRejected::Seal)
            .and_then(
                |_| match u.version > have.saturating_add(MAX_VERSION_AHEAD) {
                    true => Err(PolicyRejected::FarAhead {
                        got: u.version,
                        have,
                    }),
                    false => Ok(()),
                },
            );
        match res {
            Ok(()) => self.offer(u),
            Err(e) => {
                self.rejected += 1;
                Err(e)
            }
        }
    }

    /// The newest version held, pending or in use (0: none).
    fn newest(&self) -> u64 {
        self.pending
            .as_ref()
            .map(|p| p.0)
            .or(self.version())
            .unwrap_or(0)
    }

    /// Checks a policy (one the robot starts with, or one [`PolicySlot::offer_received`]
    /// let through); a good one waits for [`PolicySlot::swap`].
    pub fn offer(&mut self, u: &PolicyUpdate) -> Result<u64, PolicyRejected> {
        let res = (|| {
            check_layout(&u.obs_layout)?;
            let w = PolicyWeights::from_update(u)?;
            let m = w.to_mlp()?;
            if m.input_dim() != STATE_DIM || m.output_dim() != ACTION_DIM {
                return Err(PolicyRejected::Shape {
                    got_in: m.input_dim(),
                    got_out: m.output_dim(),
                });
            }
            let have = self.newest();
            if w.version <= have {
                return Err(PolicyRejected::Old {
                    got: w.version,
                    have,
                });
            }
            Ok((w.version, m, w))
        })();
        match res {
            Ok((v, m, w)) => {
                // Kept on disk now, on receipt, not at the swap: the fsync takes
                // milliseconds and the swap runs inside a control tick.
                if let Some(path) = &self.store {
                    if let Err(e) = store_atomically(path, &w) {
                        tracing::warn!(path = %path.display(), "could not keep policy on disk: {e}");
                    }
                }
                self.pending = Some((v, m, w));
                Ok(v)
            }
            Err(e) => {
                self.rejected += 1;
                Err(e)
            }
        }
    }

    /// Called between control ticks: puts a pending policy in use (a move, no I/O).
    pub fn swap(&mut self) -> Option<u64> {
        let (v, m, _) = self.pending.take()?;
        self.active = Some((v, m));
        self.swaps += 1;
        Some(v)
    }
}

fn store_atomically(path: &std::path::Path, w: &PolicyWeights) -> std::io::Result<()> {
    use std::io::Write;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(&serde_json::to_vec(w).map_err(std::io::Error::other)?)?;
    f.sync_all()?;
    std::fs::rename(tmp, path)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use ward_proto::TrainingStats;
    use ward_rl::Activation;

    /// A checksummed policy update of the given layer sizes.
    pub(crate) fn update(version: u64, sizes: &[usize]) -> PolicyUpdate {
        update_for(OBS_LAYOUT, version, sizes)
    }

    /// A checksummed policy update for the observation layout `layout`.
    pub(crate) fn update_for(layout: &str, version: u64, sizes: &[usize]) -> PolicyUpdate {
        let mut rng = ChaCha8Rng::seed_from_u64(version);
        let acts: Vec<Activation> = (1..sizes.len())
            .map(|i| {
                if i + 1 == sizes.len() {
                    Activation::Tanh
                } else {
                    Activation::Relu
                }
            })
            .collect();
        let mlp = Mlp::new(sizes, &acts, &mut rng).expect("net");
        PolicyWeights::from_mlp(version, layout, &mlp).to_update(TrainingStats::default())
    }

    #[test]
    fn a_policy_from_the_bus_needs_a_pinned_learner_seal_and_a_plausible_version() {
        let learner = ward_proto::SealKey::from_secret([21; 32]);
        let rogue = ward_proto::SealKey::from_secret([22; 32]);
        let sizes = [STATE_DIM, 40, 40, ACTION_DIM];
        let sealed = |k: &ward_proto::SealKey, v: u64| {
            let mut u = update(v, &sizes);
            k.seal(&mut u, [v as u8; 16]);
            u
        };
        let mut slot = PolicySlot {
            learners: vec![learner.public()],
            ..PolicySlot::default()
        };
        let unsealed = update(1, &sizes);
        assert!(matches!(
            slot.offer_received(&unsealed),
            Err(PolicyRejected::Seal(SealError::Unsigned))
        ));
        assert!(matches!(
            slot.offer_received(&sealed(&rogue, 1)),
            Err(PolicyRejected::Seal(SealError::UnknownKey(_)))
        ));
        // Sealed, then changed (here its stats; weights alike).
        let mut altered = sealed(&learner, 1);
        altered.stats.avg_q = 1.0;
        assert!(matches!(
            slot.offer_received(&altered),
            Err(PolicyRejected::Seal(SealError::Forged))
        ));
        assert_eq!(slot.offer_received(&sealed(&learner, 5)), Ok(5));
        assert_eq!(slot.swap(), Some(5));
        // Older, and far ahead (u64::MAX would block every later update), refused.
        assert!(matches!(
            slot.offer_received(&sealed(&learner, 4)),
            Err(PolicyRejected::Old { .. })
        ));
        let mut max = update(6, &sizes);
        max.version = u64::MAX;
        learner.seal(&mut max, [0; 16]);
        assert!(matches!(
            slot.offer_received(&max),
            Err(PolicyRejected::FarAhead { .. })
        ));
        assert_eq!(slot.version(), Some(5), "the last good policy stays");
        assert_eq!(slot.offer_received(&sealed(&learner, 6)), Ok(6));
        assert_eq!(slot.rejected, 5);
        // With no learner pinned, nothing from the bus is taken.
        let mut closed = PolicySlot::default();
        assert!(closed.offer_received(&sealed(&learner, 1)).is_err());
    }

    #[test]
    fn only_valid_newer_policies_are_swapped_in_and_kept_on_disk() {
        let dir = std::env::temp_dir().join(format!("ward-policy-test-{}", std::process::id()));
        let store = dir.join("policy.json");
        let _ = std::fs::remove_file(&store);
        let mut slot = PolicySlot::new(Some(store.clone()));
        assert_eq!(
            slot.version(),
            None,
            "no policy: the robot falls back to SPID"
        );
        let good = update(1, &[STATE_DIM, 40, 40, ACTION_DIM]);
        assert_eq!(slot.offer(&good), Ok(1));
        assert_eq!(
            slot.version(),
            None,
            "not in use before the swap between ticks"
        );
        assert_eq!(slot.swap(), Some(1));
        assert_eq!(slot.version(), Some(1));

        let mut tampered = update(2, &[STATE_DIM, 40, 40, ACTION_DIM]);
        tampered.params[0] += 0.5;
        assert!(matches!(
            slot.offer(&tampered),
            Err(PolicyRejected::Invalid(PolicyError::Checksum))
        ));
        assert!(matches!(
            slot.offer(&update(3, &[8, 40, 1])),
            Err(PolicyRejected::Shape { .. })
        ));
        assert!(matches!(
            slot.offer(&update(1, &[STATE_DIM, 40, 40, ACTION_DIM])),
            Err(PolicyRejected::Old { .. })
        ));
        let other = slot.offer(&update_for(
            "ward-obs-v0",
            4,
            &[STATE_DIM, 40, 40, ACTION_DIM],
        ));
        assert!(
            matches!(&other, Err(PolicyRejected::Layout { got }) if got == "ward-obs-v0"),
            "same width, another layout: {other:?}"
        );
        let unnamed = slot
            .offer(&update_for("", 5, &[STATE_DIM, 40, 40, ACTION_DIM]))
            .expect_err("a policy naming no layout");
        assert!(
            unnamed.to_string().contains("train the policy again"),
            "{unnamed}"
        );
        // The first layout's policies (13 inputs, no operator) are refused by name.
        let v1 = slot.offer(&update_for("ward-obs-v1", 6, &[13, 40, 40, ACTION_DIM]));
        assert!(
            matches!(&v1, Err(PolicyRejected::Layout { got }) if got == "ward-obs-v1"),
            "{v1:?}"
        );
        assert_eq!(slot.swap(), None);
        assert_eq!(
            slot.version(),
            Some(1),
            "rejections leave the good policy in use"
        );
        assert_eq!(slot.rejected, 6);

        // After a restart the last good policy is back.
        let again = PolicySlot::new(Some(store.clone()));
        assert_eq!(again.version(), Some(1));

        // A file kept by a robot of another layout is not driven after a restart.
        let mut kept: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&store).expect("kept")).expect("json");
        kept.as_object_mut().expect("object").remove("obs_layout");
        std::fs::write(&store, serde_json::to_vec(&kept).expect("json")).expect("write");
        assert_eq!(
            PolicySlot::new(Some(store.clone())).version(),
            None,
            "an unnamed layout on disk is refused, not misread"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
