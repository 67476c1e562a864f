//! The in-process runner: every task in one thread, messages delivered in
//! publication order through a FIFO queue, routed by Zenoh's own key
//! expression matching. Deterministic, and fast enough to evaluate 15
//! half-hour trials in seconds.

use std::collections::{HashMap, VecDeque};

use zenoh::key_expr::OwnedKeyExpr;

use crate::task::{Outbox, Task};

struct Slot {
    task: Box<dyn Task>,
    outbox: Outbox,
    subs: Vec<OwnedKeyExpr>,
}

/// A bus plus the tasks on it.
pub struct InProc {
    slots: Vec<Slot>,
    queue: VecDeque<(String, std::rc::Rc<[u8]>)>,
    routes: HashMap<String, Vec<usize>>,
    /// Messages published on keys nobody subscribes to (dropped, as Zenoh would).
    pub unrouted: u64,
    pub delivered: u64,
}

impl Default for InProc {
    fn default() -> Self {
        Self::new()
    }
}

impl InProc {
    pub fn new() -> Self {
        InProc {
            slots: Vec::new(),
            queue: VecDeque::new(),
            routes: HashMap::new(),
            unrouted: 0,
            delivered: 0,
        }
    }

    /// Adds a task. Panics on an invalid subscription, which is a programming error.
    pub fn add(&mut self, task: Box<dyn Task>) {
        let subs = task
            .subscriptions()
            .into_iter()
            .map(|s| {
                OwnedKeyExpr::autocanonize(s).expect("task subscribes to a valid key expression")
            })
            .collect();
        let outbox = Outbox::new(task.id());
        self.slots.push(Slot { task, outbox, subs });
        self.routes.clear();
    }

    /// Puts a message on the bus from outside any task.
    pub fn inject(&mut self, key: &str, payload: Vec<u8>) {
        self.queue.push_back((key.to_string(), payload.into()));
    }

    /// Calls every task's `on_start`.
    pub fn start(&mut self) {
        for i in 0..self.slots.len() {
            let slot = &mut self.slots[i];
            slot.task.on_start(&mut slot.outbox);
            self.collect(i);
        }
    }

    fn collect(&mut self, i: usize) {
        let out: Vec<_> = self.slots[i].outbox.drain().collect();
        for o in out {
            self.queue.push_back((o.key, o.payload.into()));
        }
    }

    fn route(&mut self, key: &str) -> Vec<usize> {
        if let Some(r) = self.routes.get(key) {
            return r.clone();
        }
        let r: Vec<usize> = match OwnedKeyExpr::autocanonize(key.to_string()) {
            Ok(ke) => self
                .slots
                .iter()
                .enumerate()
                .filter(|(_, s)| s.subs.iter().any(|sub| sub.intersects(&ke)))
                .map(|(i, _)| i)
                .collect(),
            Err(_) => Vec::new(),
        };
        self.routes.insert(key.to_string(), r.clone());
        r
    }

    /// Delivers one queued message; false when the queue is empty.
    pub fn step(&mut self) -> bool {
        let Some((key, payload)) = self.queue.pop_front() else {
            return false;
        };
        let targets = self.route(&key);
        if targets.is_empty() {
            self.unrouted += 1;
        }
        for i in targets {
            let slot = &mut self.slots[i];
            slot.task.on_message(&key, &payload, &mut slot.outbox);
            self.delivered += 1;
            self.collect(i);
        }
        true
    }

    /// Delivers until the queue is empty or `done()` holds; returns messages delivered.
    pub fn run_until(&mut self, mut done: impl FnMut() -> bool) -> u64 {
        let start = self.delivered;
        while !done() && self.step() {}
        self.delivered - start
    }

    /// True when any task says it is finished.
    pub fn any_finished(&self) -> bool {
        self.slots.iter().any(|s| s.task.finished())
    }

    /// Runs until a task finishes or nothing is left to deliver.
    pub fn run(&mut self) -> u64 {
        let start = self.delivered;
        while !self.any_finished() && self.step() {}
        self.delivered - start
    }
}
