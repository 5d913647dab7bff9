//! End-to-end: `symoflow train vq|flow` and `symoflow generate` as a user runs them, on a small
//! synthetic set with the tiny config and the hashed text encoder (MiniLM is covered by the
//! model crate's parity test; the training loop does not depend on which encoder it is).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

use symoflow_tests::symoflow_bin;

fn symoflow(args: &[&str]) -> Output {
    symoflow_tests::run_symoflow(args, &[])
}

use symoflow_tests::{expect_failure as failed, expect_success as ok, path_str as s};

/// A `symoflow` run in the background with its output captured.
fn spawn<'a>(args: impl IntoIterator<Item = &'a str>) -> Child {
    Command::new(symoflow_bin())
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Ctrl-C, as a terminal sends it.
fn interrupt(child: &Child) {
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
}

#[test]
fn train_resume_and_generate_from_the_command_line() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    ok(&symoflow(&[
        "data",
        "synth",
        "--out",
        s(&data),
        "--clips",
        "16",
        "--seed",
        "3",
    ]));
    let vq = tmp.path().join("vq");
    let common = |out: &Path, steps: &str| -> Vec<String> {
        [
            "--data",
            s(&data),
            "--config",
            "tiny",
            "--out",
            s(out),
            "--steps",
            steps,
            "--batch",
            "4",
            "--window",
            "16",
            "--log-every",
            "2",
            "--checkpoint-every",
            "4",
            "--quiet",
        ]
        .iter()
        .map(|x| x.to_string())
        .collect()
    };
    let run = |stage: &[&str], rest: &[String]| {
        let mut args: Vec<&str> = vec!["train"];
        args.extend_from_slice(stage);
        args.extend(rest.iter().map(String::as_str));
        symoflow(&args)
    };

    // Ctrl-C: the run checkpoints at the end of its step, exits 130, and --resume finishes it.
    let mut args: Vec<String> = vec!["train".into(), "vq".into()];
    args.extend(common(&vq, "4000"));
    let child = spawn(args.iter().map(String::as_str));
    let state_file = vq.join("train_state.json");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !state_file.is_file() {
        assert!(Instant::now() < deadline, "no checkpoint within 120 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    interrupt(&child);
    let interrupted = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&interrupted.stderr);
    assert_eq!(interrupted.status.code(), Some(130), "{err}");
    assert!(err.contains("--resume"), "{err}");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&state_file).unwrap()).unwrap();
    let stopped = state["next_step"].as_u64().unwrap();
    assert!(stopped > 0 && stopped < 4000, "{state}");
    let rows_before = std::fs::read_to_string(vq.join("loss.csv"))
        .unwrap()
        .lines()
        .count();

    // A fresh run into the same folder is refused and names --resume; other options too.
    let again = failed(&run(&["vq"], &common(&vq, "4000")));
    assert!(again.contains("--resume"), "{again}");
    let mut other = common(&vq, "4001");
    other.push("--resume".into());
    let other = failed(&run(&["vq"], &other));
    assert!(other.contains("options"), "{other}");
    // Resume, to a stop soon after: the interrupt again, once more steps are logged.
    let mut resume = common(&vq, "4000");
    resume.push("--resume".into());
    let child = spawn(
        ["train", "vq"]
            .into_iter()
            .chain(resume.iter().map(String::as_str)),
    );
    let csv = vq.join("loss.csv");
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(&csv).unwrap().lines().count() < rows_before + 3 {
        assert!(Instant::now() < deadline, "the resumed run logs nothing");
        std::thread::sleep(Duration::from_millis(50));
    }
    interrupt(&child);
    let resumed = child.wait_with_output().unwrap();
    assert_eq!(resumed.status.code(), Some(130));
    let summary: serde_json::Value = serde_json::from_slice(&resumed.stdout).unwrap();
    assert_eq!(summary["resumed_from"].as_u64(), Some(stopped), "{summary}");
    let steps: Vec<u64> = std::fs::read_to_string(&csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(
        steps.windows(2).all(|w| w[1] == w[0] + 2),
        "one row per 2 steps: {steps:?}"
    );
    assert!(vq.join("loss.png").is_file() && vq.join("vq.ckpt").is_file());

    let flow = tmp.path().join("flow");
    let mut flow_args = common(&flow, "6");
    flow_args
        .extend(["--vq", s(&vq.join("vq.ckpt")), "--text-encoder", "hash-32"].map(String::from));
    ok(&run(&["flow"], &flow_args));
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(flow.join("train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["next_step"], 6);
    assert_eq!(state["stage"], "flow");

    // Generate an interaction, two samples, as .npy person files.
    let out = tmp.path().join("gen/shake.npy");
    let summary = ok(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "Two people shake hands.",
        "--out",
        s(&out),
        "--samples",
        "2",
        "--frames",
        "16",
        "--nfe",
        "3",
        "--seed",
        "1",
    ]));
    for k in 0..2 {
        for p in 1..=2 {
            let f = tmp.path().join(format!("gen/shake.s{k}.p{p}.npy"));
            assert!(f.is_file(), "missing {}; summary {summary}", f.display());
        }
    }
    let inspect = ok(&symoflow(&[
        "data",
        "inspect",
        "--json",
        s(&tmp.path().join("gen/shake.s0.p1.npy")),
    ]));
    let v: serde_json::Value = serde_json::from_str(&inspect).unwrap();
    assert_eq!(v["persons"][0]["frames"], 17, "{inspect}");

    // A reaction to a partner file, as BVH.
    let partner = tmp.path().join("gen/shake.s0.p1.npy");
    let react = tmp.path().join("gen/react.bvh");
    ok(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "The other waves back.",
        "--partner",
        s(&partner),
        "--out",
        s(&react),
        "--nfe",
        "2",
    ]));
    let bvh = std::fs::read_to_string(tmp.path().join("gen/react.p2.bvh")).unwrap();
    assert!(
        bvh.starts_with("HIERARCHY"),
        "{}",
        &bvh[..bvh.len().min(80)]
    );

    // The same reaction on burn's forward: the summary says which forward ran; a forward
    // that does not exist is refused naming the flag and the choices.
    let on_burn = ok(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "The other waves back.",
        "--partner",
        s(&partner),
        "--out",
        s(&tmp.path().join("gen/react-burn.npy")),
        "--nfe",
        "2",
        "--inference",
        "burn",
    ]));
    let v: serde_json::Value = serde_json::from_str(&on_burn).unwrap();
    assert_eq!(v["inference"], "burn", "{on_burn}");
    assert_eq!(v["mode"], "reaction", "{on_burn}");
    assert!(tmp.path().join("gen/react-burn.p2.npy").is_file());
    let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(v["inference"], "fast", "the default: {summary}");
    let bad = failed(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "x",
        "--out",
        s(&out),
        "--inference",
        "gpu",
    ]));
    assert!(
        bad.contains("--inference") && bad.contains("gpu") && bad.contains("fast, burn"),
        "{bad}"
    );

    // Contact guidance: on a caption asking for touch, 3 candidates and the reach of the one
    // kept in the summary; a caption without touch samples one (no reach); 0 candidates, or
    // candidates without a partner, are refused naming the flag.
    let guided = ok(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "Two people shake hands.",
        "--partner",
        s(&partner),
        "--out",
        s(&tmp.path().join("gen/guided.npy")),
        "--nfe",
        "2",
        "--contact-candidates",
        "3",
    ]));
    let v: serde_json::Value = serde_json::from_str(&guided).unwrap();
    assert_eq!(v["contact_candidates"], 3, "{guided}");
    let reach = v["reach"].as_array().unwrap();
    assert_eq!(reach.len(), 1, "{guided}");
    let closest = reach[0]["closest_m"].as_f64().unwrap();
    assert!(closest.is_finite() && closest >= 0.0, "{guided}");
    assert!(tmp.path().join("gen/guided.p2.npy").is_file());
    let unguided = ok(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "The other waves back.",
        "--partner",
        s(&partner),
        "--out",
        s(&tmp.path().join("gen/unguided.npy")),
        "--nfe",
        "2",
        "--contact-candidates",
        "3",
    ]));
    let v: serde_json::Value = serde_json::from_str(&unguided).unwrap();
    assert!(v.get("reach").is_none(), "{unguided}");
    let zero = failed(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "Two people shake hands.",
        "--partner",
        s(&partner),
        "--out",
        s(&out),
        "--contact-candidates",
        "0",
    ]));
    assert!(zero.contains("--contact-candidates"), "{zero}");
    let alone = failed(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "Two people shake hands.",
        "--out",
        s(&out),
        "--contact-candidates",
        "2",
    ]));
    assert!(alone.contains("--partner"), "{alone}");

    // Bad input: a missing model folder and an unsupported output name are clear errors.
    let missing = failed(&symoflow(&[
        "generate",
        "--model",
        s(&tmp.path().join("nope")),
        "--text",
        "x",
        "--out",
        s(&out),
    ]));
    assert!(missing.contains("nope"), "{missing}");
    let bad_ext = failed(&symoflow(&[
        "generate",
        "--model",
        s(&flow),
        "--text",
        "x",
        "--out",
        s(&tmp.path().join("a.txt")),
    ]));
    assert!(bad_ext.contains("a.txt"), "{bad_ext}");
}

#[test]
fn bench_model_writes_its_figures_as_json() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("bench.json");
    let stdout = ok(&symoflow(&[
        "bench",
        "model",
        "--config",
        "tiny",
        "--frames",
        "16",
        "--nfe",
        "2",
        "--hop-frames",
        "12",
        "--hop-nfe",
        "1",
        "--hop-t-start",
        "0.5",
        "--repetitions",
        "1",
        "--reaction-repetitions",
        "1",
        "--backends",
        "flex",
        "--out",
        out.to_str().unwrap(),
    ]));
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let printed: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(file, printed);
    let r = &file["results"][0];
    assert_eq!(r["backend"], "flex");
    assert_eq!(r["config"], "tiny");
    assert_eq!(r["tokens_per_person"], serde_json::json!([4, 5]));
    assert_eq!(
        (r["reaction_nfe"].as_u64(), r["hop_nfe"].as_u64()),
        (Some(2), Some(1))
    );
    assert_eq!(r["hop_frames"], 12);
    for k in ["forward", "reaction", "hop", "matmul"] {
        let ms = r[k]["median_ms"].as_f64().unwrap();
        assert!(ms.is_finite() && ms > 0.0, "{k}: {r}");
    }
    assert!((file["goal_hop_ms"].as_f64().unwrap() - 266.67).abs() < 0.01);
    // The fast path beside burn's forward, and the CPU it ran on.
    for k in ["forward", "reaction", "hop"] {
        let ms = r["fast"][k]["median_ms"].as_f64().unwrap();
        assert!(ms.is_finite() && ms > 0.0, "fast {k}: {r}");
    }
    assert!(
        r["fast"]["logits_relative_gap"].as_f64().unwrap() < 1e-5,
        "{r}"
    );
    assert!(file["cpu"]["flags"].is_array(), "{file}");
    assert!(file["cpu"]["model_name"].is_string(), "{file}");
    // A hop start outside [0, 1) is refused with the field's name.
    let err = failed(&symoflow(&[
        "bench",
        "model",
        "--config",
        "tiny",
        "--hop-t-start",
        "1.0",
        "--backends",
        "flex",
    ]));
    assert!(err.contains("t_start"), "{err}");
}
