//! [`SimTask`]: world stepping, the scripted operators, the delay lines and
//! the lockstep protocol, for every robot of the ward.

use std::sync::{Arc, Mutex};

use ward_nav::Mission;
use ward_proto::{
    decode, Action, Actuation, FleetMember, FleetView, Id, KeyKind, Keys, OperatorCommand,
    Watermark,
};
use ward_runtime::{Outbox, Rejections, Task, TaskId};
use ward_sim::camera::CameraParams;
use ward_sim::crowd::CrowdParams;
use ward_sim::doors::DoorParams;
use ward_sim::world::RobotStart;
use ward_sim::{DelayProfile, OperatorParams, World, WorldConfig};

use crate::robot::RobotSlot;

/// Ticks without an actuation after which the simulated motor driver brakes.
pub const BODY_WATCHDOG_TICKS: u32 = 5;

/// Service name used for liveliness and watermarks.
pub const SERVICE: &str = "sim";

/// One robot of the simulated ward: where it starts, the network between it
/// and its operator, and the teleop gateway instance that drives it.
#[derive(Debug, Clone)]
pub struct SimRobot {
    pub id: Id,
    /// Along the route's first leg from A, m.
    pub start_s_m: f64,
    pub uplink: DelayProfile,
    pub downlink: DelayProfile,
    /// The teleop gateway instance whose watermarks gate lockstep ticks.
    pub teleop_instance: Id,
    /// Its scripted operator (none: [`SimConfig::operator`]).
    pub operator: Option<OperatorParams>,
}

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub site: Id,
    pub instance: Id,
    /// The robots, in order (at least one).
    pub robots: Vec<SimRobot>,
    pub seed: u64,
    pub operator: OperatorParams,
    pub crowd: CrowdParams,
    pub doors: DoorParams,
    pub camera: CameraParams,
    /// Step as soon as everyone has answered, not on a timer.
    pub lockstep: bool,
    /// Stop after this much simulated time.
    pub duration_s: Option<f64>,
    /// Stop once the operators have reached this many goals between them
    /// (episodes of training).
    pub stop_after_goals: Option<u32>,
}

/// One tick of one robot's ground truth, as the metrics need it.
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
    /// Of `collisions`, those with another robot.
    pub robot_collisions: u32,
    /// Smallest gap to another robot so far, outline to outline, m (1e6: none came near).
    pub robot_clearance_m: f64,
}

/// The recorded run of one robot, shared with whoever started the task.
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
    robots: Vec<RobotSlot>,
    lock: Lock,
    pub rejections: Rejections,
    done: bool,
    released: Vec<(String, Vec<u8>)>,
}

impl SimTask {
    pub fn new(cfg: SimConfig, mission: Arc<Mission>) -> anyhow::Result<Self> {
        let keys = Keys::new(cfg.site.clone());
        anyhow::ensure!(!cfg.robots.is_empty(), "the sim needs at least one robot");
        let mut wc = WorldConfig::new(cfg.seed, cfg.robots[0].id.clone());
        wc.robots = cfg
            .robots
            .iter()
            .map(|r| RobotStart {
                id: r.id.clone(),
                start_s_m: r.start_s_m,
            })
            .collect();
        wc.crowd = cfg.crowd.clone();
        wc.doors = cfg.doors.clone();
        wc.camera = cfg.camera.clone();
        let world = World::new(wc, mission.clone())?;
        let teleop = Id::new(ward_teleop_service_name())?;
        let robots = cfg
            .robots
            .iter()
            .enumerate()
            .map(|(i, r)| RobotSlot::new(&keys, &teleop, r, i, &cfg, mission.clone()))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let id = TaskId {
            service: Id::new(SERVICE)?,
            instance: cfg.instance.clone(),
        };
        Ok(SimTask {
            id,
            keys,
            world,
            robots,
            lock: Lock::AwaitTeleop(0),
            rejections: Rejections::default(),
            done: false,
            released: Vec::new(),
            cfg,
        })
    }

    /// The first robot's ground-truth trace.
    pub fn trace(&self) -> Trace {
        self.robots[0].trace.clone()
    }

    /// Every robot's ground-truth trace, in the config's order.
    pub fn traces(&self) -> Vec<Trace> {
        self.robots.iter().map(|r| r.trace.clone()).collect()
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The first robot's uplink counters.
    pub fn uplink_counters(&self) -> ward_sim::netem::DelayCounters {
        self.robots[0].up.counters()
    }

    /// Publishes this tick: truth, each operator's intent, each body's state.
    fn emit_tick(&mut self, out: &mut Outbox) {
        let t = self.world.t_s();
        let truth = self.world.truth();
        let mut cmds = Vec::with_capacity(self.robots.len());
        for slot in &mut self.robots {
            cmds.push(slot.observe(&truth));
        }
        out.publish(&self.keys.sim_truth(), t, &truth);
        for (i, v_ref_mps) in cmds.into_iter().enumerate() {
            let robot = self.robots[i].id.clone();
            let cmd = OperatorCommand {
                robot: robot.clone(),
                operator: "script".into(),
                issued_at_s: t,
                action: Action::Speed { v_mps: v_ref_mps },
                seal: None,
            };
            out.publish(&self.keys.sim_operator(&robot), t, &cmd);
            if truth.robots.len() > 1 {
                // The fleet's network: where the others are, before the body's state.
                let view = FleetView {
                    robot: robot.clone(),
                    tick: truth.tick,
                    t_s: t,
                    others: truth
                        .robots
                        .iter()
                        .filter(|r| r.robot != robot)
                        .map(|r| FleetMember {
                            robot: r.robot.clone(),
                            pose: r.pose,
                            v_mps: r.v_mps,
                        })
                        .collect(),
                };
                out.publish(&self.keys.hw_fleet(&robot), t, &view);
            }
            // Before the body's state: the agent's tick k sees frame k.
            if let Some(scan) = self.world.depth_scan(i) {
                out.publish(&self.keys.hw_depth(&robot), t, &scan);
            }
            let hw = self.world.hw_state(i);
            out.publish(&self.keys.hw_state(&robot), t, &hw);
        }
    }

    /// Delivers whatever the network has due by now.
    fn release(&mut self, out: &mut Outbox) {
        let t = self.world.t_s();
        self.released.clear();
        for slot in &mut self.robots {
            slot.up.pop_due(t, &mut self.released);
            slot.down.pop_due(t, &mut self.released);
        }
        for (k, p) in self.released.drain(..) {
            out.forward(k, p);
        }
    }

    fn advance(&mut self) {
        let inputs: Vec<_> = self.robots.iter().map(|r| r.input).collect();
        self.world.step(&inputs);
        if let Some(d) = self.cfg.duration_s {
            if self.world.t_s() >= d - 1e-9 {
                self.done = true;
            }
        }
        let goals: u32 = self.robots.iter().map(|r| r.goals).sum();
        if self.cfg.stop_after_goals.is_some_and(|n| goals >= n) {
            self.done = true;
        }
    }

    fn on_actuation(&mut self, i: usize, key: &str, payload: &[u8], out: &mut Outbox) {
        match decode::<Actuation>(key, payload) {
            Ok(env) => {
                let slot = &mut self.robots[i];
                slot.actuate(&env.body);
                if let Lock::AwaitActuation(k) = self.lock {
                    if self.cfg.lockstep && env.body.tick == k {
                        slot.acted = true;
                        if self.robots.iter().all(|r| r.acted) {
                            self.advance();
                            if !self.done {
                                self.robots.iter_mut().for_each(|r| r.synced = false);
                                self.lock = Lock::AwaitTeleop(k + 1);
                                self.emit_tick(out);
                            }
                        }
                    }
                }
            }
            Err(e) => self.rejections.reject("sim", key, &e),
        }
    }

    /// A teleop gateway's watermark; one gateway may drive several robots,
    /// and its watermark speaks for all of them.
    fn on_teleop_sync(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        match decode::<Watermark>(key, payload) {
            Ok(env) => {
                let Lock::AwaitTeleop(k) = self.lock else {
                    return;
                };
                if !(self.cfg.lockstep && env.body.tick >= k) {
                    return;
                }
                for r in self.robots.iter_mut().filter(|r| r.teleop_sync == key) {
                    r.synced = true;
                }
                if !self.robots.iter().all(|r| r.synced) {
                    return;
                }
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
                self.robots.iter_mut().for_each(|r| r.acted = false);
                self.lock = Lock::AwaitActuation(k);
            }
            Err(e) => self.rejections.reject("sim", key, &e),
        }
    }

    /// The robot slot a robot-addressed key belongs to (none: no robot of ours).
    fn slot_of(&self, robot: Option<&Id>) -> Option<usize> {
        robot.and_then(|id| self.robots.iter().position(|r| &r.id == id))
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
        let mut s = vec![self.keys.all_netem_up()];
        for r in &self.robots {
            s.push(r.key_actuation.clone());
            s.push(self.keys.robot_telemetry(&r.id));
            s.push(self.keys.robot_ack(&r.id));
        }
        if self.cfg.lockstep {
            for r in &self.robots {
                if !s.contains(&r.teleop_sync) {
                    s.push(r.teleop_sync.clone());
                }
            }
        }
        s
    }

    fn on_start(&mut self, out: &mut Outbox) {
        self.emit_tick(out);
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        if let Some(i) = self.robots.iter().position(|r| r.key_actuation == key) {
            return self.on_actuation(i, key, payload, out);
        }
        if self.robots.iter().any(|r| r.teleop_sync == key) {
            return self.on_teleop_sync(key, payload, out);
        }
        let t = self.world.t_s();
        match Keys::parse(key).map(|p| p.kind) {
            Ok(KeyKind::NetemUp { rest }) => {
                // A network forwards bytes; it neither decodes nor judges them.
                let inner = self.keys.unwrap_netem(&rest);
                let robot = Keys::parse(&inner)
                    .ok()
                    .and_then(|p| p.kind.robot().cloned());
                let i = self.slot_of(robot.as_ref()).unwrap_or(0);
                let _ = self.robots[i].up.push(t, (inner, payload.to_vec()));
            }
            Ok(kind @ (KeyKind::RobotTelemetry { .. } | KeyKind::RobotAck { .. })) => {
                if let (Some(i), Ok(down)) = (self.slot_of(kind.robot()), self.keys.netem_down(key))
                {
                    let _ = self.robots[i].down.push(t, (down, payload.to_vec()));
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
        for r in &mut self.robots {
            r.watchdog();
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
