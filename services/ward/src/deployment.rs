//! [`Deployment`]: how a deployment's services are wired, apart from the
//! world they drive in (the simulation's [`Trial`](crate::trial::Trial)):
//! whether commands cross the sim's emulated network or go straight to the
//! robots, who drives a robot no one holds, and whether every service steps
//! in lockstep with the world. It is the composition root: it hands each
//! service its keys and wraps it in its part of the lockstep handshake
//! ([`Lockstep`]), so that the services themselves know none of it.

use ward_proto::{Id, Keys};
use ward_robot_agent::RobotAgent;
use ward_runtime::lockstep::{Clock, Inputs};
use ward_runtime::{Lockstep, LockstepSpec, Task, TaskId};
use ward_sensor_gateway::{SensorDriver, SensorGateway};
use ward_sim_service::{NetemConfig, NetemTask, SimTask};
use ward_teleop_gateway::{TeleopConfig, TeleopGateway};

/// Where a link's delay comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Network {
    /// The sim's network emulator delays every command and report.
    Emulated,
    /// The bus itself: commands and reports go straight between gateway and robot.
    Direct,
}

/// Who drives a robot that no one at a dashboard holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Operators {
    /// The sim's scripted operator, through the robot's teleop gateway.
    Scripted,
    /// No one: only people at a dashboard drive.
    People,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Deployment {
    pub site: Id,
    pub network: Network,
    pub operators: Operators,
    /// Every service steps with the world's ticks, not on wall time
    /// (evaluation, training, tests): a run is the same over any bus.
    pub lockstep: bool,
    /// The ward is the simulator's: Ward time is its clock, not Unix time.
    pub simulated: bool,
}

/// The instance every one-per-site service runs as.
pub fn main_id() -> Id {
    Id::new("main").expect("literal id")
}

fn task_id(service: &str, instance: &Id) -> anyhow::Result<TaskId> {
    Ok(TaskId {
        service: Id::new(service)?,
        instance: instance.clone(),
    })
}

/// A task that waits for no one and marks the tick of each message on
/// `clock` once it has handled it (a source of the tick's data).
fn marks_each(clock: String) -> LockstepSpec {
    LockstepSpec {
        clock: Clock::Key(clock),
        upstreams: Vec::new(),
        lag: 0,
        inputs: Inputs::AsTheyCome,
        hold_only: None,
        mark: true,
        tick_s: ward_sim::TICK_S,
    }
}

impl Deployment {
    /// The simulation's shape: emulated network, scripted operators, lockstep.
    pub fn simulated(site: Id) -> Self {
        Deployment {
            site,
            network: Network::Emulated,
            operators: Operators::Scripted,
            lockstep: true,
            simulated: true,
        }
    }

    /// Lockstep needs a clock every service can follow: the scripted operators'.
    pub fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            !(self.lockstep && self.operators == Operators::People),
            "lockstep runs need the scripted operators: people drive on wall time"
        );
        Ok(())
    }

    fn step<T: Task>(&self, task: T, spec: impl FnOnce() -> LockstepSpec) -> Lockstep<T> {
        match self.lockstep {
            true => Lockstep::new(task, &self.site, Some(spec())),
            false => Lockstep::real_time(task),
        }
    }

    /// The world steps once every robot agent has answered the tick.
    pub fn world(&self, sim: SimTask, robots: &[Id]) -> anyhow::Result<Lockstep<SimTask>> {
        let agents = robots
            .iter()
            .map(|r| task_id(ward_robot_agent::SERVICE, r))
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(self.step(sim, || LockstepSpec {
            clock: Clock::Ticks,
            upstreams: agents,
            lag: 1,
            inputs: Inputs::AsTheyCome,
            hold_only: None,
            mark: false,
            tick_s: ward_sim::TICK_S,
        }))
    }

    /// The emulated network (none over a direct one) steps once every teleop
    /// gateway has sent the tick's commands: the commands sent for a tick
    /// enter the uplink at that tick; the robots' reports enter the downlink
    /// as they come, at the tick they were made in.
    pub fn netem(
        &self,
        cfg: NetemConfig,
        teleops: &[Id],
    ) -> anyhow::Result<Option<Lockstep<NetemTask>>> {
        if self.network == Network::Direct {
            return Ok(None);
        }
        let gateways = teleops
            .iter()
            .map(|t| task_id(ward_teleop_gateway::SERVICE, t))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let netem = NetemTask::new(cfg)?;
        let all_up = Keys::new(self.site.clone()).all_netem_up();
        let up = all_up.trim_end_matches("**").to_string();
        Ok(Some(self.step(netem, || LockstepSpec {
            clock: Clock::Ticks,
            upstreams: gateways,
            lag: 0,
            inputs: Inputs::AfterTheTick,
            hold_only: Some(up),
            mark: true,
            tick_s: ward_sim::TICK_S,
        })))
    }

    /// The sensor gateway marks each truth frame's tick once its readings are out.
    pub fn sensors<D: SensorDriver>(&self, gw: SensorGateway<D>) -> Lockstep<SensorGateway<D>> {
        let truth = Keys::new(self.site.clone()).sim_truth();
        self.step(gw, || marks_each(truth))
    }

    /// A teleop gateway for `robot`: on the emulated network's keys or the
    /// robot's own, forwarding the scripted operator or not; it marks each
    /// intent's tick once the command is sent.
    pub fn teleop(
        &self,
        instance: Id,
        robot: Id,
        operator_key: Option<ward_proto::SealKey>,
    ) -> anyhow::Result<Lockstep<TeleopGateway>> {
        let intent = Keys::new(self.site.clone()).sim_operator(&robot);
        let gw = TeleopGateway::new(TeleopConfig {
            site: self.site.clone(),
            instance,
            robot,
            via_netem: self.network == Network::Emulated,
            scripted: self.operators == Operators::Scripted,
            simulated_clock: self.simulated,
            operator_key,
        })?;
        Ok(self.step(gw, || marks_each(intent)))
    }

    /// A robot agent steps a body tick once the tick's commands (from the
    /// network, or from its teleop gateway over a direct one) and IoT
    /// readings are in, all handed over before the tick; then it marks it.
    pub fn agent(&self, agent: RobotAgent, teleop: &Id) -> anyhow::Result<Lockstep<RobotAgent>> {
        let robot = agent.id().instance.clone();
        let commands = match self.network {
            Network::Emulated => task_id(ward_sim_service::netem::SERVICE, &main_id())?,
            Network::Direct => task_id(ward_teleop_gateway::SERVICE, teleop)?,
        };
        let sensors = task_id(ward_sensor_gateway::SERVICE, &main_id())?;
        let hw = Keys::new(self.site.clone()).hw_state(&robot);
        Ok(self.step(agent, || LockstepSpec {
            clock: Clock::Key(hw),
            upstreams: vec![commands, sensors],
            lag: 0,
            inputs: Inputs::BeforeTheTick,
            hold_only: None,
            mark: true,
            tick_s: ward_sim::TICK_S,
        }))
    }
}
