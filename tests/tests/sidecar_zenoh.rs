//! End-to-end over zenoh, loopback TCP only (scouting off, a fresh port per test):
//! 1. eclipse-zenoh in Python (the venv's, with the sidecar package's own CDR and compact
//!    decoders, written from the specs) decodes the JointState this Rust code publishes;
//! 2. the Rust ZenohJointGroup drives the OP3 in MuJoCo through the sidecar's zenoh bridge
//!    (lock-step, fixed base), in CDR and in the compact encoding, and the sidecar's report
//!    shows the tracking.
//!
//! Needs the project's venv (`scripts/setup-python.sh`); without it these tests fail and say
//! so, they are never skipped.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::TAU;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use symoflow_drivers::robot_file::DriverFile;
use symoflow_drivers::zenoh::{
    JointStateEncoding, JointStateMessage, JointStatePublisher, Stamp, ZenohGroupConfig,
    ZenohJointConfig, ZenohJointGroup, ZenohSessionConfig, compact_key, encode_cdr,
    free_loopback_port, ros2dds_key,
};
use symoflow_drivers::{GroupState, JointGroup, JointTargets, ManualClock, SoftStart};

mod sidecar_common;
use sidecar_common::{Sidecar, repo_root, venv_python};

const PEER_TIMEOUT: Duration = Duration::from_secs(30);
const RATE_HZ: f64 = 100.0;
const MOTION_S: f64 = 2.0;
const SETTLE_S: f64 = 1.0;
const SINE_HZ: f64 = 0.5;
const SINE_AMPLITUDE_RAD: f64 = 0.5;
const ARM_JOINTS: [&str; 6] = [
    "r_sho_pitch",
    "l_sho_pitch",
    "r_sho_roll",
    "l_sho_roll",
    "r_el",
    "l_el",
];
/// Measured (CDR and compact alike): worst joint RMS of goal - present over the run 0.047
/// rad in the sidecar's report; worst settled error 0.0073 rad; worst tracking during the
/// sine 0.081 rad.
const REPORT_RMS_TOLERANCE_RAD: f64 = 0.07;
const SETTLED_TOLERANCE_RAD: f64 = 0.02;
/// During the sine the feedback (after each lock-step round) lags the goal, and the group
/// reads the latest feedback that has arrived: with the cores busy (a parallel test run) one
/// round can be missed, so the instantaneous worst case reached 0.221 rad once (RMS stayed at
/// 0.047). The RMS and settled bounds are the precise checks; this one catches divergence.
const TRACKING_TOLERANCE_RAD: f64 = 0.35;

fn op3_joints() -> Vec<String> {
    DriverFile::from_file(repo_root().join("robots/op3/driver.toml"))
        .unwrap()
        .joint_names()
}

#[test]
fn python_zenoh_decodes_the_rust_joint_state_in_both_encodings() {
    let python = venv_python();
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh",
        python.display()
    );
    let port = free_loopback_port().unwrap();
    let session = ZenohSessionConfig::loopback_listener(port).open().unwrap();
    let cdr_key = ros2dds_key("/op3", "/joint_states").unwrap();
    let compact_key = compact_key("/op3", "/joint_states").unwrap();
    assert_eq!(cdr_key, "op3/joint_states");
    let mut cdr =
        JointStatePublisher::declare(&session, &cdr_key, JointStateEncoding::Cdr).unwrap();
    let mut compact =
        JointStatePublisher::declare(&session, &compact_key, JointStateEncoding::Compact)
            .unwrap()
            .with_names_every(4);
    let names = op3_joints();
    let n = names.len();
    let msg = JointStateMessage {
        stamp: Stamp {
            sec: 1_765_000_000,
            nanosec: 123_456_789,
        },
        frame_id: "body_link".into(),
        positions_rad: (0..n).map(|i| 0.01 * i as f64 - 0.1).collect(),
        velocities_rad_s: (0..n).map(|i| -0.5 + 0.05 * i as f64).collect(),
        efforts_nm: (0..n).map(|i| 1.0 / (i as f64 + 1.0)).collect(),
        names,
    };

    // `**/joint_states` matches both keys; 8 messages cover names-carrying and names-by-id
    // compact ones.
    let mut child = Command::new(&python)
        .args(["-m", "symoflow_sim.zenoh_peer", "--key", "**/joint_states"])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .args(["--count", "8", "--timeout-s", "25"])
        .current_dir(repo_root().join("sim"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    // Publish until the peer has printed its 8 messages (its subscription takes a moment to
    // reach us, so early samples go nowhere).
    let mut lines: Vec<serde_json::Value> = Vec::new();
    let deadline = Instant::now() + PEER_TIMEOUT;
    while lines.len() < 8 {
        assert!(Instant::now() < deadline, "peer printed {lines:?}");
        cdr.publish(&msg).unwrap();
        compact.publish(&msg).unwrap();
        while let Ok(line) = rx.recv_timeout(Duration::from_millis(20)) {
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            if v.get("ready").is_none() {
                lines.push(v);
            }
        }
    }
    let status = child.wait().unwrap();
    let _ = reader.join();
    assert!(status.success(), "peer exited with {status}");

    let expected_cdr_len = encode_cdr(&msg).unwrap().len() as u64;
    let mut seen = [0usize; 2];
    for v in &lines {
        let names: Vec<&str> = v["name"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap())
            .collect();
        assert_eq!(names, msg.names);
        let got = |k: &str| -> Vec<f64> {
            v[k].as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        };
        match v["encoding"].as_str().unwrap() {
            "cdr" => {
                seen[0] += 1;
                // f64 on the wire: exact, compared as IEEE bits (a JSON float parser may
                // be an ulp off).
                let bits = |k: &str| -> Vec<u64> {
                    v[format!("{k}_bits")]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_u64().unwrap())
                        .collect()
                };
                let want = |x: &[f64]| -> Vec<u64> { x.iter().map(|f| f.to_bits()).collect() };
                assert_eq!(bits("position"), want(&msg.positions_rad));
                assert_eq!(bits("velocity"), want(&msg.velocities_rad_s));
                assert_eq!(bits("effort"), want(&msg.efforts_nm));
                assert_eq!(v["sec"], 1_765_000_000);
                assert_eq!(v["nanosec"], 123_456_789);
                assert_eq!(v["frame_id"], "body_link");
                assert_eq!(v["bytes"].as_u64().unwrap(), expected_cdr_len);
            }
            "compact" => {
                seen[1] += 1;
                // f32 on the wire.
                for (a, b) in got("position").iter().zip(&msg.positions_rad) {
                    assert!((a - b).abs() < 1e-6, "{a} vs {b}");
                }
                for (a, b) in got("effort").iter().zip(&msg.efforts_nm) {
                    assert!((a - b).abs() < 1e-6, "{a} vs {b}");
                }
                assert_eq!(v["sec"], 1_765_000_000);
                assert_eq!(v["frame_id"], "");
            }
            other => panic!("encoding {other}"),
        }
    }
    assert!(seen[0] >= 1 && seen[1] >= 1, "{seen:?}");
}

fn goal_at(names: &[String], t: f64) -> Vec<f64> {
    let s = SINE_AMPLITUDE_RAD * (TAU * SINE_HZ * t).sin();
    names
        .iter()
        .map(|n| match n.as_str() {
            "l_el" | "r_el" => 0.3 + 0.5 * s,
            n if ARM_JOINTS.contains(&n) => s,
            _ => 0.0,
        })
        .collect()
}

fn drive_op3(encoding: JointStateEncoding) {
    let dir = tempfile::tempdir().unwrap();
    let port = free_loopback_port().unwrap();
    let listen = format!("tcp/127.0.0.1:{port}");
    let sidecar = Sidecar::start(
        dir.path(),
        "--ready-file",
        &[
            "--zenoh",
            "--zenoh-listen",
            &listen,
            "--zenoh-namespace",
            "/op3",
            "--robot",
            "op3",
            "--scene",
            "fixed",
            "--lock-step",
        ],
    );
    let names = op3_joints();
    let mut cfg = ZenohGroupConfig::new(
        names.iter().map(ZenohJointConfig::new).collect(),
        ZenohSessionConfig::loopback_connector(port),
    );
    cfg.encoding = encoding;
    cfg.namespace = "/op3".into();
    // Generous: the sidecar shares two busy cores with the build.
    cfg.feedback_timeout_ms = 2000;
    cfg.connect_timeout_ms = 20_000;
    let mut group = ZenohJointGroup::new(cfg)
        .unwrap()
        .with_clock(Arc::new(ManualClock::new()));
    group.connect().expect("sidecar feedback");
    let soft = SoftStart {
        duration_s: 0.2,
        rate_hz: 50.0,
    };
    group
        .enable(&JointTargets::positions(goal_at(&names, 0.0)), &soft)
        .unwrap();
    let cycles = (MOTION_S * RATE_HZ) as usize;
    let mut worst_tracking = 0.0_f64;
    for k in 0..cycles {
        let goal = goal_at(&names, k as f64 / RATE_HZ);
        group
            .send_targets(&JointTargets::positions(goal.clone()))
            .unwrap_or_else(|e| panic!("cycle {k}: {e}"));
        let state = group.read_state().unwrap();
        if k > 20 {
            for (q, g) in state.positions_rad.iter().zip(&goal) {
                worst_tracking = worst_tracking.max((q - g).abs());
            }
        }
    }
    let last = goal_at(&names, (cycles - 1) as f64 / RATE_HZ);
    let mut settled = Vec::new();
    for _ in 0..(SETTLE_S * RATE_HZ) as usize {
        group
            .send_targets(&JointTargets::positions(last.clone()))
            .unwrap();
        settled = group.read_state().unwrap().positions_rad;
    }
    let worst_settled = settled
        .iter()
        .zip(&last)
        .map(|(q, g)| (q - g).abs())
        .fold(0.0, f64::max);
    group.disable().unwrap();
    assert_eq!(group.state(), GroupState::Connected);
    let counters = group.counters();
    drop(group);

    let report = sidecar.stop();
    let z = &report["zenoh"];
    let rms = report["tracking_rms_error_rad_max"].as_f64().unwrap();
    eprintln!(
        "sidecar zenoh e2e ({encoding:?}): worst tracking {worst_tracking:.4} rad, settled \
         {worst_settled:.4} rad, report RMS max {rms:.4} rad, {} commands",
        counters.commands_sent
    );
    assert!(worst_tracking < TRACKING_TOLERANCE_RAD, "{worst_tracking}");
    assert!(worst_settled < SETTLED_TOLERANCE_RAD, "{worst_settled}");
    assert!(rms < REPORT_RMS_TOLERANCE_RAD, "{rms}");
    // Every command the group sent reached MuJoCo, in the encoding chosen.
    let (this, other) = match encoding {
        JointStateEncoding::Cdr => ("commands_cdr", "commands_compact"),
        JointStateEncoding::Compact => ("commands_compact", "commands_cdr"),
    };
    assert_eq!(z[this].as_u64().unwrap(), counters.commands_sent);
    assert_eq!(z[other], 0);
    assert_eq!(z["decode_errors"], 0);
    assert_eq!(z["unknown_joints"], 0);
    assert_eq!(z["release_commands"], 1);
    assert_eq!(report["limit_violations"], 0);
    // One lock-step round (5 steps) per command.
    let per = report["steps_per_sync"].as_u64().unwrap();
    assert_eq!(
        report["physics_steps"].as_u64().unwrap(),
        counters.commands_sent * per
    );
    for (name, j) in report["joints"].as_object().unwrap() {
        assert_eq!(j["torque_on"], false, "{name} still driven after disable");
    }
    assert_eq!(counters.feedback_rejected, 0);
}

#[test]
fn rust_zenoh_group_drives_the_op3_in_mujoco_over_cdr() {
    drive_op3(JointStateEncoding::Cdr);
}

#[test]
fn rust_zenoh_group_drives_the_op3_in_mujoco_over_the_compact_encoding() {
    drive_op3(JointStateEncoding::Compact);
}
