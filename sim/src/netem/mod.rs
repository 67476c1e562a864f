//! Network-delay injection core: a delay profile (base delay, jitter, spikes,
//! outages, loss, reordering), its compact CLI syntax, and `DelayLine<T>`, the
//! deterministic queue that holds each payload until its release time.
//! Generic over the payload so a gateway can forward raw bytes through it.
//!
//! No clock and no I/O: the caller passes send and "now" times in seconds.

mod line;
mod spec;

pub use line::{DelayCounters, DelayLine, Delivery, LossReason};

/// Largest delay the line will ever apply, s (twice the spec's 30 s worst case,
/// so spikes on top of a 30 s base still fit; anything larger is a config error).
pub const MAX_DELAY_S: f64 = 60.0;

/// Spike windows kept after the latest query time, s, so slightly
/// out-of-order send times still see the spikes they fell into.
const SPIKE_HISTORY_S: f64 = MAX_DELAY_S;

/// The delay every message gets before jitter and spikes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum DelayBase {
    Constant {
        delay_s: f64,
    },
    /// Linear from `from_s` to `to_s` over `[start_s, start_s + duration_s]`,
    /// flat outside it.
    Ramp {
        from_s: f64,
        to_s: f64,
        start_s: f64,
        duration_s: f64,
    },
    /// Each of `delays_s` in turn for `every_s`, from t = 0, over and over: one
    /// trial that meets every delay (a policy trained on it serves them all).
    Cycle {
        every_s: f64,
        delays_s: Vec<f64>,
    },
}

impl DelayBase {
    /// Base delay for a message sent at `t_s`, s.
    pub fn at(&self, t_s: f64) -> f64 {
        match *self {
            DelayBase::Constant { delay_s } => delay_s,
            DelayBase::Cycle {
                every_s,
                ref delays_s,
            } => {
                let n = delays_s.len();
                if n == 0 || !(every_s > 0.0) {
                    return delays_s.first().copied().unwrap_or(0.0);
                }
                let k = (t_s.max(0.0) / every_s).floor() as usize % n;
                delays_s[k]
            }
            DelayBase::Ramp {
                from_s,
                to_s,
                start_s,
                duration_s,
            } => {
                if t_s <= start_s {
                    from_s
                } else if duration_s <= 0.0 || t_s >= start_s + duration_s {
                    to_s
                } else {
                    from_s + (to_s - from_s) * (t_s - start_s) / duration_s
                }
            }
        }
    }
}

/// Delay spikes: episodes starting as a Poisson process (`rate_per_s`), each
/// adding `extra_s` to every message sent during its `length_s`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Spikes {
    pub rate_per_s: f64,
    pub extra_s: f64,
    pub length_s: f64,
}

/// Link down for `[start_s, start_s + duration_s)`: messages sent then are dropped.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Outage {
    pub start_s: f64,
    pub duration_s: f64,
}

impl Outage {
    pub fn contains(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.start_s + self.duration_s
    }
}

/// Everything that shapes one direction of a link.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DelayProfile {
    pub base: DelayBase,
    /// Std dev of Gaussian jitter added to the base, s (the total is truncated at 0).
    #[serde(default)]
    pub jitter_s: f64,
    #[serde(default)]
    pub spikes: Option<Spikes>,
    #[serde(default)]
    pub outages: Vec<Outage>,
    /// Probability that a message is lost at random, 0..1.
    #[serde(default)]
    pub loss: f64,
    /// Allow jitter to reorder messages; when false, delivery is FIFO.
    #[serde(default)]
    pub reorder: bool,
}

impl Default for DelayProfile {
    fn default() -> Self {
        Self::constant(0.0)
    }
}

/// Why a profile or a CLI spec was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetemError {
    #[error("empty delay spec")]
    Empty,
    #[error("unknown delay spec item `{0}` (expected a number, constant:, ramp:, cycle:, jitter:, loss:, spikes:, outage: or reorder)")]
    UnknownItem(String),
    #[error("`{item}` takes {expected} numeric field(s), got {got}")]
    Arity {
        item: String,
        expected: &'static str,
        got: usize,
    },
    #[error("`{value}` is not a number (in `{item}`)")]
    BadNumber { item: String, value: String },
    #[error("{field} = {value} is out of range ({range})")]
    OutOfRange {
        field: &'static str,
        value: f64,
        range: &'static str,
    },
    #[error("`{0}` given more than once")]
    Duplicate(&'static str),
}

fn check(field: &'static str, value: f64, ok: bool, range: &'static str) -> Result<(), NetemError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(NetemError::OutOfRange {
            field,
            value,
            range,
        })
    }
}

impl DelayProfile {
    /// A fixed delay, nothing else.
    pub fn constant(delay_s: f64) -> Self {
        Self {
            base: DelayBase::Constant { delay_s },
            jitter_s: 0.0,
            spikes: None,
            outages: Vec::new(),
            loss: 0.0,
            reorder: false,
        }
    }

    /// Check every field is finite and in range (profiles also come from config files).
    pub fn validate(&self) -> Result<(), NetemError> {
        let delay_range = "0..=60 s";
        match self.base {
            DelayBase::Constant { delay_s } => check(
                "delay_s",
                delay_s,
                (0.0..=MAX_DELAY_S).contains(&delay_s),
                delay_range,
            )?,
            DelayBase::Cycle {
                every_s,
                ref delays_s,
            } => {
                check("cycle every_s", every_s, every_s > 0.0, "> 0")?;
                if delays_s.is_empty() {
                    return Err(NetemError::Arity {
                        item: "cycle".into(),
                        expected: "2 or more",
                        got: 1,
                    });
                }
                for &d in delays_s {
                    check(
                        "cycle delay_s",
                        d,
                        (0.0..=MAX_DELAY_S).contains(&d),
                        delay_range,
                    )?;
                }
            }
            DelayBase::Ramp {
                from_s,
                to_s,
                start_s,
                duration_s,
            } => {
                check(
                    "ramp from_s",
                    from_s,
                    (0.0..=MAX_DELAY_S).contains(&from_s),
                    delay_range,
                )?;
                check(
                    "ramp to_s",
                    to_s,
                    (0.0..=MAX_DELAY_S).contains(&to_s),
                    delay_range,
                )?;
                check("ramp start_s", start_s, true, "finite")?;
                check("ramp duration_s", duration_s, duration_s >= 0.0, ">= 0")?;
            }
        }
        check("jitter_s", self.jitter_s, self.jitter_s >= 0.0, ">= 0")?;
        check("loss", self.loss, (0.0..=1.0).contains(&self.loss), "0..=1")?;
        if let Some(s) = &self.spikes {
            check(
                "spikes rate_per_s",
                s.rate_per_s,
                s.rate_per_s >= 0.0,
                ">= 0",
            )?;
            check(
                "spikes extra_s",
                s.extra_s,
                (0.0..=MAX_DELAY_S).contains(&s.extra_s),
                delay_range,
            )?;
            check("spikes length_s", s.length_s, s.length_s >= 0.0, ">= 0")?;
        }
        for o in &self.outages {
            check("outage start_s", o.start_s, true, "finite")?;
            check(
                "outage duration_s",
                o.duration_s,
                o.duration_s >= 0.0,
                ">= 0",
            )?;
        }
        Ok(())
    }

    /// Is the link down at `t_s`?
    pub fn in_outage(&self, t_s: f64) -> bool {
        self.outages.iter().any(|o| o.contains(t_s))
    }
}
