//! [`Lockstep`]: runs a task in lockstep with the others of a simulation, so
//! that a run over a real bus gives exactly the in-process one, tick for
//! tick. Tasks know nothing of it: each is written as a plain real-time task,
//! and the composition root wraps it with its part of the handshake
//! ([`LockstepSpec`]); without one the adapter passes everything through.
//!
//! - A tick `k` opens at `k · tick_s`. A **clocked** task's tick opens with a
//!   message on its clock key (its envelope stamp names the tick); a
//!   **timed** task's timer is replaced by the ticks: `on_timer(k · tick_s)`.
//! - Either waits until its upstreams' watermarks reach `k - lag`: their
//!   data for that tick is in by then, since a lockstep run carries each
//!   publisher's messages in one FIFO lane and a watermark never overtakes
//!   what it covers.
//! - Inputs are either handed over as they come, or held until the tick
//!   opens and handed over in key order (the order across publishers is not
//!   deterministic over a real bus; within a key it is kept), before or after
//!   the tick itself; all of them, or only those under one key prefix.
//! - Once a tick is handled the task's own watermark goes out, after what it
//!   published for the tick.
//! - Nothing runs on wall time: the task's own timer is never called.

use std::collections::{BTreeMap, VecDeque};

use ward_proto::{decode, Keys, Watermark};

use crate::{Counter, Outbox, Task, TaskId};

/// What opens a tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Clock {
    /// A message on this key (the tick its envelope is stamped at).
    Key(String),
    /// The task's timer: `on_timer` runs at each tick, the first at tick `lag`.
    Ticks,
}

/// When held inputs reach the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inputs {
    /// As they arrive, not held.
    AsTheyCome,
    /// Held, then handed over before the tick (a control step sees its inputs).
    BeforeTheTick,
    /// Held, then handed over after the tick (a network stamps them with it).
    AfterTheTick,
}

/// A task's part of the lockstep handshake.
#[derive(Debug, Clone)]
pub struct LockstepSpec {
    pub clock: Clock,
    /// Watermarks awaited: tick `k` opens once each has marked `k - lag`.
    pub upstreams: Vec<TaskId>,
    pub lag: u64,
    pub inputs: Inputs,
    /// Hold only the inputs whose key starts with this; the others come as
    /// they arrive (none: `inputs` holds every input).
    pub hold_only: Option<String>,
    /// Publish this task's watermark once it handled a tick.
    pub mark: bool,
    /// The control tick, s.
    pub tick_s: f64,
}

/// Most inputs held while a tick waits (a run whose upstreams went silent
/// must not grow without bound); beyond, the oldest is dropped and counted.
pub const MAX_HELD: usize = 1 << 16;

struct State {
    spec: LockstepSpec,
    keys: Keys,
    /// The watermark key of each upstream, and the tick it marked last.
    marks: BTreeMap<String, Option<u64>>,
    /// Clock messages whose tick waits for the upstreams: (tick, key, payload).
    clocks: VecDeque<(u64, String, Vec<u8>)>,
    /// Timed: the next tick to run.
    next_tick: u64,
    held: Vec<(String, Vec<u8>)>,
    dropped: Counter,
}

pub struct Lockstep<T: Task> {
    inner: T,
    state: Option<State>,
}

impl<T: Task> Lockstep<T> {
    /// `inner` stepping as `spec` says, on `site`'s watermark keys; none:
    /// real time, everything passed through.
    pub fn new(inner: T, site: &ward_proto::Id, spec: Option<LockstepSpec>) -> Self {
        let state = spec.map(|spec| {
            let keys = Keys::new(site.clone());
            let marks = spec
                .upstreams
                .iter()
                .map(|u| (keys.sync(&u.service, &u.instance), None))
                .collect();
            State {
                next_tick: spec.lag,
                spec,
                keys,
                marks,
                clocks: VecDeque::new(),
                held: Vec::new(),
                dropped: Counter::default(),
            }
        });
        Lockstep { inner, state }
    }

    /// A real-time task, passed through.
    pub fn real_time(inner: T) -> Self {
        Lockstep { inner, state: None }
    }

    pub fn is_lockstep(&self) -> bool {
        self.state.is_some()
    }

    pub fn into_inner(self) -> T {
        self.inner
    }

    /// Inputs dropped because too many were held.
    pub fn dropped(&self) -> u64 {
        self.state.as_ref().map_or(0, |s| s.dropped.get())
    }

    /// Runs every tick whose upstreams have marked it.
    fn advance(&mut self, out: &mut Outbox) {
        let Some(st) = self.state.as_mut() else {
            return;
        };
        // A timed task without upstreams would tick without end.
        if st.spec.clock == Clock::Ticks && st.marks.is_empty() {
            return;
        }
        loop {
            let tick = match &st.spec.clock {
                Clock::Key(_) => match st.clocks.front() {
                    Some((k, _, _)) => *k,
                    None => return,
                },
                Clock::Ticks => st.next_tick,
            };
            let ready = match tick.checked_sub(st.spec.lag) {
                None => true,
                Some(due) => st.marks.values().all(|m| m.is_some_and(|m| m >= due)),
            };
            if !ready {
                return;
            }
            let mut held = std::mem::take(&mut st.held);
            // Stable: within a key, arrival order.
            held.sort_by(|a, b| a.0.cmp(&b.0));
            let inputs = st.spec.inputs;
            if inputs == Inputs::BeforeTheTick {
                for (k, p) in &held {
                    self.inner.on_message(k, p, out);
                }
            }
            let t_s = tick as f64 * st.spec.tick_s;
            match st.clocks.pop_front() {
                Some((_, k, p)) => self.inner.on_message(&k, &p, out),
                None => {
                    st.next_tick += 1;
                    self.inner.on_timer(t_s, out);
                }
            }
            if inputs == Inputs::AfterTheTick {
                for (k, p) in &held {
                    self.inner.on_message(k, p, out);
                }
            }
            if st.spec.mark {
                let id = self.inner.id();
                out.publish(
                    &st.keys.sync(&id.service, &id.instance),
                    t_s,
                    &Watermark {
                        service: id.service.clone(),
                        instance: id.instance.clone(),
                        tick,
                    },
                );
            }
            if self.inner.finished() {
                return;
            }
        }
    }
}

/// Reads through to the task (its counters, traces, handles).
impl<T: Task> std::ops::Deref for Lockstep<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.inner
    }
}

impl<T: Task> std::ops::DerefMut for Lockstep<T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.inner
    }
}

impl<T: Task> Task for Lockstep<T> {
    fn id(&self) -> &TaskId {
        self.inner.id()
    }

    fn subscriptions(&self) -> Vec<String> {
        let mut s = self.inner.subscriptions();
        if let Some(st) = &self.state {
            if let Clock::Key(k) = &st.spec.clock {
                if !s.contains(k) {
                    s.push(k.clone());
                }
            }
            s.extend(st.marks.keys().cloned());
        }
        s
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        let Some(st) = self.state.as_mut() else {
            return self.inner.on_message(key, payload, out);
        };
        if let Some(mark) = st.marks.get_mut(key) {
            // A malformed watermark opens nothing (and is no input of the task's).
            if let Ok(env) = decode::<Watermark>(key, payload) {
                *mark = Some(mark.map_or(env.body.tick, |m| m.max(env.body.tick)));
            }
            return self.advance(out);
        }
        if st.spec.clock == Clock::Key(key.to_string()) {
            match ward_proto::peek_stamp(payload) {
                Some(t) if t.is_finite() && t >= 0.0 => {
                    let tick = (t / st.spec.tick_s).round() as u64;
                    st.clocks
                        .push_back((tick, key.to_string(), payload.to_vec()));
                    return self.advance(out);
                }
                // No tick to read: the task judges it (and refuses it).
                _ => return self.inner.on_message(key, payload, out),
            }
        }
        let passes = st.spec.inputs == Inputs::AsTheyCome
            || st
                .spec
                .hold_only
                .as_ref()
                .is_some_and(|p| !key.starts_with(p.as_str()));
        if passes {
            return self.inner.on_message(key, payload, out);
        }
        if st.held.len() >= MAX_HELD {
            st.held.remove(0);
            st.dropped.inc();
            tracing::warn!(key, "lockstep: too many inputs held; oldest dropped");
        }
        st.held.push((key.to_string(), payload.to_vec()));
    }

    fn on_timer(&mut self, now_s: f64, out: &mut Outbox) {
        if self.state.is_none() {
            self.inner.on_timer(now_s, out);
        }
    }

    fn timer_period_s(&self) -> Option<f64> {
        match self.state {
            None => self.inner.timer_period_s(),
            Some(_) => None,
        }
    }

    fn wake(&self) -> Option<std::sync::Arc<tokio::sync::Notify>> {
        self.inner.wake()
    }

    fn on_wake(&mut self, out: &mut Outbox) {
        self.inner.on_wake(out);
    }

    fn on_start(&mut self, out: &mut Outbox) {
        self.inner.on_start(out);
        // A timed task with nothing to wait for runs its first tick now.
        self.advance(out);
    }

    fn finished(&self) -> bool {
        self.inner.finished()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::{Id, OperatorCommand};

    fn site() -> Id {
        Id::new("gh1").expect("id")
    }

    /// Records what reaches it, in order, as `key@tick` or `timer@t`.
    struct Probe {
        id: TaskId,
        seen: Vec<String>,
    }

    impl Task for Probe {
        fn id(&self) -> &TaskId {
            &self.id
        }
        fn subscriptions(&self) -> Vec<String> {
            vec!["in/a".into(), "in/b".into()]
        }
        fn on_message(&mut self, key: &str, payload: &[u8], _out: &mut Outbox) {
            let t = ward_proto::peek_stamp(payload).unwrap_or(-1.0);
            self.seen.push(format!("{key}@{t}"));
        }
        fn on_timer(&mut self, now_s: f64, _out: &mut Outbox) {
            self.seen.push(format!("timer@{now_s}"));
        }
        fn timer_period_s(&self) -> Option<f64> {
            Some(0.1)
        }
    }

    fn probe() -> Probe {
        Probe {
            id: TaskId::new("probe", "p").expect("id"),
            seen: Vec::new(),
        }
    }

    fn msg(stamp_s: f64) -> Vec<u8> {
        ward_proto::encode(
            "x/y",
            0,
            stamp_s,
            &OperatorCommand {
                robot: Id::new("r1").expect("id"),
                operator: "script".into(),
                issued_at_s: stamp_s,
                action: ward_proto::Action::Stop,
                seal: None,
            },
        )
    }

    fn mark(of: &TaskId, tick: u64) -> (String, Vec<u8>) {
        let key = Keys::new(site()).sync(&of.service, &of.instance);
        let w = Watermark {
            service: of.service.clone(),
            instance: of.instance.clone(),
            tick,
        };
        (key, ward_proto::encode("x/y", tick, 0.0, &w))
    }

    fn marks_out(out: &mut Outbox) -> Vec<u64> {
        out.drain()
            .filter_map(|o| decode::<Watermark>(&o.key, &o.payload).ok())
            .map(|e| e.body.tick)
            .collect()
    }

    #[test]
    fn a_clocked_task_sees_its_inputs_before_its_tick_and_marks_it_after() {
        let up = TaskId::new("sensor-gateway", "main").expect("id");
        let spec = LockstepSpec {
            clock: Clock::Key("in/b".into()),
            upstreams: vec![up.clone()],
            lag: 0,
            inputs: Inputs::BeforeTheTick,
            hold_only: None,
            mark: true,
            tick_s: 0.1,
        };
        let mut l = Lockstep::new(probe(), &site(), Some(spec));
        assert_eq!(l.timer_period_s(), None, "nothing on wall time");
        let mut out = Outbox::new(l.id());
        l.on_message("in/b", &msg(0.3), &mut out);
        l.on_message("in/a", &msg(0.25), &mut out);
        assert!(l.seen.is_empty(), "tick 3 waits for the upstream");
        let (k, p) = mark(&up, 2);
        l.on_message(&k, &p, &mut out);
        assert!(l.seen.is_empty() && marks_out(&mut out).is_empty());
        let (k, p) = mark(&up, 3);
        l.on_message(&k, &p, &mut out);
        assert_eq!(l.seen, ["in/a@0.25", "in/b@0.3"]);
        assert_eq!(marks_out(&mut out), [3]);
    }

    #[test]
    fn a_timed_task_runs_a_tick_per_upstream_mark_and_hands_inputs_after_it() {
        let up = TaskId::new("robot-agent", "r1").expect("id");
        let spec = LockstepSpec {
            clock: Clock::Ticks,
            upstreams: vec![up.clone()],
            lag: 1,
            inputs: Inputs::AfterTheTick,
            hold_only: Some("in/".into()),
            mark: false,
            tick_s: 0.5,
        };
        let mut l = Lockstep::new(probe(), &site(), Some(spec));
        let mut out = Outbox::new(l.id());
        l.on_start(&mut out);
        l.on_message("in/b", &msg(0.0), &mut out);
        l.on_message("in/a", &msg(0.0), &mut out);
        assert!(l.seen.is_empty(), "tick 1 waits for the upstream's tick 0");
        let (k, p) = mark(&up, 0);
        l.on_message(&k, &p, &mut out);
        assert_eq!(
            l.seen,
            ["timer@0.5", "in/a@0", "in/b@0"],
            "key order after the tick"
        );
        let (k, p) = mark(&up, 2);
        l.on_message(&k, &p, &mut out);
        assert_eq!(
            l.seen[3..],
            ["timer@1", "timer@1.5"],
            "one tick per marked tick"
        );
        l.on_message("other", &msg(2.0), &mut out);
        assert_eq!(l.seen[5..], ["other@2"], "outside `hold_only`: as it comes");
        assert!(out.is_empty(), "no watermark asked for");
    }

    #[test]
    fn real_time_passes_everything_through() {
        let mut l = Lockstep::real_time(probe());
        let mut out = Outbox::new(l.id());
        assert_eq!(l.timer_period_s(), Some(0.1));
        l.on_message("in/a", &msg(1.0), &mut out);
        l.on_timer(2.0, &mut out);
        assert_eq!(l.seen, ["in/a@1", "timer@2"]);
        assert!(!l.is_lockstep());
    }
}
