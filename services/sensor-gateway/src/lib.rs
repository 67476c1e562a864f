//! The sensor gateway: reads the ward's IoT sensors through a
//! [`SensorDriver`], validates every reading, enforces a per-sensor rate
//! limit, stamps and publishes each on `iot/<kind>/<sensor>` (SPEC §1, §7).

use std::collections::HashMap;

use ward_proto::{DecodeError, Id, IotReading, Keys, Message, RejectReason};
use ward_runtime::{Counter, Outbox, Rejections, Task, TaskId};

pub const SERVICE: &str = "sensor-gateway";

/// Where readings come from: hardware in a hospital, the simulator here.
pub trait SensorDriver: Send {
    /// Bus keys the driver reads (the simulator's truth frames, say).
    fn subscriptions(&self) -> Vec<String>;
    /// Turns one bus message into readings.
    fn on_message(
        &mut self,
        key: &str,
        payload: &[u8],
        out: &mut Vec<IotReading>,
    ) -> Result<(), DecodeError>;
}

#[derive(Debug, Clone)]
pub struct GatewayConfig {
    pub site: Id,
    pub instance: Id,
    /// Shortest interval between two readings of one sensor, s; faster ones are dropped and counted.
    pub min_interval_s: f64,
}

pub struct SensorGateway<D: SensorDriver> {
    id: TaskId,
    keys: Keys,
    cfg: GatewayConfig,
    driver: D,
    last_sent: HashMap<Id, f64>,
    buf: Vec<IotReading>,
    pub rejections: Rejections,
    pub published: Counter,
    pub rate_limited: Counter,
}

impl<D: SensorDriver> SensorGateway<D> {
    pub fn new(cfg: GatewayConfig, driver: D) -> Result<Self, ward_proto::IdError> {
        Ok(SensorGateway {
            id: TaskId {
                service: Id::new(SERVICE)?,
                instance: cfg.instance.clone(),
            },
            keys: Keys::new(cfg.site.clone()),
            cfg,
            driver,
            last_sent: HashMap::new(),
            buf: Vec::new(),
            rejections: Rejections::default(),
            published: Counter::default(),
            rate_limited: Counter::default(),
        })
    }
}

impl<D: SensorDriver> Task for SensorGateway<D> {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        self.driver.subscriptions()
    }

    fn on_message(&mut self, key: &str, payload: &[u8], out: &mut Outbox) {
        self.buf.clear();
        if let Err(e) = self.driver.on_message(key, payload, &mut self.buf) {
            self.rejections.reject(SERVICE, key, &e);
            return;
        }
        for r in self.buf.drain(..) {
            let sensor_key = self.keys.iot(r.kind(), &r.sensor);
            // A driver is hardware-facing: its readings are checked like any input.
            if let Err(source) = r.validate() {
                let e = DecodeError::Invalid {
                    kind: IotReading::KIND,
                    source,
                };
                self.rejections.reject(SERVICE, &sensor_key, &e);
                continue;
            }
            let t = r.measured_at_s;
            if let Some(last) = self.last_sent.get(&r.sensor) {
                if t - last < self.cfg.min_interval_s - 1e-9 {
                    self.rate_limited.inc();
                    continue;
                }
                if t < *last {
                    self.rejections.reject_reason(
                        SERVICE,
                        &sensor_key,
                        RejectReason::Sequence,
                        "reading older than the last one",
                    );
                    continue;
                }
            }
            self.last_sent.insert(r.sensor.clone(), t);
            out.publish(&sensor_key, t, &r);
            self.published.inc();
        }
    }
}
