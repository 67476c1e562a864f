//! Replay buffer with the paper's weighted storage (SPEC §4, Algorithm 1 line 10, eq. 10).
//!
//! Fixed-dimension ring buffer of (s, a, r, s', done) kept in flat `f32` arrays; uniform,
//! seeded sampling writes straight into a preallocated [`Batch`] (column per sample), so
//! sampling allocates nothing.
//!
//! **Weighting.** The paper stores a transition taken at speed v *m* times so low-speed
//! experience (where control errors concentrate) is sampled more often. Two formulas exist:
//! * [`Weighting::Algorithm1`]: m = ⌊√(175/(v+12))⌋ (Algorithm 1, line 10). m ≥ 2 exactly
//!   for v ≤ 31.75 cm/s, which matches the paper's 30 cm/s low/high-speed split (§5).
//! * [`Weighting::Eq10`]: m = ⌊√(125/(v+10))⌋ (eq. 10). Eq. 10 prints no rounding, but a
//!   count must be an integer; we **floor**, the operator Algorithm 1 applies to the same
//!   expression, so the two variants differ only in their constants (rounding to nearest
//!   would instead double every sample below 45.6 cm/s).
//! * [`Weighting::None`]: m = 1 (plain replay, the paper's Table 2 baseline).
//!
//! v is in **cm/s** (the paper's units); callers with SI speeds multiply by 100. The
//! magnitude |v| is used (reversing is as slow as driving forward slowly) and m ≥ 1 always.

use crate::priority::{PriorityConfig, SumTree};
use crate::{check_dim, RlError};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How many copies of a transition to store.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Weighting {
    None,
    Algorithm1,
    Eq10,
}

impl Weighting {
    /// Copies m for a transition at speed `v_cms` (cm/s).
    pub fn copies(self, v_cms: f32) -> Result<usize, RlError> {
        if !v_cms.is_finite() {
            return Err(RlError::NonFinite("replay weighting speed"));
        }
        let v = v_cms.abs() as f64;
        let m = match self {
            Weighting::None => 1.0,
            Weighting::Algorithm1 => (175.0 / (v + 12.0)).sqrt().floor(),
            Weighting::Eq10 => (125.0 / (v + 10.0)).sqrt().floor(),
        };
        Ok((m as usize).max(1))
    }
}

/// One transition, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    pub s: &'a [f32],
    pub a: &'a [f32],
    pub r: f32,
    pub s2: &'a [f32],
    /// True terminal (not time-limit truncation): cuts the bootstrap in eq. 4.
    pub done: bool,
}

/// A sampled minibatch, one column per sample.
#[derive(Clone, Debug)]
pub struct Batch {
    pub s: DMatrix<f32>,
    pub a: DMatrix<f32>,
    pub r: DMatrix<f32>,
    pub s2: DMatrix<f32>,
    pub done: DMatrix<f32>,
}

impl Batch {
    pub fn new(state_dim: usize, action_dim: usize, batch: usize) -> Self {
        Self {
            s: DMatrix::zeros(state_dim, batch),
            a: DMatrix::zeros(action_dim, batch),
            r: DMatrix::zeros(1, batch),
            s2: DMatrix::zeros(state_dim, batch),
            done: DMatrix::zeros(1, batch),
        }
    }
    pub fn size(&self) -> usize {
        self.s.ncols()
    }
}

/// Ring buffer of transitions.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReplayBuffer {
    state_dim: usize,
    action_dim: usize,
    capacity: usize,
    s: Vec<f32>,
    a: Vec<f32>,
    r: Vec<f32>,
    s2: Vec<f32>,
    done: Vec<f32>,
    head: usize,
    len: usize,
    rng: ChaCha8Rng,
    /// Prioritised replay's sum tree over the slots, when enabled.
    #[serde(default)]
    priorities: Option<SumTree>,
}

impl ReplayBuffer {
    pub fn new(
        state_dim: usize,
        action_dim: usize,
        capacity: usize,
        seed: u64,
    ) -> Result<Self, RlError> {
        if state_dim == 0 || action_dim == 0 || capacity == 0 {
            return Err(RlError::Config(
                "replay dims and capacity must be > 0".into(),
            ));
        }
        Ok(Self {
            state_dim,
            action_dim,
            capacity,
            s: vec![0.0; capacity * state_dim],
            a: vec![0.0; capacity * action_dim],
            r: vec![0.0; capacity],
            s2: vec![0.0; capacity * state_dim],
            done: vec![0.0; capacity],
            head: 0,
            len: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            priorities: None,
        })
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn check(&self, t: &Transition) -> Result<(), RlError> {
        check_dim("transition s", self.state_dim, t.s.len())?;
        check_dim("transition a", self.action_dim, t.a.len())?;
        check_dim("transition s'", self.state_dim, t.s2.len())?;
        let finite = t.s.iter().chain(t.a).chain(t.s2).all(|x| x.is_finite()) && t.r.is_finite();
        if finite {
            Ok(())
        } else {
            // A NaN in the buffer would poison every later update: reject at the door.
            Err(RlError::NonFinite("transition"))
        }
    }

    /// Store one copy (overwrites the oldest when full).
    pub fn push(&mut self, t: Transition) -> Result<(), RlError> {
        self.check(&t)?;
        self.push_unchecked(&t);
        Ok(())
    }

    /// Store `weighting.copies(v_cms)` copies; returns how many were stored.
    pub fn push_weighted(
        &mut self,
        t: Transition,
        weighting: Weighting,
        v_cms: f32,
    ) -> Result<usize, RlError> {
        self.check(&t)?;
        let m = weighting.copies(v_cms)?;
        for _ in 0..m {
            self.push_unchecked(&t);
        }
        Ok(m)
    }

    fn push_unchecked(&mut self, t: &Transition) {
        let (i, sd, ad) = (self.head, self.state_dim, self.action_dim);
        self.s[i * sd..(i + 1) * sd].copy_from_slice(t.s);
        self.a[i * ad..(i + 1) * ad].copy_from_slice(t.a);
        self.s2[i * sd..(i + 1) * sd].copy_from_slice(t.s2);
        self.r[i] = t.r;
        self.done[i] = if t.done { 1.0 } else { 0.0 };
        if let Some(t) = self.priorities.as_mut() {
            t.set(i, t.max_priority());
        }
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Switch to prioritised sampling ([`crate::priority`]); stored slots start at the
    /// top priority so each is replayed soon. Idempotent.
    pub fn enable_priorities(&mut self) {
        if self.priorities.is_none() {
            let mut t = SumTree::new(self.capacity);
            for i in 0..self.len {
                t.set(i, t.max_priority());
            }
            self.priorities = Some(t);
        }
    }

    pub fn prioritized(&self) -> bool {
        self.priorities.is_some()
    }

    fn copy_slot(&self, i: usize, j: usize, batch: &mut Batch) {
        let (sd, ad) = (self.state_dim, self.action_dim);
        batch
            .s
            .column_mut(j)
            .copy_from_slice(&self.s[i * sd..(i + 1) * sd]);
        batch
            .a
            .column_mut(j)
            .copy_from_slice(&self.a[i * ad..(i + 1) * ad]);
        batch
            .s2
            .column_mut(j)
            .copy_from_slice(&self.s2[i * sd..(i + 1) * sd]);
        batch.r[(0, j)] = self.r[i];
        batch.done[(0, j)] = self.done[i];
    }

    fn check_batch(&self, batch: &Batch) -> Result<(), RlError> {
        if self.len == 0 {
            return Err(RlError::NotEnoughSamples {
                have: self.len,
                need: 1,
            });
        }
        check_dim("batch s rows", self.state_dim, batch.s.nrows())?;
        check_dim("batch a rows", self.action_dim, batch.a.nrows())?;
        check_dim("batch s' rows", self.state_dim, batch.s2.nrows())
    }

    /// Proportional prioritised sample (stratified over the cumulative priority) into
    /// `batch`; `slots[j]` is the slot of column j and `weights[j]` its importance weight
    /// (N·P(i))^−β, divided by the batch's largest. Uniform (weights 1) when not enabled.
    pub fn sample_prioritized_into(
        &mut self,
        batch: &mut Batch,
        beta: f64,
        slots: &mut [usize],
        weights: &mut [f32],
    ) -> Result<(), RlError> {
        self.check_batch(batch)?;
        let n = batch.size();
        check_dim("priority slots", n, slots.len())?;
        check_dim("priority weights", n, weights.len())?;
        let total = self.priorities.as_ref().map_or(0.0, |t| t.total());
        if total <= 0.0 || !total.is_finite() {
            for j in 0..n {
                slots[j] = self.rng.random_range(0..self.len);
                weights[j] = 1.0;
                self.copy_slot(slots[j], j, batch);
            }
            return Ok(());
        }
        let seg = total / n as f64;
        let mut w_max = 0f64;
        for j in 0..n {
            let u = (j as f64 + self.rng.random::<f64>()) * seg;
            let (i, p) = match self.priorities.as_ref() {
                Some(t) => {
                    let i = t.find(u).min(self.len - 1);
                    (i, t.get(i))
                }
                None => unreachable!("total > 0 needs the tree"),
            };
            let prob = (p / total).max(f64::MIN_POSITIVE);
            let w = (self.len as f64 * prob).powf(-beta);
            w_max = w_max.max(w);
            slots[j] = i;
            weights[j] = w as f32;
            self.copy_slot(i, j, batch);
        }
        for w in weights.iter_mut() {
            *w = (f64::from(*w) / w_max) as f32;
        }
        Ok(())
    }

    /// New priorities (|δ| + ε)^α for the slots of the last prioritised sample.
    pub fn update_priorities(&mut self, slots: &[usize], td_abs: &[f32], cfg: &PriorityConfig) {
        if let Some(t) = self.priorities.as_mut() {
            for (&i, &d) in slots.iter().zip(td_abs) {
                t.set(i, (f64::from(d).abs() + cfg.eps).powf(cfg.alpha));
            }
        }
    }

    /// Uniform sample with replacement into `batch` (its column count is the batch size).
    pub fn sample_into(&mut self, batch: &mut Batch) -> Result<(), RlError> {
        self.check_batch(batch)?;
        for j in 0..batch.size() {
            let i = self.rng.random_range(0..self.len);
            self.copy_slot(i, j, batch);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_hand_computed() {
        // Algorithm 1: ⌊√(175/(v+12))⌋. v=0: √14.58=3.82→3; v=10: √7.95=2.82→2;
        // v=30: √4.17=2.04→2; v=100: √1.5625=1.25→1.
        let alg1: Vec<usize> = [0.0, 10.0, 30.0, 100.0]
            .iter()
            .map(|&v| Weighting::Algorithm1.copies(v).unwrap())
            .collect();
        assert_eq!(alg1, vec![3, 2, 2, 1]);
        // Eq. 10 (floored): ⌊√(125/(v+10))⌋. v=0: √12.5=3.54→3; v=10: √6.25=2.5→2;
        // v=30: √3.125=1.77→1; v=100: √1.136=1.07→1.
        let eq10: Vec<usize> = [0.0, 10.0, 30.0, 100.0]
            .iter()
            .map(|&v| Weighting::Eq10.copies(v).unwrap())
            .collect();
        assert_eq!(eq10, vec![3, 2, 1, 1]);
        assert_eq!(Weighting::None.copies(0.0).unwrap(), 1);
        // m ≥ 1 at any speed, negative speeds use |v|.
        assert_eq!(Weighting::Algorithm1.copies(1e6).unwrap(), 1);
        assert_eq!(Weighting::Algorithm1.copies(-10.0).unwrap(), 2);
        assert!(Weighting::Eq10.copies(f32::NAN).is_err());
    }

    #[test]
    fn ring_buffer_push_weighted_and_sample() {
        let mut rb = ReplayBuffer::new(2, 1, 5, 7).unwrap();
        let t = Transition {
            s: &[1.0, 2.0],
            a: &[0.5],
            r: -1.0,
            s2: &[3.0, 4.0],
            done: false,
        };
        assert_eq!(rb.push_weighted(t, Weighting::Algorithm1, 0.0).unwrap(), 3);
        assert_eq!(rb.len(), 3);
        let t2 = Transition {
            s: &[9.0, 9.0],
            a: &[-0.5],
            r: 2.0,
            s2: &[8.0, 8.0],
            done: true,
        };
        rb.push_weighted(t2, Weighting::Algorithm1, 10.0).unwrap();
        rb.push(t2).unwrap();
        assert_eq!(rb.len(), 5); // full, next push overwrites the oldest
        rb.push(t2).unwrap();
        assert_eq!(rb.len(), 5);
        let mut b = Batch::new(2, 1, 64);
        rb.sample_into(&mut b).unwrap();
        let n_t2 = (0..64).filter(|&j| b.done[(0, j)] == 1.0).count();
        for j in 0..64 {
            if b.done[(0, j)] == 1.0 {
                assert_eq!(
                    (b.s[(0, j)], b.a[(0, j)], b.r[(0, j)], b.s2[(1, j)]),
                    (9.0, -0.5, 2.0, 8.0)
                );
            } else {
                assert_eq!(
                    (b.s[(1, j)], b.a[(0, j)], b.r[(0, j)], b.s2[(0, j)]),
                    (2.0, 0.5, -1.0, 3.0)
                );
            }
        }
        assert!(n_t2 > 32, "4 of 5 slots hold t2, got {n_t2}/64");
        // Wrong dims and NaNs are rejected.
        assert!(rb.push(Transition { s: &[1.0], ..t }).is_err());
        assert!(rb.push(Transition { r: f32::NAN, ..t }).is_err());
    }

    /// A one-dimensional transition whose every field is `x`.
    fn push_x(rb: &mut ReplayBuffer, x: f32) {
        let x = [x];
        rb.push(Transition {
            s: &x,
            a: &x,
            r: 0.0,
            s2: &x,
            done: false,
        })
        .unwrap();
    }

    #[test]
    fn sampling_is_deterministic_for_a_seed() {
        let fill = |seed| {
            let mut rb = ReplayBuffer::new(1, 1, 100, seed).unwrap();
            for i in 0..100 {
                push_x(&mut rb, i as f32);
            }
            let mut b = Batch::new(1, 1, 16);
            rb.sample_into(&mut b).unwrap();
            b.s
        };
        assert_eq!(fill(3), fill(3));
        assert_ne!(fill(3), fill(4));
    }

    #[test]
    fn prioritised_sampling_follows_priorities_and_weights_undo_it() {
        let mut rb = ReplayBuffer::new(1, 1, 4, 9).unwrap();
        for i in 0..4 {
            push_x(&mut rb, i as f32);
        }
        rb.enable_priorities();
        let cfg = PriorityConfig {
            alpha: 1.0,
            eps: 0.0,
            ..PriorityConfig::default()
        };
        // |δ| 1, 1, 1, 7: slot 3 holds 70 % of the mass.
        rb.update_priorities(&[0, 1, 2, 3], &[1.0, -1.0, 1.0, 7.0], &cfg);
        let n = 64;
        let mut b = Batch::new(1, 1, n);
        let (mut slots, mut w) = (vec![0; n], vec![0.0; n]);
        let mut hits = [0usize; 4];
        for _ in 0..100 {
            rb.sample_prioritized_into(&mut b, 1.0, &mut slots, &mut w)
                .unwrap();
            for j in 0..n {
                assert_eq!(b.s[(0, j)], slots[j] as f32, "column j holds slot j's data");
                hits[slots[j]] += 1;
            }
        }
        let f3 = hits[3] as f64 / 6400.0;
        assert!((f3 - 0.7).abs() < 0.03, "slot 3 drawn {f3}, want 0.7");
        assert!(hits[..3].iter().all(|&h| h > 500), "{hits:?}");
        // β = 1: w ∝ 1/P, normalised by the largest (a 0.1-probability slot): 0.1/0.7.
        let j3 = slots.iter().position(|&s| s == 3).unwrap();
        let j0 = slots.iter().position(|&s| s != 3).unwrap();
        assert!((w[j3] - 1.0 / 7.0).abs() < 1e-6, "{}", w[j3]);
        assert_eq!(w[j0], 1.0);
        // A new transition enters at the top priority seen (7), and a plain buffer ignores
        // priority updates and samples with weight 1.
        push_x(&mut rb, 9.0);
        let tree = rb.priorities.as_ref().unwrap();
        assert_eq!(
            (tree.get(0), tree.total()),
            (7.0, 16.0),
            "the ring overwrote slot 0"
        );
        let mut plain = ReplayBuffer::new(1, 1, 4, 9).unwrap();
        push_x(&mut plain, 1.0);
        plain.update_priorities(&[0], &[5.0], &cfg);
        plain
            .sample_prioritized_into(&mut b, 0.4, &mut slots, &mut w)
            .unwrap();
        assert!(w.iter().all(|&x| x == 1.0) && slots.iter().all(|&s| s == 0));
        assert!(rb
            .sample_prioritized_into(&mut b, 1.0, &mut slots[..3], &mut w)
            .is_err());
    }
}
