//! The operator's rules for sharing the ward with other robots: an oncoming
//! robot is passed at a walking pace, one ahead in the same lane is followed
//! at a standoff, and a stretch too narrow for two (where the fleet's
//! keep-right lanes merge, `ward_nav::lanes`) or a goal's last stretch is
//! taken one robot at a time. With one robot in the ward none of them applies.

use ward_nav::Mission;
use ward_proto::{Id, Truth};

use super::ScriptedOperator;

/// Sideways reach beyond two robot outlines inside which another robot ahead
/// counts as in this robot's lane (the operator follows it), m.
pub const FOLLOW_LATERAL_MARGIN_M: f64 = 0.3;
/// The last stretch of a leg, m: the goal and the way to it (the ward's B
/// room behind its 1.2 m door) take one robot at a time. An operator holds
/// short of it while another robot is in it, arriving or leaving.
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

impl ScriptedOperator {
    /// `v` capped by the other robots of `truth`, for robot `me` at `pos`
    /// heading `heading` on its current leg.
    pub(super) fn fleet_limit(
        &self,
        truth: &Truth,
        me: &Id,
        pos: [f64; 2],
        heading: f64,
        mut v: f64,
    ) -> f64 {
        let leg = &self.mission.legs[self.leg];
        let r = self.mission.layout.robot_radius_m;
        let (c, s) = (heading.cos(), heading.sin());
        // Another robot: an oncoming one is passed at a walking pace like a
        // person, and one going the same way in this robot's lane is
        // followed at the door standoff, never closer.
        for o in truth.robots.iter().filter(|o| &o.robot != me) {
            let d = [o.pose.x_m - pos[0], o.pose.y_m - pos[1]];
            let along = d[0] * c + d[1] * s;
            let lateral = (-d[0] * s + d[1] * c).abs();
            if along <= 0.0 || along >= self.p.people_ahead_m {
                continue;
            }
            let same_way = (o.pose.theta_rad - heading).cos() > 0.0;
            if !same_way && lateral < self.p.people_lateral_m {
                v = v.min(self.p.people_slow_mps);
            }
            if same_way && lateral < 2.0 * r + FOLLOW_LATERAL_MARGIN_M {
                let room = (along - 2.0 * r - self.p.door_gap_m).max(0.0);
                v = v.min((2.0 * self.p.stop_decel_mps2 * room).sqrt());
            }
        }
        // A stretch too narrow to pass: whoever is in it, or nearer to it
        // (the lower id when level), goes first; the other holds short of it.
        // A stretch that runs to the leg's end is a dead end: anyone in it,
        // either way, or at the end, has it.
        let len = leg.path.length_m();
        for &(a, b) in &self.narrow[self.leg] {
            if self.s_m >= a || a - self.s_m > self.p.door_look_m.max(NARROW_APPROACH_M) {
                continue;
            }
            let mine = a - self.s_m;
            let dead_end = b >= len - 1e-6;
            let yield_to = truth.robots.iter().filter(|o| &o.robot != me).any(|o| {
                let q = [o.pose.x_m, o.pose.y_m];
                let s = leg.path.project(q, None);
                let on = leg.path.point_at(s);
                if (q[0] - on[0]).hypot(q[1] - on[1]) >= END_ZONE_LATERAL_M {
                    return false;
                }
                if dead_end {
                    return s >= a;
                }
                let oncoming = (o.pose.theta_rad - heading).cos() < 0.0;
                let theirs = s - b;
                oncoming
                    && ((a..=b).contains(&s)
                        || (theirs > 0.0
                            && theirs < NARROW_APPROACH_M
                            && (theirs < mine || (theirs == mine && o.robot < *me))))
            });
            if yield_to {
                let room = (mine - self.p.door_gap_m).max(0.0);
                v = v.min((2.0 * self.p.stop_decel_mps2 * room).sqrt());
            }
        }
        // The goal's last stretch: one robot at a time. Whoever is further
        // into it (arriving, or leaving on the next leg) has it; the others
        // hold at its edge, or where they stopped if they had overshot it.
        let zone_s = len - END_ZONE_M;
        let taken = truth.robots.iter().filter(|o| &o.robot != me).any(|o| {
            let q = [o.pose.x_m, o.pose.y_m];
            let s = leg.path.project(q, None);
            let on = leg.path.point_at(s);
            s >= zone_s.max(self.s_m + 2.0 * r)
                && (q[0] - on[0]).hypot(q[1] - on[1]) < END_ZONE_LATERAL_M
        });
        if taken {
            let room = (zone_s - self.s_m - self.p.door_gap_m).max(0.0);
            v = v.min((2.0 * self.p.stop_decel_mps2 * room).sqrt());
        }
        v
    }
}

/// The stretches of `leg` (arc lengths along it) where the other leg's lane
/// runs closer than [`NARROW_M`], padded by [`NARROW_PAD_M`] and merged.
pub(super) fn narrow_stretches(mission: &Mission, leg: usize) -> Vec<(f64, f64)> {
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
