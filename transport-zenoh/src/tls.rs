//! The run's certificates, made per run by the launcher (`rcgen`): a CA that exists for this run
//! only, a certificate for the learner (naming the address it listens on, which joining
//! processes verify), one for the launcher and one per agent host. A process of another run
//! holds another CA's certificate and is refused at the TLS handshake.

use crate::net::{NetError, TlsFiles, certificate_name};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};
use std::path::{Path, PathBuf};

/// The folder of a run's certificates.
pub fn tls_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("tls")
}

/// Makes a CA for run `run_id` and certificates for the learner (with `learner_names` as its
/// subject alternative names: the IP addresses or host names it is reached by; an IP address is
/// named as one), the launcher
/// and each of `hosts`' agents, in `dir` (created, keys readable by this user only). Returns the
/// certificate names the learner admits.
pub fn make_run_certificates(
    dir: &Path,
    run_id: &str,
    learner_names: &[String],
    hosts: &[String],
) -> Result<Vec<String>, NetError> {
    let fail = |e: rcgen::Error| NetError::Certificate(e.to_string());
    std::fs::create_dir_all(dir).map_err(|source| NetError::TlsFile { path: dir.to_owned(), source })?;
    let ca_key = KeyPair::generate().map_err(fail)?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(fail)?;
    ca.distinguished_name.push(DnType::CommonName, format!("anf run {run_id} CA"));
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    let ca_cert = ca.self_signed(&ca_key).map_err(fail)?;
    write(&dir.join("ca.pem"), &ca_cert.pem(), false)?;
    let issuer = Issuer::new(ca, ca_key);
    let mut names = Vec::new();
    let mut leaf = |name: String, alt_names: Vec<String>| -> Result<(), NetError> {
        let key = KeyPair::generate().map_err(fail)?;
        let mut params = CertificateParams::new(alt_names).map_err(fail)?;
        params.distinguished_name.push(DnType::CommonName, name.clone());
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
        let cert = params.signed_by(&key, &issuer).map_err(fail)?;
        let files = TlsFiles::in_dir(dir, &name);
        write(&files.certificate, &cert.pem(), false)?;
        write(&files.key, &key.serialize_pem(), true)?;
        names.push(name);
        Ok(())
    };
    leaf(certificate_name("learner", None), learner_names.to_vec())?;
    leaf(certificate_name("launcher", None), vec!["anf-launcher".to_owned()])?;
    for host in hosts {
        leaf(certificate_name("agent", Some(host)), vec![format!("anf-agent-{host}")])?;
    }
    Ok(names)
}

fn write(path: &Path, text: &str, secret: bool) -> Result<(), NetError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let io = |source| NetError::TlsFile { path: path.to_owned(), source };
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true).mode(if secret { 0o600 } else { 0o644 });
    options.open(path).and_then(|mut f| f.write_all(text.as_bytes())).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_run_gets_a_ca_and_one_certificate_per_member_with_private_keys() {
        let dir = tempfile::tempdir().unwrap();
        let names = make_run_certificates(dir.path(), "r1", &["10.77.0.1".into()], &["host-b".into(), "host-c".into()])
            .unwrap();
        assert_eq!(names, ["anf-learner", "anf-launcher", "anf-agent-host-b", "anf-agent-host-c"]);
        for name in &names {
            let files = TlsFiles::in_dir(dir.path(), name);
            files.check().unwrap();
            let mode = std::fs::metadata(&files.key).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{name}'s key is readable by its owner only");
            let pem = std::fs::read_to_string(&files.certificate).unwrap();
            assert!(pem.starts_with("-----BEGIN CERTIFICATE-----"), "{name}");
        }
        let missing = TlsFiles::in_dir(dir.path(), "anf-agent-host-z").check().unwrap_err().to_string();
        assert!(missing.contains("anf-agent-host-z.pem"), "{missing}");
    }
}
