//! How a process joins a run's network: the learner's endpoint, mutual TLS with the run's
//! certificates, and zenoh's configuration (built here, once, for every role).
//!
//! Secure by default: only QUIC links (TLS 1.3), both sides show a certificate of the run's CA, the
//! learner binds only the address it is given, the learner's router admits only the
//! certificate names of the run, each to its role's messages on the run's keys (an ACL, deny
//! by default: [`crate::acl`]), and there is no multicast or gossip scouting.

use crate::acl::Members;
use crate::keys::Keys;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A network setting could not be used.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// zenoh refused its configuration or could not open the session.
    #[error("{what}: {detail}")]
    Zenoh {
        /// What was being done.
        what: String,
        /// zenoh's message.
        detail: String,
    },
    /// A TLS file is missing or unreadable.
    #[error(
        "TLS file {path}: {source}; the run's certificates are made by `anf train --remote` (in the run folder's tls/) or given with --tls-dir"
    )]
    TlsFile {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// No learner's router took this process's connection.
    #[error(
        "the {what} cannot reach the learner at {endpoint} within {waited:?} ({detail}): check that the run is up and \
         the address is the learner's --listen, and that this host's certificates are the run's (a certificate of \
         another run's CA, or a name the run does not admit, is refused in the TLS handshake)"
    )]
    Unreachable {
        /// The joining process.
        what: String,
        /// The learner's address.
        endpoint: SocketAddr,
        /// How long it tried.
        waited: Duration,
        /// zenoh's message.
        detail: String,
    },
    /// A certificate could not be made.
    #[error("cannot make the run's certificates: {0}")]
    Certificate(String),
}

impl NetError {
    pub(crate) fn zenoh(what: impl Into<String>, e: impl std::fmt::Display) -> NetError {
        NetError::Zenoh { what: what.into(), detail: e.to_string() }
    }
}

/// One process's TLS files: the run's CA certificate, its own certificate and key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// The CA every peer's certificate must be signed by.
    pub ca: PathBuf,
    /// This process's certificate.
    pub certificate: PathBuf,
    /// Its private key.
    pub key: PathBuf,
}

impl TlsFiles {
    /// The files of certificate `name` in `dir`: `ca.pem`, `<name>.pem`, `<name>.key`.
    pub fn in_dir(dir: &Path, name: &str) -> TlsFiles {
        TlsFiles {
            ca: dir.join("ca.pem"),
            certificate: dir.join(format!("{name}.pem")),
            key: dir.join(format!("{name}.key")),
        }
    }

    /// Checks that every file can be read, naming the first that cannot.
    pub fn check(&self) -> Result<(), NetError> {
        for path in [&self.ca, &self.certificate, &self.key] {
            std::fs::File::open(path).map_err(|source| NetError::TlsFile { path: path.clone(), source })?;
        }
        Ok(())
    }
}

/// The certificate name of the learner, the launcher and an agent (what the ACL admits).
pub fn certificate_name(role: &str, host: Option<&str>) -> String {
    match host {
        Some(host) => format!("anf-{role}-{host}"),
        None => format!("anf-{role}"),
    }
}

/// How long a joining process keeps trying to reach the learner before it gives up.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(15);

/// QUIC (TLS 1.3 inside, mutual authentication with the same certificates), not zenoh's TLS
/// link: in zenoh 1.10 that link reads and writes one rustls stream from two threads at once,
/// which is unsound (eclipse-zenoh/zenoh#2557), and here it crashed learners and actors in
/// the `tx-0` thread (a corrupted `rustls::Error`, SIGSEGV and SIGILL) under load.
fn quic_endpoint(address: SocketAddr) -> String {
    format!("quic/{address}")
}

fn insert(config: &mut zenoh::Config, key: &str, value: serde_json::Value) -> Result<(), NetError> {
    config.insert_json5(key, &value.to_string()).map_err(|e| NetError::zenoh(format!("zenoh setting {key}"), e))
}

fn path_text(path: &Path) -> String {
    path.to_string_lossy().into_owned()
}

/// What every role shares: TLS only, mutual authentication, no scouting.
fn base(mode: &str, tls: &TlsFiles) -> Result<zenoh::Config, NetError> {
    tls.check()?;
    let mut config = zenoh::Config::default();
    insert(&mut config, "mode", mode.into())?;
    insert(&mut config, "scouting/multicast/enabled", false.into())?;
    insert(&mut config, "scouting/gossip/enabled", false.into())?;
    insert(&mut config, "transport/link/protocols", serde_json::json!(["quic"]))?;
    insert(&mut config, "transport/link/tls/root_ca_certificate", path_text(&tls.ca).into())?;
    insert(&mut config, "transport/link/tls/enable_mtls", true.into())?;
    // A stalled peer (the learner in a debugger, a link down) is noticed after this lease and
    // the link is opened again when it is back; delivery across that is this crate's job.
    insert(&mut config, "transport/link/tx/lease", 4000.into())?;
    Ok(config)
}

/// The learner's router: listens on `listen` only, admits `members`, each to its role's
/// messages on the run's keys, and takes no message longer than `max_message` bytes.
pub fn router_config(
    listen: SocketAddr,
    tls: &TlsFiles,
    keys: &Keys,
    members: &Members,
    max_message: usize,
) -> Result<zenoh::Config, NetError> {
    let mut config = base("router", tls)?;
    // zenoh's default is 1 GiB: a peer could make the learner hold that much per message.
    insert(&mut config, "transport/link/rx/max_message_size", (max_message as u64).into())?;
    insert(&mut config, "listen/endpoints", serde_json::json!([quic_endpoint(listen)]))?;
    insert(&mut config, "connect/endpoints", serde_json::json!([]))?;
    insert(&mut config, "transport/link/tls/listen_certificate", path_text(&tls.certificate).into())?;
    insert(&mut config, "transport/link/tls/listen_private_key", path_text(&tls.key).into())?;
    let acl = crate::acl::access_control(keys, members);
    insert(&mut config, "access_control", acl)?;
    Ok(config)
}

/// A process that joins: a client of the learner's router at `endpoint`.
pub fn client_config(endpoint: SocketAddr, tls: &TlsFiles) -> Result<zenoh::Config, NetError> {
    let mut config = base("client", tls)?;
    insert(&mut config, "connect/endpoints", serde_json::json!([quic_endpoint(endpoint)]))?;
    insert(&mut config, "listen/endpoints", serde_json::json!([]))?;
    insert(&mut config, "connect/timeout_ms", (CONNECT_TIMEOUT.as_millis() as i64).into())?;
    insert(&mut config, "connect/exit_on_failure", true.into())?;
    insert(&mut config, "connect/retry", serde_json::json!({"period_init_ms": 100, "period_max_ms": 1000}))?;
    insert(&mut config, "transport/link/tls/connect_certificate", path_text(&tls.certificate).into())?;
    insert(&mut config, "transport/link/tls/connect_private_key", path_text(&tls.key).into())?;
    Ok(config)
}

/// Joins the learner's router at `endpoint` as a client (`what` names the process in errors),
/// trying for [`CONNECT_TIMEOUT`].
pub fn connect(endpoint: SocketAddr, tls: &TlsFiles, what: &str) -> Result<zenoh::Session, NetError> {
    use zenoh::Wait;
    zenoh::open(client_config(endpoint, tls)?).wait().map_err(|e| NetError::Unreachable {
        what: what.to_owned(),
        endpoint,
        waited: CONNECT_TIMEOUT,
        detail: e.to_string().split(" at /").next().unwrap_or_default().to_owned(),
    })
}

/// Opens a zenoh session with `config`; `what` names it in errors.
pub fn open(config: zenoh::Config, what: &str) -> Result<zenoh::Session, NetError> {
    use zenoh::Wait;
    zenoh::open(config).wait().map_err(|e| NetError::zenoh(format!("cannot open the {what}'s zenoh session"), e))
}
