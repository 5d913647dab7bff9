//! Cross-check of the self-collision model against MuJoCo on the project's robots: the geom pairs
//! the IK keeps apart are exactly those MuJoCo's filters let collide (contype / conaffinity,
//! welds, the parent filter, `<contact><exclude>`), on the fixed- and free-base models, and the
//! signed distances agree with `mj_geomDistance` on random joint vectors (exactly for capsules,
//! spheres and boxes against them; for box-box pairs the Rust distance, a row of capsules inside
//! the smaller box, is never below MuJoCo's and at most (sqrt(3) - 1) times that box's smallest
//! half-size above).
//!
//! Needs the venv of `scripts/setup-python.sh` (`${SYMOFLOW_VENV:-.venv}`); without it the test
//! fails with that instruction (it never skips).
#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use symoflow_motion::rng::Rng;
use symoflow_retarget::{GeomType, RobotModel, SelfCollision};

const SAMPLES_PER_ROBOT: usize = 300;
/// Separated exact pairs: Rust vs MuJoCo (m); the golden-section search of capsule-box pairs
/// is good to about 1e-5 m on these links.
const EXACT_TOLERANCE_M: f64 = 1e-4;
/// Box-box pairs: how much farther the capsules inside the smaller box may be than the box: at
/// a corner (sqrt(3) - 1) r, r its smallest half-size (g1 hands: r = 0.02, 0.0146 m; measured
/// 0.0146).
const BOX_BOX_EXCESS_M: f64 = 0.016;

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

fn mujoco(cases: &[(PathBuf, Vec<Vec<f64>>)]) -> Vec<serde_json::Value> {
    let dir = std::env::temp_dir().join(format!("symoflow-contacts-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (input, output) = (dir.join("in.json"), dir.join("out.json"));
    let request = serde_json::json!({
        "cases": cases.iter().map(|(m, q)| serde_json::json!({
            "model": m.to_str().unwrap(), "qpos": q,
        })).collect::<Vec<_>>()
    });
    std::fs::write(&input, serde_json::to_string(&request).unwrap()).unwrap();
    let script = repo_root().join("retarget/tests/mujoco_contacts.py");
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
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    v["cases"].as_array().unwrap().clone()
}

fn sorted_pair(a: &str, b: &str) -> (String, String) {
    if a <= b {
        (a.to_string(), b.to_string())
    } else {
        (b.to_string(), a.to_string())
    }
}

fn rust_pairs(model: &RobotModel, sc: &SelfCollision) -> Vec<(String, String)> {
    let g = model.geoms();
    let mut p: Vec<_> = sc
        .pairs()
        .into_iter()
        .map(|(a, b)| sorted_pair(&g[a].name, &g[b].name))
        .collect();
    p.sort();
    p
}

fn mujoco_pairs(case: &serde_json::Value) -> Vec<(String, String)> {
    let mut p: Vec<_> = case["pairs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| sorted_pair(p[0].as_str().unwrap(), p[1].as_str().unwrap()))
        .collect();
    p.sort();
    p
}

fn random_qpos(model: &RobotModel, rng: &mut Rng) -> Vec<f64> {
    let mut q = model.qpos0().to_vec();
    for (_, j) in model.scalar_joints() {
        let (lo, hi) = j.range.unwrap();
        q[j.qpos_adr] = lo + (hi - lo) * f64::from(rng.f32());
    }
    q
}

#[test]
fn self_collision_pairs_and_distances_match_mujoco() {
    let mut cases = Vec::new();
    let mut models = Vec::new();
    for robot in ["op3", "g1"] {
        let dir = repo_root().join("robots").join(robot);
        let fixed = RobotModel::from_file(dir.join(format!("{robot}_fixed.xml"))).unwrap();
        let free = RobotModel::from_file(dir.join(format!("{robot}.xml"))).unwrap();
        let mut rng = Rng::new(7);
        let qpos: Vec<Vec<f64>> = (0..SAMPLES_PER_ROBOT)
            .map(|_| random_qpos(&fixed, &mut rng))
            .collect();
        cases.push((dir.join(format!("{robot}_fixed.xml")), qpos));
        cases.push((dir.join(format!("{robot}.xml")), Vec::new()));
        models.push((robot, fixed, free));
    }
    let results = mujoco(&cases);
    for (k, (robot, fixed, free)) in models.iter().enumerate() {
        let (mj_fixed, mj_free) = (&results[2 * k], &results[2 * k + 1]);
        let all = |m: &RobotModel| vec![true; m.nv()];
        let sc_fixed = SelfCollision::new(fixed, false, &all(fixed));
        let pairs = rust_pairs(fixed, &sc_fixed);
        assert!(!pairs.is_empty());
        assert_eq!(pairs, mujoco_pairs(mj_fixed), "{robot}: fixed-base pairs");
        assert_eq!(
            rust_pairs(free, &SelfCollision::new(free, false, &all(free))),
            mujoco_pairs(mj_free),
            "{robot}: free-base pairs"
        );
        // The free-base model with its base welded to the world is the fixed-base model.
        assert_eq!(
            rust_pairs(free, &SelfCollision::new(free, true, &all(free))),
            pairs,
            "{robot}: free-base model as fixed"
        );
        assert!(sc_fixed.skipped_geoms().is_empty());

        let g = fixed.geoms();
        let kind = |name: &str| g[fixed.geom_id(name).unwrap()].kind;
        let (mut worst_exact, mut worst_box, mut penetrating) = (0.0f64, 0.0f64, 0);
        let mj_distances = mj_fixed["distance"].as_array().unwrap();
        for (q, mj) in cases[2 * k].1.iter().zip(mj_distances) {
            let fk = fixed.forward(q).unwrap();
            let mut rust: BTreeMap<(String, String), f64> = BTreeMap::new();
            for d in sc_fixed.distances(&fk) {
                let key = sorted_pair(&g[d.geoms.0].name, &g[d.geoms.1].name);
                let e = rust.entry(key).or_insert(f64::INFINITY);
                *e = e.min(d.distance);
            }
            for (pair, mj) in pairs.iter().zip(mj.as_array().unwrap()) {
                let (mj, r) = (mj.as_f64().unwrap(), rust[pair]);
                let box_box = kind(&pair.0) == GeomType::Box && kind(&pair.1) == GeomType::Box;
                if box_box {
                    assert!(r >= mj - 1e-6, "{robot} {pair:?}: rust {r} < mujoco {mj}");
                    if mj > 0.0 {
                        worst_box = worst_box.max(r - mj);
                    }
                } else if mj > 0.0 {
                    worst_exact = worst_exact.max((r - mj).abs());
                    assert!(
                        (r - mj).abs() < EXACT_TOLERANCE_M,
                        "{robot} {pair:?} at {q:?}: rust {r} mujoco {mj}"
                    );
                } else {
                    penetrating += 1;
                    assert!(
                        r < 1e-6,
                        "{robot} {pair:?}: mujoco {mj} penetrates, rust {r}"
                    );
                }
            }
        }
        println!(
            "{robot}: {} pairs; separated exact pairs within {worst_exact:.2e} m, box-box at most \
             {worst_box:.4} m farther, {penetrating} penetrating samples agree",
            pairs.len()
        );
        assert!(
            worst_box <= BOX_BOX_EXCESS_M,
            "{robot}: box-box {worst_box}"
        );
    }
}
