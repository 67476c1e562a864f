//! The planned speed along a route: the zone's preferred speed, capped by the zone limit and
//! by the lateral acceleration allowed at corners, zero at both ends, then made reachable by
//! forward/backward passes under each zone's acceleration limit.

use crate::layout::Layout;
use crate::path::Path;

/// Sampling step of the profile.
pub const PROFILE_DS_M: f64 = 0.1;
/// Lateral acceleration allowed when rounding corners (comfort for a tall, top-heavy robot).
pub const LATERAL_ACCEL_MAX_MPS2: f64 = 0.4;
/// Used where a point lies in no zone: creep rather than guess.
const FALLBACK_SPEED_MPS: f64 = 0.3;
const FALLBACK_ACCEL_MPS2: f64 = 0.3;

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
        // A step between two samples obeys the stricter of the two zones' accel limits.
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
        Self {
            ds_m: PROFILE_DS_M,
            s_m,
            v_mps: v,
            limit_mps: limit,
            accel_limit_mps2: accel,
        }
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
