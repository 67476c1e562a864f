//! The learned speed controller (SPEC §3 `ddpg`): what the actor sees, what
//! its action means, exploration, and the policy slot with its hot swap.
//!
//! The actor acts from what the robot knows *now* — its speed and
//! acceleration, the planned speed now and 1, 2, 3 s ahead (paper: "current
//! and the following three-second goal speeds"), the people detector now and
//! one step ago, the front range and the IoT readings ahead (door sensors,
//! corridor beacons, zone occupancy). Its action is a *gain on
//! the planned speed*: the tracker follows `gain · v_plan`, recomputed every
//! control tick from the gain of the last RL step; the safety layer stays
//! after it. Action 0 is gain 1, i.e. exactly what `spid` does, so
//!
//! * an untrained actor (output ≈ 0) already drives the route, and exploration
//!   perturbs a sensible behaviour instead of a standstill;
//! * the SPID fallback's experience (before the first policy arrives) is
//!   on-policy data for action 0, not a different action space;
//! * what is learnt is where the operator departs from the plan: slowing for
//!   people and closed doors, pauses, their personal pace.
//!
//! The late operator commands are not inputs at all (SPEC §3): 30 s old, they
//! say little about now, and an early policy latched onto them (it stopped
//! until the first command arrived). The learner turns them into the reward.
//! Nor is time since arrival: it only let the actor memorise the training
//! world's timetable.
//!
//! [`StallGuard`] is the runtime check on a policy: one that holds the robot
//! still against the plan for [`STALL_FALLBACK_S`] with nothing in the way is
//! benched, and SPID drives until the learner sends another version.

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use ward_proto::PolicyUpdate;
use ward_rl::{Mlp, PolicyError, PolicyWeights};

/// Observation size; see [`Observation::to_vec`] for the order.
pub const STATE_DIM: usize = 13;
pub const ACTION_DIM: usize = 1;
/// One RL step every this many 0.1 s control ticks (0.5 s: the metrics' sampling period).
pub const RL_STEP_TICKS: u64 = 5;
/// Gain on the planned speed that action +1 stands for (action 0: 1, action −1: standstill).
pub const GAIN_MAX: f64 = 1.1;
/// Normalisers, so every feature is O(1).
const RANGE_NORM_M: f64 = 8.0;
const PERSON_NORM_M: f64 = 4.0;
const DOOR_LOOK_M: f64 = 10.0;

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

/// Gaussian exploration around the actor's output, σ decaying each RL step (paper eq. 8–9).
#[derive(Debug, Clone)]
pub struct Exploration {
    pub sigma: f64,
    pub decay: f64,
    pub sigma_min: f64,
    rng: ChaCha8Rng,
}

impl Exploration {
    pub fn new(sigma: f64, decay: f64, sigma_min: f64, seed: u64) -> Self {
        Exploration {
            sigma,
            decay,
            sigma_min,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    pub fn perturb(&mut self, a: f32) -> f32 {
        let n = Normal::new(0.0, self.sigma.max(1e-12)).map_or(0.0, |d| d.sample(&mut self.rng));
        self.sigma = (self.sigma * self.decay).max(self.sigma_min);
        (f64::from(a) + n).clamp(-1.0, 1.0) as f32
    }
}

/// Why a received policy was not taken.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PolicyRejected {
    #[error("invalid weights: {0}")]
    Invalid(#[from] PolicyError),
    #[error("network maps {got_in} → {got_out}, this robot needs {STATE_DIM} → {ACTION_DIM}")]
    Shape { got_in: usize, got_out: usize },
    #[error("version {got} is not newer than the one in use ({have})")]
    Old { got: u64, have: u64 },
}

/// The robot's policy: the one in use, and one waiting to be swapped in
/// between control ticks.
#[derive(Debug, Default)]
pub struct PolicySlot {
    active: Option<(u64, Mlp)>,
    pending: Option<(u64, Mlp, PolicyWeights)>,
    /// Where the last good policy is kept across restarts.
    pub store: Option<PathBuf>,
    pub swaps: u64,
    pub rejected: u64,
}

impl PolicySlot {
    pub fn new(store: Option<PathBuf>) -> Self {
        let mut slot = PolicySlot {
            store,
            ..PolicySlot::default()
        };
        slot.load_stored();
        slot
    }

    fn load_stored(&mut self) {
        let Some(path) = &self.store else { return };
        let Ok(text) = std::fs::read(path) else {
            return;
        };
        match serde_json::from_slice::<PolicyWeights>(&text)
            .map_err(|e| e.to_string())
            .and_then(|w| w.validate().map(|_| w).map_err(|e| e.to_string()))
            .and_then(|w| {
                w.to_mlp()
                    .map(|m| (w.version, m))
                    .map_err(|e| e.to_string())
            }) {
            Ok((v, m)) if m.input_dim() == STATE_DIM && m.output_dim() == ACTION_DIM => {
                tracing::info!(version = v, path = %path.display(), "loaded last good policy");
                self.active = Some((v, m));
            }
            Ok(_) => {
                tracing::warn!(path = %path.display(), "stored policy has the wrong shape; ignored")
            }
            Err(e) => tracing::warn!(path = %path.display(), "stored policy unusable: {e}"),
        }
    }

    pub fn version(&self) -> Option<u64> {
        self.active.as_ref().map(|(v, _)| *v)
    }

    fn benched_file(&self) -> Option<PathBuf> {
        self.store.as_ref().map(|p| p.with_extension("benched"))
    }

    /// Remembers beside the stored policy that `version` was benched (a
    /// restarted agent must not drive it again).
    pub fn remember_benched(&self, version: u64) {
        let Some(path) = self.benched_file() else {
            return;
        };
        let tmp = path.with_extension("benched.tmp");
        let res =
            std::fs::write(&tmp, version.to_string()).and_then(|()| std::fs::rename(&tmp, &path));
        if let Err(e) = res {
            tracing::warn!(path = %path.display(), "benched policy version not kept: {e}");
        }
    }

    /// The version a previous run benched, if any.
    pub fn benched(&self) -> Option<u64> {
        let text = std::fs::read_to_string(self.benched_file()?).ok()?;
        text.trim().parse().ok()
    }

    /// Version validated and waiting for the next tick's swap, if any.
    pub fn pending_version(&self) -> Option<u64> {
        self.pending.as_ref().map(|p| p.0)
    }

    pub fn actor(&self) -> Option<&Mlp> {
        self.active.as_ref().map(|(_, m)| m)
    }

    /// Checks a received policy; a good one waits for [`PolicySlot::swap`].
    pub fn offer(&mut self, u: &PolicyUpdate) -> Result<u64, PolicyRejected> {
        let res = (|| {
            let w = PolicyWeights::from_update(u)?;
            let m = w.to_mlp()?;
            if m.input_dim() != STATE_DIM || m.output_dim() != ACTION_DIM {
                return Err(PolicyRejected::Shape {
                    got_in: m.input_dim(),
                    got_out: m.output_dim(),
                });
            }
            let have = self
                .pending
                .as_ref()
                .map(|p| p.0)
                .or(self.version())
                .unwrap_or(0);
            if w.version <= have {
                return Err(PolicyRejected::Old {
                    got: w.version,
                    have,
                });
            }
            Ok((w.version, m, w))
        })();
        match res {
            Ok((v, m, w)) => {
                // Kept on disk now, on receipt, not at the swap: the fsync takes
                // milliseconds and the swap runs inside a control tick.
                if let Some(path) = &self.store {
                    if let Err(e) = store_atomically(path, &w) {
                        tracing::warn!(path = %path.display(), "could not keep policy on disk: {e}");
                    }
                }
                self.pending = Some((v, m, w));
                Ok(v)
            }
            Err(e) => {
                self.rejected += 1;
                Err(e)
            }
        }
    }

    /// Called between control ticks: puts a pending policy in use (a move, no I/O).
    pub fn swap(&mut self) -> Option<u64> {
        let (v, m, _) = self.pending.take()?;
        self.active = Some((v, m));
        self.swaps += 1;
        Some(v)
    }
}

fn store_atomically(path: &std::path::Path, w: &PolicyWeights) -> std::io::Result<()> {
    use std::io::Write;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(&serde_json::to_vec(w).map_err(std::io::Error::other)?)?;
    f.sync_all()?;
    std::fs::rename(tmp, path)
}

/// How long a policy may hold the robot still against the plan before it is
/// benched, s. The operator's own stops mid-route (nurse station 4–8 s, a door)
/// are shorter; an immature policy that learnt "stop" is not.
pub const STALL_FALLBACK_S: f64 = 20.0;
/// Below this the robot counts as held still, m/s.
const STALL_SPEED_MPS: f64 = 0.05;
/// The plan counts as "go" from this speed, m/s.
const STALL_PLAN_MPS: f64 = 0.3;

/// Benches a policy that stalls the robot (module doc). Pure: the agent feeds
/// it every control tick.
#[derive(Debug, Clone, Default)]
pub struct StallGuard {
    held_s: f64,
    benched: Option<u64>,
    /// Policies benched so far.
    pub trips: u64,
}

impl StallGuard {
    /// A guard that already benches `version` (from a previous run).
    pub fn resume(version: Option<u64>) -> Self {
        StallGuard {
            benched: version,
            ..StallGuard::default()
        }
    }

    /// One tick of `dt_s` under policy `version`: the speed the policy asks for,
    /// the plan's, the measured one, and whether a safety limit (or anything
    /// else but the policy) holds the robot. Returns true when it benches now.
    pub fn observe(
        &mut self,
        version: u64,
        dt_s: f64,
        v_policy_mps: f64,
        v_plan_mps: f64,
        v_mps: f64,
        held_by_other: bool,
    ) -> bool {
        if self.benched == Some(version) {
            return false;
        }
        let stalled = v_policy_mps < STALL_SPEED_MPS
            && v_mps.abs() < STALL_SPEED_MPS
            && v_plan_mps >= STALL_PLAN_MPS
            && !held_by_other;
        self.held_s = if stalled { self.held_s + dt_s } else { 0.0 };
        if self.held_s >= STALL_FALLBACK_S {
            self.benched = Some(version);
            self.held_s = 0.0;
            self.trips += 1;
            return true;
        }
        false
    }

    /// Is `version` benched (SPID drives instead)?
    pub fn benched(&self, version: Option<u64>) -> bool {
        version.is_some() && self.benched == version
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ward_proto::TrainingStats;
    use ward_rl::Activation;

    fn update(version: u64, sizes: &[usize]) -> PolicyUpdate {
        let mut rng = ChaCha8Rng::seed_from_u64(version);
        let acts: Vec<Activation> = (1..sizes.len())
            .map(|i| {
                if i + 1 == sizes.len() {
                    Activation::Tanh
                } else {
                    Activation::Relu
                }
            })
            .collect();
        let mlp = Mlp::new(sizes, &acts, &mut rng).expect("net");
        PolicyWeights::from_mlp(version, &mlp).to_update(TrainingStats::default())
    }

    #[test]
    fn only_valid_newer_policies_are_swapped_in_and_kept_on_disk() {
        let dir = std::env::temp_dir().join(format!("ward-policy-test-{}", std::process::id()));
        let store = dir.join("policy.json");
        let _ = std::fs::remove_file(&store);
        let mut slot = PolicySlot::new(Some(store.clone()));
        assert_eq!(
            slot.version(),
            None,
            "no policy: the robot falls back to SPID"
        );
        let good = update(1, &[STATE_DIM, 40, 40, ACTION_DIM]);
        assert_eq!(slot.offer(&good), Ok(1));
        assert_eq!(
            slot.version(),
            None,
            "not in use before the swap between ticks"
        );
        assert_eq!(slot.swap(), Some(1));
        assert_eq!(slot.version(), Some(1));

        let mut tampered = update(2, &[STATE_DIM, 40, 40, ACTION_DIM]);
        tampered.params[0] += 0.5;
        assert!(matches!(
            slot.offer(&tampered),
            Err(PolicyRejected::Invalid(PolicyError::Checksum))
        ));
        assert!(matches!(
            slot.offer(&update(3, &[8, 40, 1])),
            Err(PolicyRejected::Shape { .. })
        ));
        assert!(matches!(
            slot.offer(&update(1, &[STATE_DIM, 40, 40, ACTION_DIM])),
            Err(PolicyRejected::Old { .. })
        ));
        assert_eq!(slot.swap(), None);
        assert_eq!(
            slot.version(),
            Some(1),
            "rejections leave the good policy in use"
        );
        assert_eq!(slot.rejected, 3);

        // After a restart the last good policy is back.
        let again = PolicySlot::new(Some(store.clone()));
        assert_eq!(again.version(), Some(1));
        let _ = std::fs::remove_dir_all(&dir);
    }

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
    fn a_policy_that_stalls_the_robot_is_benched_until_the_next_version() {
        let mut g = StallGuard::default();
        let tick = 0.1;
        // Stopped by a person (safety limit): never the policy's fault.
        for _ in 0..400 {
            assert!(!g.observe(1, tick, 0.0, 0.8, 0.0, true));
        }
        // Operator-like pause of 8 s, then driving: not benched.
        for _ in 0..80 {
            assert!(!g.observe(1, tick, 0.0, 0.8, 0.0, false));
        }
        assert!(!g.observe(1, tick, 0.7, 0.8, 0.6, false));
        assert!(!g.benched(Some(1)));
        // Held still against a go plan for 20 s: benched once.
        let mut tripped = 0;
        for _ in 0..400 {
            tripped += g.observe(1, tick, 0.01, 0.8, 0.0, false) as u32;
        }
        assert_eq!((tripped, g.trips), (1, 1));
        assert!(g.benched(Some(1)) && !g.benched(Some(2)) && !g.benched(None));
        // A restarted agent remembers it.
        let dir = std::env::temp_dir().join(format!("ward-bench-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let slot = PolicySlot::new(Some(dir.join("policy.json")));
        assert_eq!(slot.benched(), None);
        slot.remember_benched(1);
        let again = StallGuard::resume(PolicySlot::new(Some(dir.join("policy.json"))).benched());
        assert!(again.benched(Some(1)) && !again.benched(Some(2)));
        let _ = std::fs::remove_dir_all(&dir);
        // The plan says stop (dwell, end of route): a standstill is right.
        let mut h = StallGuard::default();
        for _ in 0..400 {
            assert!(!h.observe(1, tick, 0.0, 0.1, 0.0, false));
        }
    }
}
