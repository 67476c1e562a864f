//! What the dashboard's view takes from the bus besides its own robot's
//! telemetry and acks: IoT readings, the simulator's truth, the learner's
//! policies and rollout steps, and the rest of the fleet's telemetry.

use std::time::Instant;

use ward_proto::{
    decode, IotReading, Keys, PolicyUpdate, RejectReason, RolloutStep, Telemetry, Truth,
};

use super::{TeleopGateway, SERVICE};
use crate::state::{unix_now_s, PolicyPoint, SensorView, TruthView, POLICY_HISTORY};

/// A robot's telemetry key, straight or through the emulated downlink.
pub(super) fn is_telemetry(key: &str) -> bool {
    matches!(
        Keys::parse(&Keys::strip_netem(key)).map(|p| p.kind),
        Ok(ward_proto::KeyKind::RobotTelemetry { .. })
    )
}

impl TeleopGateway {
    /// Another robot's telemetry, for the dashboard's fleet view.
    pub(super) fn on_fleet_telemetry(&mut self, tel: &Telemetry) {
        let Some(l) = &self.link else { return };
        let now = Instant::now();
        let mut v = l.shared.view();
        let downlink_delay_s = v.clock.now_s(now).map(|n| n - tel.t_s);
        v.fleet.observe(tel, now, downlink_delay_s);
    }

    /// A message for the dashboard's view alone (IoT, truth, policy, rollout).
    pub(super) fn on_view_message(&mut self, key: &str, payload: &[u8]) {
        let Some(l) = &self.link else { return };
        let now = Instant::now();
        match Keys::parse(key).map(|p| p.kind) {
            Ok(ward_proto::KeyKind::Iot { .. }) => match decode::<IotReading>(key, payload) {
                Ok(env) => {
                    let mut v = l.shared.view();
                    v.counts.sensor_readings += 1;
                    // Sensor ids come from the bus: the view keeps at most MAX_SENSORS.
                    let id = env.body.sensor.to_string();
                    if v.sensors.len() >= crate::state::MAX_SENSORS && !v.sensors.contains_key(&id)
                    {
                        v.counts.sensors_ignored += 1;
                        return;
                    }
                    v.sensors.insert(
                        env.body.sensor.to_string(),
                        SensorView {
                            reading: env.body,
                            received: now,
                        },
                    );
                }
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            },
            Ok(ward_proto::KeyKind::SimTruth) => match decode::<Truth>(key, payload) {
                Ok(env) => {
                    let t = env.body;
                    let mut v = l.shared.view();
                    v.clock.observe(t.t_s, now);
                    let robot = t.robots.iter().find(|r| r.robot == self.cfg.robot).cloned();
                    // The prediction for the truth's time, against the truth.
                    if let (Some(p), Some(r)) = (
                        self.display.as_ref().and_then(|d| d.predict(t.t_s)),
                        robot.as_ref(),
                    ) {
                        v.prediction_error_m =
                            Some((p.pose.x_m - r.pose.x_m).hypot(p.pose.y_m - r.pose.y_m));
                    }
                    v.truth = Some(TruthView {
                        t_s: t.t_s,
                        people: t.people,
                        robot,
                    });
                }
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            },
            Ok(ward_proto::KeyKind::LearnerPolicy) => match decode::<PolicyUpdate>(key, payload) {
                Ok(env) => {
                    let mut v = l.shared.view();
                    v.counts.policies += 1;
                    v.policy.push_back(PolicyPoint {
                        version: env.body.version,
                        received_unix_s: unix_now_s(),
                        stats: env.body.stats,
                    });
                    while v.policy.len() > POLICY_HISTORY {
                        v.policy.pop_front();
                    }
                }
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            },
            Ok(ward_proto::KeyKind::LearnerRollout) => match decode::<RolloutStep>(key, payload) {
                Ok(env) => {
                    l.shared
                        .audit
                        .record(crate::rollout::audit_event(&env.body, unix_now_s()));
                    l.shared.view().rollout.apply(env.body);
                }
                Err(e) => self.rejections.reject(SERVICE, key, &e),
            },
            _ => self.rejections.reject_reason(
                SERVICE,
                key,
                RejectReason::KeyMismatch,
                "unexpected key",
            ),
        }
    }
}
