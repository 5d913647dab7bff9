//! `symoflow experiment DATASET`: clips of a synthetic set's test split through the daemon's
//! engine and control loop and the MuJoCo sidecar in lock-step; a clip whose file is broken is
//! reported and the run goes on; the table and the summary say what the sidecar measured.
//!
//! Needs the project's venv (`scripts/setup-python.sh`); without it these tests fail and say
//! so, they are never skipped.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use symoflow_tests::{path_str, symoflow_bin};

fn symoflow(args: &[&str]) -> Output {
    Command::new(symoflow_bin()).args(args).output().unwrap()
}

fn synth(dir: &Path) -> std::path::PathBuf {
    let ds = dir.join("ds");
    let out = symoflow(&[
        "data",
        "synth",
        "--out",
        path_str(&ds),
        "--clips",
        "60",
        "--seed",
        "0",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    ds
}

#[test]
fn a_split_runs_through_the_simulator_and_a_broken_clip_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let ds = synth(dir.path());
    let ids: Vec<String> = std::fs::read_to_string(ds.join("test.txt"))
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    assert!(ids.len() >= 3, "{ids:?}");
    // The second clip's partner file is garbage: reported, and the run goes on.
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("synth_meta.json")).unwrap())
            .unwrap();
    let actor = meta["meta"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["id"] == ids[1].as_str())
        .unwrap()["actor"]
        .as_u64()
        .unwrap();
    let broken = ds.join(format!(
        "motions_processed/person{}/{}.npy",
        actor + 1,
        ids[1]
    ));
    std::fs::write(&broken, b"not a numpy file").unwrap();

    // Paths as a user types them, relative to where they stand (the sidecar runs elsewhere).
    let out_dir = dir.path().join("exp");
    let out = Command::new(symoflow_bin())
        .current_dir(dir.path())
        .args([
            "experiment",
            "ds",
            "--clips",
            "3",
            "--out",
            "exp",
            "--quiet",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("clips.json")).unwrap())
            .unwrap();
    assert_eq!(rows.len(), 3);
    let err = rows[1]["error"].as_str().unwrap();
    assert!(err.contains(&ids[1]) && err.contains(".npy"), "{err}");
    for r in [&rows[0], &rows[2]] {
        assert!(r["error"].is_null(), "{r}");
        // The sidecar measured the run: the partner's cue (from synth_meta.json) and the
        // robot's onset, a separation, no limit violation, tracking bounded.
        assert!(r["cue_s"].as_f64().unwrap() > 1.0, "{r}");
        assert!(r["onset_latency_s"].as_f64().is_some(), "{r}");
        assert!(r["min_separation_m"].as_f64().unwrap() > 0.3, "{r}");
        assert_eq!(r["limit_violations"], 0, "{r}");
        assert_eq!(r["self_collision_steps"], 0, "{r}");
        assert!(r["tracking_rms_max_rad"].as_f64().unwrap() < 0.1, "{r}");
        assert!(r["hops"].as_u64().unwrap() >= 5, "{r}");
        assert!(r["sim_s"].as_f64().unwrap() > 3.0, "{r}");
        assert!(r["class"].is_string(), "{r}");
    }
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["clips"], 3);
    assert_eq!(summary["failed"], 1);
    assert_eq!(summary["onset_latency_s"]["n"], 2, "{summary}");
    let md = std::fs::read_to_string(out_dir.join("clips.md")).unwrap();
    assert_eq!(md.lines().count(), 2 + 3, "{md}");
    let csv = std::fs::read_to_string(out_dir.join("clips.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3, "{csv}");
    assert!(stdout.contains("3 clips (1 failed)"), "{stdout}");
}

#[test]
fn experiment_refuses_what_it_cannot_run_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let out = symoflow(&["experiment", "/nonexistent/dataset"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/dataset"), "{err}");
    // A folder with neither the InterHuman layout nor BVH files.
    let out = symoflow(&[
        "experiment",
        path_str(dir.path()),
        "--out",
        path_str(&dir.path().join("o")),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("neither an InterHuman folder"), "{err}");
    let out = symoflow(&["experiment", path_str(dir.path()), "--partner", "3"]);
    assert_eq!(out.status.code(), Some(2));
    let out = symoflow(&[
        "experiment",
        path_str(dir.path()),
        "--control-hz",
        "300",
        "--out",
        path_str(&dir.path().join("o")),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--control-hz 300"), "{err}");
}

#[test]
fn a_folder_of_bvh_files_runs_with_one_prompt() {
    let dir = tempfile::tempdir().unwrap();
    let ds = synth(dir.path());
    let id = std::fs::read_to_string(ds.join("test.txt"))
        .unwrap()
        .lines()
        .next()
        .unwrap()
        .to_owned();
    let motion = symoflow_motion::interhuman::read_person(
        &ds.join(format!("motions_processed/person1/{id}.npy")),
    )
    .unwrap();
    let bvh_dir = dir.path().join("bvh");
    std::fs::create_dir_all(&bvh_dir).unwrap();
    symoflow_motion::bvh::write_bvh_file(&bvh_dir.join("take1.bvh"), &motion).unwrap();
    let out_dir = dir.path().join("exp");
    let out = symoflow(&[
        "experiment",
        path_str(&bvh_dir),
        "--prompt",
        "One person waves, and the other waves back.",
        "--out",
        path_str(&out_dir),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("clips.json")).unwrap())
            .unwrap();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(r["id"], "take1");
    assert!(r["error"].is_null(), "{r}");
    assert_eq!(r["prompt"], "One person waves, and the other waves back.");
    assert_eq!(r["limit_violations"], 0, "{r}");
    assert!(r["min_separation_m"].as_f64().unwrap() > 0.3, "{r}");
    assert!(r["hops"].as_u64().unwrap() >= 5, "{r}");
}
