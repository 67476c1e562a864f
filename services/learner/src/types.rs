//! Plain data the learner consumes and produces (no proto dependency: the Zenoh task maps
//! the wire messages onto these).
//!
//! Units are SI (m/s, s) as everywhere inside the code; the paper's cm/s appear only where
//! a paper formula needs them (`Ready::v_cmps`, [`crate::reward`]).

use serde::{Deserialize, Serialize};

/// One RL step of a robot agent (every 0.5 s): what the actor saw and did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    pub robot: String,
    pub episode: u64,
    /// Step counter within the episode, consecutive from the robot's point of view.
    pub index: u64,
    /// Robot time of the step (s), the same clock as [`CommandSample::issued_at_s`].
    pub t_s: f64,
    /// Actor input at t (normalised by the agent).
    pub state: Vec<f32>,
    /// Action taken at t (normalised, [−1, 1]).
    pub action: Vec<f32>,
    /// Robot speed at t (m/s).
    pub v_mps: f64,
    /// The episode ended after this step (true terminal: no bootstrap).
    pub done: bool,
}

/// An operator command as the robot received it (late): the speed the operator intended
/// at the time it was issued.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandSample {
    pub robot: String,
    /// Operator-side issue time (s), on the robots' clock.
    pub issued_at_s: f64,
    /// Intended speed (m/s).
    pub v_mps: f64,
}

/// A transition whose reward is known: ready for the replay buffer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ready {
    pub robot: String,
    pub episode: u64,
    /// Index of step k (the transition's start).
    pub index: u64,
    /// Time of step k (s).
    pub t_s: f64,
    pub s: Vec<f32>,
    pub a: Vec<f32>,
    pub r: f32,
    pub s2: Vec<f32>,
    pub done: bool,
    /// |speed| at step k in cm/s: the speed of the replay weighting (Algorithm 1, line 10).
    pub v_cmps: f32,
    /// |v − v_ref| at step k+1 in cm/s: the tracking error the reward is of
    /// (what a staged rollout watches).
    #[serde(default)]
    pub err_cmps: f32,
}
