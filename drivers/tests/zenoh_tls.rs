//! TLS links with client certificates (the `tls` feature): a certificate authority made with
//! `openssl` signs the listener's certificate and two clients'; a client without a
//! certificate from that authority gets no link, and the access control lets only the
//! `cert:` subject it names publish, counting the other client's refused messages under its
//! certificate's common name.
//!
//! Run: `cargo nextest run --workspace --features symoflow-drivers/tls -E 'binary(zenoh_tls)'`.

#![cfg(feature = "tls")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use symoflow_drivers::zenoh::{
    AccessControl, AccessRule, Session, TlsSettings, ZenohPublisher, ZenohSessionConfig,
    ZenohSubscriber, access_refusals, free_loopback_port, wait_for_link,
};

fn openssl(dir: &Path, args: &[&str]) {
    let out = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("openssl on PATH");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A CA, and a key + certificate signed by it for each common name (with `localhost` and
/// 127.0.0.1 as alternative names, so the listener's certificate matches the endpoint).
fn pki(dir: &Path, names: &[&str]) -> PathBuf {
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "2",
            "-subj",
            "/CN=test-ca",
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
        ],
    );
    let ext = dir.join("ext.cnf");
    std::fs::write(&ext, "subjectAltName=DNS:localhost,IP:127.0.0.1\n").unwrap();
    for n in names {
        let (key, csr, pem) = (format!("{n}.key"), format!("{n}.csr"), format!("{n}.pem"));
        openssl(
            dir,
            &[
                "req",
                "-newkey",
                "rsa:2048",
                "-nodes",
                "-subj",
                &format!("/CN={n}"),
                "-keyout",
                &key,
                "-out",
                &csr,
            ],
        );
        openssl(
            dir,
            &[
                "x509",
                "-req",
                "-in",
                &csr,
                "-CA",
                "ca.pem",
                "-CAkey",
                "ca.key",
                "-CAcreateserial",
                "-days",
                "2",
                "-extfile",
                "ext.cnf",
                "-out",
                &pem,
            ],
        );
    }
    dir.join("ca.pem")
}

fn tls(dir: &Path, ca: &Path, name: &str) -> TlsSettings {
    TlsSettings {
        ca_file: ca.to_path_buf(),
        certificate_file: dir.join(format!("{name}.pem")),
        private_key_file: dir.join(format!("{name}.key")),
        mutual: true,
    }
}

fn client(port: u16, tls: TlsSettings) -> Session {
    ZenohSessionConfig {
        connect: vec![format!("tls/localhost:{port}")],
        tls: Some(tls),
        ..ZenohSessionConfig::default()
    }
    .open()
    .unwrap()
}

#[test]
fn only_the_named_certificate_may_publish() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let ca = pki(dir, &["daemon", "mocap-pc", "intruder"]);
    // Another authority's certificate: no link at all.
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    let other_ca = pki(&other, &["mocap-pc"]);

    let port = free_loopback_port().unwrap();
    let daemon = ZenohSessionConfig {
        listen: vec![format!("tls/127.0.0.1:{port}")],
        tls: Some(tls(dir, &ca, "daemon")),
        access: Some(AccessControl {
            rules: vec![AccessRule {
                name: "partner".into(),
                key_exprs: vec!["test/partner".into()],
                publishers: vec!["cert:mocap-pc".parse().unwrap()],
            }],
            read_only: vec![],
        }),
        ..ZenohSessionConfig::default()
    }
    .open()
    .unwrap();
    let partner = ZenohSubscriber::declare(&daemon, "test/partner", 64).unwrap();

    let forged = client(port, tls(&other, &other_ca, "mocap-pc"));
    assert!(!wait_for_link(&forged, Duration::from_secs(2)));

    let intruder = client(port, tls(dir, &ca, "intruder"));
    let mocap = client(port, tls(dir, &ca, "mocap-pc"));
    assert!(wait_for_link(&intruder, Duration::from_secs(10)));
    assert!(wait_for_link(&mocap, Duration::from_secs(10)));
    let bad = ZenohPublisher::declare(&intruder, "test/partner").unwrap();
    let good = ZenohPublisher::declare(&mocap, "test/partner").unwrap();
    assert!(bad.wait_for_subscribers(Duration::from_secs(10)));
    assert!(good.wait_for_subscribers(Duration::from_secs(10)));
    for _ in 0..5 {
        bad.put(b"intruder").unwrap();
    }
    good.put(b"mocap").unwrap();
    let got = partner
        .recv_timeout(Duration::from_secs(5))
        .unwrap()
        .expect("the mocap frame");
    assert_eq!(got.payload, b"mocap");
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(partner.try_recv().unwrap(), None);

    let t0 = Instant::now();
    let r = loop {
        let r = access_refusals(&daemon, Duration::from_secs(1)).unwrap();
        if r.total >= 5 || t0.elapsed() > Duration::from_secs(5) {
            break r;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(r.total, 5, "{r:?}");
    assert_eq!(r.by_peer.get("intruder").copied(), Some(5), "{r:?}");
}
