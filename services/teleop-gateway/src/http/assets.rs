//! The page and its assets, compiled into the binary (hospital networks are
//! closed: no CDN), and the floor map rendered from the occupancy grid as a
//! PNG. uPlot (MIT, vendored in `assets/vendor/`) draws the plots.

use axum::extract::{Path, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use ward_nav::OccupancyGrid;

use super::{ApiError, App, Authed};

const INDEX: &str = include_str!("../../assets/index.html");
const APP_JS: &str = include_str!("../../assets/app.js");
const APP_CSS: &str = include_str!("../../assets/app.css");
const UPLOT_JS: &str = include_str!("../../assets/vendor/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("../../assets/vendor/uPlot.min.css");

/// Same-origin only: scripts, styles, images and the WebSocket.
const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'";

fn with_headers(body: impl IntoResponse, content_type: &'static str) -> Response {
    let mut r = body.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    r
}

/// The page (public: it shows a login form until there is a session).
pub async fn index() -> Response {
    with_headers(INDEX, "text/html; charset=utf-8")
}

/// Static code and styles (public: they hold no data).
pub async fn asset(Path(file): Path<String>) -> Result<Response, ApiError> {
    let (body, ct) = match file.as_str() {
        "app.js" => (APP_JS, "text/javascript; charset=utf-8"),
        "app.css" => (APP_CSS, "text/css; charset=utf-8"),
        "uPlot.iife.min.js" => (UPLOT_JS, "text/javascript; charset=utf-8"),
        "uPlot.min.css" => (UPLOT_CSS, "text/css; charset=utf-8"),
        _ => return Err(ApiError::not_found(&format!("/assets/{file}"))),
    };
    Ok(with_headers(body, ct))
}

pub async fn map_png(State(app): State<App>, _a: Authed) -> Response {
    with_headers(app.map_png().to_vec(), "image/png")
}

/// The occupancy grid as an 8-bit grey PNG, top row first (image y grows
/// down, map y up): walls dark, free space light.
pub fn grid_png(g: &OccupancyGrid) -> Vec<u8> {
    let mut px = Vec::with_capacity(g.width * g.height);
    for img_row in 0..g.height {
        let row = g.height - 1 - img_row;
        px.extend(
            g.occupied[row * g.width..(row + 1) * g.width]
                .iter()
                .map(|&o| if o { 176u8 } else { 252u8 }),
        );
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, g.width as u32, g.height as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        // The map is fixed; encoding errors would be a defect of this function.
        match enc.write_header().and_then(|mut w| w.write_image_data(&px)) {
            Ok(()) => {}
            Err(e) => tracing::error!("map PNG encoding failed: {e}"),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_png_is_a_png_of_the_grid_size() {
        let g = OccupancyGrid::embedded_ward();
        let png = grid_png(&g);
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let dec = png::Decoder::new(std::io::Cursor::new(&png));
        let r = dec.read_info().expect("decodes");
        assert_eq!(r.info().width as usize, g.width);
        assert_eq!(r.info().height as usize, g.height);
    }
}
