//! `symoflow retarget` end to end: CSV and NPZ outputs parse back with the right shape and
//! names, the report says 0 violations, bad input fails with a message naming it; and the
//! retargeted DeepMimic clips played on the fixed-base MuJoCo scenes (`sim/play_trajectory.py`)
//! with their self-collision counts.
//!
//! Needs `cargo build -p symoflow-daemon` first; the playback test needs the venv of
//! `scripts/setup-python.sh` and the clips of `scripts/fetch-mocap.sh` (it fails, never skips,
//! without them).
#![allow(clippy::unwrap_used, clippy::print_stdout, clippy::expect_used)]

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use symoflow_tests::{repo_root, symoflow_bin};

fn fixture(rel: &str) -> PathBuf {
    repo_root().join("motion/tests/data").join(rel)
}

fn symoflow(args: &[&str]) -> Output {
    let bin = symoflow_bin();
    assert!(
        bin.exists(),
        "{} missing: run cargo build -p symoflow-daemon",
        bin.display()
    );
    Command::new(bin).args(args).output().unwrap()
}

fn retarget_json(robot: &str, input: &Path, out: &Path, mode: &str) -> Value {
    let o = symoflow(&[
        "retarget",
        "--robot",
        robot,
        "--input",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--mode",
        mode,
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn assert_no_violations(report: &Value) {
    assert_eq!(report["range_violations"], 0, "{report}");
    assert_eq!(report["velocity_violations"], 0, "{report}");
}

#[test]
fn csv_output_has_time_and_named_joint_columns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("step.csv");
    let report = retarget_json("op3", &fixture("deepmimic/step.txt"), &out, "full_body");
    assert_no_violations(&report);
    let frames = report["frames"].as_u64().unwrap() as usize;
    assert_eq!(frames, 3);
    assert!(
        report["end_effector_error"]["mean_m"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
    assert!(report["retarget_frames_per_s"].as_f64().unwrap() > 0.0);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[0], "time_s");
    // op3: a free base (7 qpos) and 20 hinges.
    assert_eq!(report["joints"], 20);
    assert_eq!(header.len(), 1 + 7 + 20, "{header:?}");
    assert!(header.contains(&"head_pan") && header.contains(&"l_sho_pitch"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), frames);
    assert!(rows.iter().all(|r| r.len() == header.len()));
    assert!(rows.iter().flatten().all(|v| v.is_finite()));
    // 60 fps fixture.
    assert!((rows[1][0] - 1.0 / 60.0).abs() < 1e-6, "{}", rows[1][0]);
}

fn npz_entry(path: &Path, name: &str) -> Vec<u8> {
    let file = std::fs::File::open(path).unwrap();
    let mut zip = zip::ZipArchive::new(file).unwrap();
    let mut raw = Vec::new();
    zip.by_name(name).unwrap().read_to_end(&mut raw).unwrap();
    raw
}

#[test]
fn npz_output_holds_qpos_and_names() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.npz");
    let report = retarget_json("g1", &fixture("bvh/cmu_bvh_zyx.bvh"), &out, "upper_body");
    assert_no_violations(&report);
    let frames = report["frames"].as_u64().unwrap() as usize;
    let qpos = symoflow_motion::npy::parse_npy(&npz_entry(&out, "qpos.npy")).unwrap();
    // g1: free base (7) + 29 hinges.
    assert_eq!((qpos.rows, qpos.cols), (frames, 36));
    assert!(qpos.data.iter().all(|v| v.is_finite()));
    let fps = symoflow_motion::npy::parse_npy(&npz_entry(&out, "fps.npy")).unwrap();
    assert_eq!(fps.data[0], report["fps"].as_f64().unwrap() as f32);
    let names = npz_entry(&out, "joint_names.npy");
    let hlen = u16::from_le_bytes([names[8], names[9]]) as usize;
    let header = String::from_utf8_lossy(&names[10..10 + hlen]).into_owned();
    assert!(header.contains("'shape': (29,)"), "{header}");
    // UTF-32LE: the first name starts right after the header.
    let first: String = names[10 + hlen..]
        .chunks(4)
        .map(|c| char::from_u32(u32::from_le_bytes([c[0], c[1], c[2], c[3]])).unwrap())
        .take_while(|&c| c != '\0')
        .collect();
    assert_eq!(first, "left_hip_pitch_joint");
    // Upper-body mode: the base does not move.
    assert!((0..frames).all(|t| (0..7).all(|k| qpos.row(t)[k] == qpos.row(0)[k])));
}

#[test]
fn interhuman_person_file_retargets() {
    let dir = tempfile::tempdir().unwrap();
    let clip = symoflow_motion::synth::generate_clip(0, 1).clip;
    let data = symoflow_motion::InterHumanDir::new(dir.path());
    data.write_clip(&clip).unwrap();
    let input = data.person_path(1, &clip.id);
    assert!(input.is_file(), "{}", input.display());
    let out = dir.path().join("p1.csv");
    let report = retarget_json("g1", &input, &out, "full_body");
    assert_no_violations(&report);
    assert_eq!(
        report["frames"].as_u64().unwrap() as usize,
        clip.persons[0].len()
    );
    let rows = std::fs::read_to_string(&out).unwrap().lines().count();
    assert_eq!(rows, 1 + clip.persons[0].len());
    // A synthetic, human-like clip is tracked closely (measured mean 0.031 m for this clip, g1) and
    // the robot is smoother than its targets (20.1 vs 30.9 m/s^3).
    assert!(
        report["end_effector_error"]["mean_m"].as_f64().unwrap() < 0.15,
        "{report}"
    );
    assert!(
        report["jitter_out_m_s3"].as_f64().unwrap() <= report["jitter_in_m_s3"].as_f64().unwrap(),
        "{report}"
    );
}

fn assert_fails_naming(args: &[&str], needle: &str) {
    let o = symoflow(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
}

#[test]
fn bad_inputs_fail_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.csv");
    let out = out.to_str().unwrap();
    let step = fixture("deepmimic/step.txt");
    let step = step.to_str().unwrap();
    assert_fails_naming(
        &[
            "retarget",
            "--robot",
            "op3",
            "--input",
            "/no/such.txt",
            "--out",
            out,
        ],
        "/no/such.txt",
    );
    assert_fails_naming(
        &["retarget", "--robot", "nao", "--input", step, "--out", out],
        "unknown robot \"nao\"",
    );
    let readme = repo_root().join("README.md");
    assert_fails_naming(
        &[
            "retarget",
            "--robot",
            "op3",
            "--input",
            readme.to_str().unwrap(),
            "--out",
            out,
        ],
        "unknown motion format",
    );
    assert_fails_naming(
        &[
            "retarget", "--robot", "op3", "--input", step, "--out", "o.mp4",
        ],
        "o.mp4",
    );
    assert_fails_naming(
        &[
            "retarget", "--robot", "op3", "--input", step, "--out", out, "--mode", "legs",
        ],
        "legs",
    );
    // NaN in a DeepMimic frame.
    let good = std::fs::read_to_string(fixture("deepmimic/step.txt")).unwrap();
    let nan = dir.path().join("nan.txt");
    let bad = good.replacen(" 0.0000000000,", " NaN,", 1);
    assert_ne!(bad, good);
    std::fs::write(&nan, bad).unwrap();
    assert_fails_naming(
        &[
            "retarget",
            "--robot",
            "g1",
            "--input",
            nan.to_str().unwrap(),
            "--out",
            out,
        ],
        "nan.txt",
    );
    assert!(!Path::new(out).exists(), "no output on failure");
}

fn venv_python() -> PathBuf {
    let python = symoflow_tests::venv_python();
    assert!(
        python.exists(),
        "{} missing: run scripts/setup-python.sh (the venv with mujoco)",
        python.display()
    );
    python
}

/// Fraction of all trajectory frames (15 DeepMimic clips, upper-body mode, fixed base) in which
/// the robot touches itself in MuJoCo. Without self-collision avoidance (2026-12-14): op3 133 /
/// 1620 = 0.082 (elbows against hips and torso), g1 226 / 1620 = 0.14 (elbows and wrists against
/// the torso). With the IK's avoidance (presets' [self_collision], margin op3 1 cm, g1 4 cm):
/// op3 0 / 1620, g1 4 / 1620 = 0.0025 (right elbow / torso in backflip, right wrist / pelvis in
/// spin: the commanded poses keep 4 cm, but the position actuators lag these fast arm motions by
/// up to 0.6 rad). Bounds: op3 at most 3 frames, g1 about 2x. Since the targets have the
/// robot's bone lengths (2026-12-22): g1 7 / 1620 = 0.0043 (6 of them the left wrist against the
/// left hip in the roll, 1 in the backflip), still within it; the retargeting is deterministic.
fn self_contact_fraction_bound(robot: &str) -> f64 {
    if robot == "op3" { 0.002 } else { 0.005 }
}

#[test]
fn deepmimic_upper_body_playback_on_the_fixed_base() {
    let python = venv_python();
    let clips_dir = symoflow_motion::deepmimic::default_clip_dir();
    let mut clips: Vec<PathBuf> = std::fs::read_dir(&clips_dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "txt"))
                .collect()
        })
        .unwrap_or_default();
    clips.sort();
    assert_eq!(
        clips.len(),
        15,
        "expected the 15 DeepMimic clips in {}: run scripts/fetch-mocap.sh",
        clips_dir.display()
    );
    let dir = tempfile::tempdir().unwrap();
    for robot in ["op3", "g1"] {
        let mut trajectories = Vec::new();
        let mut frames = Vec::new();
        for clip in &clips {
            let out = dir.path().join(format!(
                "{robot}_{}.csv",
                clip.file_stem().unwrap().to_string_lossy()
            ));
            let report = retarget_json(robot, clip, &out, "upper_body");
            assert_no_violations(&report);
            frames.push(report["frames"].as_u64().unwrap());
            trajectories.push(out);
        }
        let mut cmd = Command::new(&python);
        cmd.arg(repo_root().join("sim/play_trajectory.py"))
            .args(["--robot", robot, "--trajectory"])
            .args(&trajectories);
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let runs: Vec<Value> = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(runs.len(), clips.len());
        let (mut contact_frames, mut total_frames) = (0, 0);
        println!(
            "{robot}: {:<28} {:>6} {:>14} {:>9} {:>12} {:>10}",
            "clip", "frames", "contact_frames", "contacts", "max_err_rad", "peak_Nm"
        );
        for ((run, clip), n) in runs.iter().zip(&clips).zip(&frames) {
            let sc = &run["self_collision"];
            assert_eq!(run["frames"].as_u64().unwrap(), *n);
            let cf = sc["frames_with_contact"].as_u64().unwrap();
            assert_eq!(
                sc["per_frame"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|v| v.as_u64() == Some(1))
                    .count() as u64,
                cf
            );
            let err = run["tracking_error_rad"]["max"].as_f64().unwrap();
            assert!(err.is_finite());
            contact_frames += cf;
            total_frames += n;
            println!(
                "{robot}: {:<28} {n:>6} {cf:>14} {:>9} {err:>12.3} {:>10.1}  {}",
                clip.file_stem().unwrap().to_string_lossy(),
                sc["contacts_total"],
                run["actuator_force"]["peak_abs"].as_f64().unwrap(),
                sc["pairs"]
            );
        }
        let fraction = contact_frames as f64 / total_frames as f64;
        println!(
            "{robot}: self-contact in {contact_frames} / {total_frames} frames ({fraction:.3})"
        );
        assert!(
            fraction <= self_contact_fraction_bound(robot),
            "{robot}: self-contact in {fraction:.3} of the frames"
        );
    }
}
