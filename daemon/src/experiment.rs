//! `symoflow experiment`: a dataset through the daemon and the MuJoCo sidecar in lock-step,
//! faster than real time, one clip after another.
//!
//! Per clip the sidecar (a separate process, the robot's emulated bus on a pseudo-terminal)
//! plays the partner's file on simulation time and measures; this side runs the daemon's own
//! parts — ingest with the config's placement, the engine (the model), the control loop with
//! the supervisor and the real Dynamixel driver — on one thread and a stepped clock: each
//! control tick is one round on the bus, and the sidecar advances its physics by one control
//! period per round, so daemon time and simulation time move together however fast the
//! machine runs. A hop's compute time still counts: its plan reaches the control loop at
//! `hop time + the hop's wall-clock duration` (what the live daemon's robot would wait), so
//! the onset latency the sidecar measures includes inference.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use symoflow_drivers::Clock;
use symoflow_model::pipeline::SymoflowModel;
use symoflow_model::text::TextEncoder;
use symoflow_motion::Motion;

use crate::config::DaemonConfig;
use crate::control::{ControlCore, ControlSetup, PartnerFrame, PartnerSlot};
use crate::engine::{EngineCore, EngineFrame, GeneratorSettings, ModelGenerator};
use crate::input::ingest::Pulled;
use crate::input::replay::{ReplayOptions, ReplaySource};
use crate::plan::{Plan, PlanSlot};
use crate::robot::RobotFiles;

/// How long the sidecar may take to open its bus.
pub const SIDECAR_START_TIMEOUT: Duration = Duration::from_secs(30);
/// How long the sidecar may take to write its report after SIGTERM.
pub const SIDECAR_STOP_TIMEOUT: Duration = Duration::from_secs(20);

/// Daemon time that moves only when the lock-step loop moves it; sleeping is a no-op (the
/// loop never waits: the bus round is the wait).
#[derive(Debug, Default)]
pub struct StepClock {
    now: Mutex<Duration>,
}

impl StepClock {
    pub fn set(&self, t: Duration) {
        *self.now.lock().unwrap_or_else(|p| p.into_inner()) = t;
    }
}

impl Clock for StepClock {
    fn now(&self) -> Duration {
        *self.now.lock().unwrap_or_else(|p| p.into_inner())
    }
    fn sleep(&self, _: Duration) {}
}

/// What every clip of a run shares.
#[derive(Debug, Clone)]
pub struct ExperimentSetup {
    /// The robot (`op3`: its Dynamixel bus emulated by the sidecar).
    pub robot: String,
    pub control_hz: f64,
    /// Simulation time of the partner's first frame.
    pub partner_start_s: f64,
    /// Simulated time after the partner's last frame.
    pub tail_s: f64,
    /// The partner's placement (the daemon's `partner.position_m`, `yaw_rad`).
    pub position_m: [f64; 3],
    pub yaw_rad: f64,
    /// The sidecar: the venv's Python and the `sim/` folder.
    pub python: PathBuf,
    pub sim_dir: PathBuf,
    /// `[model]` keys of the config (TOML lines) besides the prompt.
    pub model_toml: String,
    /// Robot body : partner joint pairs allowed to touch (the sidecar's `--allowed-contact`).
    pub allowed_contacts: Vec<String>,
}

/// One clip to run: the partner's motion (for ingest), the same motion as an InterHuman
/// person file (for the sidecar) and the prompt.
#[derive(Debug, Clone)]
pub struct Clip {
    pub id: String,
    pub motion: Motion,
    pub person_file: PathBuf,
    pub prompt: String,
    /// The partner's cue, a frame of its file, where the dataset says (a synthetic set's
    /// `synth_meta.json`); else the sidecar detects it.
    pub cue_frame: Option<usize>,
    /// The interaction class, where the dataset says.
    pub class: Option<String>,
}

/// One row of the table.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ClipRow {
    pub id: String,
    pub class: Option<String>,
    pub prompt: String,
    pub partner_frames: usize,
    /// Simulated seconds, wall seconds, and their ratio (> 1: faster than real time).
    pub sim_s: f64,
    pub wall_s: f64,
    pub speed: f64,
    pub cue_s: Option<f64>,
    pub onset_s: Option<f64>,
    pub onset_latency_s: Option<f64>,
    pub min_separation_m: Option<f64>,
    pub min_separation_pair: Option<String>,
    /// Robot body <-> partner joint pairs that touched, their contact samples, and the
    /// samples of pairs not allowed (`--allowed-contact`).
    pub contact_pairs: usize,
    pub contact_samples: u64,
    pub disallowed_contact_samples: u64,
    pub limit_violations: u64,
    pub self_collision_steps: u64,
    pub tracking_rms_max_rad: Option<f64>,
    /// Supervisor interventions (ticks) by name, and their sum.
    pub interventions: std::collections::BTreeMap<String, u64>,
    pub intervention_ticks: u64,
    pub hops: u64,
    pub overruns: u64,
    pub hop_ms_median: Option<f64>,
    /// Why the clip failed (the run goes on).
    pub error: Option<String>,
}

/// The sidecar child; SIGTERM and a bounded wait on stop, killed on drop.
struct Sidecar {
    child: Child,
    report: PathBuf,
    stderr: PathBuf,
}

impl Sidecar {
    fn stderr_tail(&self) -> String {
        let t = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        let lines: Vec<&str> = t.lines().collect();
        lines[lines.len().saturating_sub(5)..].join(" | ")
    }

    fn stop(mut self) -> Result<serde_json::Value, String> {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let deadline = Instant::now() + SIDECAR_STOP_TIMEOUT;
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20));
                }
                _ => return Err("the sidecar did not stop within 20 s of SIGTERM".into()),
            }
        }
        let text = std::fs::read_to_string(&self.report)
            .map_err(|e| format!("the sidecar wrote no report ({e}): {}", self.stderr_tail()))?;
        serde_json::from_str(&text).map_err(|e| format!("the sidecar's report: {e}"))
    }
}

impl Drop for Sidecar {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Physics steps of the sidecar (2 ms) per control period; an error for a rate that is not
/// a whole number of them.
pub fn steps_per_sync(control_hz: f64) -> Result<u32, String> {
    let steps = (1.0 / control_hz / 0.002).round();
    if steps >= 1.0 && (steps * 0.002 - 1.0 / control_hz).abs() < 1e-9 {
        Ok(steps as u32)
    } else {
        Err(format!(
            "--control-hz {control_hz}: not a whole number of the sidecar's 2 ms physics steps \
             (50, 100, 125, 250, 500)"
        ))
    }
}

fn start_sidecar(
    setup: &ExperimentSetup,
    clip: &Clip,
    dir: &Path,
    link: &Path,
    sim_s: f64,
) -> Result<Sidecar, String> {
    let [x, y, z] = setup.position_m;
    let report = dir.join("sidecar.json");
    let stderr = dir.join("sidecar.log");
    let _ = std::fs::remove_file(&report);
    let child = Command::new(&setup.python)
        .args([
            "-m",
            "symoflow_sim",
            "--robot",
            &setup.robot,
            "--scene",
            "fixed",
        ])
        .args(["--lock-step", "--steps-per-sync"])
        .arg(steps_per_sync(setup.control_hz)?.to_string())
        .arg("--dynamixel-pty")
        .arg(link)
        .arg("--partner-file")
        .arg(&clip.person_file)
        .arg("--partner-fps")
        .arg(clip.motion.fps().to_string())
        .arg("--partner-position")
        .arg(format!("{x},{y},{z}"))
        .arg("--partner-yaw")
        .arg(setup.yaw_rad.to_string())
        .arg("--partner-start-s")
        .arg(setup.partner_start_s.to_string())
        .args(
            clip.cue_frame
                .iter()
                .flat_map(|c| ["--cue-frame".to_string(), c.to_string()]),
        )
        .args(
            setup
                .allowed_contacts
                .iter()
                .flat_map(|c| ["--allowed-contact", c.as_str()]),
        )
        .arg("--report")
        .arg(&report)
        // A bound on the child's life if this process dies (simulated seconds and more).
        .arg("--duration-s")
        .arg((sim_s * 4.0 + 120.0).to_string())
        .current_dir(&setup.sim_dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr).map_err(|e| e.to_string())?)
        .spawn()
        .map_err(|e| format!("starting the sidecar ({}): {e}", setup.python.display()))?;
    let mut s = Sidecar {
        child,
        report,
        stderr,
    };
    let deadline = Instant::now() + SIDECAR_START_TIMEOUT;
    while std::fs::symlink_metadata(link).is_err() {
        if let Ok(Some(status)) = s.child.try_wait() {
            return Err(format!(
                "the sidecar exited ({status}): {}",
                s.stderr_tail()
            ));
        }
        if Instant::now() > deadline {
            return Err(format!(
                "the sidecar opened no bus within {SIDECAR_START_TIMEOUT:?}: {}",
                s.stderr_tail()
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(s)
}

/// The daemon config of one clip: the robot on the sidecar's bus, the clip replayed as the
/// partner (this module feeds it itself, on the stepped clock).
fn clip_config(setup: &ExperimentSetup, clip: &Clip, link: &Path) -> Result<DaemonConfig, String> {
    let [x, y, z] = setup.position_m;
    let text = format!(
        "[robot]\nname = \"{robot}\"\nmode = \"upper_body\"\n\n\
         [partner]\nsource = \"replay\"\nfile = {file}\nposition_m = [{x}, {y}, {z}]\n\
         yaw_rad = {yaw}\nface_robot = true\n\n\
         [model]\nprompt = {prompt}\n{model}\n\
         [control]\nrate_hz = {hz}\n\n\
         [driver]\nkind = \"dynamixel\"\nport = {port}\nstop_action = \"disable_torque\"\n",
        robot = setup.robot,
        file = toml_str(&clip.person_file.display().to_string()),
        yaw = setup.yaw_rad,
        prompt = toml_str(&clip.prompt),
        model = setup.model_toml,
        hz = setup.control_hz,
        port = toml_str(&link.display().to_string()),
    );
    let cfg = DaemonConfig::from_toml_str(&text, Path::new("."))
        .map_err(|e| format!("the clip's config: {e}"))?;
    cfg.validate()
        .map_err(|e| format!("the clip's config: {e}"))?;
    Ok(cfg)
}

fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// Runs one clip: the sidecar, the lock-step loop, the sidecar's report into a row.
pub fn run_clip(
    setup: &ExperimentSetup,
    model: &SymoflowModel,
    encoder: Box<dyn TextEncoder>,
    clip: &Clip,
    dir: &Path,
) -> ClipRow {
    let mut row = ClipRow {
        id: clip.id.clone(),
        class: clip.class.clone(),
        prompt: clip.prompt.clone(),
        partner_frames: clip.motion.len(),
        ..Default::default()
    };
    let t0 = Instant::now();
    if let Err(e) = run_clip_inner(setup, model, encoder, clip, dir, &mut row) {
        row.error = Some(e);
    }
    row.wall_s = t0.elapsed().as_secs_f64();
    row.speed = if row.wall_s > 0.0 {
        row.sim_s / row.wall_s
    } else {
        0.0
    };
    row
}

fn run_clip_inner(
    setup: &ExperimentSetup,
    model: &SymoflowModel,
    encoder: Box<dyn TextEncoder>,
    clip: &Clip,
    dir: &Path,
    row: &mut ClipRow,
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let link = dir.join("bus");
    let _ = std::fs::remove_file(&link);
    let end_s = setup.partner_start_s + f64::from(clip.motion.duration_s()) + setup.tail_s;
    let config = clip_config(setup, clip, &link)?;
    let sidecar = start_sidecar(setup, clip, dir, &link, end_s)?;

    let clock = Arc::new(StepClock::default());
    let files =
        RobotFiles::load(&config.robots_dir(), &config.robot.name).map_err(|e| e.to_string())?;
    let retargeter = files
        .retargeter(config.robot.mode)
        .map_err(|e| e.to_string())?;
    let mut sessions = Vec::new();
    let group =
        crate::hardware::open_group(&config, &files, &retargeter, clock.clone(), &mut sessions)
            .map_err(|e| format!("the robot's bus: {e}"))?;
    let limits = files
        .safety_limits(group.joint_names(), &config.safety)
        .map_err(|e| e.to_string())?;
    let plans = PlanSlot::new();
    let partner: PartnerSlot = Arc::new(Mutex::new(None));
    let mut control = ControlCore::new(
        group,
        retargeter,
        ControlSetup::from_config(
            &config.control,
            plans.clone(),
            Arc::new(limits),
            crate::safety::SafetyLatch::new(),
            partner.clone(),
        ),
    )
    .map_err(|e| e.to_string())?;
    control
        .start()
        .map_err(|e| format!("enabling the robot: {e}"))?;

    let settings = GeneratorSettings::from_config(&config);
    let generator = ModelGenerator::new(model, encoder, &clip.prompt, &settings)
        .map_err(|e| format!("the engine: {e}"))?;
    let mut engine = EngineCore::new(generator, clock.clone(), config.model.deadline_factor);
    // Past its last frame the partner stands still and is still tracked (as the sidecar
    // shows and streams it): the last pose repeated through the tail.
    let mut held = clip.motion.frames().to_vec();
    let last = *held.last().ok_or("the partner's motion has no frames")?;
    let extra = (f64::from(clip.motion.fps()) * (setup.tail_s + 1.0)).ceil() as usize;
    held.extend(std::iter::repeat_n(last, extra));
    let held = Motion::new(clip.motion.fps(), held).map_err(|e| e.to_string())?;
    let mut source = ReplaySource::from_motion(
        clip.id.clone(),
        held,
        ReplayOptions::default(),
        clock.clone(),
    )
    .map_err(|e| e.to_string())?;
    let mut ingest = crate::partner::ingest_for(&config).map_err(|e| e.to_string())?;

    let period = control.period();
    let ticks = (end_s / period.as_secs_f64()).ceil() as u64;
    let start = Duration::from_secs_f64(setup.partner_start_s);
    let mut pending: Vec<(Duration, Plan)> = Vec::new();
    let mut hop_ms = Vec::new();
    let mut fault = None;
    for k in 0..ticks {
        let now = period * u32::try_from(k).unwrap_or(u32::MAX);
        clock.set(now);
        if now >= start {
            while let Ok(Pulled::Frames(_) | Pulled::Dropped(_)) =
                ingest.pull(&mut source, Duration::ZERO)
            {}
            for f in ingest.drain() {
                *partner.lock().unwrap_or_else(|p| p.into_inner()) = Some(PartnerFrame {
                    receive_time: f.receive_time,
                    positions: f.frame.positions,
                });
                engine.push(&EngineFrame {
                    index: f.index,
                    receive_time: f.receive_time,
                    frame: f.frame,
                });
            }
        }
        let w = Instant::now();
        if let Some(plan) = engine.step() {
            let took = w.elapsed();
            hop_ms.push(took.as_secs_f64() * 1e3);
            pending.push((now + took, plan));
        }
        if let Some(i) = pending.iter().rposition(|(at, _)| *at <= now) {
            let (_, plan) = pending.swap_remove(i);
            pending.retain(|(_, p)| p.id > plan.id);
            plans.publish(plan);
        }
        if let Err(e) = control.tick(now) {
            fault = Some(format!("driver fault at {:.2} s: {e}", now.as_secs_f64()));
            break;
        }
        row.sim_s = now.as_secs_f64();
    }
    control.stop();
    let snapshot = control.snapshot();
    drop(control);
    for (name, c) in &snapshot.safety.interventions {
        if c.ticks > 0 {
            row.interventions.insert(name.clone(), c.ticks);
        }
    }
    row.intervention_ticks = row.interventions.values().sum();
    row.hops = engine.stats.hops;
    let deadline_ms = 1e3 * deadline_s(&config);
    row.overruns = hop_ms.iter().filter(|&&ms| ms > deadline_ms).count() as u64;
    hop_ms.sort_by(f64::total_cmp);
    row.hop_ms_median = hop_ms.get(hop_ms.len() / 2).copied();
    let report = sidecar.stop();
    if let Ok(r) = &report {
        fill_from_sidecar(row, r);
    }
    // A driver fault says more than the report it cost.
    if let Some(f) = fault {
        return Err(f);
    }
    report.map(|_| ())
}

/// The hop deadline of `config` (the engine's `deadline_factor` x the hop's duration), s.
fn deadline_s(config: &DaemonConfig) -> f64 {
    config.model.deadline_factor * config.model.hop_frames as f64
        / f64::from(symoflow_model::pipeline::MODEL_FPS)
}

fn fill_from_sidecar(row: &mut ClipRow, s: &serde_json::Value) {
    let p = &s["partner"];
    row.cue_s = p["cue_s"].as_f64();
    row.onset_s = p["reaction_onset_s"].as_f64();
    row.onset_latency_s = p["reaction_latency_s"].as_f64();
    row.min_separation_m = p["separation"]["min_m"].as_f64();
    row.min_separation_pair = p["separation"]["min_pair"].as_array().map(|a| {
        a.iter()
            .filter_map(|x| x.as_str())
            .collect::<Vec<_>>()
            .join(" <-> ")
    });
    if let Some(c) = p["contacts"].as_array() {
        row.contact_pairs = c.len();
        row.contact_samples = c.iter().filter_map(|x| x["samples"].as_u64()).sum();
    }
    row.disallowed_contact_samples = p["disallowed_contacts"].as_u64().unwrap_or(0);
    row.limit_violations = s["limit_violations"].as_u64().unwrap_or(0);
    row.self_collision_steps = s["self_collision_steps"].as_u64().unwrap_or(0);
    row.tracking_rms_max_rad = s["tracking_rms_error_rad_max"].as_f64();
}
