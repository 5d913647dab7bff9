//! The 15 DeepMimic clips (real motion capture: walks, runs, flips, cartwheels, get-ups) on both
//! robots in both modes: no limit violations, output jitter no higher than the input's, and a
//! per-clip end-effector error table. The clips are fetched by `scripts/fetch-mocap.sh`; when
//! they are missing this test fails and says so (never a silent skip).
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::path::{Path, PathBuf};

use symoflow_motion::deepmimic::read_deepmimic_file;
use symoflow_retarget::{RetargetMode, Retargeter, assess};

const CLIPS: [&str; 15] = [
    "backflip",
    "cartwheel",
    "crawl",
    "dance_a",
    "dance_b",
    "getup_facedown",
    "getup_faceup",
    "jump",
    "kick",
    "punch",
    "roll",
    "run",
    "spin",
    "spinkick",
    "walk",
];

fn mocap_dir() -> PathBuf {
    symoflow_motion::deepmimic::default_clip_dir()
}

fn preset_path(robot: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../robots")
        .join(robot)
        .join("retarget.toml")
}

/// Per-clip mean end-effector error bounds (m), per robot and mode: the worst clip measured
/// (2026-12-14, the table this test prints) times about 1.25. The worst clips are the acrobatic
/// ones (flips, cartwheel, rolls, dances), whose scaled targets the robots' joint ranges cannot
/// reach; in upper-body mode the pelvis stays upright, so a bent-over or crawling human puts the
/// head and hands out of reach too. Measured worst: op3 full 0.14 (dance_a), op3 upper 0.20
/// (dance_a), g1 full 0.24 (dance_a), g1 upper 0.39 (crawl).
fn mean_error_bound_m(robot: &str, mode: RetargetMode) -> f64 {
    match (robot, mode) {
        ("op3", RetargetMode::FullBody) => 0.18,
        ("op3", RetargetMode::UpperBody) => 0.25,
        ("g1", RetargetMode::FullBody) => 0.30,
        _ => 0.50,
    }
}

/// Upright clips (no flips, rolls, crawling or getting up) must be tracked more closely: measured
/// worst op3 0.11 m (run, both modes), g1 0.22 m (run, full body); bound about 1.25x.
const UPRIGHT: [&str; 6] = ["jump", "kick", "punch", "run", "spin", "walk"];
fn upright_error_bound_m(robot: &str) -> f64 {
    if robot == "op3" { 0.14 } else { 0.28 }
}

#[test]
fn deepmimic_clips_retarget_within_limits_without_adding_jitter() {
    let dir = mocap_dir();
    let missing: Vec<String> = CLIPS
        .iter()
        .map(|c| dir.join(format!("humanoid3d_{c}.txt")))
        .filter(|p| !p.is_file())
        .map(|p| p.display().to_string())
        .collect();
    assert!(
        missing.is_empty(),
        "DeepMimic clips missing (run scripts/fetch-mocap.sh): {missing:?}"
    );
    let motions: Vec<_> = CLIPS
        .iter()
        .map(|c| read_deepmimic_file(&dir.join(format!("humanoid3d_{c}.txt"))).unwrap())
        .collect();
    let mut failures = Vec::new();
    println!(
        "{:<5} {:<10} {:<15} {:>6} {:>9} {:>9} {:>11} {:>11} {:>10}",
        "robot", "mode", "clip", "frames", "ee_mean", "ee_max", "jit_in", "jit_out", "violations"
    );
    for robot in ["op3", "g1"] {
        for mode in [RetargetMode::FullBody, RetargetMode::UpperBody] {
            let mut r = Retargeter::from_preset_file(preset_path(robot), mode).unwrap();
            for (clip, motion) in CLIPS.iter().zip(&motions) {
                let traj = r.retarget(motion).unwrap();
                let q = assess(&r, motion, &traj).unwrap();
                let violations = q.range_violations + q.velocity_violations;
                println!(
                    "{robot:<5} {:<10} {clip:<15} {:>6} {:>9.4} {:>9.4} {:>11.2} {:>11.2} {violations:>10}",
                    format!("{mode:?}"),
                    q.frames,
                    q.end_effector_error.mean_m,
                    q.end_effector_error.max_m,
                    q.jitter_in_m_s3,
                    q.jitter_out_m_s3,
                );
                if violations != 0 {
                    failures.push(format!(
                        "{robot} {mode:?} {clip}: {violations} limit violations"
                    ));
                }
                if q.jitter_out_m_s3 > q.jitter_in_m_s3 {
                    failures.push(format!(
                        "{robot} {mode:?} {clip}: jitter out {:.2} > in {:.2} m/s^3",
                        q.jitter_out_m_s3, q.jitter_in_m_s3
                    ));
                }
                let bound = if UPRIGHT.contains(clip) {
                    upright_error_bound_m(robot)
                } else {
                    mean_error_bound_m(robot, mode)
                };
                if q.end_effector_error.mean_m > bound {
                    failures.push(format!(
                        "{robot} {mode:?} {clip}: mean end-effector error {:.3} m > {bound} m",
                        q.end_effector_error.mean_m
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
