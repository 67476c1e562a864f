//! Rays through the grid: the range to the first occupied cell, line of sight between
//! two points, and the robot's front protective strip.

use super::OccupancyGrid;

impl OccupancyGrid {
    /// Distance along the ray to the first occupied cell (or the map edge), capped at
    /// `max_range_m`. Grid stepping (Amanatides–Woo) visits every cell the ray crosses.
    pub fn raycast(&self, x_m: f64, y_m: f64, theta_rad: f64, max_range_m: f64) -> f64 {
        let max_range = if max_range_m.is_finite() {
            max_range_m.max(0.0)
        } else {
            0.0
        };
        if !(x_m.is_finite() && y_m.is_finite() && theta_rad.is_finite()) {
            return 0.0;
        }
        let res = self.resolution_m;
        let fx = (x_m - self.origin_m[0]) / res;
        let fy = (y_m - self.origin_m[1]) / res;
        let (mut col, mut row) = (fx.floor() as i64, fy.floor() as i64);
        if self.cell_occupied(col, row) {
            return 0.0;
        }
        let (dx, dy) = (theta_rad.cos(), theta_rad.sin());
        let step_c: i64 = if dx > 0.0 { 1 } else { -1 };
        let step_r: i64 = if dy > 0.0 { 1 } else { -1 };
        // Ray parameter (in cells) to the next vertical / horizontal cell boundary.
        let t_delta_c = if dx != 0.0 {
            1.0 / dx.abs()
        } else {
            f64::INFINITY
        };
        let t_delta_r = if dy != 0.0 {
            1.0 / dy.abs()
        } else {
            f64::INFINITY
        };
        let mut t_max_c = if dx > 0.0 {
            (col as f64 + 1.0 - fx) * t_delta_c
        } else if dx < 0.0 {
            (fx - col as f64) * t_delta_c
        } else {
            f64::INFINITY
        };
        let mut t_max_r = if dy > 0.0 {
            (row as f64 + 1.0 - fy) * t_delta_r
        } else if dy < 0.0 {
            (fy - row as f64) * t_delta_r
        } else {
            f64::INFINITY
        };
        let max_t = max_range / res;
        loop {
            let t = if t_max_c < t_max_r {
                col += step_c;
                let t = t_max_c;
                t_max_c += t_delta_c;
                t
            } else {
                row += step_r;
                let t = t_max_r;
                t_max_r += t_delta_r;
                t
            };
            if t >= max_t {
                return max_range;
            }
            if self.cell_occupied(col, row) {
                return t * res;
            }
        }
    }

    /// Whether the straight segment between two points crosses only free cells.
    pub fn segment_free(&self, a_m: [f64; 2], b_m: [f64; 2]) -> bool {
        let dx = b_m[0] - a_m[0];
        let dy = b_m[1] - a_m[1];
        let len = (dx * dx + dy * dy).sqrt();
        if self.occupied_at(a_m[0], a_m[1]) {
            return false;
        }
        if len < 1e-12 {
            return true;
        }
        let theta = dy.atan2(dx);
        self.raycast(a_m[0], a_m[1], theta, len) >= len && !self.occupied_at(b_m[0], b_m[1])
    }
}

/// How far the front protective strip reaches beyond the robot's width on each side, m.
pub const FRONT_FIELD_MARGIN_M: f64 = 0.05;

/// The five parallel beams of a robot's front protective strip (a rectangle as
/// wide as the robot plus [`FRONT_FIELD_MARGIN_M`] each side, like a safety
/// lidar's field): each beam's origin `(x_m, y_m)` and the distance from the
/// robot's centre line to its front outline at that offset, m. A range along
/// the strip is the smallest `raycast(origin) − front` over the beams.
pub fn front_strip_beams(
    x_m: f64,
    y_m: f64,
    theta_rad: f64,
    radius_m: f64,
) -> impl Iterator<Item = (f64, f64, f64)> {
    let (c, s) = (theta_rad.cos(), theta_rad.sin());
    (-2..=2).map(move |i| {
        let off = f64::from(i) * 0.5 * (radius_m + FRONT_FIELD_MARGIN_M);
        let (x, y) = (x_m - s * off, y_m + c * off);
        let front = (radius_m * radius_m - off * off).max(0.0).sqrt();
        (x, y, front)
    })
}

impl OccupancyGrid {
    /// Static range along the front strip of a robot at this pose, capped at `max_m`.
    pub fn strip_range_m(
        &self,
        x_m: f64,
        y_m: f64,
        theta_rad: f64,
        radius_m: f64,
        max_m: f64,
    ) -> f64 {
        front_strip_beams(x_m, y_m, theta_rad, radius_m)
            .map(|(x, y, front)| self.raycast(x, y, theta_rad, max_m + radius_m) - front)
            .fold(max_m, f64::min)
            .clamp(0.0, max_m)
    }
}
