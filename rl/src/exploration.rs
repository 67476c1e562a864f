//! Gaussian exploration around a deterministic policy (paper eq. 8–9), the one
//! implementation both the learner's [`crate::Ddpg::explore`] and the robot
//! agent's learned controller use.
//!
//! Eq. 8: â ~ N(X(s), σ²), clipped to the actor's range [−1, 1]. Eq. 9:
//! σ_{t+1} = ξ σ_t once per environment step (each [`Exploration::perturb`]
//! call), never below a floor σ_min. The paper's text says the *variance* is
//! decayed but eq. 9 writes the standard deviation; we follow the equation, so
//! the variance decays by ξ² per step.
//!
//! σ is kept in `f64` and each perturbation has its own RNG stream, so the
//! noise a robot adds depends only on its seed, not on what else draws numbers.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// The exploration schedule: initial σ₀, decay ξ per step, floor σ_min, in
/// normalised action units (the actor's tanh range).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseSchedule {
    /// Initial standard deviation σ₀ (eq. 8).
    pub sigma0: f64,
    /// Per-step decay ξ of σ (eq. 9).
    pub decay: f64,
    /// Floor of σ.
    pub sigma_min: f64,
}

/// Exploration noise with its current σ and its own RNG. Serde: a learner
/// checkpoint resumes it exactly.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Exploration {
    schedule: NoiseSchedule,
    sigma: f64,
    rng: ChaCha8Rng,
}

impl Exploration {
    pub fn new(schedule: NoiseSchedule, seed: u64) -> Self {
        Exploration {
            sigma: schedule.sigma0,
            schedule,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Current standard deviation σ_t.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }

    /// One environment step: every component of `action` becomes
    /// clip(a + N(0, σ²), ±1) (eq. 8), then σ ← max(ξσ, σ_min) (eq. 9).
    pub fn perturb(&mut self, action: &mut [f32]) {
        for a in action.iter_mut() {
            // σ = 0 is a valid schedule (no exploration); Normal needs σ > 0.
            let n =
                Normal::new(0.0, self.sigma.max(1e-12)).map_or(0.0, |d| d.sample(&mut self.rng));
            *a = (f64::from(*a) + n).clamp(-1.0, 1.0) as f32;
        }
        self.sigma = (self.sigma * self.schedule.decay).max(self.schedule.sigma_min);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_decays_once_per_step_to_its_floor() {
        let s = NoiseSchedule {
            sigma0: 0.5,
            decay: 0.9,
            sigma_min: 0.2,
        };
        let mut x = Exploration::new(s, 7);
        let mut a = [0.0f32; 3];
        x.perturb(&mut a);
        assert_eq!(
            x.sigma(),
            0.5 * 0.9,
            "one decay per call, whatever the action size"
        );
        assert!(a.iter().all(|v| (-1.0..=1.0).contains(v) && *v != 0.0));
        for _ in 0..100 {
            x.perturb(&mut a);
        }
        assert_eq!(x.sigma(), 0.2);
    }

    #[test]
    fn same_seed_same_noise_and_clipped() {
        let s = NoiseSchedule {
            sigma0: 3.0,
            decay: 1.0,
            sigma_min: 0.0,
        };
        let (mut x, mut y) = (Exploration::new(s, 1), Exploration::new(s, 1));
        for _ in 0..50 {
            let (mut a, mut b) = ([0.9f32], [0.9f32]);
            x.perturb(&mut a);
            y.perturb(&mut b);
            assert_eq!(a, b);
            assert!((-1.0..=1.0).contains(&a[0]));
        }
        // σ = 0: the action passes unchanged.
        let mut z = Exploration::new(NoiseSchedule { sigma0: 0.0, ..s }, 2);
        let mut a = [0.25f32];
        z.perturb(&mut a);
        assert!((a[0] - 0.25).abs() < 1e-9);
    }
}
