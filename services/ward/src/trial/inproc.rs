//! A trial run in-process, in lockstep, on one thread: evaluation (the
//! ground truth, who drove, the predictive display's log) and online
//! training (the learner on the same bus, exactly as deployed).

use std::sync::Arc;

use ward_nav::Mission;
use ward_proto::ControllerKind;
use ward_runtime::Task as _;
use ward_teleop_gateway::predict::Prediction;

use super::Trial;
use crate::drivers::{DriverTap, Drivers};

impl Trial {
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
