//! End-to-end: `symoflow eval train-evaluator` and `symoflow eval --task
//! interaction|reaction|online-reaction`
//! as a user runs them, on a small synthetic set with a tiny model and evaluator trained for a
//! few steps with the hashed text encoder (the numbers are meaningless; the plumbing, the
//! report's shape, the ground-truth row's FID and the errors are what is checked).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Output;

fn symoflow(args: &[&str]) -> Output {
    symoflow_tests::run_symoflow(args, &["SYMOFLOW_EVALUATOR_DIR"])
}

use symoflow_tests::{expect_failure as failed, expect_success as ok, path_str as s};

fn train(stage: &str, data: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "train",
        stage,
        "--data",
        s(data),
        "--config",
        "tiny",
        "--out",
        s(out),
        "--steps",
        "4",
        "--batch",
        "4",
        "--window",
        "16",
        "--log-every",
        "2",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    ok(&symoflow(&args));
}

fn mean(v: &serde_json::Value) -> f64 {
    v["mean"]
        .as_f64()
        .unwrap_or_else(|| panic!("no mean in {v}"))
}

#[test]
fn train_an_evaluator_and_score_a_model_from_the_command_line() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    ok(&symoflow(&[
        "data",
        "synth",
        "--out",
        s(&data),
        "--clips",
        "40",
        "--seed",
        "2",
    ]));
    let test_clips = std::fs::read_to_string(data.join("test.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .count();
    assert!(test_clips >= 2, "{test_clips}");
    let vq = tmp.path().join("vq");
    train("vq", &data, &vq, &[]);
    // The model folder's sibling `evaluator` is the default evaluator folder.
    let runs = tmp.path().join("runs");
    let model = runs.join("model");
    train(
        "flow",
        &data,
        &model,
        &["--vq", s(&vq.join("vq.ckpt")), "--text-encoder", "hash-32"],
    );

    let evaluator = runs.join("evaluator");
    let out = ok(&symoflow(&[
        "eval",
        "train-evaluator",
        "--data",
        s(&data),
        "--out",
        s(&evaluator),
        "--config",
        "tiny",
        "--text-encoder",
        "hash-32",
        "--steps",
        "30",
        "--quiet",
    ]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["steps_done"], 30, "{v}");
    assert!(evaluator.join("evaluator.ckpt").is_file());
    let q = &v["ground_truth_quality"];
    // The test split is smaller than 96: one batch of all of it, and the JSON says so.
    assert_eq!(q["batch"].as_u64(), Some(test_clips as u64), "{v}");
    assert_eq!(v["ground_truth_batch"].as_u64(), Some(test_clips as u64));
    assert!(v["notes"][0].as_str().unwrap().contains("96"), "{v}");
    let r = q["r_precision"].as_array().unwrap();
    assert_eq!(r.len(), 3);
    let (r1, r3) = (mean(&r[0]), mean(&r[2]));
    assert!((0.0..=1.0).contains(&r1) && r1 <= r3, "{q}");
    assert!((q["chance_top1"].as_f64().unwrap() - 1.0 / test_clips as f64).abs() < 1e-9);

    let batch = test_clips.to_string();
    let score = |task: &str, base: &Path, extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "eval",
            "--task",
            task,
            "--model",
            s(&model),
            "--data",
            s(&data),
            "--nfe",
            "2",
            "--replications",
            "3",
            "--batch",
            &batch,
            "--diversity-pairs",
            "2",
            "--mm-texts",
            "2",
            "--mm-generations",
            "3",
            "--mm-pairs",
            "2",
            "--out",
            s(base),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        let stdout = ok(&symoflow(&args));
        let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        let file: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(base.with_extension("json")).unwrap())
                .unwrap();
        assert_eq!(v, file, "stdout and BASENAME.json agree");
        v
    };

    let reports = tmp.path().join("reports");
    let npz = reports.join("gen/interaction.npz");
    for task in ["interaction", "reaction", "online-reaction"] {
        let base = reports.join(task);
        // The online reaction runs warm-started hops (the sliding window's fast path) in a
        // shorter window than the default.
        let extra: Vec<&str> = match task {
            "interaction" => vec!["--export", s(&npz)],
            "online-reaction" => vec!["--warm-start", "0.5", "--window-frames", "32"],
            _ => vec!["--temperature", "0.8"],
        };
        let v = score(task, &base, &extra);
        assert_eq!(v["horizon_frames"].as_u64(), Some(0), "{v}");
        assert!(v["daemon_config"].is_null(), "{v}");
        assert_eq!(v["task"], task);
        let warm = if task == "online-reaction" { 0.5 } else { 0.0 };
        assert_eq!(v["warm_start"].as_f64(), Some(warm), "{v}");
        let window = if task == "online-reaction" { 32 } else { 64 };
        assert_eq!(v["window_frames"].as_u64(), Some(window), "{v}");
        assert_eq!(v["clips"].as_u64(), Some(test_clips as u64));
        assert_eq!(v["protocol"]["replications"], 3);
        assert_eq!(v["evaluator_text_encoder"], "hash-32");
        let temperature = if task == "reaction" { 0.8 } else { 1.0 };
        assert!(
            (v["temperature"].as_f64().unwrap() - temperature).abs() < 1e-6,
            "{v}"
        );
        let rows = v["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 3, "{v}");
        assert_eq!(rows[0]["name"], "Ground truth");
        assert!(
            rows[1]["name"]
                .as_str()
                .unwrap()
                .starts_with("VQ round trip"),
            "{v}"
        );
        let gt = &rows[0]["metrics"];
        let m = &rows[2]["metrics"];
        // Motion metrics in every row; ground truth's ratios to itself are 1.
        for (i, row) in rows.iter().enumerate() {
            let motion = &row["motion"];
            for k in ["acceleration", "jerk", "foot_skating", "boundary_ratio"] {
                for p in 0..2 {
                    let x = mean(&motion[k][p]);
                    assert!(x.is_finite() && x >= 0.0, "row {i} {k}: {motion}");
                }
            }
            let pen = mean(&motion["penetration_m"]);
            assert!(pen.is_finite() && pen >= 0.0, "{motion}");
            let ratio = motion["acceleration_ratio"][1].as_f64().unwrap();
            if i == 0 {
                assert!((ratio - 1.0).abs() < 1e-12, "{motion}");
            } else {
                assert!(ratio > 0.0, "{motion}");
            }
        }
        // Ground truth against itself (every clip scored: the batch is the whole split).
        assert!(mean(&gt["fid"]).abs() < 1e-3, "{gt}");
        assert!(gt["multimodality"].is_null(), "{gt}");
        assert_eq!(m["replications"], 3);
        for k in ["fid", "mm_dist", "diversity", "multimodality"] {
            let x = mean(&m[k]);
            assert!(x.is_finite() && x >= 0.0, "{k}: {m}");
        }
        assert!(mean(&m["fid"]) > mean(&gt["fid"]), "{m}");
        for k in 0..3 {
            let x = mean(&m["r_precision"][k]);
            assert!((0.0..=1.0).contains(&x), "{m}");
        }
        let md = std::fs::read_to_string(base.with_extension("md")).unwrap();
        assert!(
            md.contains("| Method | R@1") && md.contains("| Ground truth |"),
            "{md}"
        );
        // Two tables (evaluator metrics, motion metrics), three rows each.
        assert_eq!(
            md.lines().filter(|l| l.starts_with("| ")).count(),
            8,
            "{md}"
        );
        assert!(
            md.contains("| VQ round trip") && md.contains("Accel. m/s²"),
            "{md}"
        );
        assert!(md.contains(" ± "), "{md}");
    }
    // The daemon's engine settings: g1-mock.toml names none, so the daemon's defaults (window
    // 32, hop 8, horizon 8, 2 steps a hop, guidance 2, causal) are what is scored.
    let daemon_config = symoflow_tests::repo_root().join("daemon/configs/g1-mock.toml");
    let base = reports.join("online-daemon");
    // Not through `score`: it passes --nfe, which the daemon config replaces.
    let v: serde_json::Value = {
        let stdout = ok(&symoflow(&[
            "eval",
            "--task",
            "online-reaction",
            "--model",
            s(&model),
            "--data",
            s(&data),
            "--daemon-config",
            s(&daemon_config),
            "--replications",
            "2",
            "--batch",
            &batch,
            "--diversity-pairs",
            "2",
            "--mm-texts",
            "0",
            "--out",
            s(&base),
            "--quiet",
        ]));
        serde_json::from_str(&stdout).unwrap()
    };
    for (k, want) in [
        ("window_frames", 32),
        ("hop_frames", 8),
        ("horizon_frames", 8),
        ("nfe", 2),
    ] {
        assert_eq!(v[k].as_u64(), Some(want), "{k}: {v}");
    }
    assert_eq!(v["cfg_scale"].as_f64(), Some(2.0), "{v}");
    assert_eq!(v["anticipation"], false, "{v}");
    assert!(
        v["daemon_config"]
            .as_str()
            .unwrap()
            .ends_with("g1-mock.toml"),
        "{v}"
    );
    assert!(mean(&v["rows"][1]["metrics"]["fid"]).is_finite(), "{v}");

    // The export: an npz with the four InterGen members.
    let zip = zip::ZipArchive::new(std::fs::File::open(&npz).unwrap()).unwrap();
    let mut names: Vec<&str> = zip.file_names().collect();
    names.sort_unstable();
    assert_eq!(names, ["lens.npy", "m1.npy", "m2.npy", "texts.npy"]);

    // Too large a batch for the split: a clear error naming the flag and the split's size.
    let mut args = vec![
        "eval",
        "--task",
        "interaction",
        "--model",
        s(&model),
        "--data",
        s(&data),
    ];
    let bad = reports.join("bad");
    // A warm start outside [0, 1) names the sampler field.
    let mut warm_args = args.clone();
    warm_args[2] = "online-reaction";
    warm_args.extend(["--out", s(&bad), "--warm-start", "1.5", "--quiet"]);
    let err = failed(&symoflow(&warm_args));
    assert!(err.contains("t_start"), "{err}");
    // A window that is not whole latent steps names the flag.
    let n = warm_args.len();
    warm_args[n - 3..].copy_from_slice(&["--window-frames", "30", "--quiet"]);
    let err = failed(&symoflow(&warm_args));
    assert!(err.contains("--window-frames 30"), "{err}");
    // So does a horizon that is not whole latent steps.
    warm_args[n - 3..].copy_from_slice(&["--horizon-frames", "6", "--quiet"]);
    let err = failed(&symoflow(&warm_args));
    assert!(
        err.contains("--horizon-frames 6") && err.contains("horizon_frames"),
        "{err}"
    );
    args.extend(["--out", s(&bad), "--batch", "96", "--quiet"]);
    let err = failed(&symoflow(&args));
    assert!(
        err.contains("--batch") && err.contains(&format!("{test_clips} clips")),
        "{err}"
    );

    // A model without an evaluator beside it: the error names the path and the command.
    let lonely = tmp.path().join("alone/model");
    std::fs::create_dir_all(&lonely).unwrap();
    for f in ["vq.ckpt", "flow.ckpt"] {
        std::fs::copy(model.join(f), lonely.join(f)).unwrap();
    }
    let err = failed(&symoflow(&[
        "eval",
        "--task",
        "interaction",
        "--model",
        s(&lonely),
        "--data",
        s(&data),
        "--out",
        s(&bad),
    ]));
    assert!(
        err.contains("alone/evaluator") && err.contains("eval train-evaluator"),
        "{err}"
    );
    assert!(!bad.with_extension("json").exists());
}

#[test]
fn daemon_config_applies_to_the_online_reaction_only_and_replaces_its_flags() {
    let tmp = tempfile::tempdir().unwrap();
    let config = symoflow_tests::repo_root().join("daemon/configs/g1-mock.toml");
    let out = tmp.path().join("report");
    let base = [
        "eval",
        "--data",
        s(tmp.path()),
        "--out",
        s(&out),
        "--daemon-config",
        s(&config),
        "--quiet",
    ];
    // Refused before any model or data is read.
    let mut args = base.to_vec();
    args.extend(["--task", "interaction"]);
    let err = failed(&symoflow(&args));
    assert!(
        err.contains("--daemon-config applies to --task online-reaction only"),
        "{err}"
    );
    // Contact guidance belongs to the reaction tasks.
    let args = [
        "eval",
        "--data",
        s(tmp.path()),
        "--out",
        s(&out),
        "--quiet",
        "--task",
        "interaction",
        "--contact-candidates",
        "4",
    ];
    let err = failed(&symoflow(&args));
    assert!(
        err.contains("--contact-candidates applies to --task reaction and online-reaction only"),
        "{err}"
    );
    // A flag the config provides conflicts with it.
    let mut args = base.to_vec();
    args.extend(["--task", "online-reaction", "--nfe", "4"]);
    let err = failed(&symoflow(&args));
    assert!(
        err.contains("--daemon-config") && err.contains("--nfe"),
        "{err}"
    );
    // An invalid config names the file's key.
    let bad = tmp.path().join("bad.toml");
    let text = std::fs::read_to_string(&config)
        .unwrap()
        .replace("[model]\n", "[model]\nhop_frames = 6\n");
    std::fs::write(&bad, text).unwrap();
    let mut args = base.to_vec();
    args[6] = s(&bad);
    args.extend(["--task", "online-reaction"]);
    let err = failed(&symoflow(&args));
    assert!(
        err.contains("--daemon-config") && err.contains("model.hop_frames"),
        "{err}"
    );
    assert!(!out.with_extension("json").exists());
}
