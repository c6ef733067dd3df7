//! The TLS client configuration of the uplink: rustls with the ring provider, the configured
//! CA as the only trust anchor, and an optional client certificate. Files are read once, at
//! start, so a missing or malformed one is an error naming it rather than a retry loop.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use rustls::{ClientConfig, RootCertStore};

/// Why the TLS files cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("{}: {source}", path.display())]
    Pem {
        path: PathBuf,
        source: rustls::pki_types::pem::Error,
    },
    #[error("{}: no certificate in it", .0.display())]
    NoCertificate(PathBuf),
    #[error("{}: {source}", path.display())]
    Rustls {
        path: PathBuf,
        source: rustls::Error,
    },
}

/// A client config trusting only `ca`, with a client certificate chain and key if given.
pub fn client_config(
    ca: &Path,
    client: Option<(&Path, &Path)>,
) -> Result<Arc<ClientConfig>, TlsError> {
    let mut roots = RootCertStore::empty();
    let mut any = false;
    for cert in read_certs(ca)? {
        roots.add(cert).map_err(|source| TlsError::Rustls {
            path: ca.to_path_buf(),
            source,
        })?;
        any = true;
    }
    if !any {
        return Err(TlsError::NoCertificate(ca.to_path_buf()));
    }
    // ring rather than rustls's default aws-lc-rs: no C/cmake build on the box's toolchain.
    // rustls 0.23.48 deprecates it for lacking post-quantum key exchange, which Mosquitto
    // (OpenSSL 3.0 on Debian 12) does not offer either.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let builder = ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|source| TlsError::Rustls {
            path: ca.to_path_buf(),
            source,
        })?
        .with_root_certificates(roots);
    let config = match client {
        None => builder.with_no_client_auth(),
        Some((cert, key)) => {
            let chain = read_certs(cert)?;
            if chain.is_empty() {
                return Err(TlsError::NoCertificate(cert.to_path_buf()));
            }
            let key = PrivateKeyDer::from_pem_file(key).map_err(|source| TlsError::Pem {
                path: key.to_path_buf(),
                source,
            })?;
            builder
                .with_client_auth_cert(chain, key)
                .map_err(|source| TlsError::Rustls {
                    path: cert.to_path_buf(),
                    source,
                })?
        }
    };
    Ok(Arc::new(config))
}

fn read_certs(path: &Path) -> Result<Vec<CertificateDer<'static>>, TlsError> {
    let pem = |source| TlsError::Pem {
        path: path.to_path_buf(),
        source,
    };
    CertificateDer::pem_file_iter(path)
        .map_err(pem)?
        .collect::<Result<Vec<_>, _>>()
        .map_err(pem)
}
