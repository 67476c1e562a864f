//! `ward probe`: looks at a running deployment over Zenoh, as a client of a
//! node's router with its own (read-only) credentials.
//!
//! - `wait`: until the named services' liveliness tokens are visible (and,
//!   optionally, fresh telemetry arrives); prints how long that took. The
//!   containers' health checks and the chaos test's recovery timing use it.
//! - `watch`: one JSON line per interval with what the deployment shows: who
//!   is alive, the simulator's ground truth (collisions), the robot's own and
//!   the operator-side (delayed) telemetry, arrivals at B, the learner's
//!   experience acks and which command sources the robot acknowledged.
//! - `put-cmd`: publishes one operator command (set_mode assisted, unsealed:
//!   harmless, the robot acknowledges and refuses it) under this client's
//!   credentials, to test that the ACL drops it.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::anyhow;
use clap::Subcommand;
use serde::Serialize;
use tokio::sync::watch;
use ward_proto::{
    decode, encode, Action, CommandAck, ExperienceAck, Goal, Id, Keys, Mode, OperatorCommand,
    PolicyUpdate, Telemetry, Truth,
};
use ward_runtime::{open_session, ZenohConfig};
use zenoh::Session;

#[derive(Subcommand, Debug, Clone)]
pub enum ProbeCmd {
    /// Wait until the services are alive (and telemetry flows); exit 1 on timeout.
    Wait {
        /// `service/instance` liveliness tokens that must be present, comma-separated.
        #[arg(long, value_delimiter = ',')]
        alive: Vec<String>,
        /// Also wait for a fresh telemetry frame: `direct` (robot's own) or `down` (operator side).
        #[arg(long)]
        telemetry: Option<TelemetryView>,
        #[arg(long, default_value_t = 60.0)]
        timeout_s: f64,
    },
    /// Print one JSON line per interval about the deployment, until stopped.
    Watch {
        #[arg(long, default_value_t = 1.0)]
        interval_s: f64,
    },
    /// Publish one harmless operator command (set_mode assisted) from `--src`.
    PutCmd {
        /// Envelope source to claim, e.g. `acl-test/sensor`.
        #[arg(long)]
        src: String,
        /// How many times (1 s apart).
        #[arg(long, default_value_t = 3)]
        count: u32,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TelemetryView {
    Direct,
    Down,
}

fn unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Liveliness tokens present now, as `service/instance`.
pub async fn alive(session: &Session, keys: &Keys) -> anyhow::Result<BTreeSet<String>> {
    let prefix = format!("{}/", keys.all_alive().trim_end_matches("/**"));
    let replies = session
        .liveliness()
        .get(keys.all_alive())
        .timeout(Duration::from_millis(800))
        .await
        .map_err(|e| anyhow!("liveliness get: {e}"))?;
    let mut out = BTreeSet::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            let k = s.key_expr().as_str();
            out.insert(k.strip_prefix(&prefix).unwrap_or(k).to_string());
        }
    }
    Ok(out)
}

#[derive(Debug, Clone, Serialize, Default)]
struct TelView {
    t_s: f64,
    x_m: f64,
    y_m: f64,
    v_mps: f64,
    goal: String,
    route_s_m: f64,
    route_len_m: f64,
    controller: String,
    safety: String,
    policy_version: Option<u64>,
    rejected: u64,
    cmd_gaps: u64,
    /// Wall time since this frame arrived, s.
    age_s: f64,
    #[serde(skip)]
    at: Option<Instant>,
}

impl TelView {
    fn from(t: &Telemetry) -> Self {
        TelView {
            t_s: t.t_s,
            x_m: t.pose.x_m,
            y_m: t.pose.y_m,
            v_mps: t.v_mps,
            goal: format!("{:?}", t.goal).to_lowercase(),
            route_s_m: t.route_s_m,
            route_len_m: t.route_len_m,
            controller: t.controller.as_str().to_string(),
            safety: format!("{:?}", t.safety).to_lowercase(),
            policy_version: t.policy_version,
            rejected: t.rejected,
            cmd_gaps: t.cmd_gaps,
            age_s: 0.0,
            at: Some(Instant::now()),
        }
    }
}

#[derive(Debug, Clone, Serialize, Default)]
struct TruthView {
    t_s: f64,
    /// The watched robot's contacts and closest approach to a person so far.
    collisions: u32,
    min_clearance_m: f64,
    /// Every robot's contacts so far, summed (a contact of two robots counts
    /// once for each), and of those the contacts between robots.
    fleet_collisions: u32,
    fleet_robot_collisions: u32,
    /// Every robot's position: (id, x_m, y_m).
    fleet: Vec<(String, f64, f64)>,
}

/// What a watch has seen so far.
#[derive(Debug, Clone, Serialize, Default)]
struct Seen {
    wall_s: f64,
    alive: BTreeSet<String>,
    truth: Option<TruthView>,
    tel: Option<TelView>,
    tel_down: Option<TelView>,
    /// Arrivals at B seen in the robot's telemetry (at the end of the B leg, stopped).
    b_arrivals: u64,
    #[serde(skip)]
    at_b: bool,
    /// The learner's latest experience ack: (durable_next_seq, received_next_seq).
    learner_ack: Option<(u64, u64)>,
    policy_version: Option<u64>,
    /// Command sources the robot acknowledged, with how many acks (applied or rejected).
    acked_cmd_srcs: BTreeMap<String, u64>,
    /// Of those, the acks refusing a command as unauthorized (an unsealed
    /// release or mode change), per source.
    refused_cmd_srcs: BTreeMap<String, u64>,
    /// The robot's acks since the previous line: (source, seq, issued_at_s),
    /// so a reader of all lines has every ack seen, to match against the audit trail.
    new_acks: Vec<(String, u64, f64)>,
    /// Frames that did not decode (should stay 0).
    undecodable: u64,
}

type Shared = Arc<Mutex<Seen>>;

/// Subscribes to the views named in `only` (all when `None`). A probe must
/// not declare what its credentials may not see: each denial is counted by the router.
async fn subscribe_all(
    session: &Session,
    keys: &Keys,
    robot: &Id,
    seen: Shared,
    only: Option<&[&str]>,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    let mut subs = Vec::new();
    let tel_key = keys.robot_telemetry(robot);
    let down_key = keys
        .netem_down(&tel_key)
        .map_err(|e| anyhow!("netem key: {e}"))?;
    let keys_and_handlers: Vec<(String, &'static str)> = vec![
        (keys.sim_truth(), "truth"),
        (tel_key.clone(), "tel"),
        (down_key.clone(), "tel_down"),
        (keys.robot_ack(robot), "ack"),
        (keys.learner_ack(robot), "learner_ack"),
        (keys.learner_policy(), "policy"),
    ];
    for (ke, what) in keys_and_handlers {
        if only.is_some_and(|o| !o.contains(&what)) {
            continue;
        }
        let seen = seen.clone();
        let dkey = tel_key.clone();
        let me = robot.clone();
        let sub = session
            .declare_subscriber(ke.clone())
            .callback(move |sample| {
                let key = sample.key_expr().as_str().to_string();
                let bytes = sample.payload().to_bytes();
                let Ok(mut s) = seen.lock() else { return };
                let ok = match what {
                    "truth" => decode::<Truth>(&key, &bytes)
                        .map(|e| {
                            let all = &e.body.robots;
                            let own = all.iter().find(|r| r.robot == me).or(all.first());
                            if let Some(r) = own {
                                s.truth = Some(TruthView {
                                    t_s: e.body.t_s,
                                    collisions: r.collisions,
                                    min_clearance_m: r.min_clearance_m,
                                    fleet_collisions: all.iter().map(|r| r.collisions).sum(),
                                    fleet_robot_collisions: all
                                        .iter()
                                        .map(|r| r.robot_collisions)
                                        .sum(),
                                    fleet: all
                                        .iter()
                                        .map(|r| (r.robot.to_string(), r.pose.x_m, r.pose.y_m))
                                        .collect(),
                                });
                            }
                        })
                        .is_ok(),
                    "tel" => decode::<Telemetry>(&key, &bytes)
                        .map(|e| {
                            let t = &e.body;
                            let at_b = t.goal == Goal::B
                                && t.route_s_m >= t.route_len_m - 0.6
                                && t.v_mps.abs() < 0.05;
                            if at_b && !s.at_b {
                                s.b_arrivals += 1;
                            }
                            s.at_b = at_b;
                            s.tel = Some(TelView::from(t));
                        })
                        .is_ok(),
                    "tel_down" => decode::<Telemetry>(&dkey, &bytes)
                        .map(|e| s.tel_down = Some(TelView::from(&e.body)))
                        .is_ok(),
                    "ack" => decode::<CommandAck>(&key, &bytes)
                        .map(|e| {
                            let a = e.body;
                            s.new_acks
                                .push((a.cmd_src.clone(), a.cmd_seq, a.issued_at_s));
                            if matches!(&a.outcome, ward_proto::AckOutcome::Rejected { reason } if reason.starts_with("unauthorized")) {
                                *s.refused_cmd_srcs.entry(a.cmd_src.clone()).or_insert(0) += 1;
                            }
                            *s.acked_cmd_srcs.entry(a.cmd_src).or_insert(0) += 1;
                        })
                        .is_ok(),
                    "learner_ack" => decode::<ExperienceAck>(&key, &bytes)
                        .map(|e| {
                            if e.body.src.starts_with("robot-agent/") {
                                s.learner_ack =
                                    Some((e.body.durable_next_seq, e.body.received_next_seq))
                            }
                        })
                        .is_ok(),
                    _ => decode::<PolicyUpdate>(&key, &bytes)
                        .map(|e| s.policy_version = Some(e.body.version))
                        .is_ok(),
                };
                if !ok {
                    s.undecodable += 1;
                }
            })
            .await
            .map_err(|e| anyhow!("subscribe {ke}: {e}"))?;
        subs.push(sub);
    }
    Ok(subs)
}

fn fresh_since(t: &Option<TelView>, since: Instant) -> bool {
    t.as_ref().and_then(|t| t.at).is_some_and(|a| a >= since)
}

/// Runs one probe command; returns the process exit code.
pub async fn run(
    cfg: &ZenohConfig,
    site: Id,
    robot: Id,
    cmd: ProbeCmd,
    mut stop: watch::Receiver<bool>,
) -> anyhow::Result<i32> {
    let started = Instant::now();
    let keys = Keys::new(site);
    // A client waits for its router forever (deploy/zenoh/client.json5); a probe must not.
    let open_within = match &cmd {
        ProbeCmd::Wait { timeout_s, .. } => timeout_s.max(1.0),
        _ => 60.0,
    };
    let session = match tokio::time::timeout(
        Duration::from_secs_f64(open_within),
        open_session(cfg),
    )
    .await
    {
        Ok(s) => s?,
        Err(_) => {
            println!(
                "{}",
                serde_json::json!({"ok": false, "error": "no session with the router", "elapsed_s": started.elapsed().as_secs_f64()})
            );
            return Ok(1);
        }
    };
    let seen: Shared = Arc::new(Mutex::new(Seen::default()));
    let code = match cmd {
        ProbeCmd::Wait {
            alive: want,
            telemetry,
            timeout_s,
        } => {
            let views: &[&str] = match telemetry {
                None => &[],
                Some(TelemetryView::Direct) => &["tel"],
                Some(TelemetryView::Down) => &["tel_down"],
            };
            let _subs = subscribe_all(&session, &keys, &robot, seen.clone(), Some(views)).await?;
            let deadline = started + Duration::from_secs_f64(timeout_s.max(0.0));
            let mut missing: Vec<String>;
            let mut have;
            loop {
                have = if want.is_empty() {
                    BTreeSet::new()
                } else {
                    alive(&session, &keys).await?
                };
                missing = want
                    .iter()
                    .filter(|w| !have.contains(*w))
                    .cloned()
                    .collect();
                let tel_ok = {
                    let s = seen.lock().map_err(|_| anyhow!("probe state poisoned"))?;
                    match telemetry {
                        None => true,
                        Some(TelemetryView::Direct) => fresh_since(&s.tel, started),
                        Some(TelemetryView::Down) => fresh_since(&s.tel_down, started),
                    }
                };
                if missing.is_empty() && tel_ok {
                    break;
                }
                if Instant::now() >= deadline || *stop.borrow() {
                    let out = serde_json::json!({
                        "ok": false, "elapsed_s": started.elapsed().as_secs_f64(),
                        "missing": missing, "alive": have, "telemetry_ok": tel_ok,
                    });
                    println!("{out}");
                    let _ = session.close().await;
                    return Ok(1);
                }
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
            let s = seen
                .lock()
                .map_err(|_| anyhow!("probe state poisoned"))?
                .clone();
            let out = serde_json::json!({
                "ok": true, "elapsed_s": started.elapsed().as_secs_f64(),
                "alive": have, "tel": s.tel, "tel_down": s.tel_down,
            });
            println!("{out}");
            0
        }
        ProbeCmd::Watch { interval_s } => {
            let _subs = subscribe_all(&session, &keys, &robot, seen.clone(), None).await?;
            let mut tick = tokio::time::interval(Duration::from_secs_f64(interval_s.max(0.1)));
            loop {
                tokio::select! {
                    _ = tick.tick() => {}
                    _ = stop.changed() => if *stop.borrow() { break },
                }
                let a = alive(&session, &keys).await.unwrap_or_default();
                let line = {
                    let mut guard = seen.lock().map_err(|_| anyhow!("probe state poisoned"))?;
                    let s = &mut *guard;
                    s.wall_s = unix_s();
                    s.alive = a;
                    for t in [&mut s.tel, &mut s.tel_down].into_iter().flatten() {
                        t.age_s = t.at.map_or(f64::INFINITY, |a| a.elapsed().as_secs_f64());
                    }
                    let line = serde_json::to_string(s)?;
                    s.new_acks.clear();
                    line
                };
                println!("{line}");
            }
            0
        }
        ProbeCmd::PutCmd { src, count } => {
            let key = keys.robot_cmd(&robot);
            // Declared, like every Ward publisher (so the router's ACL decides from its key cache).
            let publisher = session
                .declare_publisher(key.clone())
                .await
                .map_err(|e| anyhow!("publisher {key}: {e}"))?;
            tokio::time::sleep(Duration::from_millis(300)).await;
            for i in 0..count {
                let cmd = OperatorCommand {
                    robot: robot.clone(),
                    operator: src.clone(),
                    issued_at_s: unix_s(),
                    action: Action::SetMode {
                        mode: Mode::Assisted,
                    },
                    seal: None,
                };
                let bytes = encode(&src, u64::from(i), unix_s(), &cmd);
                publisher
                    .put(bytes)
                    .await
                    .map_err(|e| anyhow!("put {key}: {e}"))?;
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            println!(
                "{}",
                serde_json::json!({"ok": true, "key": key, "src": src, "count": count})
            );
            0
        }
    };
    let _ = session.close().await;
    Ok(code)
}
