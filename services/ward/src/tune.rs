//! The reproducible SPID tuning procedure (SPEC §3: "tuned by a documented,
//! reproducible procedure, never hand-weakened").
//!
//! Grid search on the scenario's *training* seeds — 1001..=1000+N, disjoint
//! from the evaluation seeds 1..=15 — at the evaluation's 30 s delay, over a
//! common scale of the proportional and integral gains of every segment and
//! the feed-forward gain. The objective is the evaluation's own metric
//! against the operator's intent, weighted for signal over noise: mean
//! |v − v_ref| (cm/s) + 0.05 · n_error. Most of SPID's error against the
//! operator comes from the operator deviating from the plan (people, doors,
//! dwell times), which no gain can change; the mean |diff| moves smoothly
//! with tracking quality while n_error jumps by ±5 between seeds, so the mean
//! leads and n_error only tips close calls. `ward tune-spid` reruns the
//! search and writes the winning gains as TOML.

use std::sync::Arc;
use ward_robot_agent::spid::{PidGains, SpidGains};

use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::DelayProfile;

use crate::eval::{self, EvalConfig};

pub const KP_SCALES: [f64; 4] = [0.5, 1.0, 1.5, 2.5];
pub const KI_SCALES: [f64; 4] = [0.25, 0.5, 1.0, 2.0];
pub const FF_GAINS: [f64; 3] = [0.9, 1.0, 1.1];

#[derive(Debug, Clone, serde::Serialize)]
pub struct Candidate {
    pub kp_scale: f64,
    pub ki_scale: f64,
    pub ff_gain: f64,
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub objective: f64,
}

fn scaled(base: &SpidGains, kp: f64, ki: f64, ff: f64) -> SpidGains {
    let s = |g: PidGains| PidGains {
        kp: g.kp * kp,
        ki: g.ki * ki,
        ..g
    };
    SpidGains {
        start: s(base.start),
        cruise: s(base.cruise),
        decel: s(base.decel),
        low: s(base.low),
        ff_gain: ff,
        ..base.clone()
    }
}

/// Runs the grid; returns every candidate (best first) and the best gains.
pub fn tune(
    world: &Arc<WorldScenario>,
    seeds: usize,
    duration_s: f64,
    threads: usize,
    base: &SpidGains,
) -> anyhow::Result<(Vec<Candidate>, SpidGains)> {
    let mut out = Vec::new();
    for &kp in &KP_SCALES {
        for &ki in &KI_SCALES {
            for &ff in &FF_GAINS {
                let gains = scaled(base, kp, ki, ff);
                let r = eval::run(&EvalConfig {
                    world: world.clone(),
                    trials: seeds,
                    first_seed: 1001,
                    delay: DelayProfile::constant(30.0),
                    controllers: vec![ward_proto::ControllerKind::Spid],
                    duration_s,
                    threads,
                    progress: false,
                    spid: gains,
                    trace_dir: None,
                    train: None,
                    train_seeds: Vec::new(),
                    replay_study: false,
                    noise_study: Vec::new(),
                    plots_dir: None,
                    policy: None,
                    operator: Default::default(),
                    separation: false,
                    robots: None,
                })?;
                let c = r
                    .controllers
                    .get("spid")
                    .ok_or_else(|| anyhow::anyhow!("no spid result"))?;
                let cand = Candidate {
                    kp_scale: kp,
                    ki_scale: ki,
                    ff_gain: ff,
                    n_error: c.n_error,
                    mean_abs_diff: c.mean_abs_diff,
                    objective: c.mean_abs_diff + 0.05 * c.n_error,
                };
                eprintln!(
                    "kp x{kp:<4} ki x{ki:<4} ff {ff:<4} -> n_error {:.2} mean {:.3} objective {:.3}",
                    cand.n_error, cand.mean_abs_diff, cand.objective
                );
                out.push(cand);
            }
        }
    }
    out.sort_by(|a, b| a.objective.total_cmp(&b.objective));
    let best = out
        .first()
        .map(|c| scaled(base, c.kp_scale, c.ki_scale, c.ff_gain))
        .ok_or_else(|| anyhow::anyhow!("empty grid"))?;
    Ok((out, best))
}
