//! Online DDPG training in the loop (SPEC §4): the learner and the
//! robot agent on the in-process bus, exactly the tasks of a deployment, the
//! robot exploring around the actor while the learner trains from its
//! experience and streams weights back. An *episode* is one leg of the
//! mission (A → B or B → A, ~95 m, then the dwell), the paper's unit of
//! training progress (Fig. 5–6).
//!
//! What comes out, per episode: the learner's average reward and average
//! Q(s, a) (Fig. 5, 6) and the §5 indices of the robot's driving in that
//! episode, from which [`episodes_to_converge`] reads when training settled.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use ward_learner::LearnerConfig;
use ward_proto::{ControllerKind, PolicyUpdate};
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::{DelayProfile, ScenarioId};

use crate::metrics::episode_metrics;
use crate::trial::Trial;

/// The learner for the robot's observation, the one set of hyperparameters: the
/// paper's preset ([`ward_rl::DdpgConfig::paper`]) with twin critics, TD3's clipped
/// double Q (Fujimoto et al. 2018), ours and not the paper's. The critic must tell
/// gains 1 % apart; one critic's overestimation leaves the policy at a constant
/// offset from the operator in the cruise (BENCHMARKS.md gives the comparison).
pub fn learner_config() -> LearnerConfig {
    let mut lc = LearnerConfig::paper(
        ward_robot_agent::ddpg::OBS_LAYOUT,
        ward_robot_agent::ddpg::STATE_DIM,
        ward_robot_agent::ddpg::ACTION_DIM,
    );
    lc.ddpg.twin_critics = true;
    lc
}

/// The delays one policy is trained on to serve them all (`ward_sim::netem`
/// syntax): each constant delay of the sweep in turn for 5 min, with jitter
/// and a 2 min outage; 60 episodes (~2 h) go round it about twice.
pub const TRAIN_DELAY_MIX: &str = "cycle:300:0:0.5:1:2:5:10:20:30:60,jitter:0.3,outage:3300:120";

/// The world seed of a single training run (evaluation seeds are 1–15, tuning 1001–1006).
pub const TRAIN_SEED: u64 = 2001;
/// The training worlds a learned controller is reported over: a single world
/// is not a result (training outcomes move with the world trained in).
pub const TRAIN_SEEDS: [u64; 3] = [2001, 2002, 2003];

#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// The world trained in.
    pub world: Arc<WorldScenario>,
    /// Training episodes (mission legs).
    pub episodes: u32,
    pub seed: u64,
    pub delay: DelayProfile,
    pub spid: ward_robot_agent::spid::SpidGains,
    /// The learner and its hyperparameters. `learner.ddpg.noise` is the robot's
    /// exploration too (σ₀, ξ per RL step, σ_min); `learner.weighting` the replay's
    /// (Table 2: `Algorithm1` optimised vs `None` plain).
    pub learner: LearnerConfig,
    /// TD3's three changes (twin critics, target smoothing, delayed actor) on top of DDPG.
    pub td3: bool,
    /// What the robot identifies of the operator from the late commands while
    /// training (an evaluation has its own, `EvalConfig::operator`). The start
    /// model never drives a departure while exploring, so only the pace counts here.
    pub operator: ward_robot_agent::config::OperatorModel,
    /// Print a line per published policy on stderr.
    pub progress: bool,
}

impl TrainConfig {
    /// The paper's preset ([`learner_config`]): its exploration (σ₀ = √40/100,
    /// ξ = 0.9996) and Algorithm 1 weighting.
    pub fn paper(episodes: u32, delay: DelayProfile) -> Self {
        TrainConfig {
            world: WorldScenario::busy(),
            episodes,
            seed: TRAIN_SEED,
            delay,
            spid: ward_robot_agent::tuned_spid_gains(),
            learner: learner_config(),
            td3: false,
            operator: Default::default(),
            progress: false,
        }
    }
}

/// One training episode.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct EpisodeRow {
    pub episode: u32,
    /// Learner's mean reward over the episode's transitions (Fig. 5).
    pub avg_reward: f64,
    /// Learner's mean Q(s, a) of those transitions when they arrived (Fig. 6).
    pub avg_q: f64,
    pub transitions: u64,
    /// §5 indices of the episode's driving (cm/s).
    pub n_error: f64,
    pub mean_abs_diff: f64,
    pub std_diff: f64,
    pub duration_s: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// The world trained in.
    pub scenario: ScenarioId,
    /// Its seed (the training world).
    pub train_seed: u64,
    pub training_episodes: u32,
    /// First episode after which the smoothed mean |diff| stays within 10 % of its
    /// final value (see [`episodes_to_converge`]); `None`: it never settled.
    pub episodes_to_converge: Option<u32>,
    pub episodes: Vec<EpisodeRow>,
    pub updates: u64,
    pub transitions: u64,
    pub policies_published: u64,
    pub lost_batches: u64,
    pub policy_version: Option<u64>,
    pub simulated_s: f64,
    pub wall_s: f64,
    pub noise_decay: f64,
    /// Initial exploration std σ₀, action units.
    pub noise_sigma0: f64,
    /// Initial exploration std in the start phase (none: σ₀ there too), action units.
    pub start_noise_sigma0: Option<f64>,
    /// Critics the learner trained (2: TD3's clipped double Q; 1: the paper's).
    pub critics: usize,
    pub weighting: String,
    /// Trained with prioritised replay (`--per`) instead of uniform sampling.
    pub prioritized_replay: bool,
    /// The robot scaled the plan by the operator's pace (off: `--no-operator-pace`).
    pub operator_pace: bool,
    pub collisions: u32,
}

/// Window of the trailing mean that smooths the per-episode curve.
pub const CONVERGE_WINDOW: usize = 5;
/// Band around the final value, as a fraction of it.
pub const CONVERGE_BAND: f64 = 0.10;

/// The first episode (1-based count of episodes trained) after which the
/// trailing mean over [`CONVERGE_WINDOW`] episodes of `curve` stays within
/// [`CONVERGE_BAND`] of its final value. A single episode's mean |diff| swings
/// with the people the robot happens to meet, so the raw curve is smoothed
/// first; `None` when there are fewer than two windows of episodes.
pub fn episodes_to_converge(curve: &[f64]) -> Option<u32> {
    if curve.len() < 2 * CONVERGE_WINDOW {
        return None;
    }
    let smooth: Vec<f64> = (CONVERGE_WINDOW..=curve.len())
        .map(|i| curve[i - CONVERGE_WINDOW..i].iter().sum::<f64>() / CONVERGE_WINDOW as f64)
        .collect();
    let last = *smooth.last()?;
    let band = CONVERGE_BAND * last.abs();
    let mut first = smooth.len() - 1;
    for i in (0..smooth.len()).rev() {
        if (smooth[i] - last).abs() <= band {
            first = i;
        } else {
            break;
        }
    }
    // smooth[i] covers episodes i+1 ..= i+WINDOW.
    Some((first + CONVERGE_WINDOW) as u32)
}

/// Trains for `cfg.episodes` legs and reports the curve and the last policy.
pub fn train(cfg: &TrainConfig) -> anyhow::Result<(TrainReport, Option<PolicyUpdate>)> {
    let (report, policy, _) = run(cfg)?;
    Ok((report, policy))
}

/// [`train`], ending with one more publication (the actor as training left
/// it, which may be a few updates past the last one the robot drove), and the
/// learner's seed checkpoint at that point
/// ([`ward_learner::checkpoint::seed_bytes`]): the policy and the seed then
/// hold the same actor and version, and a learner started from the seed
/// trains on from there for robots it has never heard from.
pub fn train_seeded(cfg: &TrainConfig) -> anyhow::Result<(TrainReport, PolicyUpdate, Vec<u8>)> {
    let (report, _, mut trainer) = run(cfg)?;
    let last = trainer.publish_now();
    let seed = ward_learner::checkpoint::seed_bytes(&trainer)?;
    let stats = ward_proto::TrainingStats {
        updates: trainer.total_updates(),
        transitions: trainer.ingest_stats().transitions,
        ..Default::default()
    };
    Ok((report, last.to_update(stats), seed))
}

fn run(
    cfg: &TrainConfig,
) -> anyhow::Result<(TrainReport, Option<PolicyUpdate>, ward_learner::Trainer)> {
    let started = Instant::now();
    let mut sc = Trial::new(cfg.seed, ControllerKind::Ddpg, cfg.delay.clone());
    sc.world = cfg.world.clone();
    // Generous cap: a leg with its dwell takes ~2–3 min.
    sc.duration_s = Some(f64::from(cfg.episodes) * 600.0);
    sc.stop_after_goals = Some(cfg.episodes);
    sc.spid = cfg.spid.clone();
    sc.operator = cfg.operator;
    sc.explore = Some(ward_robot_agent::ddpg::Explore {
        noise: cfg.learner.ddpg.noise,
        start_noise: cfg.learner.ddpg.start_noise,
        seed: 0,
    });
    let mut lc = cfg.learner.clone();
    if cfg.td3 {
        lc.ddpg = lc.ddpg.with_td3();
    }
    let critics = if lc.ddpg.twin_critics { 2 } else { 1 };
    sc.learner_cfg = Some(lc);
    sc.progress = cfg.progress;
    let trained = sc.train_inproc(cfg.world.mission())?;
    let stats = trained.learner.trainer.episode_stats();
    let driving = episode_metrics(&trained.trace);
    let episodes: Vec<EpisodeRow> = driving
        .iter()
        .map(|d| {
            let l = stats.iter().find(|s| s.0 == u64::from(d.episode));
            EpisodeRow {
                episode: d.episode + 1,
                avg_reward: l.map_or(f64::NAN, |s| s.1),
                avg_q: l.map_or(f64::NAN, |s| s.2),
                transitions: l.map_or(0, |s| s.3),
                n_error: d.n_error,
                mean_abs_diff: d.mean_abs_diff,
                std_diff: d.std_diff,
                duration_s: d.duration_s,
            }
        })
        .collect();
    let curve: Vec<f64> = episodes.iter().map(|e| e.mean_abs_diff).collect();
    let report = TrainReport {
        scenario: cfg.world.id(),
        train_seed: cfg.seed,
        training_episodes: episodes.len() as u32,
        episodes_to_converge: episodes_to_converge(&curve),
        updates: trained.learner.trainer.total_updates(),
        transitions: trained.learner.trainer.ingest_stats().transitions,
        policies_published: trained.learner.published.get(),
        lost_batches: trained.learner.streams().missing.get(),
        policy_version: trained.policy.as_ref().map(|p| p.version),
        simulated_s: trained.trace.last().map_or(0.0, |r| r.t_s),
        wall_s: started.elapsed().as_secs_f64(),
        noise_decay: cfg.learner.ddpg.noise.decay,
        noise_sigma0: cfg.learner.ddpg.noise.sigma0,
        start_noise_sigma0: cfg.learner.ddpg.start_noise.map(|n| n.sigma0),
        critics,
        weighting: format!("{:?}", cfg.learner.weighting),
        prioritized_replay: cfg.learner.ddpg.priority.is_some(),
        operator_pace: cfg.operator.pace,
        collisions: trained.trace.last().map_or(0, |r| r.collisions),
        episodes,
    };
    Ok((report, trained.policy, trained.learner.trainer))
}

/// The per-episode curve as a table.
pub fn table(r: &TrainReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "ddpg training: {} episodes, {:.0} simulated s in {:.1} s wall, {} updates, {} transitions, {} policies, {} batches lost, {} critic(s), operator pace {}, weighting {}{}, sigma0 {:.4} (start phase {}), xi {}, collisions {}",
        r.training_episodes, r.simulated_s, r.wall_s, r.updates, r.transitions, r.policies_published, r.lost_batches, r.critics, if r.operator_pace { "on" } else { "off" }, r.weighting, if r.prioritized_replay { " (prioritised)" } else { "" }, r.noise_sigma0, r.start_noise_sigma0.map_or("off".to_string(), |s| format!("{s:.2}")), r.noise_decay, r.collisions
    );
    let _ = writeln!(
        s,
        "{:>4} {:>10} {:>9} {:>6} | {:>7} {:>8} {:>8} {:>7}",
        "ep", "avg_reward", "avg_Q", "steps", "n_error", "mean", "std", "dur_s"
    );
    for e in &r.episodes {
        let _ = writeln!(
            s,
            "{:>4} {:>10.3} {:>9.3} {:>6} | {:>7.0} {:>8.3} {:>8.3} {:>7.1}",
            e.episode,
            e.avg_reward,
            e.avg_q,
            e.transitions,
            e.n_error,
            e.mean_abs_diff,
            e.std_diff,
            e.duration_s
        );
    }
    let _ = writeln!(
        s,
        "episodes_to_converge: {}",
        r.episodes_to_converge
            .map_or_else(|| "not settled".to_string(), |e| e.to_string())
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn convergence_is_read_off_the_smoothed_curve() {
        // 10 noisy episodes at ~20, then 20 settled at ~5 ± 0.2.
        let mut c: Vec<f64> = (0..10).map(|i| 20.0 + (i % 3) as f64).collect();
        c.extend((0..20).map(|i| 5.0 + if i % 2 == 0 { 0.2 } else { -0.2 }));
        let e = episodes_to_converge(&c).expect("settles");
        // The trailing window is clean of the noisy part from episode 15 on.
        assert_eq!(e, 15);
        assert_eq!(episodes_to_converge(&c[..6]), None);
        // A curve still falling at the end converges only at its very end.
        let falling: Vec<f64> = (0..30).map(|i| 30.0 - i as f64).collect();
        assert_eq!(episodes_to_converge(&falling), Some(30));
    }
}
