//! The sim service: the simulated ward and its scripted operators
//! ([`SimTask`]), and the network delay injector ([`NetemTask`]), two tasks.
//!
//! To the robot agent the sim is the robot's body (it answers
//! `hw/actuation` with `hw/state`); to the teleop gateway it is the doctor's
//! hand (`sim/operator/<robot>`); between them the network emulator is the
//! network: anything published under `netem/up/<key>` is delivered to
//! `<key>` after the uplink delay, and robot telemetry and acks are copied to
//! `netem/down/<key>` after the downlink delay. A real deployment has no sim,
//! so no sim hop.
//!
//! Both step on their timers in real time; in lockstep they are wrapped in
//! [`ward_runtime::Lockstep`]: the world steps once every robot has answered
//! the tick, the network once every teleop gateway has sent the tick's commands.

pub mod driver;
pub mod netem;
mod robot;
pub mod task;

pub use driver::SimSensorDriver;
pub use netem::{NetemConfig, NetemLink, NetemTask};
pub use task::{SimConfig, SimRobot, SimTask, TickRecord, Trace};
