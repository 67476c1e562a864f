#![allow(dead_code)]
use ward_learner::{LearnerConfig, Ready};

/// The observation layout the tests' learners train on.
pub const LAYOUT: &str = "test-obs-v1";

/// Small, fast learner config.
pub fn small_cfg() -> LearnerConfig {
    let mut c = LearnerConfig::paper(LAYOUT, 3, 1);
    c.ddpg.batch_size = 16;
    c.ddpg.seed = 42;
    c.ddpg.updates_per_transition = 1.0;
    c.replay_capacity = 2_000;
    c.warmup_transitions = 32;
    c.publish_every_updates = 10;
    c
}

/// Deterministic synthetic transitions (xorshift), episodes of 50 steps.
pub fn synth(n: usize, seed: u64) -> Vec<Ready> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        ((x >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    (0..n)
        .map(|i| {
            let s = vec![rnd(), rnd(), rnd()];
            let a = vec![rnd()];
            let s2 = vec![rnd(), rnd(), rnd()];
            let v = (s[0] + 1.0) * 50.0; // 0..100 cm/s
            Ready {
                robot: "r1".into(),
                episode: (i / 50) as u64,
                index: (i % 50) as u64,
                t_s: i as f64 * 0.5,
                r: -(a[0] - 0.3).abs(),
                s,
                a,
                s2,
                done: i % 50 == 49,
                v_cmps: v,
                err_cmps: 0.0,
            }
        })
        .collect()
}
