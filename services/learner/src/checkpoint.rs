//! Learner checkpoints: everything needed to resume training bit-for-bit.
//!
//! Contents: the [`LearnerConfig`], the whole [`ward_rl::Ddpg`] (actor, critic(s), their
//! targets, Adam moments and step counts, exploration σ, env-step and update counters, RNG
//! state — `ward-rl`'s serde form), the experience stream positions (next `seq` per robot
//! stream, so batches are neither lost nor trained on twice across a restart), the replay buffer with its sampling RNG (optional:
//! [`SaveOptions::include_replay`]; without it the resumed learner starts from an empty
//! buffer, so it is no longer an exact resume), the trainer's counters (update credit,
//! publication version, ingest stats) and the per-episode statistics. The reward joiner's
//! pending steps are not saved: robots re-stream, and steps lost at a restart are counted
//! there.
//!
//! File layout (little-endian), [`FORMAT_VERSION`] 3 (2 predates the observation layout's
//! name in `LearnerConfig`, 1 the shared exploration state and the replay ratio in
//! `DdpgConfig`; both are refused, with what to do):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0  | 8  | magic `WARDLCKP` |
//! | 8  | 4  | format version (u32) |
//! | 12 | 4  | flags (u32; bit 0: replay included) |
//! | 16 | 8  | payload length (u64) |
//! | 24 | 32 | SHA-256 of bytes 0..24 followed by the payload |
//! | 56 | n  | payload: CBOR (ciborium) of the state |
//!
//! Saving is atomic: write `<path>.tmp`, fsync it, rename over `<path>`, fsync the
//! directory. A crash leaves either the old or the new checkpoint, never a torn one.
//! Loading never panics: every defect is a [`CheckpointError`].

use crate::trainer::{EpisodeAcc, IngestStats, LearnerConfig, Trainer};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::{Path, PathBuf};
use ward_rl::{Ddpg, ReplayBuffer};

pub const MAGIC: [u8; 8] = *b"WARDLCKP";
pub const FORMAT_VERSION: u32 = 3;
pub const HEADER_LEN: usize = 56;
const FLAG_REPLAY: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint I/O: {0}")]
    Io(#[from] std::io::Error),
    #[error("not a Ward learner checkpoint (bad magic)")]
    BadMagic,
    #[error("checkpoint format version {found}, this build reads {supported}{}", older_hint(*found, *supported))]
    UnsupportedVersion { found: u32, supported: u32 },
    #[error("checkpoint truncated: need {expected} bytes, have {got}")]
    Truncated { expected: u64, got: u64 },
    #[error("checkpoint has {extra} bytes after its payload")]
    TrailingBytes { extra: u64 },
    #[error("checkpoint checksum mismatch")]
    Checksum,
    #[error("checkpoint payload does not decode: {0}")]
    Decode(String),
    #[error("checkpoint encoding failed: {0}")]
    Encode(String),
    #[error("checkpoint is inconsistent: {0}")]
    Inconsistent(String),
}

fn older_hint(found: u32, supported: u32) -> &'static str {
    if found < supported {
        " (written before the observation layout was named, so which input its networks read is unknown: start the learner without it)"
    } else {
        ""
    }
}

/// What to put in a checkpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SaveOptions {
    /// Include the replay buffer (large: capacity × (2·state + action + 2) floats).
    pub include_replay: bool,
}

impl Default for SaveOptions {
    fn default() -> Self {
        Self {
            include_replay: true,
        }
    }
}

#[derive(Serialize)]
struct StateRef<'a> {
    cfg: &'a LearnerConfig,
    ddpg: &'a Ddpg,
    replay: Option<&'a ReplayBuffer>,
    ingest: IngestStats,
    credit: f64,
    total_updates: u64,
    updates_since_publish: u64,
    version: u64,
    episodes: Vec<(&'a str, u64, EpisodeAcc)>,
    episode_seq: u64,
    streams: Vec<(&'a str, u64)>,
}

#[derive(Deserialize)]
struct StateOwned {
    cfg: LearnerConfig,
    ddpg: Ddpg,
    replay: Option<ReplayBuffer>,
    ingest: IngestStats,
    credit: f64,
    total_updates: u64,
    updates_since_publish: u64,
    version: u64,
    episodes: Vec<(String, u64, EpisodeAcc)>,
    episode_seq: u64,
    /// Absent in checkpoints written before experience acks existed.
    #[serde(default)]
    streams: Vec<(String, u64)>,
}

fn digest(header: &[u8], payload: &[u8]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(header);
    h.update(payload);
    h.finalize().into()
}

/// Encode a trainer as checkpoint bytes (layout in the module doc).
pub fn to_bytes(t: &Trainer, opts: &SaveOptions) -> Result<Vec<u8>, CheckpointError> {
    encode(t, opts.include_replay, true)
}

/// A *seed*: a checkpoint of what was learnt (config, networks, counters,
/// publication version) without the replay buffer, the experience stream
/// positions or the per-episode table. A learner started from it trains on
/// from those networks for robots it has never heard from; its next
/// policy's version is above every one the seed's run published.
pub fn seed_bytes(t: &Trainer) -> Result<Vec<u8>, CheckpointError> {
    encode(t, false, false)
}

fn encode(t: &Trainer, include_replay: bool, history: bool) -> Result<Vec<u8>, CheckpointError> {
    let state = StateRef {
        cfg: &t.cfg,
        ddpg: &t.ddpg,
        replay: include_replay.then_some(&t.replay),
        ingest: t.ingest,
        credit: t.credit,
        total_updates: t.total_updates,
        updates_since_publish: t.updates_since_publish,
        version: t.version,
        episodes: t
            .episodes
            .iter()
            .filter(|_| history)
            .map(|((r, e), a)| (r.as_str(), *e, *a))
            .collect(),
        episode_seq: t.episode_seq,
        streams: t
            .streams
            .iter()
            .filter(|_| history)
            .map(|(s, n)| (s.as_str(), *n))
            .collect(),
    };
    let mut payload = Vec::new();
    ciborium::into_writer(&state, &mut payload)
        .map_err(|e| CheckpointError::Encode(e.to_string()))?;
    let flags = if include_replay { FLAG_REPLAY } else { 0 };
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    let sum = digest(&out[..24], &payload);
    out.extend_from_slice(&sum);
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Decode checkpoint bytes, checking magic, version, length, checksum and consistency.
pub fn from_bytes(b: &[u8]) -> Result<Trainer, CheckpointError> {
    if b.len() < HEADER_LEN {
        if b.len() >= 8 && b[..8] != MAGIC {
            return Err(CheckpointError::BadMagic);
        }
        return Err(CheckpointError::Truncated {
            expected: HEADER_LEN as u64,
            got: b.len() as u64,
        });
    }
    if b[..8] != MAGIC {
        return Err(CheckpointError::BadMagic);
    }
    let u32_at = |o: usize| u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(CheckpointError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let flags = u32_at(12);
    let mut len8 = [0u8; 8];
    len8.copy_from_slice(&b[16..24]);
    let payload_len = u64::from_le_bytes(len8);
    let have = (b.len() - HEADER_LEN) as u64;
    if have < payload_len {
        return Err(CheckpointError::Truncated {
            expected: HEADER_LEN as u64 + payload_len,
            got: b.len() as u64,
        });
    }
    if have > payload_len {
        return Err(CheckpointError::TrailingBytes {
            extra: have - payload_len,
        });
    }
    let payload = &b[HEADER_LEN..];
    if digest(&b[..24], payload)[..] != b[24..56] {
        return Err(CheckpointError::Checksum);
    }
    let st: StateOwned =
        ciborium::from_reader(payload).map_err(|e| CheckpointError::Decode(e.to_string()))?;
    if (flags & FLAG_REPLAY != 0) != st.replay.is_some() {
        return Err(CheckpointError::Inconsistent(
            "replay flag does not match payload".into(),
        ));
    }
    check_consistent(&st)?;
    let replay = match st.replay {
        Some(r) => r,
        None => Trainer::fresh_replay(&st.cfg)
            .map_err(|e| CheckpointError::Inconsistent(e.to_string()))?,
    };
    let mut t = Trainer::from_parts(st.cfg, st.ddpg, replay);
    t.ingest = st.ingest;
    t.credit = st.credit;
    t.total_updates = st.total_updates;
    t.updates_since_publish = st.updates_since_publish;
    t.version = st.version;
    t.episodes = st
        .episodes
        .into_iter()
        .map(|(r, e, a)| ((r, e), a))
        .collect();
    t.episode_seq = st.episode_seq;
    t.streams = st.streams.into_iter().collect();
    Ok(t)
}

fn check_consistent(st: &StateOwned) -> Result<(), CheckpointError> {
    let bad = |m: String| Err(CheckpointError::Inconsistent(m));
    let c = &st.cfg.ddpg;
    if st.ddpg.cfg != *c {
        return bad("DDPG config differs from learner config".into());
    }
    let a = st.ddpg.actor();
    if a.input_dim() != c.state_dim || a.output_dim() != c.action_dim {
        return bad(format!(
            "actor is {}→{}, config {}→{}",
            a.input_dim(),
            a.output_dim(),
            c.state_dim,
            c.action_dim
        ));
    }
    let n_critics = if c.twin_critics { 2 } else { 1 };
    if st.ddpg.critics().len() != n_critics
        || st
            .ddpg
            .critics()
            .iter()
            .any(|q| q.input_dim() != c.state_dim + c.action_dim || q.output_dim() != 1)
    {
        return bad("critic shapes do not match the config".into());
    }
    if let Some(r) = &st.replay {
        if r.state_dim() != c.state_dim
            || r.action_dim() != c.action_dim
            || r.capacity() != st.cfg.replay_capacity
        {
            return bad("replay buffer shape does not match the config".into());
        }
    }
    if !st.credit.is_finite() || st.credit < 0.0 {
        return bad(format!("update credit {}", st.credit));
    }
    Ok(())
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".tmp");
    PathBuf::from(s)
}

/// Save with the default options (replay included).
pub fn save(t: &Trainer, path: impl AsRef<Path>) -> Result<(), CheckpointError> {
    save_with(t, path, &SaveOptions::default())
}

/// Atomic save: `<path>.tmp`, fsync, rename, fsync of the directory.
pub fn save_with(
    t: &Trainer,
    path: impl AsRef<Path>,
    opts: &SaveOptions,
) -> Result<(), CheckpointError> {
    let path = path.as_ref();
    let bytes = to_bytes(t, opts)?;
    let tmp = tmp_path(path);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // Persist the rename itself (best effort: not every platform can open a directory).
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        CheckpointError::Io(e)
    })?;
    tracing::info!(path = %path.display(), bytes = bytes.len(), replay = opts.include_replay, "learner checkpoint saved");
    Ok(())
}

/// Load and verify a checkpoint (never panics on bad input).
pub fn load(path: impl AsRef<Path>) -> Result<Trainer, CheckpointError> {
    let bytes = std::fs::read(path.as_ref())?;
    from_bytes(&bytes)
}
