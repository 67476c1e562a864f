//! Occupancy grid: world/cell conversion, inflation by the robot radius and circle
//! collision. Loading and writing the ROS `map_server` format is in [`map_file`], rays
//! through the grid (range sensing, line of sight, the front strip) in [`rays`].
//!
//! Row 0 of the grid is the lowest y (the world convention). Unknown cells count as
//! occupied: the robot must never plan through space nobody has mapped.

mod map_file;
mod rays;

pub use map_file::MapError;
pub use rays::{front_strip_beams, FRONT_FIELD_MARGIN_M};

/// A 2-D occupancy grid, `occupied` row-major with row 0 at the lowest y.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    pub width: usize,
    pub height: usize,
    pub resolution_m: f64,
    /// World position of the lower-left corner of cell (0, 0).
    pub origin_m: [f64; 2],
    pub occupied: Vec<bool>,
}

impl OccupancyGrid {
    /// An all-free grid, mostly for building maps and tests.
    pub fn new_free(width: usize, height: usize, resolution_m: f64, origin_m: [f64; 2]) -> Self {
        Self {
            width,
            height,
            resolution_m,
            origin_m,
            occupied: vec![false; width * height],
        }
    }

    /// The ward map shipped in `sim/maps/`, compiled into the binary.
    pub fn embedded_ward() -> Self {
        const YAML: &str = include_str!("../../../sim/maps/ward.yaml");
        const PGM: &[u8] = include_bytes!("../../../sim/maps/ward.pgm");
        Self::from_yaml_and_pgm(YAML, PGM).expect("embedded ward map is valid (checked by tests)")
    }

    pub fn width_m(&self) -> f64 {
        self.width as f64 * self.resolution_m
    }

    pub fn height_m(&self) -> f64 {
        self.height as f64 * self.resolution_m
    }

    #[inline]
    pub fn index(&self, col: usize, row: usize) -> usize {
        row * self.width + col
    }

    /// Cell `(col, row)` containing the point, or `None` outside the map.
    pub fn world_to_cell(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let cx = ((x_m - self.origin_m[0]) / self.resolution_m).floor();
        let cy = ((y_m - self.origin_m[1]) / self.resolution_m).floor();
        // NaN fails both comparisons, so non-finite input lands outside.
        if cx >= 0.0 && cy >= 0.0 && cx < self.width as f64 && cy < self.height as f64 {
            Some((cx as usize, cy as usize))
        } else {
            None
        }
    }

    /// World position of the centre of cell `(col, row)`.
    pub fn cell_to_world(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.origin_m[0] + (col as f64 + 0.5) * self.resolution_m,
            self.origin_m[1] + (row as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Sets one cell; out-of-range cells are ignored because they are occupied by definition.
    pub fn set_cell(&mut self, col: usize, row: usize, occupied: bool) {
        if col < self.width && row < self.height {
            let i = self.index(col, row);
            self.occupied[i] = occupied;
        }
    }

    /// Occupancy of a cell given as signed coordinates; outside the map is occupied.
    #[inline]
    pub fn cell_occupied(&self, col: i64, row: i64) -> bool {
        if col < 0 || row < 0 || col >= self.width as i64 || row >= self.height as i64 {
            return true;
        }
        self.occupied[row as usize * self.width + col as usize]
    }

    /// Whether the point lies in an occupied cell; outside the map counts as occupied.
    pub fn occupied_at(&self, x_m: f64, y_m: f64) -> bool {
        match self.world_to_cell(x_m, y_m) {
            Some((c, r)) => self.occupied[self.index(c, r)],
            None => true,
        }
    }

    /// Marks every cell overlapping the world rectangle as occupied (or free).
    pub fn fill_rect(&mut self, min_m: [f64; 2], max_m: [f64; 2], occupied: bool) {
        let res = self.resolution_m;
        let c0 = ((min_m[0] - self.origin_m[0]) / res).round().max(0.0) as usize;
        let r0 = ((min_m[1] - self.origin_m[1]) / res).round().max(0.0) as usize;
        let c1 = (((max_m[0] - self.origin_m[0]) / res).round().max(0.0) as usize).min(self.width);
        let r1 = (((max_m[1] - self.origin_m[1]) / res).round().max(0.0) as usize).min(self.height);
        for r in r0..r1 {
            for c in c0..c1 {
                let i = self.index(c, r);
                self.occupied[i] = occupied;
            }
        }
    }

    /// Grows obstacles by `radius_m`. A cell becomes occupied when any point of it lies
    /// within `radius_m` of any point of an occupied cell (square-to-square distance), so a
    /// robot centred anywhere in a free inflated cell clears every raw obstacle; this is the
    /// guarantee that lets a planner work on cell centres. Outside the map counts as occupied.
    pub fn inflate(&self, radius_m: f64) -> OccupancyGrid {
        let mut out = self.clone();
        if radius_m.is_nan() || radius_m <= 0.0 || self.width == 0 || self.height == 0 {
            return out;
        }
        let offsets = disc_offsets(radius_m / self.resolution_m);
        let reach = offsets.iter().map(|&(dc, _)| dc.abs()).max().unwrap_or(0);
        let (w, h) = (self.width as i64, self.height as i64);
        // Only obstacle cells touching free space need stamping: the nearest obstacle of
        // any free cell is always such a boundary cell, so interior cells add nothing.
        for r in 0..h {
            for c in 0..w {
                if !self.occupied[(r * w + c) as usize] {
                    continue;
                }
                let boundary = [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|&(dc, dr)| {
                    let (nc, nr) = (c + dc, r + dr);
                    nc >= 0 && nr >= 0 && nc < w && nr < h && !self.occupied[(nr * w + nc) as usize]
                });
                if !boundary {
                    continue;
                }
                for &(dc, dr) in &offsets {
                    let (nc, nr) = (c + dc, r + dr);
                    if nc >= 0 && nr >= 0 && nc < w && nr < h {
                        out.occupied[(nr * w + nc) as usize] = true;
                    }
                }
            }
        }
        // The outside of the map is an obstacle too: stamp a band along the edges.
        for r in 0..h {
            for c in 0..w {
                let d_edge = c.min(r).min(w - 1 - c).min(h - 1 - r);
                if d_edge < reach {
                    // Distance from this cell to the virtual cell just beyond the nearest edge.
                    let gap = d_edge as f64 * self.resolution_m;
                    if gap < radius_m {
                        out.occupied[(r * w + c) as usize] = true;
                    }
                }
            }
        }
        out
    }

    /// Whether a circle overlaps any occupied cell (or leaves the map).
    pub fn circle_collides(&self, x_m: f64, y_m: f64, radius_m: f64) -> bool {
        if !(x_m.is_finite() && y_m.is_finite() && radius_m.is_finite()) {
            return true;
        }
        let r = radius_m.max(0.0);
        let res = self.resolution_m;
        let fx = (x_m - self.origin_m[0]) / res;
        let fy = (y_m - self.origin_m[1]) / res;
        let rc = r / res;
        let c0 = (fx - rc).floor() as i64;
        let c1 = (fx + rc).floor() as i64;
        let r0 = (fy - rc).floor() as i64;
        let r1 = (fy + rc).floor() as i64;
        for row in r0..=r1 {
            for col in c0..=c1 {
                if !self.cell_occupied(col, row) {
                    continue;
                }
                // Distance from the centre to the cell square, in cells.
                let dx = (col as f64 - fx).max(0.0).max(fx - (col as f64 + 1.0));
                let dy = (row as f64 - fy).max(0.0).max(fy - (row as f64 + 1.0));
                if dx * dx + dy * dy < rc * rc {
                    return true;
                }
            }
        }
        false
    }
}

/// Cell offsets whose square lies within `radius_cells` of the centre cell's square.
fn disc_offsets(radius_cells: f64) -> Vec<(i64, i64)> {
    let reach = radius_cells.ceil() as i64 + 1;
    let mut offsets = Vec::new();
    for dr in -reach..=reach {
        for dc in -reach..=reach {
            let gx = (dc.abs() - 1).max(0) as f64;
            let gy = (dr.abs() - 1).max(0) as f64;
            if gx * gx + gy * gy < radius_cells * radius_cells {
                offsets.push((dc, dr));
            }
        }
    }
    offsets
}
