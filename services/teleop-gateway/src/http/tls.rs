//! HTTPS for the dashboard, served by the gateway itself (rustls): the
//! certificate chain and key from PEM files (the deployment's from
//! `deploy/certs.sh`, or the hospital's own), handshakes done concurrently
//! and bounded in time so a slow client cannot hold the door, and the
//! `Strict-Transport-Security` header on every answer.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use axum::extract::Request;
use axum::http::{header, HeaderValue};
use axum::middleware::Next;
use axum::response::Response;
use tokio_rustls::rustls;
use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio_rustls::TlsAcceptor;

/// A handshake not done in this time is dropped.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
/// How long browsers keep to HTTPS for this host once told (one year).
pub const HSTS: &str = "max-age=31536000";

/// Where the dashboard's certificate and key are.
#[derive(Debug, Clone, PartialEq)]
pub struct TlsFiles {
    /// The certificate chain, PEM, leaf first.
    pub cert: PathBuf,
    /// Its private key, PEM (PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("dashboard TLS certificate {path}: {why}")]
    Cert { path: PathBuf, why: String },
    #[error("dashboard TLS key {path}: {why}")]
    Key { path: PathBuf, why: String },
    #[error("dashboard TLS: the certificate and key do not go together: {0}")]
    Config(String),
}

/// The acceptor for `files`, with a clear error when a file is missing,
/// empty or not PEM, or the key is not the certificate's.
pub fn acceptor(files: &TlsFiles) -> Result<TlsAcceptor, TlsError> {
    let certs = load_certs(&files.cert)?;
    let key = PrivateKeyDer::from_pem_file(&files.key).map_err(|e| TlsError::Key {
        path: files.key.clone(),
        why: e.to_string(),
    })?;
    // ring, the provider zenoh's TLS links already build; rustls deprecates it
    // for aws-lc-rs (post-quantum key exchange), a second crypto library with a C build.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let mut cfg = rustls::ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| TlsError::Config(e.to_string()))?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| TlsError::Config(e.to_string()))?;
    cfg.alpn_protocols = vec![b"http/1.1".to_vec()];
    Ok(TlsAcceptor::from(Arc::new(cfg)))
}

fn load_certs(path: &Path) -> Result<Vec<CertificateDer<'static>>, TlsError> {
    let bad = |why: String| TlsError::Cert {
        path: path.to_path_buf(),
        why,
    };
    let certs = CertificateDer::pem_file_iter(path)
        .map_err(|e| bad(e.to_string()))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| bad(e.to_string()))?;
    if certs.is_empty() {
        return Err(bad("no certificate in the file".into()));
    }
    Ok(certs)
}

/// The TLS listener axum serves on: TCP accepts, handshakes in parallel.
pub fn listener(
    tcp: tokio::net::TcpListener,
    acceptor: TlsAcceptor,
) -> tls_listener::TlsListener<tokio::net::TcpListener, TlsAcceptor> {
    tls_listener::builder(acceptor)
        .handshake_timeout(HANDSHAKE_TIMEOUT)
        .listen(tcp)
}

/// Adds `Strict-Transport-Security` to every answer (HTTPS only).
pub async fn hsts(req: Request, next: Next) -> Response {
    let mut r = next.run(req).await;
    r.headers_mut().insert(
        header::STRICT_TRANSPORT_SECURITY,
        HeaderValue::from_static(HSTS),
    );
    r
}
