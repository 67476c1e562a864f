//! `ward bench-fleet`'s output: the table, and the figures of cost and
//! latency against fleet size, from the runs' JSON objects.

use std::path::Path;

use crate::plots::{write_chart, Chart, Series};

pub fn print_table(runs: &[serde_json::Value], cores: usize) {
    println!("bench-fleet on {cores} cores (times ms; cpu % of one core)");
    println!(
        "{:>6} {:>8} {:>6} {:>7} {:>7} {:>7} {:>7} {:>6} {:>8} {:>7} {:>7} {:>7} {:>8} {:>7} {:>8} {:>7}",
        "robots", "ticks", "missed", "step50", "step99", "cmd99", "raw99", "ratio", "applied99",
        "trans/s", "upd/s", "upd/tr", "pol99", "cpu%", "cpu%/rob", "MB/rob"
    );
    for r in runs {
        let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "{:>6} {:>8} {:>6} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>6.2} {:>8.1} {:>7.0} {:>7.0} {:>7.2} {:>8.0} {:>7.1} {:>8.2} {:>7.1}",
            f("robots"), f("ticks"), f("missed_deadlines"), f("control_step_p50_ms"), f("control_step_p99_ms"),
            f("cmd_latency_p99_ms"), f("raw_zenoh_p99_ms"), f("cmd_vs_raw_p99"), f("cmd_applied_p99_ms"),
            f("transitions_per_s"), f("updates_per_s"), f("updates_per_transition"), f("policy_to_all_p99_ms"),
            f("cpu_total_pct"), f("cpu_pct_per_robot"), f("rss_mb_per_robot")
        );
    }
    println!(
        "(step = hw/state → hw/actuation on the bus, deadline 100 ms; cmd = operator's command → teleop gateway's; \
         raw = a raw Zenoh relay of the same shape in the same run; applied = operator's command → robot's ack at its next control tick; \
         pol = policy published → driven by every robot it was for)"
    );
}

/// `fleet_cost` (CPU % of one core and RSS MB, per robot) and `fleet_latency`
/// (control step p99, command path p99 beside the raw relay's) against the
/// fleet size, in `dir`.
pub fn write_figures(dir: &Path, runs: &[serde_json::Value]) -> anyhow::Result<()> {
    let curve = |name: &'static str, key: &str| Series {
        name,
        points: runs
            .iter()
            .map(|r| {
                (
                    r["robots"].as_f64().unwrap_or(f64::NAN),
                    r[key].as_f64().unwrap_or(f64::NAN),
                )
            })
            .collect(),
    };
    let charts = [
        (
            "fleet_cost",
            Chart {
                title: "bench-fleet: cost per robot against fleet size",
                x_label: "robots",
                y_label: "CPU % of one core / RSS MB, per robot",
                series: vec![
                    curve("CPU % per robot", "cpu_pct_per_robot"),
                    curve("RSS MB per robot", "rss_mb_per_robot"),
                ],
                log_x: false,
            },
        ),
        (
            "fleet_latency",
            Chart {
                title: "bench-fleet: p99 latencies against fleet size",
                x_label: "robots",
                y_label: "ms",
                series: vec![
                    curve("control step p99", "control_step_p99_ms"),
                    curve("operator command path p99", "cmd_latency_p99_ms"),
                    curve("raw Zenoh relay p99", "raw_zenoh_p99_ms"),
                ],
                log_x: false,
            },
        ),
    ];
    for (stem, chart) in charts {
        let [svg, png] = write_chart(&dir.join(stem), &chart)?;
        eprintln!("bench-fleet: wrote {} and {}", svg.display(), png.display());
    }
    Ok(())
}
