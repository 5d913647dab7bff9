//! `read_motion_file` (one reader dispatcher for every format) and `parse_joint_map` (the
//! `--joint-map` flag): each format through the dispatcher equals its own reader, a joint map
//! rescues a rig no preset knows, and every bad input is an error naming the file or the name.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use symoflow_motion::bvh::{self, BvhReadOptions};
use symoflow_motion::io::{
    JointMapError, MotionFormat, MotionReadOptions, parse_joint_map, read_motion_file,
};
use symoflow_motion::skeleton::{Joint, NUM_JOINTS};
use symoflow_motion::testing::random_motion;
use symoflow_motion::{Motion, ReadErrorKind, deepmimic, interhuman};

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

#[track_caller]
fn assert_same_positions(a: &Motion, b: &Motion, tol: f32) {
    assert_eq!(a.len(), b.len());
    assert_eq!(a.fps(), b.fps());
    for (fa, fb) in a.frames().iter().zip(b.frames()) {
        for j in 0..NUM_JOINTS {
            let d = (fa.positions[j] - fb.positions[j]).length();
            assert!(d <= tol, "joint {j} off by {d}");
        }
    }
}

#[test]
fn each_format_reads_as_its_own_reader_reads_it() {
    let opts = MotionReadOptions::default();
    let p = fixture("bvh/lafan1_zyx_cm.bvh");
    let want = bvh::read_bvh_file(&p, &BvhReadOptions::default()).unwrap();
    assert_same_positions(&read_motion_file(&p, &opts).unwrap(), &want, 0.0);

    let p = fixture("deepmimic/step.txt");
    let want = deepmimic::read_deepmimic_file(&p).unwrap();
    assert_same_positions(&read_motion_file(&p, &opts).unwrap(), &want, 0.0);

    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("person.npy");
    let m = random_motion(3, 7);
    interhuman::write_person(&p, &m).unwrap();
    let got = read_motion_file(&p, &opts).unwrap();
    assert_same_positions(&got, &interhuman::read_person(&p).unwrap(), 0.0);
    assert_same_positions(&got, &m, 1e-5);
}

#[test]
fn extensions_are_case_insensitive() {
    assert_eq!(
        MotionFormat::from_path(Path::new("a/B.BVH")),
        Some(MotionFormat::Bvh)
    );
    assert_eq!(
        MotionFormat::from_path(Path::new("x.Npy")),
        Some(MotionFormat::InterHumanPerson)
    );
    assert_eq!(
        MotionFormat::from_path(Path::new("humanoid3d_walk.txt")),
        Some(MotionFormat::DeepMimic)
    );
    assert_eq!(MotionFormat::from_path(Path::new("clip.mp4")), None);
    assert_eq!(MotionFormat::from_path(Path::new("noext")), None);
    let dir = tempfile::tempdir().unwrap();
    let upper = dir.path().join("CLIP.BVH");
    std::fs::copy(fixture("bvh/cmu_bvh_zyx.bvh"), &upper).unwrap();
    assert_eq!(
        read_motion_file(&upper, &MotionReadOptions::default())
            .unwrap()
            .len(),
        3
    );
}

#[test]
fn a_joint_map_maps_a_rig_no_preset_knows() {
    // The LaFAN1 fixture with its left hand renamed to a name no preset recognises.
    let text = std::fs::read_to_string(fixture("bvh/lafan1_zyx_cm.bvh")).unwrap();
    let renamed = text.replace("JOINT LeftHand", "JOINT Poignet_G");
    assert_ne!(renamed, text);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rig.bvh");
    std::fs::write(&p, renamed).unwrap();

    let err = read_motion_file(&p, &MotionReadOptions::default()).unwrap_err();
    assert_eq!(err.path, p);
    assert!(
        matches!(
            err.kind,
            ReadErrorKind::MissingJoint {
                joint: "left_wrist"
            }
        ),
        "{err}"
    );

    let map = parse_joint_map("left_wrist=Poignet_G").unwrap();
    let got = read_motion_file(&p, &MotionReadOptions::with_joint_map(map)).unwrap();
    let want = read_motion_file(
        &fixture("bvh/lafan1_zyx_cm.bvh"),
        &MotionReadOptions::default(),
    )
    .unwrap();
    assert_same_positions(&got, &want, 1e-6);
    let w = Joint::LeftWrist.index();
    assert!(want.frames()[0].positions[w].length() > 0.1);

    // A map naming no joint of the file is the BVH reader's UnknownJoint, naming it.
    let map = parse_joint_map("left_wrist=NoSuchHand").unwrap();
    let err = read_motion_file(&p, &MotionReadOptions::with_joint_map(map)).unwrap_err();
    assert!(
        matches!(&err.kind, ReadErrorKind::UnknownJoint { name } if name == "NoSuchHand"),
        "{err}"
    );
}

#[test]
fn bad_paths_are_errors_naming_the_file() {
    let opts = MotionReadOptions::default();
    let dir = tempfile::tempdir().unwrap();

    let missing = dir.path().join("nope.bvh");
    let err = read_motion_file(&missing, &opts).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("nope.bvh") && msg.contains("no such file"),
        "{msg}"
    );
    assert!(matches!(&err.kind, ReadErrorKind::Io(e) if e.kind() == std::io::ErrorKind::NotFound));

    let video = dir.path().join("clip.mp4");
    std::fs::write(&video, b"x").unwrap();
    let msg = read_motion_file(&video, &opts).unwrap_err().to_string();
    assert!(msg.contains("clip.mp4"), "{msg}");
    assert!(msg.contains("unknown motion format"), "{msg}");
    for ext in [".bvh", ".npy", ".txt"] {
        assert!(msg.contains(ext), "{msg} does not list {ext}");
    }

    // A joint map for a file without joint names is refused rather than ignored.
    let npy = dir.path().join("p.npy");
    interhuman::write_person(&npy, &random_motion(1, 2)).unwrap();
    let map = parse_joint_map("pelvis=Hips").unwrap();
    let msg = read_motion_file(&npy, &MotionReadOptions::with_joint_map(map))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("p.npy") && msg.contains("BVH files only"),
        "{msg}"
    );

    // The readers' own errors still name the file.
    let garbage = dir.path().join("g.npy");
    std::fs::write(&garbage, b"not numpy").unwrap();
    let msg = read_motion_file(&garbage, &opts).unwrap_err().to_string();
    assert!(msg.contains("g.npy"), "{msg}");
}

#[test]
fn joint_map_strings_parse() {
    let map = parse_joint_map(" pelvis = Hips , LEFT_WRIST=mixamorig:LeftHand,").unwrap();
    assert_eq!(map.len(), 2);
    assert_eq!(map[&Joint::Pelvis], "Hips");
    assert_eq!(map[&Joint::LeftWrist], "mixamorig:LeftHand");
    assert!(parse_joint_map("").unwrap().is_empty());
    // A source name may itself hold `=`: only the first one splits.
    assert_eq!(parse_joint_map("head=a=b").unwrap()[&Joint::Head], "a=b");
}

#[test]
fn bad_joint_map_strings_name_the_problem() {
    match parse_joint_map("pelvis=Hips,left_hand=LeftHand").unwrap_err() {
        JointMapError::UnknownJoint { name, valid } => {
            assert_eq!(name, "left_hand");
            assert!(
                valid.contains("left_wrist") && valid.contains("pelvis"),
                "{valid}"
            );
            assert_eq!(valid.split(", ").count(), NUM_JOINTS);
        }
        e => panic!("{e}"),
    }
    let e = parse_joint_map("pelvis=Hips,left_hand=LeftHand").unwrap_err();
    assert!(e.to_string().contains("\"left_hand\""), "{e}");
    assert_eq!(
        parse_joint_map("pelvis").unwrap_err(),
        JointMapError::NotAPair {
            entry: "pelvis".into()
        }
    );
    assert_eq!(
        parse_joint_map("head= ").unwrap_err(),
        JointMapError::EmptySource { joint: "head" }
    );
    assert_eq!(
        parse_joint_map("head=A,head=B").unwrap_err(),
        JointMapError::Duplicate {
            joint: "head",
            first: "A".into(),
            second: "B".into()
        }
    );
}
