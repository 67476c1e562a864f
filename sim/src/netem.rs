//! Network-delay injection core: a delay profile (base delay, jitter, spikes,
//! outages, loss, reordering), its compact CLI syntax, and `DelayLine<T>`, the
//! deterministic queue that holds each payload until its release time.
//! Generic over the payload so a gateway can forward raw bytes through it.
//!
//! No clock and no I/O: the caller passes send and "now" times in seconds.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};
use std::fmt;
use std::str::FromStr;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp, StandardNormal};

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

fn parse_num(item: &str, value: &str) -> Result<f64, NetemError> {
    value
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| NetemError::BadNumber {
            item: item.to_string(),
            value: value.to_string(),
        })
}

fn parse_fields<const N: usize>(
    item: &str,
    fields: &[&str],
    expected: &'static str,
) -> Result<[f64; N], NetemError> {
    if fields.len() != N {
        return Err(NetemError::Arity {
            item: item.to_string(),
            expected,
            got: fields.len(),
        });
    }
    let mut out = [0.0; N];
    for (slot, f) in out.iter_mut().zip(fields) {
        *slot = parse_num(item, f)?;
    }
    Ok(out)
}

/// Compact CLI syntax: a base — `30`, `constant:30`, `ramp:FROM:TO:OVER[:START]`,
/// `cycle:EVERY:D1:D2:…` —
/// then optional comma-separated modifiers: `jitter:STD`, `loss:P`,
/// `spikes:RATE:EXTRA:LEN`, `outage:START:DUR` (repeatable), `reorder`.
/// All times in seconds. Example: `ramp:0:30:600,jitter:0.5,loss:0.2,outage:300:60`.
impl FromStr for DelayProfile {
    type Err = NetemError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut items = s.split(',').map(str::trim);
        let base_item = items
            .next()
            .filter(|i| !i.is_empty())
            .ok_or(NetemError::Empty)?;
        let parts: Vec<&str> = base_item.split(':').collect();
        let base = match parts[0] {
            "constant" => {
                let [delay_s] = parse_fields::<1>(base_item, &parts[1..], "1")?;
                DelayBase::Constant { delay_s }
            }
            "ramp" => match parts.len() - 1 {
                3 => {
                    let [from_s, to_s, duration_s] =
                        parse_fields::<3>(base_item, &parts[1..], "3 or 4")?;
                    DelayBase::Ramp {
                        from_s,
                        to_s,
                        start_s: 0.0,
                        duration_s,
                    }
                }
                _ => {
                    let [from_s, to_s, duration_s, start_s] =
                        parse_fields::<4>(base_item, &parts[1..], "3 or 4")?;
                    DelayBase::Ramp {
                        from_s,
                        to_s,
                        start_s,
                        duration_s,
                    }
                }
            },
            "cycle" => {
                if parts.len() < 3 {
                    return Err(NetemError::Arity {
                        item: base_item.to_string(),
                        expected: "2 or more",
                        got: parts.len() - 1,
                    });
                }
                let every_s = parse_num(base_item, parts[1])?;
                let delays_s = parts[2..]
                    .iter()
                    .map(|v| parse_num(base_item, v))
                    .collect::<Result<Vec<_>, _>>()?;
                DelayBase::Cycle { every_s, delays_s }
            }
            _ if parts.len() == 1 && parts[0].parse::<f64>().is_ok() => DelayBase::Constant {
                delay_s: parse_num(base_item, parts[0])?,
            },
            _ => return Err(NetemError::UnknownItem(base_item.to_string())),
        };
        let mut p = DelayProfile {
            base,
            ..DelayProfile::constant(0.0)
        };
        let (mut seen_jitter, mut seen_loss) = (false, false);
        for item in items {
            let parts: Vec<&str> = item.split(':').collect();
            let fields = &parts[1..];
            match parts[0] {
                "jitter" => {
                    if std::mem::replace(&mut seen_jitter, true) {
                        return Err(NetemError::Duplicate("jitter"));
                    }
                    [p.jitter_s] = parse_fields::<1>(item, fields, "1")?;
                }
                "loss" => {
                    if std::mem::replace(&mut seen_loss, true) {
                        return Err(NetemError::Duplicate("loss"));
                    }
                    [p.loss] = parse_fields::<1>(item, fields, "1")?;
                }
                "spikes" => {
                    if p.spikes.is_some() {
                        return Err(NetemError::Duplicate("spikes"));
                    }
                    let [rate_per_s, extra_s, length_s] = parse_fields::<3>(item, fields, "3")?;
                    p.spikes = Some(Spikes {
                        rate_per_s,
                        extra_s,
                        length_s,
                    });
                }
                "outage" => {
                    let [start_s, duration_s] = parse_fields::<2>(item, fields, "2")?;
                    p.outages.push(Outage {
                        start_s,
                        duration_s,
                    });
                }
                "reorder" if fields.is_empty() => {
                    if std::mem::replace(&mut p.reorder, true) {
                        return Err(NetemError::Duplicate("reorder"));
                    }
                }
                "reorder" => {
                    return Err(NetemError::Arity {
                        item: item.to_string(),
                        expected: "0",
                        got: fields.len(),
                    })
                }
                _ => return Err(NetemError::UnknownItem(item.to_string())),
            }
        }
        p.validate()?;
        Ok(p)
    }
}

/// Canonical form of the CLI syntax; `f64`'s `Display` is shortest-round-trip,
/// so `s.parse::<DelayProfile>()` of this string gives back an equal profile.
impl fmt::Display for DelayProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.base {
            DelayBase::Constant { delay_s } => write!(f, "constant:{delay_s}")?,
            DelayBase::Cycle {
                every_s,
                ref delays_s,
            } => {
                write!(f, "cycle:{every_s}")?;
                for d in delays_s {
                    write!(f, ":{d}")?;
                }
            }
            DelayBase::Ramp {
                from_s,
                to_s,
                start_s,
                duration_s,
            } => write!(f, "ramp:{from_s}:{to_s}:{duration_s}:{start_s}")?,
        }
        if self.jitter_s != 0.0 {
            write!(f, ",jitter:{}", self.jitter_s)?;
        }
        if self.loss != 0.0 {
            write!(f, ",loss:{}", self.loss)?;
        }
        if let Some(s) = &self.spikes {
            write!(f, ",spikes:{}:{}:{}", s.rate_per_s, s.extra_s, s.length_s)?;
        }
        for o in &self.outages {
            write!(f, ",outage:{}:{}", o.start_s, o.duration_s)?;
        }
        if self.reorder {
            write!(f, ",reorder")?;
        }
        Ok(())
    }
}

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
