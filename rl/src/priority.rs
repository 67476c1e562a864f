//! Prioritised replay (Schaul et al. 2016, "proportional" variant): a sum tree over the
//! replay slots so a slot is drawn with probability P(i) = pᵢ / Σp, pᵢ = (|δᵢ| + ε)^α, in
//! O(log N), and the importance weights wᵢ = (N · P(i))^−β / maxⱼ wⱼ that undo the bias of
//! that sampling in the critic's loss.
//!
//! Why it is here: on the paper's route the transitions that decide a control error (the
//! first second of a departure, a few in a thousand) are exactly the ones with the largest
//! TD error; uniform replay gives them as many updates as the cruise around them.

use serde::{Deserialize, Serialize};

/// Constants of prioritised replay (Schaul et al. 2016, Table 3: α 0.6, β 0.4 → 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PriorityConfig {
    /// How strongly the priority shapes sampling (0: uniform).
    pub alpha: f64,
    /// Importance-sampling correction at the start; annealed linearly to 1 over
    /// `beta_anneal_updates`.
    pub beta0: f64,
    pub beta_anneal_updates: u64,
    /// Added to |δ| so no slot's probability is 0.
    pub eps: f64,
}

impl Default for PriorityConfig {
    fn default() -> Self {
        Self {
            alpha: 0.6,
            beta0: 0.4,
            beta_anneal_updates: 100_000,
            eps: 1e-3,
        }
    }
}

impl PriorityConfig {
    /// β after `updates` gradient updates.
    pub fn beta(&self, updates: u64) -> f64 {
        let f = (updates as f64 / self.beta_anneal_updates.max(1) as f64).min(1.0);
        self.beta0 + (1.0 - self.beta0) * f
    }
}

/// Binary sum tree over `capacity` leaves (rounded up to a power of two).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SumTree {
    leaves: usize,
    /// Node k has children 2k and 2k+1; leaves at `leaves..2·leaves`; node 1 is the root.
    nodes: Vec<f64>,
    /// Largest priority ever set: new slots get it, so each is replayed at least once soon.
    max_priority: f64,
}

impl SumTree {
    pub fn new(capacity: usize) -> Self {
        let leaves = capacity.max(1).next_power_of_two();
        Self {
            leaves,
            nodes: vec![0.0; 2 * leaves],
            max_priority: 1.0,
        }
    }

    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    pub fn max_priority(&self) -> f64 {
        self.max_priority
    }

    pub fn get(&self, slot: usize) -> f64 {
        self.nodes[self.leaves + slot]
    }

    /// Set slot's priority (already raised to α); non-finite or negative counts as 0.
    pub fn set(&mut self, slot: usize, p: f64) {
        let p = if p.is_finite() && p > 0.0 { p } else { 0.0 };
        self.max_priority = self.max_priority.max(p);
        let mut k = self.leaves + slot;
        self.nodes[k] = p;
        while k > 1 {
            k /= 2;
            self.nodes[k] = self.nodes[2 * k] + self.nodes[2 * k + 1];
        }
    }

    /// The slot whose cumulative-priority interval holds `u` ∈ [0, total).
    pub fn find(&self, u: f64) -> usize {
        let mut u = u.clamp(0.0, self.total());
        let mut k = 1;
        while k < self.leaves {
            let left = self.nodes[2 * k];
            if u < left || self.nodes[2 * k + 1] <= 0.0 {
                k *= 2;
            } else {
                u -= left;
                k = 2 * k + 1;
            }
        }
        k - self.leaves
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_and_finds_by_cumulative_priority() {
        let mut t = SumTree::new(5); // 8 leaves
        for (i, p) in [1.0, 0.0, 3.0, 2.0, 4.0].into_iter().enumerate() {
            t.set(i, p);
        }
        assert_eq!(t.total(), 10.0);
        // Intervals: 0:[0,1) 2:[1,4) 3:[4,6) 4:[6,10).
        let found: Vec<usize> = [0.0, 0.99, 1.0, 3.99, 4.0, 5.5, 6.0, 9.99]
            .iter()
            .map(|&u| t.find(u))
            .collect();
        assert_eq!(found, vec![0, 0, 2, 2, 3, 3, 4, 4]);
        // The upper edge and beyond land on the last non-empty slot, never an empty one.
        assert_eq!(t.find(10.0), 4);
        assert_eq!(t.find(1e9), 4);
        t.set(4, f64::NAN);
        assert_eq!(t.total(), 6.0);
        assert_eq!(t.find(5.99), 3);
        assert_eq!(t.max_priority(), 4.0);
    }

    #[test]
    fn beta_anneals_to_one() {
        let c = PriorityConfig::default();
        assert_eq!(c.beta(0), 0.4);
        assert!((c.beta(50_000) - 0.7).abs() < 1e-12);
        assert_eq!(c.beta(10_000_000), 1.0);
    }
}
