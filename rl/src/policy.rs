//! The policy message the learner streams to robots (SPEC §2, §7).
//!
//! A robot must never run weights it has not checked: [`PolicyWeights::validate`] verifies
//! the shape against the declared layer sizes, that every parameter is finite, and a
//! SHA-256 checksum over a canonical byte encoding, each failure with its own error.
//! Checksum input (little-endian): version u64, layout name length u64 and its UTF-8 bytes,
//! #sizes u64, each size u64, each activation code u8 (Relu 0, Tanh 1, Identity 2), each
//! parameter f32 — so a client in another language can recompute it.
//!
//! Weights name the observation layout they were trained on ([`PolicyWeights::obs_layout`]):
//! a network of the right width reads a reordered or rescaled input without complaint, so
//! the width alone cannot tell a robot that the weights are not for it. Files written
//! before layouts were named decode with an empty layout and are refused by name.

use crate::mlp::{Activation, Mlp};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Actor weights with everything needed to rebuild and check them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyWeights {
    /// Monotonic policy version (the learner's deployment counter).
    pub version: u64,
    /// The observation layout the actor reads (e.g. `ward-obs-v1`); empty in files
    /// written before layouts were named.
    #[serde(default)]
    pub obs_layout: String,
    /// [n_in, h1, ..., n_out].
    pub layer_sizes: Vec<usize>,
    /// One activation per layer (layer_sizes.len() − 1).
    pub activations: Vec<Activation>,
    /// Flat parameters in [`Mlp::params_flat`] order.
    pub params: Vec<f32>,
    /// SHA-256 of the canonical encoding above.
    pub checksum: [u8; 32],
}

/// Why a weight message was rejected.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PolicyError {
    #[error("layer sizes {0:?}: need at least 2 non-zero sizes")]
    BadSizes(Vec<usize>),
    #[error("{got} activations for {layers} layers")]
    ActivationCount { layers: usize, got: usize },
    #[error("shape mismatch: sizes imply {expected} parameters, got {got}")]
    ParamCount { expected: usize, got: usize },
    #[error("parameter {index} is not finite")]
    NonFinite { index: usize },
    #[error("checksum mismatch")]
    Checksum,
}

impl PolicyWeights {
    pub fn from_mlp(version: u64, obs_layout: &str, mlp: &Mlp) -> Self {
        let mut p = Self {
            version,
            obs_layout: obs_layout.to_string(),
            layer_sizes: mlp.layer_sizes(),
            activations: mlp.activations(),
            params: mlp.params_flat(),
            checksum: [0; 32],
        };
        p.checksum = p.compute_checksum();
        p
    }

    /// SHA-256 of the canonical encoding (module doc).
    pub fn compute_checksum(&self) -> [u8; 32] {
        let mut h = Sha256::new();
        h.update(self.version.to_le_bytes());
        h.update((self.obs_layout.len() as u64).to_le_bytes());
        h.update(self.obs_layout.as_bytes());
        h.update((self.layer_sizes.len() as u64).to_le_bytes());
        for &s in &self.layer_sizes {
            h.update((s as u64).to_le_bytes());
        }
        for a in &self.activations {
            h.update([a.code()]);
        }
        for p in &self.params {
            h.update(p.to_le_bytes());
        }
        h.finalize().into()
    }

    /// Parameter count implied by `layer_sizes`.
    pub fn expected_params(&self) -> usize {
        self.layer_sizes
            .windows(2)
            .map(|w| w[0] * w[1] + w[1])
            .sum()
    }

    /// Shape, finiteness, checksum — in that order (cheapest first).
    pub fn validate(&self) -> Result<(), PolicyError> {
        if self.layer_sizes.len() < 2 || self.layer_sizes.contains(&0) {
            return Err(PolicyError::BadSizes(self.layer_sizes.clone()));
        }
        let layers = self.layer_sizes.len() - 1;
        if self.activations.len() != layers {
            return Err(PolicyError::ActivationCount {
                layers,
                got: self.activations.len(),
            });
        }
        let expected = self.expected_params();
        if self.params.len() != expected {
            return Err(PolicyError::ParamCount {
                expected,
                got: self.params.len(),
            });
        }
        if let Some(index) = self.params.iter().position(|p| !p.is_finite()) {
            return Err(PolicyError::NonFinite { index });
        }
        if self.compute_checksum() != self.checksum {
            return Err(PolicyError::Checksum);
        }
        Ok(())
    }

    /// Validate, then rebuild the network.
    pub fn to_mlp(&self) -> Result<Mlp, PolicyError> {
        self.validate()?;
        let bad = |_| PolicyError::BadSizes(self.layer_sizes.clone());
        let mut m = Mlp::zeros(&self.layer_sizes, &self.activations).map_err(bad)?;
        m.set_params_flat(&self.params).map_err(bad)?;
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn sample() -> (Mlp, PolicyWeights) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let acts = [Activation::Relu, Activation::Relu, Activation::Tanh];
        let m = Mlp::new(&[5, 40, 40, 1], &acts, &mut rng).unwrap();
        let p = PolicyWeights::from_mlp(7, "test-obs-v1", &m);
        (m, p)
    }

    #[test]
    fn roundtrip_and_validation_failures() {
        let (m, p) = sample();
        p.validate().unwrap();
        assert_eq!(p.to_mlp().unwrap(), m);
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(
            serde_json::from_str::<PolicyWeights>(&json)
                .unwrap()
                .to_mlp()
                .unwrap(),
            m
        );

        let mut q = p.clone();
        q.params.pop();
        assert_eq!(
            q.validate(),
            Err(PolicyError::ParamCount {
                expected: p.params.len(),
                got: p.params.len() - 1
            })
        );
        let mut q = p.clone();
        q.layer_sizes[1] = 41;
        assert!(matches!(q.validate(), Err(PolicyError::ParamCount { .. })));
        let mut q = p.clone();
        q.activations.pop();
        assert!(matches!(
            q.validate(),
            Err(PolicyError::ActivationCount { .. })
        ));
        let mut q = p.clone();
        q.layer_sizes = vec![5];
        assert!(matches!(q.validate(), Err(PolicyError::BadSizes(_))));
        let mut q = p.clone();
        q.params[17] = f32::NAN;
        assert_eq!(q.validate(), Err(PolicyError::NonFinite { index: 17 }));
        let mut q = p.clone();
        q.params[3] += 1e-3;
        assert_eq!(q.validate(), Err(PolicyError::Checksum));
        let mut q = p.clone();
        q.version += 1;
        assert_eq!(q.to_mlp(), Err(PolicyError::Checksum));
        let mut q = p.clone();
        q.obs_layout = "test-obs-v2".into();
        assert_eq!(
            q.validate(),
            Err(PolicyError::Checksum),
            "the layout's name is signed with the weights"
        );
    }
}
