//! The sim service: the simulated ward, the scripted operator and the network
//! delay injector, as one [`Task`](ward_runtime::Task).
//!
//! To the robot agent the sim is the robot's body (it answers
//! `hw/actuation` with `hw/state`); to the teleop gateway it is the doctor's
//! hand (`sim/operator/<robot>`); between them it is the network: anything
//! published under `netem/up/<key>` is delivered to `<key>` after the uplink
//! delay, and robot telemetry and acks are copied to `netem/down/<key>`
//! after the downlink delay. A real deployment has no sim, so no sim hop.
//!
//! Two clocks: in real time a timer steps the world; in lockstep the world
//! steps as soon as the robot has answered the tick, and the teleop gateway
//! has said (by watermark) that the tick's commands are in the network.

pub mod driver;
mod robot;
pub mod task;

pub use driver::SimSensorDriver;
pub use task::{SimConfig, SimRobot, SimTask, TickRecord, Trace};
