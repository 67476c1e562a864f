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
    training: Option<&TrainReport>,
    noise_study: &[TrainReport],
    ddpg_trace: Option<&[TickRecord]>,
) -> anyhow::Result<Vec<String>> {
    let mut out = Vec::new();
    let mut put = |stem: &str, chart: Chart| -> anyhow::Result<()> {
        let files = write_chart(&dir.join(stem), &chart)?;
        out.extend(files.iter().map(|p| p.display().to_string()));
        Ok(())
    };
    if let Some(t) = training {
        put(
            "fig5_avg_reward_per_episode",
            Chart {
                title: "Fig. 5: average reward per episode",
                x_label: "episode",
                y_label: "average reward",
                series: vec![Series {
                    name: "ddpg",
                    points: per_episode(t, |e| e.avg_reward),
                }],
            },
        )?;
        put(
            "fig6_avg_q_per_episode",
            Chart {
                title: "Fig. 6: average Q per episode",
                x_label: "episode",
                y_label: "average Q(s, a)",
                series: vec![Series {
                    name: "ddpg",
                    points: per_episode(t, |e| e.avg_q),
                }],
            },
        )?;
        put(
            "episode_mean_abs_diff",
            Chart {
                title: "Mean |v - v_ref| per training episode",
                x_label: "episode",
                y_label: "mean |v - v_ref| (cm/s)",
                series: vec![Series {
                    name: "ddpg",
                    points: per_episode(t, |e| e.mean_abs_diff),
                }],
            },
        )?;
    }
    if !noise_study.is_empty() {
        let names: Vec<String> = noise_study
            .iter()
            .map(|t| format!("xi = {}", t.noise_decay))
            .collect();
        let reward = noise_study
            .iter()
            .zip(&names)
            .map(|(t, n)| Series {
                name: n,
                points: per_episode(t, |e| e.avg_reward),
            })
            .collect();
        put(
            "noise_decay_study_reward",
            Chart {
                title: "Noise-decay study: average reward per episode",
                x_label: "episode",
                y_label: "average reward",
                series: reward,
            },
        )?;
        let diff = noise_study
            .iter()
            .zip(&names)
            .map(|(t, n)| Series {
                name: n,
                points: per_episode(t, |e| e.mean_abs_diff),
            })
            .collect();
        put(
            "noise_decay_study_mean_abs_diff",
            Chart {
                title: "Noise-decay study: mean |v - v_ref| per episode",
                x_label: "episode",
                y_label: "mean |v - v_ref| (cm/s)",
                series: diff,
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
