//! Cross-check of the Rust forward kinematics against MuJoCo's own (`mj_kinematics`) on the
//! project's robots and on a fixture that uses every supported MJCF feature.
//!
//! Needs the venv of `scripts/setup-python.sh` (`${SYMOFLOW_VENV:-.venv}`); without it the test
//! fails with that instruction (it never skips).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::{DQuat, DVec3};
use symoflow_motion::rng::Rng;
use symoflow_retarget::{JointKind, RobotModel};

const SAMPLES_PER_ROBOT: usize = 1000;
const TOLERANCE_M: f64 = 1e-6;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn venv_python() -> PathBuf {
    let python = symoflow_motion::testing::venv_python();
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh to create the Python venv (mujoco) that this \
         test compares against",
        python.display()
    );
    python
}

fn uniform(rng: &mut Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// A random joint vector: hinge and slide within their range (or +-pi / +-0.5 m when
/// unlimited), random unit quaternions, free joints anywhere in a 2 m box.
fn random_qpos(model: &RobotModel, rng: &mut Rng) -> Vec<f64> {
    let mut q = model.qpos0().to_vec();
    for j in model.joints() {
        let a = j.qpos_adr;
        match j.kind {
            JointKind::Hinge | JointKind::Slide => {
                let default = if j.kind == JointKind::Hinge {
                    std::f64::consts::PI
                } else {
                    0.5
                };
                let (lo, hi) = j.range.unwrap_or((-default, default));
                q[a] = lo + (hi - lo) * uniform(rng);
            }
            JointKind::Ball | JointKind::Free => {
                let off = if j.kind == JointKind::Free {
                    for k in 0..3 {
                        q[a + k] = 2.0 * uniform(rng) - 1.0;
                    }
                    3
                } else {
                    0
                };
                let v = DVec3::new(uniform(rng), uniform(rng), uniform(rng)) * 2.0 - 1.0;
                let r = DQuat::from_scaled_axis(v * 3.0);
                q[a + off..a + off + 4].copy_from_slice(&[r.w, r.x, r.y, r.z]);
            }
        }
    }
    q
}

struct Case {
    model_path: PathBuf,
    model: RobotModel,
    qpos: Vec<Vec<f64>>,
}

fn run_mujoco(cases: &[Case]) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("symoflow-fk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("in.json");
    let output = dir.join("out.json");
    let request = serde_json::json!({
        "cases": cases.iter().map(|c| serde_json::json!({
            "model": c.model_path.to_str().unwrap(),
            "qpos": c.qpos,
        })).collect::<Vec<_>>()
    });
    std::fs::write(&input, serde_json::to_string(&request).unwrap()).unwrap();
    let script = repo_root().join("retarget/tests/mujoco_fk.py");
    // MuJoCo writes MUJOCO_LOG.TXT into its working directory: keep it out of the tree.
    let out = Command::new(venv_python())
        .current_dir(&dir)
        .arg(&script)
        .arg(&input)
        .arg(&output)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} failed: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&output).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    serde_json::from_str(&text).unwrap()
}

fn v3(v: &serde_json::Value) -> DVec3 {
    DVec3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn case(rel: &str, n: usize, seed: u64) -> Case {
    let model_path = repo_root().join(rel);
    let model = RobotModel::from_file(&model_path).unwrap();
    let mut rng = Rng::new(seed);
    let mut qpos = vec![model.qpos0().to_vec()];
    qpos.extend((1..n).map(|_| random_qpos(&model, &mut rng)));
    Case {
        model_path,
        model,
        qpos,
    }
}

/// Compares every body and site of every sample; returns (max position error, max rotation
/// error in rad).
fn compare(c: &Case, mj: &serde_json::Value) -> (f64, f64) {
    let name = c.model_path.display();
    assert_eq!(
        mj["nq"].as_u64().unwrap() as usize,
        c.model.nq(),
        "{name}: nq"
    );
    assert_eq!(
        mj["nv"].as_u64().unwrap() as usize,
        c.model.nv(),
        "{name}: nv"
    );
    let bodies: Vec<&str> = mj["bodies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let ours: Vec<&str> = c.model.bodies().iter().map(|b| b.name.as_str()).collect();
    assert_eq!(bodies, ours, "{name}: body order");
    let joints: Vec<&str> = mj["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let ours: Vec<&str> = c.model.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(joints, ours, "{name}: joint order");
    let qpos0: Vec<f64> = mj["qpos0"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in qpos0.iter().zip(c.model.qpos0()) {
        assert!(
            (a - b).abs() < 1e-9,
            "{name}: qpos0 {qpos0:?} vs {:?}",
            c.model.qpos0()
        );
    }
    let (mut max_pos, mut max_rot) = (0.0f64, 0.0f64);
    for (k, q) in c.qpos.iter().enumerate() {
        let fk = c.model.forward(q).unwrap();
        for (b, pose) in fk.bodies().iter().enumerate() {
            let p = v3(&mj["body_pos"][k][b]);
            let w = &mj["body_quat"][k][b];
            let r = DQuat::from_xyzw(
                w[1].as_f64().unwrap(),
                w[2].as_f64().unwrap(),
                w[3].as_f64().unwrap(),
                w[0].as_f64().unwrap(),
            );
            max_pos = max_pos.max((pose.pos - p).length());
            // asin of the vector part: precise near zero, where acos (angle_between) is not.
            let d = pose.rot.inverse() * r;
            max_rot = max_rot.max(2.0 * d.xyz().length().min(1.0).asin());
        }
        for (s, pose) in fk.sites().iter().enumerate() {
            max_pos = max_pos.max((pose.pos - v3(&mj["site_pos"][k][s])).length());
        }
    }
    // Site Jacobians at the first sample (qpos0) against mj_jacSite.
    let fk = c.model.forward(&c.qpos[0]).unwrap();
    for s in 0..c.model.sites().len() {
        let jac = c.model.jacobian_site(&fk, s).unwrap();
        for row in 0..3 {
            for col in 0..c.model.nv() {
                let theirs = mj["jac_site_pos"][s][row][col].as_f64().unwrap();
                let ours = jac.pos[row * c.model.nv() + col];
                assert!(
                    (theirs - ours).abs() < 1e-9,
                    "{name}: site {s} jacobian[{row}][{col}] = {ours}, MuJoCo {theirs}"
                );
            }
        }
    }
    (max_pos, max_rot)
}

#[test]
fn forward_kinematics_matches_mujoco() {
    let cases = vec![
        case("robots/op3/op3.xml", SAMPLES_PER_ROBOT, 1),
        case("robots/g1/g1.xml", SAMPLES_PER_ROBOT, 2),
        case("robots/op3/op3_fixed.xml", 50, 3),
        case("robots/g1/scene_fixed.xml", 50, 4),
        case("retarget/tests/fixtures/features.xml", 200, 5),
    ];
    let mj = run_mujoco(&cases);
    for (i, c) in cases.iter().enumerate() {
        let (pos, rot) = compare(c, &mj["cases"][i]);
        println!(
            "{}: {} samples, max body/site position error {pos:.3e} m, max body rotation error \
             {rot:.3e} rad",
            c.model_path.display(),
            c.qpos.len()
        );
        assert!(
            pos <= TOLERANCE_M,
            "{}: max position error {pos:e} m",
            c.model_path.display()
        );
        assert!(
            rot <= 1e-6,
            "{}: max rotation error {rot:e} rad",
            c.model_path.display()
        );
    }
}

#[test]
fn robot_models_load_in_mujoco_without_rest_self_collision() {
    let script = repo_root().join("robots/check_models.py");
    let out = Command::new(venv_python())
        .current_dir(std::env::temp_dir())
        .arg(&script)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}:\n{stdout}{}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    // op3 and g1, four files each.
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("ok ")).count(),
        8,
        "{stdout}"
    );
}
