//! From a tick's speed reference to wheel duties: the end-of-route cap,
//! turning in place at A and B or pursuing the path ([`Motion::plan`]), then
//! the reference ramp, the SPID speed loop, the yaw loop, and the safety
//! layer after both ([`Drive::apply`]). Pure: the agent hands in what the
//! tick knows.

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
/// How far the ramp's last value may sit from the measured speed before
/// the ramp restarts from the speed, m/s.
pub const RAMP_SLACK_MPS: f64 = 0.05;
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

/// The reference the speed loop tracks: the motion's target, never above
/// the safety layer's speed cap (an integrator pushing against the governor
/// winds up and lurches the robot forward when the cap lifts), and rising no
/// faster than the zone's acceleration limit. Falls pass at once: slowing
/// down is never delayed. The ramp rises from its own last value, not from
/// the measured speed (a reference always a step above the speed would let
/// the speed loop's overshoot ratchet it up), kept within [`RAMP_SLACK_MPS`]
/// of the speed: a robot braked well below its reference (a safety cap, a
/// bump) ramps up from where it is, not at a step, and a robot not yet
/// braked down to a fallen reference does not slow further than it must.
#[derive(Debug, Clone, Default)]
pub struct ReferenceRamp {
    prev_mps: Option<f64>,
}

impl ReferenceRamp {
    pub fn step(
        &mut self,
        target_mps: f64,
        v_meas_mps: f64,
        accel_limit_mps2: f64,
        dt_s: f64,
    ) -> f64 {
        let target = if target_mps.is_finite() {
            target_mps.max(0.0)
        } else {
            0.0
        };
        let v = if v_meas_mps.is_finite() {
            v_meas_mps.max(0.0)
        } else {
            0.0
        };
        let a = if accel_limit_mps2.is_finite() {
            accel_limit_mps2.max(0.0)
        } else {
            0.0
        };
        let dt = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        let from = self
            .prev_mps
            .map_or(v, |p| p.clamp(v - RAMP_SLACK_MPS, v + RAMP_SLACK_MPS));
        let r = target.min(from + a * dt);
        self.prev_mps = Some(r);
        r
    }
}

/// What the drive sends and what it tracked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOut {
    pub safe: SafeCommand,
    /// The shaped reference the speed loop tracked, m/s ([`ReferenceRamp`]).
    pub v_track_mps: f64,
}

/// The speed loop tracking the controller's reference, the yaw loop, and
/// the safety layer after both.
pub struct Drive {
    pub ramp: ReferenceRamp,
    pub tracker: Spid,
    pub safety: SafetyLayer,
}

impl Drive {
    pub fn new(tracker: Spid, safety: SafetyLayer) -> Self {
        Drive {
            ramp: ReferenceRamp::default(),
            tracker,
            safety,
        }
    }

    pub fn apply(
        &mut self,
        cfg: &AgentConfig,
        hw: &HwState,
        est: &Estimate,
        m: &Motion,
        input: &SafetyInput,
    ) -> DriveOut {
        let cap = self.safety.speed_caps(input).cap_mps;
        let v_track = self.ramp.step(
            m.v_target_mps.min(cap),
            est.v_mps,
            input.zone_accel_limit_mps2,
            est.dt_s,
        );
        let duty = self
            .tracker
            .step(v_track, est.v_mps, est.accel_mps2, hw.battery_v, est.dt_s)
            .duty;
        let diff = cfg
            .model
            .diff_duty_for_yaw_rate(m.omega_radps, hw.battery_v)
            + cfg.yaw_kp * (m.omega_radps - hw.yaw_rate_radps);
        let safe = self.safety.apply(
            input,
            Proposal {
                duty,
                diff_duty: diff,
            },
        );
        DriveOut {
            safe,
            v_track_mps: v_track,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::ReferenceRamp;

    fn close(got: f64, want: f64) {
        assert!((got - want).abs() < 1e-9, "{got} != {want}");
    }

    #[test]
    fn the_ramp_rises_at_the_accel_limit_and_falls_at_once() {
        let mut r = ReferenceRamp::default();
        // Held at 0.4 m/s by a cap, the cap lifts and the target jumps to 0.9.
        close(r.step(0.4, 0.4, 0.5, 0.1), 0.4);
        let mut prev = 0.4;
        for _ in 0..8 {
            let v = r.step(0.9, prev, 0.5, 0.1);
            assert!((v - prev - 0.05).abs() < 1e-12, "{prev} -> {v}");
            prev = v;
        }
        assert!((prev - 0.8).abs() < 1e-9);
        close(r.step(0.9, 0.8, 0.5, 0.1), 0.85);
        close(r.step(0.9, 0.85, 0.5, 0.1), 0.9);
        // Slowing passes through in one tick.
        close(r.step(0.2, 0.9, 0.5, 0.1), 0.2);
        // A robot braked far below its reference ramps up from its own speed.
        let mut low = ReferenceRamp::default();
        close(low.step(0.3, 0.3, 0.5, 0.1), 0.3);
        close(low.step(0.9, 0.02, 0.5, 0.1), 0.12);
        // A robot well above the last reference (it has not braked yet) ramps
        // from just below its own speed; a small overshoot does not move the ramp.
        close(r.step(1.0, 0.6, 0.5, 0.1), 0.6);
        close(r.step(1.0, 0.64, 0.5, 0.1), 0.65);
        // Bad input never raises the reference.
        close(r.step(f64::NAN, 0.6, 0.5, 0.1), 0.0);
        close(r.step(1.0, f64::NAN, f64::NAN, 0.1), 0.0);
    }
}
