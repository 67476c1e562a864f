//! The predictive display: where the robot is *now*, while its newest report
//! is a downlink delay old. From that report (leg, progress, speed) the robot
//! is driven forward along its route at the plan's speed times the pace it
//! has been keeping ([`PosePredictor::pace`]: measured speed over planned
//! speed in the reports of the last [`PACE_WINDOW_S`], which is how this
//! controller, with this operator, has been tracking the plan), at the
//! zone's acceleration limit, stopping at the leg's end for the mission's
//! dwell. Pure: the gateway feeds it reports and asks for a time.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use serde::Serialize;
use ward_nav::Mission;
use ward_proto::{Goal, Pose2, Telemetry};

/// Reports the pace is measured over, s of robot time.
pub const PACE_WINDOW_S: f64 = 60.0;
/// Prediction's integration step, s.
const STEP_S: f64 = 0.1;
/// Longest prediction: beyond this a report says nothing about now, s.
pub const MAX_AHEAD_S: f64 = 120.0;
/// The robot tracks the plan this far ahead of itself (its tracker's lookahead), m.
const PLAN_LOOKAHEAD_M: f64 = 0.25;
/// The robot has arrived within this of its leg's end, stopped, m and m/s.
const ARRIVED_M: f64 = 0.4;
const STOPPED_MPS: f64 = 0.05;
/// Reports slower than this on the plan do not count toward the pace, m/s.
const PACE_MIN_PLAN_MPS: f64 = 0.2;

/// Predictions kept once a second of Ward time (evaluation runs).
pub type PredictionLog = Arc<Mutex<Vec<Prediction>>>;

/// Period of the log, s of Ward time.
pub const LOG_PERIOD_S: f64 = 1.0;

/// One robot's predictive display: the mission it drives, its predictor
/// and, when asked for, the log of its predictions.
#[derive(Debug)]
pub struct PredictiveDisplay {
    mission: Arc<Mission>,
    predictor: PosePredictor,
    log: Option<PredictionLog>,
    next_log_s: f64,
}

impl PredictiveDisplay {
    pub fn new(mission: Arc<Mission>, record: bool) -> Self {
        PredictiveDisplay {
            mission,
            predictor: PosePredictor::default(),
            log: record.then(PredictionLog::default),
            next_log_s: 0.0,
        }
    }

    pub fn log(&self) -> Option<PredictionLog> {
        self.log.clone()
    }

    pub fn observe(&mut self, tel: &Telemetry) {
        self.predictor.observe(tel);
    }

    pub fn predict(&self, now_s: f64) -> Option<Prediction> {
        self.predictor.predict(&self.mission, now_s)
    }

    /// Ward time is `now_s`: logs the prediction once a second when
    /// recording, and returns it when `wanted` (a dashboard shows it).
    pub fn tick(&mut self, now_s: f64, wanted: bool) -> Option<Prediction> {
        let due = self.log.is_some() && now_s >= self.next_log_s;
        if !(due || wanted) {
            return None;
        }
        let p = self.predict(now_s)?;
        if let (true, Some(log)) = (due, &self.log) {
            self.next_log_s = now_s + LOG_PERIOD_S;
            if let Ok(mut l) = log.lock() {
                l.push(p);
            }
        }
        wanted.then_some(p)
    }
}

/// Where the robot is predicted to be at `at_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Prediction {
    /// Ward clock time predicted for, s.
    pub at_s: f64,
    /// How far ahead of the report it is predicted from, s.
    pub ahead_s: f64,
    pub pose: Pose2,
    /// The pose reported, that the prediction starts from.
    pub reported_pose: Pose2,
    pub v_mps: f64,
    pub goal: Goal,
    pub route_s_m: f64,
    /// The robot is predicted to be dwelling at the leg's end.
    pub dwelling: bool,
}

/// The reports the prediction needs: the newest, the pace, when the dwell began.
#[derive(Debug, Clone, Default)]
pub struct PosePredictor {
    last: Option<Telemetry>,
    /// (t_s, v_mps, v_plan_mps) of reports on the move, oldest first.
    driven: VecDeque<(f64, f64, f64)>,
    /// The leg's goal and the report time the robot was first seen stopped at its end.
    dwell_since: Option<(Goal, f64)>,
}

fn leg_index(goal: Goal) -> usize {
    match goal {
        Goal::B => 0,
        Goal::A => 1,
    }
}

fn goal_of(leg: usize) -> Goal {
    if leg == 0 {
        Goal::B
    } else {
        Goal::A
    }
}

impl PosePredictor {
    /// A report from the robot, in any order (older ones are ignored).
    pub fn observe(&mut self, tel: &Telemetry) {
        if self.last.as_ref().is_some_and(|l| tel.t_s <= l.t_s) {
            return;
        }
        let at_end = tel.route_s_m >= tel.route_len_m - ARRIVED_M && tel.v_mps.abs() < STOPPED_MPS;
        if at_end {
            if self.dwell_since.is_none_or(|(g, _)| g != tel.goal) {
                self.dwell_since = Some((tel.goal, tel.t_s));
            }
        } else {
            self.dwell_since = None;
        }
        if tel.v_plan_mps >= PACE_MIN_PLAN_MPS && !tel.estop {
            self.driven.push_back((tel.t_s, tel.v_mps, tel.v_plan_mps));
        }
        while self
            .driven
            .front()
            .is_some_and(|&(t, _, _)| t < tel.t_s - PACE_WINDOW_S)
        {
            self.driven.pop_front();
        }
        self.last = Some(tel.clone());
    }

    /// Measured over planned speed on the move, over the window (1 before any).
    pub fn pace(&self) -> f64 {
        let (v, p) = self
            .driven
            .iter()
            .fold((0.0, 0.0), |(v, p), &(_, vm, vp)| (v + vm.max(0.0), p + vp));
        if p > 0.0 {
            (v / p).clamp(0.2, 1.2)
        } else {
            1.0
        }
    }

    /// The newest report.
    pub fn last(&self) -> Option<&Telemetry> {
        self.last.as_ref()
    }

    /// Where the robot is at Ward time `now_s`; none without a report, for
    /// a time before it, or more than [`MAX_AHEAD_S`] after it.
    pub fn predict(&self, mission: &Mission, now_s: f64) -> Option<Prediction> {
        let tel = self.last.as_ref()?;
        let ahead_s = now_s - tel.t_s;
        if !(0.0..=MAX_AHEAD_S).contains(&ahead_s) {
            return None;
        }
        let leg = leg_index(tel.goal);
        let mut m = Motion {
            leg,
            s_m: tel.route_s_m.clamp(0.0, mission.legs[leg].path.length_m()),
            v_mps: tel.v_mps.max(0.0),
            dwell_left_s: self
                .dwell_since
                .filter(|(g, _)| *g == tel.goal)
                .map(|(_, since)| (mission.dwell_s - (tel.t_s - since)).max(0.0)),
        };
        // An E-stopped robot is held still until someone releases it.
        if !tel.estop {
            let pace = self.pace();
            let mut t = 0.0;
            while t < ahead_s {
                let dt = STEP_S.min(ahead_s - t);
                t += dt;
                m.step(mission, pace, dt);
            }
        }
        let path = &mission.legs[m.leg].path;
        let [x_m, y_m] = path.point_at(m.s_m);
        Some(Prediction {
            at_s: now_s,
            ahead_s,
            pose: Pose2 {
                x_m,
                y_m,
                theta_rad: path.heading_at(m.s_m),
            },
            reported_pose: tel.pose,
            v_mps: if tel.estop { 0.0 } else { m.v_mps },
            goal: goal_of(m.leg),
            route_s_m: m.s_m,
            dwelling: m.dwell_left_s.is_some(),
        })
    }
}

/// The predicted robot: on which leg, how far along, how fast, and the
/// dwell left while it dwells at the leg's end.
struct Motion {
    leg: usize,
    s_m: f64,
    v_mps: f64,
    dwell_left_s: Option<f64>,
}

impl Motion {
    /// `dt_s` on: dwell, or track `pace` × the plan at the zone's acceleration limit.
    fn step(&mut self, mission: &Mission, pace: f64, dt_s: f64) {
        if let Some(left) = self.dwell_left_s.as_mut() {
            *left -= dt_s;
            if *left <= 0.0 {
                *self = Motion {
                    leg: Mission::next_leg(self.leg),
                    s_m: 0.0,
                    v_mps: 0.0,
                    dwell_left_s: None,
                };
            }
            return;
        }
        let l = &mission.legs[self.leg];
        let target = pace * l.profile.at(self.s_m + PLAN_LOOKAHEAD_M);
        let a = l.profile.accel_limit_at(self.s_m).max(0.1);
        self.v_mps = if target > self.v_mps {
            (self.v_mps + a * dt_s).min(target)
        } else {
            (self.v_mps - a * dt_s).max(target)
        };
        self.s_m += self.v_mps * dt_s;
        let len = l.path.length_m();
        let stopped_at_end = self.s_m >= len - ARRIVED_M && self.v_mps < STOPPED_MPS + a * dt_s;
        if stopped_at_end || self.s_m >= len {
            self.s_m = self.s_m.min(len);
            self.v_mps = 0.0;
            self.dwell_left_s = Some(mission.dwell_s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::test_support::tel;

    /// A report at `t_s` on the leg to `goal`, `s_m` along it at `v_mps`.
    fn report(mission: &Mission, t_s: f64, goal: Goal, s_m: f64, v_mps: f64) -> Telemetry {
        let leg = &mission.legs[leg_index(goal)];
        let [x_m, y_m] = leg.path.point_at(s_m);
        Telemetry {
            tick: (t_s * 20.0) as u64,
            t_s,
            pose: Pose2 {
                x_m,
                y_m,
                theta_rad: leg.path.heading_at(s_m),
            },
            v_mps,
            v_target_mps: v_mps,
            v_plan_mps: leg.profile.at(s_m + PLAN_LOOKAHEAD_M),
            goal,
            route_s_m: s_m,
            route_len_m: leg.path.length_m(),
            ..tel(None)
        }
    }

    #[test]
    fn a_robot_on_the_plan_is_predicted_on_the_plan() {
        let m = Mission::embedded_ward();
        // Drive the plan exactly (the robot's own kinematics: 20 Hz, zone limits).
        let mut p = PosePredictor::default();
        let (mut s, mut v, mut t) = (0.0_f64, 0.0_f64, 0.0_f64);
        let leg = &m.legs[0];
        let mut truth = Vec::new();
        while s < leg.path.length_m() - 1.0 {
            let a = leg.profile.accel_limit_at(s);
            let target = leg.profile.at(s + PLAN_LOOKAHEAD_M);
            v = if target > v {
                (v + a * 0.05).min(target)
            } else {
                (v - a * 0.05).max(target)
            };
            s += v * 0.05;
            t += 0.05;
            truth.push((t, s));
            if t < 20.0 {
                p.observe(&report(&m, t, Goal::B, s, v));
            }
        }
        assert!((p.pace() - 1.0).abs() < 0.05, "pace {}", p.pace());
        let (t_now, s_now) = truth[truth.len() / 2];
        let pr = p.predict(&m, t_now).expect("prediction");
        assert!(pr.ahead_s > 10.0, "{pr:?}");
        assert!(
            (pr.route_s_m - s_now).abs() < 1.0,
            "predicted {:.2} m along the leg, truth {s_now:.2} m ({:.0} s ahead)",
            pr.route_s_m,
            pr.ahead_s
        );
        let [x, y] = leg.path.point_at(s_now);
        assert!((pr.pose.x_m - x).hypot(pr.pose.y_m - y) < 1.0);
    }

    #[test]
    fn a_slower_robot_is_predicted_at_its_own_pace_and_dwells_at_the_end() {
        let m = Mission::embedded_ward();
        let len = m.legs[0].path.length_m();
        let mut p = PosePredictor::default();
        // Reported at 70 % of the plan mid-leg.
        for k in 0..200 {
            let s = 30.0 + 0.05 * f64::from(k) * 0.5;
            let mut r = report(&m, 100.0 + 0.05 * f64::from(k), Goal::B, s, 0.0);
            r.v_mps = 0.7 * r.v_plan_mps;
            p.observe(&r);
        }
        assert!((p.pace() - 0.7).abs() < 0.02, "pace {}", p.pace());
        // Stopped at B: dwelling, then off on the way back after the dwell.
        p.observe(&report(&m, 400.0, Goal::B, len - 0.1, 0.0));
        let during = p.predict(&m, 400.0 + 0.5 * m.dwell_s).expect("prediction");
        assert!(during.dwelling && during.goal == Goal::B, "{during:?}");
        let after = p.predict(&m, 400.0 + m.dwell_s + 10.0).expect("prediction");
        assert_eq!(after.goal, Goal::A, "{after:?}");
        assert!(after.route_s_m > 0.5 && !after.dwelling, "{after:?}");
    }

    #[test]
    fn no_report_an_old_one_or_an_estop_predicts_nothing_new() {
        let m = Mission::embedded_ward();
        let mut p = PosePredictor::default();
        assert_eq!(p.predict(&m, 10.0), None);
        let mut r = report(&m, 10.0, Goal::B, 20.0, 0.8);
        p.observe(&r);
        assert_eq!(p.predict(&m, 5.0), None, "before the report");
        assert_eq!(p.predict(&m, 10.0 + MAX_AHEAD_S + 1.0), None);
        r.t_s = 11.0;
        r.estop = true;
        p.observe(&r);
        let held = p.predict(&m, 40.0).expect("prediction");
        assert_eq!(held.route_s_m, 20.0, "an E-stopped robot stays put");
    }

    #[test]
    fn the_display_logs_once_a_second_and_answers_only_when_wanted() {
        let m = Mission::embedded_ward();
        let mut d = PredictiveDisplay::new(Arc::clone(&m), true);
        assert_eq!(d.tick(1.0, true), None, "no report yet");
        d.observe(&report(&m, 1.0, Goal::B, 10.0, 0.8));
        for k in 0..40 {
            let now = 1.0 + 0.1 * f64::from(k);
            assert_eq!(d.tick(now, false), None, "not wanted: nothing returned");
        }
        assert!(d.tick(6.0, true).is_some());
        let log = d.log().expect("recording");
        let at: Vec<f64> = log.lock().expect("log").iter().map(|p| p.at_s).collect();
        assert_eq!(at.len(), 5, "{at:?}");
        assert!(
            at.windows(2).all(|w| w[1] - w[0] >= LOG_PERIOD_S - 1e-9),
            "{at:?}"
        );
        assert!(PredictiveDisplay::new(m, false).log().is_none());
    }
}
