//! DDPG (TD3 flags on, `DdpgConfig::pendulum()`) must solve Gymnasium Pendulum-v1:
//! mean deterministic return ≥ −200 over 50 evaluation episodes after ≤ 20,000 env steps,
//! one update per step after the warm-up. `--nocapture` prints the learning curve.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use ward_rl::{Ddpg, DdpgConfig, Pendulum, ReplayBuffer, Transition};

#[test]
fn ddpg_learns_pendulum() {
    let t0 = Instant::now();
    let cfg = DdpgConfig {
        seed: 1,
        ..DdpgConfig::pendulum()
    };
    let max_torque = 2.0; // normalised action 1 ≙ 2 N·m
    let mut agent = Ddpg::new(cfg.clone()).expect("config");
    let mut replay = ReplayBuffer::new(3, 1, cfg.replay_capacity, cfg.seed).expect("replay");
    let mut env = Pendulum::default();
    let mut env_rng = ChaCha8Rng::seed_from_u64(cfg.seed + 100);
    let mut obs = env.reset(&mut env_rng);
    let (mut ep_ret, mut returns, mut a) = (0.0f64, Vec::new(), [0.0f32]);
    let mut last_stats = None;
    for step in 1..=20_000usize {
        if step <= cfg.learning_starts {
            agent.random_action(&mut a);
        } else {
            agent.explore(&obs, &mut a).expect("explore");
        }
        let s = env.step((a[0] * max_torque) as f64);
        // Truncation is not a terminal: keep bootstrapping (done = terminated only).
        replay
            .push(Transition {
                s: &obs,
                a: &a,
                r: s.reward as f32,
                s2: &s.obs,
                done: s.terminated,
            })
            .expect("push");
        ep_ret += s.reward;
        obs = s.obs;
        if s.terminated || s.truncated {
            returns.push(ep_ret);
            ep_ret = 0.0;
            obs = env.reset(&mut env_rng);
        }
        if step > cfg.learning_starts {
            last_stats = Some(agent.update(&mut replay).expect("update"));
        }
        if step % 1000 == 0 {
            let recent = &returns[returns.len().saturating_sub(5)..];
            let mean = recent.iter().sum::<f64>() / recent.len().max(1) as f64;
            println!("steps {step:>6}  mean return (last 5 episodes) {mean:>9.1}  {last_stats:?}  {:.1}s", t0.elapsed().as_secs_f64());
        }
    }
    let mut eval_rng = ChaCha8Rng::seed_from_u64(999);
    let mut total = 0.0;
    for _ in 0..50 {
        let mut o = env.reset(&mut eval_rng);
        loop {
            agent.act(&o, &mut a).expect("act");
            let s = env.step((a[0] * max_torque) as f64);
            total += s.reward;
            o = s.obs;
            if s.truncated {
                break;
            }
        }
    }
    let mean = total / 50.0;
    println!(
        "evaluation: mean deterministic return over 50 episodes {mean:.1} ({:.1}s total)",
        t0.elapsed().as_secs_f64()
    );
    assert!(mean >= -200.0, "mean evaluation return {mean:.1} < -200");
}

/// `cargo test -p ward-rl --release -- --ignored bench --nocapture`
#[test]
#[ignore]
fn bench_updates_per_second() {
    for (name, cfg) in [
        ("paper 40/60", DdpgConfig::paper(3, 1)),
        ("pendulum TD3 40/60", DdpgConfig::pendulum()),
    ] {
        for batch in [64, 256] {
            let ups = ward_rl::bench::bench_updates(&cfg, batch, 3000).expect("bench");
            println!("bench {name}: batch {batch}: {ups:.0} updates/s");
        }
    }
    // Robot tick: actor forward_one of the paper's actor (state 12).
    let d = Ddpg::new(DdpgConfig::paper(12, 1)).expect("cfg");
    let (x, mut out) = ([0.1f32; 12], [0.0f32]);
    let n = 1_000_000;
    let t = Instant::now();
    for _ in 0..n {
        d.act(std::hint::black_box(&x), &mut out).expect("act");
    }
    println!(
        "bench forward_one (12-40-40-1): {:.3} µs",
        t.elapsed().as_secs_f64() * 1e6 / n as f64
    );
}
