//! [`RobotAgent`]: the robot's brain as a task. Each `hw/state` tick it
//! estimates speed, tracks its progress on the mission, asks the active speed
//! controller for a duty, steers with pure pursuit, passes everything through
//! the safety layer, and answers with `hw/actuation`, `telemetry` and acks.
//!
//! Commands, E-stops and IoT readings are taken as they arrive. In lockstep
//! runs a gate holds tick k's inputs until the sim's and the sensor gateway's
//! watermarks for k are in, then applies them in a fixed order, so a run over
//! Zenoh and a run in-process see exactly the same inputs.

use std::collections::HashMap;
use std::sync::Arc;

use ward_nav::Mission;
use ward_proto::{
    decode, AckOutcome, Action, Actuation, CommandAck, CommandSample, ControllerKind, DecodeError,
    EStop, Envelope, ExperienceAck, ExperienceBatch, ExperienceStep, Goal, HwState, Id, IotReading,
    IotValue, KeyKind, Keys, LastCommand, Mode, OperatorCommand, PolicyUpdate, Pose2, RejectReason,
    Telemetry, Watermark,
};
use ward_runtime::{Outbox, Rejections, SeqEvent, SeqTracker, Task, TaskId};

use crate::ddpg::{self as rl, Exploration, Observation, PolicySlot};
use crate::drive_model::DriveModel;
use crate::experience::ExperienceOutbox;
use crate::pursuit::{wrap_pi, PurePursuit};
use crate::safety::{Proposal, SafetyConfig, SafetyInput, SafetyLayer};
use crate::spid::{Spid, SpidGains};

pub const SERVICE: &str = "robot-agent";

/// The planned speed is read this far ahead of the robot's position, m, so a
/// robot at rest at the start of a leg has a non-zero plan to follow.
pub const PLAN_LOOKAHEAD_M: f64 = 0.25;
/// Speed used to turn path curvature into a yaw rate when going slower, m/s.
pub const MIN_TURN_SPEED_MPS: f64 = 0.2;
/// Within this distance of a leg's end, stopped, the robot has arrived, m.
pub const ARRIVE_TOL_M: f64 = 0.4;

#[derive(Debug, Clone)]
pub struct AgentConfig {
    pub site: Id,
    pub robot: Id,
    pub controller: ControllerKind,
    /// Gains of the `spid` controller (tuned by `ward tune-spid` on the eval metric).
    pub spid: SpidGains,
    /// Gains of the speed tracker under `naive` and `oracle`, whose reference is
    /// the operator's command itself: tuned for tracking, not for the plan.
    pub tracker: SpidGains,
    pub safety: SafetyConfig,
    pub pursuit: PurePursuit,
    pub model: DriveModel,
    /// Lockstep: wait for these `(service, instance)` watermarks each tick.
    pub lockstep_upstreams: Option<Vec<(Id, Id)>>,
    /// Yaw-rate loop gain (duty per rad/s of error) on top of the feed-forward.
    pub yaw_kp: f64,
    /// Turn-in-place yaw rate at the ends of the route, rad/s.
    pub turn_rate_radps: f64,
    /// `ddpg`: where the last good policy is kept across restarts.
    pub policy_store: Option<std::path::PathBuf>,
    /// `ddpg`: explore around the actor (training): (σ₀, decay per RL step, σ_min, seed).
    pub explore: Option<(f64, f64, f64, u64)>,
    /// `ddpg`: stream experience to the learner, one batch per this many RL steps.
    pub experience_every_steps: usize,
    /// `ddpg`: a policy to start with (checked like any received one).
    pub initial_policy: Option<PolicyUpdate>,
    /// `ddpg`: folder where experience batches wait until the learner has
    /// checkpointed them (survives a restart of the agent); none: in memory only.
    pub experience_spool: Option<std::path::PathBuf>,
}

impl AgentConfig {
    pub fn new(site: Id, robot: Id, controller: ControllerKind) -> Self {
        AgentConfig {
            site,
            robot,
            controller,
            spid: SpidGains::default(),
            tracker: SpidGains::default(),
            safety: SafetyConfig::default(),
            pursuit: PurePursuit::default(),
            model: DriveModel::default(),
            lockstep_upstreams: None,
            yaw_kp: 0.05,
            turn_rate_radps: 0.8,
            policy_store: None,
            explore: None,
            experience_every_steps: 10,
            initial_policy: None,
            experience_spool: None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Driving,
    /// At the end of a leg: turn toward the next leg, then wait.
    Dwelling {
        since_s: f64,
    },
}

/// Where lockstep inputs wait for their tick.
#[derive(Default)]
struct Gate {
    /// [0]: IoT (sensor gateway), [1]: everything else (sim: commands, E-stops, intents).
    buckets: [Vec<(String, Vec<u8>)>; 2],
    hw: Option<Envelope<HwState>>,
    marks: HashMap<(Id, Id), u64>,
}

pub struct RobotAgent {
    id: TaskId,
    keys: Keys,
    cfg: AgentConfig,
    mission: Arc<Mission>,
    spid: Spid,
    safety: SafetyLayer,
    // Estimation.
    last_t_s: Option<f64>,
    v_mps: f64,
    accel_mps2: f64,
    // Mission progress.
    leg: usize,
    s_m: f64,
    phase: Phase,
    // Operator side.
    mode: Mode,
    last_cmd: Option<(f64, f64)>,
    oracle_v_ref: f64,
    estop: bool,
    pending_acks: Vec<(String, u64, f64, AckOutcome)>,
    iot: HashMap<Id, IotReading>,
    seq: SeqTracker,
    pub rejections: Rejections,
    gate: Gate,
    // The learned controller.
    pub policy: PolicySlot,
    exploration: Option<Exploration>,
    /// Gain on the planned speed chosen at the last RL step (`ddpg`).
    rl_gain: f64,
    /// Benches a policy that holds the robot still against the plan.
    stall: rl::StallGuard,
    /// The safety layer limited the last tick (so a standstill is not the policy's).
    limited: bool,
    /// Person detector range at the previous RL step, m.
    person_range_prev_m: f64,
    episode: u64,
    step_index: u64,
    steps: Vec<ExperienceStep>,
    /// The open batch a killed run left in the spool, sent at the first tick.
    reopened: Option<ExperienceBatch>,
    cmd_samples: Vec<CommandSample>,
    /// Experience sent but not yet durable at the learner.
    pub experience: ExperienceOutbox,
    arrived_at_s: Option<f64>,
    /// Arc length of each door / beacon along each leg, for "what is ahead".
    door_s: [Vec<(Id, f64)>; 2],
    beacon_s: [Vec<(Id, f64)>; 2],
    k_policy: String,
    k_experience: String,
    k_learner_ack: String,
    k_hw: String,
    k_cmd: String,
    k_estop: String,
    k_intent: String,
    k_actuation: String,
    k_telemetry: String,
    k_ack: String,
    pub ticks: u64,
}

impl RobotAgent {
    pub fn new(cfg: AgentConfig, mission: Arc<Mission>) -> Result<Self, ward_proto::IdError> {
        let keys = Keys::new(cfg.site.clone());
        let r = &cfg.robot;
        let mut agent = RobotAgent {
            id: TaskId {
                service: Id::new(SERVICE)?,
                instance: r.clone(),
            },
            k_hw: keys.hw_state(r),
            k_cmd: keys.robot_cmd(r),
            k_estop: keys.robot_estop(r),
            k_intent: keys.sim_operator(r),
            k_actuation: keys.hw_actuation(r),
            k_telemetry: keys.robot_telemetry(r),
            k_ack: keys.robot_ack(r),
            k_policy: keys.learner_policy(),
            k_experience: keys.robot_experience(r),
            k_learner_ack: keys.learner_ack(r),
            experience: ExperienceOutbox::new(
                TaskId {
                    service: Id::new(SERVICE)?,
                    instance: r.clone(),
                }
                .src(),
                cfg.experience_spool.clone(),
            ),
            policy: {
                let mut slot = PolicySlot::new(cfg.policy_store.clone());
                if let Some(u) = &cfg.initial_policy {
                    if let Err(e) = slot.offer(u) {
                        tracing::warn!("initial policy rejected: {e}");
                    }
                }
                slot
            },
            exploration: cfg
                .explore
                .map(|(s0, d, m, seed)| Exploration::new(s0, d, m, seed)),
            rl_gain: 1.0,
            stall: rl::StallGuard::default(), // resumed below from the policy store
            limited: false,
            person_range_prev_m: f64::INFINITY,
            episode: 0,
            step_index: 0,
            steps: Vec::new(),
            cmd_samples: Vec::new(),
            arrived_at_s: None,
            door_s: [0, 1].map(|l| {
                mission
                    .layout
                    .doors
                    .iter()
                    .filter_map(|d| {
                        Some((
                            Id::new(d.id.clone()).ok()?,
                            mission.legs[l].path.project(d.rect.centre_m(), None),
                        ))
                    })
                    .collect()
            }),
            beacon_s: [0, 1].map(|l| {
                mission
                    .layout
                    .beacons
                    .iter()
                    .filter_map(|b| {
                        Some((
                            Id::new(b.id.clone()).ok()?,
                            mission.legs[l].path.project(b.pos_m, None),
                        ))
                    })
                    .collect()
            }),
            keys,
            spid: Spid::new(
                match cfg.controller {
                    ControllerKind::Naive | ControllerKind::Oracle => cfg.tracker.clone(),
                    ControllerKind::Spid | ControllerKind::Ddpg => cfg.spid.clone(),
                },
                cfg.model.clone(),
            ),
            safety: SafetyLayer::new(cfg.safety.clone(), cfg.model.clone()),
            mission,
            last_t_s: None,
            v_mps: 0.0,
            accel_mps2: 0.0,
            leg: 0,
            s_m: 0.0,
            phase: Phase::Driving,
            mode: Mode::Assisted,
            last_cmd: None,
            oracle_v_ref: 0.0,
            estop: false,
            pending_acks: Vec::new(),
            iot: HashMap::new(),
            seq: SeqTracker::default(),
            rejections: Rejections::default(),
            gate: Gate::default(),
            ticks: 0,
            reopened: None,
            cfg,
        };
        // A restart goes on with a new episode after the one it was driving
        // and sends the steps it had not batched yet.
        agent.episode = agent.experience.resume_episode();
        agent.reopened = agent.experience.take_open();
        agent.stall = rl::StallGuard::resume(agent.policy.benched());
        Ok(agent)
    }

    pub fn estop_engaged(&self) -> bool {
        self.estop
    }

    pub fn cmd_gaps(&self) -> u64 {
        self.seq.gaps
    }

    fn reject(&self, key: &str, e: &DecodeError) {
        self.rejections.reject(SERVICE, key, e);
    }

    /// Everything that is not the body's state: commands, E-stops, intents, IoT.
    fn handle_input(&mut self, key: &str, payload: &[u8]) {
        if key == self.k_cmd {
            match decode::<OperatorCommand>(key, payload) {
                Ok(env) => self.on_command(key, env),
                Err(e) => self.reject(key, &e),
            }
        } else if key == self.k_estop {
            match decode::<EStop>(key, payload) {
                Ok(env) => {
                    // Takes effect on the very next control tick, whatever the controller.
                    self.estop = env.body.engaged;
                    self.pending_acks.push((
                        env.src,
                        env.seq,
                        env.body.issued_at_s,
                        AckOutcome::Applied,
                    ));
                }
                Err(e) => self.reject(key, &e),
            }
        } else if key == self.k_policy {
            match decode::<PolicyUpdate>(key, payload) {
                Ok(env) => match self.policy.offer(&env.body) {
                    Ok(v) => tracing::debug!(
                        version = v,
                        "policy accepted; swapping in at the next tick"
                    ),
                    Err(e) => {
                        tracing::warn!("policy rejected: {e}");
                        self.rejections.reject_reason(
                            SERVICE,
                            key,
                            RejectReason::OutOfRange,
                            &e.to_string(),
                        );
                    }
                },
                Err(e) => self.reject(key, &e),
            }
        } else if key == self.k_learner_ack {
            match decode::<ExperienceAck>(key, payload) {
                Ok(env) => self.experience.on_ack(&env.body),
                Err(e) => self.reject(key, &e),
            }
        } else if key == self.k_intent {
            match decode::<OperatorCommand>(key, payload) {
                Ok(env) => {
                    if let Action::Speed { v_mps } = env.body.action {
                        self.oracle_v_ref = v_mps;
                    }
                }
                Err(e) => self.reject(key, &e),
            }
        } else {
            match Keys::parse(key).map(|p| p.kind) {
                Ok(KeyKind::Iot { .. }) => match decode::<IotReading>(key, payload) {
                    Ok(env) => {
                        self.iot.insert(env.body.sensor.clone(), env.body);
                    }
                    Err(e) => self.reject(key, &e),
                },
                _ => self.rejections.reject_reason(
                    SERVICE,
                    key,
                    RejectReason::KeyMismatch,
                    "unexpected key",
                ),
            }
        }
    }

    fn on_command(&mut self, key: &str, env: Envelope<OperatorCommand>) {
        let ev = self.seq.observe(&env.src, key, env.seq);
        let cmd = env.body;
        let outcome = match ev {
            // A command older than one already applied must not roll the robot back.
            SeqEvent::Stale => AckOutcome::Rejected {
                reason: "stale: a newer command was already applied".into(),
            },
            SeqEvent::InOrder | SeqEvent::Gap { .. } => {
                match cmd.action {
                    Action::Speed { v_mps } => {
                        self.last_cmd = Some((v_mps, cmd.issued_at_s));
                        if self.cfg.controller == ControllerKind::Ddpg {
                            self.cmd_samples.push(CommandSample {
                                issued_at_s: cmd.issued_at_s,
                                v_mps,
                            });
                        }
                    }
                    Action::Stop => self.last_cmd = Some((0.0, cmd.issued_at_s)),
                    Action::SetMode { mode } => self.mode = mode,
                    Action::SetGoal { goal } => self.set_goal(goal),
                }
                AckOutcome::Applied
            }
        };
        if let SeqEvent::Gap { missing } = ev {
            tracing::debug!(missing, "operator command sequence gap");
        }
        self.pending_acks
            .push((env.src, env.seq, cmd.issued_at_s, outcome));
    }

    /// Picks the leg and arc length the pose is on: the nearest point of either
    /// leg, preferring the leg whose direction the robot faces.
    fn relocalise(&mut self, pose: Pose2) {
        let p = [pose.x_m, pose.y_m];
        if !(p[0].is_finite() && p[1].is_finite()) {
            return;
        }
        // At the start of the first leg (a fresh mission): nothing to find.
        let start = self.mission.legs[0].path.point_at(0.0);
        if ((p[0] - start[0]).powi(2) + (p[1] - start[1]).powi(2)).sqrt() < 1.0 {
            return;
        }
        let mut best: Option<(f64, usize, f64)> = None;
        for (l, leg) in self.mission.legs.iter().enumerate() {
            let s = leg.path.project(p, None);
            let q = leg.path.point_at(s);
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
            let facing = wrap_pi(leg.path.heading_at(s) - pose.theta_rad).abs();
            // A metre of distance weighs like ~60° of heading: both legs share
            // the corridor, so the heading is what tells them apart.
            let cost = d + facing;
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, l, s));
            }
        }
        if let Some((_, l, s)) = best {
            if l != self.leg || s > 1.0 {
                tracing::info!(leg = l, s_m = s, "relocalised on the route");
            }
            self.leg = l;
            self.s_m = s;
        }
    }

    fn set_goal(&mut self, goal: Goal) {
        let want = match goal {
            Goal::B => 0,
            Goal::A => 1,
        };
        if want != self.leg {
            self.leg = want;
            self.s_m = 0.0;
            self.phase = Phase::Driving;
        }
    }

    fn goal(&self) -> Goal {
        match self.leg {
            0 => Goal::B,
            _ => Goal::A,
        }
    }

    /// The speed the active controller is asked to track, m/s.
    fn reference_mps(&self, v_plan: f64, now_s: f64) -> (f64, Option<LastCommand>) {
        let last = self.last_cmd.map(|(v, at)| LastCommand {
            v_mps: v,
            issued_at_s: at,
            age_s: now_s - at,
        });
        let cmd_v = last.map_or(0.0, |c| c.v_mps);
        let r = match (self.mode, self.cfg.controller) {
            (Mode::Autonomous, _) => v_plan,
            (Mode::Manual, _) => cmd_v,
            (_, ControllerKind::Naive) => cmd_v,
            (_, ControllerKind::Oracle) => self.oracle_v_ref,
            // The learned controller arrives with the learner; until a policy
            // is loaded the robot falls back to SPID (SPEC §7).
            (_, ControllerKind::Ddpg) if self.policy_active() => self.rl_gain * v_plan,
            (_, ControllerKind::Spid) | (_, ControllerKind::Ddpg) => v_plan,
        };
        (r, last)
    }

    /// A policy is loaded and not benched by the stall guard.
    fn policy_active(&self) -> bool {
        self.policy.actor().is_some() && !self.stall.benched(self.policy.version())
    }

    fn follows_operator(&self) -> bool {
        matches!(self.mode, Mode::Manual)
            || (self.mode == Mode::Assisted
                && matches!(
                    self.cfg.controller,
                    ControllerKind::Naive | ControllerKind::Oracle
                ))
    }

    /// What the actor sees now (RL steps run only while driving).
    fn observe(&self, hw: &HwState, v: f64) -> Observation {
        let leg = &self.mission.legs[self.leg];
        let v_now = leg.profile.at(self.s_m + PLAN_LOOKAHEAD_M);
        let reach = v_now.max(0.3);
        let plan = |k: f64| leg.profile.at(self.s_m + PLAN_LOOKAHEAD_M + reach * k);
        let door_ahead = self.door_s[self.leg]
            .iter()
            .filter(|(_, ds)| *ds > self.s_m - 0.3 && *ds < self.s_m + 10.0)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(id, ds)| {
                (
                    (ds - self.s_m).max(0.0),
                    door_open_frac(&self.iot, id).unwrap_or(1.0),
                )
            });
        let beacon_range_m = self.beacon_s[self.leg]
            .iter()
            .filter(|(_, bs)| *bs > self.s_m && *bs < self.s_m + 10.0)
            .filter_map(|(id, _)| match self.iot.get(id).map(|r| &r.value) {
                Some(IotValue::Range { range_m, .. }) => Some(*range_m),
                _ => None,
            })
            .reduce(f64::min);
        let zone = self
            .mission
            .layout
            .zone_at([hw.pose.x_m, hw.pose.y_m])
            .map(|z| z.name.clone());
        let zone_occupancy = self.iot.values().find_map(|r| match &r.value {
            IotValue::Occupancy { zone: z, count } if Some(z) == zone.as_ref() => Some(*count),
            _ => None,
        });
        Observation {
            v_mps: v,
            accel_mps2: self.accel_mps2,
            v_plan_mps: [v_now, plan(1.0), plan(2.0), plan(3.0)],
            door_ahead,
            person_range_m: hw.person_range_m,
            person_range_prev_m: self.person_range_prev_m,
            front_range_m: hw.front_range_m,
            beacon_range_m,
            zone_occupancy,
        }
    }

    /// One RL step of the learned controller: act, record, stream.
    fn rl_step(&mut self, hw: &HwState, v: f64, t: f64, out: &mut Outbox) {
        let obs = self.observe(hw, v).to_vec();
        self.person_range_prev_m = hw.person_range_m;
        let mut a = [0f32; rl::ACTION_DIM];
        let acted = match self.policy.actor() {
            Some(actor) if self.policy_active() => actor.forward_one(&obs, &mut a).is_ok(),
            _ => false,
        };
        if !acted {
            // No policy yet: SPID drives, which is action 0 (gain 1), and
            // what it did is still experience.
            a[0] = 0.0;
        } else if let Some(x) = self.exploration.as_mut() {
            a[0] = x.perturb(a[0]);
        }
        self.rl_gain = rl::action_to_gain(a[0]);
        self.steps.push(ExperienceStep {
            index: self.step_index,
            t_s: t,
            state: obs.to_vec(),
            action: a.to_vec(),
            v_mps: v.clamp(-5.0, 5.0),
            done: false,
        });
        self.step_index += 1;
        if self.steps.len() >= self.cfg.experience_every_steps {
            self.flush_experience(t, out);
        } else {
            self.experience.keep_open(&ExperienceBatch {
                robot: self.cfg.robot.clone(),
                episode: self.episode,
                steps: self.steps.clone(),
                commands: self.cmd_samples.clone(),
            });
        }
    }

    fn flush_experience(&mut self, t: f64, out: &mut Outbox) {
        if self.steps.is_empty() && self.cmd_samples.is_empty() {
            return;
        }
        let batch = ExperienceBatch {
            robot: self.cfg.robot.clone(),
            episode: self.episode,
            steps: std::mem::take(&mut self.steps),
            commands: std::mem::take(&mut self.cmd_samples),
        };
        // Numbered and kept by the outbox until the learner has it durably.
        self.experience.push(&self.k_experience, t, &batch, out);
    }

    /// A leg ended: close the episode.
    fn end_episode(&mut self, t: f64, out: &mut Outbox) {
        if let Some(last) = self.steps.last_mut() {
            last.done = true;
        }
        self.flush_experience(t, out);
        self.episode += 1;
        self.experience.note_episode(self.episode);
        self.step_index = 0;
    }

    fn control_step(&mut self, hw: Envelope<HwState>, out: &mut Outbox) {
        let hw = hw.body;
        let t = hw.t_s;
        // New weights go in between ticks, never in the middle of one.
        if let Some(v) = self.policy.swap() {
            tracing::info!(version = v, "policy in use");
        }
        if self.last_t_s.is_none() {
            // First tick of this process: the body may be anywhere on the route
            // (the agent restarted mid-mission), so find where before steering.
            self.relocalise(hw.pose);
            if let Some(b) = self.reopened.take() {
                tracing::info!(
                    episode = b.episode,
                    steps = b.steps.len(),
                    "experience: sending the steps a previous run had not batched"
                );
                self.experience.push(&self.k_experience, t, &b, out);
            }
        }
        if self.cfg.controller == ControllerKind::Ddpg {
            self.experience.resend_due(&self.k_experience, t, out);
        }
        let dt = self.last_t_s.map_or(0.1, |l| (t - l).clamp(1e-3, 1.0));
        let sensor_age = self.last_t_s.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t_s = Some(t);
        self.ticks += 1;

        // Speed from the encoders; acceleration low-passed (finite differences are noisy).
        let v = 0.5 * (hw.wheel_radps[0] + hw.wheel_radps[1]) * self.cfg.model.wheel_radius_m;
        let a_raw = (v - self.v_mps) / dt;
        let alpha = dt / (0.2 + dt);
        self.accel_mps2 += alpha * (a_raw - self.accel_mps2);
        self.v_mps = v;

        let leg = &self.mission.legs[self.leg];
        let len = leg.path.length_m();
        let pos = [hw.pose.x_m, hw.pose.y_m];
        let mut steer = self.cfg.pursuit.steer(hw.pose, &leg.path, self.s_m, v);
        self.s_m = steer.s_m;

        // Mission: arrive, turn toward the next leg, dwell, go.
        if self.phase == Phase::Driving && self.s_m >= len - ARRIVE_TOL_M && v.abs() < 0.05 {
            self.phase = Phase::Dwelling { since_s: t };
            self.arrived_at_s = Some(t);
            if self.cfg.controller == ControllerKind::Ddpg {
                self.end_episode(t, out);
            }
        }
        let next = Mission::next_leg(self.leg);
        let next_heading = self.mission.legs[next].path.heading_at(0.0);
        if let Phase::Dwelling { since_s } = self.phase {
            let turned = wrap_pi(next_heading - hw.pose.theta_rad).abs() < 0.15;
            let (ref_now, _) = self.reference_mps(1.0, t);
            let go = if self.follows_operator() {
                turned && ref_now > 0.05 && t - since_s > 1.0
            } else {
                turned && t - since_s >= self.mission.dwell_s
            };
            if go {
                self.leg = next;
                self.s_m = 0.0;
                self.phase = Phase::Driving;
                steer = self
                    .cfg
                    .pursuit
                    .steer(hw.pose, &self.mission.legs[next].path, 0.0, v);
            }
        }
        let leg = &self.mission.legs[self.leg];
        let len = leg.path.length_m();
        let dwelling = matches!(self.phase, Phase::Dwelling { .. });
        let v_plan = if dwelling {
            0.0
        } else {
            leg.profile.at(self.s_m + PLAN_LOOKAHEAD_M)
        };
        // The policy shapes the speed while driving; departures keep the
        // mission's dwell schedule, as with `spid`.
        if self.cfg.controller == ControllerKind::Ddpg
            && !dwelling
            && hw.tick % rl::RL_STEP_TICKS == 0
        {
            self.rl_step(&hw, v, t, out);
        }
        let (v_ref, last) = self.reference_mps(v_plan, t);
        // Nobody may drive past the end of the route: cap by the stopping distance.
        let end_cap = (2.0 * 0.4 * (len - self.s_m).max(0.0)).sqrt();
        let mut v_target = if dwelling { 0.0 } else { v_ref.min(end_cap) };

        // Steering: rotate in place when badly misaligned (turning round at A/B).
        let (heading_err, rotate) = if dwelling {
            let e = wrap_pi(next_heading - hw.pose.theta_rad);
            (e, e.abs() > 0.05)
        } else {
            (
                steer.heading_error_rad,
                self.cfg
                    .pursuit
                    .rotate_in_place_needed(steer.heading_error_rad),
            )
        };
        let omega_des = if rotate {
            v_target = 0.0;
            (1.5 * heading_err).clamp(-self.cfg.turn_rate_radps, self.cfg.turn_rate_radps)
        } else if dwelling {
            0.0
        } else {
            // Keep turning onto the path even when a safety cap holds the
            // robot to a crawl: at v → 0, κ·v would stop the turn and leave it
            // facing the obstacle that slowed it.
            steer.curvature_1pm * v.max(MIN_TURN_SPEED_MPS)
        };
        let duty = self
            .spid
            .step(v_target, v, self.accel_mps2, hw.battery_v, dt)
            .duty;
        let diff = self
            .cfg
            .model
            .diff_duty_for_yaw_rate(omega_des, hw.battery_v)
            + self.cfg.yaw_kp * (omega_des - hw.yaw_rate_radps);

        let zone = self.mission.layout.zone_at(pos);
        let input = SafetyInput {
            v_meas_mps: v,
            accel_meas_mps2: self.accel_mps2,
            zone_speed_limit_mps: zone.map_or(0.3, |z| z.speed_limit_mps),
            zone_accel_limit_mps2: zone.map_or(0.3, |z| z.accel_limit_mps2),
            front_range_m: hw.front_range_m,
            beacon_range_ahead_m: None,
            person_range_m: hw.person_range_m,
            sensor_age_s: sensor_age,
            estop: self.estop,
            battery_v: hw.battery_v,
        };
        let safe = self.safety.apply(
            &input,
            Proposal {
                duty,
                diff_duty: diff,
            },
        );
        // Runtime check on the learned policy (ddpg::StallGuard): a standstill
        // the safety layer, a turn or the operator's mode explains is not its.
        if self.cfg.controller == ControllerKind::Ddpg
            && self.mode == Mode::Assisted
            && !dwelling
            && self.policy_active()
        {
            if let Some(ver) = self.policy.version() {
                let other = self.limited || rotate || self.estop;
                if self.stall.observe(ver, dt, v_ref, v_plan, v, other) {
                    self.policy.remember_benched(ver);
                    tracing::warn!(
                        version = ver,
                        held_s = rl::STALL_FALLBACK_S,
                        "policy held the robot still against the plan: benched, SPID drives until the learner's next version"
                    );
                }
            }
        }
        self.limited = safe.limit != ward_proto::SafetyLimit::None;

        out.publish(
            &self.k_actuation,
            t,
            &Actuation {
                robot: self.cfg.robot.clone(),
                tick: hw.tick,
                duty: [safe.duty_l.clamp(-1.0, 1.0), safe.duty_r.clamp(-1.0, 1.0)],
                brake: safe.brake,
            },
        );
        for (src, seq, issued, outcome) in self.pending_acks.drain(..) {
            out.publish(
                &self.k_ack,
                t,
                &CommandAck {
                    robot: self.cfg.robot.clone(),
                    cmd_src: src,
                    cmd_seq: seq,
                    issued_at_s: issued,
                    applied_at_s: t,
                    outcome,
                },
            );
        }
        out.publish(
            &self.k_telemetry,
            t,
            &Telemetry {
                robot: self.cfg.robot.clone(),
                tick: hw.tick,
                t_s: t,
                pose: Pose2 {
                    theta_rad: wrap_pi(hw.pose.theta_rad),
                    ..hw.pose
                },
                v_mps: v.clamp(-5.0, 5.0),
                v_target_mps: v_target.min(safe.v_cap_mps).clamp(-5.0, 5.0),
                v_plan_mps: v_plan.clamp(0.0, 5.0),
                controller: self.cfg.controller,
                mode: self.mode,
                goal: self.goal(),
                route_s_m: self.s_m.clamp(0.0, 1.0e5),
                route_len_m: len,
                last_cmd: last,
                estop: self.estop,
                safety: safe.limit,
                // The version driving: none while SPID stands in (no policy yet, or benched).
                policy_version: self.policy.version().filter(|_| self.policy_active()),
                cmd_gaps: self.seq.gaps,
                rejected: self.rejections.total(),
            },
        );
    }

    /// Lockstep: run every tick whose inputs are complete.
    fn try_flush(&mut self, out: &mut Outbox) {
        let Some(ups) = self.cfg.lockstep_upstreams.clone() else {
            return;
        };
        while let Some(hw) = self.gate.hw.take() {
            let k = hw.body.tick;
            let ready = ups
                .iter()
                .all(|u| self.gate.marks.get(u).is_some_and(|&m| m >= k));
            if !ready {
                self.gate.hw = Some(hw);
                return;
            }
            let buckets = std::mem::take(&mut self.gate.buckets);
            for b in buckets {
                for (key, payload) in b {
                    self.handle_input(&key, &payload);
                }
            }
            self.control_step(hw, out);
        }
    }
}

impl Task for RobotAgent {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        let mut s = vec![
            self.k_hw.clone(),
            self.k_cmd.clone(),
            self.k_estop.clone(),
            self.keys.all_iot(),
        ];
        if self.cfg.controller == ControllerKind::Oracle {
            // Only simulation has an undelayed operator to cheat from.
            s.push(self.k_intent.clone());
        }
        if self.cfg.controller == ControllerKind::Ddpg {
            s.push(self.k_policy.clone());
            s.push(self.k_learner_ack.clone());
        }
        if let Some(ups) = &self.cfg.lockstep_upstreams {
            for (svc, inst) in ups {
                s.push(self.keys.sync(svc, inst));
            }
        }
        s
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        let lockstep = self.cfg.lockstep_upstreams.is_some();
        if key == self.k_hw {
            match decode::<HwState>(key, payload) {
                Ok(env) if lockstep => {
                    self.gate.hw = Some(env);
                    self.try_flush(out);
                }
                Ok(env) => self.control_step(env, out),
                Err(e) => self.reject(key, &e),
            }
            return;
        }
        if !lockstep {
            return self.handle_input(key, payload);
        }
        match Keys::parse(key).map(|p| p.kind) {
            Ok(KeyKind::Sync { .. }) => match decode::<Watermark>(key, payload) {
                Ok(env) => {
                    let m = self
                        .gate
                        .marks
                        .entry((env.body.service, env.body.instance))
                        .or_insert(0);
                    *m = (*m).max(env.body.tick);
                    self.try_flush(out);
                }
                Err(e) => self.reject(key, &e),
            },
            Ok(KeyKind::Iot { .. }) => {
                self.gate.buckets[0].push((key.to_string(), payload.to_vec()))
            }
            _ => self.gate.buckets[1].push((key.to_string(), payload.to_vec())),
        }
    }
}

/// Latest reading of a door sensor, for controllers and the dashboard.
pub fn door_open_frac(iot: &HashMap<Id, IotReading>, door: &Id) -> Option<f64> {
    match iot.get(door).map(|r| &r.value) {
        Some(IotValue::Door { open_frac }) => Some(*open_frac),
        _ => None,
    }
}
