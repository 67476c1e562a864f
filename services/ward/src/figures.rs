//! The paper's figures from an evaluation (SPEC §5): Fig. 5 average reward
//! per episode, Fig. 6 average Q per episode, Fig. 7 the speed response
//! v / v_ref / v_plan of an evaluated `ddpg` trial, the noise-decay study
//! (ξ from 0.999 to 0.99999) and the per-episode mean |v − v_ref| from which
//! convergence is read.

use std::path::Path;

use ward_sim_service::TickRecord;

use crate::plots::{write_chart, Chart, Series};
use crate::train::TrainReport;

/// Seconds of the evaluated trial shown in Fig. 7 (the first leg and a bit).
pub const FIG7_SPAN_S: f64 = 240.0;

fn per_episode(t: &TrainReport, f: impl Fn(&crate::train::EpisodeRow) -> f64) -> Vec<(f64, f64)> {
    t.episodes
        .iter()
        .map(|e| (f64::from(e.episode), f(e)))
        .collect()
}

/// Writes every figure there is data for; returns the files written.
pub fn write_all(
    dir: &Path,
    training: &[TrainReport],
    noise_study: &[TrainReport],
    ddpg_trace: Option<&[TickRecord]>,
) -> anyhow::Result<Vec<String>> {
    let mut out = Vec::new();
    let mut put = |stem: &str, chart: Chart| -> anyhow::Result<()> {
        let files = write_chart(&dir.join(stem), &chart)?;
        out.extend(files.iter().map(|p| p.display().to_string()));
        Ok(())
    };
    if !training.is_empty() {
        let names: Vec<String> = training
            .iter()
            .map(|t| format!("training seed {}", t.train_seed))
            .collect();
        let curves = |f: fn(&crate::train::EpisodeRow) -> f64| -> Vec<Series> {
            training
                .iter()
                .zip(&names)
                .map(|(t, n)| Series {
                    name: n,
                    points: per_episode(t, f),
                })
                .collect()
        };
        put(
            "fig5_avg_reward_per_episode",
            Chart {
                title: "Fig. 5: average reward per episode",
                x_label: "episode",
                y_label: "average reward",
                log_x: false,
                series: curves(|e| e.avg_reward),
            },
        )?;
        put(
            "fig6_avg_q_per_episode",
            Chart {
                title: "Fig. 6: average Q per episode",
                x_label: "episode",
                y_label: "average Q(s, a)",
                log_x: false,
                series: curves(|e| e.avg_q),
            },
        )?;
        put(
            "episode_mean_abs_diff",
            Chart {
                title: "Mean |v - v_ref| per training episode",
                x_label: "episode",
                y_label: "mean |v - v_ref| (cm/s)",
                log_x: false,
                series: curves(|e| e.mean_abs_diff),
            },
        )?;
    }
    if !noise_study.is_empty() {
        // One curve per ξ: the mean over its training seeds, episode by episode.
        let mut xis: Vec<f64> = noise_study.iter().map(|t| t.noise_decay).collect();
        xis.dedup();
        let names: Vec<String> = xis.iter().map(|xi| format!("xi = {xi}")).collect();
        let mean_curve = |xi: f64, f: fn(&crate::train::EpisodeRow) -> f64| -> Vec<(f64, f64)> {
            let runs: Vec<&TrainReport> =
                noise_study.iter().filter(|t| t.noise_decay == xi).collect();
            let n = runs.iter().map(|t| t.episodes.len()).min().unwrap_or(0);
            (0..n)
                .map(|i| {
                    let y = runs.iter().map(|t| f(&t.episodes[i])).sum::<f64>() / runs.len() as f64;
                    (f64::from(runs[0].episodes[i].episode), y)
                })
                .collect()
        };
        let series = |f: fn(&crate::train::EpisodeRow) -> f64| -> Vec<Series> {
            xis.iter()
                .zip(&names)
                .map(|(xi, n)| Series {
                    name: n,
                    points: mean_curve(*xi, f),
                })
                .collect()
        };
        put(
            "noise_decay_study_reward",
            Chart {
                title: "Noise-decay study: average reward per episode (mean over training seeds)",
                x_label: "episode",
                y_label: "average reward",
                log_x: false,
                series: series(|e| e.avg_reward),
            },
        )?;
        put(
            "noise_decay_study_mean_abs_diff",
            Chart {
                title: "Noise-decay study: mean |v - v_ref| per episode (mean over training seeds)",
                x_label: "episode",
                y_label: "mean |v - v_ref| (cm/s)",
                log_x: false,
                series: series(|e| e.mean_abs_diff),
            },
        )?;
    }
    if let Some(tr) = ddpg_trace {
        let span: Vec<&TickRecord> = tr.iter().filter(|r| r.t_s <= FIG7_SPAN_S).collect();
        let pick = |f: fn(&TickRecord) -> f64| span.iter().map(|r| (r.t_s, f(r))).collect();
        put(
            "fig7_speed_response",
            Chart {
                title: "Fig. 7: speed response of ddpg at 30 s delay",
                x_label: "t (s)",
                y_label: "speed (m/s)",
                log_x: false,
                series: vec![
                    Series {
                        name: "v (robot)",
                        points: pick(|r| r.v_mps),
                    },
                    Series {
                        name: "v_ref (operator)",
                        points: pick(|r| r.v_ref_mps),
                    },
                    Series {
                        name: "v_plan (route)",
                        points: pick(|r| r.v_plan_mps),
                    },
                ],
            },
        )?;
    }
    Ok(out)
}
