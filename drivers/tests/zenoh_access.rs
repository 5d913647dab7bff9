//! Access control on a zenoh session, over loopback: user / password login decides who gets a
//! link, the ACL decides who may publish where, and what it refused is counted per peer.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::{Duration, Instant};

use zenoh::Wait as _;

use symoflow_drivers::zenoh::{
    AccessControl, AccessRule, Session, UserPassword, ZenohPublisher, ZenohSessionConfig,
    ZenohSubscriber, access_refusals, free_loopback_port, wait_for_link,
};

fn connector(port: u16, login: Option<(&str, &str)>) -> Session {
    ZenohSessionConfig {
        auth: login.map(|(user, password)| UserPassword {
            user: user.into(),
            password: password.into(),
        }),
        ..ZenohSessionConfig::loopback_connector(port)
    }
    .open()
    .unwrap()
}

fn listener(port: u16, users: &std::path::Path, access: Option<AccessControl>) -> Session {
    ZenohSessionConfig {
        users_file: Some(users.to_path_buf()),
        access,
        ..ZenohSessionConfig::loopback_listener(port)
    }
    .open()
    .unwrap()
}

#[test]
fn only_a_valid_login_gets_a_link() {
    let dir = tempfile::tempdir().unwrap();
    let users = dir.path().join("users");
    std::fs::write(&users, "mocap:secret\n").unwrap();
    let port = free_loopback_port().unwrap();
    let _daemon = listener(port, &users, None);
    // Refused peers keep retrying in the background; a valid login still gets through.
    let wrong = connector(port, Some(("mocap", "guess")));
    assert!(!wait_for_link(&wrong, Duration::from_secs(1)));
    let unknown = connector(port, Some(("viewer", "secret")));
    assert!(!wait_for_link(&unknown, Duration::from_secs(1)));
    let anonymous = connector(port, None);
    assert!(!wait_for_link(&anonymous, Duration::from_secs(1)));
    let good = connector(port, Some(("mocap", "secret")));
    assert!(wait_for_link(&good, Duration::from_secs(5)));
}

#[test]
fn the_acl_refuses_unlisted_publishers_and_counts_them() {
    let dir = tempfile::tempdir().unwrap();
    let users = dir.path().join("users");
    std::fs::write(&users, "mocap:m\nviewer:v\n").unwrap();
    let port = free_loopback_port().unwrap();
    let access = AccessControl {
        rules: vec![AccessRule {
            name: "partner".into(),
            key_exprs: vec!["test/partner".into()],
            publishers: vec!["user:mocap".parse().unwrap()],
        }],
        read_only: vec!["test/status".into()],
    };
    let daemon = listener(port, &users, Some(access));
    let partner = ZenohSubscriber::declare(&daemon, "test/partner", 64).unwrap();
    let status = ZenohSubscriber::declare(&daemon, "test/status", 64).unwrap();
    let free = ZenohSubscriber::declare(&daemon, "test/free", 64).unwrap();
    assert_eq!(
        access_refusals(&daemon, Duration::from_secs(1))
            .unwrap()
            .total,
        0
    );

    let viewer = connector(port, Some(("viewer", "v")));
    assert!(wait_for_link(&viewer, Duration::from_secs(5)));
    let mocap = connector(port, Some(("mocap", "m")));
    assert!(wait_for_link(&mocap, Duration::from_secs(5)));
    let v_partner = ZenohPublisher::declare(&viewer, "test/partner").unwrap();
    let v_status = ZenohPublisher::declare(&viewer, "test/status").unwrap();
    let v_free = ZenohPublisher::declare(&viewer, "test/free").unwrap();
    let m_partner = ZenohPublisher::declare(&mocap, "test/partner").unwrap();
    let m_status = ZenohPublisher::declare(&mocap, "test/status").unwrap();
    // zenoh sends a sample only once the publisher knows of a subscriber.
    for p in [&v_partner, &v_status, &v_free, &m_partner, &m_status] {
        assert!(
            p.wait_for_subscribers(Duration::from_secs(10)),
            "{}",
            p.key()
        );
    }
    for _ in 0..10 {
        v_partner.put(b"from viewer").unwrap();
    }
    for _ in 0..3 {
        v_status.put(b"forged status").unwrap();
        m_status.put(b"forged status").unwrap();
    }
    v_free.put(b"free for all").unwrap();
    m_partner.put(b"from mocap").unwrap();

    // The listed publisher's sample and the unprotected key arrive; nothing else does.
    let got = partner
        .recv_timeout(Duration::from_secs(5))
        .unwrap()
        .expect("mocap's frame");
    assert_eq!(got.payload, b"from mocap");
    assert_eq!(
        free.recv_timeout(Duration::from_secs(5))
            .unwrap()
            .expect("the free key")
            .payload,
        b"free for all"
    );
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(partner.try_recv().unwrap(), None);
    assert_eq!(status.try_recv().unwrap(), None);

    let t0 = Instant::now();
    let refused = loop {
        let r = access_refusals(&daemon, Duration::from_secs(1)).unwrap();
        if r.total >= 16 || t0.elapsed() > Duration::from_secs(5) {
            break r;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(refused.total, 16, "{refused:?}");
    assert_eq!(
        refused.by_peer.get(&viewer.zid().to_string()).copied(),
        Some(13)
    );
    assert_eq!(
        refused.by_peer.get(&mocap.zid().to_string()).copied(),
        Some(3)
    );

    // The count stays after the peer leaves.
    let viewer_zid = viewer.zid().to_string();
    drop((v_partner, v_status, v_free));
    viewer.close().wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let r = access_refusals(&daemon, Duration::from_secs(1)).unwrap();
    assert_eq!(r.by_peer.get(&viewer_zid).copied(), Some(13), "{r:?}");
}
