//! Self-collision avoidance in the IK: a human pose that drives the robot's hand into its own
//! torso ends with every collision pair at about the margin or more when avoidance is on, and
//! penetrating when it is off; the pairs follow MuJoCo's filters.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::path::{Path, PathBuf};

use glam::Vec3;
use symoflow_motion::Motion;
use symoflow_motion::skeleton::{Joint, NUM_JOINTS, PARENTS, rest_offsets};
use symoflow_retarget::{RetargetMode, RetargetPreset, Retargeter, RobotModel};

fn preset_path(robot: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../robots")
        .join(robot)
        .join("retarget.toml")
}

/// A T-pose human (Y up, +Z forward, +X left) standing on the floor with the right hand pulled
/// into the middle of the chest and the left hand against the left hip, held for `frames`.
fn hands_into_body(frames: usize) -> Motion {
    let offsets = rest_offsets();
    let mut p = [Vec3::ZERO; NUM_JOINTS];
    for j in 1..NUM_JOINTS {
        if let Some(parent) = PARENTS[j] {
            p[j] = p[parent] + offsets[j];
        }
    }
    let lowest = p.iter().map(|v| v.y).fold(f32::INFINITY, f32::min);
    for v in &mut p {
        v.y -= lowest;
    }
    let chest = p[Joint::Spine3.index()];
    p[Joint::RightElbow.index()] = chest + Vec3::new(-0.2, -0.05, 0.2);
    p[Joint::RightWrist.index()] = chest + Vec3::new(0.0, -0.05, 0.0);
    let hip = p[Joint::LeftHip.index()];
    p[Joint::LeftElbow.index()] = p[Joint::LeftShoulder.index()] + Vec3::new(0.05, -0.28, 0.0);
    p[Joint::LeftWrist.index()] = hip + Vec3::new(-0.02, 0.02, 0.0);
    Motion::from_positions(30.0, vec![p; frames]).unwrap()
}

fn retargeter(robot: &str, enabled: bool) -> Retargeter {
    let mut preset = RetargetPreset::from_file(preset_path(robot)).unwrap();
    preset.self_collision.enabled = enabled;
    let model = RobotModel::from_file(preset.mjcf_path()).unwrap();
    Retargeter::new(model, preset, RetargetMode::UpperBody).unwrap()
}

/// The closest pair of a pose: (distance, geom names).
fn closest(r: &Retargeter, q: &[f64]) -> (f64, String) {
    let geoms = r.model().geoms();
    r.self_collision_distances(q)
        .unwrap()
        .into_iter()
        .map(|d| {
            (
                d.distance,
                format!("{}/{}", geoms[d.geoms.0].name, geoms[d.geoms.1].name),
            )
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap()
}

#[test]
fn hands_driven_into_the_body_stay_out_with_avoidance_and_penetrate_without() {
    let motion = hands_into_body(20);
    for robot in ["op3", "g1"] {
        let mut off = retargeter(robot, false);
        let traj = off.retarget(&motion).unwrap();
        let (d_off, pair_off) = closest(&off, traj.qpos.last().unwrap());
        let mut on = retargeter(robot, true);
        let margin = on.preset().self_collision.margin_m;
        let traj = on.retarget(&motion).unwrap();
        let report = on.check_limits(&traj);
        let (d_on, pair_on) = closest(&on, traj.qpos.last().unwrap());
        let worst_on = traj
            .qpos
            .iter()
            .map(|q| closest(&on, q).0)
            .fold(f64::INFINITY, f64::min);
        println!(
            "{robot}: off {d_off:.4} m ({pair_off}), on {d_on:.4} m ({pair_on}), worst frame on \
             {worst_on:.4} m, margin {margin}"
        );
        assert!(
            d_off < -0.005,
            "{robot}: the pose must drive into contact: {d_off}"
        );
        assert!(
            worst_on >= margin - 0.002,
            "{robot}: with avoidance {worst_on} m < margin {margin} m ({pair_on})"
        );
        assert_eq!(report.range_violations + report.velocity_violations, 0);
    }
}

#[test]
fn pairs_follow_mujoco_filters() {
    let model = RobotModel::from_file(
        RetargetPreset::from_file(preset_path("g1"))
            .unwrap()
            .mjcf_path(),
    )
    .unwrap();
    let mut preset = RetargetPreset::from_file(preset_path("g1")).unwrap();
    preset.self_collision.full_body = true;
    let r = Retargeter::new(model, preset, RetargetMode::FullBody).unwrap();
    let geoms = r.model().geoms();
    let name = |g: usize| geoms[g].name.as_str();
    let pairs: Vec<(String, String)> = r
        .self_collision()
        .unwrap()
        .pairs()
        .into_iter()
        .map(|(a, b)| {
            let (a, b) = if name(a) < name(b) { (a, b) } else { (b, a) };
            (name(a).to_string(), name(b).to_string())
        })
        .collect();
    let has = |a: &str, b: &str| {
        pairs
            .iter()
            .any(|(x, y)| (x == a && y == b) || (x == b && y == a))
    };
    // Hands and forearms against the torso and each other: kept apart.
    assert!(has("left_hand", "torso"));
    assert!(has("left_forearm", "torso"));
    assert!(has("left_hand", "right_hand"));
    assert!(has("left_thigh", "right_thigh"));
    // <contact><exclude>: torso / shoulder roll link (the upper arm's body), pelvis / torso.
    assert!(!has("left_upper_arm", "torso"));
    assert!(!has("pelvis", "torso"));
    // Upper arm / forearm: excluded by the MJCF (shoulder roll link / elbow link).
    assert!(!has("left_forearm", "left_upper_arm"));
    // Visual geoms (contype = conaffinity = 0) never appear.
    assert!(pairs.iter().all(|(a, b)| !a.is_empty() && !b.is_empty()));
    assert!(r.self_collision().unwrap().skipped_geoms().is_empty());
}

#[test]
fn the_preset_turns_avoidance_off_and_rejects_bad_margins() {
    // The shipped preset without its [self_collision] table (the last one in the file).
    let text = std::fs::read_to_string(preset_path("op3")).unwrap();
    let text = text.split("[self_collision]").next().unwrap().to_string();
    let dir = std::env::temp_dir().join(format!("symoflow-self-collision-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |extra: &str| {
        let p = dir.join("retarget.toml");
        std::fs::write(&p, format!("{text}\n[self_collision]\n{extra}\n")).unwrap();
        p
    };
    let p = write("enabled = false");
    let preset = RetargetPreset::from_file(&p).unwrap();
    assert!(!preset.self_collision.enabled);
    // Without the table: on in upper-body mode, off in full-body mode.
    std::fs::write(&p, &text).unwrap();
    let preset = RetargetPreset::from_file(&p).unwrap();
    assert!(preset.self_collision.enabled && !preset.self_collision.full_body);
    let model = RobotModel::from_file(preset_path("op3").with_file_name("op3.xml")).unwrap();
    let full = Retargeter::new(model.clone(), preset.clone(), RetargetMode::FullBody).unwrap();
    assert!(full.self_collision().is_none());
    let upper = Retargeter::new(model, preset, RetargetMode::UpperBody).unwrap();
    assert!(!upper.self_collision().unwrap().pairs().is_empty());
    for (bad, key) in [
        ("margin_m = -0.01", "self_collision.margin_m"),
        ("margin_m = 0.5", "self_collision.margin_m"),
        ("influence_m = nan", "self_collision.influence_m"),
        ("margin = 0.01", "margin"),
    ] {
        let err = RetargetPreset::from_file(write(bad))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{bad}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
