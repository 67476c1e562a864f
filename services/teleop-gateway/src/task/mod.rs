//! The teleop gateway task: the operator's side on the bus. It takes operator
//! input — the scripted operator on `sim/operator/<robot>` in simulation, and
//! dashboard users through [`crate::state::Shared`] — validates it, and
//! publishes it as an [`OperatorCommand`] or [`EStop`] towards the robot:
//! through the emulated uplink (`netem/up/...`) in simulation, directly in a
//! deployment. While a human holds control the scripted operator yields.
//!
//! With a dashboard attached it also keeps the operator's view of the robot
//! (downlink telemetry, acks, IoT readings, policy updates, in simulation the
//! true people positions), audits every command it sends, matches the
//! robot's acks to the audit rows, and broadcasts a live frame per telemetry
//! frame. Without one (evaluation runs) it only forwards the scripted operator.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use ward_proto::{
    decode, AckOutcome, Action, CommandAck, Id, Keys, OperatorCommand, RejectReason, SealKey,
    Sealable, StationReply, StationRequest, Telemetry,
};
use ward_runtime::{Counter, Outbox, Rejections, Task, TaskId};

use crate::audit::AuditEvent;
use crate::control::{Control, Refusal};
use crate::dto::tick_frame;
use crate::predict::{PredictionLog, PredictiveDisplay};
use crate::script_trail::ScriptTrail;
use crate::state::{unix_now_s, Input, TaskLink, TelView, VRef, WardClock};

mod inputs;
mod station;
mod views;

pub const SERVICE: &str = "teleop-gateway";

/// The scripted operator's name in commands and the audit trail.
pub const SCRIPT_USER: &str = "script";

#[derive(Debug, Clone)]
pub struct TeleopConfig {
    pub site: Id,
    pub instance: Id,
    pub robot: Id,
    /// Send commands through the simulated network (`netem/up/...`).
    pub via_netem: bool,
    /// Take operator input from the scripted operator.
    pub scripted: bool,
    /// Ward time is the simulator's (read off the scripted operator's
    /// stamps), not Unix time.
    pub simulated_clock: bool,
    /// The operator key that seals E-stop releases and mode changes (the
    /// robot pins its public half); none: this gateway can stop the robot but
    /// not release it or change its mode.
    pub operator_key: Option<SealKey>,
}

pub struct TeleopGateway {
    id: TaskId,
    keys: Keys,
    cfg: TeleopConfig,
    cmd_key: String,
    estop_key: String,
    intent_key: String,
    telemetry_key: String,
    /// Every robot's telemetry (the dashboard's fleet view).
    fleet_telemetry_key: String,
    ack_key: String,
    /// Other stations' requests about this robot, and the answers to ours.
    station_request_key: String,
    station_reply_key: String,
    /// This robot's one control lease (the dashboard's, once attached).
    control: Arc<Mutex<Control>>,
    /// The Ward clock when no dashboard is attached (its view keeps it otherwise).
    clock: WardClock,
    relay: station::Relay,
    pub last_telemetry: Option<Telemetry>,
    pub rejections: Rejections,
    pub sent: Counter,
    link: Option<TaskLink>,
    /// Where the robot is now, predicted from its late reports.
    display: Option<PredictiveDisplay>,
    /// Other senders' releases and mode changes the robot refused.
    foreign_refused: u64,
    /// The scripted operator's open audit window.
    script_trail: ScriptTrail,
}

impl TeleopGateway {
    pub fn new(cfg: TeleopConfig) -> Result<Self, ward_proto::IdError> {
        let keys = Keys::new(cfg.site.clone());
        let up = |k: String| {
            if cfg.via_netem {
                keys.netem_up(&k).unwrap_or(k)
            } else {
                k
            }
        };
        let down = |k: String| {
            if cfg.via_netem {
                keys.netem_down(&k).unwrap_or(k)
            } else {
                k
            }
        };
        let cmd_key = up(keys.robot_cmd(&cfg.robot));
        Ok(TeleopGateway {
            script_trail: ScriptTrail::new(cmd_key.clone()),
            id: TaskId {
                service: Id::new(SERVICE)?,
                instance: cfg.instance.clone(),
            },
            intent_key: keys.sim_operator(&cfg.robot),
            cmd_key,
            estop_key: up(keys.robot_estop(&cfg.robot)),
            telemetry_key: down(keys.robot_telemetry(&cfg.robot)),
            fleet_telemetry_key: down(keys.all_telemetry()),
            ack_key: down(keys.robot_ack(&cfg.robot)),
            station_request_key: keys.station_request(&cfg.robot),
            station_reply_key: keys.station_reply(&cfg.robot),
            control: Arc::default(),
            clock: if cfg.simulated_clock {
                WardClock::simulated()
            } else {
                WardClock::unix()
            },
            relay: Default::default(),
            keys,
            cfg,
            last_telemetry: None,
            rejections: Rejections::default(),
            sent: Counter::default(),
            link: None,
            display: None,
            foreign_refused: 0,
        })
    }

    pub fn config(&self) -> &TeleopConfig {
        &self.cfg
    }

    /// Attaches a dashboard: from now on the task serves it (see the module doc).
    pub fn attach(&mut self, link: TaskLink) {
        self.control = Arc::clone(&link.shared.control);
        self.link = Some(link);
    }

    /// This robot's control lease.
    pub fn control(&self) -> MutexGuard<'_, Control> {
        self.control.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A stamp for a message this gateway issues (see [`WardClock::issue`]).
    fn issue_stamp(&mut self, now: Instant) -> Option<f64> {
        match &self.link {
            Some(l) => l.shared.view().clock.issue(now),
            None => self.clock.issue(now),
        }
    }

    /// Predicts where the robot is now on `mission`, for the dashboard
    /// (and, with `record`, once a second into the returned log).
    pub fn predict_on(
        &mut self,
        mission: Arc<ward_nav::Mission>,
        record: bool,
    ) -> Option<PredictionLog> {
        let d = PredictiveDisplay::new(mission, record);
        let log = d.log();
        self.display = Some(d);
        log
    }

    /// Detaches the dashboard (e.g. to release its audit handle at shutdown),
    /// closing the scripted operator's audit window.
    pub fn detach(&mut self) -> Option<TaskLink> {
        self.close_script_window();
        self.link.take()
    }

    /// Records the summary of the scripted operator's open window, if any.
    fn close_script_window(&mut self) {
        if let (Some(l), Some(e)) = (&self.link, self.script_trail.close()) {
            l.shared.audit.record(e);
        }
    }

    /// Sends one operator action to the robot (a mode change sealed, when this
    /// gateway holds an operator key); returns its envelope sequence number.
    pub fn submit(&mut self, operator: &str, now_s: f64, action: Action, out: &mut Outbox) -> u64 {
        let mut cmd = OperatorCommand {
            robot: self.cfg.robot.clone(),
            operator: operator.to_string(),
            issued_at_s: now_s,
            action,
            seal: None,
        };
        if matches!(action, Action::SetMode { .. }) {
            self.seal(&mut cmd);
        }
        let seq = out.publish_numbered(&self.cmd_key, now_s, &cmd);
        self.sent.inc();
        seq
    }

    /// Seals `msg` with the operator key, if this gateway holds one.
    /// Where an E-stop for `robot` goes (this gateway's own key for its robot).
    fn estop_key_of(&self, robot: &Id) -> String {
        if *robot == self.cfg.robot {
            return self.estop_key.clone();
        }
        let k = self.keys.robot_estop(robot);
        if self.cfg.via_netem {
            self.keys.netem_up(&k).unwrap_or(k)
        } else {
            k
        }
    }

    fn seal<T: Sealable>(&self, msg: &mut T) {
        if let Some(k) = &self.cfg.operator_key {
            k.seal(msg, rand::random());
        }
    }

    /// Refuses what the robot would refuse unsealed, when there is no key to seal it.
    fn check_sealable(&self, needs_seal: bool) -> Result<(), Refusal> {
        match (needs_seal, &self.cfg.operator_key) {
            (true, None) => Err(Refusal::NotReady(
                "this gateway holds no operator key (--operator-key): the robot takes an E-stop release or a mode change only when an operator key it trusts has sealed it".into(),
            )),
            _ => Ok(()),
        }
    }

    fn on_intent(&mut self, env: ward_proto::Envelope<OperatorCommand>, out: &mut Outbox) {
        let now = Instant::now();
        let c = env.body;
        // The scripted operator's stamp is the simulated time now.
        let wanted = self.link.is_some();
        let predicted = self
            .display
            .as_mut()
            .and_then(|d| d.tick(c.issued_at_s, wanted));
        if let (Some(l), Some(p)) = (&self.link, predicted) {
            l.shared.view().predicted = Some(p);
        }
        if let Some(l) = &self.link {
            l.shared.view().clock.observe(c.issued_at_s, now);
        }
        self.clock.observe(c.issued_at_s, now);
        let muted = self.control().human_driving();
        if muted {
            self.close_script_window();
            if let Some(l) = &self.link {
                l.shared.view().counts.script_muted += 1;
            }
        } else {
            let seq = self.submit(&c.operator, c.issued_at_s, c.action, out);
            if let Some(l) = &self.link {
                // The window's row is this command's record: committed before it leaves.
                let admit = self.script_trail.admit(seq, c.issued_at_s, &c.action);
                if let Some(e) = admit.close {
                    l.shared.audit.record(e);
                }
                if let Some(e) = admit.open {
                    l.shared.audit.record_durable(e);
                }
                let mut v = l.shared.view();
                v.counts.script_sent += 1;
                if let Some(r) = speed_of(&c.action) {
                    v.push_v_ref(VRef {
                        v_mps: r,
                        by: SCRIPT_USER.into(),
                        issued_at_s: c.issued_at_s,
                    });
                }
            }
        }
    }

    fn on_telemetry(&mut self, tel: Telemetry) {
        if let Some(d) = self.display.as_mut() {
            d.observe(&tel);
        }
        if let Some(l) = &self.link {
            let now = Instant::now();
            let frame = {
                let mut v = l.shared.view();
                let downlink_delay_s = v.clock.now_s(now).map(|n| n - tel.t_s);
                if let Some(p) = v
                    .clock
                    .now_s(now)
                    .and_then(|n| self.display.as_ref()?.predict(n))
                {
                    v.predicted = Some(p);
                }
                v.counts.telemetry += 1;
                v.fleet.observe(&tel, now, downlink_delay_s);
                v.telemetry = Some(TelView {
                    tel: tel.clone(),
                    received: now,
                    downlink_delay_s,
                });
                tick_frame(&v, now)
            };
            if let Some(f) = frame {
                // No dashboard connected is not an error.
                let _ = l.shared.frames.send(f.into());
            }
        }
        self.last_telemetry = Some(tel);
    }

    fn on_ack(&mut self, ack: CommandAck) {
        let Some(l) = &self.link else { return };
        let now = Instant::now();
        let outcome = match &ack.outcome {
            AckOutcome::Applied => "applied".to_string(),
            AckOutcome::Rejected { reason } => format!("rejected: {reason}"),
        };
        let acked_at_s = {
            let mut v = l.shared.view();
            v.counts.acks += 1;
            v.uplink_delay_s = Some(ack.applied_at_s - ack.issued_at_s);
            if let Some(h) = v.last_human.as_mut() {
                if h.seq == ack.cmd_seq && h.issued_at_s == ack.issued_at_s {
                    h.applied_at_s = Some(ack.applied_at_s);
                    h.outcome = Some(outcome.clone());
                }
            }
            v.clock.now_s(now).unwrap_or(ack.applied_at_s)
        };
        // Only this gateway's own messages have rows to update.
        if ack.cmd_src == self.id.src() {
            l.shared.audit.record(AuditEvent::Ack {
                seq: ack.cmd_seq,
                issued_at_s: ack.issued_at_s,
                applied_at_s: ack.applied_at_s,
                acked_at_s,
                outcome,
            });
        } else if let AckOutcome::Rejected { reason } = &ack.outcome {
            if reason.starts_with("unauthorized") {
                // Someone else's release or mode change, refused at the robot:
                // the first few, then every 1000th, so a flood cannot fill the trail.
                self.foreign_refused += 1;
                let n = self.foreign_refused;
                if n <= 5 || n % 1000 == 0 {
                    l.shared.audit.record(AuditEvent::Note {
                        user: ack.cmd_src.clone(),
                        role: None,
                        kind: "authority",
                        action: "refused at the robot".into(),
                        detail: serde_json::json!({
                            "src": ack.cmd_src,
                            "seq": ack.cmd_seq,
                            "issued_at_s": ack.issued_at_s,
                            "refused_so_far": n,
                        })
                        .to_string(),
                        outcome: format!("rejected: {reason}"),
                        wall_unix_s: unix_now_s(),
                    });
                }
            }
        }
    }
}

/// The speed an action asks for (a stop asks for 0).
fn speed_of(a: &Action) -> Option<f64> {
    match a {
        Action::Speed { v_mps } => Some(*v_mps),
        Action::Stop => Some(0.0),
        _ => None,
    }
}

impl Task for TeleopGateway {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        // With a dashboard, every robot's telemetry (its own among them: one
        // subscription, so each report arrives once).
        let mut s = vec![if self.link.is_some() {
            self.fleet_telemetry_key.clone()
        } else {
            self.telemetry_key.clone()
        }];
        if self.cfg.scripted {
            s.push(self.intent_key.clone());
        }
        s.push(self.station_request_key.clone());
        if self.link.is_some() {
            s.push(self.station_reply_key.clone());
            s.push(self.ack_key.clone());
            s.push(self.keys.all_iot());
            s.push(self.keys.learner_policy());
            s.push(self.keys.learner_rollout());
            if self.cfg.via_netem {
                s.push(self.keys.sim_truth());
            }
        }
        s
    }

    fn wake(&self) -> Option<Arc<tokio::sync::Notify>> {
        self.link.as_ref().map(|l| Arc::clone(&l.shared.wake))
    }

    fn on_wake(&mut self, out: &mut Outbox) {
        loop {
            let next = match &self.link {
                Some(l) => l.inbox.try_recv().ok(),
                None => None,
            };
            let Some(input) = next else { break };
            match input {
                Input::Station {
                    robot,
                    user,
                    role,
                    op,
                    reply,
                } => self.relay(robot, user, role, op, Some(reply), out),
                Input::UserGone { user } => self.user_gone(&user, out),
                input => self.on_input(input, out),
            }
        }
        self.station_upkeep(out);
    }

    /// The leases' clock: renewals out, lapses and unanswered relays here.
    fn timer_period_s(&self) -> Option<f64> {
        Some(station::UPKEEP_S)
    }

    fn on_timer(&mut self, _now_s: f64, out: &mut Outbox) {
        self.station_upkeep(out);
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        if key == self.station_request_key {
            match decode::<StationRequest>(key, payload) {
                Ok(env) => self.on_station_request(env, out),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if key == self.station_reply_key && self.link.is_some() {
            match decode::<StationReply>(key, payload) {
                Ok(env) => self.on_station_reply(env.body),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if key == self.intent_key {
            match decode::<OperatorCommand>(key, payload) {
                Ok(env) => self.on_intent(env, out),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if key == self.telemetry_key {
            match decode::<Telemetry>(&Keys::strip_netem(key), payload) {
                Ok(env) => self.on_telemetry(env.body),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if self.link.is_some() && views::is_telemetry(key) {
            match decode::<Telemetry>(&Keys::strip_netem(key), payload) {
                Ok(env) => self.on_fleet_telemetry(&env.body),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if key == self.ack_key && self.link.is_some() {
            match decode::<CommandAck>(&Keys::strip_netem(key), payload) {
                Ok(env) => self.on_ack(env.body),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if self.link.is_some() {
            self.on_view_message(key, payload);
        } else {
            self.rejections.reject_reason(
                SERVICE,
                key,
                RejectReason::KeyMismatch,
                "unexpected key",
            );
        }
    }
}
