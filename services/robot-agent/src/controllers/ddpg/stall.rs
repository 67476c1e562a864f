//! [`StallGuard`]: the runtime check on a learned policy. One that holds the
//! robot still against the plan for [`STALL_FALLBACK_S`] with nothing else in
//! the way is benched, and SPID drives until the learner sends another
//! version. Pure: the controller feeds it every control tick.

/// How long a policy may hold the robot still against the plan before it is
/// benched, s. The operator's own stops mid-route (nurse station 4–8 s, a door)
/// are shorter; an immature policy that learnt "stop" is not.
pub const STALL_FALLBACK_S: f64 = 20.0;
/// Below this the robot counts as held still, m/s.
const STALL_SPEED_MPS: f64 = 0.05;
/// The plan counts as "go" from this speed, m/s.
const STALL_PLAN_MPS: f64 = 0.3;

/// Benches a policy that stalls the robot (module doc).
#[derive(Debug, Clone, Default)]
pub struct StallGuard {
    held_s: f64,
    /// The version `held_s` was counted under: a new version starts from 0.
    held_version: Option<u64>,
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
        if self.held_version != Some(version) {
            self.held_version = Some(version);
            self.held_s = 0.0;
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
    use super::super::policy_slot::PolicySlot;
    use super::*;

    #[test]
    fn a_new_version_gets_its_own_time_before_it_is_benched() {
        let mut g = StallGuard::default();
        let tick = 0.1;
        // 19 s held still under version 1, then version 2 arrives and holds still too.
        for _ in 0..190 {
            assert!(!g.observe(1, tick, 0.0, 0.8, 0.0, false));
        }
        for _ in 0..199 {
            assert!(
                !g.observe(2, tick, 0.0, 0.8, 0.0, false),
                "benched on version 1's time"
            );
        }
        assert!(
            g.observe(2, tick, 0.0, 0.8, 0.0, false),
            "benched after 20 s of its own"
        );
        assert!(g.benched(Some(2)) && !g.benched(Some(1)));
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
