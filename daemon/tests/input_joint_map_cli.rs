//! `--joint-map` on the command line: `symoflow data inspect` and `symoflow retarget` read a BVH
//! rig no preset knows once the map names its joint, and a bad map is refused naming the name.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn symoflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_symoflow"))
        .args(args)
        .output()
        .unwrap()
}

/// The LaFAN1 fixture with its left hand renamed to a name no preset recognises.
fn renamed_rig(dir: &Path) -> PathBuf {
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../motion/tests/data/bvh/lafan1_zyx_cm.bvh");
    let text = std::fs::read_to_string(fixture).unwrap();
    let p = dir.join("rig.bvh");
    std::fs::write(&p, text.replace("JOINT LeftHand", "JOINT Poignet_G")).unwrap();
    p
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn inspect_uses_the_joint_map_and_shows_it() {
    let dir = tempfile::tempdir().unwrap();
    let rig = renamed_rig(dir.path());
    let rig = rig.to_str().unwrap();

    let without = symoflow(&["data", "inspect", rig]);
    assert!(!without.status.success());
    let err = stderr(&without);
    assert!(
        err.contains("rig.bvh") && err.contains("left_wrist"),
        "{err}"
    );

    let with = symoflow(&[
        "data",
        "inspect",
        "--json",
        "--joint-map",
        "left_wrist=Poignet_G",
        rig,
    ]);
    assert!(with.status.success(), "{}", stderr(&with));
    let v: serde_json::Value = serde_json::from_slice(&with.stdout).unwrap();
    let mapping = v["source"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["name"] == "mapping onto SMPL-22")
        .unwrap()["value"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        mapping.contains("left_wrist      <- Poignet_G (joint_map)"),
        "{mapping}"
    );
    assert_eq!(v["persons"][0]["joints"], 22);
}

#[test]
fn retarget_takes_the_joint_map_and_bad_maps_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let rig = renamed_rig(dir.path());
    let out = dir.path().join("t.csv");
    let (rig, out) = (rig.to_str().unwrap(), out.to_str().unwrap());
    let base = ["retarget", "--robot", "op3", "--input", rig, "--out", out];

    let ok = symoflow(
        &[
            &base[..],
            &["--joint-map", "left_wrist=Poignet_G", "--json"],
        ]
        .concat(),
    );
    assert!(ok.status.success(), "{}", stderr(&ok));
    assert!(Path::new(out).is_file());

    let bad = symoflow(&[&base[..], &["--joint-map", "left_hand=Poignet_G"]].concat());
    assert!(!bad.status.success());
    let err = stderr(&bad);
    assert!(
        err.contains("\"left_hand\"") && err.contains("left_wrist"),
        "{err}"
    );
    let unknown = symoflow(&[&base[..], &["--joint-map", "left_wrist=NoSuchHand"]].concat());
    assert!(!unknown.status.success());
    assert!(
        stderr(&unknown).contains("NoSuchHand"),
        "{}",
        stderr(&unknown)
    );
}
