//! The MVNX reader: a recording written here (MVN's header, 23 segments, calibration frames,
//! normal frames) reads to the SMPL-22 positions it was made from, Z-up turned Y-up; the
//! calibration frames are skipped; the frame rate comes from `frameRate` or the frame times;
//! bad files (truncated XML, a frame with 22 segments' worth of numbers, NaN, an unknown segment
//! label, a missing segment, a non-increasing time) are typed errors naming the file and the
//! frame or line; the SMPL mapping is the daemon's `mvn` bone preset; an independent reader,
//! PyPI's `mvnx` 0.2 (`scripts/reference/mvnx_read.py`), reads the same recording to the same
//! segment positions, frame for frame (needs the project venv, `scripts/setup-python.sh`; fails,
//! never skips, without it).

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::Vec3;
use symoflow_motion::frames::zup_to_yup;
use symoflow_motion::io::{MotionFormat, MotionReadOptions, read_motion_file};
use symoflow_motion::mvnx::{MVN_SEGMENTS, MVN_TO_SMPL, parse_mvnx, read_mvnx_file};
use symoflow_motion::skeleton::{Joint, NUM_JOINTS};
use symoflow_motion::testing::{mvnx_string, random_motion, repo_root, venv_python};
use symoflow_motion::{Motion, ReadErrorKind};

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Replaces the text of `element` in the normal frame with `index="i"`.
fn edit_frame(text: &str, i: usize, element: &str, f: impl FnOnce(&str) -> String) -> String {
    // ` tc=` after it: `<contactDefinition index="..">` in the header has an index too.
    let frame = text.find(&format!("index=\"{i}\" tc=")).unwrap();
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
    let cut = good.find("index=\"2\" tc=").unwrap() + 200;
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

/// What `scripts/reference/mvnx_read.py` (PyPI's `mvnx` 0.2) reads from `path`.
fn read_with_mvnx_package(path: &Path, out_dir: &Path) -> serde_json::Value {
    let py = venv_python();
    assert!(
        py.exists(),
        "{} is missing: run scripts/setup-python.sh first",
        py.display()
    );
    let out = out_dir.join("out.json");
    let run = Command::new(&py)
        .arg(repo_root().join("scripts/reference/mvnx_read.py"))
        .arg(path)
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "mvnx_read.py failed on {}: {}",
        path.display(),
        String::from_utf8_lossy(&run.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

fn strings(v: &serde_json::Value) -> Vec<String> {
    v.as_array()
        .unwrap_or_else(|| panic!("not a list: {v}"))
        .iter()
        .map(|s| {
            s.as_str()
                .unwrap_or_else(|| panic!("not a string: {s}"))
                .to_string()
        })
        .collect()
}

/// PyPI's `mvnx` reader (independent of this crate; it walks the XML by element position, so it
/// also checks that the writer lays the file out as MVN does) reads the recording `mvnx_string`
/// writes to the same header, the same frames and, frame for frame, the same segment positions
/// as `parse_mvnx` (compared at the SMPL joints, the Python side turned Y-up the same way; `L5`,
/// which SMPL-22 leaves out, against what the writer put there).
#[test]
fn the_mvnx_package_reads_the_same_segment_positions() {
    let dir = tempfile::tempdir().unwrap();
    for (seed, fps, frames) in [(11u64, 30.0f32, 7usize), (12, 60.0, 13)] {
        let m = Motion::new(fps, random_motion(seed, frames).into_frames()).unwrap();
        let text = mvnx_string(&m);
        let p = write(dir.path(), &format!("take{seed}.mvnx"), &text);
        let ours = read_mvnx_file(&p).unwrap();
        let py = read_with_mvnx_package(&p, dir.path());

        assert_eq!(py["version"], "2022.0.1");
        assert_eq!(py["label"], "partner");
        assert_eq!(py["configuration"], "FullBody");
        assert_eq!(py["segment_count"], "23");
        let rate: f32 = py["frame_rate"].as_str().unwrap().parse().unwrap();
        assert_eq!(rate, ours.fps());
        assert_eq!(ours.fps(), fps);
        assert_eq!(strings(&py["segments"]), MVN_SEGMENTS.to_vec());
        // The package drops the first three frames (by position): they must be the calibration
        // frames our reader skips by type.
        assert_eq!(
            strings(&py["skipped_types"]),
            ["identity", "tpose", "tpose-isb"]
        );

        let rows = py["position"].as_array().unwrap();
        assert_eq!(rows.len(), ours.len(), "seed {seed}: frame count");
        assert_eq!(ours.len(), frames);
        let times = strings(&py["time"]);
        let indices = strings(&py["index"]);
        assert_eq!(times.len(), frames);
        for (i, ((row, frame), src)) in rows.iter().zip(ours.frames()).zip(m.frames()).enumerate() {
            // `time` is whole milliseconds since the start; `index` counts the normal frames.
            let t: f64 = times[i].parse().unwrap();
            assert_eq!(t, (i as f64 * 1000.0 / f64::from(fps)).round(), "frame {i}");
            assert_eq!(indices[i], i.to_string());
            let v: Vec<f64> = row
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(v.len(), 3 * MVN_SEGMENTS.len(), "frame {i}");
            let segment = |label: &str| {
                let s = MVN_SEGMENTS.iter().position(|l| *l == label).unwrap();
                Vec3::new(v[3 * s] as f32, v[3 * s + 1] as f32, v[3 * s + 2] as f32)
            };
            for (joint, label) in MVN_TO_SMPL {
                let theirs = zup_to_yup(segment(label));
                let got = frame.positions[joint as usize];
                assert!(
                    (theirs - got).abs().max_element() <= 1e-6,
                    "seed {seed} frame {i} {label} ({}): mvnx {theirs} ours {got}",
                    joint.name()
                );
                assert_eq!(got, src.positions[joint as usize]);
            }
            let pelvis = src.positions[Joint::Pelvis as usize];
            let l3 = src.positions[Joint::Spine1 as usize];
            let l5 = zup_to_yup(segment("L5"));
            assert!(
                (l5 - (pelvis + l3) * 0.5).abs().max_element() <= 1e-6,
                "seed {seed} frame {i} L5: {l5}"
            );
        }
    }
}
