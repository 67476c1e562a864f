//! The controller's model of the differential drive, used for feed-forward: the steady-state
//! duty that holds a forward speed or a yaw rate, given the battery voltage.
//!
//! Derivation (per wheel, steady state, SI units), from the motor/chassis equations the
//! simulator implements (`ward_sim::dynamics`, defaults of `DriveParams`):
//!
//! * armature: `i = (d·V_bat − k_e·n·ω_w) / R`
//! * wheel torque balance: `n·k_t·i = c_v·n²·ω_w + τ_c`, with `c_v` the viscous drag at the
//!   motor shaft and `τ_c` the Coulomb torque (gearbox + half the rolling resistance).
//!
//! Solving for the terminal voltage `u = d·V_bat` with `ω_w = v / r`:
//!
//! `u = R·τ_c/(n·k_t) + v · n·(k_t·k_e/R + c_v)·R / (r·k_t)`
//!
//! i.e. a friction offset `u₀ = 0.258 V` plus `v / k_v` with `k_v = 0.05296 (m/s)/V`: at a
//! full battery (25.6 V open circuit, ≈25.4 V under load) full duty gives ≈1.33 m/s, the
//! simulator's top speed. The mechanical time constant (back-EMF damping of the effective
//! mass) is `τ = m_eff·R·r² / (2·n²·k_t·k_e) ≈ 0.085 s`; the driver's 2 A current limit caps
//! acceleration at ≈2.35 m/s², which makes large steps look like a slower, rate-limited lag.

use serde::{Deserialize, Serialize};

/// Parameters of the drive as the controller sees them. Every default is computed from the
/// drive's physical constants (see the module documentation for the algebra); the simulator
/// models the same drive, and `tests/control.rs` (`drive_model_matches_the_sims_dynamics`)
/// runs its dynamics to check this model against them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DriveModel {
    /// Wheel radius, m (sim: 0.085 m).
    pub wheel_radius_m: f64,
    /// Distance between the drive wheels' contact points, m (sim: 0.40 m).
    pub track_m: f64,
    /// Steady-state wheel ground speed per volt of motor terminal voltage above the friction
    /// offset, (m/s)/V. `r·k_t / (n·R·(k_t·k_e/R + c_v))` = 0.085·0.08 / (20·2·0.00321).
    pub top_speed_per_volt_mps: f64,
    /// Terminal voltage needed just to overcome Coulomb friction and rolling resistance at
    /// each wheel, V. `R·τ_c/(n·k_t)` with `τ_c = 0.05 + 0.015·25·g·0.085/2 = 0.2063 N·m`.
    pub friction_offset_v: f64,
    /// Battery voltage assumed when the measurement is missing or implausible, V
    /// (the sim's full battery under its 2 A hotel load: 25.6 − 0.08·2.3 ≈ 25.4 V).
    pub battery_nominal_v: f64,
    /// Lowest battery voltage believed; below it the nominal value is used instead, V
    /// (a 24 V lead-acid pack never reads below ~18 V while it can still drive).
    pub battery_min_plausible_v: f64,
    /// Mechanical time constant of the speed response, s (back-EMF damping of the 30 kg
    /// effective mass; see module docs). Used for acceleration feed-forward.
    pub time_constant_s: f64,
    /// Largest acceleration the drive can give (current limit), m/s²:
    /// `(2·n·k_t·I_max/r − 2·τ_c/r) / m_eff` = (75.3 − 4.85)/29.98.
    pub max_accel_mps2: f64,
    /// Largest duty the controller may ask for (the H-bridge limit).
    pub max_duty: f64,
}

impl Default for DriveModel {
    fn default() -> Self {
        // The drive's constants: wheel radius, gear ratio, k_t, k_e, winding resistance,
        // viscous drag; Coulomb torque (gearbox + half the rolling resistance of 25 kg);
        // effective mass with the wheels' and rotors' inertia.
        let r = 0.085_f64;
        let n = 20.0_f64;
        let kt = 0.080_f64;
        let ke = 0.080_f64;
        let r_w = 2.0_f64;
        let c_v = 1.0e-5_f64;
        let tau_c = 0.05 + 0.015 * 25.0 * 9.806_65 * r / 2.0;
        let damping = kt * ke / r_w + c_v;
        let m_eff = 25.0 + 2.0 * (2.0e-3 + 4.0e-5 * n * n) / (r * r);
        Self {
            wheel_radius_m: r,
            track_m: 0.40,
            top_speed_per_volt_mps: r * kt / (n * r_w * damping),
            friction_offset_v: r_w * tau_c / (n * kt),
            battery_nominal_v: 25.4,
            battery_min_plausible_v: 18.0,
            time_constant_s: m_eff * r_w * r * r / (2.0 * n * n * kt * ke),
            max_accel_mps2: (2.0 * n * kt * 2.0 / r - 2.0 * tau_c / r) / m_eff,
            max_duty: 1.0,
        }
    }
}

impl DriveModel {
    /// The battery voltage to compute with: the measurement if plausible, else nominal.
    pub fn battery_or_nominal(&self, battery_v: f64) -> f64 {
        if battery_v.is_finite() && battery_v >= self.battery_min_plausible_v {
            battery_v
        } else {
            self.battery_nominal_v
        }
    }

    /// Terminal voltage that holds wheel ground speed `v_mps` in steady state, V
    /// (friction offset in the direction of motion; 0 at standstill).
    pub fn voltage_for_wheel_speed(&self, v_mps: f64) -> f64 {
        if !v_mps.is_finite() || v_mps == 0.0 {
            return 0.0;
        }
        let k = if self.top_speed_per_volt_mps > 0.0 {
            self.top_speed_per_volt_mps
        } else {
            1.0
        };
        v_mps.signum() * self.friction_offset_v + v_mps / k
    }

    /// Steady-state common-mode duty for forward speed `v_mps` at battery voltage
    /// `battery_v`, clamped to ±`max_duty`. Non-finite speed gives 0.
    pub fn duty_for_speed(&self, v_mps: f64, battery_v: f64) -> f64 {
        let vb = self.battery_or_nominal(battery_v);
        (self.voltage_for_wheel_speed(v_mps) / vb).clamp(-self.max_duty, self.max_duty)
    }

    /// Differential duty (added to the right wheel, subtracted from the left) for a yaw rate
    /// `omega_radps` (CCW positive): the linear part `ω·b/2 / (k_v·V)`, without the friction
    /// offset (which depends on the forward speed; see [`Self::wheel_duties`]).
    pub fn diff_duty_for_yaw_rate(&self, omega_radps: f64, battery_v: f64) -> f64 {
        if !omega_radps.is_finite() {
            return 0.0;
        }
        let vb = self.battery_or_nominal(battery_v);
        let k = if self.top_speed_per_volt_mps > 0.0 {
            self.top_speed_per_volt_mps
        } else {
            1.0
        };
        (omega_radps * self.track_m / 2.0 / k / vb).clamp(-self.max_duty, self.max_duty)
    }

    /// Exact steady-state (left, right) duties for forward speed and yaw rate, friction
    /// included per wheel (so a turn in place gets its friction offset too).
    pub fn wheel_duties(&self, v_mps: f64, omega_radps: f64, battery_v: f64) -> (f64, f64) {
        let vb = self.battery_or_nominal(battery_v);
        let w = if omega_radps.is_finite() {
            omega_radps
        } else {
            0.0
        };
        let v = if v_mps.is_finite() { v_mps } else { 0.0 };
        let half = w * self.track_m / 2.0;
        let l = self.voltage_for_wheel_speed(v - half) / vb;
        let r = self.voltage_for_wheel_speed(v + half) / vb;
        (
            l.clamp(-self.max_duty, self.max_duty),
            r.clamp(-self.max_duty, self.max_duty),
        )
    }

    /// Steady-state forward speed reached with common duty `duty` (inverse of
    /// [`Self::duty_for_speed`]), m/s.
    pub fn speed_for_duty(&self, duty: f64, battery_v: f64) -> f64 {
        if !duty.is_finite() {
            return 0.0;
        }
        let u = duty * self.battery_or_nominal(battery_v);
        if u.abs() <= self.friction_offset_v {
            0.0
        } else {
            (u - u.signum() * self.friction_offset_v) * self.top_speed_per_volt_mps
        }
    }
}
