//! `DelayLine<T>`: the deterministic queue that holds each payload until its
//! release time, under a [`DelayProfile`].

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};
use std::fmt;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp, StandardNormal};

use super::*;

/// Why a message was not scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum LossReason {
    /// Random loss (`DelayProfile::loss`).
    Loss,
    /// Sent while the link was down.
    Outage,
    /// The send time was not a finite number; nothing sensible to schedule.
    InvalidTime,
}

/// What happened to a pushed message.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Delivery {
    Scheduled { release_at_s: f64 },
    Lost { reason: LossReason },
}

/// Running totals of a `DelayLine`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct DelayCounters {
    pub sent: u64,
    pub delivered: u64,
    pub lost_random: u64,
    pub lost_outage: u64,
    pub rejected_invalid_time: u64,
}

struct Pending<T> {
    release_at_s: f64,
    seq: u64,
    item: T,
}

// Min-heap order on (release time, push order): BinaryHeap is a max-heap, so
// the comparison is reversed. `total_cmp` is safe: release times are finite.
impl<T> Ord for Pending<T> {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .release_at_s
            .total_cmp(&self.release_at_s)
            .then_with(|| other.seq.cmp(&self.seq))
    }
}
impl<T> PartialOrd for Pending<T> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl<T> PartialEq for Pending<T> {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl<T> Eq for Pending<T> {}

/// Lazily generated Poisson spike windows.
#[derive(Debug, Clone)]
struct SpikeTrain {
    /// Start of the next window not yet generated, s.
    next_start_s: f64,
    /// Generated windows `[start, end)` that may still matter.
    windows: VecDeque<(f64, f64)>,
    started: bool,
}

/// A one-direction delayed link holding payloads of type `T`.
pub struct DelayLine<T> {
    profile: DelayProfile,
    rng: ChaCha8Rng,
    heap: BinaryHeap<Pending<T>>,
    next_seq: u64,
    /// Latest release scheduled so far (FIFO floor when `reorder` is false).
    last_release_s: f64,
    spikes: SpikeTrain,
    counters: DelayCounters,
}

impl<T> DelayLine<T> {
    /// A line with its own RNG stream seeded from `seed` (see `crate::rng::stream`).
    pub fn new(profile: DelayProfile, seed: u64) -> Result<Self, NetemError> {
        Self::with_rng(profile, crate::rng::stream(seed, "netem"))
    }

    pub fn with_rng(profile: DelayProfile, rng: ChaCha8Rng) -> Result<Self, NetemError> {
        profile.validate()?;
        Ok(Self {
            profile,
            rng,
            heap: BinaryHeap::new(),
            next_seq: 0,
            last_release_s: f64::NEG_INFINITY,
            spikes: SpikeTrain {
                next_start_s: 0.0,
                windows: VecDeque::new(),
                started: false,
            },
            counters: DelayCounters::default(),
        })
    }

    pub fn profile(&self) -> &DelayProfile {
        &self.profile
    }

    pub fn counters(&self) -> DelayCounters {
        self.counters
    }

    /// Messages scheduled but not yet released.
    pub fn pending(&self) -> usize {
        self.heap.len()
    }

    /// Release time of the earliest pending message, if any.
    pub fn next_release_s(&self) -> Option<f64> {
        self.heap.peek().map(|p| p.release_at_s)
    }

    fn in_spike(&mut self, t_s: f64) -> Option<f64> {
        let spikes = self.profile.spikes.clone()?;
        if spikes.rate_per_s <= 0.0 || spikes.length_s <= 0.0 || spikes.extra_s <= 0.0 {
            return None;
        }
        let exp = Exp::new(spikes.rate_per_s).ok()?;
        let train = &mut self.spikes;
        if !train.started {
            // The first episode is one inter-arrival after t = 0 (or after the
            // first query, whichever is earlier) so trials starting at any time work.
            train.started = true;
            train.next_start_s = t_s.min(0.0) + exp.sample(&mut self.rng);
        }
        while train.next_start_s <= t_s {
            let start = train.next_start_s;
            train.windows.push_back((start, start + spikes.length_s));
            train.next_start_s = start + exp.sample(&mut self.rng);
        }
        while train
            .windows
            .front()
            .is_some_and(|w| w.1 < t_s - SPIKE_HISTORY_S)
        {
            train.windows.pop_front();
        }
        train
            .windows
            .iter()
            .any(|&(a, b)| t_s >= a && t_s < b)
            .then_some(spikes.extra_s)
    }

    /// One delay sample for a message sent at `t_s` (base + jitter + spike),
    /// clamped to `[0, MAX_DELAY_S]`. Advances the RNG and spike train.
    pub fn delay_at(&mut self, t_s: f64) -> f64 {
        let mut d = self.profile.base.at(t_s);
        if self.profile.jitter_s > 0.0 {
            d += self.profile.jitter_s * self.rng.sample::<f64, _>(StandardNormal);
        }
        if let Some(extra) = self.in_spike(t_s) {
            d += extra;
        }
        d.clamp(0.0, MAX_DELAY_S)
    }

    /// Offer a message sent at `sent_at_s`; it is scheduled or lost.
    pub fn push(&mut self, sent_at_s: f64, item: T) -> Delivery {
        if !sent_at_s.is_finite() {
            self.counters.rejected_invalid_time += 1;
            return Delivery::Lost {
                reason: LossReason::InvalidTime,
            };
        }
        self.counters.sent += 1;
        if self.profile.in_outage(sent_at_s) {
            self.counters.lost_outage += 1;
            return Delivery::Lost {
                reason: LossReason::Outage,
            };
        }
        if self.profile.loss > 0.0 && self.rng.random::<f64>() < self.profile.loss {
            self.counters.lost_random += 1;
            return Delivery::Lost {
                reason: LossReason::Loss,
            };
        }
        let mut release_at_s = sent_at_s + self.delay_at(sent_at_s);
        if !self.profile.reorder {
            // FIFO link: a message never overtakes an earlier one.
            release_at_s = release_at_s.max(self.last_release_s);
        }
        self.last_release_s = self.last_release_s.max(release_at_s);
        let seq = self.next_seq;
        self.next_seq += 1;
        self.heap.push(Pending {
            release_at_s,
            seq,
            item,
        });
        Delivery::Scheduled { release_at_s }
    }

    /// Move every message due at or before `now_s` into `out`, in release
    /// order (ties in push order).
    pub fn pop_due(&mut self, now_s: f64, out: &mut Vec<T>) {
        while self.heap.peek().is_some_and(|p| p.release_at_s <= now_s) {
            if let Some(p) = self.heap.pop() {
                self.counters.delivered += 1;
                out.push(p.item);
            }
        }
    }
}

impl<T> fmt::Debug for DelayLine<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DelayLine")
            .field("profile", &self.profile.to_string())
            .field("pending", &self.heap.len())
            .field("counters", &self.counters)
            .finish()
    }
}
