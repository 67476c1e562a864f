//! Segmented PID (SPID) speed controller, paper §4: "categorise the conditions into cases,
//! and use PID with different P, I, D gains per case". The cases are `Start`, `Cruise`,
//! `Decelerate` and `LowSpeed`. Output is the common-mode duty:
//!
//! `duty = ff_gain·duty_for_speed(v_ref) + accel_ff_gain·τ·(dv_ref/dt)/(k_v·V) + P + I + D`
//!
//! with P on the speed error, D on the *measured* acceleration (filtered; no derivative kick
//! on reference steps), I stored in duty units so switching segments (whose `ki` differ)
//! never jumps the output; on a switch the integrator also absorbs the P/D difference
//! (bumpless transfer). Anti-windup: conditional integration (no integration that pushes a
//! saturated output further) plus a per-segment clamp `±i_limit`.

use crate::drive_model::DriveModel;
use serde::{Deserialize, Serialize};

/// PID gains of one segment. Units: duty per (m/s) of error for `kp`, duty per (m/s·s) for
/// `ki`, duty per (m/s²) of measured acceleration for `kd`, duty for `i_limit`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Integrator clamp, duty (the integrator only trims model error: the feed-forward
    /// carries the bulk of the duty).
    pub i_limit: f64,
}

/// All SPID settings. Defaults were tuned in closed loop against the plant model in
/// `tests/control.rs` (trapezoid 0 → 0.9 → 0.35 → 0 m/s, 10 Hz control).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpidGains {
    /// Reference rising from (near) standstill: firm P to break away from static friction.
    pub start: PidGains,
    /// Steady travel: moderate P, I removes the model's steady-state error.
    pub cruise: PidGains,
    /// Reference falling or below the speed: stronger P so the robot sheds speed promptly.
    pub decel: PidGains,
    /// Reference below `low_speed_mps`: softer gains, the encoder speed is quantised there.
    pub low: PidGains,
    /// Weight of the steady-state feed-forward `duty_for_speed(v_ref)` (1 = trust the model).
    pub ff_gain: f64,
    /// Weight of the acceleration feed-forward `τ·dv_ref/dt` (1 = trust the model's lag).
    pub accel_ff_gain: f64,
    /// Time constant of the low-pass on the measured acceleration used by D, s (two
    /// control ticks: the finite-difference acceleration is noisy).
    pub d_filter_s: f64,
    /// Time constant of the low-pass on the reference rate, s: operator commands are steps;
    /// filtering turns them into a usable rate for the segment logic and feed-forward.
    pub ref_rate_filter_s: f64,
    /// Reference rate above which the reference counts as rising, m/s².
    pub rising_threshold_mps2: f64,
    /// Reference rate below minus this counts as falling, m/s².
    pub falling_threshold_mps2: f64,
    /// A rise that began below this speed is a start, m/s (paper: starting from rest).
    pub start_ref_mps: f64,
    /// Below this measured speed an accelerating robot is still starting, m/s.
    pub start_speed_mps: f64,
    /// Reference this much below the speed means decelerating, m/s.
    pub decel_margin_mps: f64,
    /// References below this use the low-speed gains, m/s.
    pub low_speed_mps: f64,
    /// Reference and speed below these hold the robot at rest: output 0, integrator cleared
    /// (so no stale integral creeps the robot forward), m/s.
    pub stop_ref_mps: f64,
    pub stop_speed_mps: f64,
}

impl Default for SpidGains {
    fn default() -> Self {
        Self {
            // Tuned by the grid in tests/control.rs (`tune_grid`): cruise kp 0.6, ki 0.5,
            // i_limit 0.05; start/decel ×1.25, low speed ×0.8.
            start: PidGains {
                kp: 0.75,
                ki: 0.625,
                kd: 0.02,
                i_limit: 0.05,
            },
            cruise: PidGains {
                kp: 0.6,
                ki: 0.5,
                kd: 0.02,
                i_limit: 0.05,
            },
            decel: PidGains {
                kp: 0.75,
                ki: 0.625,
                kd: 0.02,
                i_limit: 0.05,
            },
            low: PidGains {
                kp: 0.48,
                ki: 0.4,
                kd: 0.02,
                i_limit: 0.05,
            },
            ff_gain: 1.0,
            accel_ff_gain: 1.0,
            d_filter_s: 0.2,
            ref_rate_filter_s: 0.2,
            rising_threshold_mps2: 0.05,
            falling_threshold_mps2: 0.05,
            start_ref_mps: 0.1,
            start_speed_mps: 0.15,
            decel_margin_mps: 0.05,
            low_speed_mps: 0.3,
            stop_ref_mps: 0.01,
            stop_speed_mps: 0.02,
        }
    }
}

impl SpidGains {
    pub fn gains(&self, segment: Segment) -> PidGains {
        match segment {
            Segment::Start => self.start,
            Segment::Cruise => self.cruise,
            Segment::Decelerate => self.decel,
            Segment::LowSpeed => self.low,
        }
    }
}

/// The operating case the controller is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Segment {
    Start,
    Cruise,
    Decelerate,
    LowSpeed,
}

/// One SPID output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpidOut {
    /// Common-mode duty, clamped to ±`DriveModel::max_duty` (≤ 1).
    pub duty: f64,
    pub segment: Segment,
}

/// The segmented PID controller and its state.
#[derive(Debug, Clone)]
pub struct Spid {
    gains: SpidGains,
    model: DriveModel,
    /// Integral term, duty units.
    integ: f64,
    accel_filt_mps2: f64,
    ref_rate_mps2: f64,
    prev_ref_mps: Option<f64>,
    /// Reference value when the current rise began (or the reference, when not rising).
    rise_origin_mps: f64,
    segment: Segment,
    /// P + D of the last step, for bumpless switching.
    last_pd: f64,
}

fn finite_or(x: f64, fallback: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        fallback
    }
}

impl Spid {
    pub fn new(gains: SpidGains, model: DriveModel) -> Self {
        Self {
            gains,
            model,
            integ: 0.0,
            accel_filt_mps2: 0.0,
            ref_rate_mps2: 0.0,
            prev_ref_mps: None,
            rise_origin_mps: 0.0,
            segment: Segment::LowSpeed,
            last_pd: 0.0,
        }
    }

    pub fn gains(&self) -> &SpidGains {
        &self.gains
    }

    pub fn model(&self) -> &DriveModel {
        &self.model
    }

    /// Track with other gains from the next step on, keeping the loop's state
    /// (a reference that changes hands mid-drive must not kick the duty).
    pub fn set_gains(&mut self, gains: &SpidGains) {
        self.gains.clone_from(gains);
    }

    pub fn segment(&self) -> Segment {
        self.segment
    }

    /// Integrator state, duty units.
    pub fn integral(&self) -> f64 {
        self.integ
    }

    /// Forget all state (e.g. after an E-stop or a controller switch).
    pub fn reset(&mut self) {
        *self = Self::new(self.gains.clone(), self.model.clone());
    }

    fn classify(&self, v_ref: f64, v_meas: f64, accel: f64) -> Segment {
        let g = &self.gains;
        let rising = self.ref_rate_mps2 > g.rising_threshold_mps2;
        let falling = self.ref_rate_mps2 < -g.falling_threshold_mps2;
        if falling || v_ref < v_meas - g.decel_margin_mps {
            Segment::Decelerate
        } else if (rising && self.rise_origin_mps < g.start_ref_mps)
            || (v_meas < g.start_speed_mps && accel > 0.0 && v_ref > v_meas)
        {
            Segment::Start
        } else if v_ref < g.low_speed_mps {
            Segment::LowSpeed
        } else {
            Segment::Cruise
        }
    }

    /// One control step. `v_ref_mps` is clamped to ≥ 0 (the robot never reverses); a
    /// non-finite reference means stop, a non-finite measurement disables feedback for the
    /// step (feed-forward only), a non-positive or non-finite `dt_s` freezes the state.
    pub fn step(
        &mut self,
        v_ref_mps: f64,
        v_meas_mps: f64,
        accel_meas_mps2: f64,
        battery_v: f64,
        dt_s: f64,
    ) -> SpidOut {
        let v_ref = finite_or(v_ref_mps, 0.0).max(0.0);
        let meas_ok = v_meas_mps.is_finite();
        let v_meas = if meas_ok { v_meas_mps } else { v_ref };
        let accel = finite_or(accel_meas_mps2, 0.0);
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let max_duty = self.model.max_duty.clamp(0.0, 1.0);
        let g = self.gains.clone();

        // Reference rate (filtered) and the origin of the current rise.
        if dt > 0.0 {
            let raw = self.prev_ref_mps.map_or(0.0, |p| (v_ref - p) / dt);
            let a = dt / (g.ref_rate_filter_s.max(0.0) + dt);
            self.ref_rate_mps2 += a * (raw - self.ref_rate_mps2);
            let ad = dt / (g.d_filter_s.max(0.0) + dt);
            self.accel_filt_mps2 += ad * (accel - self.accel_filt_mps2);
        }
        self.prev_ref_mps = Some(v_ref);
        if self.ref_rate_mps2 <= g.rising_threshold_mps2 {
            self.rise_origin_mps = v_ref;
        } else {
            self.rise_origin_mps = self.rise_origin_mps.min(v_ref);
        }

        // Hold at rest.
        if v_ref < g.stop_ref_mps && v_meas.abs() < g.stop_speed_mps {
            self.integ = 0.0;
            self.last_pd = 0.0;
            self.segment = Segment::LowSpeed;
            return SpidOut {
                duty: 0.0,
                segment: self.segment,
            };
        }

        let segment = self.classify(v_ref, v_meas, accel);
        let pid = g.gains(segment);
        let err = if meas_ok { v_ref - v_meas } else { 0.0 };
        let d_term = if meas_ok {
            -pid.kd * self.accel_filt_mps2
        } else {
            0.0
        };
        let pd = pid.kp * err + d_term;
        if segment != self.segment {
            // Bumpless transfer: the integrator absorbs the change in P + D.
            self.integ += self.last_pd - pd;
            self.segment = segment;
        }
        let i_lim = pid.i_limit.abs();
        self.integ = self.integ.clamp(-i_lim, i_lim);

        let vb = self.model.battery_or_nominal(battery_v);
        let k_v = if self.model.top_speed_per_volt_mps > 0.0 {
            self.model.top_speed_per_volt_mps
        } else {
            1.0
        };
        let ff = g.ff_gain * self.model.duty_for_speed(v_ref, vb)
            + g.accel_ff_gain * self.model.time_constant_s * self.ref_rate_mps2 / (k_v * vb);

        // Conditional integration: accept the step unless it drives a saturated output further.
        if dt > 0.0 && meas_ok {
            let cand = (self.integ + pid.ki * err * dt).clamp(-i_lim, i_lim);
            let u_cand = ff + pd + cand;
            let pushes_out = (u_cand > max_duty && cand > self.integ)
                || (u_cand < -max_duty && cand < self.integ);
            if !pushes_out {
                self.integ = cand;
            }
        }
        self.last_pd = pd;
        let duty = (ff + pd + self.integ).clamp(-max_duty, max_duty);
        SpidOut {
            duty: finite_or(duty, 0.0),
            segment,
        }
    }
}
