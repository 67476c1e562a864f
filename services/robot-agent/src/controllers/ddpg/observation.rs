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
//! The late operator commands are not inputs of the actor (SPEC §3): 30 s
//! old, they say little about now, and a policy that reads them learns to
//! wait for them. The learner turns them into the reward instead; the pace is
//! and the rate off the mark are what the robot takes from them directly;
//! both hold all trial, so their lateness does not matter to them. Time since arrival is not an
//! input either: it describes one world's timetable, not the ward ahead.

/// Observation size; see [`Observation::to_vec`] for the order.
pub const STATE_DIM: usize = 13;
/// The name of [`Observation::to_vec`]'s order and scaling. Weights and experience carry
/// it, and a robot drives only weights trained on its own layout: change the order, a
/// feature or a normaliser and this name must change with it (the shipped policy's probe
/// in `services/ward/tests/shipped_policy.rs` fails until both are done).
pub const OBS_LAYOUT: &str = "ward-obs-v1";
pub const ACTION_DIM: usize = 1;
/// Gain on the planned speed that action +1 stands for (action 0: 1, action −1: standstill).
pub const GAIN_MAX: f64 = 1.1;
/// Normalisers, so every feature is O(1).
const RANGE_NORM_M: f64 = 8.0;
const PERSON_NORM_M: f64 = 4.0;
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
}

impl Observation {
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
}
