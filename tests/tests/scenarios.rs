//! End-to-end scenarios: the daemon (`symoflow run`, the shipped model) and the MuJoCo sidecar
//! as separate processes on real buses, the partner played by the sidecar on simulation time
//! and published to the daemon over zenoh, each judged by what MuJoCo measured (the sidecar's
//! report), not by the daemon's own counters.
//!
//! Every wait has a timeout; the sidecar needs the project's venv (`scripts/setup-python.sh`):
//! without it these tests fail and say so, they are never skipped.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use glam::Vec3;
use serde_json::Value;
use symoflow_daemon::input::natnet::decode::{
    BonePoses, ModelDefinitions, NAT_CONNECT, NAT_REQUEST_MODELDEF, NatNetVersion, ServerInfo,
    split_message,
};
use symoflow_daemon::input::natnet::encode::{
    encode_frame, encode_model_definitions, encode_server_info,
};
use symoflow_daemon::input::natnet::from_smpl::{motive_description, motive_pose, skeleton_frame};
use symoflow_daemon::input::zenoh::decode_partner_message;
use symoflow_drivers::zenoh::free_loopback_port;
use symoflow_drivers::zenoh::{ZenohSessionConfig, ZenohSubscriber};
use symoflow_motion::frames::zup_to_yup;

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
/// The G1 in MuJoCo touches itself (a wrist against a hip or the pelvis) in at most this share
/// of the physics steps: an open finding, bounded here so that it cannot grow unseen. Measured
/// with the 4 cm self-collision margin: 0 to 51 of ~4500 steps per 9 s run (1.1 % at worst)
/// over zenoh and SLCAN; the commanded poses never touch (asserted: 0). A larger margin
/// removes the contacts (10 cm: none in 4 runs) but makes the retargeter jitter on the
/// DeepMimic walk (retarget/tests/real_mocap.rs); the fix belongs with self-collision
/// avoidance that knows the tracking error.
const G1_SELF_CONTACT_STEP_FRACTION: f64 = 0.03;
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
    /// More sidecar options (fault injection).
    sidecar_args: Vec<String>,
    /// More `[model]` keys, and more tables at the end of the daemon config (`ENDPOINT`: the
    /// sidecar's zenoh endpoint).
    model_toml: String,
    extra_toml: String,
    run_s: f64,
    /// How the partner reaches the daemon.
    partner_via: PartnerVia,
    /// Every zenoh session (the sidecar's, the daemon's) goes through this router instead of
    /// peer to peer; the daemon's sessions in client mode.
    router: Option<String>,
    /// The sidecar plays (and publishes) the partner; off: a second robot's sidecar, which
    /// only simulates its robot while another sidecar publishes the person.
    sidecar_partner: bool,
}

#[derive(Clone, Copy, PartialEq)]
enum PartnerVia {
    /// The sidecar's zenoh skeleton messages, straight to the daemon.
    Zenoh,
    /// OptiTrack NatNet: a Motive stand-in relays each of the sidecar's frames (unicast UDP).
    NatNet,
}

impl Spec {
    /// A scenario of `robot` on `bus` reacting to a bundled partner clip.
    fn new(
        name: &'static str,
        robot: &'static str,
        bus: Bus,
        partner: &'static str,
        prompt: &'static str,
        cue_frame: usize,
    ) -> Self {
        Self {
            name,
            robot,
            bus,
            partner,
            prompt,
            position_m: [1.2, 0.0, 0.0],
            cue_frame,
            allowed_contact: &[],
            sidecar_args: Vec::new(),
            model_toml: String::new(),
            extra_toml: String::new(),
            run_s: RUN_S,
            partner_via: PartnerVia::Zenoh,
            router: None,
            sidecar_partner: true,
        }
    }

    fn op3_wave(name: &'static str) -> Self {
        Self {
            allowed_contact: &["r_el_link:right_wrist"],
            ..Self::new(
                name,
                "op3",
                Bus::Dynamixel,
                "wave.npy",
                "One person waves, and the other waves back.",
                43,
            )
        }
    }

    fn g1_handshake(name: &'static str, bus: Bus) -> Self {
        Self {
            position_m: [1.0, 0.0, 0.0],
            allowed_contact: &[
                "right_wrist_yaw_link:right_wrist",
                "right_elbow_link:right_wrist",
            ],
            ..Self::new(
                name,
                "g1",
                bus,
                "handshake.npy",
                "Two people shake hands.",
                33,
            )
        }
    }

    fn sidecar(mut self, args: &[&str]) -> Self {
        self.sidecar_args
            .extend(args.iter().map(|a| (*a).to_owned()));
        self
    }
}

struct Outcome {
    spec: Spec,
    /// NatNet frames the relay sent to the daemon (0 without it).
    relayed: u64,
    /// The sidecar's report (None: the scenario killed it).
    sidecar: Option<Value>,
    daemon: Value,
    status: ExitStatus,
    stdout: String,
    /// Where the scenario's files are (kept until the outcome is dropped).
    dir: tempfile::TempDir,
}

impl Outcome {
    fn sidecar(&self) -> &Value {
        self.sidecar.as_ref().expect("the sidecar's report")
    }
}

fn partner_file(name: &str) -> PathBuf {
    repo_root().join("daemon/configs/partners").join(name)
}

fn can_link(dir: &Path, bus: &str) -> PathBuf {
    dir.join(format!("{bus}-link"))
}

fn daemon_config(spec: &Spec, link: &Path, endpoint: &str, natnet_port: u16) -> String {
    let [x, y, z] = spec.position_m;
    let (endpoint, mode) = match &spec.router {
        Some(r) => (r.as_str(), "mode = \"client\", "),
        None => (endpoint, ""),
    };
    let place = format!(
        "position_m = [{x}, {y}, {z}]\nyaw_rad = {}\nface_robot = true\n",
        std::f64::consts::PI
    );
    let driver = match spec.bus {
        Bus::Dynamixel => format!(
            "kind = \"dynamixel\"\nport = \"{}\"\nstop_action = \"disable_torque\"\n",
            link.display()
        ),
        Bus::Zenoh => format!(
            "kind = \"zenoh\"\nnamespace = \"/{}\"\nencoding = \"cdr\"\n\
             session = {{ {mode}connect = [\"{endpoint}\"] }}\nstop_action = \"damp\"\n",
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
    let source = match spec.partner_via {
        PartnerVia::Zenoh => format!(
            "source = \"zenoh\"\n{place}\n[partner.zenoh]\n{}connect = [\"{endpoint}\"]\n",
            if mode.is_empty() {
                ""
            } else {
                "mode = \"client\"\n"
            }
        ),
        PartnerVia::NatNet => format!(
            "source = \"natnet\"\n{place}\n[partner.natnet]\nserver = \"127.0.0.1\"\n\
             local = \"127.0.0.1\"\ncommand_port = {natnet_port}\ntransport = \"unicast\"\n\
             up_axis = \"y\"\nbone_poses = \"global\"\nskeleton = \"Partner\"\n"
        ),
    };
    format!(
        "[robot]\nname = \"{robot}\"\nmode = \"upper_body\"\n\n\
         [partner]\n{source}\n\
         [model]\nprompt = \"{prompt}\"\n{model}\n[control]\nrate_hz = 100\n\n[driver]\n{driver}\n\
         {extra}",
        robot = spec.robot,
        prompt = spec.prompt,
        model = spec.model_toml,
        extra = spec
            .extra_toml
            .replace("ENDPOINT", endpoint)
            .replace("MODE", mode),
    )
}

/// A Motive stand-in fed by the sidecar: every skeleton message the sidecar publishes on zenoh
/// goes out at once as one NatNet 4.1 frame (skeleton "Partner", global bone poses) to the
/// client that pinged it, so the partner keeps the sidecar's clock. It answers pings and
/// model-definition requests as Motive does.
struct NatNetRelay {
    command_port: u16,
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl NatNetRelay {
    fn start(zenoh_port: u16) -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(1)))
            .unwrap();
        let command_port = socket.local_addr().unwrap().port();
        let stop = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let (st, se) = (stop.clone(), sent.clone());
        let thread = std::thread::spawn(move || relay(socket, zenoh_port, &st, &se));
        Self {
            command_port,
            stop,
            sent,
            thread: Some(thread),
        }
    }

    fn stop(mut self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
        self.sent.load(Ordering::Relaxed)
    }
}

impl Drop for NatNetRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn relay(socket: UdpSocket, zenoh_port: u16, stop: &AtomicBool, sent: &AtomicU64) {
    let version = NatNetVersion::new(4, 1);
    let session = ZenohSessionConfig::loopback_connector(zenoh_port)
        .open()
        .unwrap();
    let sub = ZenohSubscriber::declare(&session, "symoflow/partner/skeleton", 256).unwrap();
    let info = ServerInfo {
        app_name: "Motive".into(),
        app_version: [3, 1, 0, 0],
        natnet_version: version,
        clock_hz: Some(10_000_000),
        data_port: Some(1511),
        multicast: Some(false),
        multicast_group: Some([239, 255, 42, 99]),
    };
    let models = encode_model_definitions(
        &ModelDefinitions {
            marker_sets: vec!["all".into()],
            rigid_bodies: vec![],
            skeletons: vec![motive_description(1, "Partner", false)],
            other_count: 0,
        },
        version,
    );
    let mut client: Option<SocketAddr> = None;
    let mut buf = [0u8; 2048];
    let mut frame = 0i32;
    while !stop.load(Ordering::Relaxed) {
        while let Ok((n, from)) = socket.recv_from(&mut buf) {
            match split_message(&buf[..n]) {
                Ok((NAT_CONNECT, _)) => {
                    client = Some(from);
                    let _ = socket.send_to(&encode_server_info(&info), from);
                }
                Ok((NAT_REQUEST_MODELDEF, _)) => {
                    let _ = socket.send_to(&models, from);
                }
                _ => {}
            }
        }
        while let Ok(Some(p)) = sub.recv_timeout(Duration::from_millis(1)) {
            // Broken messages (the garbage scenario's) are not a Motive's to send.
            let Ok(m) = decode_partner_message(&p.payload) else {
                continue;
            };
            let Ok(joints): Result<[[f32; 3]; 22], _> = m.joints.try_into() else {
                continue;
            };
            let pose = joints.map(|[x, y, z]| zup_to_yup(Vec3::new(x, y, z)));
            let Some(to) = client else { continue };
            let data = skeleton_frame(
                frame,
                m.stamp_s,
                vec![motive_pose(1, &pose, BonePoses::Global, 0.0)],
            );
            frame += 1;
            if socket.send_to(&encode_frame(&data, version), to).is_ok() {
                sent.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// A scenario in progress: the sidecar and the daemon running.
struct Running {
    spec: Spec,
    relay: Option<NatNetRelay>,
    dir: tempfile::TempDir,
    sidecar: Option<Sidecar>,
    daemon: Child,
    started: Instant,
    config: PathBuf,
    report: PathBuf,
    runtime: PathBuf,
    stdout_path: PathBuf,
    stderr_path: PathBuf,
}

fn start(spec: Spec) -> Running {
    let dir = tempfile::tempdir().unwrap();
    let port = free_loopback_port().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let link = dir.path().join("bus");
    let ready = dir.path().join("ready");
    // The partner's publisher: its own session, listening (peer to peer) or at the router.
    let partner_session: Vec<String> = match &spec.router {
        Some(r) => vec!["--partner-connect".into(), r.clone()],
        None => vec!["--partner-listen".into(), endpoint.clone()],
    };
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
            if spec.sidecar_partner {
                args.extend(partner_session.clone());
            }
        }
        Bus::Zenoh => args.extend([
            "--zenoh".into(),
            if spec.router.is_some() {
                "--zenoh-connect".into()
            } else {
                "--zenoh-listen".into()
            },
            spec.router.clone().unwrap_or_else(|| endpoint.clone()),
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
            if spec.sidecar_partner {
                args.extend(partner_session.clone());
            }
        }
    }
    if spec.sidecar_partner {
        args.extend(partner_args(&spec));
    }
    args.extend(["--ready-file".into(), ready.display().to_string()]);
    for c in spec.allowed_contact.iter().filter(|_| spec.sidecar_partner) {
        args.extend(["--allowed-contact".into(), (*c).to_owned()]);
    }
    args.extend(spec.sidecar_args.iter().cloned());
    let sidecar = Sidecar::spawn(dir.path(), &args, &ready);
    start_daemon(spec, dir, sidecar, port, &link)
}

/// The sidecar's partner options (the file, its placement, its cue).
fn partner_args(spec: &Spec) -> Vec<String> {
    let [x, y, z] = spec.position_m;
    vec![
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
    ]
}

fn start_daemon(
    spec: Spec,
    dir: tempfile::TempDir,
    sidecar: Sidecar,
    port: u16,
    link: &Path,
) -> Running {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let relay = (spec.partner_via == PartnerVia::NatNet).then(|| NatNetRelay::start(port));
    let natnet_port = relay.as_ref().map_or(0, |r| r.command_port);
    let config = dir.path().join(format!("{}.toml", spec.name));
    std::fs::write(&config, daemon_config(&spec, link, &endpoint, natnet_port)).unwrap();
    let report = dir.path().join("daemon.json");
    let runtime = dir.path().join("run");
    std::fs::create_dir_all(&runtime).unwrap();
    let stdout_path = dir.path().join("daemon.stdout");
    let stderr_path = dir.path().join("daemon.stderr");
    let daemon = Command::new(symoflow_tests::symoflow_bin())
        .args(["run", "--config"])
        .arg(&config)
        .args(["--duration", &spec.run_s.to_string(), "--report"])
        .arg(&report)
        .arg("--record")
        .arg(dir.path().join(RECORDING))
        .env("SYMOFLOW_RUNTIME_DIR", &runtime)
        .env_remove("SYMOFLOW_MODEL")
        .stdout(std::fs::File::create(&stdout_path).unwrap())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .stdin(Stdio::null())
        .spawn()
        .expect("start the daemon (cargo build --workspace --all-targets)");
    Running {
        spec,
        relay,
        dir,
        sidecar: Some(sidecar),
        daemon,
        started: Instant::now(),
        config,
        report,
        runtime,
        stdout_path,
        stderr_path,
    }
}

impl Running {
    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }

    /// Sleeps until `s` seconds after the daemon started.
    fn sleep_until(&self, s: f64) {
        let at = self.started + Duration::from_secs_f64(s);
        if let Some(left) = at.checked_duration_since(Instant::now()) {
            std::thread::sleep(left);
        }
    }

    /// Waits (bounded) for the daemon to exit.
    fn wait_daemon(&mut self, within: Duration) -> ExitStatus {
        let deadline = Instant::now() + within;
        loop {
            if let Some(status) = self.daemon.try_wait().unwrap() {
                return status;
            }
            if Instant::now() > deadline {
                let _ = self.daemon.kill();
                panic!(
                    "{}: the daemon did not exit within {within:?}: {}",
                    self.spec.name,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A signal to a child (`kill -SIG pid`).
    fn signal(pid: u32, sig: &str) {
        let ok = Command::new("kill")
            .args([format!("-{sig}"), pid.to_string()])
            .status()
            .unwrap();
        assert!(ok.success(), "kill -{sig} {pid}");
    }

    fn symoflow(&self, args: &[&str]) -> std::process::Output {
        Command::new(symoflow_tests::symoflow_bin())
            .args(args)
            .env("SYMOFLOW_RUNTIME_DIR", &self.runtime)
            .output()
            .unwrap()
    }

    /// Waits for the daemon to end its run, stops the sidecar, and reads both reports.
    fn finish(mut self) -> Outcome {
        let within = Duration::from_secs_f64(self.spec.run_s) + EXIT_GRACE;
        let status = self.wait_daemon(within);
        self.collect(status)
    }

    fn collect(mut self, status: ExitStatus) -> Outcome {
        let stdout = std::fs::read_to_string(&self.stdout_path).unwrap_or_default();
        let stderr = self.stderr();
        let sidecar = self.sidecar.take().map(Sidecar::stop);
        let relayed = self.relay.take().map_or(0, NatNetRelay::stop);
        let daemon: Value = match std::fs::read_to_string(&self.report) {
            Ok(text) => serde_json::from_str(&text).unwrap(),
            Err(e) => panic!(
                "{}: no daemon report ({e}); status {status}\n{stdout}\n{stderr}",
                self.spec.name
            ),
        };
        eprintln!("{}: daemon {status}\n{stdout}", self.spec.name);
        write_figures(&self.spec, sidecar.as_ref(), &daemon);
        let _ = &self.config;
        Outcome {
            spec: self.spec,
            relayed,
            sidecar,
            daemon,
            status,
            stdout,
            dir: self.dir,
        }
    }
}

/// With `SYMOFLOW_SCENARIO_FIGURES=DIR` (scripts/bench-scenarios.sh), each scenario writes
/// its figures to `DIR/<name>.json`: the benchmark's numbers, never asserted on.
fn write_figures(spec: &Spec, sidecar: Option<&Value>, daemon: &Value) {
    let Some(dir) = std::env::var_os("SYMOFLOW_SCENARIO_FIGURES") else {
        return;
    };
    let dir = PathBuf::from(dir);
    std::fs::create_dir_all(&dir).unwrap();
    let uptime = daemon["uptime_s"].as_f64().unwrap_or(f64::NAN);
    let episodes: u64 = daemon["control"]["safety"]["interventions"]
        .as_object()
        .map_or(0, |m| {
            m.values().filter_map(|v| v["episodes"].as_u64()).sum()
        });
    let side = sidecar.cloned().unwrap_or(Value::Null);
    let figures = serde_json::json!({
        "scenario": spec.name,
        "robot": spec.robot,
        "partner": spec.partner,
        "reaction_latency_s": side["partner"]["reaction_latency_s"],
        "robot_motion_in_second_before_cue_rad": side["partner"]["robot_motion_in_second_before_cue_rad"],
        "command_latency_ms": daemon["control"]["command_latency_ms"],
        "missed_ticks": daemon["control"]["missed_ticks"],
        "ticks": daemon["control"]["ticks"],
        "interventions_per_minute": episodes as f64 * 60.0 / uptime,
        "interventions": daemon["control"]["safety"]["interventions"],
        "hop_ms": daemon["engine"]["hop_ms"],
        "overruns": daemon["engine"]["overruns"],
        "sidecar_real_time_factor": side["real_time_factor"],
        "min_separation_m": side["partner"]["separation"]["min_m"],
        "tracking_rms_error_rad_max": side["tracking_rms_error_rad_max"],
        "self_collision_steps": side["self_collision_steps"],
        "physics_steps": side["physics_steps"],
        "limit_violations": side["limit_violations"],
    });
    std::fs::write(
        dir.join(format!("{}.json", spec.name)),
        serde_json::to_string_pretty(&figures).unwrap(),
    )
    .unwrap();
}

fn run(spec: Spec) -> Outcome {
    start(spec).finish()
}

fn f(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

/// The sidecar's intervals of commanded motion (goals changing), s of simulation time.
fn moving_intervals(sidecar: &Value) -> Vec<(f64, f64)> {
    sidecar["commands"]["moving_intervals_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (f(&p[0], "interval"), f(&p[1], "interval")))
        .collect()
}

/// The number of driven joints over time: (s, count) whenever it changed.
fn driven_timeline(sidecar: &Value) -> Vec<(f64, u64)> {
    sidecar["commands"]["driven_joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (f(&p[0], "time"), p[1].as_u64().unwrap()))
        .collect()
}

/// The robot was safe, whatever happened: no joint past its range, no self-collision, goals
/// tracked, no contact with the person but the allowed ones.
fn assert_safe(o: &Outcome) {
    let name = o.spec.name;
    let s = o.sidecar();
    let p = &s["partner"];
    assert_eq!(s["limit_violations"], 0, "{name}");
    // The commanded pose never touches itself (the retargeter's self-collision avoidance and
    // the supervisor's limits).
    assert_eq!(
        s["commanded_pose"]["self_collision_checks"], 0,
        "{name}: the commanded pose collided: {}",
        s["commanded_pose"]
    );
    // The simulated robot: the OP3 never; the G1's wrists still brush its hips or pelvis now
    // and then (the command keeps 4 cm, the arms' tracking error exceeds it when they swing
    // past: an open finding, bounded by G1_SELF_CONTACT_STEP_FRACTION).
    let steps = s["physics_steps"].as_u64().unwrap() as f64;
    let touching = s["self_collision_steps"].as_u64().unwrap() as f64;
    let allowed = if o.spec.robot == "g1" {
        G1_SELF_CONTACT_STEP_FRACTION * steps
    } else {
        0.0
    };
    eprintln!(
        "{name}: self-contact in {touching} of {steps} physics steps ({:?})",
        s["self_collision_pairs"]
    );
    assert!(
        touching <= allowed,
        "{name}: self collisions in {touching} of {steps} steps: {}; of the commanded pose: {}",
        s["self_collision_pairs"],
        s["commanded_pose"]
    );
    let rms = f(&s["tracking_rms_error_rad_max"], "tracking");
    let worst: Vec<String> = s["joints"]
        .as_object()
        .unwrap()
        .iter()
        .filter_map(|(joint, j)| {
            let e = j["rms_error_rad"].as_f64()?;
            (e >= TRACKING_RMS_BOUND_RAD)
                .then(|| format!("{joint} {e:.3} (max {})", j["max_error_rad"]))
        })
        .collect();
    assert!(
        rms < TRACKING_RMS_BOUND_RAD,
        "{name}: tracking RMS {rms}: {worst:?}"
    );
    assert_eq!(
        p["disallowed_contacts"], 0,
        "{name}: contacts {}",
        p["contacts"]
    );
    let other = f(&p["separation"]["min_excluding_allowed_m"], "separation");
    assert!(other > 0.0, "{name}: {other}");
}

/// What every normal scenario must show, from the sidecar's report.
/// The daemon's recording of every scenario, in its folder.
const RECORDING: &str = "daemon.mcap";

/// `symoflow replay` of the scenario's recording reproduces every plan and command (the
/// measured states came from the simulator over the real bus).
fn assert_replays(o: &Outcome) {
    let file = o.dir.path().join(RECORDING);
    let report = o.dir.path().join("replay.json");
    let out = Command::new(symoflow_tests::symoflow_bin())
        .arg("replay")
        .arg(&file)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap_or_default())
        .unwrap_or(Value::Null);
    assert!(
        out.status.success() && r["reproduced"] == true,
        "{}: replay: {}\n{}\n{r}",
        o.spec.name,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        r["control"]["commands_equal"].as_u64().unwrap() > 100,
        "{r}"
    );
}

fn assert_common(o: &Outcome) {
    let name = o.spec.name;
    assert_replays(o);
    let s = o.sidecar();
    let p = &s["partner"];
    let sep = &p["separation"];
    eprintln!(
        "{name}: cue {:.3} s, onset {} (latency {} s, joint {}), motion after cue {:.3} rad, \
         before cue {:.3} rad; separation min {} m ({}), excluding allowed {} m ({}); contacts {}; \
         limit violations {}, self collisions {}, tracking RMS max {} rad",
        f(&p["cue_s"], "cue_s"),
        p["reaction_onset_s"],
        p["reaction_latency_s"],
        p["reaction_onset_joint"],
        f(&p["robot_max_motion_after_cue_rad"], "motion"),
        f(
            &p["robot_motion_in_second_before_cue_rad"],
            "pre-cue motion"
        ),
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
        "{name}: daemon exit {}: {}",
        o.status,
        o.stdout
    );
    assert_eq!(o.daemon["exit"], "stopped", "{name}: {}", o.stdout);
    // The partner the sidecar played reached the daemon, every frame of it.
    let published = p["published"].as_u64().unwrap();
    assert!(published > 150, "{name}: {published} frames published");
    let sent = published
        + p["corrupted"]
            .as_object()
            .map_or(0, |c| c.values().map(|v| v.as_u64().unwrap()).sum());
    // `received` counts the messages that decoded; the rest are decode drops.
    let received = o.daemon["input"]["received"].as_u64().unwrap()
        + o.daemon["input"]["drops"]["decode"].as_u64().unwrap();
    assert!(
        received + 2 >= sent && received <= sent,
        "{name}: the daemon received {received} of the {sent} messages the sidecar sent"
    );
    // At most the frames in flight when the daemon stopped are not ingested yet.
    let ingested = o.daemon["input"]["ingested"].as_u64().unwrap();
    // (The ingest resamples to 30 fps: a dropped frame's gap is filled, so up to `sent`.)
    assert!(
        ingested + 3 >= published && ingested <= sent,
        "{name}: {ingested} ingested of {published} good frames ({sent} sent)"
    );
    assert_safe(o);
    // The robot reacted, soon after the cue.
    let latency = f(&p["reaction_latency_s"], "reaction latency");
    assert!(
        (0.0..=ONSET_BOUND_S).contains(&latency),
        "{name}: reaction {latency} s after the cue"
    );
    let moved = f(&p["robot_max_motion_after_cue_rad"], "motion");
    assert!(moved > REACTION_MIN_RAD, "{name}: moved {moved} rad");
    let _ = &o.dir;
}

#[test]
fn op3_over_dynamixel_waves_back_at_a_replayed_wave() {
    let o = run(Spec::op3_wave("op3-dynamixel-wave"));
    assert_common(&o);
    // The Dynamixel bus was clean.
    let packets = &o.sidecar()["packets"];
    assert_eq!(packets["crc_errors"], 0);
    assert_eq!(packets["unknown_id"], 0);
    assert!(packets["sync_goal_writes"].as_u64().unwrap() as f64 > RUN_S * 100.0 * 0.8);
}

#[test]
fn g1_over_zenoh_shakes_a_replayed_hand() {
    let o = run(Spec::g1_handshake("g1-zenoh-handshake", Bus::Zenoh));
    assert_common(&o);
    assert_eq!(o.sidecar()["zenoh"]["decode_errors"], 0);
}

#[test]
fn g1_over_zenoh_never_touches_a_punching_partner() {
    let o = run(Spec {
        name: "g1-zenoh-punch",
        partner: "punch.npy",
        prompt: "One person throws a punch with the right fist and the other person dodges it.",
        position_m: [1.1, 0.0, 0.0],
        cue_frame: 40,
        allowed_contact: &[],
        ..Spec::g1_handshake("g1-zenoh-punch", Bus::Zenoh)
    });
    assert_common(&o);
    assert_eq!(o.sidecar()["partner"]["contacts"], serde_json::json!([]));
}

#[test]
fn g1_over_slcan_mit_motors_shakes_a_replayed_hand() {
    let o = run(Spec::g1_handshake("g1-slcan-handshake", Bus::Slcan));
    assert_common(&o);
    let s = o.sidecar();
    let buses = s["can_buses"].as_object().unwrap();
    assert_eq!(buses.len(), 4, "{buses:?}");
    for (bus, b) in buses {
        assert_eq!(b["unknown_motor"], 0, "{bus}");
        assert!(b["slcan"]["frames"].as_u64().unwrap_or(0) > 0, "{bus}: {b}");
    }
    for (motor, t) in s["motor_timeouts"].as_object().unwrap() {
        assert_eq!(t["tripped"], 0, "motor {motor} timed out");
    }
}

// Faults -------------------------------------------------------------------------------------

/// The partner's stream stops mid-motion: the robot holds its last command after the
/// watchdog's 500 ms, then its torque goes (damp, latched) after 3000 ms — on the simulation's
/// clock, within a few control periods.
#[test]
fn partner_stream_stops_the_robot_holds_then_damps() {
    const STOP_S: f64 = 4.0;
    let o = run(Spec {
        run_s: 9.0,
        ..Spec::op3_wave("fault-partner-stops").sidecar(&["--partner-stop-at-s", "4.0"])
    });
    let name = o.spec.name;
    let s = o.sidecar();
    assert_safe(&o);
    let stopped = f(&s["partner"]["stream_stopped_at_s"], "stream stop");
    assert!(
        (stopped - STOP_S).abs() < 0.05,
        "{name}: stopped at {stopped}"
    );
    // Commanded motion until the hold, none after.
    let moving = moving_intervals(s);
    let last_motion = moving.last().map_or(0.0, |m| m.1);
    eprintln!("{name}: moving {moving:?}, driven {:?}", driven_timeline(s));
    assert!(
        last_motion > STOP_S && last_motion <= STOP_S + 0.5 + 0.1,
        "{name}: goals last changed at {last_motion} s; the stream stopped at {STOP_S} s"
    );
    // Torque off (the OP3's damp) 3 s after the stream stopped, and not before.
    let off = driven_timeline(s)
        .into_iter()
        .find(|(t, n)| *t > 1.0 && *n == 0)
        .map(|(t, _)| t)
        .unwrap_or_else(|| panic!("{name}: the joints never lost torque"));
    assert!(
        (off - (STOP_S + 3.0)).abs() < 0.15,
        "{name}: torque off at {off} s, the stream stopped at {STOP_S} s"
    );
    let latch = &o.daemon["control"]["latch"];
    assert_eq!(latch["latched"], true, "{name}: {latch}");
    assert!(latch.to_string().contains("partner"), "{name}: {latch}");
    // The hold, the stop action and the latch replay tick for tick.
    assert_replays(&o);
}

/// Garbage in the partner stream (not JSON, a NaN, 21 joints, a 5 m jump, every 5th message):
/// each dropped and counted by reason, and the robot reacts and stays safe as without them.
#[test]
fn garbage_and_nan_partner_frames_are_dropped_and_the_robot_is_unaffected() {
    let o = run(Spec::op3_wave("fault-garbage").sidecar(&["--partner-corrupt-every", "5"]));
    let name = o.spec.name;
    assert_common(&o);
    let corrupted = &o.sidecar()["partner"]["corrupted"];
    let drops = &o.daemon["input"]["drops"];
    eprintln!("{name}: sent corrupted {corrupted}, daemon drops {drops}");
    let n = |k: &str| corrupted[k].as_u64().unwrap_or(0);
    assert!(
        n("not_json") > 5 && n("far_jump") > 5,
        "{name}: {corrupted}"
    );
    assert_eq!(
        drops["decode"].as_u64().unwrap(),
        n("not_json") + n("nan_token") + n("wrong_joint_count"),
        "{name}: {drops}"
    );
    assert_eq!(
        drops["jump"].as_u64().unwrap(),
        n("far_jump"),
        "{name}: {drops}"
    );
}

/// E-stop pressed over zenoh at a known simulation time: the goals stop changing within one
/// control period (plus the one command in flight), the latch holds while the button is
/// released, and motion resumes only after `symoflow reset`.
#[test]
fn estop_stops_the_robot_within_a_control_period_and_needs_a_reset() {
    const PRESS_S: f64 = 4.0;
    let mut spec = Spec::op3_wave("fault-estop").sidecar(&[
        "--estop-at-s",
        "4.0",
        "--estop-release-at-s",
        "4.5",
    ]);
    spec.run_s = 10.0;
    // The daemon's telemetry session carries the e-stop subscription.
    spec.extra_toml = "[telemetry]\nzenoh = { connect = [\"ENDPOINT\"] }\n".into();
    let running = start(spec);
    running.sleep_until(6.5);
    let reset = running.symoflow(&["reset", "--robot", "op3"]);
    let reset_out = String::from_utf8_lossy(&reset.stdout).into_owned()
        + &String::from_utf8_lossy(&reset.stderr);
    assert!(reset.status.success(), "reset: {reset_out}");
    let o = running.finish();
    let name = o.spec.name;
    let s = o.sidecar();
    assert_safe(&o);
    let pressed = f(&s["partner"]["estop_sent_at_s"], "e-stop");
    let moving = moving_intervals(s);
    eprintln!("{name}: reset said {reset_out:?}; moving {moving:?}");
    // The goals reach the pose they then hold within one control period (10 ms) of the
    // press, plus the one command already on its way when the press arrived.
    let response = &s["partner"]["estop_response"];
    let period = 0.01;
    let settled = f(&response["settled_after_s"], "e-stop response");
    assert!(
        settled <= 2.0 * period + 1e-6,
        "{name}: the goals settled {settled} s after the e-stop: {response}"
    );
    // And nothing moves until the reset (about 6.5 s).
    let stopped = moving
        .iter()
        .filter(|m| m.0 <= pressed)
        .map(|m| m.1)
        .fold(0.0, f64::max);
    assert!(
        stopped <= pressed + 0.1,
        "{name}: goals changed until {stopped} s, e-stop at {pressed} s"
    );
    let resumed = moving
        .iter()
        .find(|m| m.0 > pressed)
        .map(|m| m.0)
        .unwrap_or_else(|| panic!("{name}: no motion after the reset: {moving:?}"));
    assert!(
        resumed > PRESS_S + 2.0,
        "{name}: motion resumed at {resumed} s, before the reset (about 6.5 s)"
    );
    let latch = &o.daemon["control"]["latch"];
    assert_eq!(latch["latched"], false, "{name}: {latch}");
    assert_eq!(latch["trips"], 1, "{name}: {latch}");
    assert_eq!(latch["resets"], 1, "{name}: {latch}");
    // The hold, the stop action and the latch replay tick for tick.
    assert_replays(&o);
}

/// The sidecar (the robot's bus) dies mid-motion: the daemon reports a driver fault, reaches its
/// safe state and exits with status 3, well before its duration.
#[test]
fn sidecar_killed_mid_motion_the_daemon_faults_and_exits_3() {
    let mut running = start(Spec {
        run_s: 30.0,
        ..Spec::op3_wave("fault-sidecar-killed")
    });
    running.sleep_until(4.0);
    running.sidecar.take().unwrap().kill();
    let killed = Instant::now();
    let status = running.wait_daemon(Duration::from_secs(10));
    let reacted = killed.elapsed();
    let o = running.collect(status);
    let name = o.spec.name;
    eprintln!(
        "{name}: exit {status} {reacted:?} after the kill; {}",
        o.daemon["control"]["last_error"]
    );
    assert_eq!(status.code(), Some(3), "{name}: {}", o.stdout);
    assert_eq!(
        o.daemon["exit"], "driver_fault",
        "{name}: {}",
        o.daemon["exit"]
    );
    let error = o.daemon["control"]["last_error"].to_string();
    assert!(
        !error.is_empty() && error != "null",
        "{name}: no error reported"
    );
    assert!(reacted < Duration::from_secs(2), "{name}: {reacted:?}");
    // Up to the fault: the recording replays to its last tick.
    assert_replays(&o);
}

/// The sidecar hangs (SIGSTOP) mid-motion: the bus stops answering, the daemon times out,
/// reports a driver fault and exits with status 3.
#[test]
fn sidecar_hung_mid_motion_the_daemon_faults_and_exits_3() {
    let mut running = start(Spec {
        run_s: 30.0,
        ..Spec::op3_wave("fault-sidecar-hung")
    });
    running.sleep_until(4.0);
    let pid = running.sidecar.as_ref().unwrap().pid();
    Running::signal(pid, "STOP");
    let hung = Instant::now();
    let status = running.wait_daemon(Duration::from_secs(10));
    let reacted = hung.elapsed();
    Running::signal(pid, "CONT");
    let o = running.collect(status);
    let name = o.spec.name;
    eprintln!(
        "{name}: exit {status} {reacted:?} after the hang; {}",
        o.daemon["control"]["last_error"]
    );
    assert_eq!(status.code(), Some(3), "{name}: {}", o.stdout);
    assert_eq!(o.daemon["exit"], "driver_fault", "{name}");
    assert!(reacted < Duration::from_secs(2), "{name}: {reacted:?}");
    // The sidecar, resumed, saw the daemon's last words: no goal was written after the fault
    // beyond the range, and the run stayed safe up to the hang.
    assert_eq!(o.sidecar()["limit_violations"], 0, "{name}");
}

/// The daemon is killed (SIGKILL) mid-motion: nothing stops the robot but the actuators' own
/// watchdogs. The OP3's servos (Bus_Watchdog 100 ms) trip and freeze their goals; the G1's
/// MIT motors (100 ms command timeout) disable themselves.
#[test]
fn daemon_killed_the_actuators_watchdogs_stop_the_robot() {
    for (spec, kind) in [
        (Spec::op3_wave("fault-daemon-killed-op3"), "dynamixel"),
        (
            Spec::g1_handshake("fault-daemon-killed-g1", Bus::Slcan),
            "mit",
        ),
    ] {
        let mut running = start(Spec {
            run_s: 30.0,
            ..spec
        });
        running.sleep_until(4.0);
        running.daemon.kill().unwrap();
        running.daemon.wait().unwrap();
        // The watchdogs run on the wall clock in the sidecar, as on the hardware.
        std::thread::sleep(Duration::from_millis(500));
        let name = running.spec.name;
        let report = running.sidecar.take().unwrap().stop();
        match kind {
            "dynamixel" => {
                let joints = report["joints"].as_object().unwrap();
                let tripped = joints
                    .values()
                    .filter(|j| j["watchdog_trips"].as_u64().unwrap() > 0)
                    .count();
                assert_eq!(
                    tripped,
                    joints.len(),
                    "{name}: {tripped} of {} servos tripped",
                    joints.len()
                );
            }
            _ => {
                let timeouts = report["motor_timeouts"].as_object().unwrap();
                for (motor, t) in timeouts {
                    assert!(
                        t["tripped"].as_u64().unwrap() > 0,
                        "{name}: motor {motor}: {t}"
                    );
                }
                for (joint, j) in report["joints"].as_object().unwrap() {
                    assert_eq!(j["torque_on"], false, "{name}: {joint} still enabled");
                }
            }
        }
        assert_eq!(report["limit_violations"], 0, "{name}");
    }
}

/// A reload with an invalid config (SIGHUP after the file was broken) is refused and counted;
/// the robot goes on reacting with the running config.
#[test]
fn invalid_config_reload_keeps_the_running_config() {
    let running = start(Spec {
        run_s: 9.0,
        ..Spec::op3_wave("fault-bad-reload")
    });
    running.sleep_until(3.0);
    let text = std::fs::read_to_string(&running.config).unwrap();
    std::fs::write(
        &running.config,
        text.replace("rate_hz = 100", "rate_hz = -5"),
    )
    .unwrap();
    Running::signal(running.daemon.id(), "HUP");
    let o = running.finish();
    let name = o.spec.name;
    assert_common(&o);
    assert!(
        o.daemon["reload_errors"].as_u64().unwrap() >= 1,
        "{name}: {}",
        o.daemon["reload_errors"]
    );
    // Motion went on after the reload (about 3 s) to the end.
    let moving = moving_intervals(o.sidecar());
    let last = moving.last().map_or(0.0, |m| m.1);
    assert!(
        last > 8.0,
        "{name}: goals last changed at {last} s: {moving:?}"
    );
    assert_eq!(o.daemon["control"]["rate_hz"], 100.0, "{name}");
}

/// Inference too slow for its deadline (model.deadline_factor at its minimum): every hop
/// overruns; the daemon counts them, catches up, holds when starved, and the robot stays safe.
#[test]
fn inference_overruns_are_counted_and_the_robot_stays_safe() {
    let o = run(Spec {
        model_toml: "deadline_factor = 0.1\n".into(),
        ..Spec::op3_wave("fault-overruns")
    });
    let name = o.spec.name;
    assert!(o.status.success(), "{name}: {}", o.stdout);
    let engine = &o.daemon["engine"];
    let (hops, overruns) = (
        engine["hops"].as_u64().unwrap(),
        engine["overruns"].as_u64().unwrap(),
    );
    eprintln!(
        "{name}: {hops} hops, {overruns} overruns; {}",
        o.daemon["control"]["safety"]
    );
    assert!(
        hops > 5 && overruns * 2 >= hops,
        "{name}: {overruns} of {hops} hops overran"
    );
    assert_safe(&o);
    assert_replays(&o);
}

/// The partner arrives over OptiTrack NatNet (a Motive stand-in relays the sidecar's frames as
/// NatNet skeleton frames over unicast UDP): the OP3 reacts to the wave as it does over zenoh.
#[test]
fn op3_reacts_to_a_partner_arriving_over_natnet() {
    let o = run(Spec {
        partner_via: PartnerVia::NatNet,
        ..Spec::op3_wave("op3-natnet-wave")
    });
    let name = o.spec.name;
    let published = o.sidecar()["partner"]["published"].as_u64().unwrap();
    eprintln!(
        "{name}: {} NatNet frames relayed of {published}; input {}",
        o.relayed, o.daemon["input"]
    );
    assert!(
        o.relayed + 2 >= published,
        "{name}: relayed {} of {published}",
        o.relayed
    );
    assert_eq!(
        o.daemon["input"]["source"]
            .as_str()
            .map(|s| s.starts_with("natnet")),
        Some(true),
        "{name}: {}",
        o.daemon["input"]["source"]
    );
    assert_common(&o);
}

/// Two robots, one person, through a zenoh router (a lab past one machine): the OP3's sidecar
/// publishes the partner to the router, the OP3 (Dynamixel) and the G1 (JointState over zenoh,
/// its sidecar also behind the router) each react to it; every daemon session is a client of
/// the router and the keys are namespaced per robot (`symoflow/op3/...`, `symoflow/g1/...`,
/// `g1/joint_command`).
#[test]
fn two_robots_react_to_one_partner_through_a_zenoh_router() {
    use zenoh::Wait as _;
    let router_port = free_loopback_port().unwrap();
    let router = format!("tcp/127.0.0.1:{router_port}");
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"router\"".to_owned()),
        ("listen/endpoints", format!("[\"{router}\"]")),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        config.insert_json5(key, &value).unwrap();
    }
    let _router = zenoh::open(config).wait().unwrap();
    let telemetry = "[telemetry]\nzenoh = { MODEconnect = [\"ENDPOINT\"] }\n".to_owned();
    let g1 = start(Spec {
        router: Some(router.clone()),
        sidecar_partner: false,
        prompt: "One person waves, and the other waves back.",
        extra_toml: telemetry.clone(),
        ..Spec::g1_handshake("lab-g1", Bus::Zenoh)
    });
    let op3 = start(Spec {
        router: Some(router.clone()),
        extra_toml: telemetry,
        ..Spec::op3_wave("lab-op3")
    });
    // Each daemon's status on its own key, through the router.
    op3.sleep_until(5.0);
    for robot in ["op3", "g1"] {
        let out = op3.symoflow(&["status", "--connect", &router, "--robot", robot, "--json"]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "status of {robot}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let status: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(status["robot"], robot, "{text}");
    }
    let op3 = op3.finish();
    let g1 = g1.finish();
    assert_common(&op3);
    let published = op3.sidecar()["partner"]["published"].as_u64().unwrap();
    let g1_received = g1.daemon["input"]["received"].as_u64().unwrap();
    eprintln!(
        "lab: the op3's sidecar published {published}, the g1's daemon received {g1_received}"
    );
    // The G1 started within a second of the OP3: it saw all but at most that second.
    assert!(
        g1_received + 40 >= published && g1_received <= published,
        "the g1 received {g1_received} of {published} partner frames"
    );
    assert!(g1.status.success(), "g1 daemon: {}", g1.stdout);
    let s = g1.sidecar();
    assert_eq!(s["limit_violations"], 0);
    assert_eq!(
        s["commanded_pose"]["self_collision_checks"], 0,
        "{}",
        s["commanded_pose"]
    );
    let steps = s["physics_steps"].as_u64().unwrap() as f64;
    assert!(
        s["self_collision_steps"].as_u64().unwrap() as f64 <= G1_SELF_CONTACT_STEP_FRACTION * steps
    );
    let moving = moving_intervals(s);
    let moved: f64 = moving.iter().map(|m| m.1 - m.0).sum();
    assert!(
        moved > 3.0,
        "the g1's goals moved for {moved} s only: {moving:?}"
    );
    assert_eq!(s["zenoh"]["decode_errors"], 0);
}
