//! What the dashboard is sent: the `GET /api/v1/state` and `GET
//! /api/v1/sensors` snapshots and the WebSocket's 10 Hz tick frame, each a
//! pure function of the view the task keeps ([`crate::state`]).

use std::time::Instant;

use serde::Serialize;
use ward_proto::{IotValue, Telemetry};

use crate::state::{
    driver, lateness, Counts, Driver, HumanCmd, Lateness, Shared, VRef, View, STALE_S,
};

/// `GET /api/v1/state`.
#[derive(Debug, Clone, Serialize)]
pub struct StateDto {
    pub site: String,
    pub robot: String,
    /// Ward clock now, s (simulated seconds in simulation), if known.
    pub now_s: Option<f64>,
    pub clock: &'static str,
    pub telemetry: Option<Telemetry>,
    /// Ward-clock age of that telemetry (now − its stamp), s.
    pub telemetry_age_s: Option<f64>,
    /// Wall time since it arrived here, s.
    pub telemetry_received_ago_s: Option<f64>,
    pub downlink_delay_s: Option<f64>,
    pub uplink_delay_s: Option<f64>,
    pub driver: Driver,
    pub v_ref: Option<VRef>,
    pub last_human_command: Option<HumanCmd>,
    pub lateness: Lateness,
    /// The predictive display: where the robot is now, and (simulation) how far off.
    pub predicted: Option<crate::predict::Prediction>,
    pub prediction_error_m: Option<f64>,
    pub counts: Counts,
    pub audit: AuditCounts,
}

/// The audit writer's counters for this gateway run (its rows carry `run`).
#[derive(Debug, Clone, Serialize)]
pub struct AuditCounts {
    pub run: String,
    /// Rows written (commands, E-stops, notes).
    pub written: u64,
    /// Robot acks matched to what they acknowledge (a command's row, a window of scripted ones).
    pub acks_matched: u64,
    /// Robot acks of nothing the trail holds (should stay 0).
    pub acks_unmatched: u64,
    /// Events that could not be written (each is in the log in full; should stay 0).
    pub failures: u64,
    /// Commands sent before their row was committed (writer slower than 250 ms; should stay 0).
    pub durable_timeouts: u64,
    /// Rows deleted past the retention (whole sealed segments).
    pub pruned: u64,
    /// Acks of scripted commands matched but not yet in a summary row (written within a minute).
    pub acks_pending: u64,
    /// The chain's last row, `ID:HASH` (keep it elsewhere; `ward audit verify --head` checks it).
    pub head: Option<String>,
}

pub fn state_dto(shared: &Shared, now: Instant) -> StateDto {
    let drv = {
        let c = shared.control();
        let scripted = shared.view().scripted;
        driver(&c, scripted)
    };
    let v = shared.view();
    let now_s = v.clock.now_s(now);
    let tel = v.telemetry.as_ref();
    let telemetry_age_s = tel.zip(now_s).map(|(t, n)| n - t.tel.t_s);
    let late = lateness(
        tel.map(|t| &t.tel),
        telemetry_age_s,
        v.uplink_delay_s,
        v.last_human.as_ref(),
        now_s,
        &drv,
    );
    StateDto {
        site: shared.site.to_string(),
        robot: shared.robot.to_string(),
        now_s,
        clock: if v.clock.is_sim() { "sim" } else { "unix" },
        telemetry: tel.map(|t| t.tel.clone()),
        telemetry_age_s,
        telemetry_received_ago_s: tel
            .map(|t| now.saturating_duration_since(t.received).as_secs_f64()),
        downlink_delay_s: tel.and_then(|t| t.downlink_delay_s),
        uplink_delay_s: v.uplink_delay_s,
        driver: drv,
        v_ref: v.v_ref.clone(),
        last_human_command: v.last_human.clone(),
        lateness: late,
        predicted: v.predicted,
        prediction_error_m: v.prediction_error_m,
        counts: v.counts.clone(),
        audit: AuditCounts {
            run: shared.audit.run().to_string(),
            written: shared.audit.counters.written.get(),
            acks_matched: shared.audit.counters.acks_matched.get(),
            acks_unmatched: shared.audit.counters.acks_unmatched.get(),
            failures: shared.audit.counters.failures.get(),
            durable_timeouts: shared.audit.counters.durable_timeouts.get(),
            pruned: shared.audit.counters.pruned.get(),
            acks_pending: shared.audit.counters.acks_pending(),
            head: shared.audit.head().map(|(id, h)| format!("{id}:{h}")),
        },
    }
}

/// One row of the sensor table.
#[derive(Debug, Clone, Serialize)]
pub struct SensorDto {
    pub sensor: String,
    pub kind: &'static str,
    /// `None` when the reader may not see it (a patient's vitals).
    pub value: Option<IotValue>,
    pub withheld: bool,
    pub measured_at_s: f64,
    /// Ward-clock age of the reading, s.
    pub age_s: Option<f64>,
    pub stale: bool,
}

/// The sensor table; vitals values only `with_vitals` (the rows stay, so
/// everyone sees the bedside monitor is alive).
pub fn sensors_dto(v: &View, now: Instant, with_vitals: bool) -> Vec<SensorDto> {
    let now_s = v.clock.now_s(now);
    v.sensors
        .values()
        .map(|s| {
            let age_s = now_s.map(|n| n - s.reading.measured_at_s);
            let withheld = !with_vitals && matches!(s.reading.value, IotValue::Vitals { .. });
            SensorDto {
                sensor: s.reading.sensor.to_string(),
                kind: s.reading.kind().as_str(),
                value: (!withheld).then(|| s.reading.value.clone()),
                withheld,
                measured_at_s: s.reading.measured_at_s,
                age_s,
                stale: age_s.is_none_or(|a| a > STALE_S),
            }
        })
        .collect()
}

/// The live frame sent to dashboards on every telemetry frame (10 Hz).
#[derive(Debug, Serialize)]
pub struct TickFrame<'a> {
    #[serde(rename = "type")]
    pub kind: &'static str,
    pub tick: u64,
    pub t_s: f64,
    pub now_s: Option<f64>,
    pub pose: ward_proto::Pose2,
    pub v_mps: f64,
    pub v_target_mps: f64,
    pub v_plan_mps: f64,
    /// The operator's intent at the robot's time `t_s` (what v should be, for the plot).
    pub v_ref_mps: Option<f64>,
    /// The operator side's newest speed command, now.
    pub v_ref_now_mps: Option<f64>,
    pub v_ref_by: Option<&'a str>,
    /// The newest command the robot has, and its age there.
    pub robot_cmd_v_mps: Option<f64>,
    pub robot_cmd_age_s: Option<f64>,
    pub downlink_delay_s: Option<f64>,
    pub uplink_delay_s: Option<f64>,
    pub controller: &'static str,
    pub mode: &'static str,
    pub goal: &'static str,
    pub route_s_m: f64,
    pub route_len_m: f64,
    pub estop: bool,
    pub safety: ward_proto::SafetyLimit,
    pub policy_version: Option<u64>,
    /// Simulation only: people and the robot's true pose now (undelayed).
    pub people: Vec<[f64; 2]>,
    pub truth_pose: Option<ward_proto::Pose2>,
    /// The robot now by prediction, how far ahead of the report, and (simulation) its error.
    pub predicted_pose: Option<ward_proto::Pose2>,
    pub predicted_ahead_s: Option<f64>,
    pub prediction_error_m: Option<f64>,
}

pub fn tick_frame(v: &View, now: Instant) -> Option<String> {
    let t = v.telemetry.as_ref()?;
    let tel = &t.tel;
    let f = TickFrame {
        kind: "tick",
        tick: tel.tick,
        t_s: tel.t_s,
        now_s: v.clock.now_s(now),
        pose: tel.pose,
        v_mps: tel.v_mps,
        v_target_mps: tel.v_target_mps,
        v_plan_mps: tel.v_plan_mps,
        v_ref_mps: v.v_ref_at(tel.t_s),
        v_ref_now_mps: v.v_ref.as_ref().map(|r| r.v_mps),
        v_ref_by: v.v_ref.as_ref().map(|r| r.by.as_str()),
        robot_cmd_v_mps: tel.last_cmd.map(|c| c.v_mps),
        robot_cmd_age_s: tel.last_cmd.map(|c| c.age_s),
        downlink_delay_s: t.downlink_delay_s,
        uplink_delay_s: v.uplink_delay_s,
        controller: tel.controller.as_str(),
        mode: crate::control::mode_str(tel.mode),
        goal: crate::control::goal_str(tel.goal),
        route_s_m: tel.route_s_m,
        route_len_m: tel.route_len_m,
        estop: tel.estop,
        safety: tel.safety,
        policy_version: tel.policy_version,
        people: v
            .truth
            .as_ref()
            .map(|tr| tr.people.iter().map(|p| [p.x_m, p.y_m]).collect())
            .unwrap_or_default(),
        truth_pose: v
            .truth
            .as_ref()
            .and_then(|tr| tr.robot.as_ref().map(|r| r.pose)),
        predicted_pose: v.predicted.map(|p| p.pose),
        predicted_ahead_s: v.predicted.map(|p| p.ahead_s),
        prediction_error_m: v.prediction_error_m,
    };
    serde_json::to_string(&f).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::test_support::tel;
    use crate::state::{TelView, WardClock};

    #[test]
    fn tick_frame_is_json_with_the_plotted_fields() {
        let mut v = View::new(WardClock::simulated(), true);
        assert!(tick_frame(&v, Instant::now()).is_none());
        v.telemetry = Some(TelView {
            tel: tel(Some(1.0)),
            received: Instant::now(),
            downlink_delay_s: Some(0.5),
        });
        let f: serde_json::Value =
            serde_json::from_str(&tick_frame(&v, Instant::now()).expect("frame")).expect("json");
        for k in [
            "v_mps",
            "v_target_mps",
            "v_plan_mps",
            "v_ref_mps",
            "downlink_delay_s",
            "uplink_delay_s",
            "pose",
        ] {
            assert!(f.get(k).is_some(), "{k} missing in {f}");
        }
        assert_eq!(f["type"], "tick");
        assert_eq!(f["controller"], "spid");
    }
}
