//! Adam (Kingma & Ba 2015, Algorithm 1) with bias correction, over a flat parameter vector.
//!
//! The state (m, v, t) is serde-serialisable so a learner checkpoint resumes exactly.
//! Updates are applied per contiguous segment ([`Adam::update_segment`]) so a network can
//! step its layers in place without first gathering them into one vector.

use crate::simd::wide;
use serde::{Deserialize, Serialize};

/// Adam hyperparameters (paper defaults from Kingma & Ba §2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Step size α (the paper's τ, "learning rate", eq. 5–6).
    pub lr: f32,
    /// β₁, decay of the first-moment estimate.
    pub beta1: f32,
    /// β₂, decay of the second-moment estimate.
    pub beta2: f32,
    /// ε̂ added to √v̂ for numerical stability.
    pub eps: f32,
}

impl AdamConfig {
    pub fn with_lr(lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam optimiser state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    pub cfg: AdamConfig,
    /// First-moment estimate m_t.
    pub m: Vec<f32>,
    /// Second-moment estimate v_t.
    pub v: Vec<f32>,
    /// Step count t (number of completed `begin_step` calls).
    pub t: u64,
    // Step size with both bias corrections folded in: α √(1−β₂ᵗ) / (1−β₁ᵗ).
    #[serde(skip)]
    alpha_t: f32,
    #[serde(skip)]
    eps_t: f32,
}

impl Adam {
    pub fn new(n_params: usize, cfg: AdamConfig) -> Self {
        Self {
            cfg,
            m: vec![0.0; n_params],
            v: vec![0.0; n_params],
            t: 0,
            alpha_t: 0.0,
            eps_t: 0.0,
        }
    }
    pub fn len(&self) -> usize {
        self.m.len()
    }
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// Advance t and precompute the bias-corrected step for this iteration.
    pub fn begin_step(&mut self) {
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - (self.cfg.beta1 as f64).powi(t);
        let bc2 = 1.0 - (self.cfg.beta2 as f64).powi(t);
        // θ -= α m̂/(√v̂ + ε) with m̂ = m/bc1, v̂ = v/bc2 equals
        // θ -= α_t m/(√v + ε√bc2), α_t = α √bc2 / bc1 — the exact rewrite, one division fewer.
        self.alpha_t = (self.cfg.lr as f64 * bc2.sqrt() / bc1) as f32;
        self.eps_t = (self.cfg.eps as f64 * bc2.sqrt()) as f32;
    }

    /// Update params `p` (occupying `[offset, offset+len)` of the flat vector) from grads `g`.
    pub fn update_segment(&mut self, offset: usize, p: &mut [f32], g: &[f32]) {
        let (b1, b2) = (self.cfg.beta1, self.cfg.beta2);
        let (a, e) = (self.alpha_t, self.eps_t);
        let n = p.len().min(g.len());
        let m = &mut self.m[offset..offset + n];
        let v = &mut self.v[offset..offset + n];
        adam_kernel(m, v, p, g, [b1, b2, a, e]);
    }

    /// Whole-vector step: `begin_step` + one segment.
    pub fn step(&mut self, p: &mut [f32], g: &[f32]) {
        self.begin_step();
        self.update_segment(0, p, g);
    }
}

wide!(
    /// m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², p ← p − α_t m / (√v + ε_t).
    fn adam_kernel(m: &mut [f32], v: &mut [f32], p: &mut [f32], g: &[f32], k: [f32; 4]) {
        let [b1, b2, a, e] = k;
        for (((mi, vi), pi), &gi) in m.iter_mut().zip(v.iter_mut()).zip(p.iter_mut()).zip(g) {
            *mi = b1 * *mi + (1.0 - b1) * gi;
            *vi = b2 * *vi + (1.0 - b2) * gi * gi;
            *pi -= a * *mi / (vi.sqrt() + e);
        }
    }
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_converges_on_quadratic() {
        // f(x) = Σ c_i (x_i − t_i)², ill-conditioned on purpose (c spans 3 decades).
        let c = [1.0f32, 10.0, 100.0, 1000.0];
        let target = [1.0f32, -2.0, 0.5, 3.0];
        let mut x = vec![0.0f32; 4];
        let mut adam = Adam::new(4, AdamConfig::with_lr(0.05));
        let mut g = vec![0.0f32; 4];
        for _ in 0..3000 {
            for i in 0..4 {
                g[i] = 2.0 * c[i] * (x[i] - target[i]);
            }
            adam.step(&mut x, &g);
        }
        for i in 0..4 {
            assert!((x[i] - target[i]).abs() < 1e-3, "x={x:?}");
        }
        assert_eq!(adam.t, 3000);
    }

    #[test]
    fn first_step_is_lr_times_sign() {
        // With bias correction, step 1 moves every coordinate by ≈ lr·sign(g).
        let mut x = vec![0.0f32; 3];
        let mut adam = Adam::new(3, AdamConfig::with_lr(0.1));
        adam.step(&mut x, &[5.0, -0.001, 300.0]);
        for (xi, s) in x.iter().zip([-1.0f32, 1.0, -1.0]) {
            assert!((xi - 0.1 * s).abs() < 1e-4, "{x:?}");
        }
    }

    #[test]
    fn state_roundtrips_through_serde() {
        let mut adam = Adam::new(2, AdamConfig::with_lr(0.01));
        let mut x = vec![1.0f32, 2.0];
        adam.step(&mut x, &[0.3, -0.2]);
        let s = serde_json::to_string(&adam).expect("serialise");
        let mut back: Adam = serde_json::from_str(&s).expect("deserialise");
        assert_eq!(back.m, adam.m);
        assert_eq!(back.t, 1);
        let mut x2 = x.clone();
        adam.step(&mut x, &[0.1, 0.1]);
        back.step(&mut x2, &[0.1, 0.1]);
        assert_eq!(x, x2);
    }
}
