//! `symoflow replay FILE.mcap`: a recorded run (with an e-stop and its reset in the middle) is
//! re-run from its inputs, engine and control loop, and reproduces every plan and command; a
//! recording cut short by SIGKILL replays up to its cut; a changed input or command is found
//! and named; bad files are refused by name.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use symoflow_daemon::record::ReplayInput;
use symoflow_daemon::replay::{PlanSource, Recording, replay};
use symoflow_tests::{path_str, repo_root, symoflow_bin};

fn mock_config() -> std::path::PathBuf {
    repo_root().join("daemon/configs/op3-mock.toml")
}

fn symoflow(args: &[&str], runtime: &Path) -> Output {
    Command::new(symoflow_bin())
        .args(args)
        .env("SYMOFLOW_RUNTIME_DIR", runtime)
        .output()
        .unwrap()
}

/// Records `seconds` of the mock run; with `estop`, latches at 2 s and resets at 3.5 s.
fn record(dir: &Path, name: &str, seconds: f64, estop: bool) -> std::path::PathBuf {
    let file = dir.join(name);
    let child = Command::new(symoflow_bin())
        .args([
            "run",
            "--config",
            path_str(&mock_config()),
            "--duration",
            &seconds.to_string(),
            "--record",
            path_str(&file),
            "--quiet",
        ])
        .env("SYMOFLOW_RUNTIME_DIR", dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if estop {
        std::thread::sleep(Duration::from_secs(2));
        let e = symoflow(&["estop", "--robot", "op3"], dir);
        assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
        std::thread::sleep(Duration::from_millis(1500));
        let r = symoflow(&["reset", "--robot", "op3"], dir);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    file
}

fn replay_cli(file: &Path, dir: &Path, extra: &[&str]) -> (Output, Value) {
    let report = dir.join("replay.json");
    let _ = std::fs::remove_file(&report);
    let mut args = vec!["replay", path_str(file), "--report", path_str(&report)];
    args.extend_from_slice(extra);
    let out = symoflow(&args, dir);
    let v = std::fs::read_to_string(&report)
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(Value::Null);
    (out, v)
}

#[test]
fn a_recorded_run_with_an_estop_replays_to_the_same_plans_and_commands() {
    let dir = tempfile::tempdir().unwrap();
    let file = record(dir.path(), "run.mcap", 6.0, true);
    let (out, r) = replay_cli(&file, dir.path(), &[]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("reproduced"), "{stdout}");
    assert_eq!(r["reproduced"], true, "{r}");
    assert_eq!(r["plans"], "rerun");
    assert_eq!(r["lost_inputs"], 0);
    let (e, c) = (&r["engine"], &r["control"]);
    assert!(e["plans"].as_u64().unwrap() >= 10, "{e}");
    assert_eq!(e["plans_equal"], e["plans"], "{e}");
    assert!(c["ticks"].as_u64().unwrap() >= 500, "{c}");
    assert_eq!(c["commands_equal"], c["commands_recorded"], "{c}");
    assert_eq!(c["commands_replayed"], c["commands_recorded"], "{c}");
    assert_eq!(c["max_abs_diff_rad"], 0.0);

    // The e-stop is in the replayed inputs: latched, then released by a reset.
    let rec = Recording::read(&file).unwrap();
    let latches: Vec<(bool, u64)> = rec
        .inputs
        .iter()
        .filter_map(|(_, _, i)| match i {
            ReplayInput::Latch {
                latched,
                generation,
                ..
            } => Some((*latched, *generation)),
            _ => None,
        })
        .collect();
    assert!(latches.contains(&(true, 0)), "{latches:?}");
    assert!(latches.contains(&(false, 1)), "{latches:?}");
    // The tick that performed the stop action sent no command, live and replayed alike.
    assert!(
        c["ticks"].as_u64().unwrap() > c["commands_recorded"].as_u64().unwrap(),
        "{c}"
    );

    // The recorded plans alone (no model): the control loop reproduces too.
    let (out, r) = replay_cli(&file, dir.path(), &["--plans", "recorded"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(r["plans"], "recorded");
    assert!(r["engine"].is_null());
    assert_eq!(r["reproduced"], true, "{r}");
}

#[test]
fn a_changed_command_or_partner_frame_is_found_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = record(dir.path(), "run.mcap", 3.0, false);
    let rec = Recording::read(&file).unwrap();
    assert!(replay(&rec, PlanSource::Recorded).unwrap().reproduced);

    // One joint of one command off by 1e-9 rad.
    let mut changed = rec.clone();
    let (t, cmd) = changed.commands.iter_mut().nth(200).unwrap();
    let t = *t;
    cmd.0[3] += 1e-9;
    let r = replay(&changed, PlanSource::Recorded).unwrap();
    assert!(!r.reproduced);
    let first = r.control.first_difference.clone().unwrap();
    assert!(
        first.contains(&format!("{:.4}", t.as_secs_f64())) && first.contains("differs"),
        "{first}"
    );
    assert_eq!(
        r.control.commands_equal + 1,
        r.control.commands_recorded,
        "{:?}",
        r.control
    );

    // The partner frames the engine took from the 40th on, moved 0.3 m to the side: the plans
    // made after them differ (a millimetre can vanish in the motion tokens).
    let mut changed = rec.clone();
    for frame in changed
        .inputs
        .iter_mut()
        .filter_map(|(_, _, i)| match i {
            ReplayInput::EngineFrame { frame, .. } => Some(frame),
            _ => None,
        })
        .skip(40)
    {
        for p in &mut frame.positions {
            p.x += 0.3;
        }
    }
    let r = replay(&changed, PlanSource::Rerun).unwrap();
    assert!(!r.reproduced);
    let e = r.engine.unwrap();
    let first = e.first_difference.unwrap();
    assert!(first.contains("frames differ"), "{first}");
    assert!(e.plans_equal < e.plans, "{} of {}", e.plans_equal, e.plans);
    // The plans before the changed frame are still the recorded ones.
    assert!(e.plans_equal >= 1, "{}", e.plans_equal);
}

#[test]
fn a_recording_cut_short_by_sigkill_replays_up_to_its_cut() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("killed.mcap");
    let mut child = Command::new(symoflow_bin())
        .args([
            "run",
            "--config",
            path_str(&mock_config()),
            "--duration",
            "60",
            "--record",
            path_str(&file),
            "--quiet",
        ])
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
    let (out, r) = replay_cli(&file, dir.path(), &[]);
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(r["reproduced"], true, "{r}");
    assert!(r["cut_short"].is_string(), "{r}");
    let span = r["duration_s"].as_f64().unwrap();
    assert!(
        span > killed_after - 2.0,
        "{span} s replayed of {killed_after} s"
    );
    assert!(
        r["control"]["commands_equal"].as_u64().unwrap() > 100,
        "{r}"
    );
}

#[test]
fn replay_refuses_a_missing_file_and_a_file_that_is_not_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let out = symoflow(&["replay", "/nonexistent/run.mcap"], dir.path());
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/run.mcap") && err.contains("cannot read"),
        "{err}"
    );
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not MCAP").unwrap();
    let out = symoflow(&["replay", path_str(&junk)], dir.path());
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("junk.mcap"), "{err}");
    let out = symoflow(&["replay", path_str(&junk), "--plans", "guess"], dir.path());
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("rerun") && err.contains("recorded"), "{err}");
}

/// Frames and size of a video, read back by imageio (the venv's).
fn video_frames(path: &Path) -> (usize, usize, usize) {
    let out = Command::new(symoflow_tests::venv_python())
        .args([
            "-c",
            "import sys, imageio.v3 as iio; v = iio.imread(sys.argv[1]); print(*v.shape[:3])",
            path_str(path),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Vec<usize> = String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    (v[0], v[1], v[2])
}

#[test]
fn render_writes_a_video_of_a_recording_even_one_cut_short() {
    let dir = tempfile::tempdir().unwrap();
    let file = record(dir.path(), "run.mcap", 3.0, false);
    let video = dir.path().join("out/run.mp4");
    let out = symoflow(
        &[
            "render",
            path_str(&file),
            "--out",
            path_str(&video),
            "--fps",
            "10",
        ],
        dir.path(),
    );
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains(path_str(&video)));
    let (frames, h, w) = video_frames(&video);
    // ~3 s at 10 frames/s of the robot's measured joints, 640 x 480.
    assert!((25..=35).contains(&frames), "{frames} frames");
    assert_eq!((h, w), (480, 640));

    // The same recording cut in the middle of a chunk: the video covers what is left.
    let bytes = std::fs::read(&file).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let video = dir.path().join("cut.gif");
    let out = symoflow(
        &[
            "render",
            path_str(&cut),
            "--out",
            path_str(&video),
            "--fps",
            "10",
        ],
        dir.path(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (cut_frames, _, _) = video_frames(&video);
    assert!(
        cut_frames >= 5 && cut_frames < frames,
        "{cut_frames} of {frames}"
    );

    // Not a recording: refused by name, nothing written.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"nope").unwrap();
    let out = symoflow(&["render", path_str(&junk)], dir.path());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("junk.mcap"), "{err}");
    assert!(!dir.path().join("junk.mp4").exists());
}
