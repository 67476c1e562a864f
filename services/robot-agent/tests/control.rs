//! Closed-loop tests of the robot agent's control logic: drive model, segmented PID,
//! pure pursuit and the safety layer.
//!
//! The drive model is checked against the simulator's drive (`ward-sim`, a dev-dependency
//! only) by running it. The SPID and safety loops run against a plant written for these
//! tests (`Plant`), a first-order-plus-friction model of the drive: steady-state speed from
//! the terminal voltage with a friction offset, a first-order lag, the current-limited
//! acceleration, the brake, and an encoder-like measurement (mean speed over the tick plus
//! noise). Its parameters deliberately differ from the controller's `DriveModel`, so the
//! loops are shown robust to a model that is not exact.

use ward_nav::Path;
use ward_proto::{Pose2, SafetyLimit};
use ward_robot_agent::drive_model::DriveModel;
use ward_robot_agent::pursuit::{wrap_pi, PurePursuit};
use ward_robot_agent::safety::{Proposal, SafeCommand, SafetyConfig, SafetyInput, SafetyLayer};
use ward_robot_agent::spid::{Segment, Spid, SpidGains};
use ward_sim::dynamics::{DiffDrive, DriveInput, DriveParams, Pose2 as SimPose};

/// Control period of the robot agent (the simulator's tick), s.
const DT_S: f64 = 0.1;

/// Small deterministic PRNG (no rand dependency in this crate): xorshift64*.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.unit().max(1e-12);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// First-order-plus-friction drive plant (common mode only).
struct Plant {
    /// Speed lag time constant, s.
    tau_s: f64,
    /// Speed per volt above the friction offset, (m/s)/V.
    k_v: f64,
    /// Friction offset, V.
    friction_v: f64,
    /// Current-limited acceleration, m/s².
    a_max: f64,
    battery_v: f64,
    /// Measurement noise std, m/s.
    noise_mps: f64,
    v: f64,
    v_meas: f64,
    v_meas_prev: f64,
}

impl Plant {
    /// Mismatched against `DriveModel::default()`: 5 % less speed per volt, 40 % more friction,
    /// a part-discharged battery.
    fn new(tau_s: f64) -> Self {
        let m = DriveModel::default();
        Self {
            tau_s,
            k_v: m.top_speed_per_volt_mps * 0.95,
            friction_v: m.friction_offset_v * 1.4,
            a_max: m.max_accel_mps2,
            battery_v: 24.6,
            noise_mps: 0.004,
            v: 0.0,
            v_meas: 0.0,
            v_meas_prev: 0.0,
        }
    }

    fn v_ss(&self, duty: f64) -> f64 {
        let u = duty.clamp(-1.0, 1.0) * self.battery_v;
        if u.abs() <= self.friction_v {
            0.0
        } else {
            (u - u.signum() * self.friction_v) * self.k_v
        }
    }

    /// Hold `duty`/`brake` for one control tick; returns the encoder-style measurement.
    fn step(&mut self, duty: f64, brake: bool, rng: &mut Rng) -> (f64, f64) {
        let n = 100;
        let h = DT_S / n as f64;
        let mut sum = 0.0;
        for _ in 0..n {
            if brake {
                let dec = (1.5 + 3.0 * self.v.abs()) * h;
                self.v = if self.v.abs() <= dec {
                    0.0
                } else {
                    self.v - self.v.signum() * dec
                };
            } else {
                let target = self.v_ss(duty);
                let a = ((target - self.v) / self.tau_s).clamp(-self.a_max, self.a_max);
                let next = self.v + a * h;
                // Friction stops a wheel but never reverses it on its own.
                let u = duty * self.battery_v;
                self.v = if self.v != 0.0 && next * self.v < 0.0 && u.abs() <= self.friction_v {
                    0.0
                } else {
                    next
                };
            }
            sum += self.v;
        }
        self.v_meas_prev = self.v_meas;
        self.v_meas = sum / n as f64 + self.noise_mps * rng.normal();
        (self.v_meas, (self.v_meas - self.v_meas_prev) / DT_S)
    }
}

/// Trapezoid reference: rest 1 s, 0 → 0.9 at 0.5 m/s², hold, → 0.35, hold, → 0, hold.
fn trapezoid(t: f64) -> f64 {
    let a = 0.5;
    let seg = [
        (1.0, 0.0),
        (0.9 / a, 0.9),
        (6.0, 0.9),
        (0.55 / a, 0.35),
        (4.0, 0.35),
        (0.35 / a, 0.0),
        (3.0, 0.0),
    ];
    let mut t0 = 0.0;
    let mut v0 = 0.0;
    for (dur, v1) in seg {
        if t < t0 + dur {
            return v0 + (v1 - v0) * (t - t0) / dur;
        }
        t0 += dur;
        v0 = v1;
    }
    0.0
}

fn trapezoid_len_s() -> f64 {
    1.0 + 1.8 + 6.0 + 1.1 + 4.0 + 0.7 + 3.0
}

struct Tracking {
    mean_abs_err_mps: f64,
    max_overshoot_mps: f64,
    min_speed_mps: f64,
    segments: Vec<Segment>,
}

fn run_spid(gains: SpidGains, tau_s: f64, seed: u64) -> Tracking {
    let mut rng = Rng(seed);
    let mut plant = Plant::new(tau_s);
    let mut spid = Spid::new(gains, DriveModel::default());
    let (mut v_meas, mut a_meas) = (0.0, 0.0);
    let steps = (trapezoid_len_s() / DT_S).round() as usize;
    let (mut err_sum, mut n_err) = (0.0, 0usize);
    let mut overshoot: f64 = 0.0;
    let mut min_v: f64 = 0.0;
    let mut segments = Vec::new();
    for k in 0..steps {
        let t = k as f64 * DT_S;
        let v_ref = trapezoid(t);
        let out = spid.step(v_ref, v_meas, a_meas, plant.battery_v, DT_S);
        assert!(out.duty.is_finite() && out.duty.abs() <= 1.0);
        if !segments.contains(&out.segment) {
            segments.push(out.segment);
        }
        (v_meas, a_meas) = plant.step(out.duty, false, &mut rng);
        // Compare the true speed at the end of the tick with the reference for that instant.
        let t1 = t + DT_S;
        let r1 = trapezoid(t1);
        if t1 > 2.0 {
            err_sum += (plant.v - r1).abs();
            n_err += 1;
        }
        // Overshoot past each plateau, in the direction it was approached from
        // (0.9 from below; 0.35 and 0 from above). Lag behind a ramp is not overshoot.
        if (2.8..8.8).contains(&t1) {
            overshoot = overshoot.max(plant.v - 0.9);
        } else if (9.9..13.9).contains(&t1) {
            overshoot = overshoot.max(0.35 - plant.v);
        } else if t1 >= 14.6 {
            overshoot = overshoot.max(-plant.v);
        }
        min_v = min_v.min(plant.v);
    }
    Tracking {
        mean_abs_err_mps: err_sum / n_err as f64,
        max_overshoot_mps: overshoot,
        min_speed_mps: min_v,
        segments,
    }
}

// ---------------------------------------------------------------- drive model

/// The simulator's drive (`ward_sim::dynamics`, default parameters) from rest,
/// holding (left, right) duties for `secs` in 1 ms steps.
fn sim_drive(duty: (f64, f64), secs: f64) -> DiffDrive {
    let mut d = DiffDrive::new(DriveParams::default(), SimPose::default());
    for _ in 0..(secs * 1000.0).round() as u64 {
        d.step(
            1e-3,
            DriveInput {
                duty_l: duty.0,
                duty_r: duty.1,
                brake: false,
            },
        );
    }
    d
}

#[test]
fn drive_model_matches_the_sims_dynamics() {
    let m = DriveModel::default();
    let p = DriveParams::default();
    assert_eq!((m.wheel_radius_m, m.track_m), (p.wheel_radius_m, p.track_m));
    assert_eq!(m.max_duty, p.max_duty);

    // Steady state: the speed the model gives a duty, at the battery voltage
    // the sim's battery sags to, is the speed the sim's drive settles at.
    for duty in [0.05, 0.1, 0.3, 0.6, 0.9, 1.0] {
        let d = sim_drive((duty, duty), 4.0);
        let vb = d.battery_v();
        let model = m.speed_for_duty(duty, vb);
        assert!(
            (d.v_mps() - model).abs() < 1e-4,
            "duty {duty}: sim {} m/s, model {model} m/s at {vb} V",
            d.v_mps()
        );
        if d.v_mps() > 0.0 {
            assert!((m.duty_for_speed(d.v_mps(), vb) - duty).abs() < 1e-3);
        }
    }
    // The friction offset: below it the robot does not move, above it it does.
    let vb = sim_drive((0.0, 0.0), 0.5).battery_v();
    let d_offset = m.friction_offset_v / vb;
    assert_eq!(
        sim_drive((0.9 * d_offset, 0.9 * d_offset), 2.0).v_mps(),
        0.0
    );
    assert!(sim_drive((1.5 * d_offset, 1.5 * d_offset), 2.0).v_mps() > 0.005);
    // Top speed at full duty.
    let top = sim_drive((1.0, 1.0), 4.0);
    assert!((top.v_mps() - m.speed_for_duty(1.0, top.battery_v())).abs() < 1e-4);

    // Time constant: a small step (below the current limit) reaches 63 % of
    // its final speed after τ (to the 1 ms step).
    let duty = 0.1;
    let v_final = sim_drive((duty, duty), 4.0).v_mps();
    let mut d = DiffDrive::new(DriveParams::default(), SimPose::default());
    let mut t63 = None;
    for k in 1..=1000 {
        d.step(
            1e-3,
            DriveInput {
                duty_l: duty,
                duty_r: duty,
                brake: false,
            },
        );
        if d.v_mps() >= 0.632 * v_final {
            t63 = Some(k as f64 * 1e-3);
            break;
        }
    }
    let t63 = t63.expect("the step settles within 1 s");
    assert!(
        (t63 - m.time_constant_s).abs() < 0.05 * m.time_constant_s,
        "sim τ ≈ {t63} s, model {} s",
        m.time_constant_s
    );
    // Current-limited acceleration: full duty from rest.
    let mut d = sim_drive((1.0, 1.0), 0.02);
    let v0 = d.v_mps();
    for _ in 0..50 {
        d.step(
            1e-3,
            DriveInput {
                duty_l: 1.0,
                duty_r: 1.0,
                brake: false,
            },
        );
    }
    let a = (d.v_mps() - v0) / 0.05;
    assert!(
        (a - m.max_accel_mps2).abs() < 0.01 * m.max_accel_mps2,
        "sim {a} m/s², model {} m/s²",
        m.max_accel_mps2
    );

    // A turn in place at 1 rad/s with the model's per-wheel duties.
    let (l, r) = m.wheel_duties(0.0, 1.0, vb);
    let d = sim_drive((l, r), 3.0);
    let (l, r) = m.wheel_duties(0.0, 1.0, d.battery_v());
    let d = sim_drive((l, r), 3.0);
    assert!((d.omega_radps() - 1.0).abs() < 1e-3, "{}", d.omega_radps());
    assert!(d.v_mps().abs() < 1e-6);

    // The model's own algebra.
    for v in [0.05, 0.3, 0.9, 1.2] {
        let d = m.duty_for_speed(v, 24.0);
        assert!((m.speed_for_duty(d, 24.0) - v).abs() < 1e-9);
        assert!(d > 0.0 && d < 1.0);
    }
    assert_eq!(m.duty_for_speed(0.0, 24.0), 0.0);
    assert_eq!(m.duty_for_speed(f64::NAN, 24.0), 0.0);
    // A sagging battery needs more duty; a nonsense reading falls back to nominal.
    assert!(m.duty_for_speed(0.8, 22.0) > m.duty_for_speed(0.8, 25.0));
    assert_eq!(
        m.duty_for_speed(0.8, f64::NAN),
        m.duty_for_speed(0.8, m.battery_nominal_v)
    );
    // Yaw: 1 rad/s turn needs ±0.2 m/s at the wheels.
    let dd = m.diff_duty_for_yaw_rate(1.0, 24.0);
    assert!((dd - 0.2 / m.top_speed_per_volt_mps / 24.0).abs() < 1e-12);
    let (l, r) = m.wheel_duties(0.0, 1.0, 24.0);
    assert!(l < 0.0 && r > 0.0 && (l + r).abs() < 1e-12 && r > dd);
}

// ---------------------------------------------------------------- SPID

#[test]
fn spid_tracks_trapezoid_nominal_plant() {
    // Plant lag from the sim's motor equations (DriveModel::time_constant_s ≈ 0.085 s).
    for seed in [1, 2, 3] {
        let r = run_spid(SpidGains::default(), 0.085, seed);
        println!(
            "tau 0.085 seed {seed}: mean |e| {:.4} m/s, overshoot {:.4} m/s, min v {:.4}",
            r.mean_abs_err_mps, r.max_overshoot_mps, r.min_speed_mps
        );
        assert!(
            r.mean_abs_err_mps < 0.03,
            "mean abs error {}",
            r.mean_abs_err_mps
        );
        assert!(
            r.max_overshoot_mps < 0.05,
            "overshoot {}",
            r.max_overshoot_mps
        );
        assert!(r.min_speed_mps > -0.02, "reversed: {}", r.min_speed_mps);
        for s in [
            Segment::Start,
            Segment::Cruise,
            Segment::Decelerate,
            Segment::LowSpeed,
        ] {
            assert!(r.segments.contains(&s), "segment {s:?} never used");
        }
    }
}

#[test]
fn spid_tracks_trapezoid_slow_plant() {
    // Pessimistic lag (0.4 s, the middle of the 0.3–0.6 s range quoted for geared motors).
    for seed in [4, 5] {
        let r = run_spid(SpidGains::default(), 0.4, seed);
        println!(
            "tau 0.4 seed {seed}: mean |e| {:.4} m/s, overshoot {:.4} m/s, min v {:.4}",
            r.mean_abs_err_mps, r.max_overshoot_mps, r.min_speed_mps
        );
        assert!(
            r.mean_abs_err_mps < 0.03,
            "mean abs error {}",
            r.mean_abs_err_mps
        );
        assert!(
            r.max_overshoot_mps < 0.05,
            "overshoot {}",
            r.max_overshoot_mps
        );
    }
}

fn scaled_gains(kp: f64, ki: f64, i_limit: f64) -> SpidGains {
    use ward_robot_agent::spid::PidGains;
    let pid = |s: f64| PidGains {
        kp: kp * s,
        ki: ki * s,
        kd: 0.02,
        i_limit,
    };
    SpidGains {
        start: pid(1.25),
        cruise: pid(1.0),
        decel: pid(1.25),
        low: pid(0.8),
        ..SpidGains::default()
    }
}

/// The tuning procedure (reproducible: fixed seeds): grid over cruise kp, ki and the
/// integrator clamp (start/decel ×1.25, low-speed ×0.8), scored by the worst mean |error|
/// over both plant lags, subject to overshoot < 4 cm/s. Run with
/// `cargo test -p ward-robot-agent --test control tune_grid -- --ignored --nocapture`.
#[test]
#[ignore]
fn tune_grid() {
    let mut best = (f64::INFINITY, 0.0, 0.0, 0.0);
    for kp in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6] {
        for ki in [0.25, 0.5, 1.0, 1.5, 2.0] {
            for il in [0.05, 0.1, 0.15] {
                let mut worst_err: f64 = 0.0;
                let mut worst_os: f64 = 0.0;
                for (tau, seed) in [(0.085, 1), (0.085, 2), (0.4, 4), (0.6, 5)] {
                    let r = run_spid(scaled_gains(kp, ki, il), tau, seed);
                    worst_err = worst_err.max(r.mean_abs_err_mps);
                    worst_os = worst_os.max(r.max_overshoot_mps);
                }
                println!(
                    "kp {kp:.2} ki {ki:.2} i_limit {il:.2}: worst mean |e| {worst_err:.4}, worst overshoot {worst_os:.4}"
                );
                if worst_os < 0.04 && worst_err < best.0 {
                    best = (worst_err, kp, ki, il);
                }
            }
        }
    }
    println!("best: {best:?}");
}

#[test]
fn spid_segments_and_rest() {
    let mut s = Spid::new(SpidGains::default(), DriveModel::default());
    // At rest with zero reference: zero output.
    assert_eq!(s.step(0.0, 0.0, 0.0, 24.0, DT_S).duty, 0.0);
    // Reference stepping up from rest: Start.
    let o = s.step(0.5, 0.0, 0.0, 24.0, DT_S);
    assert_eq!(o.segment, Segment::Start);
    assert!(o.duty > 0.0);
    // Cruise once settled.
    let mut s = Spid::new(SpidGains::default(), DriveModel::default());
    for _ in 0..30 {
        s.step(0.8, 0.8, 0.0, 24.0, DT_S);
    }
    assert_eq!(s.step(0.8, 0.8, 0.0, 24.0, DT_S).segment, Segment::Cruise);
    // Reference well below speed: Decelerate; low steady reference: LowSpeed.
    assert_eq!(
        s.step(0.5, 0.8, 0.0, 24.0, DT_S).segment,
        Segment::Decelerate
    );
    for _ in 0..30 {
        s.step(0.2, 0.2, 0.0, 24.0, DT_S);
    }
    assert_eq!(s.step(0.2, 0.2, 0.0, 24.0, DT_S).segment, Segment::LowSpeed);
    // Bad inputs never give a non-finite or out-of-range duty.
    for (r, v, a, b, dt) in [
        (f64::NAN, 0.5, 0.0, 24.0, DT_S),
        (0.5, f64::NAN, f64::NAN, f64::NAN, DT_S),
        (5.0, 0.0, 0.0, 24.0, -1.0),
        (f64::INFINITY, 0.0, 0.0, 0.0, f64::NAN),
    ] {
        let o = s.step(r, v, a, b, dt);
        assert!(o.duty.is_finite() && o.duty.abs() <= 1.0);
    }
    s.reset();
    assert_eq!(s.integral(), 0.0);
}

#[test]
fn spid_anti_windup_and_bumpless() {
    // Stalled robot (speed stays 0) with a high reference: the integrator stays clamped.
    let g = SpidGains::default();
    let mut s = Spid::new(g.clone(), DriveModel::default());
    for _ in 0..200 {
        s.step(1.2, 0.0, 0.0, 24.0, DT_S);
    }
    let lim = [g.start, g.cruise, g.decel, g.low]
        .iter()
        .map(|p| p.i_limit)
        .fold(0.0, f64::max);
    assert!(s.integral().abs() <= lim + 1e-12);
    // Bumpless switching: a slowly falling reference moves Cruise → Decelerate with the
    // error unchanged; even with a 8× stiffer decel P the output must not jump.
    let mut g = SpidGains::default();
    g.decel.kp = 5.0;
    g.decel.i_limit = 0.4;
    g.cruise.i_limit = 0.4;
    let mut s = Spid::new(g, DriveModel::default());
    let mut last: Option<(f64, Segment)> = None;
    let mut switched = false;
    for k in 0..60 {
        let t = k as f64 * DT_S;
        let v_ref = if t < 3.0 { 0.8 } else { 0.8 - 0.1 * (t - 3.0) };
        let o = s.step(v_ref, v_ref - 0.04, 0.0, 24.0, DT_S);
        if let Some((prev, seg)) = last {
            if k > 5 {
                let jump: f64 = o.duty - prev;
                assert!(
                    jump.abs() < 0.03,
                    "output jump {jump} at step {k} ({seg:?} → {:?})",
                    o.segment
                );
            }
            switched |= seg == Segment::Cruise && o.segment == Segment::Decelerate;
        }
        last = Some((o.duty, o.segment));
    }
    assert!(switched, "the test never switched segment");
}

// ---------------------------------------------------------------- pure pursuit

/// Kinematic unicycle following `path` at `v_mps` with 10 Hz pure pursuit; yaw rate limited
/// to what the drive can give at that speed. Returns (max |lateral| after `settle_m` of
/// travel, final |lateral|, final s).
fn run_unicycle(
    path: &Path,
    start: Pose2,
    v_mps: f64,
    settle_m: f64,
    max_time_s: f64,
) -> (f64, f64, f64) {
    let pp = PurePursuit::default();
    let m = DriveModel::default();
    // Wheel speed margin at this forward speed: top speed 1.3 m/s.
    let omega_max = 2.0 * (1.3 - v_mps).max(0.3) / m.track_m;
    let mut pose = start;
    let mut s_hint = f64::NAN;
    let mut travelled = 0.0;
    let mut max_lat: f64 = 0.0;
    let mut last = pp.steer(pose, path, s_hint, v_mps);
    let steps = (max_time_s / DT_S) as usize;
    for _ in 0..steps {
        let st = pp.steer(pose, path, s_hint, v_mps);
        s_hint = st.s_m;
        last = st;
        if travelled > settle_m {
            max_lat = max_lat.max(st.lateral_error_m.abs());
        }
        if st.s_m >= path.length_m() - 0.3 {
            break;
        }
        let omega = (v_mps * st.curvature_1pm).clamp(-omega_max, omega_max);
        let n = 20;
        let h = DT_S / n as f64;
        for _ in 0..n {
            let th = pose.theta_rad + 0.5 * omega * h;
            pose.x_m += v_mps * th.cos() * h;
            pose.y_m += v_mps * th.sin() * h;
            pose.theta_rad = wrap_pi(pose.theta_rad + omega * h);
        }
        travelled += v_mps * DT_S;
    }
    (max_lat, last.lateral_error_m.abs(), last.s_m)
}

#[test]
fn pursuit_converges_onto_straight_path() {
    let path = Path::new(vec![[0.0, 0.0], [30.0, 0.0]]);
    let start = Pose2 {
        x_m: 0.0,
        y_m: 0.5,
        theta_rad: 0.0,
    };
    let st = PurePursuit::default().steer(start, &path, f64::NAN, 0.8);
    assert!((st.lateral_error_m - 0.5).abs() < 1e-9 && st.curvature_1pm < 0.0);
    // After 5 m the robot is within 5 cm and has not overshot far to the other side.
    let (max_lat, final_lat, s) = run_unicycle(&path, start, 0.8, 5.0, 60.0);
    println!("straight: max |lat| after 5 m {max_lat:.4} m, final {final_lat:.4} m");
    assert!(max_lat < 0.05, "{max_lat}");
    assert!(final_lat < 0.01, "{final_lat}");
    assert!(s > 29.0);
    // And from the other side, heading slightly wrong.
    let start = Pose2 {
        x_m: 0.0,
        y_m: -0.5,
        theta_rad: -0.3,
    };
    let (max_lat, _, _) = run_unicycle(&path, start, 0.8, 5.0, 60.0);
    assert!(max_lat < 0.05, "{max_lat}");
}

#[test]
fn pursuit_follows_l_path() {
    for (pts, label) in [
        (vec![[0.0, 0.0], [15.0, 0.0], [15.0, 15.0]], "left"),
        (vec![[0.0, 0.0], [0.0, 12.0], [10.0, 12.0]], "right"),
    ] {
        let path = Path::new(pts);
        let h0 = path.heading_at(0.0);
        let start = Pose2 {
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: h0,
        };
        let (max_lat, _, s) = run_unicycle(&path, start, 0.8, 0.0, 120.0);
        println!("L path ({label}): max |lat| {max_lat:.4} m at 0.8 m/s");
        assert!(max_lat < 0.15, "{label}: {max_lat}");
        assert!(s > path.length_m() - 0.5);
    }
}

#[test]
fn pursuit_rotate_in_place_and_degenerate_inputs() {
    let pp = PurePursuit::default();
    assert!(pp.rotate_in_place_needed(std::f64::consts::PI));
    assert!(pp.rotate_in_place_needed(-1.0));
    assert!(!pp.rotate_in_place_needed(0.8));
    assert!(!pp.rotate_in_place_needed(f64::NAN));
    // Facing backwards at the start of a leg: heading error ≈ π, turn needed.
    let path = Path::new(vec![[0.0, 0.0], [10.0, 0.0]]);
    let st = pp.steer(
        Pose2 {
            x_m: 0.0,
            y_m: 0.0,
            theta_rad: 3.0,
        },
        &path,
        0.0,
        0.0,
    );
    assert!(pp.rotate_in_place_needed(st.heading_error_rad));
    // Empty path and NaN pose give a zero command.
    let empty = Path::new(vec![]);
    let z = pp.steer(Pose2::default(), &empty, 0.0, 1.0);
    assert_eq!(z.curvature_1pm, 0.0);
    let z = pp.steer(
        Pose2 {
            x_m: f64::NAN,
            y_m: 0.0,
            theta_rad: 0.0,
        },
        &path,
        0.0,
        1.0,
    );
    assert_eq!(z.curvature_1pm, 0.0);
    // Lookahead follows speed within its bounds.
    assert_eq!(pp.lookahead_for_speed(0.0), 0.5);
    assert_eq!(pp.lookahead_for_speed(5.0), 2.0);
    assert!((pp.lookahead_for_speed(0.8) - 1.3).abs() < 1e-12);
}

// ---------------------------------------------------------------- safety

fn clear_input() -> SafetyInput {
    SafetyInput {
        v_meas_mps: 0.5,
        accel_meas_mps2: 0.0,
        zone_speed_limit_mps: 1.2,
        zone_accel_limit_mps2: 1.0,
        front_range_m: 10.0,
        beacon_range_ahead_m: None,
        person_range_m: 100.0,
        person_gap_m: f64::INFINITY,
        person_path_m: f64::INFINITY,
        sensor_age_s: 0.05,
        camera_age_s: None,
        estop: false,
        battery_v: 24.5,
    }
}

fn random_input(rng: &mut Rng) -> SafetyInput {
    let pick = |rng: &mut Rng, normal: f64| -> f64 {
        match (rng.unit() * 20.0) as u32 {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => -1.0,
            _ => normal,
        }
    };
    let v = rng.range(-0.2, 1.4);
    let a = rng.range(-3.0, 3.0);
    let z = rng.range(0.0, 1.5);
    let za = rng.range(0.0, 1.5);
    let f = rng.range(0.0, 6.0);
    let age = rng.range(0.0, 2.5);
    let b = rng.range(0.0, 4.0);
    let bv = rng.range(20.0, 26.0);
    let g = rng.range(0.0, 3.0);
    SafetyInput {
        v_meas_mps: pick(rng, v),
        accel_meas_mps2: pick(rng, a),
        zone_speed_limit_mps: pick(rng, z),
        zone_accel_limit_mps2: pick(rng, za),
        front_range_m: pick(rng, f),
        beacon_range_ahead_m: if rng.unit() < 0.3 {
            Some(pick(rng, b))
        } else {
            None
        },
        person_range_m: 100.0,
        person_gap_m: if rng.unit() < 0.5 {
            pick(rng, g)
        } else {
            f64::INFINITY
        },
        person_path_m: if rng.unit() < 0.5 {
            pick(rng, g - 0.3)
        } else {
            f64::INFINITY
        },
        sensor_age_s: pick(rng, age),
        camera_age_s: None,
        estop: rng.unit() < 0.1,
        battery_v: pick(rng, bv),
    }
}

fn random_proposal(rng: &mut Rng) -> Proposal {
    let d = rng.range(-1.5, 1.5);
    let dd = rng.range(-1.2, 1.2);
    Proposal {
        duty: if rng.unit() < 0.05 { f64::NAN } else { d },
        diff_duty: if rng.unit() < 0.05 { f64::INFINITY } else { dd },
    }
}

#[test]
fn estop_always_brakes() {
    let layer = SafetyLayer::default();
    let mut rng = Rng(0x5eed);
    for _ in 0..20_000 {
        let mut input = random_input(&mut rng);
        input.estop = true;
        let cmd = layer.apply(&input, random_proposal(&mut rng));
        assert!(cmd.brake);
        assert_eq!((cmd.duty_l, cmd.duty_r, cmd.v_cap_mps), (0.0, 0.0, 0.0));
        assert_eq!(cmd.limit, SafetyLimit::EStop);
    }
}

#[test]
fn no_rule_increases_the_controllers_duty() {
    let layer = SafetyLayer::default();
    let mut rng = Rng(42);
    for _ in 0..50_000 {
        let input = random_input(&mut rng);
        let p = random_proposal(&mut rng);
        let cmd = layer.apply(&input, p);
        let s = layer.sanitise(&input, p);
        assert!(cmd.duty_l.is_finite() && cmd.duty_r.is_finite());
        assert!(
            cmd.duty_l.abs() <= 1.0 + 1e-12 && cmd.duty_r.abs() <= 1.0 + 1e-12,
            "{cmd:?}"
        );
        // Sanitising itself never raises forward drive: only a reverse duty is limited.
        if p.duty.is_finite() && p.duty >= 0.0 {
            assert!(s.duty <= p.duty);
        }
        if cmd.brake {
            // Braking is stronger than any duty the controller could ask for.
            assert_eq!((cmd.duty_l, cmd.duty_r), (0.0, 0.0));
            assert_ne!(cmd.limit, SafetyLimit::None);
            continue;
        }
        assert!(cmd.duty() <= s.duty + 1e-12, "{input:?} {p:?} → {cmd:?}");
        let diff = (cmd.duty_r - cmd.duty_l) / 2.0;
        assert!(diff.abs() <= s.diff_duty.abs() + 1e-12);
        // Any reduction is reported, except the wheel-saturation scaling of a turn.
        if cmd.duty() < s.duty - 1e-12 && s.duty.abs() + s.diff_duty.abs() <= 1.0 {
            assert_ne!(cmd.limit, SafetyLimit::None, "{input:?} {p:?} → {cmd:?}");
        }
        assert!(cmd.duty() >= layer.config.reverse_duty_floor - 1e-12);
    }
}

#[test]
fn stop_range_brakes_and_slow_range_caps() {
    let layer = SafetyLayer::default();
    let full = Proposal {
        duty: 1.0,
        diff_duty: 0.0,
    };
    let mut inp = clear_input();
    inp.front_range_m = 0.4;
    let cmd = layer.apply(&inp, full);
    assert!(cmd.brake && cmd.limit == SafetyLimit::RangeStop && cmd.v_cap_mps == 0.0);
    // A beacon ahead counts too.
    let mut inp = clear_input();
    inp.beacon_range_ahead_m = Some(0.5);
    assert!(layer.apply(&inp, full).brake);
    // Stopped and blocked: still brakes for a forward proposal…
    inp.v_meas_mps = 0.0;
    assert!(layer.apply(&inp, full).brake);
    // …but may turn in place (turning round at A and B with a wall ahead).
    let turn = layer.apply(
        &inp,
        Proposal {
            duty: 0.0,
            diff_duty: 0.3,
        },
    );
    assert!(!turn.brake && turn.duty().abs() < 1e-12 && turn.duty_r > 0.0);
    // Slow range: the cap is between 0 and slow speed, and the duty is governed.
    let mut inp = clear_input();
    inp.front_range_m = 1.0;
    let cmd = layer.apply(&inp, full);
    assert!(cmd.v_cap_mps > 0.0 && cmd.v_cap_mps <= 0.3, "{cmd:?}");
    assert_eq!(cmd.limit, SafetyLimit::RangeSlow);
    assert!(cmd.duty() < 0.5 && !cmd.brake);
    // Cap grows with range, and the stopping-distance term holds just outside stop range.
    assert!(layer.range_cap_mps(0.61) < layer.range_cap_mps(1.0));
    assert!(layer.range_cap_mps(0.7) <= (2.0 * 1.2 * 0.1f64).sqrt());
    assert!(layer.range_cap_mps(f64::NAN) == 0.0);
    assert!(layer.range_cap_mps(10.0) > 1.3);
}

/// Closed loop: plant + safety layer, the controller always asking for `duty`.
fn run_capped(
    input_at: impl Fn(f64, f64) -> SafetyInput,
    duty: f64,
    tau_s: f64,
    secs: f64,
) -> (f64, f64, Vec<SafeCommand>) {
    let (max_v, final_v, cmds, _) = run_capped_to(input_at, duty, tau_s, secs);
    (max_v, final_v, cmds)
}

/// Closed loop under the safety layer; `input_at(t_s, x_m)` sees the distance
/// driven so far. Returns the top and final speed, the commands and the distance.
fn run_capped_to(
    input_at: impl Fn(f64, f64) -> SafetyInput,
    duty: f64,
    tau_s: f64,
    secs: f64,
) -> (f64, f64, Vec<SafeCommand>, f64) {
    let layer = SafetyLayer::default();
    let mut rng = Rng(7);
    let mut plant = Plant::new(tau_s);
    let (mut v_meas, mut a_meas) = (0.0, 0.0);
    let mut max_v: f64 = 0.0;
    let mut x = 0.0;
    let mut cmds = Vec::new();
    for k in 0..(secs / DT_S) as usize {
        let mut inp = input_at(k as f64 * DT_S, x);
        inp.v_meas_mps = v_meas;
        inp.accel_meas_mps2 = a_meas;
        inp.battery_v = plant.battery_v;
        let cmd = layer.apply(
            &inp,
            Proposal {
                duty,
                diff_duty: 0.0,
            },
        );
        (v_meas, a_meas) = plant.step(cmd.duty(), cmd.brake, &mut rng);
        x += plant.v * DT_S;
        max_v = max_v.max(plant.v);
        cmds.push(cmd);
    }
    (max_v, plant.v, cmds, x)
}

#[test]
fn a_tracked_person_slows_the_robot_and_one_ahead_stops_it_short() {
    let layer = SafetyLayer::default();
    let c = &layer.config;
    let inf = f64::INFINITY;
    assert_eq!(layer.separation_cap_mps(inf, inf), inf);
    assert_eq!(layer.separation_cap_mps(2.0, inf), inf);
    // Near but not in the way: walking pace, never a stop.
    assert_eq!(layer.separation_cap_mps(0.3, inf), c.ssm_slow_speed_mps);
    // 5 m to go: faster than the robot can drive.
    assert!(layer.separation_cap_mps(2.0, 5.0) > 3.0);
    // 5 cm to go before the stop distance: the speed that stops in 5 cm.
    let v = layer.separation_cap_mps(0.3, 0.05);
    let (a, tr) = (c.brake_decel_mps2, c.reaction_time_s);
    assert!(v > 0.0 && v < c.ssm_slow_speed_mps, "{v}");
    assert!((v * tr + v * v / (2.0 * a) - 0.05).abs() < 1e-12, "{v}");
    for p in [0.0, -1.0, f64::NAN, f64::NEG_INFINITY] {
        assert_eq!(layer.separation_cap_mps(0.1, p), 0.0, "path {p}");
    }
    assert_eq!(
        layer.separation_cap_mps(f64::NAN, inf),
        c.ssm_slow_speed_mps
    );
    // Closed loop: someone stands 3 m ahead of the robot's front; it slows to the
    // separation cap and stops `ssm_stop_m` short (to the plant's last millimetres).
    let inp = |_t: f64, x: f64| {
        let gap = 3.0 - x;
        SafetyInput {
            person_gap_m: gap,
            person_path_m: gap - 0.25,
            ..clear_input()
        }
    };
    let (_, final_v, cmds, x) = run_capped_to(inp, 0.9, 0.085, 12.0);
    assert_eq!(final_v, 0.0);
    assert!(
        3.0 - x >= c.ssm_stop_m - 0.005,
        "stopped {:.3} m short",
        3.0 - x
    );
    assert!(
        3.0 - x < c.ssm_stop_m + 0.1,
        "stopped {:.3} m short",
        3.0 - x
    );
    assert!(cmds
        .last()
        .is_some_and(|c| c.limit == SafetyLimit::PersonNear));
}

#[test]
fn zone_cap_holds_in_closed_loop() {
    for tau in [0.085, 0.4] {
        for limit in [0.3, 0.5, 0.9] {
            let inp = move |_t: f64, _x: f64| SafetyInput {
                zone_speed_limit_mps: limit,
                zone_accel_limit_mps2: 5.0,
                ..clear_input()
            };
            let (max_v, final_v, cmds) = run_capped(inp, 1.0, tau, 20.0);
            println!("zone {limit} tau {tau}: max v {max_v:.4}, final {final_v:.4}");
            assert!(
                max_v <= limit + 0.03,
                "zone {limit}, tau {tau}: max {max_v}"
            );
            assert!(
                final_v > limit - 0.05,
                "governor too conservative: {final_v}"
            );
            assert!(cmds
                .iter()
                .skip(50)
                .all(|c| c.limit == SafetyLimit::ZoneSpeed));
        }
    }
    // Entering a slower zone while at speed: decelerates without reversing.
    let inp = |t: f64, _x: f64| SafetyInput {
        zone_speed_limit_mps: if t < 8.0 { 1.2 } else { 0.4 },
        zone_accel_limit_mps2: 5.0,
        ..clear_input()
    };
    let (_, final_v, cmds) = run_capped(inp, 0.9, 0.085, 16.0);
    assert!((final_v - 0.4).abs() < 0.03, "{final_v}");
    assert!(cmds.iter().all(|c| c.duty() >= -0.3 - 1e-12));
}

#[test]
fn accel_limit_backs_off() {
    let layer = SafetyLayer::default();
    let mut inp = clear_input();
    inp.accel_meas_mps2 = 2.0;
    inp.zone_accel_limit_mps2 = 0.5;
    let cmd = layer.apply(
        &inp,
        Proposal {
            duty: 0.9,
            diff_duty: 0.1,
        },
    );
    assert_eq!(cmd.limit, SafetyLimit::Accel);
    let hold = layer.model.duty_for_speed(0.5, inp.battery_v);
    assert!(
        (cmd.duty() - (hold + (0.9 - hold) * 0.25)).abs() < 1e-9,
        "{cmd:?}"
    );
    assert!(
        ((cmd.duty_r - cmd.duty_l) / 2.0 - 0.1).abs() < 1e-12,
        "turn kept"
    );
    // In closed loop the rule engages.
    let inp = |_t: f64, _x: f64| SafetyInput {
        zone_accel_limit_mps2: 0.5,
        ..clear_input()
    };
    let (_, _, cmds) = run_capped(inp, 1.0, 0.085, 3.0);
    assert!(cmds.iter().any(|c| c.limit == SafetyLimit::Accel));
}

#[test]
fn a_camera_that_falls_silent_slows_the_robot_but_none_at_all_does_not() {
    let layer = SafetyLayer::default();
    let full = Proposal {
        duty: 1.0,
        diff_duty: 0.0,
    };
    let mut inp = clear_input();
    inp.camera_age_s = Some(0.1);
    assert_ne!(layer.apply(&inp, full).limit, SafetyLimit::StaleSensors);
    inp.camera_age_s = Some(0.6);
    let cmd = layer.apply(&inp, full);
    assert_eq!(cmd.limit, SafetyLimit::StaleSensors);
    assert!((cmd.v_cap_mps - 0.5).abs() < 1e-12, "{}", cmd.v_cap_mps);
    inp.camera_age_s = Some(f64::NAN);
    assert_eq!(layer.apply(&inp, full).limit, SafetyLimit::StaleSensors);
    // Stale body data is still the stricter rule.
    inp.sensor_age_s = 1.0;
    assert!((layer.apply(&inp, full).v_cap_mps - 0.2).abs() < 1e-12);
    // In closed loop from 1 m/s the speed settles under the cap.
    let inp = |t: f64, _x: f64| SafetyInput {
        camera_age_s: Some(if t < 2.0 { 0.05 } else { t - 2.0 }),
        ..clear_input()
    };
    let (_, final_v, _) = run_capped(inp, 1.0, 0.085, 8.0);
    assert!(final_v > 0.3 && final_v <= 0.53, "{final_v}");
}

#[test]
fn stale_data_slows_then_stops() {
    let layer = SafetyLayer::default();
    let full = Proposal {
        duty: 1.0,
        diff_duty: 0.2,
    };
    let mut inp = clear_input();
    inp.sensor_age_s = 1.0;
    let cmd = layer.apply(&inp, full);
    assert_eq!(cmd.limit, SafetyLimit::StaleSensors);
    assert!((cmd.v_cap_mps - 0.2).abs() < 1e-12);
    inp.sensor_age_s = 2.0;
    let cmd = layer.apply(&inp, full);
    assert!(cmd.brake && cmd.limit == SafetyLimit::StaleSensors);
    inp.sensor_age_s = f64::NAN;
    assert!(layer.apply(&inp, full).brake);
    let mut inp = clear_input();
    inp.v_meas_mps = f64::NAN;
    assert!(layer.apply(&inp, full).brake);
    // Closed loop: data goes stale at 5 s; slows to ≤ 0.2 (+3 cm/s) then stops by brake.
    let inp = |t: f64, _x: f64| SafetyInput {
        person_range_m: 100.0,
        sensor_age_s: if t < 5.0 { 0.05 } else { t - 5.0 },
        camera_age_s: None,
        ..clear_input()
    };
    let (_, final_v, cmds) = run_capped(inp, 0.8, 0.085, 8.0);
    assert_eq!(final_v, 0.0);
    assert!(cmds.last().is_some_and(|c| c.brake));
    assert!(cmds[57].limit == SafetyLimit::StaleSensors);
    // With fresh data and no hazard, the proposal passes untouched.
    let cmd = SafetyLayer::new(SafetyConfig::default(), DriveModel::default()).apply(
        &clear_input(),
        Proposal {
            duty: 0.3,
            diff_duty: 0.05,
        },
    );
    assert_eq!(cmd.limit, SafetyLimit::None);
    assert!((cmd.duty_l - 0.25).abs() < 1e-12 && (cmd.duty_r - 0.35).abs() < 1e-12);
}
