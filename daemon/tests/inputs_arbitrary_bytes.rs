//! Hardened inputs, the daemon's own decoders: the TOML config (`DaemonConfig::from_toml_str`,
//! then `validate`) on arbitrary text and on edited copies of the shipped `daemon/configs/*.toml`,
//! and the partner skeleton message from zenoh (`decode_partner_message`, then `to_raw`) on
//! arbitrary bytes and edited valid messages; NatNet datagrams (frames, model definitions and
//! server info in 3.1 / 4.0 / 4.1 framing, `decode_server_message`, and a whole NatNet source's
//! datagram handling) and MXTP datagrams (header, type-02 items, the reassembler, an MXTP
//! source) on arbitrary bytes and edited valid ones; the robots' `safety.toml` (parsed, validated and
//! resolved against the robot), the zenoh e-stop payload and the e-stop socket's request lines.
//! Each returns `Ok` or a typed error, never panics,
//! and allocates in proportion to its input (`tests/support/alloc_probe.rs`). The long
//! randomised run over every decoder is `daemon/examples/fuzz_decoders.rs`.

#![allow(clippy::unwrap_used)]

#[path = "../../tests/support/alloc_probe.rs"]
mod alloc_probe;
#[path = "../../tests/support/mutate.rs"]
mod mutate;

use std::path::Path;
use std::sync::OnceLock;
use std::time::Duration;

use proptest::collection::vec;
use proptest::prelude::*;
use symoflow_daemon::config::DaemonConfig;
use symoflow_daemon::input::{
    PartnerMessage, PartnerSource, RawJoints, decode_partner_message, encode_partner_message,
};
use symoflow_daemon::paths;
use symoflow_daemon::safety::SafetyLatch;
use symoflow_daemon::safety::SafetySpec;
use symoflow_daemon::safety::socket::apply_estop_message;
use symoflow_motion::bvh::UpAxis;

use symoflow_daemon::input::mxtp::decode::{
    Reassembler, decode_header, decode_pose_items, encode_pose_sample,
};
use symoflow_daemon::input::mxtp::from_smpl::mvn_sample;
use symoflow_daemon::input::mxtp::{LengthUnit, MxtpConfig, MxtpSource};
use symoflow_daemon::input::natnet::decode::{
    BonePoses, FrameOfData, ModelDefinitions, NatNetVersion, ServerInfo, decode_server_message,
};
use symoflow_daemon::input::natnet::encode::{
    encode_frame, encode_model_definitions, encode_server_info,
};
use symoflow_daemon::input::natnet::from_smpl::{motive_description, motive_pose, skeleton_frame};
use symoflow_daemon::input::natnet::{NatNetConfig, NatNetSource, NatNetTransport, StreamUpAxis};

use alloc_probe::{largest_allocation, within_allowance};
use mutate::{TEXT_TOKENS, hex, mutate};

#[global_allocator]
static PROBE: alloc_probe::Probe = alloc_probe::Probe;

fn shipped_configs() -> &'static [String] {
    static FILES: OnceLock<Vec<String>> = OnceLock::new();
    FILES.get_or_init(|| {
        let mut paths: Vec<_> = std::fs::read_dir(paths::configs_dir())
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        paths.sort();
        assert!(!paths.is_empty(), "no daemon/configs/*.toml");
        paths
            .iter()
            .map(|p| std::fs::read_to_string(p).unwrap())
            .collect()
    })
}

fn check_config(text: &str) -> Result<(), TestCaseError> {
    let (r, largest) =
        largest_allocation(|| DaemonConfig::from_toml_str(text, Path::new("daemon/configs")));
    prop_assert!(
        within_allowance(largest, text.len()),
        "{largest} bytes at once for {} bytes of config",
        text.len()
    );
    match r {
        Ok(c) => {
            let (v, largest) = largest_allocation(|| c.validate());
            prop_assert!(within_allowance(largest, text.len()));
            if v.is_ok() {
                // What passed validation names a robot folder, not a path.
                prop_assert!(!c.robot.name.is_empty() && !c.robot.name.contains('/'));
            }
        }
        Err(message) => prop_assert!(!message.is_empty()),
    }
    Ok(())
}

/// Valid partner messages: SMPL-22 order or named joints, either up axis.
fn partner_message() -> impl Strategy<Value = PartnerMessage> {
    (
        any::<u64>(),
        0.0f64..2e9,
        any::<bool>(),
        prop_oneof![Just(None), vec("[A-Za-z_]{1,10}", 0..24).prop_map(Some)],
        vec(prop::array::uniform3(-3.0f32..3.0), 22),
    )
        .prop_map(|(seq, stamp_s, z_up, names, mut joints)| {
            if let Some(n) = &names {
                joints.resize(n.len(), [0.0; 3]);
            }
            PartnerMessage {
                seq,
                stamp_s,
                up: if z_up { UpAxis::Z } else { UpAxis::Y },
                names,
                joints,
            }
        })
}

fn check_partner(b: &[u8]) -> Result<(), TestCaseError> {
    let (r, largest) = largest_allocation(|| decode_partner_message(b));
    prop_assert!(
        within_allowance(largest, b.len()),
        "{largest} bytes at once for {}",
        hex(b)
    );
    if let Ok(m) = r {
        prop_assert!(m.stamp_s.is_finite() && m.stamp_s >= 0.0);
        let raw = m.to_raw(Duration::from_secs(1));
        match raw.joints {
            RawJoints::Smpl22 { .. } => prop_assert!(m.names.is_none()),
            RawJoints::Named(j) => prop_assert_eq!(Some(j.len()), m.names.map(|n| n.len())),
        }
    }
    Ok(())
}

fn shipped_safety_files() -> &'static [String] {
    static FILES: OnceLock<Vec<String>> = OnceLock::new();
    FILES.get_or_init(|| {
        ["op3", "g1"]
            .iter()
            .map(|r| {
                std::fs::read_to_string(paths::robots_dir().join(r).join("safety.toml")).unwrap()
            })
            .collect()
    })
}

fn robot_files() -> &'static symoflow_daemon::robot::RobotFiles {
    static R: OnceLock<symoflow_daemon::robot::RobotFiles> = OnceLock::new();
    R.get_or_init(|| symoflow_daemon::robot::RobotFiles::load(&paths::robots_dir(), "g1").unwrap())
}

/// A safety file: parsed (unknown keys refused), validated, resolved against g1: a typed
/// error naming a key, or limits whose every value is finite and ordered.
fn check_safety(text: &str) -> Result<(), TestCaseError> {
    let (r, largest) = largest_allocation(|| toml::from_str::<SafetySpec>(text));
    prop_assert!(within_allowance(largest, text.len()));
    let Ok(spec) = r else { return Ok(()) };
    let files = robot_files();
    match files.safety_limits(&files.joint_names(), &spec) {
        Ok(l) => {
            for j in &l.per_joint {
                prop_assert!(j.lo_rad.is_finite() && j.hi_rad.is_finite() && j.lo_rad <= j.hi_rad);
                prop_assert!(j.velocity_rad_s > 0.0 && j.acceleration_rad_s2 > 0.0);
            }
            prop_assert!(l.min_separation_m < l.slow_separation_m);
            prop_assert!(l.hold_after_ms < l.disable_after_ms);
        }
        Err(e) => prop_assert!(e.key.starts_with("safety."), "{e}"),
    }
    Ok(())
}

const NATNET_VERSIONS: [NatNetVersion; 3] = [
    NatNetVersion::new(3, 1),
    NatNetVersion::new(4, 0),
    NatNetVersion::new(4, 1),
];

/// Valid NatNet datagrams of every kind the client reads, per version: two-skeleton frames,
/// model definitions, the ping reply.
fn valid_natnet() -> &'static [(NatNetVersion, Vec<u8>)] {
    static V: OnceLock<Vec<(NatNetVersion, Vec<u8>)>> = OnceLock::new();
    V.get_or_init(|| {
        let rest = symoflow_motion::skeleton::rest_positions_on_floor();
        let mut out = Vec::new();
        for v in NATNET_VERSIONS {
            let skeletons = vec![
                motive_pose(1, &rest, BonePoses::Global, 0.1),
                motive_pose(2, &rest, BonePoses::Local, 0.2),
            ];
            let frame = FrameOfData {
                unlabeled_markers: vec![glam::Vec3::ONE],
                camera_mid_exposure: 1,
                camera_data_received: 2,
                transmit: 3,
                precision_timestamp: v.four().then_some((1, 2)),
                ..skeleton_frame(10, 1.5, skeletons)
            };
            out.push((v, encode_frame(&frame, v)));
            let models = ModelDefinitions {
                marker_sets: vec!["m".into()],
                rigid_bodies: vec![],
                skeletons: vec![
                    motive_description(1, "Partner", false),
                    motive_description(2, "B", true),
                ],
                other_count: 0,
            };
            out.push((v, encode_model_definitions(&models, v)));
        }
        out.push((
            NATNET_VERSIONS[2],
            encode_server_info(&ServerInfo {
                app_name: "Motive".into(),
                app_version: [3, 1, 0, 0],
                natnet_version: NATNET_VERSIONS[2],
                clock_hz: Some(1),
                data_port: Some(1511),
                multicast: Some(true),
                multicast_group: Some([239, 255, 42, 99]),
            }),
        ));
        out
    })
}

fn check_natnet(b: &[u8], version: NatNetVersion) -> Result<(), TestCaseError> {
    let (r, largest) = largest_allocation(|| decode_server_message(b, Some(version)));
    prop_assert!(
        within_allowance(largest, b.len()),
        "{largest} bytes at once for {}",
        hex(b)
    );
    if let Err(e) = r {
        prop_assert!(!e.kind().is_empty() && !e.to_string().is_empty());
    }
    Ok(())
}

fn valid_mxtp() -> &'static [Vec<u8>] {
    static V: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    V.get_or_init(|| {
        let rest = symoflow_motion::skeleton::rest_positions_on_floor();
        let s = mvn_sample(7, 700, 0, &rest, LengthUnit::Cm);
        let mut v = encode_pose_sample(&s, 23);
        v.extend(encode_pose_sample(&s, 9));
        v
    })
}

fn check_mxtp(datagrams: &[Vec<u8>]) -> Result<(), TestCaseError> {
    let total: usize = datagrams.iter().map(Vec::len).sum();
    let (r, largest) = largest_allocation(|| {
        let mut r = Reassembler::default();
        let mut samples = 0;
        for d in datagrams {
            if let Ok((h, p)) = decode_header(d)
                && let Ok(items) = decode_pose_items(&h, p)
                && let Ok(done) = r.push(h, items)
                && let Some(s) = done.sample
            {
                samples += 1;
                let _ = s.body_positions();
            }
        }
        samples
    });
    prop_assert!(
        within_allowance(largest, total.max(1)),
        "{largest} bytes at once for {total} bytes"
    );
    prop_assert!(r <= datagrams.len());
    Ok(())
}

/// A NatNet source (its sockets on loopback, never fed by a server) that has the server's
/// version and model definitions, so that edited frames go through the whole path.
fn natnet_source() -> &'static std::sync::Mutex<NatNetSource> {
    static S: OnceLock<std::sync::Mutex<NatNetSource>> = OnceLock::new();
    S.get_or_init(|| {
        let cfg = NatNetConfig {
            server: "127.0.0.1".into(),
            local: "127.0.0.1".into(),
            transport: NatNetTransport::Unicast,
            // Nothing listens on port 9 (discard) of loopback: pings go nowhere.
            command_port: 9,
            up_axis: Some(StreamUpAxis::Y),
            bone_poses: Some(BonePoses::Local),
            ..NatNetConfig::default()
        };
        let clock: std::sync::Arc<dyn symoflow_drivers::Clock> =
            std::sync::Arc::new(symoflow_drivers::SystemClock);
        let mut s = NatNetSource::open(&cfg, &Default::default(), clock).unwrap();
        let v = &valid_natnet()[2 * 2..];
        // The 4.1 ping reply, then the 4.1 model definitions.
        let _ = s.take_datagram(&valid_natnet()[6].1, Duration::ZERO);
        let _ = s.take_datagram(&v[1].1, Duration::ZERO);
        assert!(s.models().is_some());
        std::sync::Mutex::new(s)
    })
}

fn mxtp_source() -> &'static std::sync::Mutex<MxtpSource> {
    static S: OnceLock<std::sync::Mutex<MxtpSource>> = OnceLock::new();
    S.get_or_init(|| {
        let cfg = MxtpConfig {
            listen: "127.0.0.1:0".into(),
            position_unit: Some(LengthUnit::Cm),
            ..MxtpConfig::default()
        };
        let clock: std::sync::Arc<dyn symoflow_drivers::Clock> =
            std::sync::Arc::new(symoflow_drivers::SystemClock);
        std::sync::Mutex::new(MxtpSource::open(&cfg, &Default::default(), clock).unwrap())
    })
}

proptest! {
    // proptest's default: 256 cases, or PROPTEST_CASES.

    #[test]
    fn natnet_datagram_on_noise(b in vec(any::<u8>(), 0..600), v in 0usize..3) {
        check_natnet(&b, NATNET_VERSIONS[v])?;
        // With a plausible header: a frame or model definitions of this many bytes.
        for id in [5u16, 7] {
            let mut d = id.to_le_bytes().to_vec();
            d.extend((b.len() as u16).to_le_bytes());
            d.extend(&b);
            check_natnet(&d, NATNET_VERSIONS[v])?;
        }
    }

    #[test]
    fn natnet_datagram_edited_from_valid_ones(
        which in any::<prop::sample::Index>(),
        as_version in 0usize..3,
        e in vec(any::<(u8, usize, u8)>(), 1..6),
    ) {
        let (v, valid) = which.get(valid_natnet());
        let edited = mutate(valid, &e, &[]);
        check_natnet(&edited, *v)?;
        // Read with another version's framing too (a server that changed version).
        check_natnet(&edited, NATNET_VERSIONS[as_version])?;
        let mut s = natnet_source().lock().unwrap_or_else(|p| p.into_inner());
        if let Some(f) = s.take_datagram(&edited, Duration::from_secs(1)) {
            match f.joints {
                RawJoints::Smpl22 { positions, .. } => {
                    prop_assert!(positions.iter().all(|p| p.is_finite()));
                }
                RawJoints::Named(_) => prop_assert!(false, "NatNet frames are SMPL-22"),
            }
        }
        let _ = s.take_drops();
    }

    #[test]
    fn mxtp_datagrams_on_noise(
        b in vec(vec(any::<u8>(), 0..200), 1..4),
        header in any::<bool>(),
    ) {
        let datagrams: Vec<Vec<u8>> = if header {
            // Past the magic and the type, so the fields behind them are reached.
            b.into_iter()
                .map(|mut d| {
                    let mut x = b"MXTP02".to_vec();
                    x.append(&mut d);
                    x
                })
                .collect()
        } else {
            b
        };
        check_mxtp(&datagrams)?;
    }

    #[test]
    fn mxtp_datagrams_edited_from_valid_ones(
        picks in vec(any::<prop::sample::Index>(), 1..5),
        e in vec(any::<(u8, usize, u8)>(), 1..6),
    ) {
        let valid = valid_mxtp();
        let mut datagrams: Vec<Vec<u8>> = picks.iter().map(|i| i.get(valid).clone()).collect();
        let last = datagrams.len() - 1;
        datagrams[last] = mutate(&datagrams[last], &e, &[]);
        check_mxtp(&datagrams)?;
        let mut s = mxtp_source().lock().unwrap_or_else(|p| p.into_inner());
        for d in &datagrams {
            if let Some(f) = s.take_datagram(d, Duration::from_secs(1)) {
                match f.joints {
                    RawJoints::Smpl22 { positions, .. } => {
                        prop_assert!(positions.iter().all(|p| p.is_finite()));
                    }
                    RawJoints::Named(_) => prop_assert!(false, "MXTP frames are SMPL-22"),
                }
            }
        }
        let _ = s.take_drops();
    }

    #[test]
    fn safety_file_on_arbitrary_text(b in vec(any::<u8>(), 0..400)) {
        check_safety(&String::from_utf8_lossy(&b))?;
    }

    #[test]
    fn safety_file_edited_from_shipped_files(
        which in any::<prop::sample::Index>(),
        e in vec(any::<(u8, usize, u8)>(), 1..6),
    ) {
        let edited = mutate(which.get(shipped_safety_files()).as_bytes(), &e, TEXT_TOKENS);
        check_safety(&String::from_utf8_lossy(&edited))?;
    }

    /// Any e-stop payload presses or releases, never panics; only the release words release.
    #[test]
    fn estop_payload_on_noise(b in vec(any::<u8>(), 0..64)) {
        let latch = SafetyLatch::new();
        apply_estop_message(&latch, &b);
        let text = String::from_utf8_lossy(&b).trim().to_ascii_lowercase();
        let release = matches!(text.as_str(), "released" | "release" | "0" | "false" | "off");
        prop_assert_eq!(latch.is_latched(), !release);
    }

    #[test]
    fn config_on_arbitrary_text(b in vec(any::<u8>(), 0..400)) {
        check_config(&String::from_utf8_lossy(&b))?;
    }

    #[test]
    fn config_edited_from_shipped_files(
        which in any::<prop::sample::Index>(),
        e in vec(any::<(u8, usize, u8)>(), 1..6),
    ) {
        let edited = mutate(which.get(shipped_configs()).as_bytes(), &e, TEXT_TOKENS);
        check_config(&String::from_utf8_lossy(&edited))?;
    }

    #[test]
    fn partner_message_on_noise(b in vec(any::<u8>(), 0..300)) {
        check_partner(&b)?;
    }

    #[test]
    fn partner_message_edited_from_valid_ones(
        m in partner_message(),
        e in vec(any::<(u8, usize, u8)>(), 1..6),
    ) {
        check_partner(&mutate(&encode_partner_message(&m), &e, TEXT_TOKENS))?;
    }
}
