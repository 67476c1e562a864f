//! What the actor sees and what its action means.
//!
//! The actor acts from what the robot knows *now* (SPEC §3): its speed and
//! acceleration, the planned speed now and 1, 2, 3 s ahead (paper: "current
//! and the following three-second goal speeds"), the people detector now and
//! one step ago, the front range and the IoT readings ahead (door sensors,
//! corridor beacons, zone occupancy).
//!
//! Its action is a *gain on the planned speed*: the tracker follows
//! `gain · pace · v_plan`, recomputed every control tick from the gain of the
//! last RL step, where `pace` is the operator's own fraction of the plan read
//! from the late commands (`crate::operator_pace`; 1 with it off). Action 0
//! is gain 1, SPID's reference scaled by that pace, so an untrained actor
//! (output ≈ 0) already drives the route, exploration perturbs a sensible
//! behaviour instead of a standstill, and the SPID fallback's experience
//! (before the first policy arrives) is on-policy data for action 0. What is
//! learnt is where the operator departs from it: the soft start, slowing for
//! people and closed doors, pauses. Once the robot has seen how this operator
//! leaves a standstill (`crate::operator_start`), its later departures rise
//! on that model instead, and their steps record the gain it amounts to.
//!
//! The actor also reads the operator (SPEC §3, shared control): their newest
//! command and how far it departs from what the robot itself drove when it
//! was issued (its own logged reference then), each weighted by how fresh
//! the command is, and that freshness, from how late it arrived (the
//! measured uplink delay) and how old it is now: `exp(−d / 2 s)`. Fresh, the
//! command is what the operator wants now; 10 s old it says little about now
//! (the identified models the gain scales, `crate::operator_pace` and
//! the others, take what lasts from the late commands), and its features are
//! then ≈ 0, as they are before any command arrived: a policy never meets a
//! state at the start of a trial that training showed it only once. Trained
//! over a mix of delays, one policy learns both. The reward is still the late
//! commands joined with the steps (`ward_learner::reward`).

use crate::controllers::TickContext;
use crate::progress::PLAN_LOOKAHEAD_M;
use crate::shared_control::SharedControl;

/// Observation size; see [`Observation::to_vec`] for the order.
pub const STATE_DIM: usize = 17;
/// The name of [`Observation::to_vec`]'s order and scaling. Weights and experience carry
/// it, and a robot drives only weights trained on its own layout: change the order, a
/// feature or a normaliser and this name must change with it (the shipped policy's probe
/// in `services/ward/tests/shipped_policy.rs` fails until both are done).
pub const OBS_LAYOUT: &str = "ward-obs-v2";
pub const ACTION_DIM: usize = 1;
/// Gain on the planned speed that action +1 stands for (action 0: 1, action −1: standstill).
pub const GAIN_MAX: f64 = 1.1;
/// Normalisers, so every feature is O(1).
const RANGE_NORM_M: f64 = 8.0;
const PERSON_NORM_M: f64 = 4.0;
/// A command's freshness is exp(−delay / this), s: 0.37 at 2 s, 0.08 at 5 s.
pub const FRESH_TAU_S: f64 = 2.0;
/// The plan ahead is sampled at 1, 2, 3 s of travel at the planned speed now,
/// but at least at this speed, so a robot at rest still sees the plan ahead, m/s.
const PLAN_REACH_MIN_MPS: f64 = 0.3;
/// Doors are looked for this far ahead, m (also the normaliser of their distance).
pub const DOOR_LOOK_M: f64 = 10.0;

/// What the robot knows at an RL step, in SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Observation {
    pub v_mps: f64,
    pub accel_mps2: f64,
    /// Planned speed now and 1, 2, 3 s ahead along the route.
    pub v_plan_mps: [f64; 4],
    /// Nearest door ahead on the route within 10 m: its distance and sensor's open fraction.
    pub door_ahead: Option<(f64, f64)>,
    pub person_range_m: f64,
    /// The same one RL step (0.5 s) earlier: the operator reacts to people with a
    /// human delay, so what the detector saw a moment ago predicts their hand.
    pub person_range_prev_m: f64,
    pub front_range_m: f64,
    /// Smallest corridor-beacon range among beacons ahead within 10 m.
    pub beacon_range_m: Option<f64>,
    /// People counted in the robot's zone.
    pub zone_occupancy: Option<u32>,
    /// The operator's newest command (none received yet: none).
    pub command: Option<CommandView>,
}

/// The operator's newest command as the robot knows it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CommandView {
    pub v_mps: f64,
    /// How late it was when it arrived (the uplink delay), s.
    pub uplink_s: f64,
    /// How old it is now, s.
    pub age_s: f64,
    /// The robot's own reference when it was issued (none: before the log), m/s.
    pub robot_then_mps: Option<f64>,
}

impl CommandView {
    /// The operator's newest command at `t_s`, how late it came and is, and
    /// what this robot drove when it was issued (none received: none).
    pub fn of(shared: &SharedControl, t_s: f64) -> Option<Self> {
        let c = shared.newest()?;
        let age_s = shared.delay_s(t_s)?;
        Some(CommandView {
            v_mps: c.v_mps,
            uplink_s: shared.uplink_s().unwrap_or(age_s),
            age_s,
            robot_then_mps: shared.model_at(c.issued_at_s),
        })
    }
}

/// How fresh a command `d_s` late is, 1 (now) … 0 (never).
fn freshness(d_s: f64) -> f64 {
    if d_s.is_nan() {
        return 0.0;
    }
    (-d_s.max(0.0) / FRESH_TAU_S).exp()
}

impl Observation {
    /// What the robot knows at this tick; `person_range_prev_m` is the
    /// detector one RL step ago, `shared` holds the operator's commands and
    /// the robot's log of what it drove.
    pub fn of(tick: &TickContext, person_range_prev_m: f64, shared: &SharedControl) -> Self {
        let (leg, s) = (tick.leg, tick.s_m);
        let v_now = leg.profile.at(s + PLAN_LOOKAHEAD_M);
        let reach = v_now.max(PLAN_REACH_MIN_MPS);
        let plan = |k: f64| leg.profile.at(s + PLAN_LOOKAHEAD_M + reach * k);
        let hw = tick.hw;
        Observation {
            v_mps: tick.v_mps,
            accel_mps2: tick.accel_mps2,
            v_plan_mps: [v_now, plan(1.0), plan(2.0), plan(3.0)],
            door_ahead: tick.surroundings.door_ahead(tick.leg_index, s),
            person_range_m: hw.person_range_m,
            person_range_prev_m,
            front_range_m: hw.front_range_m,
            beacon_range_m: tick.surroundings.beacon_reading_ahead(tick.leg_index, s),
            zone_occupancy: tick.surroundings.zone_occupancy([hw.pose.x_m, hw.pose.y_m]),
            command: CommandView::of(shared, hw.t_s),
        }
    }

    /// The actor's input, in this order (documented for anyone reading weights).
    pub fn to_vec(&self) -> [f32; STATE_DIM] {
        let (door_d, door_open) = self.door_ahead.unwrap_or((DOOR_LOOK_M, 1.0));
        let f = [
            self.v_mps,
            self.accel_mps2,
            self.v_plan_mps[0],
            self.v_plan_mps[1],
            self.v_plan_mps[2],
            self.v_plan_mps[3],
            (door_d / DOOR_LOOK_M).clamp(0.0, 1.0),
            door_open.clamp(0.0, 1.0),
            (self.person_range_m / PERSON_NORM_M).clamp(0.0, 1.0),
            (self.person_range_prev_m / PERSON_NORM_M).clamp(0.0, 1.0),
            (self.front_range_m / RANGE_NORM_M).clamp(0.0, 1.0),
            (self.beacon_range_m.unwrap_or(RANGE_NORM_M) / RANGE_NORM_M).clamp(0.0, 1.0),
            f64::from(self.zone_occupancy.unwrap_or(0)).min(10.0) / 5.0,
            // No command yet reads as one that is infinitely late.
            self.command.map_or(0.0, |c| freshness(c.age_s) * c.v_mps),
            self.command.map_or(0.0, |c| {
                freshness(c.age_s) * (c.v_mps - c.robot_then_mps.unwrap_or(c.v_mps))
            }),
            self.command.map_or(0.0, |c| freshness(c.uplink_s)),
            self.command.map_or(0.0, |c| freshness(c.age_s)),
        ];
        f.map(|x| if x.is_finite() { x as f32 } else { 0.0 })
    }
}

/// Action in [−1, 1] → gain on the planned speed: piecewise linear through
/// (−1, 0), (0, 1), (1, [`GAIN_MAX`]); a non-finite action means stop.
pub fn action_to_gain(a: f32) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let a = f64::from(a).clamp(-1.0, 1.0);
    if a <= 0.0 {
        1.0 + a
    } else {
        1.0 + a * (GAIN_MAX - 1.0)
    }
}

/// Gain → action (inverse of [`action_to_gain`] on [0, GAIN_MAX]).
pub fn gain_to_action(g: f64) -> f32 {
    let g = g.clamp(0.0, GAIN_MAX);
    (if g <= 1.0 {
        g - 1.0
    } else {
        (g - 1.0) / (GAIN_MAX - 1.0)
    }) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_map_to_gains_and_back() {
        assert_eq!(action_to_gain(-1.0), 0.0);
        assert_eq!(action_to_gain(0.0), 1.0, "action 0 is what spid does");
        assert_eq!(action_to_gain(1.0), GAIN_MAX);
        for g in [0.0, 0.3, 0.99, 1.0, 1.1, GAIN_MAX] {
            assert!((action_to_gain(gain_to_action(g)) - g).abs() < 1e-6, "{g}");
        }
        assert_eq!(action_to_gain(f32::NAN), 0.0);
        assert_eq!(action_to_gain(7.0), GAIN_MAX);
        assert_eq!(gain_to_action(1.0), 0.0);
    }

    #[test]
    fn the_operator_reads_as_fresh_command_and_departure_from_what_the_robot_drove() {
        let base = Observation {
            v_plan_mps: [0.8, 0.8, 0.8, 0.8],
            ..Observation::default()
        };
        let none = base.to_vec();
        let with = |uplink_s: f64, age_s: f64, robot_then_mps: Option<f64>| {
            Observation {
                command: Some(CommandView {
                    v_mps: 0.55,
                    uplink_s,
                    age_s,
                    robot_then_mps,
                }),
                ..base
            }
            .to_vec()
        };
        // No command yet reads as one infinitely late: every operator feature 0.
        assert_eq!(&none[13..], &[0.0; 4]);
        // Fresh: the command, how far it departs from what the robot drove then, freshness.
        let fresh = with(0.5, 0.6, Some(0.7));
        let w = (-0.6f64 / FRESH_TAU_S).exp();
        for (got, want) in
            fresh[13..]
                .iter()
                .zip([w * 0.55, w * (0.55 - 0.7), (-0.5f64 / FRESH_TAU_S).exp(), w])
        {
            assert!((f64::from(*got) - want).abs() < 1e-6, "{fresh:?}");
        }
        // 30 s late reads as (nearly) no command: what is learnt at long delays holds.
        let late = with(30.0, 30.0, Some(0.7));
        assert!(late[13..].iter().all(|x| x.abs() < 1e-6), "{late:?}");
        // An outage: arrived fresh, then silent for 10 s; the age weights the command.
        let silent = with(0.5, 10.5, Some(0.7));
        assert!(silent[15] > 0.7 && silent[16] < 0.01, "{silent:?}");
        // Before the robot's own log: no departure is claimed.
        assert_eq!(with(0.5, 0.5, None)[14], 0.0);
        assert_eq!(with(f64::NAN, f64::NAN, Some(0.7))[13..], [0.0; 4]);
        assert_eq!(&base.to_vec()[..13], &none[..13]);
    }
}
