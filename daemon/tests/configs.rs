//! Every shipped daemon config and every robot's files load; bad keys and values are named.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use symoflow_daemon::config::{DaemonConfig, DriverSection};
use symoflow_daemon::paths;
use symoflow_daemon::robot::RobotFiles;

fn shipped_configs() -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(paths::configs_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_shipped_config_parses_validates_and_its_robot_loads() {
    let configs = shipped_configs();
    let names: Vec<String> = configs
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "op3-mock.toml",
        "g1-mock.toml",
        "op3-dynamixel.toml",
        "g1-zenoh.toml",
        "g1-socketcan.toml",
        "g1-slcan.toml",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing: {names:?}");
    }
    let mut mocks = std::collections::BTreeSet::new();
    for path in &configs {
        let c = DaemonConfig::from_file(path).unwrap_or_else(|e| panic!("{e}"));
        let files = RobotFiles::load(&paths::robots_dir(), &c.robot.name)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!files.joint_names().is_empty());
        if let Some(f) = &c.partner.file {
            assert!(
                c.resolve(f).is_file(),
                "{}: {}",
                path.display(),
                f.display()
            );
        }
        if matches!(c.driver, DriverSection::Mock { .. }) {
            mocks.insert(c.robot.name.clone());
        }
    }
    assert_eq!(
        mocks.into_iter().collect::<Vec<_>>(),
        vec!["g1".to_string(), "op3".to_string()],
        "a mock-hardware config per robot"
    );
}

#[test]
fn every_robot_folder_loads_through_one_type() {
    let dir = paths::robots_dir();
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if !p.join("retarget.toml").is_file() {
            continue;
        }
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        let f = RobotFiles::load(&dir, &name).unwrap_or_else(|e| panic!("{name}: {e}"));
        // Every driver joint has an MJCF range.
        let ranges = f.joint_ranges();
        for j in f.joint_names() {
            assert!(ranges.contains_key(&j), "{name}: {j}");
        }
        n += 1;
    }
    assert!(n >= 2, "robots found: {n}");
    let err = RobotFiles::load(&dir, "nao").unwrap_err().to_string();
    assert!(
        err.contains("nao") && err.contains("g1") && err.contains("op3"),
        "{err}"
    );
}

fn load_text(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, text).unwrap();
    DaemonConfig::from_file(&p).unwrap_err().to_string()
}

#[test]
fn bad_files_name_the_key() {
    let good = std::fs::read_to_string(paths::configs_dir().join("op3-mock.toml")).unwrap();
    let e = load_text(&good.replace("rate_hz = 100", "rate_hz = 5"));
    assert!(
        e.contains("bad.toml") && e.contains("control.rate_hz") && e.contains("50..=500"),
        "{e}"
    );
    let e = load_text(&good.replace("rate_hz = 100", "rate_hz = 100\nspeed = 3"));
    assert!(e.contains("bad.toml") && e.contains("speed"), "{e}");
    let e = load_text(&good.replace("kind = \"mock\"", "kind = \"mock\"\nport = \"/dev/x\""));
    assert!(e.contains("port"), "{e}");
    let e = load_text(&good.replace("yaw_rad = 3.14159", "yaw_rad = inf"));
    assert!(e.contains("partner.yaw_rad"), "{e}");
    assert!(good.contains("\n[model]\n"));
    let e = load_text(&good.replace("\n[model]\n", "\n[model]\ninference = \"gpu\"\n"));
    assert!(
        e.contains("bad.toml") && e.contains("inference") && e.contains("gpu"),
        "{e}"
    );
    for bad in ["-1.0", "nan", "5000.0"] {
        let e = load_text(&good.replace(
            "\n[model]\n",
            &format!("\n[model]\nposition_fusion = {bad}\n"),
        ));
        assert!(
            e.contains("bad.toml") && e.contains("model.position_fusion") && e.contains("0..=1000"),
            "{bad}: {e}"
        );
    }
    for bad in ["0", "17"] {
        let e = load_text(&good.replace(
            "\n[model]\n",
            &format!("\n[model]\ncontact_candidates = {bad}\n"),
        ));
        assert!(
            e.contains("bad.toml")
                && e.contains("model.contact_candidates")
                && e.contains("1..=16"),
            "{bad}: {e}"
        );
    }
    let e = load_text(&good.replace("\n[model]\n", "\n[model]\ncontact_candidates = -2\n"));
    assert!(
        e.contains("bad.toml") && e.contains("contact_candidates"),
        "{e}"
    );
}

#[test]
fn model_inference_picks_the_forward_the_engine_runs() {
    use symoflow_daemon::config::ModelInference;
    use symoflow_model::pipeline::Inference;
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    assert_eq!(cfg.model.inference, ModelInference::Fast, "the default");
    let model = symoflow_daemon::daemon::load_model(&cfg).unwrap();
    assert_eq!(model.inference(), Inference::Fast);
    cfg.model.inference = ModelInference::Burn;
    let model = symoflow_daemon::daemon::load_model(&cfg).unwrap();
    assert_eq!(model.inference(), Inference::Burn);
    // The position fusion the engine decodes with: generate's and eval's unless the config
    // sets it.
    assert_eq!(model.position_fusion(), 32.0);
    cfg.model.position_fusion = 0.0;
    let model = symoflow_daemon::daemon::load_model(&cfg).unwrap();
    assert_eq!(model.position_fusion(), 0.0);
}

#[test]
fn the_schema_is_json_schema() {
    let s = DaemonConfig::json_schema();
    assert!(s.get("$schema").is_some(), "{s}");
    assert!(s.to_string().contains("rate_hz"));
    let _ = Path::new(".");
}

#[test]
fn check_config_prints_the_limits_in_force_and_names_a_bad_safety_key() {
    let cfg = paths::configs_dir().join("g1-mock.toml");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_symoflow"))
        .args(["check-config", "--limits"])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains(": ok (robot g1"), "{text}");
    // The robot file's per-joint value and its default.
    let waist = text
        .lines()
        .find(|l| l.starts_with("waist_yaw_joint"))
        .unwrap();
    assert!(waist.contains(" 1.5 "), "{waist}");
    assert!(
        text.contains("separation: stop at 0.1 m, full speed beyond 0.6 m, 2 allowed"),
        "{text}"
    );
    assert!(
        text.contains("self collision: the robot's own collision geoms kept 0.01 m apart"),
        "{text}"
    );
    assert!(
        text.contains("watchdog: hold after 500 ms, Damp after 3000 ms"),
        "{text}"
    );
    // A [safety] key the robot lacks: named.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let mut body = std::fs::read_to_string(&cfg).unwrap();
    body = body.replace(
        "file = \"partners/",
        &format!("file = \"{}/partners/", paths::configs_dir().display()),
    );
    body.push_str("\n[safety.joints.l_el]\nvelocity_rad_s = 1.0\n");
    std::fs::write(&bad, body).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_symoflow"))
        .args(["check-config"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("safety.joints.l_el"), "{err}");
}
