//! Separation from people, in the spirit of ISO 13482 (personal care
//! robots): how close the nearest person the robot knows of is (the safety
//! layer turns that into a speed cap, [`crate::safety`]), and a lateral offset
//! on the route that gives people room where the corridor has it.
//!
//! The offset is chosen every tick from the bodies the depth camera tracks
//! and from where it has seen people walk before ([`Walkways`]: along a
//! corridor people keep to a line, and the robot that already drives on the
//! other side of it never has to cross in front of them): the smallest shift
//! off the route that passes every person near it, seen now or expected, by
//! `room_m`, among shifts whose swept path stays `wall_margin_m` clear of the
//! map for `check_ahead_m`; it changes at most `taper` metres per metre
//! driven, so the robot drifts aside instead of swerving. With nobody near
//! the route it drifts back onto it. Pure: the agent hands in the tracks.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use ward_nav::{Mission, Path};
use ward_proto::Pose2;

/// Separation settings. Each default is documented with its reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SeparationConfig {
    /// Off: no speed cap from tracked people and the route as planned,
    /// whoever is near it (the body's people detector still slows the robot).
    pub enabled: bool,
    /// Room the offset tries to leave beside a person, outline to outline, m
    /// (more than the safety layer's stop distance, so passing never stops).
    pub room_m: f64,
    /// People this far ahead along the route shape the offset, m (the camera's range).
    pub look_ahead_m: f64,
    /// ...and this far behind the robot's centre (until its body has passed them), m.
    pub look_behind_m: f64,
    /// Largest shift off the route, m: a 2.4 m corridor's whole width, since the
    /// route hugs the inside of corners (the map check is what bounds it).
    pub max_offset_m: f64,
    /// Candidate shifts are this far apart, m.
    pub offset_step_m: f64,
    /// Clearance the shifted path keeps to mapped walls and frames, m.
    pub wall_margin_m: f64,
    /// How far ahead the shifted path is checked against the map, m: further than
    /// the distance needed to come back from the largest shift at `taper`.
    pub check_ahead_m: f64,
    /// Largest change of the shift per metre driven (1:3, about 18°).
    pub taper: f64,
    /// A metre of route where people have been seen this many times (tracks ×
    /// frames) at a steady offset is a walkway: people are expected there.
    pub walkway_min_seen: f64,
    /// ...steady: their offsets' standard deviation below this, m (a lane walked
    /// along, not a crossing).
    pub walkway_max_sd_m: f64,
}

impl Default for SeparationConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            room_m: 0.3,
            look_ahead_m: 8.0,
            look_behind_m: 0.6,
            max_offset_m: 2.0,
            offset_step_m: 0.05,
            wall_margin_m: 0.1,
            check_ahead_m: 3.0,
            taper: 0.33,
            walkway_min_seen: 30.0,
            walkway_max_sd_m: 0.3,
        }
    }
}

/// A person as the separation rules see them: map position now and radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonNear {
    pub pos_m: [f64; 2],
    pub radius_m: f64,
}

/// How near the people ahead of a robot are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// Outline-to-outline distance to the nearest person whose centre is ahead
    /// of the robot's, m (infinite with nobody).
    pub gap_m: f64,
    /// How far the robot can drive straight on before some person's outline is
    /// within `stop_m` of its own, m (infinite when nobody is in its way; 0 when
    /// one already is).
    pub path_m: f64,
}

impl Approach {
    pub const NONE: Approach = Approach {
        gap_m: f64::INFINITY,
        path_m: f64::INFINITY,
    };

    /// For a robot at `pose` (outline radius `robot_radius_m`) among `people`.
    /// People behind its centre are left out: driving forward opens their gap.
    pub fn of(pose: Pose2, robot_radius_m: f64, stop_m: f64, people: &[PersonNear]) -> Self {
        let (c, s) = (pose.theta_rad.cos(), pose.theta_rad.sin());
        let mut out = Approach::NONE;
        for p in people {
            let d = [p.pos_m[0] - pose.x_m, p.pos_m[1] - pose.y_m];
            let (along, lateral) = (d[0] * c + d[1] * s, -d[0] * s + d[1] * c);
            if along <= 0.0 {
                continue;
            }
            let reach = robot_radius_m + p.radius_m;
            out.gap_m = out.gap_m.min((along.hypot(lateral) - reach).max(0.0));
            // Driving on, the centres come within `reach + stop` after this far.
            let keep = reach + stop_m.max(0.0);
            if lateral.abs() < keep {
                let path = along - (keep * keep - lateral * lateral).sqrt();
                out.path_m = out.path_m.min(path.max(0.0));
            }
        }
        out
    }
}

/// Where people have been seen along the route: per metre of the first leg,
/// how often and at which offsets (left of that leg positive). The second leg
/// is the first reversed, so one record serves both.
#[derive(Debug, Clone, Default)]
pub struct Walkways {
    /// Per metre: (times seen, sum of offsets, sum of squared offsets).
    bins: Vec<[f64; 3]>,
}

/// People this far off the route are not recorded, m.
const WALKWAY_LATERAL_M: f64 = 2.0;

impl Walkways {
    fn new(length_m: f64) -> Self {
        Walkways {
            bins: vec![[0.0; 3]; length_m.max(0.0).ceil() as usize + 1],
        }
    }

    fn bin(&self, s0_m: f64) -> Option<usize> {
        (s0_m.is_finite() && s0_m >= 0.0)
            .then(|| s0_m as usize)
            .filter(|&i| i < self.bins.len())
    }

    /// Someone seen at `lateral0_m` of the first leg at its arc length `s0_m`.
    fn see(&mut self, s0_m: f64, lateral0_m: f64) {
        if lateral0_m.abs() > WALKWAY_LATERAL_M {
            return;
        }
        if let Some(i) = self.bin(s0_m) {
            let b = &mut self.bins[i];
            b[0] += 1.0;
            b[1] += lateral0_m;
            b[2] += lateral0_m * lateral0_m;
        }
    }

    /// The offset people keep at arc length `s0_m` of the first leg, if they
    /// have been seen there often enough at a steady one.
    pub fn line_at(&self, s0_m: f64, min_seen: f64, max_sd_m: f64) -> Option<f64> {
        let [n, sum, sq] = self.bins[self.bin(s0_m)?];
        if n < min_seen.max(1.0) {
            return None;
        }
        let mean = sum / n;
        let sd = (sq / n - mean * mean).max(0.0).sqrt();
        (sd <= max_sd_m).then_some(mean)
    }
}

/// The offset state along the route.
#[derive(Debug, Clone)]
pub struct Offsetter {
    cfg: SeparationConfig,
    mission: Arc<Mission>,
    offset_m: f64,
    leg: usize,
    last_s_m: Option<f64>,
    walkways: Walkways,
    /// The radius of a person expected on a walkway, m.
    person_radius_m: f64,
}

impl Offsetter {
    /// For the mission's route, expecting people of `person_radius_m` on walkways.
    pub fn new(mission: Arc<Mission>, cfg: SeparationConfig, person_radius_m: f64) -> Self {
        Self {
            person_radius_m,
            cfg,
            offset_m: 0.0,
            leg: 0,
            last_s_m: None,
            walkways: Walkways::new(mission.legs[0].path.length_m()),
            mission,
        }
    }

    /// Where people have been seen walking.
    pub fn walkways(&self) -> &Walkways {
        &self.walkways
    }

    /// The shift in force, m (left of the route positive).
    pub fn offset_m(&self) -> f64 {
        self.offset_m
    }

    /// Moves the shift toward the best one for the people around, by at most
    /// `taper` times the distance driven since the last call; a new leg starts
    /// from the route itself.
    pub fn update(&mut self, leg: usize, s_m: f64, people: &[PersonNear]) -> f64 {
        if !self.cfg.enabled || !s_m.is_finite() {
            self.offset_m = 0.0;
            return 0.0;
        }
        if leg != self.leg {
            self.leg = leg;
            self.offset_m = 0.0;
            self.last_s_m = None;
        }
        let driven = self.last_s_m.map_or(0.0, |l| (s_m - l).abs());
        self.last_s_m = Some(s_m);
        let mission = Arc::clone(&self.mission);
        let Some(path) = mission.legs.get(leg).map(|l| &l.path) else {
            return self.offset_m;
        };
        let people = self.on_route(path, s_m, people);
        for &(sp, lat, _) in &people {
            let (s0, lat0) = to_first_leg(leg, path.length_m(), sp, lat);
            self.walkways.see(s0, lat0);
        }
        let want = self.wanted(path, leg, s_m, &people);
        let step = self.cfg.taper.max(0.0) * driven;
        self.offset_m += (want - self.offset_m).clamp(-step, step);
        self.offset_m
    }

    /// `people` on `path` as (arc length, offset, radius), the robot at `s_m`.
    fn on_route(&self, path: &Path, s_m: f64, people: &[PersonNear]) -> Vec<(f64, f64, f64)> {
        let here = path.point_at(s_m);
        people
            .iter()
            .map(|p| {
                // Hinted where a straight route would put them: the search
                // window is a few metres, the camera sees eight.
                let far = (p.pos_m[0] - here[0]).hypot(p.pos_m[1] - here[1]);
                let sp = path.project(p.pos_m, Some(s_m + far));
                (sp, lateral_of(path, sp, p.pos_m), p.radius_m)
            })
            .collect()
    }

    /// The shift this tick's people ask for: the smallest (then the nearest to
    /// the present one) that leaves `room_m` to every person near the route
    /// ahead, tracked or expected on a walkway, and is clear of the map; with
    /// no such shift, the clear one that leaves the most room.
    fn wanted(&self, path: &Path, leg: usize, s_m: f64, people: &[(f64, f64, f64)]) -> f64 {
        let c = &self.cfg;
        let r = self.mission.layout.robot_radius_m;
        let ahead = |sp: f64| sp - s_m > -c.look_behind_m && sp - s_m < c.look_ahead_m;
        let mut near: Vec<(f64, f64)> = people
            .iter()
            .filter(|&&(sp, _, _)| ahead(sp))
            .map(|&(_, lat, radius)| (lat, r + radius + c.room_m))
            .collect();
        let len = path.length_m();
        let mut sp = (s_m - c.look_behind_m).max(0.0).floor();
        while sp < (s_m + c.look_ahead_m).min(len) {
            let (s0, _) = to_first_leg(leg, len, sp + 0.5, 0.0);
            if let Some(lat0) = self
                .walkways
                .line_at(s0, c.walkway_min_seen, c.walkway_max_sd_m)
            {
                let (_, lat) = to_first_leg(leg, len, s0, lat0);
                near.push((lat, r + self.person_radius_m + c.room_m));
            }
            sp += 1.0;
        }
        near.retain(|&(lat, need)| lat.abs() < need + c.max_offset_m);
        let room = |o: f64| {
            near.iter()
                .map(|&(lat, need)| (lat - o).abs() - need)
                .fold(f64::INFINITY, f64::min)
        };
        if near.is_empty() || room(self.offset_m) >= 0.0 && self.offset_m.abs() < 1e-9 {
            return if self.clear(path, s_m, 0.0) {
                0.0
            } else {
                self.offset_m
            };
        }
        let step = c.offset_step_m.max(0.01);
        let n = (c.max_offset_m / step).floor() as i64;
        let mut best: Option<(f64, (bool, f64, f64))> = None;
        for k in -n..=n {
            let o = k as f64 * step;
            if !self.clear(path, s_m, o) {
                continue;
            }
            let room_o = room(o);
            // Full room first; then the least shift and the least change;
            // without full room, the most room.
            let key = if room_o >= 0.0 {
                (true, -o.abs(), -(o - self.offset_m).abs())
            } else {
                (false, room_o, -o.abs())
            };
            if best.is_none_or(|(_, b)| key > b) {
                best = Some((o, key));
            }
        }
        best.map_or(0.0, |(o, _)| o)
    }

    /// Whether the route shifted by `o` stays `wall_margin_m` clear of the map
    /// from the robot to `check_ahead_m` ahead.
    fn clear(&self, path: &Path, s_m: f64, o: f64) -> bool {
        let c = &self.cfg;
        let grid = &self.mission.grid;
        let r = self.mission.layout.robot_radius_m + c.wall_margin_m;
        let steps = (c.check_ahead_m / 0.25).ceil().max(1.0) as usize;
        (0..=steps).all(|i| {
            let s = (s_m + c.check_ahead_m * i as f64 / steps as f64).min(path.length_m());
            let p = shifted(path, s, o);
            !grid.circle_collides(p[0], p[1], r)
        })
    }
}

/// Arc length and offset on leg `leg` (of length `len_m`) as the first leg
/// sees them; the same map between the two legs both ways.
fn to_first_leg(leg: usize, len_m: f64, s_m: f64, lateral_m: f64) -> (f64, f64) {
    if leg == 0 {
        (s_m, lateral_m)
    } else {
        (len_m - s_m, -lateral_m)
    }
}

/// The point `o` to the left of the route at `s_m`.
pub fn shifted(path: &Path, s_m: f64, o: f64) -> [f64; 2] {
    let q = path.point_at(s_m);
    let h = path.heading_at(s_m);
    [q[0] - o * h.sin(), q[1] + o * h.cos()]
}

/// Signed distance of `p` to the left of the route at `s_m`, m.
fn lateral_of(path: &Path, s_m: f64, p: [f64; 2]) -> f64 {
    let q = path.point_at(s_m);
    let h = path.heading_at(s_m);
    -(p[0] - q[0]) * h.sin() + (p[1] - q[1]) * h.cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission() -> Arc<Mission> {
        Mission::embedded_ward()
    }

    #[test]
    fn the_approach_measures_outlines_and_the_straight_path_to_people_ahead() {
        let pose = Pose2 {
            x_m: 1.0,
            y_m: 2.0,
            theta_rad: std::f64::consts::FRAC_PI_2,
        };
        let person = |x: f64, y: f64| PersonNear {
            pos_m: [x, y],
            radius_m: 0.25,
        };
        let of = |people: &[PersonNear]| Approach::of(pose, 0.3, 0.25, people);
        assert_eq!(of(&[]), Approach::NONE);
        // Behind (the robot faces +y): near, but driving on opens the gap.
        assert_eq!(of(&[person(1.0, 1.0)]), Approach::NONE);
        // Beside the way at 0.9 m, 2 m ahead: near, never in the way.
        let a = of(&[person(0.1, 4.0)]);
        assert!((a.gap_m - (2.0f64.hypot(0.9) - 0.55)).abs() < 1e-12);
        assert_eq!(a.path_m, f64::INFINITY);
        // Straight ahead 2 m: 2 − 0.8 m to go.
        let a = of(&[person(1.0, 1.0), person(1.0, 4.0)]);
        assert!((a.gap_m - 1.45).abs() < 1e-12 && (a.path_m - 1.2).abs() < 1e-12);
        // 0.6 m aside, 1 m ahead: the centres reach 0.8 m apart √(0.64 − 0.36) sooner.
        let a = of(&[person(0.4, 3.0)]);
        assert!((a.path_m - (1.0 - 0.28f64.sqrt())).abs() < 1e-12, "{a:?}");
        // Inside the robot: 0, not negative.
        assert_eq!(
            of(&[person(1.0, 2.1)]),
            Approach {
                gap_m: 0.0,
                path_m: 0.0
            }
        );
    }

    #[test]
    fn the_robot_shifts_away_from_a_person_beside_the_route_within_the_corridor_and_back() {
        let m = mission();
        let leg = &m.legs[0].path;
        // Somewhere on the long east corridor.
        let s0 = (0..leg.length_m() as usize)
            .map(|s| s as f64)
            .find(|&s| {
                let p = leg.point_at(s);
                p[0] > 45.0 && p[1] < 12.0
            })
            .expect("the route runs the east corridor");
        let on = SeparationConfig {
            enabled: true,
            ..SeparationConfig::default()
        };
        let mut off = Offsetter::new(Arc::clone(&m), on, 0.25);
        let person = PersonNear {
            pos_m: shifted(leg, s0 + 4.0, 0.2),
            radius_m: 0.25,
        };
        let mut s = s0;
        let mut max_abs: f64 = 0.0;
        for _ in 0..40 {
            let o = off.update(0, s, &[person]);
            max_abs = max_abs.max(o.abs());
            s += 0.1;
        }
        let o = off.offset_m();
        // Person 0.2 m left of the route: the robot goes right, as far as it needs.
        assert!(o < -0.5, "offset {o}");
        assert!(max_abs <= 0.33 * 4.0 + 1e-9);
        let r = m.layout.robot_radius_m;
        let p = shifted(leg, s, o);
        assert!(
            !m.grid.circle_collides(p[0], p[1], r + 0.1),
            "off the corridor at {p:?}"
        );
        // Nobody: back on the route, at the taper.
        for _ in 0..100 {
            off.update(0, s, &[]);
            s += 0.1;
        }
        assert!(off.offset_m().abs() < 1e-9, "{}", off.offset_m());
        // A new leg starts on the route.
        off.offset_m = 0.4;
        assert_eq!(off.update(1, 3.0, &[]), 0.0);
    }
}
