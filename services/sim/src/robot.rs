//! [`RobotSlot`]: what the sim keeps for one robot of the ward: its scripted
//! operator, the motor driver's last input and watchdog, and its
//! ground-truth trace.

use std::sync::{Arc, Mutex};

use ward_nav::Mission;
use ward_proto::{Actuation, Keys, Truth};
use ward_sim::dynamics::DriveInput;
use ward_sim::{Phase, ScriptedOperator};

use crate::task::{SimConfig, SimRobot, TickRecord, Trace, BODY_WATCHDOG_TICKS};

pub(crate) struct RobotSlot {
    pub id: ward_proto::Id,
    operator: ScriptedOperator,
    pub input: DriveInput,
    /// Ticks since the last actuation arrived (real-time runs).
    ticks_since_actuation: u32,
    pub goals: u32,
    last_phase_dwell: bool,
    pub trace: Trace,
    pub key_actuation: String,
}

impl RobotSlot {
    /// Robot `index` of the fleet; the first robot's random streams are a
    /// one-robot sim's.
    pub fn new(
        keys: &Keys,
        r: &SimRobot,
        index: usize,
        cfg: &SimConfig,
        mission: Arc<Mission>,
    ) -> Self {
        let operator = ScriptedOperator::for_robot(
            r.operator.clone().unwrap_or_else(|| cfg.operator.clone()),
            mission,
            cfg.seed,
            r.id.clone(),
            index,
            r.start_s_m,
        );
        RobotSlot {
            id: r.id.clone(),
            operator,
            input: DriveInput::default(),
            ticks_since_actuation: 0,
            goals: 0,
            last_phase_dwell: false,
            trace: Arc::new(Mutex::new(Vec::new())),
            key_actuation: keys.hw_actuation(&r.id),
        }
    }

    /// The operator looks at `truth`; the tick is recorded. Returns the
    /// speed the operator asks for.
    pub fn observe(&mut self, truth: &Truth) -> f64 {
        let intent = self.operator.step(truth);
        let dwelling = matches!(intent.phase, Phase::Dwelling { .. });
        if dwelling && !self.last_phase_dwell {
            self.goals += 1;
        }
        self.last_phase_dwell = dwelling;
        if let Some(r) = truth.robots.iter().find(|r| r.robot == self.id) {
            if let Ok(mut tr) = self.trace.lock() {
                tr.push(TickRecord {
                    tick: truth.tick,
                    t_s: truth.t_s,
                    x_m: r.pose.x_m,
                    y_m: r.pose.y_m,
                    theta_rad: r.pose.theta_rad,
                    v_mps: r.v_mps,
                    v_ref_mps: intent.v_ref_mps,
                    v_plan_mps: intent.v_plan_mps,
                    collisions: r.collisions,
                    clearance_m: r.min_clearance_m,
                    near_person_s: r.near_person_s,
                    goals_reached: self.goals,
                    robot_collisions: r.robot_collisions,
                    robot_clearance_m: r.min_robot_clearance_m,
                });
            }
        }
        intent.v_ref_mps
    }

    pub fn actuate(&mut self, a: &Actuation) {
        self.input = DriveInput {
            duty_l: a.duty[0],
            duty_r: a.duty[1],
            brake: a.brake,
        };
        self.ticks_since_actuation = 0;
    }

    /// The motor driver's own watchdog: with no command for half a second
    /// (brain crashed, link lost) the body brakes instead of driving blind.
    pub fn watchdog(&mut self) {
        self.ticks_since_actuation = self.ticks_since_actuation.saturating_add(1);
        if self.ticks_since_actuation > BODY_WATCHDOG_TICKS {
            self.input = DriveInput {
                duty_l: 0.0,
                duty_r: 0.0,
                brake: true,
            };
        }
    }
}
