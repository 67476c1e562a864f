//! [`RobotAgent`]: the robot's brain as a task. Each `hw/state` tick it
//! estimates speed, tracks its progress on the mission, asks the active speed
//! controller for a reference, steers with pure pursuit, passes everything
//! through the safety layer, and answers with `hw/actuation`, `telemetry` and
//! acks. The agent only wires: what each part decides lives in its module.
//!
//! Commands, E-stops, IoT readings and depth frames are taken as they
//! arrive; a frame is made into bodies at the next tick, from that tick's pose.

use std::sync::Arc;

use ward_nav::Mission;
use ward_proto::{
    decode, Actuation, DecodeError, DepthScan, EStop, Envelope, FleetView, HwState, Id, IotReading,
    KeyKind, Keys, Mode, OperatorCommand, Pose2, RejectReason, SafetyLimit, SensorKind, Telemetry,
};
use ward_runtime::{Outbox, Rejections, Task, TaskId};

use crate::authority::Authority;
use crate::config::AgentConfig;
use crate::controllers::ddpg::PolicySlot;
use crate::controllers::{self, SpeedController, TickContext, TickOutcome};
use crate::motion::{Drive, DriveOut, Motion, RouteStep};
use crate::odometry::{Estimate, Odometry};
use crate::operator::{Applied, OperatorLink};
use crate::perception::Perception;
use crate::progress::MissionProgress;
use crate::pursuit::wrap_pi;
use crate::safety::{SafeCommand, SafetyInput, SafetyLayer};
use crate::sight::Sight;
use crate::spid::Spid;
use crate::surroundings::Surroundings;

pub const SERVICE: &str = "robot-agent";

/// Outside every zone of the map: creep (the planner's fallback too), m/s and m/s².
pub const OFF_MAP_SPEED_LIMIT_MPS: f64 = 0.3;
pub const OFF_MAP_ACCEL_LIMIT_MPS2: f64 = 0.3;
/// Telemetry speeds are clamped to the wire's range, m/s.
const TELEMETRY_SPEED_MAX_MPS: f64 = 5.0;
/// A control step longer than the body's tick period (10 Hz) misses its
/// deadline: the body's next state is already waiting.
pub const CONTROL_DEADLINE: std::time::Duration = std::time::Duration::from_millis(100);

/// The keys the agent itself reads and writes (controllers build their own).
struct AgentKeys {
    hw: String,
    depth: String,
    fleet: String,
    cmd: String,
    estop: String,
    actuation: String,
    telemetry: String,
    ack: String,
}

/// What a tick reports besides the actuation.
struct Report {
    v_mps: f64,
    v_plan_mps: f64,
    v_target_mps: f64,
    leg_len_m: f64,
    safe: SafeCommand,
}

/// Times of this agent run's first and newest body state, s.
#[derive(Debug, Default)]
struct BodyClock {
    first_s: Option<f64>,
    last_s: Option<f64>,
}

pub struct RobotAgent {
    id: TaskId,
    keys: Keys,
    k: AgentKeys,
    cfg: AgentConfig,
    mission: Arc<Mission>,
    controller: Box<dyn SpeedController>,
    drive: Drive,
    odometry: Odometry,
    progress: MissionProgress,
    operator: OperatorLink,
    surroundings: Surroundings,
    sight: Sight,
    /// When this run of the agent got its first and its newest body state.
    body: BodyClock,
    /// Issue time of a speed command that arrived since the last tick, s: how
    /// late it was is measured at the next tick, as shared control does.
    arrived_issued_s: Option<f64>,
    metrics: ward_runtime::metrics::RobotMetrics,
    /// A fleet: the other robots, and the traffic rule they are kept by.
    fleet: Option<crate::fleet::FleetAwareness>,
    pub rejections: Rejections,
    pub ticks: u64,
    /// The tracker has the gains for the operator's steps (else SPID's).
    tracks_operator: bool,
}

impl RobotAgent {
    pub fn new(cfg: AgentConfig, mission: Arc<Mission>) -> Result<Self, ward_proto::IdError> {
        let keys = Keys::new(cfg.site.clone());
        let r = &cfg.robot;
        let id = TaskId {
            service: Id::new(SERVICE)?,
            instance: r.clone(),
        };
        let rejections = Rejections::default();
        let controller = controllers::build(&cfg, &keys, id.src(), &rejections);
        let tracks_operator = controller.follows_operator();
        let gains = if tracks_operator {
            cfg.tracker.clone()
        } else {
            cfg.spid.clone()
        };
        Ok(RobotAgent {
            k: AgentKeys {
                hw: keys.hw_state(r),
                depth: keys.hw_depth(r),
                fleet: keys.hw_fleet(r),
                cmd: keys.robot_cmd(r),
                estop: keys.robot_estop(r),
                actuation: keys.hw_actuation(r),
                telemetry: keys.robot_telemetry(r),
                ack: keys.robot_ack(r),
            },
            id,
            keys,
            controller,
            drive: Drive::new(
                Spid::new(gains, cfg.model.clone()),
                SafetyLayer::new(cfg.safety.clone(), cfg.model.clone()),
            ),
            odometry: Odometry::default(),
            progress: MissionProgress::default(),
            operator: OperatorLink::new(Authority::new(
                cfg.trusted_operators.clone(),
                cfg.estop_store.clone(),
            )),
            surroundings: Surroundings::new(&mission),
            sight: Sight::new(&mission, &cfg),
            body: BodyClock::default(),
            arrived_issued_s: None,
            metrics: ward_runtime::metrics::global().robot(cfg.robot.as_str()),
            fleet: cfg
                .fleet
                .then(|| crate::fleet::FleetAwareness::new(&mission)),
            mission,
            rejections,
            ticks: 0,
            tracks_operator,
            cfg,
        })
    }

    pub fn estop_engaged(&self) -> bool {
        self.operator.estop()
    }

    pub fn cmd_gaps(&self) -> u64 {
        self.operator.gaps()
    }

    pub fn controller(&self) -> &dyn SpeedController {
        self.controller.as_ref()
    }

    /// The learned controller's policy slot (`ddpg` only).
    pub fn policy(&self) -> Option<&PolicySlot> {
        self.controller.policy()
    }

    /// Releases and mode changes refused since start.
    pub fn refused_authority(&self) -> u64 {
        self.operator.refused()
    }

    fn unauthorized(&self, key: &str, r: &crate::authority::Refusal) {
        let why = r.to_string();
        self.rejections
            .reject_reason(SERVICE, key, RejectReason::Unauthorized, &why);
    }

    fn reject(&self, key: &str, e: &DecodeError) {
        self.rejections.reject(SERVICE, key, e);
    }

    /// What the depth camera shows beyond the map.
    pub fn perception(&self) -> &Perception {
        self.sight.perception()
    }

    fn on_depth(&mut self, key: &str, env: Envelope<DepthScan>) {
        if let Err((reason, why)) = self.sight.on_depth(env.body, self.body.last_s) {
            self.rejections.reject_reason(SERVICE, key, reason, why);
        }
    }

    /// Everything that is not the body's state: commands, E-stops, IoT, and
    /// what the controller reads.
    fn handle_input(&mut self, key: &str, payload: &[u8]) {
        if key == self.k.cmd {
            match decode::<OperatorCommand>(key, payload) {
                Ok(env) => match self.operator.on_command(key, env) {
                    Applied::Speed {
                        sample,
                        new_operator,
                    } => {
                        if new_operator {
                            self.controller.on_new_operator();
                        }
                        self.arrived_issued_s = Some(sample.issued_at_s);
                        self.controller.on_speed_command(sample)
                    }
                    Applied::Goal(goal) => self.progress.set_goal(goal),
                    Applied::Refused(r) => self.unauthorized(key, &r),
                    Applied::Nothing => {}
                },
                Err(e) => self.reject(key, &e),
            }
        } else if key == self.k.depth {
            match decode::<DepthScan>(key, payload) {
                Ok(env) => self.on_depth(key, env),
                Err(e) => self.reject(key, &e),
            }
        } else if key == self.k.fleet && self.fleet.is_some() {
            match decode::<FleetView>(key, payload) {
                Ok(env) => {
                    if let Some(f) = &mut self.fleet {
                        f.on_view(env.body);
                    }
                }
                Err(e) => self.reject(key, &e),
            }
        } else if key == self.k.estop {
            match decode::<EStop>(key, payload) {
                Ok(env) => {
                    let now_s = self.body.last_s.unwrap_or(0.0);
                    if let Err(r) = self.operator.on_estop(env, now_s) {
                        self.unauthorized(key, &r);
                    }
                }
                Err(e) => self.reject(key, &e),
            }
        } else if !self.controller.on_message(key, payload) {
            match Keys::parse(key).map(|p| p.kind) {
                Ok(KeyKind::Iot { .. }) => match decode::<IotReading>(key, payload) {
                    Ok(env) => self.surroundings.on_reading(env.body),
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

    /// The speed the operator asks for now when the robot follows the
    /// operator (manual mode, or a controller that drives at the operator's
    /// speed); none when it follows the plan.
    fn operator_speed_mps(&self) -> Option<f64> {
        let cmd = self.operator.command_mps();
        match self.operator.mode {
            Mode::Manual => Some(cmd),
            Mode::Assisted => self.controller.operator_speed_mps(cmd),
            Mode::Autonomous => None,
        }
    }

    /// Steering on the leg, and the mission: arrive, turn toward the next leg, dwell, go.
    fn follow_route(&mut self, hw: &HwState, v: f64, out: &mut Outbox) -> RouteStep {
        let mission = Arc::clone(&self.mission);
        let t = hw.t_s;
        let leg = &mission.legs[self.progress.leg()];
        let mut steer = self
            .cfg
            .pursuit
            .steer(hw.pose, &leg.path, self.progress.s_m(), v);
        self.progress.advance_to(steer.s_m);
        if self.progress.arrive(leg.path.length_m(), v, t) {
            self.controller.on_leg_end(t, out);
        }
        let next = &mission.legs[Mission::next_leg(self.progress.leg())];
        let next_heading_rad = next.path.heading_at(0.0);
        let turned =
            wrap_pi(next_heading_rad - hw.pose.theta_rad).abs() < crate::progress::TURNED_TOL_RAD;
        let operator = self.operator_speed_mps();
        if self.progress.depart(turned, operator, mission.dwell_s, t) {
            steer = self.cfg.pursuit.steer(hw.pose, &next.path, 0.0, v);
        }
        RouteStep {
            steer,
            next_heading_rad,
            leg_len_m: mission.legs[self.progress.leg()].path.length_m(),
        }
    }

    /// What the safety layer is told about this tick.
    fn safety_input(&self, hw: &HwState, est: &Estimate) -> SafetyInput {
        let zone = self.mission.layout.zone_at([hw.pose.x_m, hw.pose.y_m]);
        let people = self.sight.approach(hw.pose, self.cfg.safety.ssm_stop_m);
        SafetyInput {
            v_meas_mps: est.v_mps,
            accel_meas_mps2: est.accel_mps2,
            zone_speed_limit_mps: zone.map_or(OFF_MAP_SPEED_LIMIT_MPS, |z| z.speed_limit_mps),
            zone_accel_limit_mps2: zone.map_or(OFF_MAP_ACCEL_LIMIT_MPS2, |z| z.accel_limit_mps2),
            front_range_m: hw.front_range_m,
            beacon_range_ahead_m: self.surroundings.beacon_range_ahead(
                self.progress.leg(),
                self.progress.s_m(),
                hw.t_s,
            ),
            person_range_m: hw.person_range_m,
            person_gap_m: people.gap_m,
            person_path_m: people.path_m,
            sensor_age_s: est.sensor_age_s,
            camera_age_s: self.sight.perception().age_s(hw.t_s),
            estop: self.operator.estop(),
            battery_v: hw.battery_v,
        }
    }

    fn control_step(&mut self, hw: Envelope<HwState>, out: &mut Outbox) {
        let started = std::time::Instant::now();
        self.step(hw, out);
        let m = &self.metrics;
        m.control_step(started.elapsed(), CONTROL_DEADLINE);
        let version = self.controller.policy_version().unwrap_or(0);
        m.policy_version
            .set(i64::try_from(version).unwrap_or(i64::MAX));
        if let Some(n) = self.controller.experience_backlog() {
            m.experience_backlog
                .set(i64::try_from(n).unwrap_or(i64::MAX));
        }
    }

    /// One control tick: the body's state in, its actuation and telemetry out.
    fn step(&mut self, hw: Envelope<HwState>, out: &mut Outbox) {
        let hw = hw.body;
        let t = hw.t_s;
        if self.odometry.first_tick() {
            // First tick of this process: the body may be anywhere on the route
            // (the agent restarted mid-mission), so find where before steering.
            self.progress.relocalise(&self.mission, hw.pose);
        }
        self.controller.on_tick_start(t, out);
        self.body.last_s = Some(t);
        self.body.first_s.get_or_insert(t);
        if let Some(issued) = self.arrived_issued_s.take() {
            self.metrics.uplink_delay_seconds.set((t - issued).max(0.0));
        }
        self.sight.on_tick(hw.pose, t);
        let est = self.odometry.update(&hw, self.cfg.model.wheel_radius_m);
        self.ticks += 1;

        let route = self.follow_route(&hw, est.v_mps, out);
        let mission = Arc::clone(&self.mission);
        let leg_index = self.progress.leg();
        let leg = &mission.legs[leg_index];
        let tick = TickContext {
            hw: &hw,
            dt_s: est.dt_s,
            v_mps: est.v_mps,
            accel_mps2: est.accel_mps2,
            mode: self.operator.mode,
            estop: self.operator.estop(),
            command_mps: self.operator.command_mps(),
            leg,
            leg_index,
            s_m: self.progress.s_m(),
            dwelling: self.progress.dwelling(),
            v_plan_mps: self.progress.v_plan_mps(&leg.profile),
            surroundings: &self.surroundings,
            perception: self.sight.perception(),
        };
        // Asked every tick whatever the mode: a learned controller keeps its
        // RL steps (and their experience) going.
        let r = self.controller.reference(&tick, out);
        let v_ref = match self.operator.mode {
            Mode::Autonomous => tick.v_plan_mps,
            Mode::Manual => tick.command_mps,
            Mode::Assisted => r,
        };
        let v_ref = match &self.fleet {
            Some(f) => f.limit(
                &self.cfg.robot,
                &mission,
                leg_index,
                tick.s_m,
                hw.pose,
                v_ref,
            ),
            None => v_ref,
        };
        let motion = Motion::plan(&self.cfg, &tick, &route, v_ref);
        let tracks_operator = self.controller.tracks_operator_now();
        if tracks_operator != self.tracks_operator {
            self.tracks_operator = tracks_operator;
            let g = if tracks_operator {
                &self.cfg.tracker
            } else {
                &self.cfg.spid
            };
            self.drive.tracker.set_gains(g);
        }
        let safety = self.safety_input(&hw, &est);
        let DriveOut { safe, v_track_mps } =
            self.drive.apply(&self.cfg, &hw, &est, &motion, &safety);
        self.controller.on_tick_end(
            &tick,
            &TickOutcome {
                v_ref_mps: v_ref,
                rotating: motion.rotating,
                limited: safe.limit != SafetyLimit::None,
            },
        );
        let report = Report {
            v_mps: tick.v_mps,
            v_plan_mps: tick.v_plan_mps,
            v_target_mps: v_track_mps,
            leg_len_m: route.leg_len_m,
            safe,
        };
        self.publish(&hw, &report, out);
    }

    /// This tick's actuation, the acks owed, and telemetry.
    fn publish(&mut self, hw: &HwState, r: &Report, out: &mut Outbox) {
        let (t, safe) = (hw.t_s, &r.safe);
        out.publish(
            &self.k.actuation,
            t,
            &Actuation {
                robot: self.cfg.robot.clone(),
                tick: hw.tick,
                duty: [safe.duty_l.clamp(-1.0, 1.0), safe.duty_r.clamp(-1.0, 1.0)],
                brake: safe.brake,
            },
        );
        for ack in self.operator.take_acks() {
            out.publish(&self.k.ack, t, &ack.to_ack(self.cfg.robot.clone(), t));
        }
        let vmax = TELEMETRY_SPEED_MAX_MPS;
        out.publish(
            &self.k.telemetry,
            t,
            &Telemetry {
                robot: self.cfg.robot.clone(),
                tick: hw.tick,
                t_s: t,
                pose: Pose2 {
                    theta_rad: wrap_pi(hw.pose.theta_rad),
                    ..hw.pose
                },
                v_mps: r.v_mps.clamp(-vmax, vmax),
                v_target_mps: r.v_target_mps.min(safe.v_cap_mps).clamp(-vmax, vmax),
                v_plan_mps: r.v_plan_mps.clamp(0.0, vmax),
                controller: self.controller.kind(),
                mode: self.operator.mode,
                goal: self.progress.goal(),
                route_s_m: self.progress.s_m().clamp(0.0, 1.0e5),
                route_len_m: r.leg_len_m,
                last_cmd: self.operator.last_command(t),
                estop: self.operator.estop(),
                safety: safe.limit,
                policy_version: self.controller.policy_version(),
                cmd_gaps: self.operator.gaps(),
                rejected: self.rejections.total(),
                arbitration: self.controller.arbitration(),
                run_started_s: self.body.first_s.unwrap_or(t),
            },
        );
    }
}

impl Task for RobotAgent {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        let mut s = vec![
            self.k.hw.clone(),
            self.k.depth.clone(),
            self.k.cmd.clone(),
            self.k.estop.clone(),
        ];
        if self.fleet.is_some() {
            s.push(self.k.fleet.clone());
        }
        // What it drives by; never a patient's vitals.
        s.extend(
            SensorKind::ALL
                .into_iter()
                .filter(|k| !k.is_patient_data())
                .map(|k| self.keys.iot_of(k)),
        );
        s.extend(self.controller.subscriptions());
        s
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        if key != self.k.hw {
            return self.handle_input(key, payload);
        }
        match decode::<HwState>(key, payload) {
            Ok(env) => self.control_step(env, out),
            Err(e) => self.reject(key, &e),
        }
    }
}
