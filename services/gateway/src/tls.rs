//! TLS for the gateway (rustls), so the operator token never crosses the tank's
//! LAN in clear: `shoal gateway --tls-cert CERT.pem --tls-key KEY.pem`. The
//! certificate chain and key are PEM files (a key file must be mode 0600, like
//! every secret of shoal's); they are read once at start.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tokio_rustls::rustls;
use tokio_rustls::TlsAcceptor;

/// Where the gateway's certificate chain and private key are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    pub cert: PathBuf,
    pub key: PathBuf,
}

fn read(path: &Path, what: &str) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("cannot read the TLS {what} {}: {e}", path.display()))
}

/// An acceptor for `files`, or an error that names the file and what is wrong.
pub fn acceptor(files: &TlsFiles) -> Result<TlsAcceptor, String> {
    shoal_proto::files::check_private(&files.key).map_err(|e| format!("the TLS key: {e}"))?;
    let certs = rustls_pemfile::certs(&mut read(&files.cert, "certificate")?.as_slice())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| {
            format!(
                "the TLS certificate {} is not PEM: {e}",
                files.cert.display()
            )
        })?;
    if certs.is_empty() {
        return Err(format!(
            "the TLS certificate file {} holds no certificate",
            files.cert.display()
        ));
    }
    let key = rustls_pemfile::private_key(&mut read(&files.key, "key")?.as_slice())
        .map_err(|e| format!("the TLS key {} is not PEM: {e}", files.key.display()))?
        .ok_or_else(|| {
            format!(
                "the TLS key file {} holds no private key",
                files.key.display()
            )
        })?;
    // The provider is named: zenoh and other crates each enable one, so rustls
    // cannot choose a process default by itself.
    let provider = Arc::new(rustls::crypto::aws_lc_rs::default_provider());
    let config = rustls::ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| format!("TLS: {e}"))?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| {
            format!(
                "the TLS key {} does not fit the certificate {}: {e}",
                files.key.display(),
                files.cert.display()
            )
        })?;
    Ok(TlsAcceptor::from(Arc::new(config)))
}
