//! Parity of the 262-d two-person features with a reference computation in numpy
//! (`scripts/reference/intergen_features.py`, InterGen's quaternion formulation) on the same
//! raw Z-up files. Needs the project venv (`scripts/setup-python.sh`); fails, never skips,
//! without it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use glam::{Quat, Vec3};
use symoflow_motion::features::{FEATURE_DIM, encode_pair};
use symoflow_motion::npy::read_npy;
use symoflow_motion::testing::random_motion;
use symoflow_motion::{Canonicalisation, InterHumanDir, InteractionClip};

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn venv_python() -> PathBuf {
    let venv = std::env::var_os("SYMOFLOW_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv"));
    let py = venv.join("bin/python");
    assert!(
        py.exists(),
        "{} is missing: run scripts/setup-python.sh first",
        py.display()
    );
    py
}

#[test]
fn features_match_the_numpy_reference_on_raw_files() {
    let py = venv_python();
    let dir = tempfile::tempdir().unwrap();
    let ds = InterHumanDir::new(dir.path());
    // Cases: arbitrary headings, and person 1 facing exactly -z (InterGen's NaN case).
    let mut clips = Vec::new();
    for seed in 0..6u64 {
        let a = random_motion(seed, 20 + seed as usize);
        let b = random_motion(seed + 1000, 20 + seed as usize);
        clips.push(InteractionClip::new(format!("c{seed}"), [a, b], vec!["x".into()]).unwrap());
    }
    let a = random_motion(77, 15);
    let c = Canonicalisation::of_person(&a);
    let a = c.apply_motion(&a).transformed(
        Quat::from_rotation_y(std::f32::consts::PI),
        Vec3::new(0.4, 0.0, -1.0),
    );
    clips.push(
        InteractionClip::new("minus_z", [a, random_motion(78, 15)], vec!["x".into()]).unwrap(),
    );

    for clip in &clips {
        ds.write_clip(clip).unwrap();
        // What the Rust side sees is what it reads back from the raw Z-up files.
        let read = ds.read_clip(&clip.id).unwrap();
        let ours = encode_pair(&read).unwrap();
        let prefix = dir.path().join(format!("ref_{}", clip.id));
        let status = Command::new(&py)
            .arg(repo_root().join("scripts/reference/intergen_features.py"))
            .arg(ds.person_path(1, &clip.id))
            .arg(ds.person_path(2, &clip.id))
            .arg(&prefix)
            .status()
            .unwrap();
        assert!(status.success(), "reference script failed on {}", clip.id);
        for (person, feats) in [(1, &ours.person1), (2, &ours.person2)] {
            let r = read_npy(&PathBuf::from(format!("{}_{person}.npy", prefix.display()))).unwrap();
            assert_eq!((r.rows, r.cols), (feats.len(), FEATURE_DIM));
            let mut worst = (0.0f32, 0, 0);
            for (t, f) in feats.iter().enumerate() {
                for k in 0..FEATURE_DIM {
                    let d = (f[k] - r.row(t)[k]).abs();
                    if d > worst.0 {
                        worst = (d, t, k);
                    }
                }
            }
            assert!(
                worst.0 < 2e-5,
                "clip {} person {person}: column {} frame {} differs by {}",
                clip.id,
                worst.2,
                worst.1,
                worst.0
            );
        }
    }
}
