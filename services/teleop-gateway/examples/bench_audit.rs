//! How long a command waits for its audit row (`Audit::record_durable`, the
//! write-ahead the gateway does before publishing), beside the reference in
//! the same run: handing the row to the writer without waiting (`record`).
//!
//! `cargo run --release -p ward-teleop-gateway --example bench_audit [N] [HZ]`
//! (N commands, default 2000, at HZ per second, default 100: ten times the
//! scripted operator's rate). The database is a fresh file in the temp dir.

use std::time::{Duration, Instant};

use ward_teleop_gateway::audit::{Audit, AuditEvent};

fn sent(seq: u64) -> AuditEvent {
    AuditEvent::Sent {
        user: "bench".into(),
        role: Some("operator".into()),
        kind: "command",
        action: "speed 0.50 m/s".into(),
        detail: "{\"set_speed\":{\"v_mps\":0.5}}".into(),
        key: "ward/gh1/netem/up/robot/r1/cmd".into(),
        seq,
        sent_at_s: seq as f64 * 0.1,
        wall_unix_s: 0.0,
    }
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let n: u64 = args.next().map_or(Ok(2000), |a| a.parse())?;
    let hz: f64 = args.next().map_or(Ok(100.0), |a| a.parse())?;
    let dir = std::env::temp_dir().join(format!("ward-bench-audit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (audit, writer) = Audit::start(&dir.join("audit.db"), "bench", Default::default())?;
    let period = Duration::from_secs_f64(1.0 / hz);
    let run = |durable: bool, base: u64| -> Vec<f64> {
        let mut us = Vec::with_capacity(n as usize);
        for i in 0..n {
            let t = Instant::now();
            if durable {
                audit.record_durable(sent(base + i));
            } else {
                audit.record(sent(base + i));
            }
            us.push(t.elapsed().as_secs_f64() * 1e6);
            std::thread::sleep(period);
        }
        us
    };
    let mut reference = run(false, 0);
    let mut durable = run(true, n);
    println!("{n} commands at {hz} Hz each way; microseconds the sender waits");
    println!("{:<34} {:>8} {:>8} {:>8}", "", "p50", "p99", "max");
    for (name, v) in [
        ("record (hand over, reference)", &mut reference),
        ("record_durable (row committed)", &mut durable),
    ] {
        let (p50, p99) = (pct(v, 0.5), pct(v, 0.99));
        let max = v.iter().cloned().fold(0.0, f64::max);
        println!("{name:<34} {p50:>8.1} {p99:>8.1} {max:>8.1}");
    }
    println!(
        "durable timeouts {} of {n}; durable p99 / 100 ms control tick = {:.4}",
        audit.counters.durable_timeouts.get(),
        pct(&mut durable, 0.99) / 100_000.0
    );
    drop(audit);
    writer.join();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
