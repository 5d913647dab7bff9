//! Who may move the robot: a daemon with an `[access]` section on loopback zenoh. A peer
//! without a valid login cannot open a link; a logged-in peer that is not listed for a key
//! has its partner frames, e-stops and status messages refused by zenoh, and the daemon
//! counts them per peer; the listed peers' frames and e-stop get through. `symoflow estop
//! --connect` and `symoflow status --connect` log in with `--user` / `--password-file`.
//!
//! Needs the MiniLM text encoder (the venv of `scripts/setup-python.sh`), as the shipped model
//! does.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use symoflow_daemon::access::AccessSection;
use symoflow_daemon::config::{DaemonConfig, PartnerSourceKind, ZenohSection};
use symoflow_daemon::input::{PartnerMessage, encode_partner_message};
use symoflow_daemon::{Daemon, paths};
use symoflow_drivers::SystemClock;
use symoflow_drivers::zenoh::{
    Session, UserPassword, ZenohPublisher, ZenohSessionConfig, free_loopback_port, wait_for_link,
};
use symoflow_motion::bvh::UpAxis;
use symoflow_motion::skeleton::rest_positions_on_floor;

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn login(port: u16, user: &str, password: &str) -> Session {
    let s = ZenohSessionConfig {
        auth: Some(UserPassword {
            user: user.into(),
            password: password.into(),
        }),
        ..ZenohSessionConfig::loopback_connector(port)
    }
    .open()
    .unwrap();
    assert!(
        wait_for_link(&s, Duration::from_secs(10)),
        "{user} could not log in"
    );
    s
}

fn frame(seq: u64) -> Vec<u8> {
    let rest = rest_positions_on_floor();
    encode_partner_message(&PartnerMessage {
        seq,
        stamp_s: 10.0 + seq as f64 / 30.0,
        up: UpAxis::Z,
        names: None,
        joints: rest.iter().map(|p| p.to_array()).collect(),
    })
}

/// Whether the zenoh e-stop has latched the daemon (the partner watchdog may latch it too,
/// for another reason).
fn zenoh_estop_latched(d: &symoflow_daemon::DaemonHandle) -> bool {
    d.latch()
        .state()
        .reasons
        .iter()
        .any(|r| r == symoflow_daemon::safety::socket::ZENOH_ESTOP_CAUSE)
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn only_listed_peers_publish_and_refusals_are_counted() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let users = write(
        dir,
        "users",
        "mocap:mocap-secret\noperator:op-secret\nviewer:view-secret\n",
    );
    let viewer_password = write(dir, "viewer-password", "view-secret\n");
    let wrong_password = write(dir, "wrong-password", "guess\n");

    let port = free_loopback_port().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    cfg.telemetry.zenoh = ZenohSection {
        listen: vec![endpoint.clone()],
        ..ZenohSection::default()
    };
    cfg.telemetry.status_rate_hz = 10.0;
    // The partner arrives on the telemetry session's endpoint.
    cfg.partner.source = PartnerSourceKind::Zenoh;
    cfg.partner.file = None;
    cfg.access = Some(AccessSection {
        users_file: Some(users.clone()),
        partner: vec!["user:mocap".into()],
        estop: vec!["user:operator".into()],
        prompt: vec!["user:operator".into()],
        ..AccessSection::default()
    });
    let d = Daemon::start(cfg.clone(), Arc::new(SystemClock)).unwrap();
    let partner_key = cfg.partner.key.clone();

    // No login, or a wrong password: no link at all.
    let anonymous = ZenohSessionConfig::loopback_connector(port).open().unwrap();
    assert!(!wait_for_link(&anonymous, Duration::from_millis(1500)));
    let wrong = ZenohSessionConfig {
        auth: Some(UserPassword {
            user: "viewer".into(),
            password: "guess".into(),
        }),
        ..ZenohSessionConfig::loopback_connector(port)
    }
    .open()
    .unwrap();
    assert!(!wait_for_link(&wrong, Duration::from_millis(1500)));

    // A logged-in viewer may not publish frames, e-stops or a status.
    let viewer = login(port, "viewer", "view-secret");
    let viewer_zid = viewer.zid().to_string();
    let frames = ZenohPublisher::declare(&viewer, &partner_key).unwrap();
    let estop = ZenohPublisher::declare(&viewer, "symoflow/op3/estop").unwrap();
    let status = ZenohPublisher::declare(&viewer, "symoflow/op3/status").unwrap();
    assert!(frames.wait_for_subscribers(Duration::from_secs(10)));
    assert!(estop.wait_for_subscribers(Duration::from_secs(10)));
    for seq in 0..20 {
        frames.put(&frame(seq)).unwrap();
    }
    estop.put(b"pressed").unwrap();
    // (Nobody on the daemon's side subscribes to its status, so zenoh does not even send
    // this one; drivers/tests/zenoh_access.rs shows a read-only key's refusal.)
    status.put(b"{\"state\":\"fine\"}").unwrap();
    wait_for("the viewer's refusals", Duration::from_secs(10), || {
        let a = d.status().access;
        a.is_some_and(|a| a.refused_by_peer.get(&viewer_zid).copied() >= Some(21))
    });
    let s = d.status();
    assert_eq!(s.input.received, 0, "a refused frame reached the input");
    assert!(!zenoh_estop_latched(&d), "a refused e-stop latched");
    let access = s.access.unwrap();
    assert!(access.refused >= 21, "{access:?}");
    assert_eq!(access.read_error, None);

    // The mocap peer's frames arrive.
    let mocap = login(port, "mocap", "mocap-secret");
    let mocap_frames = ZenohPublisher::declare(&mocap, &partner_key).unwrap();
    let mut seq = 100;
    wait_for("the mocap peer's frames", Duration::from_secs(10), || {
        mocap_frames.put(&frame(seq)).unwrap();
        seq += 1;
        d.status().input.received >= 5
    });
    let mocap_zid = mocap.zid().to_string();
    assert_eq!(
        d.status()
            .access
            .unwrap()
            .refused_by_peer
            .get(&mocap_zid)
            .copied(),
        None
    );
    // ... but not its e-stop (only the operator's).
    let mocap_estop = ZenohPublisher::declare(&mocap, "symoflow/op3/estop").unwrap();
    mocap_estop.put(b"pressed").unwrap();
    wait_for(
        "the mocap peer's refused e-stop",
        Duration::from_secs(10),
        || {
            d.status()
                .access
                .is_some_and(|a| a.refused_by_peer.contains_key(&mocap_zid))
        },
    );
    assert!(!zenoh_estop_latched(&d));

    // `symoflow estop --connect` logs in as the operator and latches; a wrong password is a
    // clear failure, not a silent "pressed".
    let symoflow = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_symoflow"))
            .args(args)
            .env("SYMOFLOW_RUNTIME_DIR", dir.join("no-daemons-here"))
            .output()
            .unwrap()
    };
    let out = symoflow(&[
        "estop",
        "--robot",
        "op3",
        "--connect",
        &endpoint,
        "--user",
        "operator",
        "--password-file",
        wrong_password.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("no zenoh link") && err.contains("--user"),
        "{err}"
    );
    assert!(!zenoh_estop_latched(&d));
    let operator_password = write(dir, "operator-password", "op-secret\n");
    let out = symoflow(&[
        "estop",
        "--robot",
        "op3",
        "--connect",
        &endpoint,
        "--user",
        "operator",
        "--password-file",
        operator_password.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    wait_for("the operator's e-stop", Duration::from_secs(10), || {
        zenoh_estop_latched(&d)
    });

    // The viewer may read the status (and sees the refusals in it).
    let out = symoflow(&[
        "status",
        "--connect",
        &endpoint,
        "--robot",
        "op3",
        "--user",
        "viewer",
        "--password-file",
        viewer_password.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("messages refused"),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );

    d.shutdown();
}

#[test]
fn access_config_errors_name_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let base = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    let check = |a: AccessSection| {
        let mut c = base.clone();
        c.access = Some(a);
        c.validate().unwrap_err()
    };
    let e = check(AccessSection {
        partner: vec!["mocap".into()],
        ..AccessSection::default()
    });
    assert_eq!(e.key, "access.partner[0]");
    let e = check(AccessSection {
        estop: vec!["user:operator".into()],
        ..AccessSection::default()
    });
    assert_eq!(e.key, "access.estop[0]");
    assert!(e.allowed.contains("users_file"), "{e}");
    let e = check(AccessSection {
        partner: vec!["cert:mocap-pc".into()],
        ..AccessSection::default()
    });
    assert!(e.allowed.contains("tls"), "{e}");
    let bad_users = write(dir, "users", "mocap:x\nbroken line\n");
    let e = check(AccessSection {
        users_file: Some(bad_users),
        ..AccessSection::default()
    });
    assert_eq!(e.key, "access.users_file");
    assert!(e.allowed.contains("line 2"), "{e}");
    let e = check(AccessSection {
        user: Some("daemon".into()),
        ..AccessSection::default()
    });
    assert_eq!(e.key, "access.password_file");
}
