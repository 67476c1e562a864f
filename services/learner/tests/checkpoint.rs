mod common;
use common::{small_cfg, synth};
use std::path::PathBuf;
use ward_learner::checkpoint::{from_bytes, seed_bytes, to_bytes, FORMAT_VERSION, HEADER_LEN};
use ward_learner::{load, save, save_with, CheckpointError, SaveOptions, Trainer};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ward-learner-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn trained(n_rounds: u64) -> Trainer {
    let mut c = small_cfg();
    c.ddpg.twin_critics = true; // exercise both critics and targets
    c.ddpg.target_smoothing = true;
    c.ddpg.policy_delay = 2;
    let mut t = Trainer::new(c).unwrap();
    for i in 0..n_rounds {
        t.ingest(&synth(30, i));
        t.train(25);
        t.due_policy();
    }
    t
}

fn all_params(t: &Trainer) -> Vec<Vec<u32>> {
    let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
    let mut out = vec![bits(t.policy().params)];
    out.extend(t.ddpg().critics().iter().map(|c| bits(c.params_flat())));
    out
}

#[test]
fn round_trip_resumes_bitwise() {
    let mut orig = trained(5);
    assert!(orig.total_updates() > 0 && orig.version() > 0);
    let path = tmp("roundtrip.ckpt");
    save(&orig, &path).unwrap();
    assert!(!PathBuf::from(format!("{}.tmp", path.display())).exists());
    let mut loaded = load(&path).unwrap();
    assert_eq!(all_params(&loaded), all_params(&orig));
    assert_eq!(
        (
            loaded.version(),
            loaded.total_updates(),
            loaded.pending_updates()
        ),
        (orig.version(), orig.total_updates(), orig.pending_updates())
    );
    assert_eq!(
        loaded.ddpg().sigma().to_bits(),
        orig.ddpg().sigma().to_bits()
    );
    assert_eq!(loaded.replay().len(), orig.replay().len());
    assert_eq!(loaded.episode_stats(), orig.episode_stats());
    // Same inputs afterwards → identical nets, versions and stats, bit for bit.
    for i in 100..106 {
        let data = synth(30, i);
        assert_eq!(orig.ingest(&data), loaded.ingest(&data));
        let (a, b) = (orig.train(25), loaded.train(25));
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!(orig.due_policy(), loaded.due_policy());
    }
    assert_eq!(all_params(&loaded), all_params(&orig));
    assert_eq!(loaded.policy(), orig.policy());
    // Overwriting an existing checkpoint works (rename over).
    save(&loaded, &path).unwrap();
    assert_eq!(all_params(&load(&path).unwrap()), all_params(&loaded));
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_seed_keeps_the_networks_and_forgets_the_streams_and_the_buffer() {
    let mut t = trained(3);
    t.streams.insert("robot-agent/r1".into(), 17);
    let seed = from_bytes(&seed_bytes(&t).unwrap()).unwrap();
    assert_eq!(all_params(&seed), all_params(&t));
    assert_eq!(seed.version(), t.version());
    assert!(seed.streams.is_empty(), "a new robot's stream starts at 0");
    assert_eq!(seed.replay().len(), 0);
    assert!(seed.episode_stats().is_empty());
    // Started from it, a learner collects its warm-up again before it updates
    // (its buffer is empty), then trains on and publishes above the seed's versions.
    let mut cfg = small_cfg();
    cfg.warmup_transitions = 40;
    cfg.publish_every_updates = 5;
    let mut s = seed;
    s.adopt_settings(&cfg).unwrap();
    s.warm_up_again();
    s.ingest(&synth(40, 99));
    assert_eq!(s.train(100).updates, 0, "updated inside the warm-up");
    s.ingest(&synth(20, 100));
    assert!(s.train(100).updates > 0);
    let v = s.due_policy().expect("a new version").version;
    assert!(
        v > t.version(),
        "version {v} not above the seed's {}",
        t.version()
    );
    // A seed for another observation is refused, by width or by layout name.
    let other = ward_learner::LearnerConfig::paper(common::LAYOUT, 5, 1);
    assert!(s.adopt_settings(&other).is_err());
    let mut renamed = common::small_cfg();
    renamed.obs_layout = "test-obs-v2".into();
    let e = s
        .adopt_settings(&renamed)
        .expect_err("another layout of the same width");
    assert!(e.to_string().contains("test-obs-v2"), "{e}");
}

#[test]
fn without_replay_is_smaller_and_loads() {
    let t = trained(3);
    let full = to_bytes(&t, &SaveOptions::default()).unwrap();
    let lite = to_bytes(
        &t,
        &SaveOptions {
            include_replay: false,
        },
    )
    .unwrap();
    assert!(lite.len() < full.len());
    let path = tmp("lite.ckpt");
    save_with(
        &t,
        &path,
        &SaveOptions {
            include_replay: false,
        },
    )
    .unwrap();
    let l = load(&path).unwrap();
    assert_eq!(l.replay().len(), 0);
    assert_eq!(l.replay().capacity(), t.replay().capacity());
    assert_eq!(all_params(&l), all_params(&t));
    assert_eq!(l.version(), t.version());
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn corrupt_checkpoints_are_typed_errors() {
    let t = trained(2);
    let good = to_bytes(&t, &SaveOptions::default()).unwrap();
    from_bytes(&good).unwrap();
    // Truncation anywhere.
    for cut in [
        0,
        5,
        8,
        30,
        HEADER_LEN - 1,
        HEADER_LEN,
        HEADER_LEN + 10,
        good.len() / 2,
        good.len() - 1,
    ] {
        let e = from_bytes(&good[..cut]).err().unwrap();
        assert!(
            matches!(e, CheckpointError::Truncated { .. }),
            "cut {cut}: {e:?}"
        );
    }
    // A flipped byte in the payload, in the checksum, in the length or flags.
    for pos in [
        HEADER_LEN,
        HEADER_LEN + 100,
        good.len() / 2,
        good.len() - 1,
        30,
        12,
    ] {
        let mut b = good.clone();
        b[pos] ^= 0x40;
        assert!(
            matches!(from_bytes(&b), Err(CheckpointError::Checksum)),
            "pos {pos}"
        );
    }
    let mut b = good.clone();
    b[16] ^= 1; // payload length off by one
    assert!(matches!(
        from_bytes(&b),
        Err(CheckpointError::Truncated { .. } | CheckpointError::TrailingBytes { .. })
    ));
    // Wrong version, bad magic, trailing garbage.
    let mut b = good.clone();
    b[8..12].copy_from_slice(&1u32.to_le_bytes());
    assert!(matches!(
        from_bytes(&b),
        Err(CheckpointError::UnsupportedVersion {
            found: 1,
            supported: FORMAT_VERSION
        })
    ));
    // A checkpoint from before the observation layout was named: refused, saying why.
    let mut b = good.clone();
    b[8..12].copy_from_slice(&2u32.to_le_bytes());
    let e = from_bytes(&b).err().expect("format 2 is refused");
    assert!(
        e.to_string().contains("observation layout"),
        "says why a format-2 checkpoint cannot be used: {e}"
    );
    let mut b = good.clone();
    b[0] = b'X';
    assert!(matches!(from_bytes(&b), Err(CheckpointError::BadMagic)));
    assert!(matches!(
        from_bytes(b"not a checkpoint at all, clearly; long enough to have a header..."),
        Err(CheckpointError::BadMagic)
    ));
    let mut b = good.clone();
    b.extend_from_slice(b"junk");
    assert!(matches!(
        from_bytes(&b),
        Err(CheckpointError::TrailingBytes { extra: 4 })
    ));
    // A correctly framed and checksummed payload that is not a learner state.
    let garbage = vec![0xA5u8; 64];
    let mut b = good[..24].to_vec();
    b[16..24].copy_from_slice(&(garbage.len() as u64).to_le_bytes());
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(&b[..24]);
    h.update(&garbage);
    b.extend_from_slice(&h.finalize());
    b.extend_from_slice(&garbage);
    assert!(matches!(from_bytes(&b), Err(CheckpointError::Decode(_))));
    // Files: missing file is Io, a corrupt file on disk is the same typed error.
    assert!(matches!(
        load(tmp("does-not-exist.ckpt")),
        Err(CheckpointError::Io(_))
    ));
    let path = tmp("corrupt.ckpt");
    std::fs::write(&path, &good[..good.len() - 3]).unwrap();
    assert!(matches!(
        load(&path),
        Err(CheckpointError::Truncated { .. })
    ));
    std::fs::remove_file(&path).unwrap();
}
