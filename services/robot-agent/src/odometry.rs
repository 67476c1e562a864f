//! [`Odometry`]: the robot's speed from its wheel encoders and a low-passed
//! acceleration, tick by tick, with the tick's time step and how old the
//! body's state is. Pure.

use ward_proto::HwState;

/// Time step assumed at the first tick (the control period), s.
const FIRST_TICK_DT_S: f64 = 0.1;
/// Time steps are clamped to this range, s (a stalled or jumping clock must
/// not blow up the derivative).
const DT_MIN_S: f64 = 1e-3;
const DT_MAX_S: f64 = 1.0;
/// Time constant of the low-pass on the acceleration, s (finite differences
/// of encoder speeds are noisy).
const ACCEL_FILTER_S: f64 = 0.2;

/// One tick's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time since the previous tick, clamped, s.
    pub dt_s: f64,
    /// Age of the body's state, s: 0 at the first tick.
    pub sensor_age_s: f64,
    pub v_mps: f64,
    pub accel_mps2: f64,
}

#[derive(Debug, Clone, Default)]
pub struct Odometry {
    last_t_s: Option<f64>,
    v_mps: f64,
    accel_mps2: f64,
}

impl Odometry {
    /// No tick seen yet (a fresh process: the body may be anywhere on the route).
    pub fn first_tick(&self) -> bool {
        self.last_t_s.is_none()
    }

    /// Takes in one body state; `wheel_radius_m` turns wheel rates into speed.
    pub fn update(&mut self, hw: &HwState, wheel_radius_m: f64) -> Estimate {
        let t = hw.t_s;
        let dt = self
            .last_t_s
            .map_or(FIRST_TICK_DT_S, |l| (t - l).clamp(DT_MIN_S, DT_MAX_S));
        let sensor_age = self.last_t_s.map_or(0.0, |l| (t - l).max(0.0));
        self.last_t_s = Some(t);
        let v = 0.5 * (hw.wheel_radps[0] + hw.wheel_radps[1]) * wheel_radius_m;
        let a_raw = (v - self.v_mps) / dt;
        let alpha = dt / (ACCEL_FILTER_S + dt);
        self.accel_mps2 += alpha * (a_raw - self.accel_mps2);
        self.v_mps = v;
        Estimate {
            dt_s: dt,
            sensor_age_s: sensor_age,
            v_mps: v,
            accel_mps2: self.accel_mps2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::{Id, Pose2};

    fn hw(t_s: f64, wheel_radps: f64) -> HwState {
        HwState {
            robot: Id::new("r1").expect("id"),
            tick: 0,
            t_s,
            pose: Pose2::default(),
            wheel_radps: [wheel_radps; 2],
            wheel_angle_rad: [0.0; 2],
            yaw_rate_radps: 0.0,
            front_range_m: 8.0,
            person_range_m: 100.0,
            battery_v: 25.0,
        }
    }

    #[test]
    fn speed_from_the_wheels_and_a_filtered_acceleration() {
        let mut o = Odometry::default();
        assert!(o.first_tick());
        let e = o.update(&hw(10.0, 0.0), 0.1);
        assert_eq!(
            (e.dt_s, e.sensor_age_s, e.v_mps),
            (FIRST_TICK_DT_S, 0.0, 0.0)
        );
        assert!(!o.first_tick());
        // A step to 1 m/s: the raw 10 m/s² is low-passed (α = 0.1 / 0.3).
        let e = o.update(&hw(10.1, 10.0), 0.1);
        assert!((e.v_mps - 1.0).abs() < 1e-12);
        assert!((e.accel_mps2 - 10.0 / 3.0).abs() < 1e-9, "{}", e.accel_mps2);
        // A clock that jumps back or stalls is clamped, its age is not negative.
        let e = o.update(&hw(9.0, 10.0), 0.1);
        assert_eq!((e.dt_s, e.sensor_age_s), (DT_MIN_S, 0.0));
        let e = o.update(&hw(20.0, 10.0), 0.1);
        assert_eq!((e.dt_s, e.sensor_age_s), (DT_MAX_S, 11.0));
    }
}
