//! [`SimTask`]: world stepping and the scripted operators, for every robot
//! of the ward. It steps on its timer; in lockstep, once every robot agent
//! has answered the tick ([`ward_runtime::Lockstep`]).

use std::sync::{Arc, Mutex};

use ward_nav::Mission;
use ward_proto::{decode, Action, Actuation, FleetMember, FleetView, Id, Keys, OperatorCommand};
use ward_runtime::{Outbox, Rejections, Task, TaskId};
use ward_sim::camera::CameraParams;
use ward_sim::crowd::CrowdParams;
use ward_sim::doors::DoorParams;
use ward_sim::world::RobotStart;
use ward_sim::{OperatorParams, World, WorldConfig};

use crate::robot::RobotSlot;

/// Ticks without an actuation after which the simulated motor driver brakes.
pub const BODY_WATCHDOG_TICKS: u32 = 5;

/// Service name used for liveliness.
pub const SERVICE: &str = "sim";

/// One robot of the simulated ward: where it starts and who drives it.
#[derive(Debug, Clone)]
pub struct SimRobot {
    pub id: Id,
    /// Along the route's first leg from A, m.
    pub start_s_m: f64,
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

pub struct SimTask {
    id: TaskId,
    keys: Keys,
    cfg: SimConfig,
    world: World,
    robots: Vec<RobotSlot>,
    pub rejections: Rejections,
    done: bool,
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
        let robots = cfg
            .robots
            .iter()
            .enumerate()
            .map(|(i, r)| RobotSlot::new(&keys, r, i, &cfg, mission.clone()))
            .collect();
        let id = TaskId {
            service: Id::new(SERVICE)?,
            instance: cfg.instance.clone(),
        };
        Ok(SimTask {
            id,
            keys,
            world,
            robots,
            rejections: Rejections::default(),
            done: false,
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

    fn on_actuation(&mut self, i: usize, key: &str, payload: &[u8]) {
        match decode::<Actuation>(key, payload) {
            Ok(env) => self.robots[i].actuate(&env.body),
            Err(e) => self.rejections.reject("sim", key, &e),
        }
    }
}

impl Task for SimTask {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        self.robots
            .iter()
            .map(|r| r.key_actuation.clone())
            .collect()
    }

    fn on_start(&mut self, out: &mut Outbox) {
        self.emit_tick(out);
    }

    fn on_message(&mut self, key: &str, payload: &[u8], _out: &mut Outbox) {
        if let Some(i) = self.robots.iter().position(|r| r.key_actuation == key) {
            self.on_actuation(i, key, payload);
        }
    }

    fn timer_period_s(&self) -> Option<f64> {
        Some(ward_sim::TICK_S)
    }

    fn on_timer(&mut self, _now_s: f64, out: &mut Outbox) {
        if self.done {
            return;
        }
        for r in &mut self.robots {
            r.watchdog();
        }
        self.advance();
        if !self.done {
            self.emit_tick(out);
        }
    }

    fn finished(&self) -> bool {
        self.done
    }
}
