//! From a tick's speed reference to wheel duties: the end-of-route cap,
//! turning in place at A and B or pursuing the path ([`Motion::plan`]), then
//! the SPID speed loop, the yaw loop, and the safety layer after both
//! ([`Drive::apply`]). Pure: the agent hands in what the tick knows.

use ward_proto::HwState;

use crate::config::AgentConfig;
use crate::controllers::TickContext;
use crate::odometry::Estimate;
use crate::pursuit::{wrap_pi, Steer};
use crate::safety::{Proposal, SafeCommand, SafetyInput, SafetyLayer};
use crate::spid::Spid;

/// Speed used to turn path curvature into a yaw rate when going slower, m/s.
pub const MIN_TURN_SPEED_MPS: f64 = 0.2;
/// Deceleration the end-of-route cap plans with, m/s²: nobody may drive past
/// the end of a leg, so the reference never exceeds √(2·a·distance left).
pub const END_DECEL_MPS2: f64 = 0.4;
/// Turning in place: yaw rate per rad of heading error, 1/s (capped by `turn_rate_radps`).
pub const ROTATE_GAIN_PER_S: f64 = 1.5;
/// Dwelling, the robot keeps turning toward the next leg until within this, rad.
pub const DWELL_ALIGN_TOL_RAD: f64 = 0.05;

/// Steering and the mission's state after this tick's route step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteStep {
    pub steer: Steer,
    /// Heading of the next leg's start, rad (dwelling turns toward it).
    pub next_heading_rad: f64,
    pub leg_len_m: f64,
}

/// What the drive is asked for before the safety layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub v_target_mps: f64,
    pub omega_radps: f64,
    pub rotating: bool,
}

impl Motion {
    /// Speed target and yaw rate: rotate in place when badly misaligned
    /// (turning round at A and B), otherwise pursue the path.
    pub fn plan(cfg: &AgentConfig, tick: &TickContext, route: &RouteStep, v_ref: f64) -> Motion {
        // Nobody may drive past the end of the route: cap by the stopping distance.
        let end_cap = (2.0 * END_DECEL_MPS2 * (route.leg_len_m - tick.s_m).max(0.0)).sqrt();
        let mut v_target = if tick.dwelling {
            0.0
        } else {
            v_ref.min(end_cap)
        };
        let (heading_err, rotating) = if tick.dwelling {
            let e = wrap_pi(route.next_heading_rad - tick.hw.pose.theta_rad);
            (e, e.abs() > DWELL_ALIGN_TOL_RAD)
        } else {
            let e = route.steer.heading_error_rad;
            (e, cfg.pursuit.rotate_in_place_needed(e))
        };
        let omega = if rotating {
            v_target = 0.0;
            let max = cfg.turn_rate_radps;
            (ROTATE_GAIN_PER_S * heading_err).clamp(-max, max)
        } else if tick.dwelling {
            0.0
        } else {
            // Keep turning onto the path even when a safety cap holds the
            // robot to a crawl: at v → 0, κ·v would stop the turn and leave it
            // facing the obstacle that slowed it.
            route.steer.curvature_1pm * tick.v_mps.max(MIN_TURN_SPEED_MPS)
        };
        Motion {
            v_target_mps: v_target,
            omega_radps: omega,
            rotating,
        }
    }
}

/// The speed loop tracking the controller's reference, the yaw loop, and
/// the safety layer after both.
pub struct Drive {
    pub tracker: Spid,
    pub safety: SafetyLayer,
}

impl Drive {
    pub fn apply(
        &mut self,
        cfg: &AgentConfig,
        hw: &HwState,
        est: &Estimate,
        m: &Motion,
        input: &SafetyInput,
    ) -> SafeCommand {
        let duty = self
            .tracker
            .step(
                m.v_target_mps,
                est.v_mps,
                est.accel_mps2,
                hw.battery_v,
                est.dt_s,
            )
            .duty;
        let diff = cfg
            .model
            .diff_duty_for_yaw_rate(m.omega_radps, hw.battery_v)
            + cfg.yaw_kp * (m.omega_radps - hw.yaw_rate_radps);
        self.safety.apply(
            input,
            Proposal {
                duty,
                diff_duty: diff,
            },
        )
    }
}
