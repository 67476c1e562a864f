//! The paper's figures as files: line charts written twice, as SVG
//! and as PNG, with `plotters`. Text needs a TrueType font for the PNG; it is
//! read once from `WARD_PLOT_FONT` or the usual Debian DejaVu paths
//! (`fonts-dejavu-core`), so the binary embeds no font.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

/// One named curve of (x, y) points.
pub struct Series<'a> {
    pub name: &'a str,
    pub points: Vec<(f64, f64)>,
}

/// A chart: title, axis labels and its curves.
pub struct Chart<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: Vec<Series<'a>>,
    /// Draw x on a log10 axis (points with x ≤ 0 are left out).
    pub log_x: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error(
        "no TrueType font found (set WARD_PLOT_FONT or install fonts-dejavu-core); looked in {0}"
    )]
    NoFont(String),
    #[error("chart {0:?} has no finite points")]
    Empty(String),
    #[error("drawing {path}: {msg}")]
    Draw { path: PathBuf, msg: String },
}

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

static FONT: OnceLock<Result<(), String>> = OnceLock::new();

/// Registers the font as plotters' `sans-serif` (once per process).
fn ensure_font() -> Result<(), PlotError> {
    FONT.get_or_init(|| {
        let mut tried: Vec<String> = Vec::new();
        let env = std::env::var("WARD_PLOT_FONT").ok();
        for p in env
            .iter()
            .map(String::as_str)
            .chain(FONT_PATHS.iter().copied())
        {
            tried.push(p.to_string());
            if let Ok(bytes) = std::fs::read(p) {
                // plotters keeps a &'static to the font for the process's life.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(tried.join(", "))
    })
    .clone()
    .map_err(PlotError::NoFont)
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// A series' points as drawn: finite, and x as log10(x) on a log axis.
fn drawn(chart: &Chart, s: &Series) -> Vec<(f64, f64)> {
    s.points
        .iter()
        .filter(|p| !chart.log_x || p.0 > 0.0)
        .map(|&(x, y)| (if chart.log_x { x.log10() } else { x }, y))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect()
}

fn bounds(chart: &Chart) -> Option<((f64, f64), (f64, f64))> {
    let all: Vec<(f64, f64)> = chart.series.iter().flat_map(|s| drawn(chart, s)).collect();
    let pts = all.iter();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut any = false;
    for &(x, y) in pts {
        any = true;
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !any {
        return None;
    }
    let pad = |a: f64, b: f64| {
        let d = if b > a { (b - a) * 0.05 } else { 0.5 };
        (a - d, b + d)
    };
    Some((pad(x0, x1), pad(y0, y1)))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    chart: &Chart,
    ((x0, x1), (y0, y1)): ((f64, f64), (f64, f64)),
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut c = ChartBuilder::on(&root)
        .caption(chart.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    let log_label = |v: &f64| {
        let x = 10f64.powf(*v);
        if x >= 1.0 {
            format!("{x:.0}")
        } else {
            format!("{x:.2}")
        }
    };
    let plain_label = |v: &f64| format!("{v}");
    let x_fmt: &dyn Fn(&f64) -> String = if chart.log_x {
        &log_label
    } else {
        &plain_label
    };
    c.configure_mesh()
        .x_label_formatter(x_fmt)
        .x_desc(chart.x_label)
        .y_desc(chart.y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, s) in chart.series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let pts = drawn(chart, s);
        c.draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(s.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

/// Writes `<stem>.svg` and `<stem>.png` (900 × 500 px); returns both paths.
pub fn write_chart(stem: &Path, chart: &Chart) -> Result<[PathBuf; 2], PlotError> {
    ensure_font()?;
    let b = bounds(chart).ok_or_else(|| PlotError::Empty(chart.title.to_string()))?;
    if let Some(dir) = stem.parent() {
        std::fs::create_dir_all(dir).map_err(|e| PlotError::Draw {
            path: dir.to_path_buf(),
            msg: e.to_string(),
        })?;
    }
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let size = (900, 500);
    draw(SVGBackend::new(&svg, size).into_drawing_area(), chart, b).map_err(|msg| {
        PlotError::Draw {
            path: svg.clone(),
            msg,
        }
    })?;
    draw(BitMapBackend::new(&png, size).into_drawing_area(), chart, b).map_err(|msg| {
        PlotError::Draw {
            path: png.clone(),
            msg,
        }
    })?;
    Ok([svg, png])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_svg_and_png_with_the_curves() {
        let dir = std::env::temp_dir().join(format!("ward-plot-test-{}", std::process::id()));
        let chart = Chart {
            title: "test",
            x_label: "x",
            y_label: "y",
            series: vec![
                Series {
                    name: "a",
                    points: (0..10).map(|i| (i as f64, (i * i) as f64)).collect(),
                },
                Series {
                    name: "b",
                    points: vec![(0.0, 1.0), (9.0, f64::NAN), (5.0, 3.0)],
                },
            ],
            log_x: false,
        };
        let [svg, png] = write_chart(&dir.join("fig"), &chart).expect("plots written");
        let text = std::fs::read_to_string(&svg).expect("svg");
        assert!(
            text.contains("<svg") && text.contains("polyline"),
            "an SVG with lines"
        );
        let bytes = std::fs::read(&png).expect("png");
        assert_eq!(&bytes[1..4], b"PNG");
        let empty = Chart {
            title: "empty",
            x_label: "x",
            y_label: "y",
            series: vec![Series {
                name: "nan",
                points: vec![(f64::NAN, 1.0)],
            }],
            log_x: false,
        };
        assert!(matches!(
            write_chart(&dir.join("e"), &empty),
            Err(PlotError::Empty(_))
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
