//! One trial's configuration (its world scenario, seed, controller, delay)
//! and the tasks that make it: the sim's world and network emulator, the
//! sensor gateway, and a teleop gateway and a robot agent per robot, each
//! wired by the trial's [`Deployment`].
//! The same tasks run over Zenoh (`ward up`, tests) or in-process (`ward eval`).

use std::sync::Arc;

use ward_nav::Mission;
use ward_proto::{ControllerKind, Id};
use ward_robot_agent::{AgentConfig, RobotAgent};
use ward_runtime::{Lockstep, Task as _};
use ward_sensor_gateway::{GatewayConfig, SensorGateway};
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::DelayProfile;
use ward_sim_service::{NetemConfig, NetemLink, NetemTask, SimConfig, SimSensorDriver, SimTask};
use ward_teleop_gateway::predict::Prediction;
use ward_teleop_gateway::TeleopGateway;

use crate::deployment::{main_id, Deployment, Network, Operators};
use crate::drivers::{DriverTap, Drivers};

#[derive(Debug, Clone)]
pub struct Trial {
    /// The world: map and route, people, doors, the scripted operator, sensors.
    pub world: Arc<WorldScenario>,
    pub site: Id,
    pub robot: Id,
    pub seed: u64,
    pub controller: ControllerKind,
    pub uplink: DelayProfile,
    pub downlink: DelayProfile,
    /// The sim's network emulator between operators and robots, or none.
    pub network: Network,
    /// Who drives a robot no one at a dashboard holds.
    pub operators: Operators,
    /// Every service steps with the world's ticks ([`Deployment::lockstep`]).
    pub lockstep: bool,
    pub duration_s: Option<f64>,
    /// Stop once this many goals are reached (training episodes).
    pub stop_after_goals: Option<u32>,
    pub spid: ward_robot_agent::spid::SpidGains,
    /// The learner's checkpoint file (resumed from when present).
    pub learner_checkpoint: Option<std::path::PathBuf>,
    /// The learner starts from this seed checkpoint when no checkpoint file
    /// holds a run to resume (`ward up`: the shipped one).
    pub learner_seed: Option<std::sync::Arc<[u8]>>,
    /// `ddpg`: start from this policy (evaluation of a trained policy).
    pub policy: Option<ward_proto::PolicyUpdate>,
    /// `ddpg`: explore around the actor, for training (the seed is the trial's).
    pub explore: Option<ward_robot_agent::ddpg::Explore>,
    /// Serve the operator dashboard from the teleop gateway (real-time runs only).
    pub dashboard: Option<ward_teleop_gateway::DashboardConfig>,
    /// The learner's configuration (default: the paper's preset for the robot's observation).
    pub learner_cfg: Option<ward_learner::LearnerConfig>,
    /// Training: a line on stderr per policy the learner publishes.
    pub progress: bool,
    /// `ddpg`: where the robot keeps its last good policy.
    pub policy_store: Option<std::path::PathBuf>,
    /// The robot agent's own state folder (last good policy, experience spool),
    /// kept across restarts of the agent; none: nothing kept.
    pub agent_state_dir: Option<std::path::PathBuf>,
    /// `ddpg`: what it identifies of the operator from the late commands (default: all).
    pub operator: ward_robot_agent::config::OperatorModel,
    /// The robot keeps clear of people (`ward_robot_agent::separation`).
    pub separation: bool,
    /// Who seals what, and whom each service trusts ([`crate::keys::Trust`]).
    pub trust: crate::keys::Trust,
    /// Robots in the ward (none: the scenario's `[fleet]`).
    pub robots: Option<usize>,
    /// The learner's staged rollout starts each version at this robot
    /// (none: the first robot of a fleet; one robot: no staging).
    pub rollout_canary: Option<Id>,
    /// How long the canary drives a version before the rest get it, s.
    pub rollout_watch_s: f64,
}

impl Trial {
    pub fn new(seed: u64, controller: ControllerKind, delay: DelayProfile) -> Self {
        Trial {
            world: WorldScenario::busy(),
            site: Id::new("gh1").expect("literal id"),
            robot: Id::new("r1").expect("literal id"),
            seed,
            controller,
            downlink: delay.clone(),
            uplink: delay,
            network: Network::Emulated,
            operators: Operators::Scripted,
            lockstep: true,
            duration_s: Some(1800.0),
            stop_after_goals: None,
            spid: ward_robot_agent::spid::SpidGains::default(),
            learner_checkpoint: None,
            learner_seed: None,
            policy: None,
            explore: None,
            dashboard: None,
            learner_cfg: None,
            progress: false,
            policy_store: None,
            agent_state_dir: None,
            operator: Default::default(),
            separation: false,
            trust: crate::keys::Trust::default(),
            robots: None,
            rollout_canary: None,
            rollout_watch_s: ward_learner::RolloutConfig::new("r1").watch_s,
        }
    }

    /// How many robots drive in this trial.
    pub fn fleet_size(&self) -> usize {
        self.robots
            .unwrap_or(self.world.fleet.robots as usize)
            .max(1)
    }

    /// The fleet's robot ids: `r1`, `r2`, … `rN` when `robot` is one of
    /// them (every service of a deployment then agrees on the order whichever
    /// robot it is for), else `robot` first and then `r2`, `r3`, …
    pub fn fleet_ids(&self) -> anyhow::Result<Vec<Id>> {
        let n = self.fleet_size();
        let numbered = (1..=n)
            .map(|k| Id::new(format!("r{k}")))
            .collect::<Result<Vec<_>, _>>()?;
        if n > 1 && numbered.contains(&self.robot) {
            return Ok(numbered);
        }
        let mut ids = vec![self.robot.clone()];
        ids.extend(numbered.into_iter().skip(1));
        Ok(ids)
    }

    /// How this trial's services are wired.
    pub fn deployment(&self) -> Deployment {
        Deployment {
            site: self.site.clone(),
            network: self.network,
            operators: self.operators,
            lockstep: self.lockstep,
            simulated: true,
        }
    }

    /// The teleop gateway instance that drives robot `i`: `main` for the
    /// first (as with one robot), the robot's id for the others.
    fn teleop_instance(i: usize, robot: &Id) -> Id {
        match i {
            0 => main_id(),
            _ => robot.clone(),
        }
    }

    /// The learner service, with [`crate::train::learner_config`] unless set.
    pub fn learner(&self) -> anyhow::Result<ward_learner::LearnerTask> {
        ward_learner::LearnerTask::new(ward_learner::LearnerTaskConfig {
            site: self.site.clone(),
            instance: main_id(),
            learner: self
                .learner_cfg
                .clone()
                .unwrap_or_else(crate::train::learner_config),
            checkpoint: self.learner_checkpoint.clone(),
            seed: self.learner_seed.clone(),
            checkpoint_every_updates: 1000,
            checkpoint_every_batches: 6,
            max_updates_per_batch: 100,
            key: Some(self.trust.learner_key()),
            robots: self.trust.trusted_robots(&self.fleet_ids()?),
            rollout: self.rollout()?,
        })
    }

    /// A fleet's staged rollout: `rollout_canary` first (default: the first
    /// robot when there are several), watched for `rollout_watch_s`.
    fn rollout(&self) -> anyhow::Result<Option<ward_learner::RolloutConfig>> {
        let canary = match (&self.rollout_canary, self.fleet_size()) {
            (Some(c), _) => c.clone(),
            (None, 1) => return Ok(None),
            (None, _) => self.fleet_ids()?.swap_remove(0),
        };
        Ok(Some(
            ward_learner::RolloutConfig::new(canary.as_str()).with_watch_s(self.rollout_watch_s),
        ))
    }
}

pub struct Tasks {
    pub sim: Lockstep<SimTask>,
    /// The emulated network (none over a direct one).
    pub netem: Option<Lockstep<NetemTask>>,
    pub sensors: Lockstep<SensorGateway<SimSensorDriver>>,
    /// The trial's `robot`'s teleop gateway and agent (a service run alone runs these).
    pub teleop: Lockstep<TeleopGateway>,
    pub agent: Lockstep<RobotAgent>,
    /// The fleet's other robots, each with its own teleop gateway and agent.
    pub others: Vec<(Lockstep<TeleopGateway>, Lockstep<RobotAgent>)>,
}

impl Tasks {
    /// The tasks on an in-process bus, in a fixed order.
    pub fn into_bus(self) -> ward_runtime::InProc {
        let mut bus = ward_runtime::InProc::new();
        bus.add(Box::new(self.sim));
        if let Some(n) = self.netem {
            bus.add(Box::new(n));
        }
        bus.add(Box::new(self.sensors));
        bus.add(Box::new(self.teleop));
        bus.add(Box::new(self.agent));
        for (teleop, agent) in self.others {
            bus.add(Box::new(teleop));
            bus.add(Box::new(agent));
        }
        bus
    }
}

impl Trial {
    /// Every task of the trial.
    pub fn build(&self, mission: Arc<Mission>) -> anyhow::Result<Tasks> {
        let mission = self.driven(mission);
        let ids = self.fleet_ids()?;
        let mut pairs = ids
            .iter()
            .enumerate()
            .map(|(i, id)| self.robot_tasks(i, id, mission.clone()))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let (teleop, agent) = pairs.remove(self.own_index()?);
        Ok(Tasks {
            sim: self.world_task(mission.clone())?,
            netem: self.netem_task()?,
            sensors: self.sensor_task(mission)?,
            teleop,
            agent,
            others: pairs,
        })
    }

    /// The route the fleet drives: a fleet keeps right (every robot, its
    /// operator and its dashboard work on the lanes), so that robots meeting
    /// in a corridor pass.
    pub fn driven(&self, mission: Arc<Mission>) -> Arc<Mission> {
        match self.fleet_size() {
            1 => mission,
            _ => mission.fleet_lanes(),
        }
    }

    /// The simulated world and its scripted operators.
    pub fn world_task(&self, mission: Arc<Mission>) -> anyhow::Result<Lockstep<SimTask>> {
        let ids = self.fleet_ids()?;
        let robots = ids
            .iter()
            .enumerate()
            .map(|(i, id)| ward_sim_service::SimRobot {
                id: id.clone(),
                start_s_m: self.world.fleet.start_s_m(i),
                operator: self.world.fleet_operators.get(i).cloned(),
            })
            .collect();
        let sim = SimTask::new(
            SimConfig {
                site: self.site.clone(),
                instance: main_id(),
                robots,
                seed: self.seed,
                operator: self.world.operator.clone(),
                crowd: self.world.people.crowd(),
                doors: self.world.doors.params(),
                camera: self.world.camera.clone(),
                duration_s: self.duration_s,
                stop_after_goals: self.stop_after_goals,
            },
            mission,
        )?;
        self.deployment().world(sim, &ids)
    }

    /// The network emulator between each robot and its operator (none over a direct network).
    pub fn netem_task(&self) -> anyhow::Result<Option<Lockstep<NetemTask>>> {
        let ids = self.fleet_ids()?;
        let links = ids
            .iter()
            .enumerate()
            .map(|(i, id)| {
                let own = self.world.fleet.delay(i);
                NetemLink {
                    robot: id.clone(),
                    uplink: own.clone().unwrap_or_else(|| self.uplink.clone()),
                    downlink: own.unwrap_or_else(|| self.downlink.clone()),
                }
            })
            .collect();
        let teleops: Vec<Id> = ids
            .iter()
            .enumerate()
            .map(|(i, id)| Self::teleop_instance(i, id))
            .collect();
        self.deployment().netem(
            NetemConfig {
                site: self.site.clone(),
                instance: main_id(),
                links,
                seed: self.seed,
            },
            &teleops,
        )
    }

    /// The sensor gateway over the simulated ward's sensors.
    pub fn sensor_task(
        &self,
        mission: Arc<Mission>,
    ) -> anyhow::Result<Lockstep<SensorGateway<SimSensorDriver>>> {
        let keys = ward_proto::Keys::new(self.site.clone());
        let gw = SensorGateway::new(
            GatewayConfig {
                site: self.site.clone(),
                instance: main_id(),
                min_interval_s: 0.1,
            },
            SimSensorDriver::new(
                &keys,
                mission.layout.clone(),
                self.seed,
                self.world.sensors.periods(),
            ),
        )?;
        Ok(self.deployment().sensors(gw))
    }

    /// Robot `i`'s teleop gateway and agent.
    pub fn robot_tasks(
        &self,
        i: usize,
        robot: &Id,
        mission: Arc<Mission>,
    ) -> anyhow::Result<(Lockstep<TeleopGateway>, Lockstep<RobotAgent>)> {
        Ok((
            self.teleop_task(i, robot)?,
            self.agent_task(i, robot, mission)?,
        ))
    }

    /// Where the trial's own `robot` is in its fleet.
    pub fn own_index(&self) -> anyhow::Result<usize> {
        self.fleet_ids()?
            .iter()
            .position(|id| *id == self.robot)
            .ok_or_else(|| anyhow::anyhow!("robot {} is not in its fleet", self.robot))
    }

    /// Robot `i`'s teleop gateway.
    pub fn teleop_task(&self, i: usize, robot: &Id) -> anyhow::Result<Lockstep<TeleopGateway>> {
        let d = self.deployment();
        d.check()?;
        d.teleop(
            Self::teleop_instance(i, robot),
            robot.clone(),
            Some(self.trust.operator_key()),
        )
    }

    /// Robot `i`'s agent.
    pub fn agent_task(
        &self,
        i: usize,
        robot: &Id,
        mission: Arc<Mission>,
    ) -> anyhow::Result<Lockstep<RobotAgent>> {
        let mut acfg = AgentConfig::new(self.site.clone(), robot.clone(), self.controller);
        acfg.spid = self.spid.clone();
        acfg.initial_policy = self.policy.clone();
        // Each robot keeps its own last good policy: `policy.json`, `policy.r2.json`, …
        acfg.policy_store = self.policy_store.as_ref().map(|p| match i {
            0 => p.clone(),
            _ => p.with_extension(format!("{robot}.json")),
        });
        acfg.operator = self.operator;
        acfg.separation.enabled = self.separation;
        acfg.fleet = self.fleet_size() > 1;
        acfg.trusted_operators = self.trust.trusted_operators();
        acfg.trusted_learners = self.trust.trusted_learners();
        acfg.robot_key = Some(self.trust.robot_key());
        if let Some(d) = self.agent_state_dir.as_ref().map(|d| match i {
            0 => d.clone(),
            _ => d.join(robot.as_str()),
        }) {
            acfg.estop_store = Some(d.join("estop.json"));
            acfg.policy_store = Some(d.join("policy.json"));
            acfg.experience_spool = Some(d.join("experience"));
        }
        acfg.explore = self.explore.map(|x| ward_robot_agent::ddpg::Explore {
            seed: (self.seed ^ 0x5eed).wrapping_add(i as u64),
            ..x
        });
        self.deployment().agent(
            RobotAgent::new(acfg, mission)?,
            &Self::teleop_instance(i, robot),
        )
    }

    /// Runs the trial in-process (lockstep) and returns the ground-truth trace.
    pub fn run_inproc(
        &self,
        mission: Arc<Mission>,
    ) -> anyhow::Result<Vec<ward_sim_service::TickRecord>> {
        Ok(self.run_lockstep(mission, false, false)?.trace)
    }

    /// [`Trial::run_inproc`], with who drove tallied from the robot's
    /// telemetry and (`predict`) the operator side's predictive display
    /// logged once a second: where it put the robot at each time.
    pub fn run_inproc_observed(
        &self,
        mission: Arc<Mission>,
        predict: bool,
    ) -> anyhow::Result<Observed> {
        self.run_lockstep(mission, predict, true)
    }

    fn run_lockstep(
        &self,
        mission: Arc<Mission>,
        predict: bool,
        tally: bool,
    ) -> anyhow::Result<Observed> {
        let mut s = self.clone();
        s.lockstep = true;
        let mut tasks = s.build(Arc::clone(&mission))?;
        let log = predict
            .then(|| tasks.teleop.predict_on(mission, true))
            .flatten();
        let trace = tasks.sim.trace();
        let traces = tasks.sim.traces();
        let ids = s.fleet_ids()?;
        let mut bus = tasks.into_bus();
        let tally = match tally {
            true => {
                let telemetry = ward_proto::Keys::new(s.site.clone()).robot_telemetry(&s.robot);
                let (tap, tally) = DriverTap::new(telemetry)?;
                bus.add(Box::new(tap));
                Some(tally)
            }
            false => None,
        };
        bus.start();
        bus.run();
        let out = trace
            .lock()
            .map_err(|_| anyhow::anyhow!("trace lock poisoned"))?
            .clone();
        let predictions = match log {
            Some(l) => l
                .lock()
                .map_err(|_| anyhow::anyhow!("prediction log poisoned"))?
                .clone(),
            None => Vec::new(),
        };
        let mut fleet = Vec::with_capacity(traces.len());
        for (id, t) in ids.iter().zip(&traces) {
            let t = t
                .lock()
                .map_err(|_| anyhow::anyhow!("trace lock poisoned"))?
                .clone();
            fleet.push((id.to_string(), t));
        }
        Ok(Observed {
            trace: out,
            fleet,
            predictions,
            drivers: tally.and_then(|t| t.drivers()),
        })
    }
}

/// What an observed in-process run leaves behind.
pub struct Observed {
    /// Ground truth, tick by tick (the first robot's).
    pub trace: Vec<ward_sim_service::TickRecord>,
    /// Every robot's ground truth, by robot id, in the fleet's order.
    pub fleet: Vec<(String, Vec<ward_sim_service::TickRecord>)>,
    /// The predictive display's log (empty unless asked for).
    pub predictions: Vec<Prediction>,
    /// Who drove (none: the controller reports no arbitration).
    pub drivers: Option<Drivers>,
}

/// Keeps the newest policy the learner published.
struct PolicyTap {
    id: ward_runtime::TaskId,
    key: String,
    last: std::sync::Arc<std::sync::Mutex<Option<ward_proto::PolicyUpdate>>>,
    progress: bool,
}

impl ward_runtime::Task for PolicyTap {
    fn id(&self) -> &ward_runtime::TaskId {
        &self.id
    }
    fn subscriptions(&self) -> Vec<String> {
        vec![self.key.clone()]
    }
    fn on_message(&mut self, key: &str, payload: &[u8], _out: &mut ward_runtime::Outbox) {
        if let Ok(env) = ward_proto::decode::<ward_proto::PolicyUpdate>(key, payload) {
            if self.progress {
                let st = &env.body.stats;
                eprintln!(
                    "  t={:>6.0}s policy v{:<3} episodes {:>3} transitions {:>6} updates {:>6} avg reward {:>7.3} avg Q {:>7.3}",
                    env.stamp_s, env.body.version, st.episodes, st.transitions, st.updates, st.avg_reward, st.avg_q
                );
            }
            if let Ok(mut l) = self.last.lock() {
                *l = Some(env.body);
            }
        }
    }
}

/// Runs a task on the bus while the caller keeps a handle on it.
struct Shared<T: ward_runtime::Task> {
    id: ward_runtime::TaskId,
    inner: std::sync::Arc<std::sync::Mutex<T>>,
}

impl<T: ward_runtime::Task> ward_runtime::Task for Shared<T> {
    fn id(&self) -> &ward_runtime::TaskId {
        &self.id
    }
    fn subscriptions(&self) -> Vec<String> {
        self.inner
            .lock()
            .map(|t| t.subscriptions())
            .unwrap_or_default()
    }
    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut ward_runtime::Outbox) {
        if let Ok(mut t) = self.inner.lock() {
            t.on_message(key, payload, out);
        }
    }
    fn on_start(&mut self, out: &mut ward_runtime::Outbox) {
        if let Ok(mut t) = self.inner.lock() {
            t.on_start(out);
        }
    }
}

/// What online training leaves behind.
pub struct Trained {
    /// The last policy the learner published (none: it never published).
    pub policy: Option<ward_proto::PolicyUpdate>,
    /// The learner after training (its per-episode statistics, counters).
    pub learner: ward_learner::LearnerTask,
    /// Ground truth of the training run.
    pub trace: Vec<ward_sim_service::TickRecord>,
}

impl Trial {
    /// Trains `ddpg` online (learner and robot agent on the in-process bus,
    /// exactly as deployed), exploring, until `duration_s` or
    /// `stop_after_goals`; returns the last policy the learner published.
    pub fn train_inproc(&self, mission: Arc<Mission>) -> anyhow::Result<Trained> {
        let mut s = self.clone();
        s.lockstep = true;
        s.controller = ControllerKind::Ddpg;
        let tasks = s.build(mission)?;
        let trace = tasks.sim.trace();
        let learner = std::sync::Arc::new(std::sync::Mutex::new(s.learner()?));
        let learner_id = learner
            .lock()
            .map_err(|_| anyhow::anyhow!("learner lock poisoned"))?
            .id()
            .clone();
        let last = std::sync::Arc::new(std::sync::Mutex::new(None));
        let mut bus = tasks.into_bus();
        bus.add(Box::new(Shared {
            id: learner_id,
            inner: learner.clone(),
        }));
        bus.add(Box::new(PolicyTap {
            id: ward_runtime::TaskId::new("policy-tap", "eval")?,
            key: ward_proto::Keys::new(s.site.clone()).learner_policy(),
            last: last.clone(),
            progress: s.progress,
        }));
        bus.start();
        bus.run();
        drop(bus);
        let policy = last
            .lock()
            .map_err(|_| anyhow::anyhow!("policy lock poisoned"))?
            .clone();
        let learner = std::sync::Arc::try_unwrap(learner)
            .map_err(|_| anyhow::anyhow!("learner still shared"))?
            .into_inner()
            .map_err(|_| anyhow::anyhow!("learner lock poisoned"))?;
        let trace = trace
            .lock()
            .map_err(|_| anyhow::anyhow!("trace lock poisoned"))?
            .clone();
        Ok(Trained {
            policy,
            learner,
            trace,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(robot: &str, robots: usize) -> Trial {
        let mut t = Trial::new(1, ControllerKind::Spid, DelayProfile::constant(0.0));
        t.robot = Id::new(robot).expect("id");
        t.robots = Some(robots);
        t
    }

    fn ids(t: &Trial) -> Vec<String> {
        t.fleet_ids()
            .expect("ids")
            .iter()
            .map(|r| r.to_string())
            .collect()
    }

    /// Every service of a deployment, whichever robot it is for, sees the
    /// fleet in one order; a service run alone runs its own robot's tasks.
    #[test]
    fn every_robot_s_services_agree_on_the_fleet_and_run_their_own_robot() {
        for robot in ["r1", "r2", "r3"] {
            assert_eq!(ids(&trial(robot, 3)), ["r1", "r2", "r3"], "{robot}");
        }
        assert_eq!(ids(&trial("alpha", 3)), ["alpha", "r2", "r3"]);
        assert_eq!(ids(&trial("r7", 1)), ["r7"]);
        let t = trial("r2", 3);
        let tasks = t.build(t.world.mission()).expect("build");
        assert_eq!(tasks.agent.id().instance.as_str(), "r2");
        assert_eq!(tasks.teleop.id().instance.as_str(), "r2");
        let others: Vec<&str> = tasks
            .others
            .iter()
            .map(|(_, a)| a.id().instance.as_str())
            .collect();
        assert_eq!(others, ["r1", "r3"]);
        assert_eq!(
            tasks.others[0].0.id().instance.as_str(),
            "main",
            "r1's teleop gateway is the fleet's first, `main`"
        );
        assert_eq!(t.rollout().expect("rollout").expect("staged").canary, "r1");
    }

    /// Without the emulator the gateways publish on the robots' own keys and,
    /// in lockstep, each agent waits for its gateway's watermark instead of
    /// the network's: a zero-delay emulated link and a direct one drive the
    /// same trajectory, tick for tick.
    #[test]
    fn a_direct_network_drives_as_a_zero_delay_emulated_one() {
        let mut t = trial("r1", 1);
        t.duration_s = Some(30.0);
        let emulated = t.run_inproc(t.world.mission()).expect("emulated run");
        t.network = Network::Direct;
        assert!(t.build(t.world.mission()).expect("build").netem.is_none());
        let direct = t.run_inproc(t.world.mission()).expect("direct run");
        assert_eq!(direct.len(), 300, "30 s at 10 Hz");
        assert_eq!(emulated, direct);
        let moved = direct[299].x_m - direct[0].x_m;
        assert!(moved.abs() > 5.0, "the robot drove ({moved:.1} m)");
        t.operators = Operators::People;
        assert!(
            t.build(t.world.mission()).is_err(),
            "lockstep needs the script"
        );
    }
}
