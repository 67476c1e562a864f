//! The `ward` binary's library: how the services are put together.
//!
//! - [`trial`]: one trial's configuration (world scenario, seed, controller, delay) and its tasks;
//! - [`embedded`]: `ward up`, every service in one process, each on its own Zenoh session;
//! - [`eval`]: `ward eval`, many lockstep trials in-process, the §5 metrics, the paper's tables;
//! - [`summary`]: a controller's summary over its trials (and over training seeds);
//! - [`sweep`]: `ward eval --delay-sweep`, every controller at every delay;
//! - [`figures`]: the paper's figures from an evaluation;
//! - [`metrics`]: the paper's metrics over a recorded trace (pure);
//! - [`tables`]: `ward eval`'s human-readable table and the paper's Tables 2–4;
//! - [`plots`]: the paper's figures as SVG + PNG;
//! - [`train`]: online DDPG training in the loop, per-episode curves;
//! - [`tune`]: the reproducible SPID gain search;
//! - [`router`]: `ward router`, a hospital node's Zenoh router, counting ACL denials;
//! - [`keys`]: `ward keys`, operator keys on disk and the robot's trust folder;
//! - [`probe`]: `ward probe`, health checks, waits and the chaos test's monitor;
//! - [`bench_dash`]: `ward bench-dashboard`, dashboard clients against the live control loop;
//! - [`bench_fleet`]: `ward bench-fleet`, the platform's cost and latencies against fleet size.

pub mod bench_dash;
pub mod bench_fleet;
pub mod config_file;
pub mod deployment;
pub mod display_error;
pub mod drivers;
pub mod embedded;
pub mod eval;
pub mod figures;
pub mod keys;
pub mod metrics;
pub mod metrics_endpoint;
pub mod plots;
pub mod probe;
pub mod router;
pub mod shipped;
pub mod summary;
pub mod sweep;
pub mod tables;
pub mod train;
pub mod trial;
pub mod tune;
