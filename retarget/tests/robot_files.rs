//! The shipped robot folders agree with themselves: every driver preset maps each actuated joint
//! of its MJCF exactly once, with unique bus ids.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use symoflow_retarget::RobotModel;

fn robot_dir(robot: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../robots")
        .join(robot)
}

fn joints_of(model: &RobotModel) -> BTreeSet<String> {
    model.scalar_joints().map(|(_, j)| j.name.clone()).collect()
}

fn read_toml(path: &Path) -> toml::Table {
    std::fs::read_to_string(path)
        .unwrap()
        .parse::<toml::Table>()
        .unwrap()
}

#[test]
fn driver_presets_map_every_joint_once() {
    for (robot, mjcf, list, expected_dof) in [
        ("op3", "op3.xml", "servo", 20),
        ("g1", "g1.xml", "motor", 29),
    ] {
        let dir = robot_dir(robot);
        let model = RobotModel::from_file(dir.join(mjcf)).unwrap();
        let joints = joints_of(&model);
        assert_eq!(joints.len(), expected_dof, "{robot}");
        let driver = read_toml(&dir.join("driver.toml"));
        assert_eq!(driver["robot"].as_str(), Some(robot));
        let entries = driver[list].as_array().unwrap();
        let mapped: Vec<String> = entries
            .iter()
            .map(|e| e["joint"].as_str().unwrap().to_string())
            .collect();
        assert_eq!(mapped.len(), joints.len(), "{robot}: one entry per joint");
        assert_eq!(
            mapped.iter().cloned().collect::<BTreeSet<_>>(),
            joints,
            "{robot}"
        );
        let mut ids = BTreeSet::new();
        for e in entries {
            let bus = e
                .get("bus")
                .and_then(|b| b.as_str())
                .unwrap_or("dxl")
                .to_string();
            let id = e["id"].as_integer().unwrap();
            assert!(
                ids.insert((bus.clone(), id)),
                "{robot}: id {id} twice on {bus}"
            );
            let dir = e["direction"].as_integer().unwrap();
            assert!(dir == 1 || dir == -1, "{robot}: direction {dir}");
            if robot == "g1" {
                // The MIT reply carries the motor id in 4 bits.
                assert!((1..=15).contains(&id), "{robot}: id {id}");
                let m = e["model"].as_str().unwrap();
                assert!(driver["models"].as_table().unwrap().contains_key(m), "{m}");
            } else {
                assert!((1..=252).contains(&id), "{robot}: Dynamixel id {id}");
            }
        }
    }
}

#[test]
fn op3_ids_are_the_reference_table() {
    let driver = read_toml(&robot_dir("op3").join("driver.toml"));
    let id_of = |joint: &str| {
        driver["servo"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["joint"].as_str() == Some(joint))
            .map(|e| e["id"].as_integer().unwrap())
    };
    assert_eq!(id_of("r_sho_pitch"), Some(1));
    assert_eq!(id_of("l_ank_roll"), Some(18));
    assert_eq!(id_of("head_pan"), Some(19));
    assert_eq!(id_of("head_tilt"), Some(20));
}
