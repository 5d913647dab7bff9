//! End-to-end: `symoflow data ...` as a user runs it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

use symoflow_motion::testing::random_motion;
use symoflow_motion::{InterHumanDir, InteractionClip};
use symoflow_tests::symoflow_bin;

fn symoflow(args: &[&str]) -> std::process::Output {
    Command::new(symoflow_bin())
        .args(args)
        .output()
        .expect("the symoflow binary runs (build it with cargo build -p symoflow-daemon)")
}

#[test]
fn inspect_dataset_reports_clips_and_names_the_broken_file() {
    let dir = tempfile::tempdir().unwrap();
    let ds = InterHumanDir::new(dir.path());
    let ids: Vec<String> = (0..4).map(|i| format!("{i}")).collect();
    for (i, id) in ids.iter().enumerate() {
        let len = 10 + i;
        let clip = InteractionClip::new(
            id.clone(),
            [
                random_motion(i as u64, len),
                random_motion(100 + i as u64, len),
            ],
            vec![format!("caption {i}")],
        )
        .unwrap();
        ds.write_clip(&clip).unwrap();
    }
    ds.write_splits(&ids[..2], &ids[2..3], &ids[3..]).unwrap();
    // Break clip 3: truncate person 2.
    let p = ds.person_path(2, "3");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();

    let out = symoflow(&["data", "inspect", "--json", dir.path().to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["clips"], 4);
    assert_eq!(v["clips_read"], 3);
    assert_eq!(v["splits"]["train"], 2);
    assert_eq!(v["frames_min"], 10);
    assert_eq!(v["frames_max"], 12);
    let failures = v["failures"].as_array().unwrap();
    assert_eq!(failures.len(), 1);
    assert_eq!(failures[0]["id"], "3");
    let err = failures[0]["error"].as_str().unwrap();
    assert!(
        err.contains("person2/3.npy") && err.contains("truncated"),
        "{err}"
    );
    let ex = &v["examples"][0];
    assert_eq!(ex["persons"].as_array().unwrap().len(), 2);
    assert_eq!(ex["captions"][0], "caption 0");
    assert!(
        ex["persons"][0]["max_bone_length_deviation_m"]
            .as_f64()
            .unwrap()
            < 1e-4
    );

    // Text output names the same facts.
    let out = symoflow(&["data", "inspect", dir.path().to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("4 clips (3 read)") && text.contains("1 clips failed"),
        "{text}"
    );
}

#[test]
fn inspect_bad_paths_fail_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = symoflow(&[
        "data",
        "inspect",
        dir.path().join("nope.npy").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no such file"));
    let out = symoflow(&["data", "inspect", dir.path().to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("InterHuman layout"));
    let f = dir.path().join("x.npy");
    std::fs::write(&f, b"not numpy").unwrap();
    let out = symoflow(&["data", "inspect", f.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("x.npy") && err.contains("NUMPY"), "{err}");
}

fn fixture(rel: &str) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap();
    root.join("motion/tests/data")
        .join(rel)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn inspect_bvh_shows_source_joints_preset_and_mapping() {
    let out = symoflow(&["data", "inspect", "--json", &fixture("bvh/cmu_bvh_zyx.bvh")]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let facts = v["source"].as_array().unwrap();
    let fact = |name: &str| {
        facts.iter().find(|f| f["name"] == name).unwrap()["value"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert!(fact("mapping onto SMPL-22").contains("left_wrist      <- LeftHand"));
    assert!(fact("source joints").starts_with("27 "));
    let p = &v["persons"][0];
    assert_eq!(p["joints"], 22);
    assert_eq!(p["frames"], 3);
    assert!(p["max_bone_length_deviation_m"].as_f64().unwrap() < 1e-4);
}

#[test]
fn inspect_deepmimic_clip() {
    let out = symoflow(&["data", "inspect", "--json", &fixture("deepmimic/step.txt")]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p = &v["persons"][0];
    assert_eq!(p["joints"], 22);
    let head = p["head_height_m"].as_f64().unwrap();
    assert!((1.2..1.8).contains(&head), "head height {head}");
}

#[test]
fn synth_writes_a_deterministic_valid_dataset_that_inspect_reads() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    for d in [&a, &b] {
        let out = symoflow(&[
            "data",
            "synth",
            "--out",
            d.path().to_str().unwrap(),
            "--clips",
            "26",
            "--seed",
            "5",
            "--check",
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["clips"], 26);
        assert_eq!(v["invalid"].as_array().unwrap().len(), 0);
        assert_eq!(v["per_class"].as_object().unwrap().len(), 12);
    }
    // Same seed, same bytes.
    let ds = InterHumanDir::new(a.path());
    for id in ds.all_ids().unwrap() {
        for person in [1, 2] {
            let pa = std::fs::read(ds.person_path(person, &id)).unwrap();
            let pb = std::fs::read(InterHumanDir::new(b.path()).person_path(person, &id)).unwrap();
            assert!(pa == pb, "clip {id} person {person} differs between runs");
        }
    }
    let meta = |d: &tempfile::TempDir| std::fs::read(d.path().join("synth_meta.json")).unwrap();
    assert!(
        meta(&a) == meta(&b),
        "synth_meta.json differs between output folders"
    );
    let out = symoflow(&["data", "inspect", "--json", a.path().to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["clips_read"], 26);
    assert_eq!(v["failures"].as_array().unwrap().len(), 0);
    let splits = &v["splits"];
    assert_eq!(
        splits["train"].as_u64().unwrap()
            + splits["val"].as_u64().unwrap()
            + splits["test"].as_u64().unwrap(),
        26
    );

    let out = symoflow(&[
        "data",
        "synth",
        "--out",
        a.path().to_str().unwrap(),
        "--clips",
        "0",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("0 clips"));
}
