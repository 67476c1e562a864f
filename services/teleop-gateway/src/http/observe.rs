//! Counts and times every dashboard request for the process's metrics, by
//! the route as declared (a bounded label), never the path asked for.

use std::time::Instant;

use axum::extract::{MatchedPath, Request};
use axum::middleware::Next;
use axum::response::Response;
use ward_runtime::metrics::{global, HttpLabels, RouteLabel};

/// A method outside the handful the dashboard serves is one label, not many.
fn method_label(m: &axum::http::Method) -> &'static str {
    match m.as_str() {
        "GET" => "GET",
        "POST" => "POST",
        "PUT" => "PUT",
        "DELETE" => "DELETE",
        "HEAD" => "HEAD",
        "OPTIONS" => "OPTIONS",
        _ => "other",
    }
}

pub async fn observe(req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or("unmatched", |p| p.as_str())
        .to_string();
    let method = method_label(req.method()).to_string();
    let t0 = Instant::now();
    let resp = next.run(req).await;
    let m = global();
    m.http_requests
        .get_or_create(&HttpLabels {
            method,
            route: route.clone(),
            status: resp.status().as_u16(),
        })
        .inc();
    m.http_seconds
        .get_or_create(&RouteLabel { route })
        .observe(t0.elapsed().as_secs_f64());
    resp
}
