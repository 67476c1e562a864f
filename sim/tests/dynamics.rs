//! Behavioural tests of the drive model against the figures in the brief.

use rand::Rng;
use ward_sim::dynamics::*;
use ward_sim::rng::stream;

const DT_S: f64 = 0.01;

fn drive() -> DiffDrive {
    DiffDrive::new(DriveParams::default(), Pose2::default())
}

fn run(d: &mut DiffDrive, secs: f64, input: DriveInput) {
    for _ in 0..(secs / DT_S).round() as usize {
        d.step(DT_S, input);
    }
}

fn duty(l: f64, r: f64) -> DriveInput {
    DriveInput {
        duty_l: l,
        duty_r: r,
        brake: false,
    }
}

#[test]
fn full_duty_top_speed_is_about_1_3_mps() {
    let mut d = drive();
    run(&mut d, 5.0, duty(1.0, 1.0));
    let v = d.v_mps();
    assert!((v - 1.3).abs() < 0.15, "top speed {v}");
    assert!(
        d.accel_mps2().abs() < 0.05,
        "still accelerating: {}",
        d.accel_mps2()
    );
}

#[test]
fn step_response_rise_time_shows_motor_lag() {
    let mut d = drive();
    let mut trace = Vec::new();
    for i in 0..500 {
        d.step(DT_S, duty(1.0, 1.0));
        trace.push((i as f64 * DT_S + DT_S, d.v_mps()));
    }
    let v_final = trace.last().map(|s| s.1).unwrap_or(0.0);
    let t_at = |frac: f64| {
        trace
            .iter()
            .find(|s| s.1 >= frac * v_final)
            .map(|s| s.0)
            .unwrap_or(f64::INFINITY)
    };
    let rise_s = t_at(0.9) - t_at(0.1);
    assert!((0.3..=1.5).contains(&rise_s), "rise time {rise_s}");
}

#[test]
fn brake_from_1_mps_stops_within_1_2_s() {
    let mut d = drive();
    // Accelerate until just over 1 m/s.
    for _ in 0..1000 {
        if d.v_mps() >= 1.0 {
            break;
        }
        d.step(DT_S, duty(1.0, 1.0));
    }
    assert!(d.v_mps() >= 1.0);
    let mut t_s = 0.0;
    while d.v_mps() > 1e-3 && t_s < 5.0 {
        d.step(
            DT_S,
            DriveInput {
                duty_l: 1.0,
                duty_r: 1.0,
                brake: true,
            },
        );
        t_s += DT_S;
    }
    assert!(t_s < 1.2, "stopping took {t_s} s");
    // And it stays stopped: the brake never drives it backwards.
    run(
        &mut d,
        1.0,
        DriveInput {
            duty_l: 0.0,
            duty_r: 0.0,
            brake: true,
        },
    );
    assert!(d.v_mps().abs() < 1e-6 && d.omega_radps().abs() < 1e-6);
}

#[test]
fn equal_duties_go_straight_opposite_spin_in_place() {
    let mut d = drive();
    run(&mut d, 3.0, duty(0.6, 0.6));
    let p = d.pose();
    assert!(p.x_m > 1.0, "x {}", p.x_m);
    assert!(p.y_m.abs() < 1e-9 && p.theta_rad.abs() < 1e-9, "{p:?}");
    let w = d.wheel_angle_rad();
    assert!((w[0] - w[1]).abs() < 1e-9 && w[0] > 0.0);

    let mut s = drive();
    run(&mut s, 3.0, duty(-0.5, 0.5));
    let p = s.pose();
    assert!(p.x_m.hypot(p.y_m) < 1e-9, "spin moved the centre: {p:?}");
    assert!(s.omega_radps() > 1.0, "omega {}", s.omega_radps());
    assert!(s.v_mps().abs() < 1e-9);
}

#[test]
fn small_duty_does_not_overcome_static_friction() {
    let mut d = drive();
    run(&mut d, 2.0, duty(0.004, 0.004));
    assert_eq!(d.v_mps(), 0.0);
}

#[test]
fn battery_sag_lowers_top_speed() {
    let top = |soc: f64| {
        let mut d = drive();
        d.set_soc(soc);
        run(&mut d, 5.0, duty(1.0, 1.0));
        (d.v_mps(), d.battery_v())
    };
    let (v_full, bat_full) = top(1.0);
    let (v_low, bat_low) = top(0.2);
    assert!(v_low < v_full * 0.95, "full {v_full} low {v_low}");
    assert!(bat_low < bat_full);
    // Under load the terminal voltage is below the open-circuit voltage.
    let p = DriveParams::default();
    assert!(bat_full < p.open_circuit_v(1.0));
}

#[test]
fn driving_drains_the_battery() {
    let mut d = drive();
    run(&mut d, 60.0, duty(1.0, 1.0));
    assert!(d.soc() < 1.0 && d.soc() > 0.99);
}

#[test]
fn non_finite_input_is_rejected_and_counted() {
    let mut d = drive();
    d.step(
        DT_S,
        DriveInput {
            duty_l: f64::NAN,
            duty_r: f64::INFINITY,
            brake: false,
        },
    );
    assert_eq!(d.rejected_inputs, 2);
    d.step(f64::NAN, duty(1.0, 1.0));
    d.step(-1.0, duty(1.0, 1.0));
    assert_eq!(d.v_mps(), 0.0);
    // Out-of-range duty is clamped, not rejected.
    let mut a = drive();
    let mut b = drive();
    run(&mut a, 1.0, duty(5.0, 5.0));
    run(&mut b, 1.0, duty(1.0, 1.0));
    assert_eq!(a.v_mps(), b.v_mps());
    assert_eq!(a.rejected_inputs, 0);
}

#[test]
fn ten_minutes_of_random_duties_stay_finite_and_bounded() {
    let mut rng = stream(42, "dynamics-test");
    let mut d = drive();
    for i in 0..60_000 {
        let input = DriveInput {
            duty_l: rng.random_range(-1.0..=1.0),
            duty_r: rng.random_range(-1.0..=1.0),
            brake: rng.random_bool(0.05),
        };
        // Vary dt too: the substepping must handle any caller period.
        let dt = if i % 7 == 0 { 0.033 } else { DT_S };
        d.step(dt, input);
        let p = d.pose();
        for x in [
            p.x_m,
            p.y_m,
            p.theta_rad,
            d.v_mps(),
            d.omega_radps(),
            d.battery_v(),
            d.soc(),
            d.accel_mps2(),
        ] {
            assert!(x.is_finite(), "non-finite at step {i}");
        }
        assert!(d.v_mps().abs() < 1.6, "runaway speed {}", d.v_mps());
        assert!(d.omega_radps().abs() < 10.0);
    }
}

#[test]
fn encoders_quantise_and_track_speed() {
    let mut rng = stream(1, "enc");
    let mut d = drive();
    let mut enc = Encoders::new(EncoderParams::default());
    let res = std::f64::consts::TAU / (1024.0 * 20.0);
    let mut last = EncoderReading::default();
    for _ in 0..300 {
        d.step(DT_S, duty(0.5, 0.5));
        last = enc.read(&d, DT_S, &mut rng);
    }
    for k in 0..2 {
        let q = last.wheel_angle_rad[k] / res;
        assert!((q - q.round()).abs() < 1e-6, "angle not quantised");
        assert!((last.wheel_angle_rad[k] - d.wheel_angle_rad()[k]).abs() <= res);
        assert!((last.wheel_radps[k] - d.wheel_radps()[k]).abs() < 0.5);
    }
}

#[test]
fn gyro_reads_yaw_rate_plus_small_bias() {
    let mut rng = stream(2, "gyro");
    let mut d = drive();
    let mut gyro = Gyro::new(GyroParams::default(), &mut rng);
    run(&mut d, 2.0, duty(-0.3, 0.3));
    let n = 200;
    let mean = (0..n).map(|_| gyro.read(&d, DT_S, &mut rng)).sum::<f64>() / n as f64;
    assert!(
        (mean - d.omega_radps()).abs() < 0.03,
        "mean {mean} true {}",
        d.omega_radps()
    );
}
