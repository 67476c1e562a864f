//! The delay profile's compact CLI syntax: parsing and the canonical form.

use std::fmt;
use std::str::FromStr;

use super::*;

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
