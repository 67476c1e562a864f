//! The bus observer of `ward bench-fleet`: one more Zenoh session in the
//! mesh that records when each message of interest appears on the bus, and
//! the figures drawn from those times. Every latency here is a difference of
//! two arrivals at this one session, so the observer's own hop cancels out.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ward_proto::{
    decode, Actuation, CommandAck, HwState, Keys, OperatorCommand, PolicyUpdate, Telemetry,
};
use zenoh::{Session, Wait};

use crate::bench_dash::pct;

/// What the observer saw, by arrival time.
#[derive(Default)]
pub struct Bus {
    /// (robot, tick) → the body's state, and the agent's actuation for it.
    pub state_at: HashMap<(String, u64), Instant>,
    pub act_at: HashMap<(String, u64), Instant>,
    /// (robot, issued_at_s bits) → the scripted operator's command.
    pub op_at: HashMap<(String, u64), Instant>,
    /// (robot, issued_at_s bits) → the teleop gateway's command, and its (src, seq).
    pub gw_at: HashMap<(String, u64), (Instant, String, u64)>,
    /// (cmd src, cmd seq) → the robot's acknowledgement (sent with the
    /// actuation of the first control tick after the command arrived).
    pub ack_at: HashMap<(String, u64), Instant>,
    /// Each policy the learner published: when, its version, whom it was for.
    pub policies: Vec<(Instant, u64, Vec<String>)>,
    /// The learner's totals each policy carried: when, updates, transitions.
    pub learner: Vec<(Instant, u64, u64)>,
    /// Per robot: when its telemetry first reported each policy version.
    pub drives: HashMap<String, Vec<(Instant, u64)>>,
    /// Raw Zenoh reference: a ping and its echo, by number.
    pub ping_at: HashMap<u64, Instant>,
    pub pong_at: HashMap<u64, Instant>,
}

pub type Shared = Arc<Mutex<Bus>>;

/// Keys the raw Zenoh reference uses (outside Ward's key space).
pub const PING_KEY: &str = "wardbench/ping";
pub const PONG_KEY: &str = "wardbench/pong";

fn robot_of(key: &str) -> Option<String> {
    Keys::parse(key)
        .ok()
        .and_then(|p| p.kind.robot().map(|r| r.to_string()))
}

fn on_sample(bus: &Shared, key: &str, p: &[u8]) {
    let now = Instant::now();
    let Ok(mut b) = bus.lock() else { return };
    if key == PING_KEY || key == PONG_KEY {
        if let Some(n) = p
            .get(..8)
            .and_then(|h| h.try_into().ok())
            .map(u64::from_le_bytes)
        {
            let m = if key == PING_KEY {
                &mut b.ping_at
            } else {
                &mut b.pong_at
            };
            m.entry(n).or_insert(now);
        }
        return;
    }
    let inner = Keys::strip_netem(key);
    let Some(kind) = Keys::parse(key).ok().map(|p| p.kind.name()) else {
        return;
    };
    let robot = robot_of(&inner).unwrap_or_default();
    match kind {
        "hw_state" => {
            if let Ok(e) = decode::<HwState>(&inner, p) {
                b.state_at.entry((robot, e.body.tick)).or_insert(now);
            }
        }
        "hw_actuation" => {
            if let Ok(e) = decode::<Actuation>(&inner, p) {
                b.act_at.entry((robot, e.body.tick)).or_insert(now);
            }
        }
        "sim_operator" => {
            if let Ok(e) = decode::<OperatorCommand>(&inner, p) {
                b.op_at
                    .entry((robot, e.body.issued_at_s.to_bits()))
                    .or_insert(now);
            }
        }
        "netem_up" => {
            if let Ok(e) = decode::<OperatorCommand>(&inner, p) {
                b.gw_at
                    .entry((robot, e.body.issued_at_s.to_bits()))
                    .or_insert((now, e.src, e.seq));
            }
        }
        "robot_ack" => {
            if let Ok(e) = decode::<CommandAck>(&inner, p) {
                b.ack_at
                    .entry((e.body.cmd_src, e.body.cmd_seq))
                    .or_insert(now);
            }
        }
        "learner_policy" => {
            if let Ok(e) = decode::<PolicyUpdate>(&inner, p) {
                let to = e.body.to.iter().map(|r| r.to_string()).collect();
                b.policies.push((now, e.body.version, to));
                let st = &e.body.stats;
                b.learner.push((now, st.updates, st.transitions));
            }
        }
        "robot_telemetry" => {
            if let Ok(e) = decode::<Telemetry>(&inner, p) {
                if let Some(v) = e.body.policy_version {
                    let d = b.drives.entry(robot).or_default();
                    if d.last().is_none_or(|&(_, last)| last != v) {
                        d.push((now, v));
                    }
                }
            }
        }
        _ => {}
    }
}

/// Subscribes `obs` to every key the figures need, for all robots of `site`.
pub async fn observe(
    obs: &Session,
    keys: &Keys,
    bus: &Shared,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let base = format!("ward/{}", keys.site());
    let exprs = [
        format!("{base}/robot/*/hw/state"),
        format!("{base}/robot/*/hw/actuation"),
        format!("{base}/robot/*/ack"),
        format!("{base}/robot/*/telemetry"),
        format!("{base}/sim/operator/*"),
        format!("{base}/netem/up/robot/*/cmd"),
        keys.learner_policy(),
        PING_KEY.to_string(),
        PONG_KEY.to_string(),
    ];
    let mut subs = Vec::new();
    for e in exprs {
        let b = Arc::clone(bus);
        subs.push(
            obs.declare_subscriber(e.clone())
                .callback(move |s| on_sample(&b, s.key_expr().as_str(), &s.payload().to_bytes()))
                .await
                .map_err(|err| anyhow::anyhow!("observer on {e}: {err}"))?,
        );
    }
    Ok(subs)
}

/// The raw reference's far end on `session`: each ping answered with its
/// pong from inside the subscriber's callback (kept while the handle lives).
pub async fn echo(session: &Session) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let pong = session
        .declare_publisher(PONG_KEY)
        .await
        .map_err(|e| anyhow::anyhow!("echo publisher: {e}"))?;
    session
        .declare_subscriber(PING_KEY)
        .callback(move |p| {
            let _ = pong.put(p.payload().to_bytes().to_vec()).wait();
        })
        .await
        .map_err(|e| anyhow::anyhow!("echo: {e}"))
}

/// p50 and p99 of `v`, ms.
pub fn p50_p99(mut v: Vec<f64>) -> (f64, f64) {
    (pct(&mut v, 50.0), pct(&mut v, 99.0))
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// What the bus shows over the window `[from, to]`.
#[derive(Debug, Default)]
pub struct Figures {
    pub ticks: u64,
    pub missed_deadlines: u64,
    pub steps_ms: Vec<f64>,
    /// Operator's command → the gateway's (the teleop gateway's path).
    pub gateway_ms: Vec<f64>,
    /// Operator's command → the robot's ack (applied at its next control tick).
    pub applied_ms: Vec<f64>,
    /// Ping → its echo (one raw Zenoh relay, the same shape as the gateway's).
    pub raw_ms: Vec<f64>,
    /// Policy published → every robot it was for drives it.
    pub policy_to_all_ms: Vec<f64>,
    /// Policies published in the window that some robot they were for never drove.
    pub policies_not_reached: u64,
}

pub fn figures(b: &Bus, robots: &[String], from: Instant, to: Instant) -> Figures {
    let tick = Duration::from_secs_f64(ward_sim::TICK_S);
    let inside = |t: Instant| t >= from && t + tick <= to;
    let mut f = Figures::default();
    for (k, s) in &b.state_at {
        if !inside(*s) {
            continue;
        }
        f.ticks += 1;
        match b.act_at.get(k) {
            Some(a) => {
                let d = a.saturating_duration_since(*s);
                f.steps_ms.push(ms(d));
                if d > tick {
                    f.missed_deadlines += 1;
                }
            }
            None => f.missed_deadlines += 1,
        }
    }
    for (k, (g, src, seq)) in &b.gw_at {
        let Some(o) = b.op_at.get(k).filter(|o| inside(**o)) else {
            continue;
        };
        f.gateway_ms.push(ms(g.saturating_duration_since(*o)));
        if let Some(a) = b.ack_at.get(&(src.clone(), *seq)) {
            f.applied_ms.push(ms(a.saturating_duration_since(*o)));
        }
    }
    for (n, p) in &b.ping_at {
        if let (true, Some(q)) = (inside(*p), b.pong_at.get(n)) {
            f.raw_ms.push(ms(q.saturating_duration_since(*p)));
        }
    }
    // A policy counts once its watch is over (the window's end less 10 s).
    let settle = Duration::from_secs(10);
    for (at, v, to_robots) in &b.policies {
        if *at < from || *at + settle > to {
            continue;
        }
        let whom: Vec<&String> = if to_robots.is_empty() {
            robots.iter().collect()
        } else {
            to_robots.iter().collect()
        };
        let mut last = Some(*at);
        for r in whom {
            let first = b
                .drives
                .get(r)
                .and_then(|d| d.iter().find(|(t, dv)| *t >= *at && *dv >= *v))
                .map(|(t, _)| *t);
            last = match (last, first) {
                (Some(l), Some(t)) => Some(l.max(t)),
                _ => None,
            };
        }
        match last {
            Some(l) => f
                .policy_to_all_ms
                .push(ms(l.saturating_duration_since(*at))),
            None => f.policies_not_reached += 1,
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn figures_count_late_and_missing_actuations_and_match_commands_and_policies() {
        let t0 = Instant::now();
        let mut b = Bus::default();
        let r = |s: &str| s.to_string();
        // r1: on time, then late (150 ms), then never answered.
        b.state_at.insert((r("r1"), 1), at(t0, 1000));
        b.act_at.insert((r("r1"), 1), at(t0, 1004));
        b.state_at.insert((r("r1"), 2), at(t0, 1100));
        b.act_at.insert((r("r1"), 2), at(t0, 1250));
        b.state_at.insert((r("r1"), 3), at(t0, 1200));
        // Outside the window: not counted.
        b.state_at.insert((r("r1"), 99), at(t0, 50_000));
        // A command: operator at 2000, gateway 2001, ack (with its seq) at 2060.
        b.op_at.insert((r("r2"), 7), at(t0, 2000));
        b.gw_at
            .insert((r("r2"), 7), (at(t0, 2001), r("teleop-gateway/r2"), 3));
        b.ack_at.insert((r("teleop-gateway/r2"), 3), at(t0, 2060));
        // A gateway command without its operator's: not matched.
        b.gw_at
            .insert((r("r2"), 8), (at(t0, 2101), r("teleop-gateway/r2"), 4));
        b.ping_at.insert(0, at(t0, 3000));
        b.pong_at
            .insert(0, at(t0, 3000) + Duration::from_micros(500));
        // v5 to the canary r1 (driven 300 ms later); v6 to everyone: r2 never drives it.
        b.policies.push((at(t0, 4000), 5, vec![r("r1")]));
        b.policies.push((at(t0, 5000), 6, vec![]));
        b.drives
            .insert(r("r1"), vec![(at(t0, 4300), 5), (at(t0, 5200), 6)]);
        b.drives.insert(r("r2"), vec![(at(t0, 100), 4)]);
        let f = figures(&b, &[r("r1"), r("r2")], t0, at(t0, 20_000));
        assert_eq!(f.ticks, 3);
        assert_eq!(f.missed_deadlines, 2, "150 ms late and never answered");
        assert_eq!(f.steps_ms.len(), 2);
        assert_eq!(f.gateway_ms, vec![1.0]);
        assert_eq!(f.applied_ms, vec![60.0]);
        assert_eq!(f.raw_ms, vec![0.5]);
        assert_eq!(f.policy_to_all_ms, vec![300.0]);
        assert_eq!(f.policies_not_reached, 1);
    }
}
