//! The fleet's traffic rule, as a speed cap for one robot: an oncoming
//! robot is passed at a walking pace, one ahead in the same lane is followed
//! at a standoff, and a stretch too narrow for two (where the keep-right
//! lanes merge, [`crate::lanes`]) or a goal's last stretch is taken one
//! robot at a time. The scripted operators apply it to what they see; a
//! robot applies it to where its fleet's network says the others are. With
//! no other robot it never caps. Pure.

use crate::mission::Mission;
use crate::path::Path;

/// Sideways reach beyond two robot outlines inside which another robot ahead
/// counts as in this robot's lane (it is followed), m.
pub const FOLLOW_LATERAL_MARGIN_M: f64 = 0.3;
/// The last stretch of a leg, m: the goal and the way to it (the ward's B
/// room behind its 1.2 m door) take one robot at a time.
pub const END_ZONE_M: f64 = 8.0;
/// A robot this near the leg, sideways, counts as on it, m.
pub const END_ZONE_LATERAL_M: f64 = 1.5;
/// Where the two directions' lanes run closer than this, centre to centre,
/// two robots cannot pass: one at a time, m (two outlines and 0.6 m).
pub const NARROW_M: f64 = 1.2;
/// A narrow stretch is held this far beyond where the lanes close in, m.
const NARROW_PAD_M: f64 = 3.0;
/// An oncoming robot this near a narrow stretch's far end is about to enter it, m.
const NARROW_APPROACH_M: f64 = 6.0;
/// Sampling of the lanes for narrow stretches, m.
const NARROW_STEP_M: f64 = 0.5;

/// How the rule drives (the operator's habits, or the robot's settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrafficRule {
    pub robot_radius_m: f64,
    /// Another robot this far ahead or nearer is taken into account, m.
    pub ahead_m: f64,
    /// An oncoming robot this near sideways is passed at `pass_mps`, m.
    pub pass_lateral_m: f64,
    pub pass_mps: f64,
    /// Held this far short of a robot followed or a stretch taken, m.
    pub standoff_m: f64,
    /// Braking to a hold, m/s².
    pub decel_mps2: f64,
    /// A narrow stretch this far ahead is looked at, m.
    pub look_m: f64,
}

/// Another robot: its id (ties go to the lower), where it is and its heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Other<'a> {
    pub id: &'a str,
    pub xy_m: [f64; 2],
    pub theta_rad: f64,
}

/// The robot the cap is for: its id, the leg it drives (`path`, and its
/// narrow stretches from [`narrow_stretches`]), where it is along it, its
/// position and heading.
#[derive(Debug, Clone, Copy)]
pub struct OnLeg<'a> {
    pub id: &'a str,
    pub path: &'a Path,
    pub narrow: &'a [(f64, f64)],
    pub s_m: f64,
    pub xy_m: [f64; 2],
    pub heading_rad: f64,
}

impl TrafficRule {
    /// `v_mps` capped for `me` by the `others`.
    pub fn limit(&self, me: &OnLeg, others: &[Other], mut v_mps: f64) -> f64 {
        if others.is_empty() {
            return v_mps;
        }
        let r = self.robot_radius_m;
        let pos = me.xy_m;
        let heading = me.heading_rad;
        let (c, s) = (heading.cos(), heading.sin());
        let stop_within = |room: f64| (2.0 * self.decel_mps2 * room.max(0.0)).sqrt();
        for o in others {
            let d = [o.xy_m[0] - pos[0], o.xy_m[1] - pos[1]];
            let along = d[0] * c + d[1] * s;
            let lateral = (-d[0] * s + d[1] * c).abs();
            if along <= 0.0 || along >= self.ahead_m {
                continue;
            }
            let same_way = (o.theta_rad - heading).cos() > 0.0;
            if !same_way && lateral < self.pass_lateral_m {
                v_mps = v_mps.min(self.pass_mps);
            }
            if same_way && lateral < 2.0 * r + FOLLOW_LATERAL_MARGIN_M {
                v_mps = v_mps.min(stop_within(along - 2.0 * r - self.standoff_m));
            }
        }
        // Each other robot's arc length on this leg, if it is on it (projected once).
        let along_leg: Vec<Option<f64>> = others
            .iter()
            .map(|o| {
                let s = me.path.project(o.xy_m, None);
                let q = me.path.point_at(s);
                ((o.xy_m[0] - q[0]).hypot(o.xy_m[1] - q[1]) < END_ZONE_LATERAL_M).then_some(s)
            })
            .collect();
        let len = me.path.length_m();
        for &(a, b) in me.narrow {
            if me.s_m >= a || a - me.s_m > self.look_m.max(NARROW_APPROACH_M) {
                continue;
            }
            let mine = a - me.s_m;
            // A stretch that runs to the leg's end is a dead end: anyone in it,
            // either way, or at the end, has it. Otherwise whoever is in it, or
            // nearer to it (the lower id when level), goes first.
            let dead_end = b >= len - 1e-6;
            let yield_to = others.iter().zip(&along_leg).any(|(o, s)| {
                let Some(s) = *s else { return false };
                if dead_end {
                    return s >= a;
                }
                let oncoming = (o.theta_rad - heading).cos() < 0.0;
                let theirs = s - b;
                oncoming
                    && ((a..=b).contains(&s)
                        || (theirs > 0.0
                            && theirs < NARROW_APPROACH_M
                            && (theirs < mine || (theirs == mine && o.id < me.id))))
            });
            if yield_to {
                v_mps = v_mps.min(stop_within(mine - self.standoff_m));
            }
        }
        // The goal's last stretch: whoever is further into it (arriving, or
        // leaving on the next leg) has it; the others hold at its edge, or
        // where they stopped if they had overshot it.
        let zone_s = len - END_ZONE_M;
        let taken = along_leg
            .iter()
            .any(|s| s.is_some_and(|s| s >= zone_s.max(me.s_m + 2.0 * r)));
        if taken {
            v_mps = v_mps.min(stop_within(zone_s - me.s_m - self.standoff_m));
        }
        v_mps
    }
}

/// The stretches of `leg` (arc lengths along it) where the other leg's lane
/// runs closer than [`NARROW_M`], padded by [`NARROW_PAD_M`] and merged.
pub fn narrow_stretches(mission: &Mission, leg: usize) -> Vec<(f64, f64)> {
    let (path, other) = (&mission.legs[leg].path, &mission.legs[1 - leg].path);
    let len = path.length_m();
    let n = (len / NARROW_STEP_M).ceil() as usize;
    let mut out: Vec<(f64, f64)> = Vec::new();
    for k in 0..=n {
        let s = (k as f64 * NARROW_STEP_M).min(len);
        let p = path.point_at(s);
        let q = other.point_at(other.project(p, None));
        if (p[0] - q[0]).hypot(p[1] - q[1]) >= NARROW_M {
            continue;
        }
        let (a, b) = ((s - NARROW_PAD_M).max(0.0), (s + NARROW_PAD_M).min(len));
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = b,
            _ => out.push((a, b)),
        }
    }
    out
}
