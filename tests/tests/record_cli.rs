//! `symoflow run --record FILE.mcap`: the recording as Foxglove and ROS 2 tools read it. The
//! file is read back by the Rust `mcap` crate and, independently, by PyPI's `mcap` reader with
//! `rosbags`' ROS 2 CDR deserializer (scripts/reference/mcap_read.py), against the run's
//! report; and a recording cut short by SIGKILL still opens and yields its complete chunks.
//!
//! Needs the project's venv (`scripts/setup-python.sh`); without it these tests fail and say
//! so, they are never skipped.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use symoflow_tests::{path_str, repo_root, symoflow_bin, venv_python};

const OP3_JOINTS: usize = 20;

/// Messages per topic, and the log-time span, as the Rust reader yields them; `Err` at the
/// end for a file cut short (with what was yielded before).
fn rust_read(path: &Path) -> (BTreeMap<String, u64>, u64, u64, Option<String>) {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = BTreeMap::new();
    let (mut first, mut last) = (u64::MAX, 0);
    let mut error = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        match m {
            Ok(m) => {
                *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
                first = first.min(m.log_time);
                last = last.max(m.log_time);
            }
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        }
    }
    (counts, first, last, error)
}

fn python_read(path: &Path) -> Value {
    let python = venv_python();
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh",
        python.display()
    );
    let out = path.with_extension("read.json");
    let status = Command::new(&python)
        .arg(repo_root().join("scripts/reference/mcap_read.py"))
        .arg(path)
        .arg(&out)
        .status()
        .unwrap();
    assert!(
        status.success(),
        "mcap_read.py failed on {}",
        path.display()
    );
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

fn run_args<'a>(
    config: &'a str,
    record: &'a str,
    report: &'a str,
    duration: &'a str,
) -> Vec<&'a str> {
    vec![
        "run",
        "--config",
        config,
        "--duration",
        duration,
        "--record",
        record,
        "--report",
        report,
        "--quiet",
    ]
}

#[test]
fn a_recorded_run_reads_back_in_foxglove_mcap_and_rosbags() {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("run.mcap");
    let report = dir.path().join("report.json");
    let config = repo_root().join("daemon/configs/op3-mock.toml");
    let out = Command::new(symoflow_bin())
        .args(run_args(
            path_str(&config),
            path_str(&record),
            path_str(&report),
            "4",
        ))
        .env("SYMOFLOW_RUNTIME_DIR", dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();

    // A finished file: the summary (index, statistics) is there.
    let bytes = std::fs::read(&record).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert!(summary.stats.is_some());
    let (counts, first, last, error) = rust_read(&record);
    assert_eq!(error, None);
    let n = |t: &str| counts.get(t).copied().unwrap_or(0);
    let ticks = report["control"]["ticks"].as_u64().unwrap();
    assert_eq!(n("/op3/joint_states"), ticks, "{counts:?}");
    assert!(
        n("/op3/joint_command") * 100 >= ticks * 95,
        "{counts:?} of {ticks} ticks"
    );
    assert_eq!(
        n("/symoflow/op3/partner"),
        report["input"]["ingested"].as_u64().unwrap()
    );
    // Every plan the engine published (the control loop takes the newest: fewer or as many).
    assert_eq!(
        n("/symoflow/op3/plan"),
        report["engine"]["plans_published"].as_u64().unwrap()
    );
    assert!(n("/symoflow/op3/plan") >= report["control"]["plans_taken"].as_u64().unwrap());
    assert!(
        n("/symoflow/op3/replay") > n("/symoflow/op3/plan"),
        "{counts:?}"
    );
    assert!(n("/symoflow/op3/status") >= 3, "{counts:?}");
    assert!(n("/symoflow/op3/events") >= 2, "{counts:?}");
    assert!(
        (last - first) as f64 / 1e9 > 3.5,
        "the messages span {} ns",
        last - first
    );

    // The independent readers agree, and decode every JointState.
    let py = python_read(&record);
    assert_eq!(py["truncated"], false, "{}", py["error"]);
    assert_eq!(py["profile"], "ros2");
    assert_eq!(py["schemas"]["sensor_msgs/msg/JointState"], "ros2msg");
    assert_eq!(py["channels"]["/op3/joint_command"]["encoding"], "cdr");
    for (topic, c) in &counts {
        assert_eq!(py["counts"][topic].as_u64(), Some(*c), "{topic}");
    }
    let commands = py["joint_states"]["/op3/joint_command"].as_array().unwrap();
    let names: Vec<&str> = commands[0]["name"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(names.len(), OP3_JOINTS);
    assert_eq!(
        names,
        report["control"]["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect::<Vec<_>>()
    );
    // The last command sent is the report's, bit for bit (CDR float64).
    let last_cmd: Vec<f64> = commands.last().unwrap()["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let reported: Vec<f64> = report["control"]["commanded_rad"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(last_cmd, reported);
    // Stamps: the wall clock, increasing.
    let stamps: Vec<f64> = commands
        .iter()
        .map(|c| c["sec"].as_f64().unwrap() + c["nanosec"].as_f64().unwrap() * 1e-9)
        .collect();
    assert!(stamps.windows(2).all(|w| w[1] >= w[0]));
    assert!(stamps[0] > 1.7e9, "{}", stamps[0]);
    let measured = py["joint_states"]["/op3/joint_states"].as_array().unwrap();
    assert_eq!(
        measured[0]["velocity"].as_array().unwrap().len(),
        OP3_JOINTS
    );
    let plan = &py["json_topics"]["/symoflow/op3/plan"];
    assert_eq!(plan["all_parsed"], true);
    assert!(plan["first"]["frames"].as_array().unwrap().len() > 4);
    assert_eq!(
        py["json_topics"]["/symoflow/op3/partner"]["first"]["positions"]
            .as_array()
            .unwrap()
            .len(),
        22
    );
}

#[test]
fn a_recording_cut_short_by_sigkill_opens_up_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("killed.mcap");
    let report = dir.path().join("report.json");
    let config = repo_root().join("daemon/configs/op3-mock.toml");
    let mut child = Command::new(symoflow_bin())
        .args(run_args(
            path_str(&config),
            path_str(&record),
            path_str(&report),
            "60",
        ))
        .env("SYMOFLOW_RUNTIME_DIR", dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(4));
    child.kill().unwrap();
    child.wait().unwrap();
    let killed_after = started.elapsed().as_secs_f64();
    assert!(!report.exists(), "a killed daemon writes no report");
    let (counts, first, last, error) = rust_read(&record);
    let total: u64 = counts.values().sum();
    let span = (last - first) as f64 / 1e9;
    eprintln!(
        "killed after {killed_after:.2} s: {total} messages over {span:.2} s, then {error:?}"
    );
    // Everything up to the last complete chunk (at most 0.5 s before the kill, plus start-up).
    assert!(
        span > killed_after - 2.0,
        "only {span} s of {killed_after} s recorded"
    );
    assert!(
        counts.get("/op3/joint_command").copied().unwrap_or(0) > 100,
        "{counts:?}"
    );
    let py = python_read(&record);
    assert!(
        py["counts"]["/op3/joint_command"].as_u64().unwrap() > 100,
        "{}",
        py["counts"]
    );
    let commands = py["joint_states"]["/op3/joint_command"].as_array().unwrap();
    assert_eq!(commands[0]["name"].as_array().unwrap().len(), OP3_JOINTS);
}

#[test]
fn record_to_a_path_that_cannot_be_created_fails_before_the_robot_moves() {
    let dir = tempfile::tempdir().unwrap();
    let config = repo_root().join("daemon/configs/op3-mock.toml");
    let out = Command::new(symoflow_bin())
        .args([
            "run",
            "--config",
            path_str(&config),
            "--duration",
            "1",
            "--record",
            "/nonexistent-dir/x.mcap",
            "--quiet",
        ])
        .env("SYMOFLOW_RUNTIME_DIR", dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent-dir/x.mcap") && err.contains("cannot create"),
        "{err}"
    );
}
