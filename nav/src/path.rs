//! A polyline path parameterised by arc length: point/heading lookup, projection of a
//! position onto the path, corner-based curvature for the speed planner, lookahead for pure
//! pursuit, reversal (for the B→A leg) and dense resampling.

/// Window either side of a projection hint; a robot cannot move further than this between
/// two control steps, and it keeps a hinted projection from jumping to a parallel leg.
const PROJECT_WINDOW_M: f64 = 3.0;
/// Corner angles are spread over this much arc length to get a curvature a robot can follow.
const CURVATURE_WINDOW_M: f64 = 1.0;

#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pub points_m: Vec<[f64; 2]>,
    /// Arc length at each point; `cum_s_m[0] == 0`.
    pub cum_s_m: Vec<f64>,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
}

fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

impl Path {
    /// Builds a path, dropping repeated points so every segment has a direction.
    pub fn new(points_m: Vec<[f64; 2]>) -> Self {
        let mut pts: Vec<[f64; 2]> = Vec::with_capacity(points_m.len());
        for p in points_m {
            if pts.last().is_none_or(|&q| dist(q, p) > 1e-9) {
                pts.push(p);
            }
        }
        let mut cum = Vec::with_capacity(pts.len());
        let mut s = 0.0;
        for (i, p) in pts.iter().enumerate() {
            if i > 0 {
                s += dist(pts[i - 1], *p);
            }
            cum.push(s);
        }
        Self {
            points_m: pts,
            cum_s_m: cum,
        }
    }

    pub fn length_m(&self) -> f64 {
        self.cum_s_m.last().copied().unwrap_or(0.0)
    }

    pub fn is_empty(&self) -> bool {
        self.points_m.is_empty()
    }

    /// Index of the segment containing arc length `s` (clamped).
    fn segment_at(&self, s_m: f64) -> usize {
        let n = self.points_m.len();
        if n < 2 {
            return 0;
        }
        let i = self.cum_s_m.partition_point(|&c| c <= s_m);
        i.saturating_sub(1).min(n - 2)
    }

    /// Point at arc length `s_m`, clamped to the ends.
    pub fn point_at(&self, s_m: f64) -> [f64; 2] {
        match self.points_m.len() {
            0 => [0.0, 0.0],
            1 => self.points_m[0],
            _ => {
                let s = if s_m.is_nan() {
                    0.0
                } else {
                    s_m.clamp(0.0, self.length_m())
                };
                let i = self.segment_at(s);
                let (a, b) = (self.points_m[i], self.points_m[i + 1]);
                let seg = self.cum_s_m[i + 1] - self.cum_s_m[i];
                let t = if seg > 0.0 {
                    (s - self.cum_s_m[i]) / seg
                } else {
                    0.0
                };
                [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
            }
        }
    }

    /// Direction of travel at `s_m` (of the segment containing it).
    pub fn heading_at(&self, s_m: f64) -> f64 {
        if self.points_m.len() < 2 {
            return 0.0;
        }
        let s = if s_m.is_nan() {
            0.0
        } else {
            s_m.clamp(0.0, self.length_m())
        };
        let i = self.segment_at(s);
        let (a, b) = (self.points_m[i], self.points_m[i + 1]);
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// Arc length of the point on the path nearest to `p`. With a hint, only segments within
    /// a few metres of it are searched, so tracking a moving robot is O(window).
    pub fn project(&self, p: [f64; 2], hint_s_m: Option<f64>) -> f64 {
        let n = self.points_m.len();
        if n < 2 {
            return 0.0;
        }
        let (first, last) = match hint_s_m.filter(|h| h.is_finite()) {
            Some(h) => (
                self.segment_at(h - PROJECT_WINDOW_M),
                self.segment_at(h + PROJECT_WINDOW_M),
            ),
            None => (0, n - 2),
        };
        let mut best = (f64::INFINITY, 0.0);
        for i in first..=last {
            let (a, b) = (self.points_m[i], self.points_m[i + 1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q = [a[0] + t * dx, a[1] + t * dy];
            let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
            if d2 < best.0 {
                best = (d2, self.cum_s_m[i] + t * len2.sqrt());
            }
        }
        best.1
    }

    /// Signed turning angle at interior vertex `i` (left positive).
    fn corner_angle(&self, i: usize) -> f64 {
        let (a, b, c) = (self.points_m[i - 1], self.points_m[i], self.points_m[i + 1]);
        let h0 = (b[1] - a[1]).atan2(b[0] - a[0]);
        let h1 = (c[1] - b[1]).atan2(c[0] - b[0]);
        wrap_angle(h1 - h0)
    }

    /// Unsigned curvature (1/m) at `s_m`: the absolute corner angles within ±0.5 m spread
    /// over that 1 m window. A polyline's real curvature is a set of spikes; spreading them is
    /// what a robot that rounds a corner actually experiences.
    pub fn curvature_at(&self, s_m: f64) -> f64 {
        let n = self.points_m.len();
        if n < 3 {
            return 0.0;
        }
        let half = CURVATURE_WINDOW_M / 2.0;
        let lo = self.cum_s_m.partition_point(|&c| c < s_m - half).max(1);
        let mut total = 0.0;
        for i in lo..n - 1 {
            if self.cum_s_m[i] > s_m + half {
                break;
            }
            total += self.corner_angle(i).abs();
        }
        total / CURVATURE_WINDOW_M
    }

    /// The point `dist_m` further along the path than `s_m` (clamped at the end).
    pub fn lookahead_point(&self, s_m: f64, dist_m: f64) -> [f64; 2] {
        self.point_at(s_m + dist_m)
    }

    /// The same path travelled the other way.
    pub fn reversed(&self) -> Path {
        Path::new(self.points_m.iter().rev().copied().collect())
    }

    /// The same geometry with points at least every `ds_m`; original corners are kept so the
    /// shape (and so the length) is unchanged.
    pub fn resample(&self, ds_m: f64) -> Path {
        if self.points_m.len() < 2 || !(ds_m.is_finite() && ds_m > 0.0) {
            return self.clone();
        }
        let mut pts = vec![self.points_m[0]];
        for i in 0..self.points_m.len() - 1 {
            let (s0, s1) = (self.cum_s_m[i], self.cum_s_m[i + 1]);
            let steps = ((s1 - s0) / ds_m).ceil().max(1.0) as usize;
            for k in 1..=steps {
                pts.push(self.point_at(s0 + (s1 - s0) * k as f64 / steps as f64));
            }
        }
        Path::new(pts)
    }
}
