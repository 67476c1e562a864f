//! `ward bench-fleet --attach`: the bench's figures, observed in a running
//! deployment (the compose one) through its routers, by a read-only client
//! (the monitor's identity): control deadlines and steps, the operator
//! command's path beside a raw Zenoh relay of the same shape (a ping from
//! this node, echoed on another by `--echo`), and policy published → in use
//! at every robot. The learner's rates are the totals its policies carry;
//! what the deployment's processes spend is read outside, from the
//! containers (`bench/compose_fleet.sh`), so CPU and memory are NaN here.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use ward_proto::{Id, Keys};
use ward_runtime::{open_session, ZenohConfig};

use super::{bus, BenchFleetArgs, Run, Topology, Window};

fn client(a: &BenchFleetArgs) -> ZenohConfig {
    ZenohConfig {
        mode: "client".into(),
        connect: a.connect.clone(),
        config_file: a.zenoh_config.clone(),
        user: a.zenoh_user.clone(),
        password_file: a.zenoh_password_file.clone(),
        ..ZenohConfig::default()
    }
}

/// Answers every ping with its pong until stopped (Ctrl-C, SIGTERM).
pub async fn echo(a: &BenchFleetArgs) -> anyhow::Result<()> {
    let s = open_session(&client(a)).await?;
    let _echo = bus::echo(&s).await?;
    eprintln!(
        "bench-fleet: echoing {} on {}",
        bus::PING_KEY,
        bus::PONG_KEY
    );
    tokio::signal::ctrl_c().await?;
    Ok(())
}

/// One observed window of the running deployment.
pub async fn observe(a: &BenchFleetArgs) -> anyhow::Result<Run> {
    let robots = *a.robots.first().context("--attach needs --robots")?;
    let cfg = client(a);
    let obs = open_session(&cfg).await?;
    let ping = open_session(&cfg).await?;
    let keys = Keys::new(Id::new(a.site.as_str())?);
    let shared: bus::Shared = Arc::new(Mutex::new(bus::Bus::default()));
    let subs = bus::observe(&obs, &keys, &shared).await?;
    let ping_pub = ping
        .declare_publisher(bus::PING_KEY)
        .await
        .map_err(|e| anyhow::anyhow!("ping publisher: {e}"))?;
    let ids: Vec<String> = (1..=robots).map(|k| format!("r{k}")).collect();
    let started = Instant::now();
    loop {
        let all = shared
            .lock()
            .map(|b| ids.iter().all(|r| b.drives.contains_key(r)))
            .unwrap_or(false);
        if all {
            break;
        }
        anyhow::ensure!(
            started.elapsed() < Duration::from_secs(300),
            "not every robot of {ids:?} reported a policy within 300 s"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    tokio::time::sleep(Duration::from_secs_f64(a.settle_s)).await;
    eprintln!("bench-fleet: window open ({} s)", a.duration_s);
    let t0 = Instant::now();
    let until = t0 + Duration::from_secs_f64(a.duration_s);
    let (mut n, mut tick) = (0u64, tokio::time::interval(Duration::from_millis(50)));
    while Instant::now() < until {
        tick.tick().await;
        let mut p = n.to_le_bytes().to_vec();
        p.resize(150, 0);
        ping_pub
            .put(p)
            .await
            .map_err(|e| anyhow::anyhow!("ping: {e}"))?;
        n += 1;
        if n == 100 {
            let echoed = shared.lock().is_ok_and(|b| !b.pong_at.is_empty());
            anyhow::ensure!(
                echoed,
                "no pong in 5 s: is `bench-fleet --echo` running on the other node?"
            );
        }
    }
    let t1 = Instant::now();
    eprintln!("bench-fleet: window closed");
    for s in subs {
        let _ = s.undeclare().await;
    }
    for s in [obs, ping] {
        let _ = s.close().await;
    }
    let wall = t1.duration_since(t0).as_secs_f64();
    let b = shared.lock().map_err(|_| anyhow::anyhow!("bus lock"))?;
    let f = bus::figures(&b, &ids, t0, t1);
    let inside: Vec<_> = b
        .learner
        .iter()
        .filter(|(at, _, _)| *at >= t0 && *at <= t1)
        .collect();
    let policies_published = b
        .policies
        .iter()
        .filter(|(at, _, _)| *at >= t0 && *at <= t1)
        .count();
    // The learner's rates between the first and the last policy of the window.
    let (updates_per_s, transitions_per_s) = match (inside.first(), inside.last()) {
        (Some(p), Some(q)) if q.0 > p.0 => {
            let dt = q.0.duration_since(p.0).as_secs_f64();
            ((q.1 - p.1) as f64 / dt, (q.2 - p.2) as f64 / dt)
        }
        _ => (f64::NAN, f64::NAN),
    };
    drop(b);
    Ok(Run::new(
        Window {
            robots,
            topology: Topology::Routers,
            sessions: 2,
            window_s: wall,
            start_gap_m: f64::NAN,
            policies_published,
            transitions_per_s,
            updates_per_s,
            // Read outside, from the containers.
            cpu_total_pct: f64::NAN,
            rss_mb: f64::NAN,
        },
        f,
    ))
}
