//! The ROS `map_server` format: a YAML description and a binary PGM image. Row 0 of a
//! PGM is the top of the image, so rows are flipped on load and on write.

use super::OccupancyGrid;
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
