//! End to end on loopback: a simulated Motive (NatNet 4.1, unicast, local bone poses, two
//! skeletons) and a simulated MVN streamer (MXTP, samples split over three datagrams) play the
//! bundled waving partner to the daemon on the mock OP3 (`daemon/configs/op3-mock.toml` with
//! its partner source replaced); the frames are received and ingested, the engine plans, the
//! control loop ticks and the robot's commanded joints move.
//!
//! Needs the MiniLM text encoder (the venv of `scripts/setup-python.sh`), as the shipped model
//! does.

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "support/mocap_peers.rs"]
mod mocap_peers;

use std::sync::Arc;
use std::time::{Duration, Instant};

use symoflow_daemon::config::{DaemonConfig, PartnerSourceKind};
use symoflow_daemon::input::mxtp::LengthUnit;
use symoflow_daemon::input::natnet::decode::BonePoses;
use symoflow_daemon::input::natnet::{NatNetTransport, StreamUpAxis};
use symoflow_daemon::{Daemon, paths};
use symoflow_drivers::SystemClock;

use mocap_peers::{FakeMotive, FakeMvn, MotiveScript, partner_motion};

fn mock_config() -> DaemonConfig {
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    cfg.partner.file = None;
    cfg.partner.looped = false;
    cfg.control.soft_start_s = 0.3;
    cfg
}

/// Runs the daemon until the robot followed for a while; returns (received, ingested, hops,
/// ticks, largest change of any commanded joint while following, rad).
fn run_until_the_robot_moves(cfg: DaemonConfig) -> (u64, u64, u64, u64, f64) {
    cfg.validate().unwrap();
    let d = Daemon::start(cfg, Arc::new(SystemClock)).unwrap();
    let t0 = Instant::now();
    let mut first: Option<Vec<f64>> = None;
    let mut moved = 0.0f64;
    while t0.elapsed() < Duration::from_secs(25) {
        let s = d.status();
        assert!(s.exit.is_none(), "daemon ended: {:?} {:?}", s.exit, s.input);
        if s.engine.plans_published >= 2 && !s.control.commanded_rad.is_empty() {
            match &first {
                None => first = Some(s.control.commanded_rad.clone()),
                Some(f) => {
                    for (a, b) in f.iter().zip(&s.control.commanded_rad) {
                        moved = moved.max((a - b).abs());
                    }
                }
            }
        }
        // Three seconds at least, so that the counts below mean a steady stream.
        if moved > 0.05 && s.engine.hops >= 4 && t0.elapsed() > Duration::from_secs(3) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // The link's state reaches the status (topic, `symoflow status --json`, the report).
    let link = d
        .status()
        .input
        .link
        .expect("a mocap source reports its link");
    assert!(link.connected, "{link:?}");
    assert!(link.frames > 0 && link.frame_rate_hz > 1.0, "{link:?}");
    let s = d.shutdown();
    (
        s.input.received,
        s.input.ingested,
        s.engine.hops,
        s.control.ticks,
        moved,
    )
}

#[test]
fn the_robot_reacts_to_a_partner_streamed_from_motive_over_natnet() {
    let motion = Arc::new(partner_motion("wave.npy"));
    let script = MotiveScript {
        bone_poses: BonePoses::Local,
        ..MotiveScript::default()
    };
    let motive = FakeMotive::start(0, script, motion);
    let mut cfg = mock_config();
    cfg.partner.source = PartnerSourceKind::Natnet;
    cfg.partner.natnet.server = "127.0.0.1".into();
    cfg.partner.natnet.local = "127.0.0.1".into();
    cfg.partner.natnet.command_port = motive.command_addr.port();
    cfg.partner.natnet.transport = NatNetTransport::Unicast;
    cfg.partner.natnet.up_axis = Some(StreamUpAxis::Y);
    cfg.partner.natnet.bone_poses = Some(BonePoses::Local);
    cfg.partner.natnet.skeleton = Some("Partner".into());
    let (received, ingested, hops, ticks, moved) = run_until_the_robot_moves(cfg);
    assert!(received > 200, "{received} NatNet frames received");
    assert!(ingested > 60, "{ingested} frames ingested");
    assert!(hops >= 4 && ticks > 100, "{hops} hops, {ticks} ticks");
    assert!(
        moved > 0.05,
        "the robot's commands moved {moved} rad at most"
    );
    assert!(
        motive
            .counters
            .modeldef_requests
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 1
    );
}

#[test]
fn the_robot_reacts_to_a_partner_streamed_from_mvn_over_mxtp() {
    let motion = Arc::new(partner_motion("wave.npy"));
    // The daemon's MXTP port: a fresh one on loopback.
    let port = mocap_peers::free_udp_port();
    let mut cfg = mock_config();
    cfg.partner.source = PartnerSourceKind::Mxtp;
    cfg.partner.mxtp.listen = format!("127.0.0.1:{port}");
    cfg.partner.mxtp.position_unit = Some(LengthUnit::Cm);
    let mvn = FakeMvn::start(
        format!("127.0.0.1:{port}").parse().unwrap(),
        60.0,
        10,
        LengthUnit::Cm,
        motion,
    );
    let (received, ingested, hops, ticks, moved) = run_until_the_robot_moves(cfg);
    assert!(received > 100, "{received} MXTP samples received");
    assert!(ingested > 60, "{ingested} frames ingested");
    assert!(hops >= 4 && ticks > 100, "{hops} hops, {ticks} ticks");
    assert!(
        moved > 0.05,
        "the robot's commands moved {moved} rad at most"
    );
    assert!(mvn.sent.load(std::sync::atomic::Ordering::Relaxed) > 100);
}
