//! Differential-drive robot dynamics: two DC geared motors driven by an
//! H-bridge from a sagging battery, rigid-body (no-slip) chassis dynamics,
//! friction, dynamic + mechanical braking, and the wheel encoders and yaw gyro
//! that measure it.
//!
//! Model (per substep `h` ≤ 1 ms):
//! * Battery: `V_bat = OCV(soc) − R_int·I_bat`, with `I_bat` the previous
//!   substep's draw (motors' PWM-averaged current plus the hotel load).
//! * Armature (synchronous drive-brake PWM, so the average terminal voltage is
//!   `duty·V_bat` in both current directions): `L di/dt = V − R i − k_e ω_m`,
//!   integrated implicitly in `i` (unconditionally stable for any `L/R`), then
//!   clamped to the driver's current limit. In brake mode the bridge is off and
//!   a relay shorts the winding through a braking resistor.
//! * Chassis: wheel-space mass matrix from robot mass, yaw inertia and the
//!   reflected rotor + wheel inertia; viscous friction at the motor shaft;
//!   Coulomb friction (gearbox, rolling resistance, mechanical brake) applied
//!   as a clamped impulse so it can stop a wheel but never reverse it.
//! * Pose: midpoint-heading integration of the unicycle kinematics.

use rand::Rng;
use rand_distr::StandardNormal;

/// Standard gravity, m/s².
const G_MPS2: f64 = 9.806_65;
/// Largest internal integration substep, s (the electrical time constant is a
/// few ms; the implicit current update keeps it stable, 1 ms keeps it accurate
/// enough for the back-EMF coupling).
const MAX_SUBSTEP_S: f64 = 1e-3;

/// Physical parameters of the drive. Every default is documented with its
/// source or the reason for the value.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DriveParams {
    /// Wheel radius, m. 170 mm drive wheels, typical of indoor telepresence bases.
    pub wheel_radius_m: f64,
    /// Distance between the two drive wheels' contact points, m.
    pub track_m: f64,
    /// Gearbox reduction (motor turns per wheel turn). ~20:1 planetary, the
    /// usual match for a ~3000 rpm motor and ~150 rpm wheel.
    pub gear_ratio: f64,
    /// Motor torque constant, N·m/A. Equal to `ke_vs_per_rad` in SI units;
    /// chosen so the no-load speed at ~25 V gives ~1.3 m/s at the wheel.
    pub kt_nm_per_a: f64,
    /// Motor back-EMF constant, V·s/rad (≈ 8.4 V/krpm).
    pub ke_vs_per_rad: f64,
    /// Winding resistance, Ω (small 24 V, ~100 W brushed gearmotor).
    pub winding_resistance_ohm: f64,
    /// Winding inductance, H: L/R = 2 ms electrical time constant.
    pub winding_inductance_h: f64,
    /// H-bridge current limit per motor, A (driver's continuous rating; the
    /// cycle-by-cycle limit is what bounds acceleration to ~2 m/s²).
    pub current_limit_a: f64,
    /// Rotor + gearbox input inertia, kg·m² (datasheet range 3–6e-5 for this class).
    pub rotor_inertia_kgm2: f64,
    /// One wheel's inertia about its axle, kg·m² (0.55 kg solid wheel, ½ m r²).
    pub wheel_inertia_kgm2: f64,
    /// Robot mass, kg (a ~25 kg telepresence robot with its battery).
    pub mass_kg: f64,
    /// Robot yaw inertia about the vertical axis, kg·m² (25 kg in a 0.5 m
    /// diameter column, mass concentrated low: ≈ ½ m r²).
    pub yaw_inertia_kgm2: f64,
    /// Viscous friction at the motor shaft, N·m·s/rad (brush + bearing drag,
    /// ~1 % of rated torque at top speed).
    pub viscous_nms_per_rad: f64,
    /// Coulomb friction of gearbox and bearings at each wheel, N·m.
    pub coulomb_wheel_nm: f64,
    /// Rolling-resistance coefficient (polyurethane tyres and casters on hospital vinyl).
    pub rolling_resistance: f64,
    /// Battery open-circuit voltage when full, V (24 V nominal sealed lead-acid, 12 cells at 2.13 V).
    pub battery_full_v: f64,
    /// Battery open-circuit voltage when empty (SoC 0), V (1.9 V/cell).
    pub battery_empty_v: f64,
    /// Battery internal resistance including wiring and fuse, Ω (two 12 V 20 Ah blocks ~25 mΩ each plus harness).
    pub battery_internal_resistance_ohm: f64,
    /// Battery capacity, A·h.
    pub battery_capacity_ah: f64,
    /// Constant "hotel" load: computer, screen, cameras, sensors, A (~48 W at 24 V).
    pub hotel_load_a: f64,
    /// State of charge at construction, 0..1.
    pub initial_soc: f64,
    /// Largest accepted |duty|; commands are clamped to ±this (≤ 1).
    pub max_duty: f64,
    /// Resistor the brake relay shorts each winding through, Ω; sized so the
    /// dynamic-braking current at 1 m/s stays near the driver's rating.
    pub brake_resistance_ohm: f64,
    /// Deceleration the mechanical (spring-applied) brake alone gives the robot, m/s².
    pub mech_brake_decel_mps2: f64,
}

impl Default for DriveParams {
    fn default() -> Self {
        Self {
            wheel_radius_m: 0.085,
            track_m: 0.40,
            gear_ratio: 20.0,
            kt_nm_per_a: 0.080,
            ke_vs_per_rad: 0.080,
            winding_resistance_ohm: 2.0,
            winding_inductance_h: 0.004,
            current_limit_a: 2.0,
            rotor_inertia_kgm2: 4.0e-5,
            wheel_inertia_kgm2: 2.0e-3,
            mass_kg: 25.0,
            yaw_inertia_kgm2: 0.8,
            viscous_nms_per_rad: 1.0e-5,
            coulomb_wheel_nm: 0.05,
            rolling_resistance: 0.015,
            battery_full_v: 25.6,
            battery_empty_v: 22.8,
            battery_internal_resistance_ohm: 0.08,
            battery_capacity_ah: 20.0,
            hotel_load_a: 2.0,
            initial_soc: 1.0,
            max_duty: 1.0,
            brake_resistance_ohm: 6.0,
            mech_brake_decel_mps2: 1.5,
        }
    }
}

impl DriveParams {
    /// Inertia of one wheel including the rotor reflected through the gearbox, kg·m².
    fn wheel_side_inertia_kgm2(&self) -> f64 {
        self.wheel_inertia_kgm2 + self.rotor_inertia_kgm2 * self.gear_ratio * self.gear_ratio
    }

    /// Effective translating mass including all rotating parts, kg.
    pub fn effective_mass_kg(&self) -> f64 {
        let r = self.wheel_radius_m;
        self.mass_kg + 2.0 * self.wheel_side_inertia_kgm2() / (r * r)
    }

    /// Open-circuit battery voltage at a state of charge. Linear between the
    /// empty and full rest voltages: lead-acid OCV is close to linear in SoC.
    pub fn open_circuit_v(&self, soc: f64) -> f64 {
        self.battery_empty_v + (self.battery_full_v - self.battery_empty_v) * soc.clamp(0.0, 1.0)
    }
}

/// Planar pose: position in the map frame and heading (CCW from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
}

/// One control input held for a `step`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct DriveInput {
    /// Left motor PWM duty, −1..1 (positive drives the robot forward).
    pub duty_l: f64,
    /// Right motor PWM duty, −1..1.
    pub duty_r: f64,
    /// Brake: bridge off, windings shorted through the brake resistor and
    /// the mechanical brake applied. Overrides the duties.
    pub brake: bool,
}

/// The simulated differential-drive robot.
#[derive(Debug, Clone)]
pub struct DiffDrive {
    params: DriveParams,
    pose: Pose2,
    /// Wheel angular speeds [left, right], rad/s.
    wheel_radps: [f64; 2],
    /// Cumulative wheel angles [left, right], rad.
    wheel_angle_rad: [f64; 2],
    /// Armature currents [left, right], A.
    current_a: [f64; 2],
    soc: f64,
    /// Battery current drawn in the last substep, A (positive = discharging).
    battery_a: f64,
    battery_v: f64,
    accel_mps2: f64,
    /// Inverse of the 2×2 wheel-space mass matrix `[[a, c], [c, a]]`,
    /// stored as its diagonal and off-diagonal terms.
    minv_diag: f64,
    minv_off: f64,
    /// Non-finite duty values replaced by 0 since construction.
    pub rejected_inputs: u64,
}

impl DiffDrive {
    pub fn new(params: DriveParams, pose: Pose2) -> Self {
        let r = params.wheel_radius_m;
        let b = params.track_m;
        // Kinetic energy ½mv² + ½Iω² + ½J(ω_l² + ω_r²) with v = r(ω_l+ω_r)/2,
        // ω = r(ω_r−ω_l)/b gives M = [[a, c], [c, a]] in wheel coordinates.
        let a = params.wheel_side_inertia_kgm2()
            + params.mass_kg * r * r / 4.0
            + params.yaw_inertia_kgm2 * r * r / (b * b);
        let c = params.mass_kg * r * r / 4.0 - params.yaw_inertia_kgm2 * r * r / (b * b);
        let det = a * a - c * c;
        let soc = params.initial_soc.clamp(0.0, 1.0);
        let battery_v = params.open_circuit_v(soc);
        Self {
            minv_diag: a / det,
            minv_off: -c / det,
            params,
            pose,
            wheel_radps: [0.0; 2],
            wheel_angle_rad: [0.0; 2],
            current_a: [0.0; 2],
            soc,
            battery_a: 0.0,
            battery_v,
            accel_mps2: 0.0,
            rejected_inputs: 0,
        }
    }

    pub fn params(&self) -> &DriveParams {
        &self.params
    }

    /// Set the battery state of charge (0..1), e.g. to start a trial on a worn battery.
    pub fn set_soc(&mut self, soc: f64) {
        if soc.is_finite() {
            self.soc = soc.clamp(0.0, 1.0);
        }
    }

    /// Teleport (resets nothing else): used when a scenario places the robot.
    pub fn set_pose(&mut self, pose: Pose2) {
        self.pose = pose;
    }

    fn sanitize(&mut self, duty: f64) -> f64 {
        if duty.is_finite() {
            let max = self.params.max_duty.clamp(0.0, 1.0);
            duty.clamp(-max, max)
        } else {
            // A NaN duty would poison the whole state; treat it as "no drive".
            self.rejected_inputs += 1;
            0.0
        }
    }

    /// Advance the simulation by `dt_s` with `input` held constant.
    /// Non-positive or non-finite `dt_s` is ignored.
    pub fn step(&mut self, dt_s: f64, input: DriveInput) {
        let duty = [self.sanitize(input.duty_l), self.sanitize(input.duty_r)];
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let v_start = self.v_mps();
        let n = (dt_s / MAX_SUBSTEP_S).ceil().max(1.0);
        let h = dt_s / n;
        for _ in 0..(n as u64) {
            self.substep(h, duty, input.brake);
        }
        self.accel_mps2 = (self.v_mps() - v_start) / dt_s;
    }

    fn substep(&mut self, h: f64, duty: [f64; 2], brake: bool) {
        let p = &self.params;
        let n = p.gear_ratio;
        let r = p.wheel_radius_m;

        // Battery terminal voltage from the previous substep's draw (the
        // one-substep lag is far below the battery's own dynamics).
        let ocv = p.open_circuit_v(self.soc);
        self.battery_v = (ocv - p.battery_internal_resistance_ohm * self.battery_a).max(0.0);

        // Armature currents, implicit in i.
        let l = p.winding_inductance_h;
        for (k, &duty_k) in duty.iter().enumerate() {
            let omega_m = n * self.wheel_radps[k];
            let emf = p.ke_vs_per_rad * omega_m;
            let (v_term, r_total) = if brake {
                (0.0, p.winding_resistance_ohm + p.brake_resistance_ohm)
            } else {
                (duty_k * self.battery_v, p.winding_resistance_ohm)
            };
            let mut i = (self.current_a[k] + h / l * (v_term - emf)) / (1.0 + h * r_total / l);
            if !brake {
                // The driver chops the PWM to hold the current limit (both
                // directions, so regeneration is limited as well).
                i = i.clamp(-p.current_limit_a, p.current_limit_a);
            }
            self.current_a[k] = i;
        }

        // Smooth wheel torques: motor torque minus viscous drag, both at the wheel.
        let tau: [f64; 2] = std::array::from_fn(|k| {
            let motor_nm = p.kt_nm_per_a * self.current_a[k];
            let viscous_nm = p.viscous_nms_per_rad * n * n * self.wheel_radps[k];
            n * motor_nm - viscous_nm
        });
        let (md, mo) = (self.minv_diag, self.minv_off);
        let tent = [
            self.wheel_radps[0] + h * (md * tau[0] + mo * tau[1]),
            self.wheel_radps[1] + h * (mo * tau[0] + md * tau[1]),
        ];

        // Coulomb-type torques per wheel: gearbox, half the rolling resistance
        // and, when braking, the mechanical brake.
        let rolling_nm = p.rolling_resistance * p.mass_kg * G_MPS2 * r / 2.0;
        let brake_nm = if brake {
            p.effective_mass_kg() * p.mech_brake_decel_mps2 * r / 2.0
        } else {
            0.0
        };
        let f = p.coulomb_wheel_nm + rolling_nm + brake_nm;
        let fric = [-f * sign(tent[0]), -f * sign(tent[1])];
        let d = [
            h * (md * fric[0] + mo * fric[1]),
            h * (mo * fric[0] + md * fric[1]),
        ];
        let mut next = [0.0; 2];
        for k in 0..2 {
            let candidate = tent[k] + d[k];
            // Friction can stop a wheel but never drive it backwards: if the
            // impulse overshoots zero the wheel sticks (static friction).
            next[k] = if tent[k] != 0.0 && candidate * tent[k] <= 0.0 {
                0.0
            } else {
                candidate
            };
        }
        self.wheel_radps = next;

        // Kinematics with midpoint heading (second order in h for arcs).
        let v = self.v_mps();
        let w = self.omega_radps();
        let theta_mid = self.pose.theta_rad + 0.5 * w * h;
        self.pose.x_m += v * theta_mid.cos() * h;
        self.pose.y_m += v * theta_mid.sin() * h;
        self.pose.theta_rad = wrap_pi(self.pose.theta_rad + w * h);
        for k in 0..2 {
            self.wheel_angle_rad[k] += self.wheel_radps[k] * h;
        }

        // Battery draw: PWM-averaged motor currents (negative when
        // regenerating) plus the hotel load. Brake mode dissipates in the resistor.
        let motor_a: f64 = if brake {
            0.0
        } else {
            duty[0] * self.current_a[0] + duty[1] * self.current_a[1]
        };
        let p = &self.params;
        self.battery_a = motor_a + p.hotel_load_a;
        let capacity_as = (p.battery_capacity_ah * 3600.0).max(f64::MIN_POSITIVE);
        self.soc = (self.soc - self.battery_a * h / capacity_as).clamp(0.0, 1.0);
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Forward speed of the chassis centre, m/s.
    pub fn v_mps(&self) -> f64 {
        self.params.wheel_radius_m * (self.wheel_radps[0] + self.wheel_radps[1]) / 2.0
    }

    /// Yaw rate, rad/s (CCW positive).
    pub fn omega_radps(&self) -> f64 {
        self.params.wheel_radius_m * (self.wheel_radps[1] - self.wheel_radps[0])
            / self.params.track_m
    }

    /// Wheel angular speeds [left, right], rad/s.
    pub fn wheel_radps(&self) -> [f64; 2] {
        self.wheel_radps
    }

    /// Cumulative wheel angles [left, right], rad.
    pub fn wheel_angle_rad(&self) -> [f64; 2] {
        self.wheel_angle_rad
    }

    /// Armature currents [left, right], A.
    pub fn motor_current_a(&self) -> [f64; 2] {
        self.current_a
    }

    /// Battery terminal voltage, V (sags under load and with SoC).
    pub fn battery_v(&self) -> f64 {
        self.battery_v
    }

    /// Battery state of charge, 0..1.
    pub fn soc(&self) -> f64 {
        self.soc
    }

    /// Mean forward acceleration over the last `step`, m/s².
    pub fn accel_mps2(&self) -> f64 {
        self.accel_mps2
    }
}

fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_pi(a_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut a = a_rad.rem_euclid(TAU);
    if a > PI {
        a -= TAU;
    }
    a
}

fn gaussian(rng: &mut impl Rng, std: f64) -> f64 {
    if std > 0.0 && std.is_finite() {
        std * rng.sample::<f64, _>(StandardNormal)
    } else {
        0.0
    }
}

/// Wheel encoder parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EncoderParams {
    /// Counts per motor revolution (1024-line encoder on the motor shaft).
    pub counts_per_motor_rev: f64,
    /// Gear ratio between motor and wheel (counts per wheel rev = CPR × ratio).
    pub gear_ratio: f64,
    /// Std dev of extra noise on the measured speed, rad/s (timestamp jitter of the counter sampling).
    pub speed_noise_radps: f64,
}

impl Default for EncoderParams {
    fn default() -> Self {
        Self {
            counts_per_motor_rev: 1024.0,
            gear_ratio: 20.0,
            speed_noise_radps: 0.02,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct EncoderReading {
    /// Measured wheel speeds [left, right], rad/s.
    pub wheel_radps: [f64; 2],
    /// Quantised cumulative wheel angles [left, right], rad.
    pub wheel_angle_rad: [f64; 2],
}

/// Quadrature wheel encoders: quantised angles, speed from count differences.
#[derive(Debug, Clone)]
pub struct Encoders {
    params: EncoderParams,
    last_counts: Option<[i64; 2]>,
}

impl Encoders {
    pub fn new(params: EncoderParams) -> Self {
        Self {
            params,
            last_counts: None,
        }
    }

    fn rad_per_count(&self) -> f64 {
        std::f64::consts::TAU / (self.params.counts_per_motor_rev * self.params.gear_ratio).max(1.0)
    }

    /// Sample the encoders `dt_s` after the previous read.
    pub fn read(&mut self, drive: &DiffDrive, dt_s: f64, rng: &mut impl Rng) -> EncoderReading {
        let res = self.rad_per_count();
        let angles = drive.wheel_angle_rad();
        let counts = [
            (angles[0] / res).floor() as i64,
            (angles[1] / res).floor() as i64,
        ];
        let mut out = EncoderReading {
            wheel_angle_rad: [counts[0] as f64 * res, counts[1] as f64 * res],
            wheel_radps: [0.0; 2],
        };
        for k in 0..2 {
            let base = match self.last_counts {
                // Speed from the count difference, as firmware does: this is
                // where quantisation shows up at low speed.
                Some(last) if dt_s.is_finite() && dt_s > 0.0 => {
                    (counts[k] - last[k]) as f64 * res / dt_s
                }
                // No previous sample (or a bad dt): the best available estimate.
                _ => drive.wheel_radps()[k],
            };
            out.wheel_radps[k] = base + gaussian(rng, self.params.speed_noise_radps);
        }
        self.last_counts = Some(counts);
        out
    }
}

/// Yaw-rate gyro parameters (consumer MEMS IMU class).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GyroParams {
    /// Std dev of the turn-on bias, rad/s (~0.3 °/s).
    pub bias_std_radps: f64,
    /// Bias random walk, rad/s per √s.
    pub bias_walk_radps_per_sqrt_s: f64,
    /// White noise std dev per sample, rad/s.
    pub noise_radps: f64,
}

impl Default for GyroParams {
    fn default() -> Self {
        Self {
            bias_std_radps: 0.005,
            bias_walk_radps_per_sqrt_s: 1e-4,
            noise_radps: 0.003,
        }
    }
}

/// Yaw-rate gyro: true rate + slowly wandering bias + white noise.
#[derive(Debug, Clone)]
pub struct Gyro {
    params: GyroParams,
    bias_radps: f64,
}

impl Gyro {
    /// The turn-on bias is drawn from `rng`.
    pub fn new(params: GyroParams, rng: &mut impl Rng) -> Self {
        let bias_radps = gaussian(rng, params.bias_std_radps);
        Self { params, bias_radps }
    }

    pub fn bias_radps(&self) -> f64 {
        self.bias_radps
    }

    /// Sample the yaw rate `dt_s` after the previous read, rad/s.
    pub fn read(&mut self, drive: &DiffDrive, dt_s: f64, rng: &mut impl Rng) -> f64 {
        if dt_s.is_finite() && dt_s > 0.0 {
            self.bias_radps += gaussian(rng, self.params.bias_walk_radps_per_sqrt_s * dt_s.sqrt());
        }
        drive.omega_radps() + self.bias_radps + gaussian(rng, self.params.noise_radps)
    }
}
