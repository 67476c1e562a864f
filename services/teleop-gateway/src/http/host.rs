//! The `Host` allow-list against DNS rebinding: a page on an attacker's name
//! that resolves to the gateway's address makes the browser send that name as
//! `Host`, so a request is served only when its `Host` names this server as a
//! user would: an IP address, `localhost`, a name in `--http-allowed-host`, or
//! the host of an `--http-allowed-origin`.

use axum::extract::{Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::{ApiError, App};

/// The host part of a `Host` header value (no port; an IPv6 literal without brackets).
fn host_part(value: &str) -> &str {
    if let Some(rest) = value.strip_prefix('[') {
        return rest.split(']').next().unwrap_or(rest);
    }
    value.rsplit_once(':').map_or(value, |(h, p)| {
        if p.chars().all(|c| c.is_ascii_digit()) {
            h
        } else {
            value
        }
    })
}

/// Whether a request with this `Host` value is for this server.
pub fn host_ok(value: Option<&str>, allowed_hosts: &[String], allowed_origins: &[String]) -> bool {
    let Some(value) = value else { return false };
    let host = host_part(value.trim()).to_ascii_lowercase();
    if host.parse::<std::net::IpAddr>().is_ok() || host == "localhost" {
        return true;
    }
    let origin_host = |o: &String| {
        o.split_once("://")
            .map(|(_, rest)| host_part(rest.trim_end_matches('/')).to_ascii_lowercase())
    };
    allowed_hosts.iter().any(|h| h.eq_ignore_ascii_case(&host))
        || allowed_origins
            .iter()
            .filter_map(origin_host)
            .any(|h| h == host)
}

/// Refuses (421) a request whose `Host` is not this server's.
pub async fn guard(State(app): State<App>, req: Request, next: Next) -> Response {
    let value = req
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok());
    if host_ok(value, &app.cfg.allowed_hosts, &app.cfg.allowed_origins) {
        return next.run(req).await;
    }
    app.shared.view().counts.bad_host += 1;
    ApiError::new(
        StatusCode::MISDIRECTED_REQUEST,
        "bad_host",
        format!(
            "this server does not answer to host `{}` (an IP address, localhost or --http-allowed-host)",
            value.unwrap_or("")
        ),
    )
    .into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_localhost_and_the_configured_names_only() {
        let hosts = vec!["ward.hospital.local".to_string()];
        let origins = vec!["https://ward.example.org".to_string()];
        let ok = |v: &str| host_ok(Some(v), &hosts, &origins);
        for good in [
            "127.0.0.1:8080",
            "10.1.2.3",
            "[::1]:8080",
            "localhost:8080",
            "LOCALHOST",
            "ward.hospital.local:443",
            "ward.example.org",
        ] {
            assert!(ok(good), "{good}");
        }
        for bad in [
            "rebind.attacker.example:8080",
            "ward.hospital.local.evil",
            "",
            "127.0.0.1.nip.io",
        ] {
            assert!(!ok(bad), "{bad}");
        }
        assert!(!host_ok(None, &hosts, &origins), "no Host at all");
    }
}
