//! Retargeting SMPL-22 motions onto the shipped robots: limits hold, the heading of the human
//! does not matter, the presets parse, bad input is an error.
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};
use symoflow_motion::synth::generate_clip;
use symoflow_motion::testing::random_motion;
use symoflow_retarget::{RetargetMode, RetargetPreset, Retargeter, RobotModel};

fn preset_path(robot: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../robots")
        .join(robot)
        .join("retarget.toml")
}

const ROBOTS: [&str; 2] = ["op3", "g1"];

#[test]
fn shipped_presets_parse_and_match_their_models() {
    for robot in ROBOTS {
        let preset = RetargetPreset::from_file(preset_path(robot)).unwrap();
        assert_eq!(preset.robot, robot);
        let model = RobotModel::from_file(preset.mjcf_path()).unwrap();
        preset.validate_against(&model).unwrap();
        // Every actuated joint of the robot has a posture reference or defaults to 0 inside
        // its range, so the rest pose is valid.
        let r = Retargeter::new(model, preset, RetargetMode::FullBody).unwrap();
        for (_, j) in r.model().scalar_joints() {
            let (lo, hi) = j.range.unwrap();
            let v = r.rest_qpos()[j.qpos_adr];
            assert!(
                lo <= v && v <= hi,
                "{robot} {}: rest {v} outside [{lo}, {hi}]",
                j.name
            );
        }
    }
}

#[test]
fn motions_retarget_within_joint_and_velocity_limits() {
    for robot in ROBOTS {
        for mode in [RetargetMode::FullBody, RetargetMode::UpperBody] {
            let mut r = Retargeter::from_preset_file(preset_path(robot), mode).unwrap();
            for seed in [1, 2] {
                let motion = random_motion(seed, 45);
                let traj = r.retarget(&motion).unwrap();
                assert_eq!(traj.qpos.len(), motion.len());
                assert!(traj.qpos.iter().flatten().all(|v| v.is_finite()));
                let report = r.check_limits(&traj);
                println!("{robot} {mode:?} seed {seed}: {report:?}");
                assert_eq!(report.range_violations, 0, "{robot} {mode:?}");
                assert_eq!(report.velocity_violations, 0, "{robot} {mode:?}");
                if mode == RetargetMode::UpperBody {
                    // Legs hold the posture reference.
                    let upper = &r.preset().modes.upper_body_joints;
                    for (_, j) in r
                        .model()
                        .scalar_joints()
                        .filter(|(_, j)| !upper.contains(&j.name))
                    {
                        let rest = r.rest_qpos()[j.qpos_adr];
                        assert!(
                            traj.qpos.iter().all(|q| q[j.qpos_adr] == rest),
                            "{}",
                            j.name
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn plausible_motions_are_tracked_closely() {
    // Synthetic two-person interactions (handshakes, hugs, pushes, ...): human-like poses, unlike
    // random_motion's, so the robots can follow them.
    // Mean error of the tracked frames as a fraction of the robot's base height (measured on
    // these clips, which the presets' offsets were not fitted on: op3 about 3-4%, g1 about 1.5%).
    for (robot, bound) in [("op3", 0.08), ("g1", 0.05)] {
        let mut r =
            Retargeter::from_preset_file(preset_path(robot), RetargetMode::FullBody).unwrap();
        let size = r.preset().scale.robot_base_height_m;
        let mut worst = 0.0f64;
        for index in 0..3 {
            let clip = generate_clip(11, index).clip;
            let motion = clip.persons[0].slice(0, 60.min(clip.len())).unwrap();
            let traj = r.retarget(&motion).unwrap();
            assert_eq!(r.check_limits(&traj).range_violations, 0);
            let mut sum = 0.0;
            let mut n = 0;
            for (targets, q) in traj.targets.iter().zip(&traj.qpos).skip(10) {
                for (_, e) in r.tracking_errors(targets, q).unwrap() {
                    sum += e;
                    n += 1;
                }
            }
            let mean = sum / f64::from(n);
            println!(
                "{robot} clip {index}: mean tracking error {mean:.4} m ({:.1}% of base height)",
                100.0 * mean / size
            );
            worst = worst.max(mean / size);
        }
        assert!(
            worst < bound,
            "{robot}: mean tracking error {:.1}% of the base height",
            100.0 * worst
        );
    }
}

#[test]
fn the_humans_heading_and_place_do_not_change_the_robot_joints() {
    for robot in ROBOTS {
        let mut r =
            Retargeter::from_preset_file(preset_path(robot), RetargetMode::FullBody).unwrap();
        let motion = random_motion(3, 20);
        let turned = motion.transformed(
            Quat::from_rotation_y(std::f32::consts::PI),
            Vec3::new(3.0, 0.0, -1.0),
        );
        let a = r.retarget(&motion).unwrap();
        let b = r.retarget(&turned).unwrap();
        let mut max = 0.0f64;
        for i in 0..a.qpos.len() {
            let (qa, qb) = (a.joint_positions(i).unwrap(), b.joint_positions(i).unwrap());
            for (x, y) in qa.iter().zip(&qb) {
                max = max.max((x - y).abs());
            }
        }
        println!("{robot}: max joint difference after a half turn {max:.2e} rad");
        assert!(max < 1e-3, "{robot}: {max}");
    }
}

#[test]
fn bad_human_input_is_an_error() {
    let mut r = Retargeter::from_preset_file(preset_path("op3"), RetargetMode::FullBody).unwrap();
    let motion = random_motion(4, 2);
    let mut frame = motion.frames()[0];
    r.retarget(&motion).unwrap();
    frame.positions[5].x = f32::NAN;
    assert!(r.step(&frame, 1.0 / 30.0).is_err());
    assert!(r.step(&motion.frames()[1], 0.0).is_err());
}

#[test]
fn a_broken_preset_names_the_key() {
    let dir = std::env::temp_dir().join(format!("symoflow-preset-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(preset_path("op3")).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, text.replace("weight = 0.001", "weight = -1.0")).unwrap();
    let err = RetargetPreset::from_file(&bad).unwrap_err().to_string();
    assert!(
        err.contains("posture.weight") && err.contains("bad.toml"),
        "{err}"
    );
    std::fs::write(&bad, format!("{text}\nsurprise = 1\n")).unwrap();
    let err = RetargetPreset::from_file(&bad).unwrap_err().to_string();
    assert!(err.contains("surprise"), "{err}");
    // The contact and smoothing keys: a bad value names its key, NaN included.
    for (section, key, value) in [
        ("contact", "weight", "0.0"),
        ("contact", "height_m", "nan"),
        ("contact", "release_s", "-0.1"),
        ("filter", "zero_phase_hz", "-3.0"),
        ("filter", "bandwidth_hz", "0.0"),
        ("ik", "smoothing_s", "inf"),
    ] {
        // A key the preset sets already (once) is replaced, not repeated.
        let prefix = format!("{key} = ");
        let base: String = if text.matches(&prefix).count() == 1 {
            text.lines()
                .filter(|l| !l.starts_with(&prefix))
                .map(|l| format!("{l}\n"))
                .collect()
        } else {
            text.clone()
        };
        let edited = if base.contains(&format!("[{section}]")) {
            base.replace(
                &format!("[{section}]"),
                &format!("[{section}]\n{key} = {value}"),
            )
        } else {
            format!("{base}\n[{section}]\n{key} = {value}\n")
        };
        std::fs::write(&bad, edited).unwrap();
        let err = RetargetPreset::from_file(&bad).unwrap_err().to_string();
        assert!(
            err.contains(&format!("{section}.{key}")),
            "{section}.{key} = {value}: {err}"
        );
    }
    std::fs::write(
        &bad,
        text.replace("[filter]", "[filter]\nkind = \"kalman\""),
    )
    .unwrap();
    let err = RetargetPreset::from_file(&bad).unwrap_err().to_string();
    assert!(err.contains("kalman"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
