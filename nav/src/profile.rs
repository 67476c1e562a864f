//! The planned speed along a route: the zone's preferred speed, capped by the zone limit and
//! by the lateral acceleration allowed at corners, zero at both ends, then made reachable by
//! forward/backward passes under each zone's acceleration limit.

use crate::grid::OccupancyGrid;
use crate::layout::Layout;
use crate::path::Path;

/// Sampling step of the profile.
pub const PROFILE_DS_M: f64 = 0.1;
/// Lateral acceleration allowed when rounding corners (comfort for a tall, top-heavy robot).
pub const LATERAL_ACCEL_MAX_MPS2: f64 = 0.4;
/// Used where a point lies in no zone: creep rather than guess.
const FALLBACK_SPEED_MPS: f64 = 0.3;
const FALLBACK_ACCEL_MPS2: f64 = 0.3;

/// The robot's range slow zone: how fast it may go with an obstacle at a given
/// range straight ahead. The robot agent's safety layer enforces it on the
/// measured range; the planner caps the target speed curve with it on the map's
/// static obstacles, so the curve never asks for a speed the robot's own safety
/// layer refuses (a path rounding a pillar sees it ahead before it turns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeSlowZone {
    /// Closer than this: stop, m.
    pub stop_range_m: f64,
    /// Closer than this: at most `slow_speed_mps`, m.
    pub slow_range_m: f64,
    pub slow_speed_mps: f64,
    /// Deceleration and latency of the stopping-distance cap, m/s² and s.
    pub brake_decel_mps2: f64,
    pub reaction_time_s: f64,
}

/// The robot's defaults (the robot agent's `SafetyConfig::default()`; a test there keeps them equal).
pub const ROBOT_RANGE_SLOW_ZONE: RangeSlowZone = RangeSlowZone {
    stop_range_m: 0.6,
    slow_range_m: 1.2,
    slow_speed_mps: 0.3,
    brake_decel_mps2: 1.2,
    reaction_time_s: 0.2,
};

/// The planned speed never falls below this where the strip sees an obstacle
/// inside the stop range: the route is still driven (slowly), and the safety
/// layer, which sees the real range, has the last word.
const CLEARANCE_CREEP_MPS: f64 = 0.1;
/// How far back along the path the robot's heading may still point through
/// a corner, m: the path follower's shortest lookahead.
pub const HEADING_LAG_M: f64 = 0.5;
const HEADING_LAG_STEPS: usize = 5;
/// A heading this close to the one cast before it is not cast again, rad.
const HEADING_SAME_RAD: f64 = 1e-6;

impl RangeSlowZone {
    /// Speed cap for an obstacle at `range_m`, m/s (`INFINITY` when far).
    pub fn cap_mps(&self, range_m: f64) -> f64 {
        let r = if range_m.is_finite() {
            range_m.max(0.0)
        } else {
            0.0
        };
        if r < self.stop_range_m {
            return 0.0;
        }
        // Inside the slow field: a flat walking-pace cap; the stopping-distance
        // term below brings it down smoothly to zero at the stop range. (A cap
        // falling linearly across the whole field made the robot crawl past
        // every corner it could see from afar.)
        let linear = if r < self.slow_range_m {
            self.slow_speed_mps
        } else {
            f64::INFINITY
        };
        // v·t_r + v²/(2a) ≤ d  ⇒  v ≤ −a·t_r + sqrt((a·t_r)² + 2·a·d)
        let a = self.brake_decel_mps2.max(0.0);
        let at = a * self.reaction_time_s.max(0.0);
        let stopping = -at + (at * at + 2.0 * a * (r - self.stop_range_m)).sqrt();
        linear.min(stopping)
    }
}

/// Forward and backward passes: a step between two samples obeys the stricter
/// of the two zones' accel limits.
fn reachable(v: &mut [f64], s_m: &[f64], accel: &[f64]) {
    let n = v.len();
    for i in 1..n {
        let a = accel[i].min(accel[i - 1]);
        let ds = s_m[i] - s_m[i - 1];
        v[i] = v[i].min((v[i - 1] * v[i - 1] + 2.0 * a * ds).sqrt());
    }
    for i in (0..n - 1).rev() {
        let a = accel[i].min(accel[i + 1]);
        let ds = s_m[i + 1] - s_m[i];
        v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * a * ds).sqrt());
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct SpeedProfile {
    pub ds_m: f64,
    pub s_m: Vec<f64>,
    /// Planned speed at each sample.
    pub v_mps: Vec<f64>,
    /// Zone speed limit at each sample.
    pub limit_mps: Vec<f64>,
    /// Zone acceleration limit at each sample.
    pub accel_limit_mps2: Vec<f64>,
}

impl SpeedProfile {
    pub fn plan(path: &Path, layout: &Layout) -> Self {
        let length = path.length_m();
        let n = ((length / PROFILE_DS_M).ceil() as usize).max(1) + 1;
        let s_m: Vec<f64> = (0..n)
            .map(|i| (i as f64 * PROFILE_DS_M).min(length))
            .collect();
        let mut v = Vec::with_capacity(n);
        let mut limit = Vec::with_capacity(n);
        let mut accel = Vec::with_capacity(n);
        for &s in &s_m {
            let (lim, pref, acc) = match layout.zone_at(path.point_at(s)) {
                Some(z) => (z.speed_limit_mps, z.preferred_speed_mps, z.accel_limit_mps2),
                None => (FALLBACK_SPEED_MPS, FALLBACK_SPEED_MPS, FALLBACK_ACCEL_MPS2),
            };
            let kappa = path.curvature_at(s);
            let v_curve = if kappa > 1e-9 {
                (LATERAL_ACCEL_MAX_MPS2 / kappa).sqrt()
            } else {
                f64::INFINITY
            };
            v.push(pref.min(lim).min(v_curve));
            limit.push(lim);
            accel.push(acc);
        }
        // Capping by the neighbours' limits too keeps the interpolated speed between two
        // samples under the limit where a zone boundary falls between them.
        for (i, vi) in v.iter_mut().enumerate() {
            let lo = i.saturating_sub(1);
            let hi = (i + 1).min(n - 1);
            let cap = limit[lo..=hi].iter().copied().fold(f64::INFINITY, f64::min);
            *vi = vi.min(cap);
        }
        v[0] = 0.0;
        v[n - 1] = 0.0;
        reachable(&mut v, &s_m, &accel);
        Self {
            ds_m: PROFILE_DS_M,
            s_m,
            v_mps: v,
            limit_mps: limit,
            accel_limit_mps2: accel,
        }
    }

    /// Caps the curve where the robot's front strip, following the path, sees
    /// a static obstacle of `grid` inside `zone`'s slow field, then makes it
    /// reachable again under the zones' acceleration limits.
    pub fn cap_by_clearance(
        &mut self,
        path: &Path,
        grid: &OccupancyGrid,
        radius_m: f64,
        zone: &RangeSlowZone,
    ) {
        let n = self.v_mps.len();
        for i in 1..n.saturating_sub(1) {
            let s = self.s_m[i];
            let p = path.point_at(s);
            // Through a corner the robot's heading lags the path's: its
            // range sensor still faces where the path pointed a little
            // way back, so every heading of the last HEADING_LAG_M counts
            // (on a straight they are all one, cast once).
            let mut range = f64::INFINITY;
            let mut last_rad: Option<f64> = None;
            for k in 0..=HEADING_LAG_STEPS {
                let back = (s - HEADING_LAG_M * k as f64 / HEADING_LAG_STEPS as f64).max(0.0);
                let h = path.heading_at(back);
                if last_rad.is_some_and(|l| (h - l).abs() <= HEADING_SAME_RAD) {
                    continue;
                }
                last_rad = Some(h);
                let r = grid.strip_range_m(p[0], p[1], h, radius_m, zone.slow_range_m + 1.0);
                range = range.min(r);
            }
            let cap = zone.cap_mps(range);
            if cap.is_finite() {
                self.v_mps[i] = self.v_mps[i].min(cap.max(CLEARANCE_CREEP_MPS));
            }
        }
        reachable(&mut self.v_mps, &self.s_m, &self.accel_limit_mps2);
    }

    pub fn len(&self) -> usize {
        self.s_m.len()
    }

    pub fn is_empty(&self) -> bool {
        self.s_m.is_empty()
    }

    pub fn length_m(&self) -> f64 {
        self.s_m.last().copied().unwrap_or(0.0)
    }

    /// Planned speed at `s_m`, linearly interpolated, zero outside the path.
    pub fn at(&self, s_m: f64) -> f64 {
        if self.s_m.is_empty() || !s_m.is_finite() || s_m <= 0.0 || s_m >= self.length_m() {
            return 0.0;
        }
        let i = ((s_m / self.ds_m) as usize).min(self.len() - 2);
        let (s0, s1) = (self.s_m[i], self.s_m[i + 1]);
        let t = if s1 > s0 {
            ((s_m - s0) / (s1 - s0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.v_mps[i] + t * (self.v_mps[i + 1] - self.v_mps[i])
    }

    /// Zone speed limit at `s_m` (of the nearest sample).
    /// Zone acceleration limit at `s_m` (nearest sample), m/s².
    pub fn accel_limit_at(&self, s_m: f64) -> f64 {
        if self.accel_limit_mps2.is_empty() {
            return 0.0;
        }
        let i = ((s_m / self.ds_m).round().max(0.0) as usize).min(self.accel_limit_mps2.len() - 1);
        self.accel_limit_mps2[i]
    }

    pub fn limit_at(&self, s_m: f64) -> f64 {
        if self.s_m.is_empty() {
            return 0.0;
        }
        let s = if s_m.is_finite() {
            s_m.clamp(0.0, self.length_m())
        } else {
            0.0
        };
        let i = ((s / self.ds_m).round() as usize).min(self.len() - 1);
        self.limit_mps[i]
    }
}
