//! What the teleop task and the HTTP side share: the operator's view of the
//! robot (latest downlink telemetry, acks, sensors, presence, policy), the
//! control lease, the Ward clock as the gateway knows it, the channel that
//! carries dashboard commands to the task, and the live frames the task
//! broadcasts to dashboards. Snapshot and frame building are pure functions
//! of the view.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use axum::extract::ws::Utf8Bytes;
use serde::Serialize;
use tokio::sync::{broadcast, oneshot, Notify};
use ward_proto::{
    Action, Id, IotReading, IotValue, PersonTruth, RobotTruth, Telemetry, TrainingStats,
};

use crate::audit::Audit;
pub use crate::banner::{driver, lateness, Driver, Lateness, LATE_S};
use crate::control::{Control, Refusal, Role};

/// A sensor reading older than this is shown as stale.
pub const STALE_S: f64 = 3.0;
/// Training-curve points kept.
pub const POLICY_HISTORY: usize = 1000;

pub fn unix_now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The Ward clock as the gateway knows it: Unix time in a deployment; in
/// simulation the simulated time, learnt from the simulator's undelayed
/// stamps (scripted intents, truth) and extrapolated in between.
#[derive(Debug, Clone)]
pub struct WardClock {
    sim: bool,
    anchor: Option<(f64, Instant)>,
    last_issued_s: f64,
}

impl WardClock {
    pub fn unix() -> Self {
        WardClock {
            sim: false,
            anchor: None,
            last_issued_s: 0.0,
        }
    }
    pub fn simulated() -> Self {
        WardClock {
            sim: true,
            ..WardClock::unix()
        }
    }
    pub fn is_sim(&self) -> bool {
        self.sim
    }
    /// A simulator stamp seen at `at` (only newer stamps move the anchor).
    pub fn observe(&mut self, stamp_s: f64, at: Instant) {
        if self.sim && stamp_s.is_finite() && self.anchor.is_none_or(|(s, _)| stamp_s > s) {
            self.anchor = Some((stamp_s, at));
        }
    }
    pub fn now_s(&self, at: Instant) -> Option<f64> {
        if !self.sim {
            return Some(unix_now_s());
        }
        self.anchor
            .map(|(s, t)| s + at.saturating_duration_since(t).as_secs_f64())
    }
    /// A stamp for a message the gateway issues: strictly increasing, so
    /// (`seq`, `issued_at_s`) names one message even across keys.
    pub fn issue(&mut self, at: Instant) -> Option<f64> {
        let now = self.now_s(at)?;
        let s = if now > self.last_issued_s {
            now
        } else {
            self.last_issued_s + 1e-6
        };
        self.last_issued_s = s;
        Some(s)
    }
}

#[derive(Debug, Clone)]
pub struct TelView {
    pub tel: Telemetry,
    pub received: Instant,
    /// Ward-clock time of arrival minus the robot's stamp, s.
    pub downlink_delay_s: Option<f64>,
}

/// The newest speed the operator side sent, and by whom: the operator's intent v_ref.
#[derive(Debug, Clone, Serialize)]
pub struct VRef {
    pub v_mps: f64,
    pub by: String,
    pub issued_at_s: f64,
}

/// The newest command a human sent, and what became of it.
#[derive(Debug, Clone, Serialize)]
pub struct HumanCmd {
    pub user: String,
    pub kind: &'static str,
    pub action: String,
    pub seq: u64,
    pub issued_at_s: f64,
    pub applied_at_s: Option<f64>,
    pub outcome: Option<String>,
}

#[derive(Debug, Clone)]
pub struct SensorView {
    pub reading: IotReading,
    pub received: Instant,
}

#[derive(Debug, Clone)]
pub struct TruthView {
    pub t_s: f64,
    pub people: Vec<PersonTruth>,
    pub robot: Option<RobotTruth>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Presence {
    pub service: String,
    pub instance: String,
    pub alive: bool,
    /// Unix time of the last change, s.
    pub since_unix_s: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct PolicyPoint {
    pub version: u64,
    pub received_unix_s: f64,
    #[serde(flatten)]
    pub stats: TrainingStats,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct Counts {
    pub telemetry: u64,
    pub script_sent: u64,
    /// Scripted intents not sent because a human held control.
    pub script_muted: u64,
    pub human_sent: u64,
    pub acks: u64,
    pub sensor_readings: u64,
    /// Readings of sensors beyond [`MAX_SENSORS`], not kept.
    pub sensors_ignored: u64,
    /// Login attempts turned away by the limiter (not checked, not audited one by one).
    pub login_throttled: u64,
    /// Requests refused for a `Host` that is not this server's (DNS rebinding).
    pub bad_host: u64,
    pub policies: u64,
}

/// Most sensors the dashboard's view keeps (their ids come from the bus).
pub const MAX_SENSORS: usize = 1024;

#[derive(Debug, Clone)]
pub struct View {
    pub clock: WardClock,
    pub telemetry: Option<TelView>,
    pub uplink_delay_s: Option<f64>,
    pub v_ref: Option<VRef>,
    /// (issued_at_s, v_mps) of recent speed commands, oldest first: v_ref as a function of time.
    pub v_ref_hist: VecDeque<(f64, f64)>,
    pub last_human: Option<HumanCmd>,
    pub sensors: BTreeMap<String, SensorView>,
    pub truth: Option<TruthView>,
    pub presence: BTreeMap<String, Presence>,
    pub policy: VecDeque<PolicyPoint>,
    /// Every robot's latest report.
    pub fleet: crate::fleet::FleetView,
    /// The learner's staged rollout, when it runs one.
    pub rollout: crate::rollout::RolloutView,
    pub counts: Counts,
    /// The scripted operator drives when no human holds control (simulation).
    pub scripted: bool,
    /// Where the robot is now by prediction from its late reports.
    pub predicted: Option<crate::predict::Prediction>,
    /// Simulation only: that prediction's distance from the truth, m.
    pub prediction_error_m: Option<f64>,
}

/// Speed commands remembered for [`View::v_ref_at`] (5 min of the scripted 10 Hz).
pub const V_REF_HISTORY: usize = 3000;

impl View {
    /// Records a speed the operator side sent.
    pub fn push_v_ref(&mut self, v: VRef) {
        if self
            .v_ref_hist
            .back()
            .is_none_or(|(t, _)| v.issued_at_s >= *t)
        {
            self.v_ref_hist.push_back((v.issued_at_s, v.v_mps));
            while self.v_ref_hist.len() > V_REF_HISTORY {
                self.v_ref_hist.pop_front();
            }
        }
        self.v_ref = Some(v);
    }

    /// The operator's intent at Ward time `t_s`: the newest speed sent at or before it.
    pub fn v_ref_at(&self, t_s: f64) -> Option<f64> {
        let i = self.v_ref_hist.partition_point(|(t, _)| *t <= t_s);
        if i == 0 {
            None
        } else {
            self.v_ref_hist.get(i - 1).map(|(_, v)| *v)
        }
    }

    pub fn new(clock: WardClock, scripted: bool) -> Self {
        View {
            clock,
            telemetry: None,
            uplink_delay_s: None,
            v_ref: None,
            v_ref_hist: VecDeque::new(),
            last_human: None,
            sensors: BTreeMap::new(),
            truth: None,
            presence: BTreeMap::new(),
            policy: VecDeque::new(),
            fleet: Default::default(),
            rollout: Default::default(),
            counts: Counts::default(),
            scripted,
            predicted: None,
            prediction_error_m: None,
        }
    }
}

/// What a dashboard asks the task to send.
#[derive(Debug)]
pub enum Input {
    Command {
        user: String,
        role: Role,
        action: Action,
        reply: oneshot::Sender<Result<Sent, Refusal>>,
    },
    EStop {
        user: String,
        role: Role,
        engaged: bool,
        /// Which robots: an engage may go to any robot of the fleet or all of
        /// them, a release only to this gateway's.
        scope: crate::control::EStopScope,
        reason: String,
        reply: oneshot::Sender<Result<Sent, Refusal>>,
    },
}

/// A message the task published for a dashboard user.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sent {
    pub seq: u64,
    pub issued_at_s: f64,
    pub key: String,
}

/// Everything shared between the teleop task and the HTTP server.
pub struct Shared {
    pub site: Id,
    pub robot: Id,
    pub view: Mutex<View>,
    pub control: Mutex<Control>,
    /// Live frames (JSON text) for every connected dashboard.
    pub frames: broadcast::Sender<Utf8Bytes>,
    inbox: mpsc::Sender<Input>,
    pub wake: Arc<Notify>,
    pub audit: Audit,
}

/// The task's end of the dashboard channel.
pub struct TaskLink {
    pub shared: Arc<Shared>,
    pub inbox: mpsc::Receiver<Input>,
}

impl Shared {
    pub fn new(site: Id, robot: Id, view: View, audit: Audit) -> TaskLink {
        let (tx, rx) = mpsc::channel();
        // Frames are for watching: a client too slow for 64 frames (6 s)
        // skips ahead instead of holding memory or the task back.
        let (frames, _) = broadcast::channel(64);
        TaskLink {
            shared: Arc::new(Shared {
                site,
                robot,
                view: Mutex::new(view),
                control: Mutex::new(Control::default()),
                frames,
                inbox: tx,
                wake: Arc::new(Notify::new()),
                audit,
            }),
            inbox: rx,
        }
    }

    /// Hands an input to the task; false once the task is gone.
    pub fn submit(&self, input: Input) -> bool {
        let ok = self.inbox.send(input).is_ok();
        self.wake.notify_one();
        ok
    }

    pub fn view(&self) -> std::sync::MutexGuard<'_, View> {
        self.view.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn control(&self) -> std::sync::MutexGuard<'_, Control> {
        self.control.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// `GET /api/v1/state`.
#[derive(Debug, Clone, Serialize)]
pub struct StateDto {
    pub site: String,
    pub robot: String,
    /// Ward clock now, s (simulated seconds in simulation), if known.
    pub now_s: Option<f64>,
    pub clock: &'static str,
    pub telemetry: Option<Telemetry>,
    /// Ward-clock age of that telemetry (now − its stamp), s.
    pub telemetry_age_s: Option<f64>,
    /// Wall time since it arrived here, s.
    pub telemetry_received_ago_s: Option<f64>,
    pub downlink_delay_s: Option<f64>,
    pub uplink_delay_s: Option<f64>,
    pub driver: Driver,
    pub v_ref: Option<VRef>,
    pub last_human_command: Option<HumanCmd>,
    pub lateness: Lateness,
    /// The predictive display: where the robot is now, and (simulation) how far off.
    pub predicted: Option<crate::predict::Prediction>,
    pub prediction_error_m: Option<f64>,
    pub counts: Counts,
    pub audit: AuditCounts,
}

/// The audit writer's counters for this gateway run (its rows carry `run`).
#[derive(Debug, Clone, Serialize)]
pub struct AuditCounts {
    pub run: String,
    /// Rows written (commands, E-stops, notes).
    pub written: u64,
    /// Robot acks matched to what they acknowledge (a command's row, a window of scripted ones).
    pub acks_matched: u64,
    /// Robot acks of nothing the trail holds (should stay 0).
    pub acks_unmatched: u64,
    /// Events that could not be written (each is in the log in full; should stay 0).
    pub failures: u64,
    /// Commands sent before their row was committed (writer slower than 250 ms; should stay 0).
    pub durable_timeouts: u64,
    /// Rows deleted past the retention (whole sealed segments).
    pub pruned: u64,
    /// Acks of scripted commands matched but not yet in a summary row (written within a minute).
    pub acks_pending: u64,
    /// The chain's last row, `ID:HASH` (keep it elsewhere; `ward audit verify --head` checks it).
    pub head: Option<String>,
}

pub fn state_dto(shared: &Shared, now: Instant) -> StateDto {
    let drv = {
        let c = shared.control();
        let scripted = shared.view().scripted;
        driver(&c, scripted)
    };
    let v = shared.view();
    let now_s = v.clock.now_s(now);
    let tel = v.telemetry.as_ref();
    let telemetry_age_s = tel.zip(now_s).map(|(t, n)| n - t.tel.t_s);
    let late = lateness(
        tel.map(|t| &t.tel),
        telemetry_age_s,
        v.uplink_delay_s,
        v.last_human.as_ref(),
        now_s,
        &drv,
    );
    StateDto {
        site: shared.site.to_string(),
        robot: shared.robot.to_string(),
        now_s,
        clock: if v.clock.is_sim() { "sim" } else { "unix" },
        telemetry: tel.map(|t| t.tel.clone()),
        telemetry_age_s,
        telemetry_received_ago_s: tel
            .map(|t| now.saturating_duration_since(t.received).as_secs_f64()),
        downlink_delay_s: tel.and_then(|t| t.downlink_delay_s),
        uplink_delay_s: v.uplink_delay_s,
        driver: drv,
        v_ref: v.v_ref.clone(),
        last_human_command: v.last_human.clone(),
        lateness: late,
        predicted: v.predicted,
        prediction_error_m: v.prediction_error_m,
        counts: v.counts.clone(),
        audit: AuditCounts {
            run: shared.audit.run().to_string(),
            written: shared.audit.counters.written.get(),
            acks_matched: shared.audit.counters.acks_matched.get(),
            acks_unmatched: shared.audit.counters.acks_unmatched.get(),
            failures: shared.audit.counters.failures.get(),
            durable_timeouts: shared.audit.counters.durable_timeouts.get(),
            pruned: shared.audit.counters.pruned.get(),
            acks_pending: shared.audit.counters.acks_pending(),
            head: shared.audit.head().map(|(id, h)| format!("{id}:{h}")),
        },
    }
}

/// One row of the sensor table.
#[derive(Debug, Clone, Serialize)]
pub struct SensorDto {
    pub sensor: String,
    pub kind: &'static str,
    /// `None` when the reader may not see it (a patient's vitals).
    pub value: Option<IotValue>,
    pub withheld: bool,
    pub measured_at_s: f64,
    /// Ward-clock age of the reading, s.
    pub age_s: Option<f64>,
    pub stale: bool,
}

/// The sensor table; vitals values only `with_vitals` (the rows stay, so
/// everyone sees the bedside monitor is alive).
pub fn sensors_dto(v: &View, now: Instant, with_vitals: bool) -> Vec<SensorDto> {
    let now_s = v.clock.now_s(now);
    v.sensors
        .values()
        .map(|s| {
            let age_s = now_s.map(|n| n - s.reading.measured_at_s);
            let withheld = !with_vitals && matches!(s.reading.value, IotValue::Vitals { .. });
            SensorDto {
                sensor: s.reading.sensor.to_string(),
                kind: s.reading.kind().as_str(),
                value: (!withheld).then(|| s.reading.value.clone()),
                withheld,
                measured_at_s: s.reading.measured_at_s,
                age_s,
                stale: age_s.is_none_or(|a| a > STALE_S),
            }
        })
        .collect()
}

/// The live frame sent to dashboards on every telemetry frame (10 Hz).
#[derive(Debug, Serialize)]
pub struct TickFrame<'a> {
    #[serde(rename = "type")]
    pub kind: &'static str,
    pub tick: u64,
    pub t_s: f64,
    pub now_s: Option<f64>,
    pub pose: ward_proto::Pose2,
    pub v_mps: f64,
    pub v_target_mps: f64,
    pub v_plan_mps: f64,
    /// The operator's intent at the robot's time `t_s` (what v should be, for the plot).
    pub v_ref_mps: Option<f64>,
    /// The operator side's newest speed command, now.
    pub v_ref_now_mps: Option<f64>,
    pub v_ref_by: Option<&'a str>,
    /// The newest command the robot has, and its age there.
    pub robot_cmd_v_mps: Option<f64>,
    pub robot_cmd_age_s: Option<f64>,
    pub downlink_delay_s: Option<f64>,
    pub uplink_delay_s: Option<f64>,
    pub controller: &'static str,
    pub mode: &'static str,
    pub goal: &'static str,
    pub route_s_m: f64,
    pub route_len_m: f64,
    pub estop: bool,
    pub safety: ward_proto::SafetyLimit,
    pub policy_version: Option<u64>,
    /// Simulation only: people and the robot's true pose now (undelayed).
    pub people: Vec<[f64; 2]>,
    pub truth_pose: Option<ward_proto::Pose2>,
    /// The robot now by prediction, how far ahead of the report, and (simulation) its error.
    pub predicted_pose: Option<ward_proto::Pose2>,
    pub predicted_ahead_s: Option<f64>,
    pub prediction_error_m: Option<f64>,
}

pub fn tick_frame(v: &View, now: Instant) -> Option<String> {
    let t = v.telemetry.as_ref()?;
    let tel = &t.tel;
    let f = TickFrame {
        kind: "tick",
        tick: tel.tick,
        t_s: tel.t_s,
        now_s: v.clock.now_s(now),
        pose: tel.pose,
        v_mps: tel.v_mps,
        v_target_mps: tel.v_target_mps,
        v_plan_mps: tel.v_plan_mps,
        v_ref_mps: v.v_ref_at(tel.t_s),
        v_ref_now_mps: v.v_ref.as_ref().map(|r| r.v_mps),
        v_ref_by: v.v_ref.as_ref().map(|r| r.by.as_str()),
        robot_cmd_v_mps: tel.last_cmd.map(|c| c.v_mps),
        robot_cmd_age_s: tel.last_cmd.map(|c| c.age_s),
        downlink_delay_s: t.downlink_delay_s,
        uplink_delay_s: v.uplink_delay_s,
        controller: tel.controller.as_str(),
        mode: crate::control::mode_str(tel.mode),
        goal: crate::control::goal_str(tel.goal),
        route_s_m: tel.route_s_m,
        route_len_m: tel.route_len_m,
        estop: tel.estop,
        safety: tel.safety,
        policy_version: tel.policy_version,
        people: v
            .truth
            .as_ref()
            .map(|tr| tr.people.iter().map(|p| [p.x_m, p.y_m]).collect())
            .unwrap_or_default(),
        truth_pose: v
            .truth
            .as_ref()
            .and_then(|tr| tr.robot.as_ref().map(|r| r.pose)),
        predicted_pose: v.predicted.map(|p| p.pose),
        predicted_ahead_s: v.predicted.map(|p| p.ahead_s),
        prediction_error_m: v.prediction_error_m,
    };
    serde_json::to_string(&f).ok()
}

/// What the gateway's tests build views from.
#[cfg(test)]
pub(crate) mod test_support {
    use ward_proto::{ControllerKind, Goal, Id, LastCommand, Mode, Pose2, SafetyLimit, Telemetry};

    /// Telemetry at t = 10 s, with a command `age` s old at the robot (if any).
    pub(crate) fn tel(age: Option<f64>) -> Telemetry {
        Telemetry {
            robot: Id::new("r1").expect("id"),
            tick: 1,
            t_s: 10.0,
            pose: Pose2::default(),
            v_mps: 0.5,
            v_target_mps: 0.5,
            v_plan_mps: 0.6,
            controller: ControllerKind::Spid,
            mode: Mode::Assisted,
            goal: Goal::B,
            route_s_m: 1.0,
            route_len_m: 95.0,
            last_cmd: age.map(|a| LastCommand {
                v_mps: 0.4,
                issued_at_s: 10.0 - a,
                age_s: a,
            }),
            estop: false,
            safety: SafetyLimit::None,
            policy_version: None,
            cmd_gaps: 0,
            rejected: 0,
            arbitration: None,
            run_started_s: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::tel;
    use super::*;

    #[test]
    fn sim_clock_extrapolates_and_issues_unique_stamps() {
        let t0 = Instant::now();
        let mut c = WardClock::simulated();
        assert_eq!(c.now_s(t0), None, "unknown until the simulator speaks");
        assert_eq!(c.issue(t0), None);
        c.observe(100.0, t0);
        c.observe(99.0, t0 + std::time::Duration::from_millis(50)); // older stamp: ignored
        let n = c
            .now_s(t0 + std::time::Duration::from_millis(500))
            .expect("known");
        assert!((n - 100.5).abs() < 1e-9);
        let a = c.issue(t0).expect("stamp");
        let b = c.issue(t0).expect("stamp");
        assert!(b > a, "strictly increasing");
        assert!(WardClock::unix().now_s(t0).expect("unix") > 1.0e9);
    }

    #[test]
    fn v_ref_is_looked_up_by_time() {
        let mut v = View::new(WardClock::simulated(), true);
        assert_eq!(v.v_ref_at(5.0), None);
        for (t, x) in [(1.0, 0.1), (2.0, 0.2), (3.0, 0.3)] {
            v.push_v_ref(VRef {
                v_mps: x,
                by: "s".into(),
                issued_at_s: t,
            });
        }
        assert_eq!(v.v_ref_at(0.5), None);
        assert_eq!(v.v_ref_at(2.0), Some(0.2));
        assert_eq!(v.v_ref_at(2.9), Some(0.2));
        assert_eq!(v.v_ref_at(99.0), Some(0.3));
        assert_eq!(v.v_ref.as_ref().map(|r| r.v_mps), Some(0.3));
    }

    #[test]
    fn tick_frame_is_json_with_the_plotted_fields() {
        let mut v = View::new(WardClock::simulated(), true);
        assert!(tick_frame(&v, Instant::now()).is_none());
        v.telemetry = Some(TelView {
            tel: tel(Some(1.0)),
            received: Instant::now(),
            downlink_delay_s: Some(0.5),
        });
        let f: serde_json::Value =
            serde_json::from_str(&tick_frame(&v, Instant::now()).expect("frame")).expect("json");
        for k in [
            "v_mps",
            "v_target_mps",
            "v_plan_mps",
            "v_ref_mps",
            "downlink_delay_s",
            "uplink_delay_s",
            "pose",
        ] {
            assert!(f.get(k).is_some(), "{k} missing in {f}");
        }
        assert_eq!(f["type"], "tick");
        assert_eq!(f["controller"], "spid");
    }
}
