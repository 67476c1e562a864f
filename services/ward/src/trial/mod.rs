//! One trial's configuration (its world scenario, seed, controller, delay)
//! and the tasks that make it: the sim's world and network emulator, the
//! sensor gateway, and a teleop gateway and a robot agent per robot, each
//! wired by the trial's [`Deployment`].
//! The same tasks run over Zenoh (`ward up`, tests) or in-process
//! (`ward eval`, `ward train`: [`inproc`]).

use std::sync::Arc;

use ward_nav::Mission;
use ward_proto::{ControllerKind, Id};
use ward_robot_agent::{AgentConfig, RobotAgent};
use ward_runtime::Lockstep;
use ward_sensor_gateway::{GatewayConfig, SensorGateway};
use ward_sim::scenario::Scenario as WorldScenario;
use ward_sim::DelayProfile;
use ward_sim_service::{NetemConfig, NetemLink, NetemTask, SimConfig, SimSensorDriver, SimTask};
use ward_teleop_gateway::TeleopGateway;

use crate::deployment::{main_id, Deployment, Network, Operators};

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
}

mod inproc;
#[cfg(test)]
mod tests;

pub use inproc::{Observed, Trained};
