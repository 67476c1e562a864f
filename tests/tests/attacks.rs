//! Attacks on a running platform, each by an intruder with a Zenoh session on
//! the bus (as a foreign client of `ward up` is): the platform in real time,
//! every service on its own session, and one more session for the intruder.
//!
//! - The E-stop latches: the intruder can stop the robot (stopping is always
//!   safe), but neither an unsealed release, nor one sealed by a key the robot
//!   does not trust, nor the operator's genuine release replayed, frees it; an
//!   unsealed mode change is refused too. Each refusal is acknowledged as
//!   such, counted in the robot's rejections and written to the gateway's
//!   audit trail; the operator's own release (sealed by the gateway) frees
//!   it, so the test tells refusal from breakage.
//! - DNS rebinding: a request naming another host than this server's is refused.
//! - A 10 000 msg/s IoT flood (and deeply nested CBOR on the command keys):
//!   an E-stop issued mid-flood takes effect on the next control tick.
//! - Weights the learner did not seal never drive: a valid network published
//!   by the intruder under the next version, or under `u64::MAX`, is refused
//!   and counted, and the robot keeps its last good policy.
//! - Garbage, oversize and deeply nested CBOR on every key any service
//!   subscribes to: each is refused and counted by every service that
//!   decodes it, and every service keeps running and stops cleanly.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::watch;
use ward::embedded;
use ward_proto::{
    decode, encode, AckOutcome, Action, CommandAck, ControllerKind, EStop, Id, Keys, Mode,
    OperatorCommand, SealKey, Telemetry,
};
use ward_runtime::inbox::{lane_for, Lane};
use ward_runtime::{open_session, ZenohConfig};
use ward_teleop_gateway::control::Role;
use ward_tests::scenario;

/// What the intruder hears on the bus.
#[derive(Default)]
struct Heard {
    tel: Option<Telemetry>,
    /// The newest telemetry's stamp and when it arrived (to read the Ward clock).
    tel_at: Option<(f64, Instant)>,
    acks: Vec<CommandAck>,
    /// E-stop messages as they travelled, raw (to replay them byte for byte).
    estops: Vec<Vec<u8>>,
}

struct Intruder {
    session: zenoh::Session,
    heard: Arc<Mutex<Heard>>,
    estop_key: String,
    cmd_key: String,
    seq: u64,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

const SRC: &str = "intruder/x";

impl Intruder {
    async fn join(cfg: &ZenohConfig, keys: &Keys, robot: &Id) -> Intruder {
        let session = open_session(cfg).await.expect("intruder session");
        let heard = Arc::new(Mutex::new(Heard::default()));
        let mut subs = Vec::new();
        let tel_key = keys.robot_telemetry(robot);
        let h = heard.clone();
        let k = tel_key.clone();
        subs.push(
            session
                .declare_subscriber(&tel_key)
                .callback(move |s| {
                    if let Ok(env) = decode::<Telemetry>(&k, &s.payload().to_bytes()) {
                        let mut h = h.lock().expect("heard");
                        h.tel_at = Some((env.body.t_s, Instant::now()));
                        h.tel = Some(env.body);
                    }
                })
                .await
                .expect("telemetry sub"),
        );
        let ack_key = keys.robot_ack(robot);
        let h = heard.clone();
        let k = ack_key.clone();
        subs.push(
            session
                .declare_subscriber(&ack_key)
                .callback(move |s| {
                    if let Ok(env) = decode::<CommandAck>(&k, &s.payload().to_bytes()) {
                        h.lock().expect("heard").acks.push(env.body);
                    }
                })
                .await
                .expect("ack sub"),
        );
        let estop_key = keys.robot_estop(robot);
        let h = heard.clone();
        subs.push(
            session
                .declare_subscriber(&estop_key)
                .callback(move |s| {
                    h.lock()
                        .expect("heard")
                        .estops
                        .push(s.payload().to_bytes().to_vec());
                })
                .await
                .expect("estop sub"),
        );
        Intruder {
            session,
            heard,
            estop_key,
            cmd_key: keys.robot_cmd(robot),
            seq: 0,
            _subs: subs,
        }
    }

    fn tel(&self) -> Option<Telemetry> {
        self.heard.lock().expect("heard").tel.clone()
    }

    /// Puts `bytes` on `key`, waiting for room rather than dropping: a burst
    /// of multi-megabyte payloads must reach the services to be counted
    /// (zenoh's default for a put drops under congestion).
    async fn put(&self, key: &str, bytes: Vec<u8>) {
        self.session
            .put(key, bytes)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .expect("put");
    }

    async fn estop(&mut self, engaged: bool, issued_at_s: f64, seal_with: Option<&SealKey>) {
        let mut e = EStop {
            robot: Id::new("r1").expect("id"),
            engaged,
            operator: "intruder".into(),
            issued_at_s,
            reason: String::new(),
            seal: None,
        };
        if let Some(k) = seal_with {
            k.seal(&mut e, [9; 16]);
        }
        self.seq += 1;
        let b = encode(SRC, self.seq, issued_at_s, &e);
        let key = self.estop_key.clone();
        self.put(&key, b).await;
    }

    async fn set_mode(&mut self, mode: Mode, issued_at_s: f64) {
        let c = OperatorCommand {
            robot: Id::new("r1").expect("id"),
            operator: "intruder".into(),
            issued_at_s,
            action: Action::SetMode { mode },
            seal: None,
        };
        self.seq += 1;
        let b = encode(SRC, self.seq, issued_at_s, &c);
        let key = self.cmd_key.clone();
        self.put(&key, b).await;
    }

    /// Rejections of this intruder's messages the robot acknowledged, and their reasons.
    fn refused(&self) -> Vec<String> {
        self.heard
            .lock()
            .expect("heard")
            .acks
            .iter()
            .filter(|a| a.cmd_src == SRC)
            .filter_map(|a| match &a.outcome {
                AckOutcome::Rejected { reason } => Some(reason.clone()),
                AckOutcome::Applied => None,
            })
            .collect()
    }

    async fn until<T>(&self, what: &str, secs: u64, f: impl Fn(&Self) -> Option<T>) -> T {
        let t0 = Instant::now();
        loop {
            if let Some(v) = f(self) {
                return v;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(secs),
                "{what} (within {secs} s); robot: {:?}",
                self.tel().map(|t| (t.t_s, t.v_mps, t.estop, t.mode))
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

/// `ward up`'s services in real time, each on its own Zenoh session, and the
/// config of one more session on the same mesh for the intruder. One
/// platform at a time in this binary: each runs in real time on a 2-core machine.
struct Platform {
    stop: watch::Sender<bool>,
    run: tokio::task::JoinHandle<anyhow::Result<embedded::Outcome>>,
    keys: Keys,
    robot: Id,
    intruder_cfg: ZenohConfig,
    _one_at_a_time: std::sync::MutexGuard<'static, ()>,
}

impl Platform {
    fn start(mut sc: ward::trial::Trial) -> Platform {
        static ONE: Mutex<()> = Mutex::new(());
        let one = ONE.lock().unwrap_or_else(|e| e.into_inner());
        sc.lockstep = false;
        sc.duration_s = None;
        let keys = Keys::new(sc.site.clone());
        let robot = sc.robot.clone();
        let (stop, rx) = watch::channel(false);
        let mesh = ZenohConfig::loopback_mesh(embedded::PEERS + 1).expect("ports");
        let intruder_cfg = mesh[embedded::PEERS].clone();
        let run = tokio::spawn(async move { embedded::run_on(&sc, &mesh, rx, false).await });
        Platform {
            stop,
            run,
            keys,
            robot,
            intruder_cfg,
            _one_at_a_time: one,
        }
    }

    async fn intruder(&self) -> Intruder {
        Intruder::join(&self.intruder_cfg, &self.keys, &self.robot).await
    }

    /// Stops the services; they must shut down cleanly.
    async fn stop(self) -> embedded::Outcome {
        let _ = self.stop.send(true);
        tokio::time::timeout(Duration::from_secs(60), self.run)
            .await
            .expect("platform stops")
            .expect("join")
            .expect("platform ran")
    }
}

async fn admin_release(api: &ward_tests::DashApi) {
    let (status, v) = api
        .send("/api/v1/estop", serde_json::json!({"engaged": false}))
        .await;
    assert_eq!(status, 202, "admin release: {v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_e_stop_latches_and_only_a_sealed_fresh_release_frees_it() {
    let (_dir, dash) = ward_tests::dashboard("attacks-estop", &[("adm", Role::Admin, "admin-pw")]);
    let bound = dash.bound.clone();
    let mut sc = scenario(5, ControllerKind::Spid, 0.2, 1.0e6);
    sc.dashboard = Some(dash);
    let platform = Platform::start(sc);
    let (keys, robot) = (platform.keys.clone(), platform.robot.clone());
    let addr = {
        let t0 = Instant::now();
        loop {
            assert!(
                !platform.run.is_finished(),
                "the platform stopped during start-up"
            );
            if let Some(a) = bound.get() {
                break *a;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "dashboard not listening"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    };
    let api = ward_tests::DashApi::login(format!("http://{addr}"), "adm", "admin-pw").await;

    // DNS rebinding: the intruder's page on its own name, resolving to the
    // gateway, is not served even with the operator's cookie.
    let r = api
        .http
        .get(format!("{}/api/v1/state", api.base))
        .header(reqwest::header::HOST, "rebind.intruder.example")
        .header(reqwest::header::COOKIE, &api.cookie)
        .send()
        .await
        .expect("state");
    assert_eq!(r.status(), 421, "served for a foreign Host");

    let mut x = platform.intruder().await;
    let moving = |x: &Intruder| x.tel().filter(|t| t.v_mps > 0.3 && !t.estop);
    let stopped = |x: &Intruder| x.tel().filter(|t| t.estop && t.v_mps.abs() < 0.01);
    x.until("the robot drives", 90, moving).await;

    // The intruder stops the robot: obeyed.
    let t = x.tel().expect("tel").t_s;
    x.estop(true, t, None).await;
    let held = x
        .until("the intruder's stop brings the robot to rest", 10, stopped)
        .await;
    let rejected_before = held.rejected;

    // An unsealed release stamped 0 (the one that used to free it), one
    // sealed by the intruder's own key, and an unsealed mode change.
    let rogue = SealKey::from_secret([42; 32]);
    let t = x.tel().expect("tel").t_s;
    x.estop(false, 0.0, None).await;
    x.estop(false, t + 1.0, Some(&rogue)).await;
    x.set_mode(Mode::Autonomous, t + 1.0).await;
    let reasons = x
        .until("three refusals acknowledged", 10, |x| {
            let r = x.refused();
            (r.len() >= 3).then_some(r)
        })
        .await;
    assert!(
        reasons.iter().all(|r| r.starts_with("unauthorized")),
        "{reasons:?}"
    );
    assert!(reasons[0].contains("not sealed"), "{reasons:?}");
    assert!(reasons[1].contains("not trusted"), "{reasons:?}");
    tokio::time::sleep(Duration::from_secs(2)).await;
    let tel = x.tel().expect("tel");
    assert!(tel.estop && tel.v_mps.abs() < 0.01, "still held: {tel:?}");
    assert_eq!(tel.mode, Mode::Assisted, "the mode did not change");
    assert!(
        tel.rejected >= rejected_before + 3,
        "counted: {} → {}",
        rejected_before,
        tel.rejected
    );

    // The operator releases through the dashboard: the gateway seals it, the
    // robot takes it, and the intruder captures it off the bus.
    let captured_before = x.heard.lock().expect("heard").estops.len();
    admin_release(&api).await;
    x.until("the operator's sealed release frees the robot", 20, moving)
        .await;
    let sealed_release = {
        let h = x.heard.lock().expect("heard");
        h.estops[captured_before..]
            .iter()
            .find(|b| {
                decode::<EStop>(&keys.robot_estop(&robot), b)
                    .is_ok_and(|e| !e.body.engaged && e.body.seal.is_some())
            })
            .cloned()
            .expect("the gateway's sealed release crossed the bus")
    };
    let issued = decode::<EStop>(&keys.robot_estop(&robot), &sealed_release)
        .expect("decode")
        .body
        .issued_at_s;

    // Stopped again, with an engage stamped just before the captured release
    // (so only the nonce tells the replay), then the release replayed byte for byte.
    x.estop(true, issued - 0.05, None).await;
    x.until("stopped again", 10, stopped).await;
    let n = x.refused().len();
    x.put(&keys.robot_estop(&robot), sealed_release.clone())
        .await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let tel = x.tel().expect("tel");
    assert!(
        tel.estop && tel.v_mps.abs() < 0.01,
        "a replayed release freed the robot: {tel:?}"
    );
    // Replayed under the gateway's own name: its ack is the gateway's, so look at the robot's count.
    assert!(
        tel.rejected >= rejected_before + 4,
        "the replay was counted: {tel:?}"
    );
    assert_eq!(
        x.refused().len(),
        n,
        "no ack of the intruder's was produced by the replay"
    );
    let replay_ack = {
        let h = x.heard.lock().expect("heard");
        h.acks
            .iter()
            .rev()
            .find(|a| matches!(&a.outcome, AckOutcome::Rejected { reason } if reason.contains("replayed")))
            .cloned()
    };
    assert!(
        replay_ack.is_some(),
        "the replay was acknowledged as refused"
    );

    // The audit trail shows the refusals at the robot.
    let rows: Vec<serde_json::Value> =
        serde_json::from_value(api.get("/api/v1/audit?limit=200").await).expect("audit rows");
    let refusals = rows
        .iter()
        .filter(|r| r["kind"] == "authority" && r["user"] == SRC)
        .count();
    assert!(
        refusals >= 3,
        "audit rows of the intruder's refusals: {rows:?}"
    );

    // And the operator can still free it.
    admin_release(&api).await;
    x.until("the operator frees it again", 20, moving).await;
    platform.stop().await;
}

/// An intruder's weights — a valid network under the next version, and one
/// under `u64::MAX` that would block every later update — are refused: they
/// carry no seal of the learner the robot pins. The robot keeps driving its
/// last good policy, and counts both.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn weights_not_sealed_by_the_pinned_learner_never_drive() {
    let mut sc = scenario(6, ControllerKind::Ddpg, 0.2, 1.0e6);
    let (policy, seed) = ward::shipped::for_scenario(&sc.world.name)
        .expect("manifest")
        .expect("a policy is shipped for the busy ward");
    let shipped = policy.version;
    sc.policy = Some(policy.clone());
    sc.learner_seed = Some(seed);
    let platform = Platform::start(sc);
    let keys = platform.keys.clone();
    let x = platform.intruder().await;
    let before = x
        .until("the robot drives its shipped policy", 90, |x| {
            x.tel().filter(|t| t.policy_version == Some(shipped))
        })
        .await;
    let net = ward_rl::PolicyWeights::from_update(&policy)
        .and_then(|w| w.to_mlp())
        .expect("shipped weights");
    for version in [shipped + 1, u64::MAX] {
        let u = ward_rl::PolicyWeights::from_mlp(version, &policy.obs_layout, &net)
            .to_update(policy.stats);
        x.put(
            &keys.learner_policy(),
            encode("learner/main", version, before.t_s, &u),
        )
        .await;
    }
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        let t = x.tel().expect("tel");
        assert_eq!(t.policy_version, Some(shipped), "an unsealed policy drove");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let after = x
        .until("both counted", 10, |x| {
            x.tel().filter(|t| t.rejected >= before.rejected + 2)
        })
        .await;
    assert_eq!(after.policy_version, Some(shipped));
    platform.stop().await;
}

/// A flood of 10 000 IoT readings a second (each from a sensor never seen
/// before) and deeply nested CBOR on the robot's command keys: the robot
/// keeps its 10 Hz loop, an E-stop issued in the middle of the flood takes
/// effect on the next control tick, and the maps keyed by sensor stay bounded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_brakes_on_the_next_tick_through_an_iot_flood() {
    let platform = Platform::start(scenario(7, ControllerKind::Spid, 0.2, 1.0e6));
    let (keys, robot) = (platform.keys.clone(), platform.robot.clone());
    let mut x = platform.intruder().await;
    x.until("the robot drives", 90, |x| {
        x.tel().filter(|t| t.v_mps > 0.3)
    })
    .await;

    // Deeply nested CBOR (arrays 100 000 deep) on the keys the robot decodes.
    let nested: Vec<u8> = std::iter::repeat_n(0x81u8, 100_000).chain([0x00]).collect();
    let before = x.tel().expect("tel").rejected;
    for k in [
        keys.robot_estop(&robot),
        keys.robot_cmd(&robot),
        keys.hw_state(&robot),
    ] {
        x.put(&k, nested.clone()).await;
    }

    let rate_per_s = 10_000.0;
    let flood_s = 3.0;
    let t0 = Instant::now();
    let mut sent = 0u64;
    let mut estop_at: Option<(f64, Instant)> = None;
    while t0.elapsed().as_secs_f64() < flood_s {
        let due = (t0.elapsed().as_secs_f64() * rate_per_s) as u64;
        while sent < due {
            let sensor = Id::new(format!("flood-{sent}")).expect("id");
            let reading = ward_proto::IotReading {
                sensor: sensor.clone(),
                measured_at_s: 1.0,
                value: ward_proto::IotValue::Door { open_frac: 1.0 },
            };
            let key = keys.iot(ward_proto::SensorKind::Door, &sensor);
            x.put(&key, encode(SRC, sent, 1.0, &reading)).await;
            sent += 1;
        }
        if estop_at.is_none() && t0.elapsed().as_secs_f64() > flood_s / 2.0 {
            // The Ward clock now: the newest telemetry's stamp and its age (real time).
            let (t_s, at) = x.heard.lock().expect("heard").tel_at.expect("telemetry");
            let now_s = t_s + at.elapsed().as_secs_f64();
            x.estop(true, now_s, None).await;
            estop_at = Some((now_s, Instant::now()));
        }
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let achieved = sent as f64 / t0.elapsed().as_secs_f64();
    let (issued_s, _) = estop_at.expect("the E-stop was sent during the flood");
    let ack = x
        .until("the E-stop acknowledged", 10, |x| {
            x.heard
                .lock()
                .expect("heard")
                .acks
                .iter()
                .find(|a| a.cmd_src == SRC && (a.issued_at_s - issued_s).abs() < 1e-9)
                .cloned()
        })
        .await;
    let lag_s = ack.applied_at_s - issued_s;
    eprintln!(
        "flood of {sent} readings at {achieved:.0}/s; E-stop issued at {issued_s:.2} s applied at {:.2} s ({lag_s:.3} s)",
        ack.applied_at_s
    );
    assert!(
        achieved >= 0.8 * rate_per_s,
        "the flood reached only {achieved:.0}/s"
    );
    assert_eq!(ack.outcome, AckOutcome::Applied);
    // The next control tick is at most 0.1 s away; the stamp is read off telemetry.
    assert!(
        lag_s <= 0.25,
        "the E-stop took {lag_s:.3} s through the flood"
    );
    x.until("the robot at rest, its loop still running", 10, |x| {
        x.tel().filter(|t| t.estop && t.v_mps.abs() < 0.01)
    })
    .await;
    let t1 = x.tel().expect("tel").t_s;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let after = x.tel().expect("tel");
    assert!(
        after.t_s - t1 >= 0.5,
        "the control loop stalled: {t1} → {}",
        after.t_s
    );
    assert!(
        after.rejected >= before + 3,
        "nested CBOR counted: {before} → {}",
        after.rejected
    );
    platform.stop().await;
}

/// Every key expression the platform's services subscribe to, made concrete
/// (each wildcard chunk becomes `x1`), from the same trial's own tasks.
fn subscribed_keys(sc: &ward::trial::Trial) -> Vec<(&'static str, Vec<String>)> {
    use ward_runtime::Task;
    let tasks = sc.build(sc.world.mission()).expect("tasks");
    let learner = sc.learner().expect("learner");
    let concrete = |ks: Vec<String>| -> Vec<String> {
        ks.iter()
            .map(|k| {
                k.split('/')
                    .map(|c| if c.contains('*') { "x1" } else { c })
                    .collect::<Vec<_>>()
                    .join("/")
            })
            .collect()
    };
    vec![
        ("sim", concrete(tasks.sim.subscriptions())),
        ("sensors", concrete(tasks.sensors.subscriptions())),
        ("teleop", concrete(tasks.teleop.subscriptions())),
        ("agent", concrete(tasks.agent.subscriptions())),
        ("learner", concrete(learner.subscriptions())),
        (
            "netem",
            concrete(tasks.netem.map(|n| n.subscriptions()).unwrap_or_default()),
        ),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_oversize_and_nested_cbor_on_every_subscribed_key_is_refused_and_counted() {
    let mut sc = scenario(11, ControllerKind::Spid, 0.2, 1.0e6);
    sc.lockstep = false;
    let keys_of = subscribed_keys(&sc);
    let platform = Platform::start(sc);
    let mut x = platform.intruder().await;
    x.until("the robot drives", 90, |x| {
        x.tel().filter(|t| t.v_mps > 0.3)
    })
    .await;
    let t_before = x.tel().expect("tel").t_s;

    let garbage: Vec<u8> = (0..256u32).map(|i| (i * 97 % 251) as u8 | 0x1c).collect();
    // Past every message kind's bound (the largest is 1 MiB).
    let oversize = vec![0x40u8; 5 << 20];
    let nested: Vec<u8> = std::iter::repeat_n(0x81u8, 100_000).chain([0x00]).collect();
    let mut all: Vec<String> = keys_of.iter().flat_map(|(_, ks)| ks.clone()).collect();
    all.sort();
    all.dedup();
    assert!(all.len() >= 8, "too few subscribed keys found: {all:?}");
    for k in &all {
        // On telemetry-like keys an inbox keeps only the newest sample, so a
        // payload right behind another (or behind the services' own frames)
        // may replace it unseen, by design: there each goes three times,
        // spaced (the counts below are lower bounds).
        let tries = match lane_for(k) {
            Lane::Latest => 3,
            _ => 1,
        };
        for p in [&garbage, &oversize, &nested] {
            for _ in 0..tries {
                x.put(k, p.clone()).await;
                if tries > 1 {
                    tokio::time::sleep(Duration::from_millis(150)).await;
                }
            }
        }
    }
    eprintln!("3 bad payloads on each of {} keys: {all:?}", all.len());
    // Everyone still running: the robot's loop goes on and it still drives.
    x.until("the robot's loop runs on after the garbage", 20, |x| {
        x.tel().filter(|t| t.t_s > t_before + 3.0)
    })
    .await;
    x.until("the robot drives again", 60, |x| {
        x.tel().filter(|t| t.v_mps > 0.2)
    })
    .await;
    x.estop(true, x.tel().expect("tel").t_s + 0.5, None).await;
    x.until("an E-stop still brakes", 20, |x| {
        x.tel().filter(|t| t.estop)
    })
    .await;
    let out = platform.stop().await;
    let h = &out.handles;
    // The simulator decodes only the robot's actuation; its network
    // emulator forwards what it carries as bytes, as a network does.
    let sim_decodes = vec![keys_of[0].1[0].clone()];
    for (name, rej, ks) in [
        ("sim", &h.sim, &sim_decodes),
        ("sensors", &h.sensors, &keys_of[1].1),
        ("teleop", &h.teleop, &keys_of[2].1),
        ("agent", &h.agent, &keys_of[3].1),
    ] {
        // Each of its keys got three bad payloads; each refusal is counted.
        let want = 3 * ks.len() as u64;
        assert!(
            rej.total() >= want,
            "{name} counted {} refusals of the {want} bad payloads on {ks:?}: {:?}",
            rej.total(),
            rej.snapshot()
        );
        for reason in [
            ward_proto::RejectReason::Oversized,
            ward_proto::RejectReason::Malformed,
        ] {
            assert!(
                rej.get(reason) >= ks.len() as u64,
                "{name}: {:?}",
                rej.snapshot()
            );
        }
    }
}
