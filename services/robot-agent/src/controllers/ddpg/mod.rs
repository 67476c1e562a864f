//! `ddpg` (SPEC §3): the learned speed controller. Every
//! [`RL_STEP_TICKS`] control ticks while driving, the actor maps what the
//! robot knows now ([`observation`]) to a gain on the planned speed; in
//! training, an [`Explorer`] perturbs it. Each step is experience:
//! batched, numbered and kept by the [`experience`] outbox until the learner
//! has it durably, and closed at the end of every leg (an episode). New
//! weights from the learner wait in the [`policy_slot`] for the start of a
//! tick; the [`stall`] guard benches a policy that holds the robot still.
//!
//! The gain scales the plan times this operator's pace, identified from the
//! late commands ([`crate::operator_pace`]) and followed as their hand
//! follows it ([`crate::operator_hand`]), so the policy learns around this
//! operator rather than around the plan; with `OperatorModel::pace` off it
//! scales the plan itself. Once the late commands have shown how this
//! operator leaves a standstill ([`crate::operator_start`]), each departure
//! rises as they do until it reaches that base; the steps meanwhile record
//! the gain the rise amounts to, so the experience is what was driven. While
//! exploring (training) the policy drives every departure instead: it must
//! learn the first one, which no model covers.
//!
//! Outside training, the [`gain_judge`] compares the policy's reference with
//! the base's (gain 1) against this operator's late commands, and the base
//! drives where it has clearly missed less often: a policy trained on other
//! worlds is used where it helps this operator and not elsewhere. Steps the
//! base drives record gain 1.
//!
//! Outside training, where this operator's own commands show that their
//! newest command, as late as the link makes it now, is the better guess of
//! what they want, the command drives instead, departures included
//! ([`crate::shared_control`]); the steps meanwhile record the gain it
//! amounts to. Where the model corrected by the newest command's residual
//! misses least, that drives (departures keep the dwell schedule), and its
//! steps record the corrected gain. Likewise, once the late commands show how this operator slows
//! for people the camera sees ([`crate::operator_people`]), that reaction
//! caps the policy's speed, and a step it caps records the capped gain.
//!
//! Without a usable policy (none received yet, or the one in use benched)
//! SPID drives: the reference is that base itself, which is action 0, so what
//! SPID does is still experience (SPEC §7).

pub mod experience;
pub mod explore;
pub mod gain_judge;
pub mod observation;
pub mod policy_slot;
pub mod stall;

pub use experience::ExperienceOutbox;
pub use explore::{Explore, Explorer, START_EXPLORE_S};
pub use gain_judge::{GainJudge, GainJudgement};
pub use observation::{
    action_to_gain, gain_to_action, CommandView, Observation, ACTION_DIM, OBS_LAYOUT, STATE_DIM,
};
pub use policy_slot::{PolicyRejected, PolicySlot};
pub use stall::{StallGuard, STALL_FALLBACK_S};

use ward_proto::{
    decode, CommandSample, ControllerKind, ExperienceAck, ExperienceBatch, ExperienceStep, Id,
    Keys, Mode, PolicyUpdate, RejectReason,
};
use ward_runtime::{Outbox, Rejections};

use super::{SpeedController, TickContext, TickOutcome};
use crate::agent::SERVICE;
use crate::config::AgentConfig;
use crate::operator_hand::HandModel;
use crate::operator_pace::OperatorPace;
use crate::operator_people::{boxes, PeopleReaction};
use crate::operator_start::StartModel;
use crate::shared_control::{Driver, SharedControl};

/// One RL step every this many 0.1 s control ticks (0.5 s: the metrics' sampling period).
pub const RL_STEP_TICKS: u64 = 5;
/// Speeds recorded in experience are clamped to this, m/s (the wire's range).
const EXPERIENCE_SPEED_MAX_MPS: f64 = 5.0;

pub struct DdpgController {
    robot: Id,
    k_policy: String,
    k_experience: String,
    k_learner_ack: String,
    rejections: Rejections,
    policy: PolicySlot,
    exploration: Option<Explorer>,
    stall: StallGuard,
    /// Gain on the planned speed chosen at the last RL step.
    gain: f64,
    /// The safety layer limited the previous tick (so a standstill is not the policy's).
    limited: bool,
    /// Person detector range at the previous RL step, m.
    person_range_prev_m: f64,
    experience: ExperienceOutbox,
    experience_every_steps: usize,
    episode: u64,
    step_index: u64,
    steps: Vec<ExperienceStep>,
    cmd_samples: Vec<CommandSample>,
    /// The open batch a killed run left in the spool, sent at the first tick.
    reopened: Option<ExperienceBatch>,
    /// This operator's pace on the plan, and the robot's log of the plan.
    pace: OperatorPace,
    /// The pace scales the base the gain scales (off: the plan itself).
    use_pace: bool,
    /// How this operator leaves a standstill (`None`: not used).
    start: Option<StartModel>,
    /// How this operator's hand follows the plan (`None`: not used).
    hand: Option<HandModel>,
    /// How this operator slows for people (`None`: not used).
    people: Option<PeopleReaction>,
    /// Who drives: the operator's newest command or this controller (not while exploring).
    shared: SharedControl,
    /// Whether the policy's gain or the base drives this controller's own reference.
    judge: GainJudge,
}

impl DdpgController {
    /// Reads the policy store and the experience spool `cfg` names (a
    /// restarted agent goes on from them); `src` is the agent's envelope source.
    pub fn new(cfg: &AgentConfig, keys: &Keys, src: String, rejections: Rejections) -> Self {
        let mut experience =
            ExperienceOutbox::new(src, cfg.experience_spool.clone(), cfg.robot_key.clone());
        let mut policy = PolicySlot::new(cfg.policy_store.clone());
        policy.learners = cfg.trusted_learners.clone();
        if let Some(u) = &cfg.initial_policy {
            match policy.version() {
                // A restart keeps what the learner sent since (the store).
                Some(v) if v >= u.version => tracing::info!(
                    stored = v,
                    initial = u.version,
                    "keeping the stored policy: newer than the initial one"
                ),
                _ => {
                    if let Err(e) = policy.offer(u) {
                        tracing::warn!("initial policy rejected: {e}");
                    }
                }
            }
        }
        // A restart goes on with a new episode after the one it was driving
        // and sends the steps it had not batched yet.
        let episode = experience.resume_episode();
        let reopened = experience.take_open();
        DdpgController {
            robot: cfg.robot.clone(),
            k_policy: keys.learner_policy(),
            k_experience: keys.robot_experience(&cfg.robot),
            k_learner_ack: keys.learner_ack(&cfg.robot),
            rejections,
            exploration: cfg.explore.as_ref().map(Explorer::new),
            stall: StallGuard::resume(policy.benched()),
            policy,
            gain: 1.0,
            limited: false,
            person_range_prev_m: f64::INFINITY,
            experience,
            experience_every_steps: cfg.experience_every_steps,
            episode,
            step_index: 0,
            steps: Vec::new(),
            cmd_samples: Vec::new(),
            reopened,
            pace: OperatorPace::default(),
            use_pace: cfg.operator.pace,
            start: cfg.operator.start.then(StartModel::default),
            hand: (cfg.operator.pace && cfg.operator.hand).then(HandModel::default),
            people: cfg.operator.people.then(PeopleReaction::default),
            shared: SharedControl::default(),
            judge: GainJudge::default(),
        }
    }

    /// Experience sent but not yet durable at the learner.
    pub fn experience(&self) -> &ExperienceOutbox {
        &self.experience
    }

    /// The operator's newest command drives (never while exploring: the
    /// policy is what is being learnt).
    fn operator_drives(&self) -> bool {
        self.exploration.is_none() && self.shared.follows()
    }

    /// The cap this operator's reaction to people holds now (not while exploring).
    fn people_cap(&self) -> Option<f64> {
        let p = self
            .people
            .as_ref()
            .filter(|_| self.exploration.is_none())?;
        Some(p.cap_mps()).filter(|c| c.is_finite())
    }

    /// A policy is loaded and not benched by the stall guard.
    fn policy_active(&self) -> bool {
        self.policy.actor().is_some() && !self.stall.benched(self.policy.version())
    }

    /// The base (gain 1) drives instead of the policy's gain: this operator's
    /// late commands show it misses less (never while exploring).
    fn base_drives(&self) -> bool {
        self.exploration.is_none() && !self.judge.policy_drives()
    }

    /// One RL step: act, record, stream. `base` is what gain 1 asks for now.
    fn rl_step(&mut self, tick: &TickContext, base: f64, out: &mut Outbox) {
        let obs = Observation::of(tick, self.person_range_prev_m, &self.shared).to_vec();
        self.person_range_prev_m = tick.hw.person_range_m;
        let mut a = [0f32; ACTION_DIM];
        let acted = match self.policy.actor() {
            Some(actor) if self.policy_active() => actor.forward_one(&obs, &mut a).is_ok(),
            _ => false,
        };
        let t_next = tick.hw.t_s + RL_STEP_TICKS as f64 * tick.dt_s;
        let model = self
            .start
            .as_ref()
            .and_then(|m| m.expected_at(t_next))
            .filter(|_| base > 0.0);
        if let Some(v) = model {
            // The operator model drives this step: record the gain it amounts
            // to at the step's end, which is where a held gain would have the
            // robot by then.
            a = [gain_to_action((v / base).min(1.0))];
        } else if !acted {
            // No policy: SPID drives, which is action 0 (gain 1).
            a = [0.0; ACTION_DIM];
        } else if let Some(x) = self.exploration.as_mut() {
            x.perturb(tick.hw.t_s, &mut a);
        }
        self.gain = action_to_gain(a[0]);
        if model.is_none() && self.base_drives() {
            // The base drives this step: record gain 1 (only the record: the
            // policy's own gain goes on being judged against it).
            a = [0.0; ACTION_DIM];
        }
        let recorded_gain = action_to_gain(a[0]);
        if let Some(cap) = self
            .people_cap()
            .filter(|c| base > 0.0 && *c < recorded_gain * base)
        {
            // The people cap drives this step: record the gain it amounts to.
            a = [gain_to_action(cap / base)];
        }
        let operator = self.shared.command_driving();
        if let Some(v) = operator.filter(|_| base > 0.0 && self.operator_drives()) {
            // The operator's command drives this step: record its gain (only
            // the record: the policy's own gain stays for when it drives again).
            a = [gain_to_action(v / base)];
        } else if let Some(r) = self
            .shared
            .residual_driving()
            .filter(|_| base > 0.0 && self.exploration.is_none())
        {
            // The model corrected by the command's residual drives: record
            // the gain the corrected speed amounts to.
            let v = (action_to_gain(a[0]) * base + r).max(0.0);
            a = [gain_to_action(v / base)];
        }
        let t = tick.hw.t_s;
        self.steps.push(ExperienceStep {
            index: self.step_index,
            t_s: t,
            state: obs.to_vec(),
            action: a.to_vec(),
            v_mps: tick
                .v_mps
                .clamp(-EXPERIENCE_SPEED_MAX_MPS, EXPERIENCE_SPEED_MAX_MPS),
            done: false,
        });
        self.step_index += 1;
        if self.steps.len() >= self.experience_every_steps {
            self.flush_experience(t, out);
        } else {
            self.experience.keep_open(&ExperienceBatch {
                robot: self.robot.clone(),
                obs_layout: OBS_LAYOUT.to_string(),
                episode: self.episode,
                steps: self.steps.clone(),
                commands: self.cmd_samples.clone(),
                seal: None,
            });
        }
    }

    fn flush_experience(&mut self, t_s: f64, out: &mut Outbox) {
        if self.steps.is_empty() && self.cmd_samples.is_empty() {
            return;
        }
        let batch = ExperienceBatch {
            robot: self.robot.clone(),
            obs_layout: OBS_LAYOUT.to_string(),
            episode: self.episode,
            steps: std::mem::take(&mut self.steps),
            commands: std::mem::take(&mut self.cmd_samples),
            seal: None,
        };
        // Numbered and kept by the outbox until the learner has it durably.
        self.experience.push(&self.k_experience, t_s, &batch, out);
    }

    fn on_policy(&mut self, key: &str, u: &PolicyUpdate) {
        if !u.to.is_empty() && !u.to.contains(&self.robot) {
            // A staged rollout's version for other robots: not ours (yet).
            return;
        }
        match self.policy.offer_received(u) {
            Ok(v) => tracing::debug!(version = v, "policy accepted; swapping in at the next tick"),
            Err(e) => {
                let reason = match e {
                    PolicyRejected::Seal(_) => RejectReason::Unauthorized,
                    _ => RejectReason::OutOfRange,
                };
                // Counted and logged, rate-limited, by the rejections.
                self.rejections.reject_reason(
                    SERVICE,
                    key,
                    reason,
                    &format!("policy rejected: {e}"),
                );
            }
        }
    }
}

impl SpeedController for DdpgController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Ddpg
    }

    fn subscriptions(&self) -> Vec<String> {
        vec![self.k_policy.clone(), self.k_learner_ack.clone()]
    }

    fn on_message(&mut self, key: &str, payload: &[u8]) -> bool {
        if key == self.k_policy {
            match decode::<PolicyUpdate>(key, payload) {
                Ok(env) => self.on_policy(key, &env.body),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else if key == self.k_learner_ack {
            match decode::<ExperienceAck>(key, payload) {
                Ok(env) => self.experience.on_ack(&env.body),
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            }
        } else {
            return false;
        }
        true
    }

    fn arbitration(&self) -> Option<ward_proto::Arbitration> {
        self.exploration.is_none().then(|| ward_proto::Arbitration {
            learned: Some(self.judge.report()),
            ..self.shared.arbitration()
        })
    }

    /// Shared control judges each operator's hand on its own.
    fn on_new_operator(&mut self) {
        self.shared.new_operator();
        self.judge.new_operator();
        if let Some(p) = self.people.as_mut() {
            p.reset();
        }
        if let Some(h) = self.hand.as_mut() {
            h.reset();
        }
    }

    fn on_speed_command(&mut self, cmd: CommandSample) {
        // The learner pairs each late command with the steps the robot drove
        // when it was issued: that is the reward (SPEC §3).
        self.pace.on_command(cmd.issued_at_s, cmd.v_mps);
        if let Some(s) = self.start.as_mut() {
            let pace = if self.use_pace { self.pace.pace() } else { 1.0 };
            let going_to = self.pace.plan_at(cmd.issued_at_s).map(|p| pace * p);
            s.operator.on_command(cmd.issued_at_s, cmd.v_mps, going_to);
        }
        if let Some(p) = self.people.as_mut() {
            p.on_command(cmd.issued_at_s, cmd.v_mps);
        }
        if let Some(h) = self.hand.as_mut() {
            h.on_command(cmd.issued_at_s, cmd.v_mps);
        }
        self.shared.on_command(cmd);
        self.judge.on_command(cmd);
        self.cmd_samples.push(cmd);
    }

    /// The operator says when to leave while their command drives.
    fn operator_speed_mps(&self, command_mps: f64) -> Option<f64> {
        self.operator_drives().then_some(command_mps)
    }

    /// Built with SPID's tracker: the reference is shaped from the plan.
    fn follows_operator(&self) -> bool {
        false
    }

    /// The command drives: tracked as the operator's steps.
    fn tracks_operator_now(&self) -> bool {
        self.operator_drives()
    }

    fn on_tick_start(&mut self, t_s: f64, out: &mut Outbox) {
        self.shared.on_tick_start(t_s);
        // New weights go in between ticks, never in the middle of one.
        if let Some(v) = self.policy.swap() {
            tracing::info!(version = v, "policy in use");
        }
        if let Some(b) = self.reopened.take() {
            tracing::info!(
                episode = b.episode,
                steps = b.steps.len(),
                "experience: sending the steps a previous run had not batched"
            );
            self.experience.push(&self.k_experience, t_s, &b, out);
        }
        self.experience.resend_due(&self.k_experience, t_s, out);
    }

    /// A leg ended: close the episode.
    fn on_leg_end(&mut self, t_s: f64, out: &mut Outbox) {
        if let Some(last) = self.steps.last_mut() {
            last.done = true;
        }
        self.flush_experience(t_s, out);
        self.episode += 1;
        if let Some(x) = self.exploration.as_mut() {
            x.on_leg_end();
        }
        self.experience.note_episode(self.episode);
        self.step_index = 0;
    }

    fn reference(&mut self, tick: &TickContext, out: &mut Outbox) -> f64 {
        // The policy shapes the speed while driving; departures keep the
        // mission's dwell schedule, as with `spid`.
        if let Some(x) = self.exploration.as_mut() {
            x.on_tick(tick.dwelling, tick.hw.t_s);
        }
        let t = tick.hw.t_s;
        self.pace.record(t, tick.v_plan_mps);
        let base = match (self.use_pace, self.hand.as_mut()) {
            (true, Some(h)) => h.reference(t, self.pace.pace() * tick.v_plan_mps),
            (true, None) => self.pace.pace() * tick.v_plan_mps,
            (false, _) => tick.v_plan_mps,
        };
        // While exploring, the policy drives every start: it must learn the
        // first one, which no model covers.
        let exploring = self.exploration.is_some();
        if let Some(m) = self.start.as_mut() {
            m.on_tick(tick.dwelling, t, !exploring);
        }
        if !tick.dwelling && tick.hw.tick % RL_STEP_TICKS == 0 {
            self.rl_step(tick, base, out);
        }
        let start = self
            .start
            .as_mut()
            .and_then(|m| m.reference(t, base, tick.v_mps));
        // The base (gain 1) and the policy's gain on it, each through the same
        // start model; the judge picks which drives.
        let plain = start.unwrap_or(base);
        let policy = match start {
            Some(v) => v,
            None if self.policy_active() => self.gain * base,
            None => base,
        };
        let base_drives = self.base_drives();
        let (own, idle) = if base_drives {
            (plain, policy)
        } else {
            (policy, plain)
        };
        // The log goes on while exploring (later fits need it); the cap does not drive then.
        let (own, idle) = match self.people.as_mut() {
            Some(p) => {
                let seen = tick.perception.relative(tick.hw.pose, t);
                let bodies = boxes(seen.into_iter().map(|(a, l, _)| (a, l)));
                let capped = p.reference(t, tick.dt_s, own, bodies);
                if exploring {
                    (own, idle)
                } else {
                    (capped, idle.min(p.cap_mps()))
                }
            }
            None => (own, idle),
        };
        if base_drives {
            self.judge.record(t, idle, own);
        } else {
            self.judge.record(t, own, idle);
        }
        // Shared control logs what the robot drove either way (the actor reads
        // it beside each command); only outside training may the command drive.
        let shared = self.shared.reference(t, own);
        if exploring {
            own
        } else {
            shared
        }
    }

    fn on_tick_end(&mut self, tick: &TickContext, outcome: &TickOutcome) {
        // A standstill the safety layer, a turn, an E-stop, the operator's
        // mode or the operator's own command (driving now) explains is not
        // the policy's.
        if tick.mode == Mode::Assisted && !tick.dwelling && self.policy_active() {
            if let Some(ver) = self.policy.version() {
                let other = self.limited
                    || outcome.rotating
                    || tick.estop
                    || self.operator_drives()
                    || self.shared.driver() == Driver::Corrected
                    || self.base_drives();
                if self.stall.observe(
                    ver,
                    tick.dt_s,
                    outcome.v_ref_mps,
                    tick.v_plan_mps,
                    tick.v_mps,
                    other,
                ) {
                    self.policy.remember_benched(ver);
                    tracing::warn!(
                        version = ver,
                        held_s = STALL_FALLBACK_S,
                        "policy held the robot still against the plan: benched, SPID drives until the learner's next version"
                    );
                }
            }
        }
        self.limited = outcome.limited;
    }

    fn policy_version(&self) -> Option<u64> {
        // None while SPID stands in (no policy yet, or benched).
        self.policy.version().filter(|_| self.policy_active())
    }

    fn policy(&self) -> Option<&PolicySlot> {
        Some(&self.policy)
    }

    fn experience_backlog(&self) -> Option<usize> {
        Some(self.experience.pending_len())
    }
}

#[cfg(test)]
mod tests {
    use super::policy_slot::tests::update;
    use super::*;

    #[test]
    fn a_restart_keeps_a_stored_policy_newer_than_the_initial_one() {
        let dir = std::env::temp_dir().join(format!("ward-initial-policy-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let store = dir.join("policy.json");
        let sizes = [STATE_DIM, 4, ACTION_DIM];
        // An earlier run of the agent received and stored version 7.
        let mut earlier = PolicySlot::new(Some(store.clone()));
        earlier.offer(&update(7, &sizes)).expect("v7");
        let id = |s: &str| Id::new(s).expect("id");
        let mut cfg = AgentConfig::new(id("gh1"), id("r1"), ControllerKind::Ddpg);
        cfg.policy_store = Some(store);
        cfg.initial_policy = Some(update(3, &sizes));
        let keys = Keys::new(id("gh1"));
        let c = DdpgController::new(&cfg, &keys, "robot-agent/r1".into(), Rejections::default());
        assert_eq!(c.policy.version(), Some(7), "the stored policy drives");
        assert_eq!((c.policy.pending_version(), c.policy.rejected), (None, 0));
        // A first start (nothing stored) takes the initial one.
        cfg.policy_store = None;
        let c = DdpgController::new(&cfg, &keys, "robot-agent/r1".into(), Rejections::default());
        assert_eq!(c.policy.pending_version(), Some(3));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
