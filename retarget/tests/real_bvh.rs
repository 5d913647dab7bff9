//! Real BVH motion capture from three exporters (two LaFAN1-format captures, a MocapBank one, a
//! Mixamo one; fetched by `scripts/fetch-bvh.sh`, a missing file fails the test and says so)
//! onto the G1 in full-body mode, the way `symoflow retarget` does it (whole clip): the accuracy,
//! foot and smoothness goals of the retargeter hold on every capture.
//!
//! Measured on 2026-12-22 (the table this test prints), per capture: hand/foot error 1.1-3.0 cm,
//! planted-foot drift 0.7-2.3 cm mean, joint jitter 48-243 rad/s^3, 0 velocity violations,
//! self-penetrating frames 0 except 2 of 7184 on `bvhtools_test` (a hand resting on the head:
//! the post-smoothing projection does not always get it back out within the velocity limits).
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::path::{Path, PathBuf};

use symoflow_motion::io::{MotionReadOptions, read_motion_file};
use symoflow_retarget::{RetargetMode, Retargeter, assess, assess_smoothing};

fn bvh_dir() -> PathBuf {
    let cache = std::env::var_os("SYMOFLOW_CACHE").map_or_else(
        || PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/symoflow"),
        PathBuf::from,
    );
    cache.join("bvh")
}

fn g1_preset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../robots/g1/retarget.toml")
}

/// The first `frames` frames of the LaFAN1-format capture.
fn lafan_capture(frames: usize) -> symoflow_motion::Motion {
    let path = bvh_dir().join("bvhtools_test2.bvh");
    assert!(
        path.is_file(),
        "{} missing (run scripts/fetch-bvh.sh)",
        path.display()
    );
    let motion = read_motion_file(&path, &MotionReadOptions::default()).unwrap();
    motion.slice(0, frames).unwrap()
}

/// One capture's goals.
struct Capture {
    file: &'static str,
    /// Mean hand/foot error bound (m).
    hand_foot_m: f64,
    /// Mean planted-foot drift bound (m).
    drift_m: f64,
    /// Joint jitter bound (rad/s^3): the unsmoothed solve's would be 4-5x.
    jitter: f64,
    /// Self-penetrating frames allowed (see the module doc).
    penetrating: usize,
}

const CAPTURES: [Capture; 4] = [
    // The LaFAN1-format capture the retargeter was compared with GMR on (issue 19): before,
    // hand/foot 9.0 cm, feet sliding 7-8 cm, 553 self-penetrating frames, jitter 312.
    Capture {
        file: "bvhtools_test2.bvh",
        hand_foot_m: 0.045,
        drift_m: 0.01,
        jitter: 312.0,
        penetrating: 0,
    },
    Capture {
        file: "bvhtools_test.bvh",
        hand_foot_m: 0.045,
        drift_m: 0.01,
        jitter: 312.0,
        penetrating: 3,
    },
    // Three planted episodes only, one of them a slow pivot on the foot: its mean drift is 2.3 cm.
    Capture {
        file: "bvhtoolbox_mocapbank.bvh",
        hand_foot_m: 0.045,
        drift_m: 0.03,
        jitter: 312.0,
        penetrating: 0,
    },
    Capture {
        file: "bvhtoolbox_mixamo.bvh",
        hand_foot_m: 0.045,
        drift_m: 0.01,
        jitter: 312.0,
        penetrating: 0,
    },
];

#[test]
fn real_bvh_captures_on_g1_full_body_meet_the_goals() {
    let dir = bvh_dir();
    let missing: Vec<String> = CAPTURES
        .iter()
        .map(|c| dir.join(c.file))
        .filter(|p| !p.is_file())
        .map(|p| p.display().to_string())
        .collect();
    assert!(
        missing.is_empty(),
        "BVH captures missing (run scripts/fetch-bvh.sh): {missing:?}"
    );
    let mut r = Retargeter::from_preset_file(g1_preset(), RetargetMode::FullBody).unwrap();
    let mut failures = Vec::new();
    println!(
        "{:<26} {:>6} {:>9} {:>9} {:>9} {:>8} {:>7} {:>5}",
        "capture", "frames", "hand_ft", "drift", "drift_mx", "jitter", "vel", "pen"
    );
    for c in &CAPTURES {
        let motion = read_motion_file(&dir.join(c.file), &MotionReadOptions::default()).unwrap();
        let traj = r.retarget(&motion).unwrap();
        let q = assess(&r, &motion, &traj).unwrap();
        let drift = q.planted_foot_drift.unwrap_or_default();
        println!(
            "{:<26} {:>6} {:>9.4} {:>9.4} {:>9.4} {:>8.1} {:>7} {:>5}",
            c.file,
            q.frames,
            q.hand_foot_error.mean_m,
            drift.mean_m,
            drift.max_m,
            q.joint_jitter_rad_s3,
            q.velocity_violations,
            q.self_penetration_frames
        );
        let mut check = |ok: bool, what: String| {
            if !ok {
                failures.push(format!("{}: {what}", c.file));
            }
        };
        check(
            q.hand_foot_error.mean_m <= c.hand_foot_m,
            format!(
                "hand/foot error {:.4} m > {}",
                q.hand_foot_error.mean_m, c.hand_foot_m
            ),
        );
        check(
            drift.episodes > 0,
            "no planted foot detected in a capture that walks".to_string(),
        );
        check(
            drift.mean_m <= c.drift_m,
            format!("planted-foot drift {:.4} m > {}", drift.mean_m, c.drift_m),
        );
        check(
            q.joint_jitter_rad_s3 <= c.jitter,
            format!("joint jitter {:.1} > {}", q.joint_jitter_rad_s3, c.jitter),
        );
        check(
            q.velocity_violations == 0 && q.range_violations == 0,
            format!(
                "{} velocity and {} range violations",
                q.velocity_violations, q.range_violations
            ),
        );
        check(
            q.self_penetration_frames <= c.penetrating,
            format!(
                "{} self-penetrating frames > {}",
                q.self_penetration_frames, c.penetrating
            ),
        );
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The whole-clip smoothing has no lag and adds little error; the streaming filter's lag is
/// measured and bounded (the daemon's robot gets it).
#[test]
fn smoothing_lag_is_measured_and_bounded_on_a_real_capture() {
    // 40 s of the capture keep the three solves quick in a debug build.
    let motion = lafan_capture(1200);
    let r = Retargeter::from_preset_file(g1_preset(), RetargetMode::FullBody).unwrap();
    let s = assess_smoothing(&r, &motion).unwrap();
    println!("{s:#?}");
    assert!(
        s.whole_clip.lag_ms.abs() <= 10.0,
        "whole-clip lag {} ms",
        s.whole_clip.lag_ms
    );
    assert!(
        s.whole_clip.added_error_m <= 0.01,
        "whole-clip smoothing adds {} m",
        s.whole_clip.added_error_m
    );
    assert!(
        s.whole_clip.joint_jitter_rad_s3 < 0.5 * s.unsmoothed_joint_jitter_rad_s3,
        "whole-clip smoothing leaves jitter {} of {}",
        s.whole_clip.joint_jitter_rad_s3,
        s.unsmoothed_joint_jitter_rad_s3
    );
    // The one-euro filter at 1.5 Hz lags by ~80 ms here: a bound, so a slower filter shows.
    assert!(
        s.streaming.lag_ms > 0.0 && s.streaming.lag_ms <= 120.0,
        "streaming lag {} ms",
        s.streaming.lag_ms
    );
}

/// Streaming (the daemon's path, frame by frame, the causal filter): the planted feet are held
/// there too, and the trajectory's targets say which frames were planted.
#[test]
fn streaming_holds_planted_feet_too() {
    let motion = lafan_capture(900);
    let mut r = Retargeter::from_preset_file(g1_preset(), RetargetMode::FullBody).unwrap();
    let traj = r.retarget_streaming(&motion).unwrap();
    assert_eq!(traj.targets.len(), motion.len());
    let q = assess(&r, &motion, &traj).unwrap();
    let drift = q.planted_foot_drift.unwrap();
    println!("streaming: {q:#?}");
    assert!(drift.episodes >= 10, "{drift:?}");
    assert!(
        drift.mean_m <= 0.02,
        "streaming planted-foot drift {drift:?}"
    );
    assert_eq!(q.velocity_violations + q.range_violations, 0);
    // Upper-body mode has no feet to plant.
    let mut r = Retargeter::from_preset_file(g1_preset(), RetargetMode::UpperBody).unwrap();
    let traj = r.retarget_streaming(&motion).unwrap();
    assert!(traj.targets.iter().all(|t| t.planted.iter().all(|p| !p)));
    assert!(
        assess(&r, &motion, &traj)
            .unwrap()
            .planted_foot_drift
            .is_none()
    );
}
