//! `ward-rl`: the reinforcement-learning core of Ward (SPEC §4).
//!
//! * [`mlp`]: dense networks on nalgebra `f32` with manual backprop and a zero-alloc
//!   single-sample forward for the robot's 0.1 s control tick.
//! * [`adam`]: Adam (Kingma & Ba 2015) over the flat parameter vector.
//! * [`replay`]: fixed-dimension ring buffer with the paper's weighted storage (Alg. 1 l.10 / eq. 10).
//! * [`priority`]: the sum tree and constants of optional prioritised replay.
//! * [`ddpg`]: DDPG as in the paper (eq. 4–7) with optional TD3 refinements.
//! * [`config`]: [`DdpgConfig`], the one home of the hyperparameters, and its presets.
//! * [`exploration`]: Gaussian exploration with decay (eq. 8–9), shared with the robot.
//! * [`policy`]: the validated weight message the learner streams to robots (SPEC §7).
//! * [`pendulum`]: a faithful port of Gymnasium `Pendulum-v1`, the sanity benchmark.
//! * [`bench`]: updates/s helper for the CLI benchmark (SPEC §8).

pub mod adam;
pub mod bench;
pub mod config;
pub mod ddpg;
pub mod exploration;
pub mod mlp;
pub mod pendulum;
pub mod policy;
pub mod priority;
pub mod replay;
pub mod simd;
pub mod wire;

pub use adam::{Adam, AdamConfig};
pub use ddpg::{Ddpg, DdpgConfig, UpdateStats};
pub use exploration::{Exploration, NoiseSchedule};
pub use mlp::{Activation, ForwardCache, Grads, Mlp, Wants};
pub use pendulum::Pendulum;
pub use policy::{PolicyError, PolicyWeights};
pub use replay::{Batch, ReplayBuffer, Transition, Weighting};

/// Errors of the learning core. Inputs are checked, never unwrapped.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RlError {
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    Dim {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    #[error("replay buffer holds {have} transitions, need at least {need}")]
    NotEnoughSamples { have: usize, need: usize },
}

pub(crate) fn check_dim(what: &'static str, expected: usize, got: usize) -> Result<(), RlError> {
    if expected == got {
        Ok(())
    } else {
        Err(RlError::Dim {
            what,
            expected,
            got,
        })
    }
}
