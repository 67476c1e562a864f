//! `cargo run --release -p ward-rl --example bench_learner -- [batch] [state_dim]`
//!
//! The learner's throughput on one thread (SPEC §8), each figure beside a
//! reference measured in the same run:
//! * DDPG updates/s at the given minibatch (default 256) with the paper's
//!   40/60 networks and the robot's observation size (default 17), and the
//!   same on the portable path (without the AVX-512 kernels);
//! * the floating-point work of one update, counted from the layer sizes, so
//!   updates/s × FLOP/update is the rate our update reaches;
//! * the machine's GEMM rate with the same library (nalgebra/matrixmultiply,
//!   f32, one thread) on a large square product and on the update's own shapes:
//!   how close the update is to what the hardware gives this code;
//! * the actor's `forward_one` (one robot control tick's inference), µs.
//!
//! `bench/sb3_compare.sh` runs this and Stable-Baselines3 back to back.

use std::time::Instant;

use nalgebra::DMatrix;
use ward_rl::{bench::bench_updates, DdpgConfig, Mlp};

/// Multiply-adds of one forward pass of an MLP with these widths, per sample.
fn macs(sizes: &[usize]) -> f64 {
    sizes.windows(2).map(|w| (w[0] * w[1]) as f64).sum()
}

fn gemm_gflops(m: usize, k: usize, n: usize, min_s: f64) -> f64 {
    let a = DMatrix::<f32>::from_fn(m, k, |i, j| ((i * 7 + j * 3) % 13) as f32 * 0.01);
    let b = DMatrix::<f32>::from_fn(k, n, |i, j| ((i * 5 + j * 11) % 17) as f32 * 0.01);
    let mut c = DMatrix::<f32>::zeros(m, n);
    c.gemm(1.0, &a, &b, 0.0);
    let t0 = Instant::now();
    let mut reps = 0u64;
    while t0.elapsed().as_secs_f64() < min_s {
        c.gemm(1.0, &a, &b, 0.0);
        reps += 1;
    }
    std::hint::black_box(&c);
    2.0 * (m * k * n) as f64 * reps as f64 / t0.elapsed().as_secs_f64() / 1e9
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let batch: usize = args.get(1).map_or(Ok(256), |s| s.parse())?;
    let state_dim: usize = args.get(2).map_or(Ok(17), |s| s.parse())?;
    let cfg = DdpgConfig::paper(state_dim, 1);
    let n = 4000;
    let ups = bench_updates(&cfg, batch, n)?;
    // The same updates on the portable path (matrixmultiply and baseline
    // loops), for what the AVX-512 kernels bring on this machine.
    ward_rl::simd::force_portable(true);
    let ups_portable = bench_updates(&cfg, batch, n / 2)?;
    ward_rl::simd::force_portable(false);

    // FLOPs of one DDPG update (eq. 4–7), counted as 2 per multiply-add:
    // critic: target actor + target critic forward, critic forward, backward
    // (weight and input gradients ≈ 2 forwards, less the first layer's input
    // gradient, which nobody needs); actor: actor forward, critic forward,
    // critic backward to the action (≈ 1 forward), actor backward (≈ 2, less
    // the first layer's input gradient).
    let a_sizes = [state_dim, 40, 40, 1];
    let c_sizes = [state_dim + 1, 60, 60, 1];
    let (fa, fc) = (macs(&a_sizes), macs(&c_sizes));
    let (a0, c0) = (macs(&a_sizes[..2]), macs(&c_sizes[..2]));
    let per_sample = fa + fc + fc + (2.0 * fc - c0) + fa + fc + fc + (2.0 * fa - a0);
    let flop = 2.0 * per_sample * batch as f64;
    let achieved = ups * flop / 1e9;

    let big = gemm_gflops(512, 512, 512, 1.0);
    let shaped = gemm_gflops(60, 60, batch, 0.5);

    let actor = {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
        Mlp::new(
            &a_sizes,
            &[
                ward_rl::Activation::Relu,
                ward_rl::Activation::Relu,
                ward_rl::Activation::Tanh,
            ],
            &mut rng,
        )?
    };
    let x: Vec<f32> = (0..state_dim).map(|i| i as f32 * 0.05).collect();
    let mut out = [0f32];
    let reps = 200_000;
    let t0 = Instant::now();
    for _ in 0..reps {
        actor.forward_one(std::hint::black_box(&x), &mut out)?;
        std::hint::black_box(&out);
    }
    let fwd_us = t0.elapsed().as_secs_f64() / reps as f64 * 1e6;

    println!("ward-rl learner, one thread, batch {batch}, actor {a_sizes:?}, critic {c_sizes:?}");
    println!("ddpg_updates_per_s {ups:.0}");
    println!(
        "portable_updates_per_s {ups_portable:.0} (avx512 kernels {}: {:.2}x)",
        if ward_rl::simd::enabled() {
            "on"
        } else {
            "not available"
        },
        ups / ups_portable
    );
    println!("flop_per_update {:.2} MFLOP", flop / 1e6);
    println!("update_gflops {achieved:.2}");
    println!("gemm_gflops_512 {big:.2}");
    println!("gemm_gflops_60x60x{batch} {shaped:.2}");
    println!(
        "update_vs_gemm {:.2} (of the large GEMM rate), {:.2} (of the update-shaped GEMM rate)",
        achieved / big,
        achieved / shaped
    );
    // Reference: the robot's 0.1 s control tick, which runs the actor at most once.
    println!(
        "actor_forward_one_us {fwd_us:.3} ({:.1e} of the 100 ms control tick)",
        fwd_us / 100_000.0
    );
    Ok(())
}
