//! The dashboard served over HTTPS by the gateway itself: a client that
//! trusts the hospital CA logs in and gets HSTS and a `Secure` cookie; plain
//! HTTP on the same port gets no answer; certificates the gateway cannot use
//! stop it at start with the file named. Certificates are made here with
//! openssl, as `deploy/certs.sh` makes them.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use common::{pw, Server};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_rustls::rustls;
use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, ServerName};
use ward_teleop_gateway::http::tls::{self, TlsFiles};

fn openssl(dir: &Path, args: &[&str]) {
    let out = Command::new("openssl")
        .current_dir(dir)
        .args(args)
        .output()
        .expect("openssl (Debian's openssl package) runs");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A CA and a certificate for localhost / 127.0.0.1 signed by it, in `dir`.
fn make_certs(dir: &Path) -> (PathBuf, TlsFiles) {
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-nodes",
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            "2",
            "-subj",
            "/CN=test-ca",
            "-addext",
            "basicConstraints=critical,CA:TRUE",
            "-addext",
            "keyUsage=critical,keyCertSign",
        ],
    );
    openssl(
        dir,
        &[
            "req",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-nodes",
            "-keyout",
            "dash.key",
            "-out",
            "dash.csr",
            "-subj",
            "/CN=ward-dashboard",
        ],
    );
    std::fs::write(
        dir.join("dash.ext"),
        "basicConstraints=critical,CA:FALSE\nextendedKeyUsage=serverAuth\nsubjectAltName=DNS:localhost,IP:127.0.0.1\n",
    )
    .expect("ext");
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            "dash.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            "dash.pem",
            "-days",
            "2",
            "-extfile",
            "dash.ext",
        ],
    );
    (
        dir.join("ca.pem"),
        TlsFiles {
            cert: dir.join("dash.pem"),
            key: dir.join("dash.key"),
        },
    )
}

/// One HTTP/1.1 exchange over TLS (the client trusts only `ca`): the status
/// code and the headers, lower-cased names.
async fn https(
    addr: std::net::SocketAddr,
    ca: &Path,
    request: String,
) -> (u16, Vec<(String, String)>) {
    let mut roots = rustls::RootCertStore::empty();
    for c in CertificateDer::pem_file_iter(ca).expect("ca") {
        roots.add(c.expect("ca cert")).expect("add");
    }
    #[allow(deprecated)] // ring, as the server (src/http/tls.rs)
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let cfg = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .expect("versions")
        .with_root_certificates(roots)
        .with_no_client_auth();
    let tcp = tokio::net::TcpStream::connect(addr).await.expect("connect");
    let mut tls = tokio_rustls::TlsConnector::from(Arc::new(cfg))
        .connect(ServerName::try_from("localhost").expect("name"), tcp)
        .await
        .expect("TLS handshake with the dashboard's certificate");
    tls.write_all(request.as_bytes()).await.expect("send");
    let mut raw = Vec::new();
    let _ = tls.read_to_end(&mut raw).await;
    let text = String::from_utf8_lossy(&raw);
    let head = text.split("\r\n\r\n").next().unwrap_or("");
    let mut lines = head.lines();
    let status = lines
        .next()
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("an HTTP answer: {text}"));
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    (status, headers)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_serves_https_with_hsts_and_a_secure_cookie() {
    let mut ca = PathBuf::new();
    let s = Server::start_with("https", |dash, dir| {
        let (c, files) = make_certs(dir);
        ca = c;
        dash.tls = Some(files);
    })
    .await;
    let body = format!(r#"{{"username":"op","password":"{}"}}"#, pw("op"));
    let login = format!(
        "POST /api/v1/login HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let (status, headers) = https(s.addr, &ca, login).await;
    assert_eq!(status, 200, "login over HTTPS: {headers:?}");
    let header = |name: &str| {
        headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
            .unwrap_or_else(|| panic!("no {name} in {headers:?}"))
    };
    assert_eq!(header("strict-transport-security"), tls::HSTS);
    let cookie = header("set-cookie");
    assert!(
        cookie.contains("; Secure") && cookie.contains("HttpOnly"),
        "the session cookie over HTTPS: {cookie}"
    );
    // Errors carry HSTS too.
    let (status, headers) = https(
        s.addr,
        &ca,
        "GET /api/v1/state HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n".into(),
    )
    .await;
    assert_eq!(status, 401);
    assert!(headers
        .iter()
        .any(|(k, _)| k == "strict-transport-security"));
    // Plain HTTP on the TLS port: no HTTP answer.
    let mut tcp = tokio::net::TcpStream::connect(s.addr)
        .await
        .expect("connect");
    tcp.write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")
        .await
        .expect("send");
    let mut raw = Vec::new();
    let _ = tokio::time::timeout(
        std::time::Duration::from_secs(15),
        tcp.read_to_end(&mut raw),
    )
    .await;
    assert!(
        !String::from_utf8_lossy(&raw).starts_with("HTTP/"),
        "plain HTTP was answered: {}",
        String::from_utf8_lossy(&raw)
    );
    s.stop().await;
}

#[test]
fn unusable_certificates_are_clear_errors() {
    let dir = std::env::temp_dir().join(format!("ward-tls-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let (_, good) = make_certs(&dir);
    assert!(tls::acceptor(&good).is_ok(), "the good pair loads");
    let missing = TlsFiles {
        cert: dir.join("nothing.pem"),
        key: good.key.clone(),
    };
    let e = tls::acceptor(&missing).err().expect("missing certificate");
    assert!(e.to_string().contains("nothing.pem"), "{e}");
    std::fs::write(dir.join("empty.pem"), "not PEM at all\n").expect("w");
    let empty = TlsFiles {
        cert: dir.join("empty.pem"),
        key: good.key.clone(),
    };
    let e = tls::acceptor(&empty).err().expect("no certificate");
    assert!(matches!(e, tls::TlsError::Cert { .. }), "{e}");
    // The CA's key is not the certificate's.
    let wrong = TlsFiles {
        cert: good.cert.clone(),
        key: dir.join("ca.key"),
    };
    let e = tls::acceptor(&wrong).err().expect("mismatched key");
    assert!(matches!(e, tls::TlsError::Config(_)), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
