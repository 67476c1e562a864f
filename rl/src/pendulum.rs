//! Faithful port of Gymnasium's `Pendulum-v1` (gymnasium/envs/classic_control/pendulum.py)
//! plus its `TimeLimit(200)` wrapper, the standard sanity check for a DDPG implementation.
//!
//! Physics in `f64` like numpy; the observation is cast to `f32` exactly where Gymnasium
//! builds it (`np.array([cos th, sin th, thdot], dtype=np.float32)`), so the two agree to the
//! bit up to libm differences. Units: rad, rad/s, N·m, s (dt = 0.05 s).

use rand::Rng;
use std::f64::consts::PI;

/// Gymnasium `angle_normalize`: ((x + π) mod 2π) − π with Python's floor-mod (`rem_euclid`
/// agrees with Python `%` for a positive divisor).
pub fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

/// Result of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    pub obs: [f32; 3],
    pub reward: f64,
    /// Pendulum never terminates.
    pub terminated: bool,
    /// TimeLimit: true on the 200th step of an episode.
    pub truncated: bool,
}

#[derive(Clone, Debug)]
pub struct Pendulum {
    /// Gravity (m/s²), Gymnasium default 10.0.
    pub g: f64,
    pub m: f64,
    pub l: f64,
    pub dt: f64,
    pub max_speed: f64,
    pub max_torque: f64,
    pub max_episode_steps: u32,
    th: f64,
    thdot: f64,
    elapsed: u32,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new(10.0)
    }
}

impl Pendulum {
    pub fn new(g: f64) -> Self {
        Self {
            g,
            m: 1.0,
            l: 1.0,
            dt: 0.05,
            max_speed: 8.0,
            max_torque: 2.0,
            max_episode_steps: 200,
            th: 0.0,
            thdot: 0.0,
            elapsed: 0,
        }
    }

    /// Gymnasium reset: state ~ U([−π, −1], [π, 1]).
    pub fn reset<R: Rng + ?Sized>(&mut self, rng: &mut R) -> [f32; 3] {
        let th = rng.random_range(-PI..=PI);
        let thdot = rng.random_range(-1.0..=1.0);
        self.reset_to(th, thdot)
    }

    /// Start from a given state (what `env.unwrapped.state = [th, thdot]` does after reset).
    pub fn reset_to(&mut self, th: f64, thdot: f64) -> [f32; 3] {
        self.th = th;
        self.thdot = thdot;
        self.elapsed = 0;
        self.obs()
    }

    /// Internal state [th, thdot].
    pub fn state(&self) -> [f64; 2] {
        [self.th, self.thdot]
    }

    pub fn obs(&self) -> [f32; 3] {
        [
            self.th.cos() as f32,
            self.th.sin() as f32,
            self.thdot as f32,
        ]
    }

    /// One step with torque `u` (N·m), in Gymnasium's exact order of operations.
    pub fn step(&mut self, u: f64) -> Step {
        let (th, thdot) = (self.th, self.thdot);
        let (g, m, l, dt) = (self.g, self.m, self.l, self.dt);
        // np.clip(u, -max, max): a NaN torque stays NaN in numpy too; we treat it as 0 so
        // a bad action can't poison the state.
        let u = if u.is_nan() {
            0.0
        } else {
            u.clamp(-self.max_torque, self.max_torque)
        };
        let costs = angle_normalize(th).powi(2) + 0.1 * thdot.powi(2) + 0.001 * (u * u);
        let mut newthdot =
            thdot + (3.0 * g / (2.0 * l) * th.sin() + 3.0 / (m * l.powi(2)) * u) * dt;
        newthdot = newthdot.clamp(-self.max_speed, self.max_speed);
        let newth = th + newthdot * dt;
        self.th = newth;
        self.thdot = newthdot;
        self.elapsed += 1;
        Step {
            obs: self.obs(),
            reward: -costs,
            terminated: false,
            truncated: self.elapsed >= self.max_episode_steps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_normalize_matches_python_mod() {
        assert!((angle_normalize(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((angle_normalize(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!((angle_normalize(0.1) - 0.1).abs() < 1e-15);
    }

    #[test]
    fn hand_computed_step_and_truncation() {
        let mut p = Pendulum::default();
        p.reset_to(0.5, -0.3);
        let s = p.step(5.0); // clipped to 2
        let cost = 0.25 + 0.1 * 0.09 + 0.001 * 4.0;
        assert!((s.reward + cost).abs() < 1e-15);
        let nd = -0.3 + (15.0 * 0.5f64.sin() + 3.0 * 2.0) * 0.05;
        assert!((p.state()[1] - nd).abs() < 1e-15);
        assert!((p.state()[0] - (0.5 + nd * 0.05)).abs() < 1e-15);
        for i in 1..200 {
            assert_eq!(p.step(0.0).truncated, i == 199);
        }
    }
}
