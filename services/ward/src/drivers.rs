//! Who drove a trial: the share of the robot's telemetry frames in which the
//! operator's late command, the model corrected by its residual, or the
//! controller's own model drove (and, for a learned controller, its gain
//! rather than the base under it), tallied by a tap on the in-process bus.

use std::sync::{Arc, Mutex};

use serde::Serialize;
use ward_proto::{decode, Telemetry};
use ward_runtime::{Outbox, Task, TaskId};

/// Shares (0…1) of the frames that carried an arbitration.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Drivers {
    /// The operator's newest command drove.
    pub command_share: f64,
    /// The model corrected by the newest command's residual drove.
    pub corrected_share: f64,
    /// The controller's own model drove.
    pub model_share: f64,
    /// A learned controller: its gain drove rather than the base under it
    /// (share of the frames that said; none: not a learned controller).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain_share: Option<f64>,
    pub frames: u64,
}

impl Drivers {
    /// The mean over runs (each run weighs the same); none when none has a tally.
    pub fn mean<'a>(runs: impl IntoIterator<Item = &'a Drivers>) -> Option<Drivers> {
        let v: Vec<&Drivers> = runs.into_iter().filter(|d| d.frames > 0).collect();
        if v.is_empty() {
            return None;
        }
        let n = v.len() as f64;
        let avg = |f: &dyn Fn(&Drivers) -> f64| v.iter().map(|d| f(d)).sum::<f64>() / n;
        let gains: Option<Vec<f64>> = v.iter().map(|d| d.gain_share).collect();
        Some(Drivers {
            command_share: avg(&|d| d.command_share),
            corrected_share: avg(&|d| d.corrected_share),
            model_share: avg(&|d| d.model_share),
            gain_share: gains.map(|g| g.iter().sum::<f64>() / n),
            frames: v.iter().map(|d| d.frames).sum(),
        })
    }
}

/// The shares for people: `command 12.0 % corrected 60.1 % model 27.9 %`
/// (and the learned gain's share of the model's time when there is one).
pub fn shares(d: &Drivers) -> String {
    let pct = |x: f64| format!("{:.1} %", 100.0 * x);
    let mut s = format!(
        "command {} corrected {} model {}",
        pct(d.command_share),
        pct(d.corrected_share),
        pct(d.model_share)
    );
    if let Some(g) = d.gain_share {
        s.push_str(&format!(" (learned gain {})", pct(g)));
    }
    s
}

#[derive(Debug, Default)]
struct Tally {
    frames: u64,
    command: u64,
    corrected: u64,
    learned: u64,
    gain: u64,
}

impl Tally {
    fn shares(&self) -> Drivers {
        let n = self.frames.max(1) as f64;
        Drivers {
            command_share: self.command as f64 / n,
            corrected_share: self.corrected as f64 / n,
            model_share: (self.frames - self.command - self.corrected) as f64 / n,
            gain_share: (self.learned > 0).then(|| self.gain as f64 / self.learned as f64),
            frames: self.frames,
        }
    }
}

/// Counts the arbitration of every telemetry frame the robot publishes.
pub struct DriverTap {
    id: TaskId,
    key: String,
    tally: Arc<Mutex<Tally>>,
}

/// What a [`DriverTap`] counted, readable after the run.
#[derive(Clone)]
pub struct DriverTally(Arc<Mutex<Tally>>);

impl DriverTally {
    /// The shares so far (none: no frame carried an arbitration).
    pub fn drivers(&self) -> Option<Drivers> {
        let t = self.0.lock().ok()?;
        (t.frames > 0).then(|| t.shares())
    }
}

impl DriverTap {
    /// A tap on the robot's telemetry key `key`, and the handle on its tally.
    pub fn new(key: String) -> anyhow::Result<(Self, DriverTally)> {
        let tally = Arc::new(Mutex::new(Tally::default()));
        Ok((
            DriverTap {
                id: TaskId::new("driver-tap", "eval")?,
                key,
                tally: tally.clone(),
            },
            DriverTally(tally),
        ))
    }
}

impl Task for DriverTap {
    fn id(&self) -> &TaskId {
        &self.id
    }

    fn subscriptions(&self) -> Vec<String> {
        vec![self.key.clone()]
    }

    fn on_message(&mut self, key: &str, payload: &[u8], _out: &mut Outbox) {
        // The robot's own frames: one that does not decode is the decoders'
        // business (they count it), not the tally's.
        let Ok(env) = decode::<Telemetry>(key, payload) else {
            return;
        };
        let Some(a) = env.body.arbitration else {
            return;
        };
        let Ok(mut t) = self.tally.lock() else {
            return;
        };
        t.frames += 1;
        if a.operator_drives {
            t.command += 1;
        } else if a.corrected_drives {
            t.corrected += 1;
        }
        if let Some(l) = a.learned {
            t.learned += 1;
            t.gain += u64::from(l.gain_drives);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_add_up_and_the_mean_weighs_each_run_alike() {
        let t = Tally {
            frames: 10,
            command: 2,
            corrected: 5,
            learned: 0,
            gain: 0,
        };
        let d = t.shares();
        assert_eq!((d.command_share, d.corrected_share), (0.2, 0.5));
        assert!((d.model_share - 0.3).abs() < 1e-12);
        assert_eq!(d.gain_share, None);
        let other = Drivers {
            command_share: 0.0,
            corrected_share: 1.0,
            model_share: 0.0,
            gain_share: None,
            frames: 1000,
        };
        let m = Drivers::mean([&d, &other, &Drivers::default()]).expect("two tallies");
        assert!((m.corrected_share - 0.75).abs() < 1e-12, "{m:?}");
        assert_eq!(m.frames, 1010);
        assert_eq!(Drivers::mean([&Drivers::default()]), None);
    }
}
