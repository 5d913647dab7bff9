//! The MVNX reader: a recording written here (MVN's header, 23 segments, calibration frames,
//! normal frames) reads to the SMPL-22 positions it was made from, Z-up turned Y-up; the
//! calibration frames are skipped; the frame rate comes from `frameRate` or the frame times;
//! bad files (truncated XML, a frame with 22 segments' worth of numbers, NaN, an unknown segment
//! label, a missing segment, a non-increasing time) are typed errors naming the file and the
//! frame or line; the SMPL mapping is the daemon's `mvn` bone preset.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use glam::Vec3;
use symoflow_motion::io::{MotionFormat, MotionReadOptions, read_motion_file};
use symoflow_motion::mvnx::{MVN_SEGMENTS, MVN_TO_SMPL, parse_mvnx, read_mvnx_file};
use symoflow_motion::skeleton::{Joint, NUM_JOINTS};
use symoflow_motion::testing::{mvnx_string, random_motion};
use symoflow_motion::{Motion, ReadErrorKind};

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Replaces the text of `element` in the normal frame with `index="i"`.
fn edit_frame(text: &str, i: usize, element: &str, f: impl FnOnce(&str) -> String) -> String {
    let frame = text.find(&format!("index=\"{i}\"")).unwrap();
    let open = format!("<{element}>");
    let start = frame + text[frame..].find(&open).unwrap() + open.len();
    let end = start + text[start..].find(&format!("</{element}>")).unwrap();
    format!("{}{}{}", &text[..start], f(&text[start..end]), &text[end..])
}

fn parse_err(text: &str) -> ReadErrorKind {
    parse_mvnx(text).unwrap_err()
}

#[test]
fn a_recording_reads_to_the_smpl_positions_it_was_made_from() {
    let m = random_motion(4, 5);
    let text = mvnx_string(&m);
    // The three calibration frames are in the file and are not motion.
    assert_eq!(text.matches("<frame ").count(), 8);
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "partner.mvnx", &text);
    let got = read_motion_file(&p, &MotionReadOptions::default()).unwrap();
    assert_eq!(got.len(), 5);
    assert_eq!(got.fps(), 30.0);
    for (a, b) in got.frames().iter().zip(m.frames()) {
        assert_eq!(a.positions, b.positions);
        assert!(a.rotations.iter().all(|q| q.is_finite()));
    }
    let direct = read_mvnx_file(&p).unwrap();
    assert_eq!(direct.positions(), got.positions());
}

#[test]
fn positions_are_metres_z_up_turned_y_up() {
    let m = random_motion(5, 2);
    // Pelvis of frame 0 at MVN (x, y, z) = (0.25, -1.5, 0.9): SMPL (x, z, -y) = (0.25, 0.9, 1.5).
    let text = edit_frame(&mvnx_string(&m), 0, "position", |old| {
        let rest: Vec<&str> = old.split_ascii_whitespace().skip(3).collect();
        format!("0.25 -1.5 0.9 {}", rest.join(" "))
    });
    let got = parse_mvnx(&text).unwrap();
    assert_eq!(
        got.frames()[0].positions[Joint::Pelvis as usize],
        Vec3::new(0.25, 0.9, 1.5)
    );
    assert_eq!(got.frames()[1].positions, m.frames()[1].positions);
}

#[test]
fn without_frame_rate_the_times_give_it() {
    let m = Motion::new(60.0, random_motion(6, 4).into_frames()).unwrap();
    let text = mvnx_string(&m).replace("frameRate=\"60\" ", "");
    assert!(!text.contains("frameRate"));
    // MVN writes whole milliseconds: 1000 / 17 ms.
    let fps = parse_mvnx(&text).unwrap().fps();
    assert!((fps - 1000.0 / 17.0).abs() < 1e-3, "{fps}");
}

#[test]
fn bad_files_are_errors_naming_the_file_and_the_frame() {
    let m = random_motion(7, 4);
    let good = mvnx_string(&m);
    let dir = tempfile::tempdir().unwrap();

    // Truncated inside the third normal frame.
    let cut = good.find("index=\"2\"").unwrap() + 200;
    let p = write(dir.path(), "truncated.mvnx", &good[..cut]);
    let e = read_motion_file(&p, &MotionReadOptions::default()).unwrap_err();
    assert_eq!(e.path, p);
    assert!(e.to_string().contains("truncated.mvnx"), "{e}");
    match &e.kind {
        ReadErrorKind::Parse { message, .. } => {
            assert!(message.contains("<frame index=\"2\">"), "{message}")
        }
        other => panic!("{other:?}"),
    }

    // 22 segments' worth of positions in frame 1.
    let text = edit_frame(&good, 1, "position", |old| {
        let v: Vec<&str> = old.split_ascii_whitespace().collect();
        v[..66].join(" ")
    });
    let p = write(dir.path(), "short.mvnx", &text);
    let e = read_motion_file(&p, &MotionReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("short.mvnx"), "{e}");
    match &e.kind {
        ReadErrorKind::BadFrame {
            frame: 1,
            element,
            message,
            ..
        } => {
            assert_eq!(element, "position");
            assert!(message.contains("66 values, expected 69"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // One too many.
    let text = edit_frame(&good, 3, "orientation", |old| format!("{old} 1"));
    assert!(matches!(
        parse_err(&text),
        ReadErrorKind::BadFrame { frame: 3, ref element, .. } if element == "orientation"
    ));

    // NaN (and infinity) in frame 2.
    for bad in ["NaN", "inf", "-inf"] {
        let text = edit_frame(&good, 2, "position", |old| {
            let mut v: Vec<&str> = old.split_ascii_whitespace().collect();
            v[10] = bad;
            v.join(" ")
        });
        match parse_err(&text) {
            ReadErrorKind::BadFrame {
                frame: 2,
                element,
                message,
                line,
            } => {
                assert_eq!(element, "position");
                assert!(
                    message.contains("not finite") && message.contains("T12"),
                    "{message}"
                );
                assert!(line > 100, "{line}");
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    // A word where a number belongs.
    let text = edit_frame(&good, 0, "orientation", |old| old.replacen("1", "one", 1));
    let e = parse_err(&text);
    assert!(
        e.to_string().contains("frame 0") && e.to_string().contains("\"one\""),
        "{e}"
    );

    // An unknown segment label.
    let text = good.replace("label=\"RightHand\"", "label=\"RightMitten\"");
    let p = write(dir.path(), "label.mvnx", &text);
    let e = read_motion_file(&p, &MotionReadOptions::default()).unwrap_err();
    assert!(
        e.to_string().contains("label.mvnx") && e.to_string().contains("RightMitten"),
        "{e}"
    );
    assert!(matches!(e.kind, ReadErrorKind::Parse { line, .. } if line > 5));

    // A body segment missing (and the frames one segment shorter).
    let start = good.find("<segment label=\"RightHand\"").unwrap();
    let end = start + good[start..].find("</segment>").unwrap() + "</segment>\n".len();
    let text = format!("{}{}", &good[..start], &good[end..]).replace("id=\"12\"", "id=\"11\"");
    let text = (12..=23).fold(text, |t, id| {
        t.replace(&format!("id=\"{id}\">"), &format!("id=\"{}\">", id - 1))
    });
    assert!(matches!(
        parse_err(&text),
        ReadErrorKind::MissingJoint {
            joint: "right_wrist"
        }
    ));

    // Times that do not increase.
    let text = good.replace("time=\"67\"", "time=\"33\"");
    match parse_err(&text) {
        ReadErrorKind::BadFrame {
            frame: 2, message, ..
        } => assert!(message.contains("does not follow"), "{message}"),
        other => panic!("{other:?}"),
    }

    // Only calibration frames; not MVNX at all; a joint map.
    let first_normal = good.find("<frame time=\"0\" index=\"0\"").unwrap();
    let text = format!("{}</frames>\n</subject>\n</mvnx>\n", &good[..first_normal]);
    assert!(matches!(parse_err(&text), ReadErrorKind::ZeroLength));
    assert!(matches!(
        parse_err("<bvh/>"),
        ReadErrorKind::Parse { line: 1, .. }
    ));
    assert!(matches!(parse_err(""), ReadErrorKind::Parse { .. }));
    let p = write(dir.path(), "good.mvnx", &good);
    let e = read_motion_file(
        &p,
        &MotionReadOptions::with_joint_map([(Joint::Head, "Head".to_string())].into()),
    )
    .unwrap_err();
    assert!(e.to_string().contains("BVH files only"), "{e}");
}

#[test]
fn the_extension_is_mvnx_in_any_case() {
    assert_eq!(
        MotionFormat::from_path(Path::new("take/Partner.MVNX")),
        Some(MotionFormat::Mvnx)
    );
    assert_eq!(
        MotionFormat::from_path(Path::new("a.mvnx")),
        Some(MotionFormat::Mvnx)
    );
}

/// The motion crate's table is the daemon's `mvn` bone preset (the live MXTP stream), one
/// segment per SMPL joint.
#[test]
fn the_mapping_is_the_daemons_mvn_preset() {
    let preset = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../daemon/src/input/presets/mvn.toml"),
    )
    .unwrap();
    let mut in_joints = false;
    let mut entries = Vec::new();
    for line in preset.lines().map(str::trim) {
        if line.starts_with('[') {
            in_joints = line == "[joints]";
            continue;
        }
        if !in_joints || line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (joint, segments) = line.split_once('=').unwrap();
        let segment = segments
            .trim()
            .trim_matches(['[', ']'])
            .trim()
            .trim_matches('"');
        entries.push((joint.trim().to_string(), segment.to_string()));
    }
    assert_eq!(entries.len(), NUM_JOINTS);
    for (joint, segment) in &entries {
        let ours = MVN_TO_SMPL
            .iter()
            .find(|(j, _)| j.name() == joint)
            .unwrap_or_else(|| panic!("{joint}"));
        assert_eq!(ours.1, segment, "{joint}");
        assert!(MVN_SEGMENTS.contains(&ours.1));
    }
    for (j, (joint, _)) in MVN_TO_SMPL.iter().enumerate() {
        assert_eq!(*joint as usize, j);
    }
}
