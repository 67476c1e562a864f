//! [`Inbox`]: what a task's subscriptions deliver, in bounded lanes by the
//! kind of key, so that an E-stop or a command never waits behind a flood of
//! IoT readings or telemetry, and no flood grows memory without bound.
//!
//! - **urgent** (E-stops, commands, acks, the body's state, depth frames and
//!   actuation: the control loop's own inputs, which only the robot's node
//!   publishes): taken first, in arrival order;
//! - **latest** (telemetry, ground truth): only the newest sample
//!   per key is kept — an older frame is worthless once a newer one is in;
//! - **data** (everything else: IoT, experience, policies, watermarks): in
//!   arrival order, taken in turn with the latest lane.
//!
//! Each lane has a bound; what a full lane turns away is counted (and logged,
//! the first few and then every 1000th). Lockstep runs keep one FIFO lane:
//! there a watermark must never overtake the data it covers, and the clock
//! waits for every task, so the queue cannot run away.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use tokio::sync::Notify;
use ward_proto::{KeyKind, Keys};

use crate::counters::Counter;

/// Most samples waiting in the urgent lane.
pub const URGENT_CAP: usize = 1024;
/// Most samples waiting in the data lane (and in a lockstep run's one lane).
pub const DATA_CAP: usize = 8192;
/// Most keys with a newest sample waiting in the latest lane.
pub const LATEST_KEYS: usize = 1024;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lane {
    Urgent,
    Latest,
    Data,
}

/// The lane for a sample that arrived on `key`.
pub fn lane_for(key: &str) -> Lane {
    match Keys::parse(key).map(|p| p.kind) {
        Ok(
            KeyKind::RobotEstop { .. }
            | KeyKind::RobotCmd { .. }
            | KeyKind::RobotAck { .. }
            | KeyKind::StationRequest { .. }
            | KeyKind::StationReply { .. }
            | KeyKind::HwState { .. }
            | KeyKind::HwDepth { .. }
            | KeyKind::HwFleet { .. }
            | KeyKind::HwActuation { .. },
        ) => Lane::Urgent,
        Ok(KeyKind::RobotTelemetry { .. } | KeyKind::SimTruth) => Lane::Latest,
        // The emulated link's traffic ranks as what it carries.
        Ok(KeyKind::NetemUp { rest } | KeyKind::NetemDown { rest }) => {
            lane_for(&format!("ward/x/{rest}"))
        }
        _ => Lane::Data,
    }
}

type Sample = (String, Vec<u8>);

#[derive(Default)]
struct Lanes {
    urgent: VecDeque<Sample>,
    data: VecDeque<Sample>,
    /// Keys in the order their newest sample came in, and that sample.
    latest_order: VecDeque<String>,
    latest: HashMap<String, Vec<u8>>,
    /// The data lane goes next when both it and the latest lane hold something.
    data_turn: bool,
}

struct Shared {
    lanes: Mutex<Lanes>,
    ready: Notify,
    lockstep: bool,
    dropped: Counter,
    /// Latest-lane samples replaced by a newer one of the same key (by design, not a loss).
    superseded: Counter,
    /// The same two, in the process's metrics under the task's service.
    exported: Option<Exported>,
}

struct Exported {
    dropped: prometheus_client::metrics::counter::Counter,
    superseded: prometheus_client::metrics::counter::Counter,
}

/// One task's inbox: cloned into each subscription's callback, read by the task's loop.
#[derive(Clone)]
pub struct Inbox(Arc<Shared>);

impl Inbox {
    pub fn new(lockstep: bool) -> Self {
        Self::build(lockstep, None)
    }

    /// An inbox whose drops also count in the process's metrics under `service`.
    pub fn for_service(lockstep: bool, service: &str) -> Self {
        let m = crate::metrics::global();
        let label = crate::metrics::ServiceLabel {
            service: service.to_string(),
        };
        Self::build(
            lockstep,
            Some(Exported {
                dropped: m.inbox_dropped.get_or_create_owned(&label),
                superseded: m.inbox_superseded.get_or_create_owned(&label),
            }),
        )
    }

    fn build(lockstep: bool, exported: Option<Exported>) -> Self {
        Inbox(Arc::new(Shared {
            lanes: Mutex::new(Lanes::default()),
            ready: Notify::new(),
            lockstep,
            dropped: Counter::default(),
            superseded: Counter::default(),
            exported,
        }))
    }

    /// Samples a full lane turned away.
    pub fn dropped(&self) -> &Counter {
        &self.0.dropped
    }

    /// Latest-lane samples replaced before they were taken.
    pub fn superseded(&self) -> &Counter {
        &self.0.superseded
    }

    /// Takes in a sample (from a subscriber's callback: never blocks for long).
    pub fn push(&self, key: String, payload: Vec<u8>) {
        let lane = match self.0.lockstep {
            true => Lane::Data,
            false => lane_for(&key),
        };
        let full = {
            let Ok(mut l) = self.0.lanes.lock() else {
                return;
            };
            match lane {
                Lane::Urgent if l.urgent.len() >= URGENT_CAP => Some(key),
                Lane::Urgent => {
                    l.urgent.push_back((key, payload));
                    None
                }
                Lane::Data if l.data.len() >= DATA_CAP => Some(key),
                Lane::Data => {
                    l.data.push_back((key, payload));
                    None
                }
                Lane::Latest => {
                    if let Some(old) = l.latest.get_mut(&key) {
                        *old = payload;
                        self.0.superseded.inc();
                        if let Some(e) = &self.0.exported {
                            e.superseded.inc();
                        }
                        None
                    } else if l.latest.len() >= LATEST_KEYS {
                        Some(key)
                    } else {
                        l.latest_order.push_back(key.clone());
                        l.latest.insert(key, payload);
                        None
                    }
                }
            }
        };
        match full {
            None => self.0.ready.notify_one(),
            Some(key) => {
                self.0.dropped.inc();
                if let Some(e) = &self.0.exported {
                    e.dropped.inc();
                }
                let n = self.0.dropped.get();
                if n <= 5 || n % 1000 == 0 {
                    tracing::warn!(
                        key,
                        ?lane,
                        dropped_total = n,
                        "inbox lane full: sample dropped"
                    );
                }
            }
        }
    }

    /// The next sample by priority, if any is waiting.
    pub fn try_next(&self) -> Option<Sample> {
        let mut l = self.0.lanes.lock().ok()?;
        if let Some(s) = l.urgent.pop_front() {
            return Some(s);
        }
        let take_data = l.data_turn || l.latest_order.is_empty();
        l.data_turn = !l.data_turn;
        if take_data {
            if let Some(s) = l.data.pop_front() {
                return Some(s);
            }
        }
        while let Some(k) = l.latest_order.pop_front() {
            if let Some(p) = l.latest.remove(&k) {
                return Some((k, p));
            }
        }
        l.data.pop_front()
    }

    /// Waits for the next sample by priority.
    pub async fn next(&self) -> Sample {
        loop {
            if let Some(s) = self.try_next() {
                return s;
            }
            // A push between the check and here leaves a permit: no wake-up is lost.
            self.0.ready.notified().await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ESTOP: &str = "ward/gh1/robot/r1/estop";
    const TEL: &str = "ward/gh1/robot/r1/telemetry";
    const IOT: &str = "ward/gh1/iot/door/d1";

    #[test]
    fn an_estop_overtakes_a_flood_and_the_flood_is_bounded() {
        let inbox = Inbox::new(false);
        for i in 0..(DATA_CAP + 500) {
            inbox.push(IOT.into(), vec![i as u8]);
        }
        for i in 0..50 {
            inbox.push(TEL.into(), vec![i]);
        }
        inbox.push(ESTOP.into(), b"stop".to_vec());
        assert_eq!(inbox.try_next().map(|s| s.0), Some(ESTOP.to_string()));
        assert_eq!(inbox.dropped().get(), 500);
        assert_eq!(inbox.superseded().get(), 49);
        // Telemetry: only the newest frame, taken in turn with the data lane.
        let mut tel = Vec::new();
        let mut n = 0;
        while let Some((k, p)) = inbox.try_next() {
            n += 1;
            if k == TEL {
                tel.push((n, p));
            }
        }
        assert_eq!(tel, vec![(1, vec![49])], "one frame, the newest, early");
        assert_eq!(n, DATA_CAP + 1);
    }

    #[test]
    fn lockstep_keeps_one_fifo_lane() {
        let inbox = Inbox::new(true);
        inbox.push(IOT.into(), vec![1]);
        inbox.push(TEL.into(), vec![2]);
        inbox.push(TEL.into(), vec![3]);
        inbox.push(ESTOP.into(), vec![4]);
        let got: Vec<u8> = std::iter::from_fn(|| inbox.try_next())
            .map(|s| s.1[0])
            .collect();
        assert_eq!(got, vec![1, 2, 3, 4]);
    }

    #[test]
    fn netem_traffic_ranks_as_what_it_carries() {
        assert_eq!(lane_for("ward/gh1/netem/up/robot/r1/estop"), Lane::Urgent);
        assert_eq!(
            lane_for("ward/gh1/netem/down/robot/r1/telemetry"),
            Lane::Latest
        );
        assert_eq!(lane_for("ward/gh1/robot/r1/experience"), Lane::Data);
        assert_eq!(lane_for("not/a/ward/key"), Lane::Data);
    }

    #[tokio::test]
    async fn next_wakes_for_a_sample_pushed_while_waiting() {
        let inbox = Inbox::new(false);
        let i2 = inbox.clone();
        let h = tokio::spawn(async move { i2.next().await });
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        inbox.push(ESTOP.into(), vec![7]);
        let got = tokio::time::timeout(std::time::Duration::from_secs(2), h)
            .await
            .expect("woken")
            .expect("join");
        assert_eq!(got.1, vec![7]);
    }
}
