//! The policy on the wire: [`PolicyWeights`] ⇄ `ward_proto::PolicyUpdate`.
//! Conversion checks nothing beyond names; [`PolicyWeights::validate`] is the
//! gate a robot must pass weights through before using them.

use ward_proto::{PolicyUpdate, TrainingStats};

use crate::mlp::Activation;
use crate::policy::{PolicyError, PolicyWeights};

fn name(a: Activation) -> &'static str {
    match a {
        Activation::Relu => "relu",
        Activation::Tanh => "tanh",
        Activation::Identity => "identity",
    }
}

impl PolicyWeights {
    /// The message the learner publishes.
    pub fn to_update(&self, stats: TrainingStats) -> PolicyUpdate {
        PolicyUpdate {
            version: self.version,
            obs_layout: self.obs_layout.clone(),
            layer_sizes: self.layer_sizes.iter().map(|&s| s as u32).collect(),
            activations: self
                .activations
                .iter()
                .map(|&a| name(a).to_string())
                .collect(),
            params: self.params.clone(),
            checksum: self.checksum.to_vec(),
            stats,
            to: Vec::new(),
            seal: None,
        }
    }

    /// Rebuilds the weights from a received message, then validates them
    /// (shape, finiteness, checksum).
    pub fn from_update(u: &PolicyUpdate) -> Result<Self, PolicyError> {
        let activations = u
            .activations
            .iter()
            .map(|a| match a.as_str() {
                "relu" => Ok(Activation::Relu),
                "tanh" => Ok(Activation::Tanh),
                "identity" => Ok(Activation::Identity),
                _ => Err(PolicyError::ActivationCount {
                    layers: u.layer_sizes.len().saturating_sub(1),
                    got: 0,
                }),
            })
            .collect::<Result<Vec<_>, _>>()?;
        let checksum: [u8; 32] = u
            .checksum
            .as_slice()
            .try_into()
            .map_err(|_| PolicyError::Checksum)?;
        let w = PolicyWeights {
            version: u.version,
            obs_layout: u.obs_layout.clone(),
            layer_sizes: u.layer_sizes.iter().map(|&s| s as usize).collect(),
            activations,
            params: u.params.clone(),
            checksum,
        };
        w.validate()?;
        Ok(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::Mlp;
    use rand::SeedableRng;

    #[test]
    fn round_trips_and_rejects_tampering() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mlp = Mlp::new(
            &[16, 40, 40, 1],
            &[Activation::Relu, Activation::Relu, Activation::Tanh],
            &mut rng,
        )
        .expect("valid net");
        let w = PolicyWeights::from_mlp(7, "test-obs-v1", &mlp);
        let u = w.to_update(TrainingStats::default());
        assert_eq!(PolicyWeights::from_update(&u).expect("valid"), w);
        let mut bad = u.clone();
        bad.params[3] += 1e-3;
        assert_eq!(PolicyWeights::from_update(&bad), Err(PolicyError::Checksum));
        let mut bad = u.clone();
        bad.version += 1;
        assert_eq!(PolicyWeights::from_update(&bad), Err(PolicyError::Checksum));
        let mut bad = u.clone();
        bad.obs_layout = "test-obs-v2".into();
        assert_eq!(PolicyWeights::from_update(&bad), Err(PolicyError::Checksum));
        let mut bad = u;
        bad.params.pop();
        assert!(matches!(
            PolicyWeights::from_update(&bad),
            Err(PolicyError::ParamCount { .. })
        ));
    }
}
