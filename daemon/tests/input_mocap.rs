//! The motion-capture inputs: NatNet and MXTP datagrams built from the published layouts
//! decode to what was encoded (multi-skeleton frames, NatNet 3.x / 4.0 / 4.1 framing, an MXTP
//! sample split over datagrams), decode to the same values in independent decoders from PyPI
//! (the NatNet SDK's own Python client `natnetsdk`; `pysio-hermes-mvn`'s MXTP parser, plus a
//! from-spec Python decoder for split samples, which hermes does not read), bad datagrams are
//! typed errors, and the sources on loopback hand-shake, stream, count drops by reason and come
//! back after the server restarts.
//!
//! The Python cross-checks need the venv of `scripts/setup-python.sh`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "support/mocap_peers.rs"]
mod mocap_peers;

use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use glam::{Quat, Vec3};
use serde_json::Value;
use symoflow_daemon::input::bone_map::BonePreset;
use symoflow_daemon::input::ingest::{Ingest, IngestConfig};
use symoflow_daemon::input::mxtp::decode::{
    HEADER_BYTES, PoseSample, Reassembler, decode_header, decode_pose_items, encode_pose_sample,
};
use symoflow_daemon::input::mxtp::from_smpl::mvn_sample;
use symoflow_daemon::input::mxtp::{
    LengthUnit, MxtpConfig, MxtpSource, sample_to_smpl, segment_map,
};
use symoflow_daemon::input::natnet::decode::{
    BonePoses, FrameOfData, LabeledMarker, MarkerSet, ModelDefinitions, NatNetError, NatNetVersion,
    RigidBodyPose, ServerInfo, ServerMessage, decode_frame, decode_model_definitions,
    decode_server_info, decode_server_message, split_message,
};
use symoflow_daemon::input::natnet::encode::{
    encode_frame, encode_model_definitions, encode_server_info,
};
use symoflow_daemon::input::natnet::from_smpl::{motive_description, motive_pose};
use symoflow_daemon::input::natnet::{
    NatNetConfig, NatNetSource, NatNetTransport, StreamUpAxis, skeleton_to_smpl,
};
use symoflow_daemon::input::{PartnerSource, RawJoints, SourceLinkStatus};
use symoflow_drivers::SystemClock;
use symoflow_motion::NUM_JOINTS;
use symoflow_motion::skeleton::Joint;

use mocap_peers::{FakeMotive, MotiveScript, free_udp_port, partner_motion};

const V31: NatNetVersion = NatNetVersion::new(3, 1);
const V40: NatNetVersion = NatNetVersion::new(4, 0);
const V41: NatNetVersion = NatNetVersion::new(4, 1);

fn rest() -> [Vec3; NUM_JOINTS] {
    symoflow_motion::skeleton::rest_positions_on_floor()
}

/// A frame with two skeletons and something in every section the encoder writes.
fn two_skeleton_frame(version: NatNetVersion, poses: BonePoses) -> FrameOfData {
    let mut a = motive_pose(1, &rest(), poses, 0.2);
    a.bones[4].tracking_valid = false;
    let b = motive_pose(
        2,
        &rest().map(|p| p + Vec3::new(1.5, 0.0, -0.5)),
        poses,
        -0.7,
    );
    FrameOfData {
        frame_number: 4711,
        marker_sets: vec![
            MarkerSet {
                name: "Partner".into(),
                markers: vec![Vec3::new(0.1, 1.2, 0.3), Vec3::new(-0.1, 1.1, 0.2)],
            },
            MarkerSet {
                name: "all".into(),
                markers: vec![Vec3::new(0.5, 0.25, -0.125)],
            },
        ],
        unlabeled_markers: vec![Vec3::new(3.0, 0.5, 1.0)],
        rigid_bodies: vec![RigidBodyPose {
            id: 7,
            position: Vec3::new(0.25, 1.0, -2.0),
            rotation: Quat::from_rotation_y(0.4),
            mean_error: 0.00025,
            tracking_valid: true,
        }],
        skeletons: vec![a, b],
        asset_count: 0,
        labeled_markers: vec![LabeledMarker {
            id: (1 << 16) | 3,
            position: Vec3::new(0.0, 1.5, 0.0),
            size: 0.014,
            params: 2,
            residual: 0.0003,
        }],
        force_plate_count: 0,
        device_count: 0,
        timecode: 12,
        timecode_sub: 3,
        timestamp_s: 39.258_333_333,
        camera_mid_exposure: 392_583_333,
        camera_data_received: 392_600_000,
        transmit: 392_650_000,
        precision_timestamp: version.four().then_some((1_718_000_000, 123_456)),
        params: 0x01,
    }
}

fn models() -> ModelDefinitions {
    ModelDefinitions {
        marker_sets: vec!["Partner".into(), "all".into()],
        rigid_bodies: vec![symoflow_daemon::input::natnet::decode::BoneDescription {
            name: "Wand".into(),
            id: 7,
            parent_id: -1,
            offset: Vec3::ZERO,
        }],
        skeletons: vec![
            motive_description(1, "Partner", false),
            motive_description(2, "Bystander", true),
        ],
        other_count: 0,
    }
}

#[test]
fn natnet_frames_round_trip_with_two_skeletons_in_3x_40_and_41_framing() {
    let mut lengths = BTreeMap::new();
    for v in [V31, V40, V41] {
        let f = two_skeleton_frame(v, BonePoses::Global);
        let d = encode_frame(&f, v);
        lengths.insert(v, d.len());
        match decode_server_message(&d, Some(v)).unwrap() {
            ServerMessage::Frame(back) => assert_eq!(back, f, "NatNet {v}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(f.skeletons.len(), 2);
        assert_eq!(f.skeletons[1].bones[0].id >> 16, 2);
    }
    // 4.0 adds the precision timestamp (8 bytes); 4.1 a size to each of the 7 sections and the
    // empty asset section (count + size).
    assert_eq!(lengths[&V40], lengths[&V31] + 8);
    assert_eq!(lengths[&V41], lengths[&V40] + 7 * 4 + 8);
}

#[test]
fn a_41_section_whose_size_is_wrong_is_an_error_and_3x_bytes_do_not_read_as_41() {
    let f = two_skeleton_frame(V41, BonePoses::Global);
    let mut d = encode_frame(&f, V41);
    // The marker-set section's size follows the frame number (4) and its count (4).
    let at = 4 + 4 + 4;
    let size = i32::from_le_bytes(d[at..at + 4].try_into().unwrap());
    d[at..at + 4].copy_from_slice(&(size - 1).to_le_bytes());
    let (_, payload) = split_message(&d).unwrap();
    assert!(
        matches!(
            decode_frame(payload, V41),
            Err(NatNetError::SectionSize { declared, parsed, .. }) if declared + 1 == parsed as i64
        ),
        "{:?}",
        decode_frame(payload, V41)
    );
    let d31 = encode_frame(&two_skeleton_frame(V31, BonePoses::Global), V31);
    let (_, payload) = split_message(&d31).unwrap();
    assert!(decode_frame(payload, V41).is_err());
    assert!(decode_frame(payload, V31).is_ok());
    assert_eq!(
        decode_frame(payload, NatNetVersion::new(2, 9)).unwrap_err(),
        NatNetError::UnsupportedVersion {
            version: NatNetVersion::new(2, 9)
        }
    );
}

#[test]
fn model_definitions_round_trip_and_3x_steps_over_cameras() {
    for v in [V31, V40, V41] {
        let d = encode_model_definitions(&models(), v);
        let (_, payload) = split_message(&d).unwrap();
        assert_eq!(
            decode_model_definitions(payload, v).unwrap(),
            models(),
            "{v}"
        );
    }
    // A 3.1 camera description appended by hand (name, position, orientation).
    let d = encode_model_definitions(&models(), V31);
    let (_, payload) = split_message(&d).unwrap();
    let mut p = payload.to_vec();
    let n = i32::from_le_bytes(p[..4].try_into().unwrap());
    p[..4].copy_from_slice(&(n + 1).to_le_bytes());
    p.extend(5i32.to_le_bytes());
    p.extend(b"Cam 1\0");
    p.extend([0u8; 28]);
    let back = decode_model_definitions(&p, V31).unwrap();
    assert_eq!(back.skeletons, models().skeletons);
    assert_eq!(back.other_count, 1);
    // An unknown type cannot be stepped over before 4.1.
    p[..4].copy_from_slice(&(n + 2).to_le_bytes());
    p.extend(42i32.to_le_bytes());
    assert!(matches!(
        decode_model_definitions(&p, V31),
        Err(NatNetError::UnknownDescription { kind: 42, .. })
    ));
}

#[test]
fn local_and_global_bone_poses_map_to_the_same_smpl_joints_in_either_up_axis() {
    let preset = BonePreset::builtin("motive").unwrap();
    let desc = motive_description(1, "Partner", true);
    let pose = rest();
    let global = motive_pose(1, &pose, BonePoses::Global, 0.4);
    let local = motive_pose(1, &pose, BonePoses::Local, 0.4);
    assert_ne!(global.bones[3].position, local.bones[3].position);
    let a = skeleton_to_smpl(&preset, &desc, &global, BonePoses::Global, StreamUpAxis::Y).unwrap();
    let b = skeleton_to_smpl(&preset, &desc, &local, BonePoses::Local, StreamUpAxis::Y).unwrap();
    for j in 0..NUM_JOINTS {
        assert!(
            (a[j] - b[j]).length() < 1e-5,
            "joint {j}: {} vs {}",
            a[j],
            b[j]
        );
    }
    // Mapped back where they were taken from; spine2 half-way between Ab and Chest.
    assert_eq!(a[Joint::LeftWrist.index()], pose[Joint::LeftWrist.index()]);
    let mid = pose[Joint::Spine1.index()].lerp(pose[Joint::Spine3.index()], 0.5);
    assert!((a[Joint::Spine2.index()] - mid).length() < 1e-6);
    // A Z-up stream of the same person: (x, y, z)_yup = (x, z, -y)_zup.
    let zup = motive_pose(
        1,
        &pose.map(symoflow_motion::frames::yup_to_zup),
        BonePoses::Global,
        0.0,
    );
    let c = skeleton_to_smpl(&preset, &desc, &zup, BonePoses::Global, StreamUpAxis::Z).unwrap();
    for j in 0..NUM_JOINTS {
        assert!((a[j] - c[j]).length() < 1e-5);
    }
}

#[test]
fn truncated_oversized_and_garbage_natnet_datagrams_are_typed_errors() {
    let d = encode_frame(&two_skeleton_frame(V41, BonePoses::Global), V41);
    // Every cut: the header's byte count promises more than there is.
    for cut in 0..d.len() {
        let e = decode_server_message(&d[..cut], Some(V41)).unwrap_err();
        assert!(
            matches!(e.kind(), "no_header" | "truncated"),
            "cut {cut}: {e}"
        );
    }
    // A header that matches a cut payload: the payload ends inside a field.
    let (_, payload) = split_message(&d).unwrap();
    for cut in (0..payload.len()).step_by(7) {
        assert!(decode_frame(&payload[..cut], V41).is_err(), "cut {cut}");
    }
    // A bone count of 2^31 - 1 in a 2 kB frame.
    let mut p = payload.to_vec();
    let skel = find_skeleton_count(&p);
    p[skel + 12..skel + 16].copy_from_slice(&i32::MAX.to_le_bytes());
    assert!(matches!(
        decode_frame(&p, V41),
        Err(NatNetError::BadCount { .. } | NatNetError::SectionSize { .. })
    ));
    // NaN in a bone.
    let mut f = two_skeleton_frame(V31, BonePoses::Global);
    f.skeletons[0].bones[2].position.y = f32::NAN;
    let d = encode_frame(&f, V31);
    assert_eq!(
        decode_server_message(&d, Some(V31)).unwrap_err(),
        NatNetError::NonFinite {
            what: "bone position"
        }
    );
    // Garbage: random-looking bytes with a frame header.
    let mut g = vec![7u8, 0, 200, 0];
    g.extend((0..200u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8));
    assert!(decode_server_message(&g, Some(V41)).is_err());
    // A frame before the server's version is known.
    assert!(matches!(
        decode_server_message(&d, None),
        Err(NatNetError::UnsupportedVersion { .. })
    ));
}

/// Byte offset of the skeleton section's count in a 4.1 frame payload built by
/// [`two_skeleton_frame`] (after frame number, marker sets, unlabeled markers, rigid bodies).
fn find_skeleton_count(p: &[u8]) -> usize {
    let mut at = 4;
    for _ in 0..3 {
        let size = i32::from_le_bytes(p[at + 4..at + 8].try_into().unwrap()) as usize;
        at += 8 + size;
    }
    at
}

fn venv_python() -> PathBuf {
    let py = symoflow_motion::testing::venv_python();
    assert!(
        py.exists(),
        "{} is missing: run scripts/setup-python.sh first",
        py.display()
    );
    py
}

fn run_reference(script: &str, input: &Value) -> Value {
    let tmp = tempfile::tempdir().unwrap();
    let (i, o) = (tmp.path().join("in.json"), tmp.path().join("out.json"));
    std::fs::write(&i, input.to_string()).unwrap();
    let out = Command::new(venv_python())
        .arg(
            symoflow_motion::testing::repo_root()
                .join("scripts/reference")
                .join(script),
        )
        .arg(&i)
        .arg(&o)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&o).unwrap()).unwrap()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The f32 values the other decoder read (it widened them to f64; serde_json's parse of
/// Python's shortest repr can be an f64 ulp off, which rounding back to f32 removes).
fn same_vec(v: &Value, want: &[f32]) {
    let got: Vec<f32> = v.as_array().unwrap().iter().map(|x| f(x) as f32).collect();
    assert_eq!(got, want);
}

fn same_f32(v: &Value, want: f32) {
    assert_eq!(f(v) as f32, want);
}

fn same_pose(v: &Value, p: &RigidBodyPose) {
    assert_eq!(v["id"].as_i64().unwrap(), i64::from(p.id));
    same_vec(&v["pos"], &p.position.to_array());
    same_vec(
        &v["rot"],
        &[p.rotation.x, p.rotation.y, p.rotation.z, p.rotation.w],
    );
    same_f32(&v["error"], p.mean_error);
    assert_eq!(v["valid"].as_bool().unwrap(), p.tracking_valid);
}

#[test]
fn the_natnet_sdk_client_decodes_the_same_values() {
    let versions = [V31, V40, V41];
    let mut items = Vec::new();
    let mut expected = Vec::new();
    for v in versions {
        for poses in [BonePoses::Global, BonePoses::Local] {
            let fr = two_skeleton_frame(v, poses);
            items.push(
                serde_json::json!({"kind": "frame", "version": [v.major(), v.minor()],
                "hex": hex(&encode_frame(&fr, v))}),
            );
            expected.push(("frame", v, Some(fr), None));
        }
        items.push(
            serde_json::json!({"kind": "modeldef", "version": [v.major(), v.minor()],
            "hex": hex(&encode_model_definitions(&models(), v))}),
        );
        expected.push(("modeldef", v, None, Some(models())));
    }
    let info = ServerInfo {
        app_name: "Motive".into(),
        app_version: [3, 1, 2, 0],
        natnet_version: NatNetVersion([4, 1, 0, 0]),
        clock_hz: Some(3_000_000),
        data_port: Some(1511),
        multicast: Some(true),
        multicast_group: Some([239, 255, 42, 99]),
    };
    let info_bytes = encode_server_info(&info);
    items.push(serde_json::json!({"kind": "serverinfo", "version": [0, 0],
        "hex": hex(&info_bytes)}));
    let out = run_reference("natnet_decode.py", &Value::Array(items.clone()));
    let out = out.as_array().unwrap();
    assert_eq!(out.len(), items.len());
    for ((kind, v, fr, defs), py) in expected.iter().zip(out) {
        match *kind {
            "frame" => {
                let fr = fr.as_ref().unwrap();
                let ours =
                    decode_frame(split_message(&encode_frame(fr, *v)).unwrap().1, *v).unwrap();
                assert_eq!(&ours, fr);
                assert_eq!(py["message_id"], 7);
                assert_eq!(
                    py["frame_number"].as_i64().unwrap(),
                    i64::from(ours.frame_number)
                );
                let sets = py["marker_sets"].as_array().unwrap();
                assert_eq!(sets.len(), ours.marker_sets.len());
                for (s, m) in sets.iter().zip(&ours.marker_sets) {
                    assert_eq!(s[0].as_str().unwrap(), m.name);
                    for (a, b) in s[1].as_array().unwrap().iter().zip(&m.markers) {
                        same_vec(a, &b.to_array());
                    }
                }
                let un = py["unlabeled"].as_array().unwrap();
                assert_eq!(un.len(), ours.unlabeled_markers.len());
                for (rb, p) in py["rigid_bodies"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .zip(&ours.rigid_bodies)
                {
                    same_pose(rb, p);
                }
                let sk = py["skeletons"].as_array().unwrap();
                assert_eq!(sk.len(), 2, "NatNet {v}");
                for (s, o) in sk.iter().zip(&ours.skeletons) {
                    assert_eq!(s["id"].as_i64().unwrap(), i64::from(o.id));
                    let bones = s["bones"].as_array().unwrap();
                    assert_eq!(bones.len(), o.bones.len());
                    for (b, p) in bones.iter().zip(&o.bones) {
                        same_pose(b, p);
                    }
                }
                let lm = &py["labeled"][0];
                let m = ours.labeled_markers[0];
                assert_eq!(lm["id"].as_i64().unwrap(), i64::from(m.id));
                same_vec(&lm["pos"], &m.position.to_array());
                same_f32(&lm["size"], m.size);
                assert_eq!(lm["param"].as_i64().unwrap(), i64::from(m.params));
                assert!((f(&lm["residual_mm"]) - f64::from(m.residual) * 1000.0).abs() < 1e-9);
                assert!((f(&py["timestamp"]) - ours.timestamp_s).abs() < 1e-12);
                assert_eq!(
                    py["mid_exposure"].as_u64().unwrap(),
                    ours.camera_mid_exposure
                );
                assert_eq!(
                    py["data_received"].as_u64().unwrap(),
                    ours.camera_data_received
                );
                assert_eq!(py["transmit"].as_u64().unwrap(), ours.transmit);
                assert_eq!(py["param"].as_i64().unwrap(), i64::from(ours.params));
                if let Some((s, fr)) = ours.precision_timestamp {
                    assert_eq!(py["precision"], serde_json::json!([s, fr]));
                }
                // The SDK walked the whole payload (no end tag).
                let payload_len = encode_frame(fr, *v).len() - 4;
                assert_eq!(
                    py["bytes_used"].as_u64().unwrap() as usize,
                    payload_len,
                    "{v}"
                );
            }
            "modeldef" => {
                let d = defs.as_ref().unwrap();
                assert_eq!(py["marker_sets"], serde_json::json!(d.marker_sets));
                let rb = &py["rigid_bodies"][0];
                assert_eq!(rb["name"], "Wand");
                assert_eq!(rb["parent"], -1);
                let sk = py["skeletons"].as_array().unwrap();
                assert_eq!(sk.len(), d.skeletons.len());
                for (s, o) in sk.iter().zip(&d.skeletons) {
                    assert_eq!(s["name"].as_str().unwrap(), o.name);
                    assert_eq!(s["id"].as_i64().unwrap(), i64::from(o.id));
                    for (b, ob) in s["bones"].as_array().unwrap().iter().zip(&o.bones) {
                        assert_eq!(b["name"].as_str().unwrap(), ob.name);
                        assert_eq!(b["id"].as_i64().unwrap(), i64::from(ob.id));
                        assert_eq!(b["parent"].as_i64().unwrap(), i64::from(ob.parent_id));
                        same_vec(&b["offset"], &ob.offset.to_array());
                    }
                }
            }
            _ => unreachable!(),
        }
    }
    let py = out.last().unwrap();
    let ours = decode_server_info(split_message(&info_bytes).unwrap().1).unwrap();
    assert_eq!(ours, info);
    assert_eq!(py["app_name"], "Motive");
    assert_eq!(py["app_version"], serde_json::json!([3, 1, 2, 0]));
    assert_eq!(py["natnet_version"], serde_json::json!([4, 1, 0, 0]));
}

fn mvn(counter: u32) -> PoseSample {
    mvn_sample(counter, 40 * counter, 0, &rest(), LengthUnit::Cm)
}

#[test]
fn an_mxtp_sample_split_across_datagrams_reassembles_and_maps_in_metres() {
    let s = mvn(3);
    let datagrams = encode_pose_sample(&s, 8);
    assert_eq!(datagrams.len(), 3);
    let mut r = Reassembler::default();
    let mut got = None;
    for d in datagrams.iter().rev() {
        let (h, p) = decode_header(d).unwrap();
        got = r
            .push(h, decode_pose_items(&h, p).unwrap())
            .unwrap()
            .sample
            .or(got);
    }
    let got = got.unwrap();
    assert_eq!(got, s);
    let map = segment_map(&BonePreset::builtin("mvn").unwrap()).unwrap();
    let cm = sample_to_smpl(&got, &map, LengthUnit::Cm).unwrap();
    for j in 0..NUM_JOINTS {
        assert!((cm[j] - rest()[j]).length() < 1e-5, "joint {j}");
    }
    // The same person streamed in metres, read as metres.
    let m = mvn_sample(3, 120, 0, &rest(), LengthUnit::M);
    let in_m = sample_to_smpl(&m, &map, LengthUnit::M).unwrap();
    for j in 0..NUM_JOINTS {
        assert!((in_m[j] - cm[j]).length() < 1e-6, "joint {j}");
    }
    // Read with the wrong unit, the person is a hundred times too large.
    let wrong = sample_to_smpl(&got, &map, LengthUnit::M).unwrap();
    assert!((wrong[15].y - 100.0 * cm[15].y).abs() < 1e-3);
}

#[test]
fn the_mxtp_datagrams_decode_the_same_in_hermes_and_a_spec_decoder() {
    let samples: Vec<(PoseSample, Vec<Vec<u8>>)> = [(1u32, 23usize), (2, 8), (3, 5), (4, 23)]
        .iter()
        .map(|(c, per)| {
            let s = mvn(*c);
            let d = encode_pose_sample(&s, *per);
            (s, d)
        })
        .collect();
    let input = Value::Array(
        samples
            .iter()
            .map(|(_, d)| Value::Array(d.iter().map(|x| Value::String(hex(x))).collect()))
            .collect(),
    );
    let out = run_reference("mxtp_decode.py", &input);
    let out = out.as_array().unwrap();
    assert_eq!(out.len(), samples.len());
    let mut hermes_checked = 0;
    for ((s, d), py) in samples.iter().zip(out) {
        let spec = &py["spec"];
        assert_eq!(spec["message_type"], 2);
        assert_eq!(
            spec["counter"].as_u64().unwrap(),
            u64::from(s.sample_counter)
        );
        assert_eq!(
            spec["time_code_ms"].as_u64().unwrap(),
            u64::from(s.time_code_ms)
        );
        assert_eq!(spec["num_segments"], 23);
        assert_eq!(spec["datagrams"].as_u64().unwrap() as usize, d.len());
        let items = spec["items"].as_array().unwrap();
        assert_eq!(items.len(), 23);
        for (it, seg) in items.iter().zip(&s.items) {
            assert_eq!(it["id"].as_i64().unwrap(), i64::from(seg.id));
            same_vec(&it["pos"], &seg.position.to_array());
            same_vec(
                &it["wxyz"],
                &[
                    seg.rotation.w,
                    seg.rotation.x,
                    seg.rotation.y,
                    seg.rotation.z,
                ],
            );
        }
        if d.len() == 1 {
            let h = &py["hermes"];
            let (ours, _) = decode_header(&d[0]).unwrap();
            assert_eq!(h["message_type"], 2);
            assert_eq!(
                h["counter"].as_u64().unwrap(),
                u64::from(ours.sample_counter)
            );
            assert_eq!(h["datagram_counter"], 0x80);
            assert_eq!(h["num_items"], 23);
            assert_eq!(
                h["time_code_ms"].as_u64().unwrap(),
                u64::from(ours.time_code_ms)
            );
            assert_eq!(h["num_segments"], 23);
            assert_eq!(
                h["payload_size"].as_u64().unwrap() as usize,
                d[0].len() - HEADER_BYTES
            );
            assert_eq!(h["bytes_used"].as_u64().unwrap() as usize, d[0].len());
            for (i, seg) in s.items.iter().enumerate() {
                same_vec(&h["position"][i], &seg.position.to_array());
                same_vec(
                    &h["quaternion"][i],
                    &[
                        seg.rotation.w,
                        seg.rotation.x,
                        seg.rotation.y,
                        seg.rotation.z,
                    ],
                );
            }
            hermes_checked += 1;
        } else {
            assert!(py["hermes"].is_null());
        }
    }
    assert_eq!(hermes_checked, 2);
}

fn natnet_config(port: u16, transport: NatNetTransport) -> NatNetConfig {
    NatNetConfig {
        server: "127.0.0.1".into(),
        local: "127.0.0.1".into(),
        transport,
        command_port: port,
        up_axis: Some(StreamUpAxis::Y),
        bone_poses: Some(BonePoses::Global),
        link_timeout_ms: 200,
        ..NatNetConfig::default()
    }
}

/// Pulls from `source` through an ingest for `for_s`; returns the raw frames' source times.
fn pull(source: &mut dyn PartnerSource, ingest: &mut Ingest, for_s: f64) -> Vec<Duration> {
    let mut times = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < for_s {
        if let Some(f) = source.next_frame(Duration::from_millis(20)).unwrap() {
            assert!(matches!(f.joints, RawJoints::Smpl22 { .. }));
            times.push(f.source_time);
            let _ = ingest.push(f);
        }
        ingest.count_source_drops(source.take_drops());
        ingest.drain();
    }
    times
}

fn link(source: &dyn PartnerSource) -> SourceLinkStatus {
    source.link_status().unwrap()
}

#[test]
fn the_natnet_source_hand_shakes_streams_and_comes_back_after_motive_restarts() {
    let motion = Arc::new(partner_motion("wave.npy"));
    let script = MotiveScript {
        bone_poses: BonePoses::Local,
        prefixed_names: true,
        ..MotiveScript::default()
    };
    let motive = FakeMotive::start(0, script.clone(), motion.clone());
    let port = motive.command_addr.port();
    let mut cfg = natnet_config(port, NatNetTransport::Unicast);
    cfg.bone_poses = Some(BonePoses::Local);
    cfg.skeleton = Some("Partner".into());
    let mut source = NatNetSource::open(&cfg, &BTreeMap::new(), Arc::new(SystemClock)).unwrap();
    let mut ingest = Ingest::new(IngestConfig::default()).unwrap();
    let before = pull(&mut source, &mut ingest, 1.0);
    assert!(
        before.len() > 60,
        "{} frames in 1 s at 120 Hz",
        before.len()
    );
    assert_eq!(source.server_version(), Some(NatNetVersion::new(4, 1)));
    let l = link(&source);
    assert!(l.connected, "{l:?}");
    assert_eq!(l.server_version.as_deref(), Some("4.1.0.0"));
    assert!(l.frame_rate_hz > 60.0, "{l:?}");
    assert!(l.latency_ms.is_some_and(|x| x.samples > 60), "{l:?}");
    assert!((l.server_latency_ms.unwrap() - 4.0).abs() < 1e-6, "{l:?}");
    assert!(
        motive
            .counters
            .keep_alives
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 1
    );
    assert!(
        ingest.ingest_counters().emitted > 10,
        "{:?}",
        ingest.ingest_counters()
    );

    // Motive quits: the link is lost.
    motive.stop();
    let _ = pull(&mut source, &mut ingest, 0.5);
    assert!(!link(&source).connected);
    // Motive comes back on the same port, counting from frame 0 again.
    let motive = FakeMotive::start(port, script, motion);
    let after = pull(&mut source, &mut ingest, 1.5);
    assert!(after.len() > 60, "{} frames after the restart", after.len());
    let l = link(&source);
    assert!(l.connected && l.reconnects >= 1 && l.restarts == 1, "{l:?}");
    assert!(
        motive
            .counters
            .pings
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 1
    );
    assert!(
        motive
            .counters
            .modeldef_requests
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 1
    );
    // The timeline went on: every frame after the restart is later than every one before.
    assert!(after[0] > *before.last().unwrap());
    assert!(after.windows(2).all(|w| w[1] > w[0]));
    let c = ingest.ingest_counters();
    assert_eq!(c.drops.time_not_increasing, 0, "{c:?}");
    assert!(c.emitted > 60, "{c:?}");
}

#[test]
fn the_natnet_source_joins_the_multicast_group() {
    let motion = Arc::new(partner_motion("wave.npy"));
    let data_port = free_udp_port();
    let script = MotiveScript {
        version: V31,
        multicast: Some(SocketAddrV4::new(
            Ipv4Addr::new(239, 255, 42, 99),
            data_port,
        )),
        ..MotiveScript::default()
    };
    let motive = FakeMotive::start(0, script, motion);
    let mut cfg = natnet_config(motive.command_addr.port(), NatNetTransport::Multicast);
    cfg.data_port = data_port;
    let mut source = NatNetSource::open(&cfg, &BTreeMap::new(), Arc::new(SystemClock)).unwrap();
    let mut ingest = Ingest::new(IngestConfig::default()).unwrap();
    // Pull until 60 frames came (a loaded machine is slower to answer the ping), 10 s at most.
    let mut frames = Vec::new();
    let t0 = Instant::now();
    while frames.len() <= 60 && t0.elapsed() < Duration::from_secs(10) {
        frames.extend(pull(&mut source, &mut ingest, 0.25));
    }
    assert!(frames.len() > 60, "{} multicast frames", frames.len());
    let l = link(&source);
    assert_eq!(l.server_version.as_deref(), Some("3.1.0.0"));
    assert!(l.connected, "{l:?}");
    // Frames that came before the ping reply or the model definitions are counted, not used:
    // how many depends on how fast the handshake went, but they stop once it is done.
    let early: u64 = ["no_server_version", "no_model_definition"]
        .iter()
        .map(|k| l.drops.get(*k).copied().unwrap_or(0))
        .sum();
    let more = pull(&mut source, &mut ingest, 0.5);
    let l2 = link(&source);
    let early2: u64 = ["no_server_version", "no_model_definition"]
        .iter()
        .map(|k| l2.drops.get(*k).copied().unwrap_or(0))
        .sum();
    assert!(!more.is_empty() && early2 == early, "{l2:?}");
}

#[test]
fn the_mxtp_source_reassembles_counts_garbage_and_survives_a_restarted_stream() {
    let cfg = MxtpConfig {
        listen: "127.0.0.1:0".into(),
        position_unit: Some(LengthUnit::Cm),
        link_timeout_ms: 200,
        ..MxtpConfig::default()
    };
    let mut source = MxtpSource::open(&cfg, &BTreeMap::new(), Arc::new(SystemClock)).unwrap();
    let to = source.local_addr().unwrap();
    let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut ingest = Ingest::new(IngestConfig::default()).unwrap();
    let motion = partner_motion("wave.npy");
    let mut frames = Vec::new();
    // 60 samples at 60 Hz from sample counter `first`, each in three datagrams.
    let mut run = |first: u32, source: &mut MxtpSource, ingest: &mut Ingest| {
        for i in 0..60u32 {
            let t_ms = (first + i) * 1000 / 60;
            let pose = mocap_peers::pose_at(&motion, f64::from(i) / 60.0);
            let s = mvn_sample(first + i, t_ms, 0, &pose, LengthUnit::Cm);
            for d in encode_pose_sample(&s, 10) {
                tx.send_to(&d, to).unwrap();
            }
            while let Some(f) = source.next_frame(Duration::from_millis(5)).unwrap() {
                frames.push(f.source_time);
                let _ = ingest.push(f);
            }
            ingest.count_source_drops(source.take_drops());
        }
    };
    run(5000, &mut source, &mut ingest);
    // Garbage, a truncated datagram, and a sample missing its middle datagram.
    let garbage = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    garbage
        .send_to(b"hello, not MXTP at all; padding padding", to)
        .unwrap();
    let d = encode_pose_sample(&mvn(9999), 10);
    garbage.send_to(&d[0][..30], to).unwrap();
    garbage.send_to(&d[0], to).unwrap();
    garbage.send_to(&d[2], to).unwrap();
    assert!(
        source
            .next_frame(Duration::from_millis(50))
            .unwrap()
            .is_none()
    );
    ingest.count_source_drops(source.take_drops());
    // The streamer restarts: counter and time code from 0.
    run(0, &mut source, &mut ingest);
    assert!(frames.len() >= 118, "{}", frames.len());
    assert!(frames.windows(2).all(|w| w[1] > w[0]), "timeline went back");
    let l = link(&source);
    assert_eq!(l.restarts, 1, "{l:?}");
    assert_eq!(l.drops.get("bad_magic"), Some(&1), "{l:?}");
    assert_eq!(l.drops.get("payload_size"), Some(&1), "{l:?}");
    assert!(l.connected && l.frames >= 118, "{l:?}");
    let c = ingest.ingest_counters();
    assert_eq!(c.drops.decode, 2, "{c:?}");
    assert_eq!(c.drops.time_not_increasing, 0, "{c:?}");
    assert!(c.emitted > 40, "{c:?}");
    std::thread::sleep(Duration::from_millis(250));
    let _ = source.next_frame(Duration::from_millis(10)).unwrap();
    assert!(!link(&source).connected);
}
