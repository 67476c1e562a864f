//! The scripted teleoperator: a model of the doctor driving, producing the
//! operator intent `v_ref(t)` every metric is measured against (SPEC §3,
//! paper §4 "natural control profiles").
//!
//! The doctor watches the robot's camera (here: the true world), aims for the
//! zone's preferred speed scaled by a personal preference, slows for people
//! ahead, stops before closed doors until they open, sometimes pauses at the
//! nurse station, dwells at each end of the route, reacts with a human lag,
//! ramps the setpoint like a hand on a slider, and is never perfectly steady.

use std::collections::VecDeque;
use std::sync::Arc;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use ward_nav::Mission;
use ward_proto::Truth;

use crate::rng::stream;

mod fleet;

/// How far ahead on the plan the operator (and the robot's planner) reads the
/// target speed, m: at rest at the start the plan is 0, the intent is not.
pub const PLAN_LOOKAHEAD_M: f64 = 0.25;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorParams {
    /// Perception-to-hand delay of a human operator (simple reaction ~0.25 s,
    /// choice reaction with a video feed ~0.5–1 s).
    pub reaction_s: f64,
    /// How far ahead in time the operator reads the target speed curve, s: a
    /// driver who knows the route starts to slow or speed up before the
    /// change reaches the robot (preview control). 0: only the curve under
    /// the robot (plus [`PLAN_LOOKAHEAD_M`]).
    pub preview_s: f64,
    /// How fast the operator moves the speed setpoint up / down, m/s².
    pub ramp_up_mps2: f64,
    pub ramp_down_mps2: f64,
    /// Leaving an end of the route, the hand ramps up at this rate instead
    /// until the setpoint first reaches what the operator wants (a soft start,
    /// gentler than the planner's), m/s²; none: `ramp_up_mps2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_ramp_mps2: Option<f64>,
    /// Per-trial preference: fraction of the zone's preferred speed.
    pub preference: [f64; 2],
    /// Hand unsteadiness: Ornstein–Uhlenbeck noise, std dev and time constant.
    pub jitter_mps: f64,
    pub jitter_tau_s: f64,
    /// Slow to `people_slow_mps` for anyone this close ahead and this close sideways.
    pub people_ahead_m: f64,
    pub people_lateral_m: f64,
    pub people_slow_mps: f64,
    /// Stop this far short of a closed door; look this far ahead for doors.
    pub door_gap_m: f64,
    pub door_look_m: f64,
    /// Within this gap of a closed door, creep at no more than `people_slow_mps`.
    pub door_slow_m: f64,
    /// Deceleration the operator plans with when stopping for a door.
    pub stop_decel_mps2: f64,
    /// Dwell at each end: the mission's planned dwell ± this (uniform).
    pub dwell_jitter_s: f64,
    /// Chance of a pause at the nurse station on each pass, and its duration.
    pub nurse_pause_prob: f64,
    pub nurse_pause_s: [f64; 2],
    /// Within this distance of the leg's end the robot counts as arrived.
    pub arrive_tol_m: f64,
}

impl Default for OperatorParams {
    fn default() -> Self {
        OperatorParams {
            reaction_s: 0.6,
            preview_s: 0.0,
            ramp_up_mps2: 0.4,
            ramp_down_mps2: 0.6,
            start_ramp_mps2: None,
            preference: [0.95, 1.02],
            jitter_mps: 0.015,
            jitter_tau_s: 3.0,
            people_ahead_m: 4.0,
            people_lateral_m: 1.3,
            people_slow_mps: 0.3,
            door_gap_m: 0.8,
            door_look_m: 5.0,
            door_slow_m: 1.5,
            stop_decel_mps2: 0.3,
            dwell_jitter_s: 4.0,
            nurse_pause_prob: 0.25,
            nurse_pause_s: [4.0, 8.0],
            arrive_tol_m: 0.5,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    Driving,
    Dwelling { until_s: f64 },
    Pausing { until_s: f64 },
}

/// What the operator wants this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intent {
    pub v_ref_mps: f64,
    /// The route's planned speed where the operator looks (0 while stopped at an end).
    pub v_plan_mps: f64,
    pub leg: usize,
    pub phase: Phase,
}

pub struct ScriptedOperator {
    p: OperatorParams,
    mission: Arc<Mission>,
    rng: ChaCha8Rng,
    preference: f64,
    leg: usize,
    s_m: f64,
    phase: Phase,
    /// (time, desired speed) waiting out the reaction delay.
    pending: VecDeque<(f64, f64)>,
    perceived_mps: f64,
    setpoint_mps: f64,
    jitter_mps: f64,
    last_t_s: Option<f64>,
    /// Arc length of each door's and the nurse station's crossing, per leg.
    door_s: [Vec<(usize, f64)>; 2],
    /// Per leg: the stretches `(from_s, to_s)` too narrow for two robots.
    narrow: [Vec<(f64, f64)>; 2],
    nurse_s: [f64; 2],
    nurse_decided: bool,
    /// Since the last departure, until the setpoint first reaches the intent.
    starting: bool,
    /// The robot this operator drives (none: the world's first).
    robot: Option<ward_proto::Id>,
}

impl ScriptedOperator {
    pub fn new(params: OperatorParams, mission: Arc<Mission>, seed: u64) -> Self {
        Self::with_stream(params, mission, stream(seed, "operator"))
    }

    /// The operator of robot `robot`, the `index`-th of a fleet (its own
    /// random draws; the first one's are [`ScriptedOperator::new`]'s), which
    /// starts `start_s_m` along the first leg.
    pub fn for_robot(
        params: OperatorParams,
        mission: Arc<Mission>,
        seed: u64,
        robot: ward_proto::Id,
        index: usize,
        start_s_m: f64,
    ) -> Self {
        let rng = match index {
            0 => stream(seed, "operator"),
            i => stream(seed, &format!("operator/{i}")),
        };
        let mut op = Self::with_stream(params, mission, rng);
        op.robot = Some(robot);
        op.s_m = start_s_m;
        op
    }

    fn with_stream(params: OperatorParams, mission: Arc<Mission>, mut rng: ChaCha8Rng) -> Self {
        let [lo, hi] = params.preference;
        let preference = if hi > lo {
            rng.random_range(lo..hi)
        } else {
            lo
        };
        let door_s = [0, 1].map(|leg| {
            let path = &mission.legs[leg].path;
            mission
                .layout
                .doors
                .iter()
                .enumerate()
                .map(|(i, d)| (i, path.project(d.rect.centre_m(), None)))
                .collect()
        });
        let nurse_s = [0, 1].map(|leg| {
            mission.legs[leg]
                .path
                .project(mission.layout.nurse_station_m, None)
        });
        let narrow = [0, 1].map(|leg| ward_nav::traffic::narrow_stretches(&mission, leg));
        ScriptedOperator {
            p: params,
            mission,
            rng,
            preference,
            leg: 0,
            s_m: 0.0,
            phase: Phase::Driving,
            pending: VecDeque::new(),
            perceived_mps: 0.0,
            setpoint_mps: 0.0,
            jitter_mps: 0.0,
            last_t_s: None,
            door_s,
            nurse_s,
            narrow,
            nurse_decided: false,
            starting: true,
            robot: None,
        }
    }

    pub fn preference(&self) -> f64 {
        self.preference
    }

    /// The operator's intent given the world at `truth.t_s`.
    pub fn step(&mut self, truth: &Truth) -> Intent {
        let t = truth.t_s;
        let dt = self.last_t_s.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t_s = Some(t);
        let mine = match &self.robot {
            Some(id) => truth.robots.iter().find(|r| &r.robot == id),
            None => truth.robots.first(),
        };
        let Some(robot) = mine else {
            return self.intent(0.0);
        };
        let leg = &self.mission.legs[self.leg];
        let pos = [robot.pose.x_m, robot.pose.y_m];
        self.s_m = leg.path.project(pos, Some(self.s_m));
        let len = leg.path.length_m();

        // Phase changes happen on what the operator sees now; their effect on
        // the hand goes through the reaction delay below.
        match self.phase {
            Phase::Driving if self.s_m >= len - self.p.arrive_tol_m && robot.v_mps.abs() < 0.05 => {
                let j = self.p.dwell_jitter_s;
                let dwell = self.mission.dwell_s
                    + if j > 0.0 {
                        self.rng.random_range(-j..j)
                    } else {
                        0.0
                    };
                self.phase = Phase::Dwelling { until_s: t + dwell };
            }
            Phase::Dwelling { until_s } if t >= until_s => {
                self.leg = Mission::next_leg(self.leg);
                self.s_m = 0.0;
                self.nurse_decided = false;
                self.starting = true;
                self.phase = Phase::Driving;
            }
            Phase::Pausing { until_s } if t >= until_s => self.phase = Phase::Driving,
            Phase::Driving if !self.nurse_decided && self.s_m >= self.nurse_s[self.leg] => {
                self.nurse_decided = true;
                if self
                    .rng
                    .random_bool(self.p.nurse_pause_prob.clamp(0.0, 1.0))
                {
                    let [lo, hi] = self.p.nurse_pause_s;
                    let d = if hi > lo {
                        self.rng.random_range(lo..hi)
                    } else {
                        lo
                    };
                    self.phase = Phase::Pausing { until_s: t + d };
                }
            }
            _ => {}
        }

        let desired = match self.phase {
            Phase::Driving => self.desired_driving(truth, &robot.robot, pos, robot.pose.theta_rad),
            Phase::Dwelling { .. } | Phase::Pausing { .. } => 0.0,
        };

        // Reaction delay: the hand follows what was perceived `reaction_s` ago.
        self.pending.push_back((t, desired));
        while let Some(&(ts, v)) = self.pending.front() {
            if ts <= t - self.p.reaction_s + 1e-9 {
                self.perceived_mps = v;
                self.pending.pop_front();
            } else {
                break;
            }
        }
        // The hand ramps the slider.
        let err = self.perceived_mps - self.setpoint_mps;
        // A trained operator ramps no faster than the zone the robot is in
        // allows it to accelerate: the limit its safety layer enforces.
        let zone_accel = self.mission.layout.zone_at(pos).map_or_else(
            || self.mission.legs[self.leg].profile.accel_limit_at(self.s_m),
            |z| z.accel_limit_mps2,
        );
        let ramp_up = match self.p.start_ramp_mps2 {
            Some(r) if self.starting => r,
            _ => self.p.ramp_up_mps2,
        };
        let step = if err >= 0.0 {
            err.min(ramp_up.min(zone_accel) * dt)
        } else {
            err.max(-self.p.ramp_down_mps2 * dt)
        };
        self.setpoint_mps += step;
        if self.starting
            && self.phase == Phase::Driving
            && self.setpoint_mps >= self.perceived_mps
            && self.perceived_mps > 0.0
        {
            self.starting = false;
        }
        // Unsteadiness, only while moving: a stopped operator holds zero.
        if dt > 0.0 && self.p.jitter_tau_s > 0.0 {
            let a = (-dt / self.p.jitter_tau_s).exp();
            let sd = self.p.jitter_mps * (1.0 - a * a).sqrt();
            let n = Normal::new(0.0, sd.max(1e-12))
                .map(|d| d.sample(&mut self.rng))
                .unwrap_or(0.0);
            self.jitter_mps = a * self.jitter_mps + n;
        }
        let v = if self.setpoint_mps > 0.05 {
            (self.setpoint_mps + self.jitter_mps).max(0.0)
        } else {
            self.setpoint_mps.max(0.0)
        };
        self.intent(v)
    }

    fn intent(&self, v: f64) -> Intent {
        let v_plan_mps = match self.phase {
            Phase::Dwelling { .. } => 0.0,
            _ => self.mission.legs[self.leg]
                .profile
                .at(self.s_m + PLAN_LOOKAHEAD_M),
        };
        Intent {
            v_ref_mps: v,
            v_plan_mps,
            leg: self.leg,
            phase: self.phase,
        }
    }

    fn desired_driving(
        &self,
        truth: &Truth,
        me: &ward_proto::Id,
        pos: [f64; 2],
        heading: f64,
    ) -> f64 {
        let leg = &self.mission.legs[self.leg];
        // The operator looks a little ahead: standing at the start, the plan
        // there is zero but the intent is to get going.
        let ahead = self.s_m + PLAN_LOOKAHEAD_M;
        let mut v = if self.p.preview_s > 0.0 {
            // Where the robot will be in `preview_s` at the speed planned here.
            let reach = leg.profile.at(ahead).max(0.3) * self.p.preview_s;
            leg.profile.at(ahead + reach)
        } else {
            leg.profile.at(ahead)
        } * self.preference;
        // The preference may not push past the limit of the zone the robot is in.
        let zone_limit = self
            .mission
            .layout
            .zone_at(pos)
            .map_or_else(|| leg.profile.limit_at(self.s_m), |z| z.speed_limit_mps);
        v = v.min(zone_limit);
        let (c, s) = (heading.cos(), heading.sin());
        for p in &truth.people {
            let d = [p.x_m - pos[0], p.y_m - pos[1]];
            let along = d[0] * c + d[1] * s;
            let lateral = (-d[0] * s + d[1] * c).abs();
            if along > 0.0 && along < self.p.people_ahead_m && lateral < self.p.people_lateral_m {
                v = v.min(self.p.people_slow_mps);
            }
        }
        let r = self.mission.layout.robot_radius_m;
        v = self.fleet_limit(truth, me, pos, heading, v);
        for &(i, ds) in &self.door_s[self.leg] {
            let gap = ds - self.s_m - r;
            if gap < -0.3 || gap > self.p.door_look_m {
                continue;
            }
            let open = truth.doors.get(i).map_or(1.0, |d| d.open_frac);
            if open < 0.9 {
                let room = (gap - self.p.door_gap_m).max(0.0);
                v = v.min((2.0 * self.p.stop_decel_mps2 * room).sqrt());
                if gap < self.p.door_slow_m {
                    v = v.min(self.p.people_slow_mps);
                }
            }
        }
        v.max(0.0)
    }
}
