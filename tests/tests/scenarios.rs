//! End-to-end scenarios: the daemon (`symoflow run`, the shipped model) and the MuJoCo sidecar
//! as separate processes on real buses, the partner played by the sidecar on simulation time
//! and published to the daemon over zenoh, each judged by what MuJoCo measured (the sidecar's
//! report), not by the daemon's own counters.
//!
//! Every wait has a timeout; the sidecar needs the project's venv (`scripts/setup-python.sh`):
//! without it these tests fail and say so, they are never skipped.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use symoflow_drivers::zenoh::free_loopback_port;

mod sidecar_common;
use sidecar_common::{Sidecar, repo_root};

/// How long the daemon runs in each scenario (simulation time follows it in lock-step).
const RUN_S: f64 = 9.0;
/// The daemon must exit within this much more than its `--duration`.
const EXIT_GRACE: Duration = Duration::from_secs(60);
/// The partner's first frame, s of simulation time (the robot holds still until then).
const PARTNER_START_S: f64 = 1.0;
/// The reaction must start within this long of the partner's cue (the benchmark's goal is
/// 0.3 s; this bound is what a user would call "it reacted").
const ONSET_BOUND_S: f64 = 1.0;
/// And it must be a real motion, not a twitch.
const REACTION_MIN_RAD: f64 = 0.2;
/// Worst joint's RMS of goal - present over the run.
const TRACKING_RMS_BOUND_RAD: f64 = 0.1;

#[derive(Clone, Copy)]
enum Bus {
    /// The OP3's Dynamixel protocol 2.0 bus on a pseudo-terminal.
    Dynamixel,
    /// JointState over zenoh (the sidecar's bridge, namespace /g1).
    Zenoh,
    /// The G1's MIT motors behind four SLCAN adapters (can0..can3), each on a pseudo-terminal.
    Slcan,
}

const CAN_BUSES: [&str; 4] = ["can0", "can1", "can2", "can3"];

struct Spec {
    name: &'static str,
    robot: &'static str,
    bus: Bus,
    partner: &'static str,
    prompt: &'static str,
    position_m: [f64; 3],
    /// The cue frame of the bundled clip (daemon/configs/partners/SOURCE.txt).
    cue_frame: usize,
    allowed_contact: &'static [&'static str],
}

struct Outcome {
    sidecar: Value,
    daemon: Value,
    status: ExitStatus,
    stdout: String,
    dir: tempfile::TempDir,
}

fn partner_file(name: &str) -> PathBuf {
    repo_root().join("daemon/configs/partners").join(name)
}

fn can_link(dir: &Path, bus: &str) -> PathBuf {
    dir.join(format!("{bus}-link"))
}

fn daemon_config(spec: &Spec, link: &Path, port: u16) -> String {
    let [x, y, z] = spec.position_m;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let driver = match spec.bus {
        Bus::Dynamixel => format!(
            "kind = \"dynamixel\"\nport = \"{}\"\nstop_action = \"disable_torque\"\n",
            link.display()
        ),
        Bus::Zenoh => format!(
            "kind = \"zenoh\"\nnamespace = \"/{}\"\nencoding = \"cdr\"\n\
             session = {{ connect = [\"{endpoint}\"] }}\nstop_action = \"damp\"\n",
            spec.robot
        ),
        Bus::Slcan => {
            let dir = link.parent().unwrap();
            let mut t = "kind = \"can\"\ntransport = \"slcan\"\nslcan_baud_rate = 115200\n\
                         stop_action = \"damp\"\n\n[driver.buses]\n"
                .to_owned();
            for bus in CAN_BUSES {
                t.push_str(&format!("{bus} = \"{}\"\n", can_link(dir, bus).display()));
            }
            t
        }
    };
    format!(
        "[robot]\nname = \"{robot}\"\nmode = \"upper_body\"\n\n\
         [partner]\nsource = \"zenoh\"\nposition_m = [{x}, {y}, {z}]\nyaw_rad = {yaw}\n\
         face_robot = true\n\n[partner.zenoh]\nconnect = [\"{endpoint}\"]\n\n\
         [model]\nprompt = \"{prompt}\"\n\n[control]\nrate_hz = 100\n\n[driver]\n{driver}",
        robot = spec.robot,
        yaw = std::f64::consts::PI,
        prompt = spec.prompt,
    )
}

fn run(spec: &Spec) -> Outcome {
    let dir = tempfile::tempdir().unwrap();
    let port = free_loopback_port().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let link = dir.path().join("bus");
    let ready = dir.path().join("ready");
    let [x, y, z] = spec.position_m;
    let mut args: Vec<String> = [
        "--robot",
        spec.robot,
        "--scene",
        "fixed",
        "--lock-step",
        "--steps-per-sync",
        "5",
    ]
    .iter()
    .map(|s| (*s).to_owned())
    .collect();
    match spec.bus {
        Bus::Dynamixel => {
            args.extend(["--dynamixel-pty".into(), link.display().to_string()]);
            args.extend(["--partner-listen".into(), endpoint.clone()]);
        }
        Bus::Zenoh => args.extend([
            "--zenoh".into(),
            "--zenoh-listen".into(),
            endpoint.clone(),
            "--zenoh-namespace".into(),
            format!("/{}", spec.robot),
            "--zenoh-feedback-encoding".into(),
            "cdr".into(),
        ]),
        Bus::Slcan => {
            for bus in CAN_BUSES {
                args.extend([
                    "--slcan".into(),
                    format!("{bus}={}", can_link(dir.path(), bus).display()),
                ]);
            }
            args.extend(["--partner-listen".into(), endpoint.clone()]);
        }
    }
    args.extend([
        "--partner-file".into(),
        partner_file(spec.partner).display().to_string(),
        "--partner-position".into(),
        format!("{x},{y},{z}"),
        "--partner-yaw".into(),
        std::f64::consts::PI.to_string(),
        "--partner-start-s".into(),
        PARTNER_START_S.to_string(),
        "--cue-frame".into(),
        spec.cue_frame.to_string(),
        "--ready-file".into(),
        ready.display().to_string(),
    ]);
    for c in spec.allowed_contact {
        args.extend(["--allowed-contact".into(), (*c).to_owned()]);
    }
    let sidecar = Sidecar::spawn(dir.path(), &args, &ready);

    let config = dir.path().join(format!("{}.toml", spec.name));
    std::fs::write(&config, daemon_config(spec, &link, port)).unwrap();
    let report = dir.path().join("daemon.json");
    let runtime = dir.path().join("run");
    std::fs::create_dir_all(&runtime).unwrap();
    let stdout_path = dir.path().join("daemon.stdout");
    let stderr_path = dir.path().join("daemon.stderr");
    let mut daemon = Command::new(symoflow_tests::symoflow_bin())
        .args(["run", "--config"])
        .arg(&config)
        .args(["--duration", &RUN_S.to_string(), "--report"])
        .arg(&report)
        .env("SYMOFLOW_RUNTIME_DIR", &runtime)
        .env_remove("SYMOFLOW_MODEL")
        .stdout(std::fs::File::create(&stdout_path).unwrap())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .stdin(Stdio::null())
        .spawn()
        .expect("start the daemon (cargo build --workspace --all-targets)");
    let deadline = Instant::now() + Duration::from_secs_f64(RUN_S) + EXIT_GRACE;
    let status = loop {
        if let Some(status) = daemon.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = daemon.kill();
            panic!(
                "{}: the daemon did not exit within {:?} of its duration: {}",
                spec.name,
                EXIT_GRACE,
                std::fs::read_to_string(&stderr_path).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let stdout = std::fs::read_to_string(&stdout_path).unwrap_or_default();
    let stderr = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    let sidecar = sidecar.stop();
    let daemon: Value = match std::fs::read_to_string(&report) {
        Ok(text) => serde_json::from_str(&text).unwrap(),
        Err(e) => panic!(
            "{}: no daemon report ({e}); status {status}\n{stdout}\n{stderr}",
            spec.name
        ),
    };
    eprintln!("{}: daemon {status}\n{stdout}", spec.name);
    Outcome {
        sidecar,
        daemon,
        status,
        stdout,
        dir,
    }
}

fn f(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

/// What every scenario must show, from the sidecar's report.
fn assert_common(spec: &Spec, o: &Outcome) {
    let s = &o.sidecar;
    let p = &s["partner"];
    let sep = &p["separation"];
    eprintln!(
        "{}: cue {:.3} s, onset {} (latency {} s, joint {}), motion after cue {:.3} rad, \
         before cue {:.3} rad; separation min {} m ({}), excluding allowed {} m ({}); contacts {}; \
         limit violations {}, self collisions {}, tracking RMS max {} rad",
        spec.name,
        f(&p["cue_s"], "cue_s"),
        p["reaction_onset_s"],
        p["reaction_latency_s"],
        p["reaction_onset_joint"],
        f(&p["robot_max_motion_after_cue_rad"], "motion"),
        f(&p["robot_motion_in_second_before_cue_rad"], "pre-cue motion"),
        sep["min_m"],
        sep["min_pair"],
        sep["min_excluding_allowed_m"],
        sep["min_excluding_allowed_pair"],
        p["contacts"],
        s["limit_violations"],
        s["self_collision_contacts"],
        s["tracking_rms_error_rad_max"],
    );
    assert!(
        o.status.success(),
        "{}: daemon exit {}: {}",
        spec.name,
        o.status,
        o.stdout
    );
    assert_eq!(o.daemon["exit"], "stopped", "{}: {}", spec.name, o.stdout);
    // The partner the sidecar played reached the daemon, every frame of it.
    let published = p["published"].as_u64().unwrap();
    assert!(published > 150, "{}: {published} frames published", spec.name);
    let received = o.daemon["input"]["received"].as_u64().unwrap();
    assert!(
        received + 2 >= published && received <= published,
        "{}: the daemon received {received} of the {published} frames the sidecar published",
        spec.name
    );
    // At most the frame in flight when the daemon stopped is not ingested yet; none dropped.
    let ingested = o.daemon["input"]["ingested"].as_u64().unwrap();
    assert!(ingested + 1 >= received, "{}: {ingested} of {received} ingested", spec.name);
    // Physics: no joint past its range, the robot never hit itself, goals were tracked.
    assert_eq!(s["limit_violations"], 0, "{}", spec.name);
    assert_eq!(
        s["self_collision_contacts"], 0,
        "{}: self collisions {}; of the commanded pose: {}",
        spec.name, s["self_collision_pairs"], s["commanded_pose"]
    );
    let rms = f(&s["tracking_rms_error_rad_max"], "tracking");
    let worst: Vec<String> = s["joints"]
        .as_object()
        .unwrap()
        .iter()
        .filter_map(|(name, j)| {
            let e = j["rms_error_rad"].as_f64()?;
            (e >= TRACKING_RMS_BOUND_RAD).then(|| format!("{name} {e:.3} (max {})", j["max_error_rad"]))
        })
        .collect();
    assert!(
        rms < TRACKING_RMS_BOUND_RAD,
        "{}: tracking RMS {rms}: {worst:?}",
        spec.name
    );
    // The separation rule: no contact but the allowed ones.
    assert_eq!(
        p["disallowed_contacts"], 0,
        "{}: contacts {}",
        spec.name, p["contacts"]
    );
    let other = f(&sep["min_excluding_allowed_m"], "separation");
    assert!(other > 0.0, "{}: {other}", spec.name);
    // The robot reacted, soon after the cue.
    let latency = f(&p["reaction_latency_s"], "reaction latency");
    assert!(
        (0.0..=ONSET_BOUND_S).contains(&latency),
        "{}: reaction {latency} s after the cue",
        spec.name
    );
    let moved = f(&p["robot_max_motion_after_cue_rad"], "motion");
    assert!(moved > REACTION_MIN_RAD, "{}: moved {moved} rad", spec.name);
    let _ = &o.dir;
}

#[test]
fn op3_over_dynamixel_waves_back_at_a_replayed_wave() {
    let spec = Spec {
        name: "op3-dynamixel-wave",
        robot: "op3",
        bus: Bus::Dynamixel,
        partner: "wave.npy",
        prompt: "One person waves, and the other waves back.",
        position_m: [1.2, 0.0, 0.0],
        cue_frame: 43,
        allowed_contact: &["r_el_link:right_wrist"],
    };
    let o = run(&spec);
    assert_common(&spec, &o);
    // The Dynamixel bus was clean.
    let packets = &o.sidecar["packets"];
    assert_eq!(packets["crc_errors"], 0);
    assert_eq!(packets["unknown_id"], 0);
    assert!(packets["sync_goal_writes"].as_u64().unwrap() as f64 > RUN_S * 100.0 * 0.8);
}

#[test]
fn g1_over_zenoh_shakes_a_replayed_hand() {
    let spec = Spec {
        name: "g1-zenoh-handshake",
        robot: "g1",
        bus: Bus::Zenoh,
        partner: "handshake.npy",
        prompt: "Two people shake hands.",
        position_m: [1.0, 0.0, 0.0],
        cue_frame: 33,
        allowed_contact: &[
            "right_wrist_yaw_link:right_wrist",
            "right_elbow_link:right_wrist",
        ],
    };
    let o = run(&spec);
    assert_common(&spec, &o);
    assert_eq!(o.sidecar["zenoh"]["decode_errors"], 0);
}

#[test]
fn g1_over_zenoh_never_touches_a_punching_partner() {
    let spec = Spec {
        name: "g1-zenoh-punch",
        robot: "g1",
        bus: Bus::Zenoh,
        partner: "punch.npy",
        prompt: "One person throws a punch with the right fist and the other person dodges it.",
        position_m: [1.1, 0.0, 0.0],
        cue_frame: 40,
        allowed_contact: &[],
    };
    let o = run(&spec);
    assert_common(&spec, &o);
    assert_eq!(o.sidecar["partner"]["contacts"], serde_json::json!([]));
}

#[test]
fn g1_over_slcan_mit_motors_shakes_a_replayed_hand() {
    let spec = Spec {
        name: "g1-slcan-handshake",
        robot: "g1",
        bus: Bus::Slcan,
        partner: "handshake.npy",
        prompt: "Two people shake hands.",
        position_m: [1.0, 0.0, 0.0],
        cue_frame: 33,
        allowed_contact: &[
            "right_wrist_yaw_link:right_wrist",
            "right_elbow_link:right_wrist",
        ],
    };
    let o = run(&spec);
    assert_common(&spec, &o);
    let buses = o.sidecar["can_buses"].as_object().unwrap();
    assert_eq!(buses.len(), 4, "{buses:?}");
    for (bus, b) in buses {
        assert_eq!(b["unknown_motor"], 0, "{bus}");
        assert!(b["slcan"]["frames"].as_u64().unwrap_or(0) > 0, "{bus}: {b}");
    }
    for (motor, t) in o.sidecar["motor_timeouts"].as_object().unwrap() {
        assert_eq!(t["tripped"], 0, "motor {motor} timed out");
    }
}
