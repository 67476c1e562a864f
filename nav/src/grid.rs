//! Occupancy grid: loading and writing the ROS `map_server` format (YAML + binary PGM),
//! world/cell conversion, inflation by the robot radius, circle collision and raycasting.
//!
//! Row 0 of the grid is the lowest y (the world convention); row 0 of a PGM is the top of
//! the image, so rows are flipped on load and on write. Unknown cells count as occupied:
//! the robot must never plan through space nobody has mapped.

use serde::Deserialize;
use std::path::{Path as FsPath, PathBuf};

/// Everything that can go wrong loading a map.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("map YAML does not parse: {0}")]
    Yaml(#[from] serde_yaml::Error),
    #[error("map YAML field `{field}` is invalid: {reason}")]
    InvalidField { field: &'static str, reason: String },
    #[error("unsupported map mode `{0}` (expected trinary, scale or raw)")]
    UnsupportedMode(String),
    #[error("map origin yaw {0} rad is not supported (only axis-aligned maps)")]
    UnsupportedYaw(f64),
    #[error("PGM header is invalid: {0}")]
    PgmHeader(String),
    #[error("PGM maxval {0} is not supported (only 8-bit, maxval 1..=255)")]
    PgmMaxval(u32),
    #[error("PGM pixel data is truncated: expected {expected} bytes, got {got}")]
    PgmTruncated { expected: usize, got: usize },
}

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

#[derive(Debug, Deserialize)]
struct MapYaml {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    #[serde(default)]
    negate: serde_yaml::Value,
    occupied_thresh: f64,
    free_thresh: f64,
    #[serde(default)]
    mode: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Trinary,
    Scale,
    Raw,
}

struct ParsedYaml {
    image: String,
    resolution_m: f64,
    origin_m: [f64; 2],
    negate: bool,
    // occupied_thresh is validated but not kept: occupied and unknown both block the robot,
    // so only free_thresh decides anything.
    free_thresh: f64,
    mode: Mode,
}

fn parse_yaml(yaml: &str) -> Result<ParsedYaml, MapError> {
    let y: MapYaml = serde_yaml::from_str(yaml)?;
    if !(y.resolution.is_finite() && y.resolution > 0.0) {
        return Err(MapError::InvalidField {
            field: "resolution",
            reason: format!("{} is not a positive finite number", y.resolution),
        });
    }
    if y.origin.len() != 3 || y.origin.iter().any(|v| !v.is_finite()) {
        return Err(MapError::InvalidField {
            field: "origin",
            reason: "expected three finite numbers [x, y, yaw]".into(),
        });
    }
    if y.origin[2].abs() > 1e-9 {
        return Err(MapError::UnsupportedYaw(y.origin[2]));
    }
    for (field, v) in [
        ("occupied_thresh", y.occupied_thresh),
        ("free_thresh", y.free_thresh),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(MapError::InvalidField {
                field,
                reason: format!("{v} is outside [0, 1]"),
            });
        }
    }
    if y.free_thresh > y.occupied_thresh {
        return Err(MapError::InvalidField {
            field: "free_thresh",
            reason: "free_thresh is above occupied_thresh".into(),
        });
    }
    // ROS writes `negate: 0`; hand-written files sometimes say `negate: false`.
    let negate = match &y.negate {
        serde_yaml::Value::Null => false,
        serde_yaml::Value::Bool(b) => *b,
        serde_yaml::Value::Number(n) if n.as_i64() == Some(0) => false,
        serde_yaml::Value::Number(n) if n.as_i64() == Some(1) => true,
        other => {
            return Err(MapError::InvalidField {
                field: "negate",
                reason: format!("expected 0/1 or a bool, got {other:?}"),
            })
        }
    };
    let mode = match y.mode.as_deref() {
        None | Some("trinary") => Mode::Trinary,
        Some("scale") => Mode::Scale,
        Some("raw") => Mode::Raw,
        Some(other) => return Err(MapError::UnsupportedMode(other.to_string())),
    };
    if y.image.trim().is_empty() {
        return Err(MapError::InvalidField {
            field: "image",
            reason: "empty image path".into(),
        });
    }
    Ok(ParsedYaml {
        image: y.image,
        resolution_m: y.resolution,
        origin_m: [y.origin[0], y.origin[1]],
        negate,
        free_thresh: y.free_thresh,
        mode,
    })
}

/// A decoded 8-bit P5 image, pixels top row first.
struct Pgm<'a> {
    width: usize,
    height: usize,
    maxval: u32,
    pixels: &'a [u8],
}

fn parse_pgm(bytes: &[u8]) -> Result<Pgm<'_>, MapError> {
    if bytes.len() < 2 || &bytes[..2] != b"P5" {
        return Err(MapError::PgmHeader("missing P5 magic number".into()));
    }
    let mut pos = 2;
    let mut fields = [0u32; 3];
    for (k, field) in fields.iter_mut().enumerate() {
        // Header tokens are separated by whitespace and may be interleaved with # comments.
        loop {
            match bytes.get(pos) {
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(b'#') => {
                    while let Some(&b) = bytes.get(pos) {
                        pos += 1;
                        if b == b'\n' {
                            break;
                        }
                    }
                }
                _ => break,
            }
        }
        let start = pos;
        while bytes.get(pos).is_some_and(|b| b.is_ascii_digit()) {
            pos += 1;
        }
        if start == pos {
            return Err(MapError::PgmHeader(format!(
                "header field {k} is not a number"
            )));
        }
        let text = std::str::from_utf8(&bytes[start..pos])
            .map_err(|_| MapError::PgmHeader("non-ASCII header".into()))?;
        *field = text
            .parse()
            .map_err(|_| MapError::PgmHeader(format!("header field {k} is out of range")))?;
    }
    // Exactly one whitespace byte separates the header from the raster.
    match bytes.get(pos) {
        Some(b) if b.is_ascii_whitespace() => pos += 1,
        _ => return Err(MapError::PgmHeader("no whitespace after maxval".into())),
    }
    let [w, h, maxval] = fields;
    if w == 0 || h == 0 {
        return Err(MapError::PgmHeader(format!("empty image {w}x{h}")));
    }
    if maxval == 0 || maxval > 255 {
        return Err(MapError::PgmMaxval(maxval));
    }
    let expected = (w as usize)
        .checked_mul(h as usize)
        .ok_or_else(|| MapError::PgmHeader("image dimensions overflow".into()))?;
    let got = bytes.len() - pos;
    if got < expected {
        return Err(MapError::PgmTruncated { expected, got });
    }
    Ok(Pgm {
        width: w as usize,
        height: h as usize,
        maxval,
        pixels: &bytes[pos..pos + expected],
    })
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

    /// Loads a map_server YAML; the image path is relative to the YAML's folder.
    pub fn load_yaml(path: &FsPath) -> Result<Self, MapError> {
        let yaml = std::fs::read_to_string(path).map_err(|source| MapError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let parsed = parse_yaml(&yaml)?;
        let image_path = path
            .parent()
            .unwrap_or_else(|| FsPath::new("."))
            .join(&parsed.image);
        let pgm = std::fs::read(&image_path).map_err(|source| MapError::Io {
            path: image_path.clone(),
            source,
        })?;
        Self::from_parsed(&parsed, &pgm)
    }

    /// Builds a grid from YAML text and PGM bytes (the YAML's `image` field is ignored).
    pub fn from_yaml_and_pgm(yaml: &str, pgm: &[u8]) -> Result<Self, MapError> {
        let parsed = parse_yaml(yaml)?;
        Self::from_parsed(&parsed, pgm)
    }

    fn from_parsed(y: &ParsedYaml, pgm_bytes: &[u8]) -> Result<Self, MapError> {
        let pgm = parse_pgm(pgm_bytes)?;
        let mut grid = Self::new_free(pgm.width, pgm.height, y.resolution_m, y.origin_m);
        let maxval = pgm.maxval as f64;
        for img_row in 0..pgm.height {
            let row = pgm.height - 1 - img_row;
            for col in 0..pgm.width {
                let value = pgm.pixels[img_row * pgm.width + col] as f64;
                let occupied = match y.mode {
                    // Raw maps store occupancy 0..100 directly; anything else is unknown.
                    Mode::Raw => !(value <= 100.0 && value / 100.0 <= y.free_thresh),
                    Mode::Trinary | Mode::Scale => {
                        let p = if y.negate {
                            value / maxval
                        } else {
                            (maxval - value) / maxval
                        };
                        // Only confidently-free cells are free; unknown is occupied for safety.
                        p >= y.free_thresh || p.is_nan()
                    }
                };
                grid.occupied[row * pgm.width + col] = occupied;
            }
        }
        Ok(grid)
    }

    /// The ward map shipped in `sim/maps/`, compiled into the binary.
    pub fn embedded_ward() -> Self {
        const YAML: &str = include_str!("../../sim/maps/ward.yaml");
        const PGM: &[u8] = include_bytes!("../../sim/maps/ward.pgm");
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

    /// Binary P5 image: free 254, occupied 0, top row first (as map_server expects).
    pub fn to_pgm(&self) -> Vec<u8> {
        let header = format!(
            "P5\n# ward-nav occupancy grid\n{} {}\n255\n",
            self.width, self.height
        );
        let mut out = Vec::with_capacity(header.len() + self.width * self.height);
        out.extend_from_slice(header.as_bytes());
        for img_row in 0..self.height {
            let row = self.height - 1 - img_row;
            let line = &self.occupied[row * self.width..(row + 1) * self.width];
            out.extend(line.iter().map(|&o| if o { 0u8 } else { 254u8 }));
        }
        out
    }

    /// map_server YAML describing this grid with the given image file name.
    pub fn yaml_text(&self, image_name: &str) -> String {
        format!(
            "image: {image_name}\nmode: trinary\nresolution: {}\norigin: [{:?}, {:?}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
            self.resolution_m, self.origin_m[0], self.origin_m[1]
        )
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
