//! `ward-sim`: the simulated ward, free of I/O. The robot's body and its
//! sensors, people and doors ([`world`]), its depth camera ([`camera`]), the scripted teleoperator who sets
//! the ground-truth intent ([`operator`]), the emulated IoT sensors ([`iot`])
//! and the network delay injector's core ([`netem`]). Everything is
//! deterministic from a seed; the sim service runs it in real time or in
//! lockstep.

pub mod camera;
pub mod crowd;
pub mod doors;
pub mod dynamics;
pub mod iot;
pub mod netem;
pub mod operator;
pub mod rng;
pub mod scenario;
pub mod world;

pub use camera::CameraParams;
pub use iot::{EmulatedSensors, SensorPeriods};
pub use netem::{DelayLine, DelayProfile};
pub use operator::{Intent, OperatorParams, Phase, ScriptedOperator};
pub use scenario::{ScenarioError, ScenarioId};
pub use world::{World, WorldConfig, WorldError, TICK_S};
