//! BVH reader and writer: hand-written fixtures in the common naming conventions (positions
//! worked out by hand from their offsets), a write/read round trip over random motions, and
//! every kind of bad input.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use glam::Vec3;
use proptest::prelude::*;
use symoflow_motion::bvh::{
    self, BvhReadOptions, JointMapping, JointSource, Preset, Synthesis, Unit, UpAxis,
};
use symoflow_motion::skeleton::{Joint, NUM_JOINTS};
use symoflow_motion::testing::random_motion;
use symoflow_motion::{Motion, MotionError, ReadErrorKind};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/bvh")
        .join(name)
}

fn read(name: &str, opts: &BvhReadOptions) -> (Motion, JointMapping, bvh::BvhFile) {
    let raw = bvh::read_bvh_raw(&fixture(name)).unwrap();
    let (motion, mapping) = raw.to_motion(opts).unwrap();
    (motion, mapping, raw)
}

fn pos(m: &Motion, frame: usize, j: Joint) -> Vec3 {
    m.frames()[frame].positions[j.index()]
}

#[track_caller]
fn assert_near(got: Vec3, want: Vec3, tol: f32) {
    assert!(
        (got - want).length() < tol,
        "got {got:?}, want {want:?} (off by {})",
        (got - want).length()
    );
}

fn source_name(mapping: &JointMapping, j: Joint) -> Option<&str> {
    match mapping.source_of(j) {
        JointSource::Preset { name, .. } | JointSource::Override { name, .. } => Some(name),
        JointSource::Synthesised { .. } => None,
    }
}

#[test]
fn lafan1_names_zyx_order_centimetres() {
    let (m, mapping, raw) = read("lafan1_zyx_cm.bvh", &BvhReadOptions::default());
    assert_eq!(mapping.preset, Preset::Lafan1);
    assert_eq!(raw.detect_unit(), Unit::Centimetres);
    assert_eq!(mapping.mapped_count(), NUM_JOINTS);
    for (j, name) in [
        (Joint::Pelvis, "Hips"),
        (Joint::LeftHip, "LeftUpLeg"),
        (Joint::LeftKnee, "LeftLeg"),
        (Joint::LeftAnkle, "LeftFoot"),
        (Joint::LeftFoot, "LeftToe"),
        (Joint::Spine1, "Spine"),
        (Joint::Spine2, "Spine1"),
        (Joint::Spine3, "Spine2"),
        (Joint::LeftCollar, "LeftShoulder"),
        (Joint::LeftShoulder, "LeftArm"),
        (Joint::LeftElbow, "LeftForeArm"),
        (Joint::RightWrist, "RightHand"),
    ] {
        assert_eq!(source_name(&mapping, j), Some(name), "{j:?}");
    }
    assert_eq!(m.len(), 4);
    assert!((m.fps() - 30.0).abs() < 1e-3);
    // Rest frame: facing +z, the body's left (+x) holds the left wrist.
    assert_near(pos(&m, 0, Joint::Pelvis), Vec3::new(0.0, 1.0, 0.0), 1e-6);
    assert_near(
        pos(&m, 0, Joint::LeftWrist),
        Vec3::new(0.69, 1.44, 0.0),
        1e-6,
    );
    assert_near(
        pos(&m, 0, Joint::RightWrist),
        Vec3::new(-0.69, 1.44, 0.0),
        1e-6,
    );
    assert_near(
        pos(&m, 0, Joint::LeftFoot),
        Vec3::new(0.1, 0.02, 0.12),
        1e-6,
    );
    assert_near(pos(&m, 0, Joint::Head), Vec3::new(0.0, 1.60, 0.0), 1e-6);
    // Frame 1: the left elbow turned 90 degrees about z lifts the forearm straight up.
    assert_near(
        pos(&m, 1, Joint::LeftElbow),
        Vec3::new(0.44, 1.44, 0.0),
        1e-6,
    );
    assert_near(
        pos(&m, 1, Joint::LeftWrist),
        Vec3::new(0.44, 1.69, 0.0),
        1e-6,
    );
    // Frame 2: shoulder Z 90 then Y 90 (intrinsic ZYX, R = Rz Ry) points the arm to -z; the
    // other order would point it up.
    assert_near(
        pos(&m, 2, Joint::LeftElbow),
        Vec3::new(0.16, 1.44, -0.28),
        1e-6,
    );
    assert_near(
        pos(&m, 2, Joint::LeftWrist),
        Vec3::new(0.16, 1.44, -0.53),
        1e-6,
    );
    // Frame 3: root moved and turned 90 degrees about y: +x goes to -z.
    assert_near(
        pos(&m, 3, Joint::LeftWrist),
        Vec3::new(0.05, 1.44, -0.72),
        1e-6,
    );
    assert!(m.bone_length_stats().max_deviation_m < 1e-5);
}

#[test]
fn mixamo_prefix_zxy_order_centimetres() {
    let (m, mapping, raw) = read("mixamo_zxy_cm.bvh", &BvhReadOptions::default());
    assert_eq!(mapping.preset, Preset::Mixamo);
    assert_eq!(raw.detect_unit(), Unit::Centimetres);
    assert_eq!(mapping.mapped_count(), NUM_JOINTS);
    assert_eq!(
        source_name(&mapping, Joint::LeftFoot),
        Some("mixamorig:LeftToeBase")
    );
    assert_eq!(source_name(&mapping, Joint::Head), Some("mixamorig:Head"));
    assert_eq!(
        source_name(&mapping, Joint::LeftWrist),
        Some("mixamorig:LeftHand")
    );
    // The position channels replace the root OFFSET (0 95 0) rather than adding to it.
    assert_near(pos(&m, 0, Joint::Pelvis), Vec3::new(0.0, 0.95, 0.0), 1e-6);
    assert_near(pos(&m, 0, Joint::LeftFoot), Vec3::new(0.1, 0.0, 0.12), 1e-6);
    assert_near(pos(&m, 0, Joint::Head), Vec3::new(0.0, 1.55, 0.0), 1e-6);
    assert!(pos(&m, 0, Joint::LeftWrist).x > 0.6);
    // Z 90 then X 90 (intrinsic ZXY, R = Rz Rx) swings the upper arm straight up.
    assert_near(
        pos(&m, 1, Joint::LeftElbow),
        Vec3::new(0.16, 1.67, 0.0),
        1e-6,
    );
    assert_near(
        pos(&m, 1, Joint::LeftWrist),
        Vec3::new(0.16, 1.92, 0.0),
        1e-6,
    );
    assert!((m.fps() - 24.0).abs() < 1e-3);
}

const CMU_M: f32 = 0.0254 / 0.45;

#[test]
fn cmu_asf_names_xyz_order_cmu_units_root_named_root() {
    let (m, mapping, raw) = read("cmu_asf_xyz.bvh", &BvhReadOptions::default());
    assert_eq!(mapping.preset, Preset::Cmu);
    assert_eq!(raw.joints()[0].name, "root");
    assert_eq!(raw.detect_unit(), Unit::Cmu);
    assert_eq!(mapping.mapped_count(), NUM_JOINTS);
    for (j, name) in [
        (Joint::Pelvis, "root"),
        (Joint::LeftHip, "lfemur"),
        (Joint::RightKnee, "rtibia"),
        (Joint::LeftAnkle, "lfoot"),
        (Joint::LeftFoot, "ltoes"),
        (Joint::Spine1, "lowerback"),
        (Joint::Spine2, "upperback"),
        (Joint::Spine3, "thorax"),
        (Joint::Neck, "lowerneck"),
        (Joint::Head, "head"),
        (Joint::LeftCollar, "lclavicle"),
        (Joint::LeftShoulder, "lhumerus"),
        (Joint::LeftElbow, "lradius"),
        (Joint::LeftWrist, "lwrist"),
    ] {
        assert_eq!(source_name(&mapping, j), Some(name), "{j:?}");
    }
    assert_near(
        pos(&m, 0, Joint::Pelvis),
        Vec3::new(0.0, 17.8, 0.0) * CMU_M,
        1e-6,
    );
    assert_near(
        pos(&m, 0, Joint::LeftHip),
        Vec3::new(1.8, 16.0, 0.0) * CMU_M,
        1e-6,
    );
    // Elbow X 90 then Z 90 (intrinsic XYZ, R = Rx Rz) points the forearm forward (+z).
    assert_near(
        pos(&m, 1, Joint::LeftElbow),
        Vec3::new(8.0, 25.3, 0.0) * CMU_M,
        1e-6,
    );
    assert_near(
        pos(&m, 1, Joint::LeftWrist),
        Vec3::new(8.0, 25.3, 4.5) * CMU_M,
        1e-6,
    );
    assert!((m.fps() - 120.0).abs() < 0.01);
}

#[test]
fn cmu_bvh_names_zero_length_lower_back_is_synthesised_rigidly() {
    let (m, mapping, raw) = read("cmu_bvh_zyx.bvh", &BvhReadOptions::default());
    assert_eq!(mapping.preset, Preset::Cmu);
    assert_eq!(raw.detect_unit(), Unit::Cmu);
    assert_eq!(source_name(&mapping, Joint::LeftHip), Some("LeftUpLeg"));
    assert_eq!(source_name(&mapping, Joint::LeftFoot), Some("LeftToeBase"));
    assert_eq!(source_name(&mapping, Joint::Spine2), Some("Spine"));
    assert_eq!(source_name(&mapping, Joint::Spine3), Some("Spine1"));
    assert_eq!(source_name(&mapping, Joint::Neck), Some("Neck"));
    assert_eq!(source_name(&mapping, Joint::LeftWrist), Some("LeftHand"));
    // LowerBack sits on Hips, so spine1 is placed half-way up to Spine, carried by LowerBack.
    match mapping.source_of(Joint::Spine1) {
        JointSource::Synthesised {
            anchor_name,
            method: Synthesis::Between { from, to, fraction },
            ..
        } => {
            assert_eq!(anchor_name, "LowerBack");
            assert_eq!((*from, *to, *fraction), (Joint::Pelvis, Joint::Spine2, 0.5));
        }
        other => panic!("spine1 should be synthesised, got {other:?}"),
    }
    assert_near(
        pos(&m, 0, Joint::Spine1),
        Vec3::new(0.0, 18.8, 0.0) * CMU_M,
        1e-6,
    );
    // Frame 1: left hip flexed 90 degrees puts the knee in front of the hip.
    assert_near(
        pos(&m, 1, Joint::LeftKnee),
        Vec3::new(1.8, 16.0, 7.5) * CMU_M,
        1e-6,
    );
    let c = 30f32.to_radians();
    assert_near(
        pos(&m, 1, Joint::Spine2),
        Vec3::new(0.0, 17.8 + 2.0 * c.cos(), 2.0 * c.sin()) * CMU_M,
        1e-6,
    );
    // The synthesised spine1 moves with the lower back: every bone keeps its length.
    let stats = m.bone_length_stats();
    assert!(stats.max_deviation_m < 1e-5, "{}", stats.max_deviation_m);
    assert!((stats.mean_m[Joint::Spine1.index()] - CMU_M).abs() < 1e-6);
}

#[test]
fn generic_names_z_up_reference_root_and_synthesised_joints() {
    let opts = BvhReadOptions {
        up_axis: UpAxis::Z,
        ..Default::default()
    };
    let (m, mapping, raw) = read("generic_zup_m.bvh", &opts);
    assert_eq!(raw.joints()[0].name, "Reference");
    assert_eq!(mapping.preset, Preset::Generic);
    assert_eq!(raw.detect_unit(), Unit::Metres);
    for (j, name) in [
        (Joint::Pelvis, "pelvis"),
        (Joint::LeftHip, "thigh_l"),
        (Joint::RightKnee, "calf_r"),
        (Joint::LeftAnkle, "foot_l"),
        (Joint::Spine1, "spine_01"),
        (Joint::Spine3, "spine_02"),
        (Joint::Neck, "neck_01"),
        (Joint::LeftShoulder, "upperarm_l"),
        (Joint::LeftElbow, "lowerarm_l"),
        (Joint::RightWrist, "hand_r"),
    ] {
        assert_eq!(source_name(&mapping, j), Some(name), "{j:?}");
    }
    for j in [
        Joint::Spine2,
        Joint::LeftCollar,
        Joint::RightCollar,
        Joint::LeftFoot,
        Joint::RightFoot,
    ] {
        assert!(
            source_name(&mapping, j).is_none(),
            "{j:?} should be synthesised"
        );
    }
    assert!(matches!(
        mapping.source_of(Joint::LeftFoot),
        JointSource::Synthesised {
            method: Synthesis::EndSite,
            ..
        }
    ));
    // Z-up file turned Y-up: the pelvis position channels (0 0 0.95) replace its offset.
    assert_near(pos(&m, 0, Joint::Pelvis), Vec3::new(0.0, 0.95, 0.0), 1e-6);
    assert_near(
        pos(&m, 0, Joint::LeftAnkle),
        Vec3::new(0.1, 0.05, 0.0),
        1e-6,
    );
    // Toe at the foot's End Site, pointing forward (+z).
    assert_near(pos(&m, 0, Joint::LeftFoot), Vec3::new(0.1, 0.0, 0.12), 1e-6);
    assert_near(pos(&m, 0, Joint::Spine1), Vec3::new(0.0, 1.07, 0.0), 1e-6);
    assert_near(pos(&m, 0, Joint::Spine2), Vec3::new(0.0, 1.19, 0.0), 1e-6);
    assert_near(pos(&m, 0, Joint::Spine3), Vec3::new(0.0, 1.31, 0.0), 1e-6);
    assert_near(
        pos(&m, 0, Joint::LeftCollar),
        Vec3::new(0.08, 1.36, 0.0),
        1e-6,
    );
    assert_near(
        pos(&m, 0, Joint::RightCollar),
        Vec3::new(-0.08, 1.36, 0.0),
        1e-6,
    );
    assert_near(
        pos(&m, 0, Joint::LeftWrist),
        Vec3::new(0.69, 1.41, 0.0),
        1e-6,
    );
    assert_near(pos(&m, 0, Joint::Head), Vec3::new(0.0, 1.57, 0.0), 1e-6);
    // The Reference root moved (1, 2, 0) in Z-up = (1, 0, -2) in Y-up.
    assert_near(pos(&m, 1, Joint::Pelvis), Vec3::new(1.0, 0.95, -2.0), 1e-6);
    // Synthesised joints ride rigidly on source joints: no bone stretches while the spine,
    // the knee, the arm and the feet move.
    let stats = m.bone_length_stats();
    assert!(stats.max_deviation_m < 1e-5, "{}", stats.max_deviation_m);

    // Read as Y-up (the default), the same file lies on its back.
    let (flat, _, _) = read("generic_zup_m.bvh", &BvhReadOptions::default());
    assert_near(
        pos(&flat, 0, Joint::Pelvis),
        Vec3::new(0.0, 0.0, 0.95),
        1e-6,
    );
}

#[test]
fn unit_and_preset_overrides() {
    let opts = BvhReadOptions {
        unit: Some(Unit::Metres),
        ..Default::default()
    };
    let (m, _, _) = read("lafan1_zyx_cm.bvh", &opts);
    assert_near(pos(&m, 0, Joint::Pelvis), Vec3::new(0.0, 100.0, 0.0), 1e-4);
    let opts = BvhReadOptions {
        unit: Some(Unit::MetresPerUnit(0.02)),
        ..Default::default()
    };
    let (m, _, _) = read("lafan1_zyx_cm.bvh", &opts);
    assert_near(pos(&m, 0, Joint::Pelvis), Vec3::new(0.0, 2.0, 0.0), 1e-6);
    // Naming the generic preset on a LaFAN1 file maps the same joints.
    let opts = BvhReadOptions {
        preset: Some(Preset::Generic),
        ..Default::default()
    };
    let (m, mapping, _) = read("lafan1_zyx_cm.bvh", &opts);
    assert_eq!(mapping.preset, Preset::Generic);
    assert_eq!(mapping.mapped_count(), NUM_JOINTS);
    assert_near(
        pos(&m, 2, Joint::LeftWrist),
        Vec3::new(0.16, 1.44, -0.53),
        1e-6,
    );
    // Generic also reads the CMU ASF names.
    let (_, mapping, _) = read("cmu_asf_xyz.bvh", &opts);
    assert_eq!(source_name(&mapping, Joint::LeftWrist), Some("lwrist"));
    assert_eq!(source_name(&mapping, Joint::LeftHip), Some("lfemur"));
    assert_eq!(source_name(&mapping, Joint::Spine2), Some("upperback"));
}

#[test]
fn joint_map_overrides_win_and_unknown_names_are_errors() {
    let mut joint_map = BTreeMap::new();
    joint_map.insert(Joint::LeftWrist, "LeftForeArm".to_string());
    let opts = BvhReadOptions {
        joint_map,
        ..Default::default()
    };
    let (m, mapping, _) = read("lafan1_zyx_cm.bvh", &opts);
    assert!(matches!(
        mapping.source_of(Joint::LeftWrist),
        JointSource::Override { name, .. } if name == "LeftForeArm"
    ));
    assert_near(
        pos(&m, 0, Joint::LeftWrist),
        pos(&m, 0, Joint::LeftElbow),
        1e-6,
    );
    assert!(mapping.to_string().contains("LeftForeArm (joint_map)"));

    let mut joint_map = BTreeMap::new();
    joint_map.insert(Joint::Head, "NoSuchJoint".to_string());
    let opts = BvhReadOptions {
        joint_map,
        ..Default::default()
    };
    let raw = bvh::read_bvh_raw(&fixture("lafan1_zyx_cm.bvh")).unwrap();
    let err = raw.to_motion(&opts).unwrap_err();
    assert!(
        matches!(&err, ReadErrorKind::UnknownJoint { name } if name == "NoSuchJoint"),
        "{err}"
    );
}

#[test]
fn required_joint_without_source_is_missing_joint() {
    let raw = bvh::read_bvh_raw(&fixture("lafan1_zyx_cm.bvh")).unwrap();
    // The SMPL preset knows none of LaFAN1's names.
    let opts = BvhReadOptions {
        preset: Some(Preset::Smpl),
        ..Default::default()
    };
    let err = raw.to_motion(&opts).unwrap_err();
    assert!(
        matches!(err, ReadErrorKind::MissingJoint { joint: "pelvis" }),
        "{err}"
    );
    // A skeleton that is only a spine.
    let raw = bvh::parse_bvh(TINY).unwrap();
    let err = raw.to_motion(&BvhReadOptions::default()).unwrap_err();
    assert!(
        matches!(err, ReadErrorKind::MissingJoint { joint: "left_hip" }),
        "{err}"
    );
}

#[test]
fn options_deserialise_with_unknown_fields_rejected() {
    let opts: BvhReadOptions = serde_json::from_str(
        r#"{"preset": "mixamo", "unit": "cm", "up_axis": "z",
            "joint_map": {"left_wrist": "mixamorig:LeftHand"}}"#,
    )
    .unwrap();
    assert_eq!(opts.preset, Some(Preset::Mixamo));
    assert_eq!(opts.unit, Some(Unit::Centimetres));
    assert_eq!(opts.up_axis, UpAxis::Z);
    assert_eq!(opts.joint_map[&Joint::LeftWrist], "mixamorig:LeftHand");
    let opts: BvhReadOptions =
        serde_json::from_str(r#"{"unit": {"metres_per_unit": 0.05}}"#).unwrap();
    assert_eq!(opts.unit, Some(Unit::MetresPerUnit(0.05)));
    assert_eq!(
        serde_json::from_str::<BvhReadOptions>("{}").unwrap(),
        BvhReadOptions::default()
    );
    assert!(serde_json::from_str::<BvhReadOptions>(r#"{"presett": "cmu"}"#).is_err());
    assert!(serde_json::from_str::<BvhReadOptions>(r#"{"preset": "fbx"}"#).is_err());
    assert!(
        serde_json::from_str::<BvhReadOptions>(r#"{"joint_map": {"left_hand": "x"}}"#).is_err()
    );
}

#[test]
fn preset_scores_report_what_each_preset_maps() {
    let raw = bvh::read_bvh_raw(&fixture("mixamo_zxy_cm.bvh")).unwrap();
    let scores = raw.preset_scores();
    let score = |p: Preset| scores.iter().find(|(q, _)| *q == p).unwrap().1;
    assert_eq!(score(Preset::Mixamo), NUM_JOINTS);
    // LaFAN1 shares Mixamo's names (namespaces are stripped) except the toes.
    assert_eq!(score(Preset::Lafan1), NUM_JOINTS - 2);
    // SMPL's names match only Spine1, Spine2, Neck and Head, ignoring case.
    assert_eq!(score(Preset::Smpl), 4);
}

fn assert_round_trip(m: &Motion, opts: &BvhReadOptions) -> Result<(), TestCaseError> {
    let text = bvh::bvh_string(m);
    let raw = bvh::parse_bvh(&text).unwrap();
    let (back, mapping) = raw.to_motion(opts).unwrap();
    prop_assert_eq!(mapping.mapped_count(), NUM_JOINTS);
    prop_assert_eq!(back.len(), m.len());
    prop_assert!((back.fps() - m.fps()).abs() < 1e-4);
    for (t, (a, b)) in m.frames().iter().zip(back.frames()).enumerate() {
        for j in 0..NUM_JOINTS {
            let d = (a.positions[j] - b.positions[j]).length();
            prop_assert!(d < 1e-4, "frame {} joint {}: off by {} m", t, j, d);
        }
    }
    prop_assert!(back.bone_length_stats().max_deviation_m < 1e-4);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn written_bvh_reads_back_with_the_same_positions(seed in 0u64..1_000_000, n in 1usize..6) {
        let m = random_motion(seed, n);
        assert_round_trip(&m, &BvhReadOptions::default())?;
        let raw = bvh::parse_bvh(&bvh::bvh_string(&m)).unwrap();
        prop_assert_eq!(raw.detect_unit(), Unit::Metres);
        prop_assert_eq!(raw.mapping(&BvhReadOptions::default()).unwrap().preset, Preset::Smpl);
    }

    #[test]
    fn written_bvh_reads_back_with_the_generic_preset(seed in 0u64..1_000_000) {
        let opts = BvhReadOptions { preset: Some(Preset::Generic), ..Default::default() };
        assert_round_trip(&random_motion(seed, 2), &opts)?;
    }
}

#[test]
fn write_and_read_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clip.bvh");
    let m = random_motion(7, 5);
    bvh::write_bvh_file(&path, &m).unwrap();
    let back = bvh::read_bvh_file(&path, &BvhReadOptions::default()).unwrap();
    assert_eq!(back.len(), 5);
    assert_near(
        back.frames()[4].positions[20],
        m.frames()[4].positions[20],
        1e-4,
    );
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("ROOT pelvis"));
    assert!(
        text.contains("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
    );
    assert_eq!(text.matches("End Site").count(), 5);
    // Writing into a missing folder is an error naming the file.
    let bad = dir.path().join("missing").join("clip.bvh");
    let err = bvh::write_bvh_file(&bad, &m).unwrap_err();
    assert_eq!(err.path, bad);
}

// ---- bad input ----

/// Two joints; line numbers matter to the tests below.
const TINY: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
0 90 0 0 0 0 0 0 0
0 90 0 10 0 0 0 0 0
";

/// TINY with line `line` (1-based) replaced.
fn with_line(line: usize, text: &str) -> String {
    let mut lines: Vec<&str> = TINY.lines().collect();
    lines[line - 1] = text;
    lines.join("\n") + "\n"
}

fn parse_err(text: &str) -> ReadErrorKind {
    bvh::parse_bvh(text).unwrap_err()
}

#[track_caller]
fn assert_parse_at(err: ReadErrorKind, want_line: usize, needle: &str) {
    match &err {
        ReadErrorKind::Parse { line, message } => {
            assert_eq!(*line, want_line, "{message}");
            assert!(message.contains(needle), "{message:?} lacks {needle:?}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn tiny_is_valid() {
    let f = bvh::parse_bvh(TINY).unwrap();
    assert_eq!(f.num_frames(), 2);
    assert_eq!(f.joints()[1].name, "Chest");
}

#[test]
fn truncated_motion_section() {
    let err = parse_err(&with_line(17, "Frames: 3"));
    assert!(
        matches!(
            err,
            ReadErrorKind::Motion(MotionError::WrongLength {
                expected: 3,
                found: 2,
                ..
            })
        ),
        "{err}"
    );
    let err = parse_err(&with_line(17, "Frames: 1"));
    assert!(
        matches!(
            err,
            ReadErrorKind::Motion(MotionError::WrongLength {
                expected: 1,
                found: 2,
                ..
            })
        ),
        "{err}"
    );
}

#[test]
fn wrong_number_of_values_names_frame_and_line() {
    assert_parse_at(
        parse_err(&with_line(20, "0 90 0 10 0 0 0 0")),
        20,
        "frame 1 has 8 values, expected 9",
    );
    assert_parse_at(
        parse_err(&with_line(19, "0 90 0 0 0 0 0 0 0 0")),
        19,
        "frame 0 has 10 values",
    );
    assert_parse_at(
        parse_err(&with_line(20, "0 90 0 ten 0 0 0 0 0")),
        20,
        "\"ten\" is not a number",
    );
}

#[test]
fn non_finite_values() {
    for bad in ["NaN", "nan", "inf", "-inf", "infinity"] {
        let err = parse_err(&with_line(20, &format!("0 90 0 {bad} 0 0 0 0 0")));
        assert!(
            matches!(
                err,
                ReadErrorKind::NonFinite {
                    frame: 1,
                    column: 3
                }
            ),
            "{bad}: {err}"
        );
    }
    assert_parse_at(parse_err(&with_line(8, "OFFSET 0 nan 0")), 8, "non-finite");
}

#[test]
fn unknown_channel_names() {
    assert_parse_at(
        parse_err(&with_line(9, "CHANNELS 3 Zrotation Wrotation Yrotation")),
        9,
        "unknown channel \"Wrotation\"",
    );
    // A count larger than the list runs into the next keyword.
    assert_parse_at(
        parse_err(&with_line(9, "CHANNELS 4 Zrotation Xrotation Yrotation")),
        10,
        "unknown channel \"End\"",
    );
}

#[test]
fn zero_frames() {
    let text = TINY.replace("Frames: 2", "Frames: 0");
    let text: String = text.lines().take(18).map(|l| format!("{l}\n")).collect();
    assert!(matches!(parse_err(&text), ReadErrorKind::ZeroLength));
}

#[test]
fn frame_time_must_be_positive() {
    for bad in ["0", "-0.1", "nan", "inf", "fast"] {
        assert_parse_at(
            parse_err(&with_line(18, &format!("Frame Time: {bad}"))),
            18,
            "Frame Time",
        );
    }
}

#[test]
fn unbalanced_braces() {
    // Chest is never closed: Hips' closing brace closes Chest, and Hips runs into MOTION.
    assert_parse_at(parse_err(&with_line(14, "")), 16, "unbalanced braces");
    // One closing brace too many.
    assert_parse_at(parse_err(&with_line(15, "} }")), 15, "unbalanced braces");
    // An End Site left open swallows the next brace; the root then runs into MOTION.
    assert_parse_at(parse_err(&with_line(13, "")), 16, "unbalanced braces");
    // A stray '{' where a keyword belongs.
    assert_parse_at(parse_err(&with_line(10, "{")), 10, "unexpected \"{\"");
}

#[test]
fn other_syntax_errors() {
    assert_parse_at(parse_err(""), 1, "HIERARCHY");
    assert_parse_at(parse_err(&with_line(1, "HIERARCH")), 1, "HIERARCHY");
    let no_motion: String = TINY.lines().take(15).map(|l| format!("{l}\n")).collect();
    assert_parse_at(parse_err(&no_motion), 15, "no MOTION");
    assert_parse_at(parse_err(&with_line(6, "JOINT Hips")), 6, "appears twice");
    assert_parse_at(parse_err(&with_line(8, "")), 6, "no OFFSET");
    assert_parse_at(parse_err(&with_line(17, "Frames: many")), 17, "frame count");
    assert_parse_at(parse_err(&with_line(4, "OFFSET 0 0")), 5, "three numbers");
}

#[test]
fn file_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.bvh");
    std::fs::write(&path, with_line(17, "Frames: 5")).unwrap();
    let err = bvh::read_bvh_file(&path, &BvhReadOptions::default()).unwrap_err();
    assert_eq!(err.path, path);
    assert!(err.to_string().contains("broken.bvh"), "{err}");
    assert!(matches!(err.kind, ReadErrorKind::Motion(_)));
    let missing = dir.path().join("absent.bvh");
    let err = bvh::read_bvh_raw(&missing).unwrap_err();
    assert!(matches!(err.kind, ReadErrorKind::Io(_)));
    assert_eq!(err.path, missing);
}

#[test]
fn foot_without_end_site_or_child_gets_the_smpl_foot_turned_to_the_file_facing() {
    let text = std::fs::read_to_string(fixture("generic_zup_m.bvh")).unwrap();
    // Drop the End Sites of both feet (the only ones with this offset): the four lines
    // `End Site`, `{`, `OFFSET ...`, `}`.
    let lines: Vec<&str> = text.lines().collect();
    let foot_site = |i: usize| {
        lines
            .get(i + 2)
            .is_some_and(|l| l.trim() == "OFFSET 0.000000 -0.120000 -0.050000")
    };
    let starts: Vec<usize> = (0..lines.len()).filter(|&i| foot_site(i)).collect();
    assert_eq!(starts.len(), 2);
    let text: String = (0..lines.len())
        .filter(|&i| !starts.iter().any(|&s| (s..s + 4).contains(&i)))
        .map(|i| format!("{}\n", lines[i]))
        .collect();
    let raw = bvh::parse_bvh(&text).unwrap();
    let opts = BvhReadOptions {
        up_axis: UpAxis::Z,
        ..Default::default()
    };
    let (m, mapping) = raw.to_motion(&opts).unwrap();
    assert!(matches!(
        mapping.source_of(Joint::LeftFoot),
        JointSource::Synthesised {
            method: Synthesis::RestOffset,
            ..
        }
    ));
    // SMPL's rest foot, scaled by this file's shin (0.45 m) over SMPL's on that side; the file
    // faces -y in Z-up, which is +z after the turn to Y-up, so the direction is SMPL's own.
    let smpl = symoflow_motion::skeleton::rest_offsets();
    for (foot, ankle) in [
        (Joint::LeftFoot, Joint::LeftAnkle),
        (Joint::RightFoot, Joint::RightAnkle),
    ] {
        let scale = 0.45 / symoflow_motion::skeleton::REST_BONE_LENGTHS_M[ankle.index()];
        let got = pos(&m, 0, foot) - pos(&m, 0, ankle);
        assert_near(got, smpl[foot.index()] * scale, 1e-6);
    }
    assert!(m.bone_length_stats().max_deviation_m < 1e-5);
}

#[test]
fn several_roots_are_read_as_separate_trees() {
    let second = "ROOT Prop\n{\n  OFFSET 1 2 3\n  CHANNELS 1 Yrotation\n}\nMOTION";
    let text = TINY
        .replace("MOTION", second)
        .replace("0 90 0 0 0 0 0 0 0\n", "0 90 0 0 0 0 0 0 0 45\n")
        .replace("0 90 0 10 0 0 0 0 0\n", "0 90 0 10 0 0 0 0 0 90\n");
    let f = bvh::parse_bvh(&text).unwrap();
    assert_eq!(f.joints().len(), 3);
    assert_eq!(f.joints()[2].parent, None);
    assert_eq!(f.joints()[2].first_channel, 9);
    assert_eq!(f.frame(1).unwrap()[9], 90.0);
    let p = f.pose(0).unwrap();
    assert!((p.positions[2] - glam::DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
}
