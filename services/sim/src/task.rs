//! [`SimTask`]: world stepping, scripted operator, delay lines, lockstep protocol.

use std::sync::{Arc, Mutex};

use ward_nav::Mission;
use ward_proto::{decode, Action, Actuation, Id, KeyKind, Keys, OperatorCommand, Watermark};
use ward_runtime::{Outbox, Rejections, Task, TaskId};
use ward_sim::camera::CameraParams;
use ward_sim::crowd::CrowdParams;
use ward_sim::doors::DoorParams;
use ward_sim::dynamics::DriveInput;
use ward_sim::{
    DelayLine, DelayProfile, OperatorParams, Phase, ScriptedOperator, World, WorldConfig,
};

/// Ticks without an actuation after which the simulated motor driver brakes.
pub const BODY_WATCHDOG_TICKS: u32 = 5;

/// Service name used for liveliness and watermarks.
pub const SERVICE: &str = "sim";

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub site: Id,
    pub instance: Id,
    pub robot: Id,
    pub seed: u64,
    pub uplink: DelayProfile,
    pub downlink: DelayProfile,
    pub operator: OperatorParams,
    pub crowd: CrowdParams,
    pub doors: DoorParams,
    pub camera: CameraParams,
    /// Step as soon as everyone has answered, not on a timer.
    pub lockstep: bool,
    /// Stop after this much simulated time.
    pub duration_s: Option<f64>,
    /// Stop once the operator has reached this many goals (episodes of training).
    pub stop_after_goals: Option<u32>,
    /// The teleop gateway instance whose watermarks gate lockstep ticks.
    pub teleop_instance: Id,
}

/// One tick of ground truth, as the metrics need it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    pub tick: u64,
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
    pub v_mps: f64,
    pub v_ref_mps: f64,
    /// The route's planned speed at the robot (Fig. 7's v_plan).
    pub v_plan_mps: f64,
    pub collisions: u32,
    pub clearance_m: f64,
    /// Time so far within `NEAR_PERSON_M` of a person, s.
    pub near_person_s: f64,
    pub goals_reached: u32,
}

/// The recorded run, shared with whoever started the task.
pub type Trace = Arc<Mutex<Vec<TickRecord>>>;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Lock {
    AwaitTeleop(u64),
    AwaitActuation(u64),
}

pub struct SimTask {
    id: TaskId,
    keys: Keys,
    cfg: SimConfig,
    world: World,
    operator: ScriptedOperator,
    up: DelayLine<(String, Vec<u8>)>,
    down: DelayLine<(String, Vec<u8>)>,
    lock: Lock,
    input: DriveInput,
    /// Ticks since the last actuation arrived (real-time runs).
    ticks_since_actuation: u32,
    last_v_ref: f64,
    goals: u32,
    last_phase_dwell: bool,
    trace: Trace,
    pub rejections: Rejections,
    done: bool,
    released: Vec<(String, Vec<u8>)>,
    key_actuation: String,
    teleop_sync: String,
}

impl SimTask {
    pub fn new(cfg: SimConfig, mission: Arc<Mission>) -> anyhow::Result<Self> {
        let keys = Keys::new(cfg.site.clone());
        let mut wc = WorldConfig::new(cfg.seed, cfg.robot.clone());
        wc.crowd = cfg.crowd.clone();
        wc.doors = cfg.doors.clone();
        wc.camera = cfg.camera.clone();
        let world = World::new(wc, mission.clone())?;
        let operator = ScriptedOperator::new(cfg.operator.clone(), mission, cfg.seed);
        let up = DelayLine::with_rng(
            cfg.uplink.clone(),
            ward_sim::rng::stream(cfg.seed, "netem/up"),
        )?;
        let down = DelayLine::with_rng(
            cfg.downlink.clone(),
            ward_sim::rng::stream(cfg.seed, "netem/down"),
        )?;
        let id = TaskId {
            service: Id::new(SERVICE)?,
            instance: cfg.instance.clone(),
        };
        Ok(SimTask {
            key_actuation: keys.hw_actuation(&cfg.robot),
            teleop_sync: keys.sync(&Id::new(ward_teleop_service_name())?, &cfg.teleop_instance),
            id,
            keys,
            world,
            operator,
            up,
            down,
            lock: Lock::AwaitTeleop(0),
            input: DriveInput::default(),
            ticks_since_actuation: 0,
            last_v_ref: 0.0,
            goals: 0,
            last_phase_dwell: false,
            trace: Arc::new(Mutex::new(Vec::new())),
            rejections: Rejections::default(),
            done: false,
            released: Vec::new(),
            cfg,
        })
    }

    /// The ground-truth trace this task records.
    pub fn trace(&self) -> Trace {
        self.trace.clone()
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn uplink_counters(&self) -> ward_sim::netem::DelayCounters {
        self.up.counters()
    }

    /// Publishes this tick: truth, the operator's intent, the body's state.
    fn emit_tick(&mut self, out: &mut Outbox) {
        let t = self.world.t_s();
        let truth = self.world.truth();
        let intent = self.operator.step(&truth);
        let dwelling = matches!(intent.phase, Phase::Dwelling { .. });
        if dwelling && !self.last_phase_dwell {
            self.goals += 1;
        }
        self.last_phase_dwell = dwelling;
        self.last_v_ref = intent.v_ref_mps;
        if let Some(r) = truth.robots.first() {
            if let Ok(mut tr) = self.trace.lock() {
                tr.push(TickRecord {
                    tick: truth.tick,
                    t_s: t,
                    x_m: r.pose.x_m,
                    y_m: r.pose.y_m,
                    theta_rad: r.pose.theta_rad,
                    v_mps: r.v_mps,
                    v_ref_mps: intent.v_ref_mps,
                    v_plan_mps: intent.v_plan_mps,
                    collisions: r.collisions,
                    clearance_m: r.min_clearance_m,
                    near_person_s: r.near_person_s,
                    goals_reached: self.goals,
                });
            }
        }
        out.publish(&self.keys.sim_truth(), t, &truth);
        let cmd = OperatorCommand {
            robot: self.cfg.robot.clone(),
            operator: "script".into(),
            issued_at_s: t,
            action: Action::Speed {
                v_mps: intent.v_ref_mps,
            },
            seal: None,
        };
        out.publish(&self.keys.sim_operator(&self.cfg.robot), t, &cmd);
        // Before the body's state: the agent's tick k sees frame k.
        if let Some(scan) = self.world.depth_scan() {
            out.publish(&self.keys.hw_depth(&self.cfg.robot), t, &scan);
        }
        let hw = self.world.hw_state();
        out.publish(&self.keys.hw_state(&self.cfg.robot), t, &hw);
    }

    /// Delivers whatever the network has due by now.
    fn release(&mut self, out: &mut Outbox) {
        let t = self.world.t_s();
        self.released.clear();
        self.up.pop_due(t, &mut self.released);
        self.down.pop_due(t, &mut self.released);
        for (k, p) in self.released.drain(..) {
            out.forward(k, p);
        }
    }

    fn advance(&mut self) {
        self.world.step(self.input);
        if let Some(d) = self.cfg.duration_s {
            if self.world.t_s() >= d - 1e-9 {
                self.done = true;
            }
        }
        if self.cfg.stop_after_goals.is_some_and(|n| self.goals >= n) {
            self.done = true;
        }
    }

    fn on_actuation(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        match decode::<Actuation>(key, payload) {
            Ok(env) => {
                self.input = DriveInput {
                    duty_l: env.body.duty[0],
                    duty_r: env.body.duty[1],
                    brake: env.body.brake,
                };
                self.ticks_since_actuation = 0;
                if let Lock::AwaitActuation(k) = self.lock {
                    if self.cfg.lockstep && env.body.tick == k {
                        self.advance();
                        if !self.done {
                            self.lock = Lock::AwaitTeleop(k + 1);
                            self.emit_tick(out);
                        }
                    }
                }
            }
            Err(e) => self.rejections.reject("sim", key, &e),
        }
    }

    fn on_teleop_sync(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        match decode::<Watermark>(key, payload) {
            Ok(env) => {
                if let Lock::AwaitTeleop(k) = self.lock {
                    if self.cfg.lockstep && env.body.tick >= k {
                        self.release(out);
                        out.publish(
                            &self.keys.sync(&self.id.service, &self.id.instance),
                            self.world.t_s(),
                            &Watermark {
                                service: self.id.service.clone(),
                                instance: self.id.instance.clone(),
                                tick: k,
                            },
                        );
                        self.lock = Lock::AwaitActuation(k);
                    }
                }
            }
            Err(e) => self.rejections.reject("sim", key, &e),
        }
    }
}

/// The teleop gateway's service name (kept here to avoid a dependency on it).
fn ward_teleop_service_name() -> &'static str {
    "teleop-gateway"
}

impl Task for SimTask {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        let mut s = vec![
            self.key_actuation.clone(),
            self.keys.all_netem_up(),
            self.keys.robot_telemetry(&self.cfg.robot),
            self.keys.robot_ack(&self.cfg.robot),
        ];
        if self.cfg.lockstep {
            s.push(self.teleop_sync.clone());
        }
        s
    }

    fn on_start(&mut self, out: &mut Outbox) {
        self.emit_tick(out);
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        if key == self.key_actuation {
            return self.on_actuation(key, payload, out);
        }
        if key == self.teleop_sync {
            return self.on_teleop_sync(key, payload, out);
        }
        let t = self.world.t_s();
        match Keys::parse(key).map(|p| p.kind) {
            Ok(KeyKind::NetemUp { rest }) => {
                // A network forwards bytes; it neither decodes nor judges them.
                let _ = self
                    .up
                    .push(t, (self.keys.unwrap_netem(&rest), payload.to_vec()));
            }
            Ok(KeyKind::RobotTelemetry { .. }) | Ok(KeyKind::RobotAck { .. }) => {
                if let Ok(down) = self.keys.netem_down(key) {
                    let _ = self.down.push(t, (down, payload.to_vec()));
                }
            }
            _ => {}
        }
        if !self.cfg.lockstep {
            // In real time a zero-delay link should not wait for the next tick.
            self.release(out);
        }
    }

    fn timer_period_s(&self) -> Option<f64> {
        if self.cfg.lockstep {
            None
        } else {
            Some(ward_sim::TICK_S)
        }
    }

    fn on_timer(&mut self, _now_s: f64, out: &mut Outbox) {
        if self.cfg.lockstep || self.done {
            return;
        }
        // The motor driver's own watchdog: with no command for half a second
        // (brain crashed, link lost) the body brakes instead of driving blind.
        self.ticks_since_actuation = self.ticks_since_actuation.saturating_add(1);
        if self.ticks_since_actuation > BODY_WATCHDOG_TICKS {
            self.input = DriveInput {
                duty_l: 0.0,
                duty_r: 0.0,
                brake: true,
            };
        }
        self.advance();
        self.release(out);
        if !self.done {
            self.emit_tick(out);
        }
    }

    fn finished(&self) -> bool {
        self.done
    }
}
