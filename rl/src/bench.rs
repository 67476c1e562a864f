//! Throughput helper for the CLI benchmark (SPEC §8): DDPG updates per second.
//!
//! Fills a replay buffer with random transitions, warms the update up (so the workspace is
//! allocated), then times `n` updates on the calling thread.

use crate::ddpg::{Ddpg, DdpgConfig};
use crate::replay::{ReplayBuffer, Transition};
use crate::RlError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// DDPG updates/s of `cfg` at minibatch size `batch`, timed over `n` updates.
pub fn bench_updates(cfg: &DdpgConfig, batch: usize, n: usize) -> Result<f64, RlError> {
    let mut cfg = cfg.clone();
    cfg.batch_size = batch;
    let mut d = Ddpg::new(cfg.clone())?;
    let cap = 20_000;
    let mut rb = ReplayBuffer::new(cfg.state_dim, cfg.action_dim, cap, cfg.seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xbe_c4);
    let mut s = vec![0.0f32; cfg.state_dim];
    let mut a = vec![0.0f32; cfg.action_dim];
    let mut s2 = vec![0.0f32; cfg.state_dim];
    for _ in 0..cap {
        s.iter_mut()
            .chain(a.iter_mut())
            .chain(s2.iter_mut())
            .for_each(|x| *x = rng.random_range(-1.0..1.0));
        rb.push(Transition {
            s: &s,
            a: &a,
            r: rng.random_range(-1.0..0.0),
            s2: &s2,
            done: false,
        })?;
    }
    for _ in 0..20 {
        d.update(&mut rb)?;
    }
    let t0 = Instant::now();
    for _ in 0..n {
        d.update(&mut rb)?;
    }
    Ok(n as f64 / t0.elapsed().as_secs_f64())
}
