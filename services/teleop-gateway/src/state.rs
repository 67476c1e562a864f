//! What the teleop task and the HTTP side share: the operator's view of the
//! robot (latest downlink telemetry, acks, sensors, presence, policy), the
//! control lease, the Ward clock as the gateway knows it, the channel that
//! carries dashboard commands to the task, and the live frames the task
//! broadcasts to dashboards. What is built from the view for the dashboard
//! (snapshots, frames) is in [`crate::dto`].

use std::collections::{BTreeMap, VecDeque};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use axum::extract::ws::Utf8Bytes;
use serde::Serialize;
use tokio::sync::{broadcast, oneshot, Notify};
use ward_proto::{
    Action, Id, IotReading, PersonTruth, RobotTruth, StationOp, Telemetry, TrainingStats,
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
    /// A request about another robot, relayed to that robot's home station
    /// (its own gateway), which holds its lease and sends to it.
    Station {
        robot: Id,
        user: String,
        role: Role,
        op: StationOp,
        reply: oneshot::Sender<Result<StationDone, Refusal>>,
    },
    /// A user has no session left: the leases they hold on other robots go back.
    UserGone { user: String },
}

/// What a robot's home station did for a relayed request.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationDone {
    /// Who drives that robot now.
    pub driver: Driver,
    /// What the home station sent to its robot, for a command or a release.
    pub sent: Option<Sent>,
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
    /// The robot's control lease; the task holds it too (requests from
    /// other stations take and renew it there).
    pub control: Arc<Mutex<Control>>,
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
                control: Arc::new(Mutex::new(Control::default())),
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

    /// `user` has no session left (logout, expiry, removal): drops their
    /// control of this robot, and tells the task to give back the leases
    /// they hold on other robots. True if they held this robot's.
    pub fn user_gone(&self, user: &str) -> bool {
        let held = self.control().drop_user(user);
        self.submit(Input::UserGone {
            user: user.to_string(),
        });
        held
    }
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
}
