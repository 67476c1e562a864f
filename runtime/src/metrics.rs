//! The process's Prometheus metrics: one registry for every service the
//! process runs, served as Prometheus text (format 0.0.4) for hospital IT's
//! scraper. Names follow Prometheus's conventions (base units, `_total` on
//! counters); labels stay few and bounded (the service, the robot, the kind
//! of key, the reason, the route), never a key or a person.
//!
//! What records where: the task runner counts every message by service and
//! key kind, times every handler and counts what an inbox turns away;
//! [`crate::Rejections`] counts every rejection by service, key kind and
//! reason; the robot agent times its control step, counts missed deadlines
//! and sets its gauges; the learner counts its transitions and updates; the
//! dashboard counts and times its HTTP requests.

use std::sync::LazyLock;
use std::time::Duration;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::{Registry, Unit};
use std::sync::atomic::AtomicU64;

/// The `Content-Type` of what [`encode`] returns.
pub const CONTENT_TYPE: &str = prometheus_client::encoding::prometheus_text::CONTENT_TYPE;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ServiceLabel {
    pub service: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct KindLabels {
    pub service: String,
    pub key_kind: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RejectLabels {
    pub service: String,
    pub key_kind: &'static str,
    pub reason: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RobotLabel {
    pub robot: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct HttpLabels {
    pub method: String,
    /// The route as declared (`/api/v1/cmd/speed`), not the path asked for.
    pub route: String,
    pub status: u16,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RouteLabel {
    pub route: String,
}

type FloatGauge = Gauge<f64, AtomicU64>;

fn seconds_histogram() -> Histogram {
    // 50 µs … ~1.6 s: a control step, a handler and an HTTP request all fall inside.
    Histogram::new(exponential_buckets(50e-6, 2.0, 16))
}

/// Every family the process reports.
pub struct Metrics {
    registry: Registry,
    pub messages: Family<KindLabels, Counter>,
    pub rejections: Family<RejectLabels, Counter>,
    pub inbox_dropped: Family<ServiceLabel, Counter>,
    pub inbox_superseded: Family<ServiceLabel, Counter>,
    pub handler_seconds: Family<ServiceLabel, Histogram, fn() -> Histogram>,
    pub control_step_seconds: Family<RobotLabel, Histogram, fn() -> Histogram>,
    pub deadline_misses: Family<RobotLabel, Counter>,
    pub uplink_delay_seconds: Family<RobotLabel, FloatGauge>,
    pub policy_version: Family<RobotLabel, Gauge>,
    pub experience_backlog: Family<RobotLabel, Gauge>,
    /// The learner's transitions taken in and DDPG updates made (one learner per process).
    pub learner_transitions: Counter,
    pub learner_updates: Counter,
    pub http_requests: Family<HttpLabels, Counter>,
    pub http_seconds: Family<RouteLabel, Histogram, fn() -> Histogram>,
}

impl Metrics {
    fn new() -> Self {
        let mut registry = Registry::default();
        let m = Metrics {
            messages: Family::default(),
            rejections: Family::default(),
            inbox_dropped: Family::default(),
            inbox_superseded: Family::default(),
            handler_seconds: Family::new_with_constructor(seconds_histogram),
            control_step_seconds: Family::new_with_constructor(seconds_histogram),
            deadline_misses: Family::default(),
            uplink_delay_seconds: Family::default(),
            policy_version: Family::default(),
            experience_backlog: Family::default(),
            learner_transitions: Counter::default(),
            learner_updates: Counter::default(),
            http_requests: Family::default(),
            http_seconds: Family::new_with_constructor(seconds_histogram),
            registry: Registry::default(),
        };
        let r = &mut registry;
        r.register(
            "ward_messages_received",
            "Bus messages a service took from its inbox, by kind of key",
            m.messages.clone(),
        );
        r.register(
            "ward_messages_rejected",
            "Bus messages a service refused (bad, stale, oversized, unauthorized), by kind of key and reason",
            m.rejections.clone(),
        );
        r.register(
            "ward_inbox_dropped",
            "Messages a full inbox lane turned away",
            m.inbox_dropped.clone(),
        );
        r.register(
            "ward_inbox_superseded",
            "Telemetry-like messages replaced by a newer one of the same key before they were taken (by design)",
            m.inbox_superseded.clone(),
        );
        r.register_with_unit(
            "ward_handler_duration",
            "Time a service spent on one message or timer, publishing included",
            Unit::Seconds,
            m.handler_seconds.clone(),
        );
        r.register_with_unit(
            "ward_control_step_duration",
            "Time the robot agent took from the body's state to its actuation, one control tick",
            Unit::Seconds,
            m.control_step_seconds.clone(),
        );
        r.register(
            "ward_control_deadline_misses",
            "Control ticks that took longer than the control period",
            m.deadline_misses.clone(),
        );
        r.register_with_unit(
            "ward_uplink_delay",
            "How late the robot's newest operator command was at the first control tick after it arrived",
            Unit::Seconds,
            m.uplink_delay_seconds.clone(),
        );
        r.register(
            "ward_policy_version",
            "Version of the learned policy the robot drives with (0: none)",
            m.policy_version.clone(),
        );
        r.register(
            "ward_experience_backlog",
            "Experience batches the robot has sent and the learner not yet acknowledged",
            m.experience_backlog.clone(),
        );
        r.register(
            "ward_learner_transitions",
            "Transitions the learner took into its replay (joined with the operator's commands)",
            m.learner_transitions.clone(),
        );
        r.register(
            "ward_learner_updates",
            "DDPG updates the learner made",
            m.learner_updates.clone(),
        );
        r.register(
            "ward_http_requests",
            "Dashboard HTTP requests, by method, route and status",
            m.http_requests.clone(),
        );
        r.register_with_unit(
            "ward_http_request_duration",
            "Dashboard HTTP request handling time, by route",
            Unit::Seconds,
            m.http_seconds.clone(),
        );
        Metrics { registry, ..m }
    }

    /// `robot`'s own series, looked up once: the control tick then touches
    /// only atomics. Created now, so a robot that never misses reports 0.
    pub fn robot(&self, robot: &str) -> RobotMetrics {
        let l = RobotLabel {
            robot: robot.to_string(),
        };
        RobotMetrics {
            step_seconds: self.control_step_seconds.get_or_create_owned(&l),
            deadline_misses: self.deadline_misses.get_or_create_owned(&l),
            uplink_delay_seconds: self.uplink_delay_seconds.get_or_create_owned(&l),
            policy_version: self.policy_version.get_or_create_owned(&l),
            experience_backlog: self.experience_backlog.get_or_create_owned(&l),
        }
    }
}

/// One robot's series in the process's metrics.
#[derive(Clone)]
pub struct RobotMetrics {
    step_seconds: Histogram,
    deadline_misses: Counter,
    pub uplink_delay_seconds: FloatGauge,
    pub policy_version: Gauge,
    pub experience_backlog: Gauge,
}

impl RobotMetrics {
    /// Times one control tick against its `period`.
    pub fn control_step(&self, took: Duration, period: Duration) {
        self.step_seconds.observe(took.as_secs_f64());
        if took > period {
            self.deadline_misses.inc();
        }
    }
}

static METRICS: LazyLock<Metrics> = LazyLock::new(Metrics::new);

/// The process's metrics.
pub fn global() -> &'static Metrics {
    &METRICS
}

/// Everything the process reports, as Prometheus text.
pub fn encode() -> String {
    let mut s = String::new();
    // Writing into a String cannot fail; an encoder error would be a bug in it.
    if let Err(e) = prometheus_client::encoding::prometheus_text::encode(&mut s, &METRICS.registry)
    {
        tracing::error!("metrics: encoding failed: {e}");
    }
    s
}

/// A short, bounded name for the kind of `key` (a label value).
pub fn key_kind(key: &str) -> &'static str {
    ward_proto::Keys::parse(key).map_or("unknown", |p| p.kind.name())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_histograms_and_gauges_come_out_as_prometheus_text() {
        let m = global();
        m.messages
            .get_or_create(&KindLabels {
                service: "test-service".into(),
                key_kind: "robot_cmd",
            })
            .inc();
        let r = m.robot("test-robot");
        r.control_step(Duration::from_millis(150), Duration::from_millis(100));
        r.uplink_delay_seconds.set(0.5);
        let text = encode();
        assert!(
            text.contains("# TYPE ward_messages_received_total counter"),
            "{text}"
        );
        assert!(
            text.contains(
                "ward_messages_received_total{service=\"test-service\",key_kind=\"robot_cmd\"} 1"
            ),
            "{text}"
        );
        assert!(
            text.contains("# TYPE ward_control_step_duration_seconds histogram"),
            "{text}"
        );
        assert!(
            text.contains("ward_control_deadline_misses_total{robot=\"test-robot\"} 1"),
            "{text}"
        );
        assert!(
            text.contains("ward_uplink_delay_seconds{robot=\"test-robot\"} 0.5"),
            "{text}"
        );
        assert_eq!(key_kind("ward/gh1/robot/r1/cmd"), "robot_cmd");
        assert_eq!(key_kind("not/a/ward/key"), "unknown");
    }
}
