//! Shared, lock-free counters: rejected messages by reason (SPEC §7) and
//! simple named event counts. Handles are cheap clones, so a test or a metrics
//! endpoint can read what a running task counts.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use ward_proto::{DecodeError, RejectReason};

/// A shared monotonic counter.
#[derive(Debug, Clone, Default)]
pub struct Counter(Arc<AtomicU64>);

impl Counter {
    pub fn inc(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, Ordering::Relaxed);
    }
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// Messages a task refused, by [`RejectReason`].
#[derive(Debug, Clone, Default)]
pub struct Rejections {
    counts: Arc<[AtomicU64; RejectReason::ALL.len()]>,
}

impl Rejections {
    fn slot(reason: RejectReason) -> usize {
        RejectReason::ALL
            .iter()
            .position(|r| *r == reason)
            .unwrap_or(0)
    }

    /// Counts and logs a rejection. `who` names the task, `key` where it came from.
    pub fn reject(&self, who: &str, key: &str, err: &DecodeError) {
        self.reject_reason(who, key, err.reason(), &err.to_string());
    }

    /// Counts a rejection under `reason` (also those that are not decode errors, e.g. sequence).
    pub fn reject_reason(&self, who: &str, key: &str, reason: RejectReason, why: &str) {
        let n = self.counts[Self::slot(reason)].fetch_add(1, Ordering::Relaxed) + 1;
        crate::metrics::global()
            .rejections
            .get_or_create(&crate::metrics::RejectLabels {
                service: who.to_string(),
                key_kind: crate::metrics::key_kind(key),
                reason: reason.as_str(),
            })
            .inc();
        // Log the first few of each reason in full, then every 1000th, so a
        // flood of garbage cannot flood the log too.
        if n <= 5 || n % 1000 == 0 {
            tracing::warn!(
                task = who,
                key,
                reason = reason.as_str(),
                count = n,
                "rejected message: {why}"
            );
        }
    }

    pub fn get(&self, reason: RejectReason) -> u64 {
        self.counts[Self::slot(reason)].load(Ordering::Relaxed)
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().map(|c| c.load(Ordering::Relaxed)).sum()
    }

    /// `(reason, count)` for every reason, zeros included.
    pub fn snapshot(&self) -> Vec<(RejectReason, u64)> {
        RejectReason::ALL
            .iter()
            .map(|r| (*r, self.get(*r)))
            .collect()
    }
}
