//! The gateway's HTTP server against hostile and careless clients, over real
//! sockets on loopback: half-sent requests are cut off, a flood of connections is
//! refused with a clear answer rather than exhausting the process, oversized
//! bodies get problem JSON, a kept-alive connection survives bodies the handler
//! never needed, and HTTPS serves with the configured certificate.

use std::sync::Arc;
use std::time::Duration;

use shoal_e2e::zenoh_pair;
use shoal_gateway::server::ServerLimits;
use shoal_gateway::{AppState, GatewayConfig, Token};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_util::sync::CancellationToken;

const OPERATOR: &str = "operator-token-0123456789";

struct Served {
    addr: std::net::SocketAddr,
    shutdown: CancellationToken,
    _sessions: (zenoh::Session, zenoh::Session),
}

impl Drop for Served {
    fn drop(&mut self) {
        self.shutdown.cancel();
    }
}

async fn serve(limits: ServerLimits, tls: Option<shoal_gateway::tls::TlsFiles>) -> Served {
    shoal_e2e::init_logs();
    let (gw, other) = zenoh_pair().await;
    let mut config = GatewayConfig::new(
        "127.0.0.1:0".parse().unwrap(),
        Token::new(OPERATOR).unwrap(),
    );
    config.limits = limits;
    config.tls = tls;
    let shutdown = CancellationToken::new();
    let state = AppState::connect(config, gw.clone(), shutdown.clone())
        .await
        .unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(shoal_gateway::serve(state, listener, shutdown.clone()));
    Served {
        addr,
        shutdown,
        _sessions: (gw, other),
    }
}

/// Read until the server closes (or `within` passes); what it sent.
async fn read_to_close(s: &mut (impl AsyncRead + Unpin), within: Duration) -> Option<String> {
    let mut out = Vec::new();
    match tokio::time::timeout(within, s.read_to_end(&mut out)).await {
        Ok(_) => Some(String::from_utf8_lossy(&out).to_string()),
        Err(_) => None,
    }
}

/// One response on a kept-alive connection: the head, and the body by
/// Content-Length.
async fn read_response(s: &mut (impl AsyncRead + Unpin)) -> (u16, String, String) {
    let mut buf = Vec::new();
    let mut byte = [0u8; 1];
    while !buf.ends_with(b"\r\n\r\n") {
        assert_eq!(
            s.read(&mut byte).await.unwrap(),
            1,
            "the server closed mid-head: {}",
            String::from_utf8_lossy(&buf)
        );
        buf.push(byte[0]);
    }
    let head = String::from_utf8_lossy(&buf).to_string();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    let len: usize = head
        .lines()
        .find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("content-length:")
                .map(|v| v.trim().parse().unwrap())
        })
        .unwrap_or(0);
    let mut body = vec![0u8; len];
    s.read_exact(&mut body).await.unwrap();
    (status, head, String::from_utf8_lossy(&body).to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_sent_requests_are_cut_off_and_a_flood_is_refused_clearly() {
    let limits = ServerLimits {
        header_read_timeout: Duration::from_secs(1),
        max_connections: 40,
        ..ServerLimits::default()
    };
    let g = serve(limits, None).await;
    // 40 slowloris connections take every slot...
    let mut slow = Vec::new();
    for _ in 0..40 {
        let mut s = TcpStream::connect(g.addr).await.unwrap();
        s.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\n")
            .await
            .unwrap();
        slow.push(s);
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    // ... so the next client is told, at once, in problem JSON.
    let mut extra = TcpStream::connect(g.addr).await.unwrap();
    let answer = read_to_close(&mut extra, Duration::from_secs(5))
        .await
        .expect("a client over the limit is answered and closed");
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(
        answer.contains("application/problem+json") && answer.contains("40 connections"),
        "{answer}"
    );
    // The half-sent requests are closed once their head is late...
    for s in &mut slow {
        let end = read_to_close(s, Duration::from_secs(5)).await;
        assert!(
            end.is_some(),
            "a half-sent request was still held open after 5 s"
        );
    }
    // ... and the slots are free again.
    let mut s = TcpStream::connect(g.addr).await.unwrap();
    s.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let (status, _, body) = read_response(&mut s).await;
    assert_eq!(status, 200, "{body}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keep_alive_survives_unread_bodies_and_big_bodies_get_problem_json() {
    let limits = ServerLimits {
        max_body_bytes: 1024,
        ..ServerLimits::default()
    };
    let g = serve(limits, None).await;
    let mut s = TcpStream::connect(g.addr).await.unwrap();
    // Bodies on routes that take none, and refused missions: 300 requests, one
    // connection, every one answered.
    for i in 0..300 {
        let body = format!("{{\"junk\":{i}}}");
        let req = match i % 3 {
            0 => format!("GET /api/health HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n\r\n{body}", body.len()),
            1 => format!(
                "POST /api/fish/1/missions HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {OPERATOR}\r\n\
                 Content-Length: {}\r\n\r\n{body}",
                body.len()
            ),
            _ => format!("GET /api/nowhere HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n\r\n{body}", body.len()),
        };
        s.write_all(req.as_bytes()).await.unwrap();
        let (status, head, body) = read_response(&mut s).await;
        assert!(
            matches!(status, 200 | 400 | 404),
            "request {i}: {status} {body}"
        );
        assert!(
            !head.to_ascii_lowercase().contains("connection: close"),
            "request {i} closed the connection: {head}"
        );
    }
    // Too big: problem JSON, and the connection is said to close.
    let big = "x".repeat(4096);
    let req = format!(
        "POST /api/fish/1/missions HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {OPERATOR}\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{big}",
        big.len()
    );
    s.write_all(req.as_bytes()).await.unwrap();
    let (status, head, body) = read_response(&mut s).await;
    assert_eq!(status, 413, "{body}");
    let head = head.to_ascii_lowercase();
    assert!(
        head.contains("application/problem+json") && head.contains("connection: close"),
        "{head}"
    );
    let p: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert!(
        p["detail"].as_str().unwrap().contains("1024 bytes"),
        "{body}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn https_serves_with_the_configured_certificate_and_plain_http_gets_nothing() {
    let dir = tempfile::tempdir().unwrap();
    shoal_e2e::tls::make_certs(dir.path(), &["gateway"]);
    let files = shoal_gateway::tls::TlsFiles {
        cert: dir.path().join("gateway.pem"),
        key: dir.path().join("gateway.key"),
    };
    // A key others can read is refused by name.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&files.key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = shoal_gateway::tls::acceptor(&files)
        .err()
        .expect("a world-readable key is refused");
    assert!(e.contains("gateway.key") && e.contains("chmod 600"), "{e}");
    std::fs::set_permissions(&files.key, std::fs::Permissions::from_mode(0o600)).unwrap();

    let g = serve(ServerLimits::default(), Some(files)).await;
    let mut roots = tokio_rustls::rustls::RootCertStore::empty();
    let ca = std::fs::read(dir.path().join("ca.pem")).unwrap();
    for c in rustls_pemfile::certs(&mut ca.as_slice()) {
        roots.add(c.unwrap()).unwrap();
    }
    let provider = Arc::new(tokio_rustls::rustls::crypto::aws_lc_rs::default_provider());
    let client = tokio_rustls::rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let connector = tokio_rustls::TlsConnector::from(Arc::new(client));
    let tcp = TcpStream::connect(g.addr).await.unwrap();
    let name = tokio_rustls::rustls::pki_types::ServerName::try_from("localhost").unwrap();
    let mut tls = connector
        .connect(name, tcp)
        .await
        .expect("TLS handshake with the gateway");
    tls.write_all(b"GET /api/health HTTP/1.1\r\nHost: localhost\r\n\r\n")
        .await
        .unwrap();
    let (status, _, body) = read_response(&mut tls).await;
    assert_eq!(status, 200, "{body}");
    assert!(body.contains("\"status\":\"ok\""), "{body}");

    // Plain HTTP on the HTTPS port: no HTTP answer, the token would not be read.
    let mut plain = TcpStream::connect(g.addr).await.unwrap();
    plain
        .write_all(
            format!(
                "GET /api/health HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {OPERATOR}\r\n\r\n"
            )
            .as_bytes(),
        )
        .await
        .unwrap();
    let answer = read_to_close(&mut plain, Duration::from_secs(12))
        .await
        .unwrap_or_default();
    assert!(
        !answer.starts_with("HTTP/"),
        "plain HTTP was answered on the TLS port: {answer}"
    );
}
