//! The task model: a service is a plain struct that reacts to messages (and,
//! in real-time runs, to a timer) by publishing messages into an [`Outbox`].
//! Runners move bytes between tasks; tasks decode and validate themselves
//! through `ward_proto::decode`, so both runners exercise the same checks.

use std::collections::HashMap;

use ward_proto::{encode, Id, Message};

use crate::qos::Qos;

/// `(service, instance)`, e.g. `(robot-agent, r1)`; names liveliness and sync keys.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct TaskId {
    pub service: Id,
    pub instance: Id,
}

impl TaskId {
    pub fn new(service: &str, instance: &str) -> Result<Self, ward_proto::IdError> {
        Ok(TaskId {
            service: Id::new(service)?,
            instance: Id::new(instance)?,
        })
    }
    /// The envelope `src` of this task's messages.
    pub fn src(&self) -> String {
        format!("{}/{}", self.service, self.instance)
    }
}

/// One message on its way out.
#[derive(Debug, Clone)]
pub struct Outgoing {
    pub key: String,
    pub payload: Vec<u8>,
    pub qos: Qos,
}

/// Where a task puts what it publishes; numbers envelopes per key.
#[derive(Debug)]
pub struct Outbox {
    src: String,
    seqs: HashMap<String, u64>,
    queue: Vec<Outgoing>,
}

impl Outbox {
    pub fn new(id: &TaskId) -> Self {
        Outbox {
            src: id.src(),
            seqs: HashMap::new(),
            queue: Vec::new(),
        }
    }

    /// Encodes `body` in an envelope stamped `stamp_s` with the next sequence number for `key`.
    pub fn publish<T: Message>(&mut self, key: &str, stamp_s: f64, body: &T) {
        self.publish_numbered(key, stamp_s, body);
    }

    /// Like [`Outbox::publish`], returning the envelope's sequence number (a
    /// receiver's acknowledgement names it, e.g. for the audit trail).
    pub fn publish_numbered<T: Message>(&mut self, key: &str, stamp_s: f64, body: &T) -> u64 {
        let seq = match self.seqs.get_mut(key) {
            Some(s) => {
                *s += 1;
                *s
            }
            None => {
                self.seqs.insert(key.to_string(), 0);
                0
            }
        };
        let payload = encode(&self.src, seq, stamp_s, body);
        self.queue.push(Outgoing {
            qos: Qos::for_key(key),
            key: key.to_string(),
            payload,
        });
        seq
    }

    /// Publishes bytes as they are (the network emulator forwards, it does not re-sign).
    pub fn forward(&mut self, key: String, payload: Vec<u8>) {
        self.queue.push(Outgoing {
            qos: Qos::for_key(&key),
            key,
            payload,
        });
    }

    pub fn drain(&mut self) -> std::vec::Drain<'_, Outgoing> {
        self.queue.drain(..)
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }
}

/// A service's logic, free of transport.
pub trait Task: Send {
    fn id(&self) -> &TaskId;

    /// Key expressions this task wants delivered to `on_message`.
    fn subscriptions(&self) -> Vec<String>;

    /// Called in arrival order for every message on a subscribed key.
    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox);

    /// Real-time runners call this every `timer_period_s`; `now_s` is wall
    /// time since the runner started.
    fn on_timer(&mut self, _now_s: f64, _out: &mut Outbox) {}

    fn timer_period_s(&self) -> Option<f64> {
        None
    }

    /// Work handed to the task from outside the bus (e.g. an HTTP API): the
    /// Zenoh runner calls [`Task::on_wake`] whenever this is notified.
    fn wake(&self) -> Option<std::sync::Arc<tokio::sync::Notify>> {
        None
    }

    fn on_wake(&mut self, _out: &mut Outbox) {}

    /// Called once before the first message (e.g. to publish a first frame).
    fn on_start(&mut self, _out: &mut Outbox) {}

    /// A task that has nothing more to do (e.g. a simulation at its end).
    fn finished(&self) -> bool {
        false
    }
}
