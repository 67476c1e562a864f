//! Ward's core runtime: the task model every service is written against, and
//! the two ways of running tasks — over real Zenoh sessions ([`zenoh_rt`]) or
//! in one thread with an in-process bus ([`inproc`]) for fast, deterministic
//! evaluation. Tasks never know which one drives them. Beside them: exactly-once
//! numbered streams ([`reliable`]) and sequence accounting ([`seq`]).

pub mod counters;
pub mod inbox;
pub mod inproc;
pub mod lockstep;
pub mod metrics;
pub mod qos;
pub mod reliable;
pub mod seq;
pub mod task;
pub mod zenoh_rt;

pub use counters::{Counter, Rejections};
pub use inbox::Inbox;
pub use inproc::InProc;
pub use lockstep::{Lockstep, LockstepSpec};
pub use qos::Qos;
pub use seq::{SeqEvent, SeqTracker};
pub use task::{Outbox, Outgoing, Task, TaskId};
pub use zenoh_rt::{open_session, run_task, RunOptions, ZenohConfig};
