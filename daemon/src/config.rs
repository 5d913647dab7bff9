//! The daemon's configuration: one TOML file, typed, `deny_unknown_fields`, every default a
//! named constant, validation that names the key, the value and the allowed range, a JSON
//! Schema (`symoflow config schema`), and the split between keys that reload live (prompt,
//! safety limits, gains) and keys that need a restart.
//!
//! Paths in the file are relative to the file's folder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use schemars::JsonSchema;

// The partner defaults are the input's own.
use crate::input::ingest::{
    DEFAULT_BONE_TOLERANCE, DEFAULT_CALIBRATION_FRAMES, DEFAULT_MAX_JUMP_M,
};
use crate::input::zenoh::DEFAULT_PARTNER_KEY;
use serde::{Deserialize, Serialize};

/// Default control rate, Hz.
pub const DEFAULT_CONTROL_RATE_HZ: f64 = 100.0;
/// Lowest and highest control rate, Hz.
pub const CONTROL_RATE_RANGE_HZ: (f64, f64) = (50.0, 500.0);
/// Default crossfade from one plan into the next, ms.
pub const DEFAULT_CROSSFADE_MS: f64 = 150.0;
/// Default ramp from the held pose to the first plan, s.
pub const DEFAULT_SOFT_START_S: f64 = 2.0;
/// Default sliding window, frames (30 fps).
pub const DEFAULT_WINDOW_FRAMES: usize = 32;
/// Default hop, frames (8 = 267 ms).
pub const DEFAULT_HOP_FRAMES: usize = 8;
/// Default horizon of estimates past each hop, frames.
pub const DEFAULT_HORIZON_FRAMES: usize = 8;
/// Default flow steps (function evaluations) a hop.
pub const DEFAULT_STEPS_PER_HOP: usize = 2;
/// Default classifier-free guidance scale.
pub const DEFAULT_GUIDANCE: f32 = 2.0;
/// Default sampling temperature.
pub const DEFAULT_TEMPERATURE: f32 = 1.0;
/// Default prompt.
pub const DEFAULT_PROMPT: &str = "The other person waves, and the robot waves back.";
/// Default contact guidance: infills a hop on prompts asking for touch (1: off). Off by
/// default: 4 reach within 3.4 cm of ground truth's closest hands (12.8 cm unguided), R@3
/// 0.37 (0.33), FID 3.45 (3.32), but at 5x the hop's time (release 8.8 -> 44.6 ms) the G1's
/// emulated CAN motors timed out in 3 of 4 end-to-end runs on 2 cores (model/README.md,
/// "Smoothness and contact").
pub const DEFAULT_CONTACT_CANDIDATES: usize = 1;
/// Default deadline of a hop as a multiple of the hop's duration.
pub const DEFAULT_DEADLINE_FACTOR: f64 = 1.0;
/// Default model backend.
pub const DEFAULT_BACKEND: &str = "flex";
/// Default replay speed (1 = real time).
pub const DEFAULT_REPLAY_SPEED: f64 = 1.0;
/// Default status publishing rate, Hz.
pub const DEFAULT_STATUS_RATE_HZ: f64 = 5.0;
/// Default status key; `{robot}` is replaced by the robot's name.
pub const DEFAULT_STATUS_KEY: &str = "symoflow/{robot}/status";
/// Default prompt topic; `{robot}` is replaced by the robot's name.
pub const DEFAULT_PROMPT_KEY: &str = "symoflow/{robot}/prompt";

/// A validation failure: the key, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config key `{key}` = {value}: {allowed}")]
pub struct ConfigError {
    pub key: String,
    pub value: String,
    pub allowed: String,
}

impl ConfigError {
    /// The error for `key` = `value`, saying what is allowed.
    pub(crate) fn new(
        key: &str,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            key: key.to_string(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

/// Reading a config file failed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    #[error("config {path}: cannot be read")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Not TOML, an unknown key, or a value of the wrong type (toml names the key and line).
    #[error("config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config {path}: {error}")]
    Invalid { path: PathBuf, error: ConfigError },
}

/// The whole daemon config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    pub robot: RobotSection,
    pub partner: PartnerSection,
    #[serde(default)]
    pub model: ModelSection,
    #[serde(default)]
    pub control: ControlSection,
    pub driver: DriverSection,
    /// Safety limits (reload live): the robot's `safety.toml` values, replaced key by key.
    #[serde(default)]
    pub safety: crate::safety::SafetySpec,
    #[serde(default)]
    pub telemetry: TelemetrySection,
    /// Who may connect over zenoh and publish on the daemon's keys (none: anyone who can
    /// reach an endpoint).
    #[serde(default)]
    pub access: Option<crate::access::AccessSection>,
    /// The folder of the config file: relative paths are resolved against it.
    #[serde(skip)]
    #[schemars(skip)]
    pub base_dir: PathBuf,
}

/// Which robot and how it moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// Robot folder name under the robots directory (`op3`, `g1`).
    pub name: String,
    /// `upper_body` (fixed base: the base stays, the legs hold their posture) or `full_body`.
    #[serde(default)]
    pub mode: RobotMode,
    /// Robots directory [default: $SYMOFLOW_ROBOTS_DIR, else the source tree's robots/].
    #[serde(default)]
    pub robots_dir: Option<PathBuf>,
}

/// How the robot follows the reaction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RobotMode {
    /// Fixed base: only the upper body moves, the reaction's root is pinned to the robot.
    #[default]
    UpperBody,
    /// Free base: every joint and the base follow the reaction.
    FullBody,
}

/// Where the partner's skeleton comes from and how it is placed relative to the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PartnerSection {
    /// `replay` (a motion file), `zenoh` (a live skeleton stream), `natnet` (OptiTrack
    /// Motive) or `mxtp` (Xsens MVN).
    pub source: PartnerSourceKind,
    /// Replay: the motion file (.bvh, InterHuman .npy, DeepMimic .txt, Xsens .mvnx).
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// Replay: playback speed, 1 = real time (0.1..=10).
    #[serde(default = "default_replay_speed")]
    pub speed: f64,
    /// Replay: as fast as the daemon takes frames (no pacing).
    #[serde(default)]
    pub as_fast_as_possible: bool,
    /// Replay: start again at the end.
    #[serde(default, rename = "loop")]
    pub looped: bool,
    /// zenoh: the skeleton key.
    #[serde(default = "default_partner_key")]
    pub key: String,
    /// zenoh: the session [default: the telemetry session's, shared].
    #[serde(default)]
    pub zenoh: ZenohSection,
    /// natnet: where Motive is and how its streaming pane is set.
    #[serde(default)]
    pub natnet: crate::input::NatNetConfig,
    /// mxtp: where to listen for MVN and what unit it sends.
    #[serde(default)]
    pub mxtp: crate::input::MxtpConfig,
    /// SMPL-22 joint -> the source's joint name, for rigs no preset knows (natnet: a bone
    /// name, mxtp: a segment name, on top of the bone preset).
    #[serde(default)]
    pub joint_map: BTreeMap<String, String>,
    /// Where the partner's origin is in the robot frame (Z up, x forward), m.
    #[serde(default = "default_partner_position")]
    pub position_m: [f64; 3],
    /// Rotation of the partner's frame about the robot's z axis, rad.
    #[serde(default)]
    pub yaw_rad: f64,
    /// Re-anchor on the first frame: the partner's pelvis becomes the partner frame's origin
    /// and its facing the frame's forward, so `position_m` / `yaw_rad` place the person (a
    /// replayed recording's own origin and heading are arbitrary). Off: the source's
    /// coordinates as they are (a mocap room calibrated to the robot).
    #[serde(default)]
    pub face_robot: bool,
    /// Longest plausible joint jump between two frames, m.
    #[serde(default = "default_max_jump")]
    pub max_jump_m: f64,
    /// Allowed relative deviation of a bone length from the calibration (0.01..=1).
    #[serde(default = "default_bone_tolerance")]
    pub bone_tolerance: f64,
    /// Frames that calibrate the partner's bone lengths.
    #[serde(default = "default_calibration_frames")]
    pub calibration_frames: usize,
}

/// A partner source kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PartnerSourceKind {
    Replay,
    Zenoh,
    /// OptiTrack Motive's NatNet stream (`[partner.natnet]`).
    Natnet,
    /// The Xsens MVN network streamer (`[partner.mxtp]`).
    Mxtp,
}

/// A zenoh session: endpoints only (no scouting: every link is named).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ZenohSection {
    /// `peer` (default) or `client` (through a zenohd router).
    #[serde(default)]
    pub mode: ZenohModeKey,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    #[serde(default)]
    pub connect: Vec<String>,
}

/// zenoh mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ZenohModeKey {
    #[default]
    Peer,
    Client,
}

impl ZenohSection {
    /// The drivers' session config.
    pub fn session(&self) -> symoflow_drivers::zenoh::ZenohSessionConfig {
        symoflow_drivers::zenoh::ZenohSessionConfig {
            mode: match self.mode {
                ZenohModeKey::Peer => symoflow_drivers::zenoh::ZenohMode::Peer,
                ZenohModeKey::Client => symoflow_drivers::zenoh::ZenohMode::Client,
            },
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            ..Default::default()
        }
    }

    /// Whether any endpoint is named.
    pub fn is_set(&self) -> bool {
        !self.listen.is_empty() || !self.connect.is_empty()
    }
}

/// The model and the sliding window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelSection {
    /// Model folder (vq.ckpt + flow.ckpt) [default: $SYMOFLOW_MODEL_DIR, else the shipped
    /// model/default].
    #[serde(default)]
    pub dir: Option<PathBuf>,
    /// What the robot should do (reloads live; also settable on the prompt topic).
    #[serde(default = "default_prompt")]
    pub prompt: String,
    /// Sliding window, frames at 30 fps (multiple of 4).
    #[serde(default = "default_window")]
    pub window_frames: usize,
    /// New frames committed each hop (multiple of 4).
    #[serde(default = "default_hop")]
    pub hop_frames: usize,
    /// Estimated frames past each hop the plan reaches (multiple of 4; causal mode).
    #[serde(default = "default_horizon")]
    pub horizon_frames: usize,
    /// Flow steps (function evaluations) a hop (1..=50).
    #[serde(default = "default_steps")]
    pub steps_per_hop: usize,
    /// Classifier-free guidance scale (1 = off; 1..=10).
    #[serde(default = "default_guidance")]
    pub guidance: f32,
    /// Sampling temperature (0 = greedy; 0..=5).
    #[serde(default = "default_temperature")]
    pub temperature: f32,
    /// `causal` (the partner up to now, its last step held) or `anticipation` (its next steps
    /// generated too).
    #[serde(default)]
    pub mode: EngineMode,
    /// Random seed of the sampler.
    #[serde(default)]
    pub seed: u64,
    /// Threads of the model's pool [default: all cores but one, so the control loop keeps a
    /// core].
    #[serde(default)]
    pub threads: Option<usize>,
    /// burn backend (`flex`, `ndarray`).
    #[serde(default = "default_backend")]
    pub backend: String,
    /// The transformer's forward: `fast` (the fused CPU path, about 2x burn's forward) or
    /// `burn` (burn's own, on `backend`).
    #[serde(default)]
    pub inference: ModelInference,
    /// How decoded positions are read: the weight of the decoder's velocity channels against
    /// its position channels in a least-squares fusion over each hop's decoded window (0 =
    /// positions as decoded; 0..=1000; default 32, as `symoflow generate` / `eval`). Adds no
    /// latency: it reads only frames the hop has decoded (model/README.md, "Smoothness and
    /// contact").
    #[serde(default = "default_position_fusion")]
    pub position_fusion: f32,
    /// Contact guidance: on a prompt asking for touch (handshake, high five, clapping, hug),
    /// each hop draws this many infills and keeps the one whose committed steps' hands come
    /// nearest the partner's newest pose (1 = off, the default; 1..=16). Each candidate costs
    /// one hop's sampling and a window decode, on touch prompts only.
    #[serde(default = "default_contact_candidates")]
    pub contact_candidates: usize,
    /// A hop is an overrun when it takes longer than this multiple of the hop's duration.
    #[serde(default = "default_deadline_factor")]
    pub deadline_factor: f64,
    /// zenoh key on which a new prompt (UTF-8 text) can be sent; `{robot}` is replaced.
    #[serde(default = "default_prompt_key")]
    pub prompt_key: String,
}

impl Default for ModelSection {
    fn default() -> Self {
        Self {
            dir: None,
            prompt: DEFAULT_PROMPT.into(),
            window_frames: DEFAULT_WINDOW_FRAMES,
            hop_frames: DEFAULT_HOP_FRAMES,
            horizon_frames: DEFAULT_HORIZON_FRAMES,
            steps_per_hop: DEFAULT_STEPS_PER_HOP,
            guidance: DEFAULT_GUIDANCE,
            temperature: DEFAULT_TEMPERATURE,
            mode: EngineMode::Causal,
            seed: 0,
            threads: None,
            backend: DEFAULT_BACKEND.into(),
            inference: ModelInference::Fast,
            position_fusion: default_position_fusion(),
            contact_candidates: default_contact_candidates(),
            deadline_factor: DEFAULT_DEADLINE_FACTOR,
            prompt_key: DEFAULT_PROMPT_KEY.into(),
        }
    }
}

/// Which forward of the transformer the engine runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ModelInference {
    /// The fused CPU inference path (symoflow_model::fast).
    #[default]
    Fast,
    /// burn's forward on `model.backend`.
    Burn,
}

impl From<ModelInference> for symoflow_model::pipeline::Inference {
    fn from(m: ModelInference) -> Self {
        match m {
            ModelInference::Fast => Self::Fast,
            ModelInference::Burn => Self::Burn,
        }
    }
}

/// How much of the partner the reaction sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EngineMode {
    /// The partner up to now; its unknown future is its last known step held.
    #[default]
    Causal,
    /// Each hop also generates the partner's next steps inside the window (twice the
    /// sampling), and the robot reacts to that anticipated partner.
    Anticipation,
}

/// The control loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControlSection {
    /// Tick rate, Hz (50..=500).
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// Crossfade from one plan into the next, ms (0..=1000).
    #[serde(default = "default_crossfade")]
    pub crossfade_ms: f64,
    /// Ramp from the held pose to the first plan, s (0..=10).
    #[serde(default = "default_soft_start")]
    pub soft_start_s: f64,
    /// Run the control thread under SCHED_FIFO at this priority (1..=99) so the model's
    /// threads and other processes cannot delay a tick; needs CAP_SYS_NICE (root, or an
    /// `rtprio` limit in /etc/security/limits.conf). Refused by the system: the daemon runs
    /// at normal priority, warns, and the status says why. [default: normal priority]
    #[serde(default)]
    pub realtime_priority: Option<u8>,
}

impl Default for ControlSection {
    fn default() -> Self {
        Self {
            rate_hz: DEFAULT_CONTROL_RATE_HZ,
            crossfade_ms: DEFAULT_CROSSFADE_MS,
            soft_start_s: DEFAULT_SOFT_START_S,
            realtime_priority: None,
        }
    }
}

/// The actuators.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum DriverSection {
    /// Mock hardware: commands are echoed back as measured state.
    Mock {
        #[serde(default)]
        stop_action: StopActionKey,
    },
    /// Dynamixel protocol 2.0 on a serial port (the robot's driver.toml gives the bus map).
    Dynamixel {
        /// Serial port [default: the robot file's].
        #[serde(default)]
        port: Option<PathBuf>,
        /// Baud rate [default: the robot file's].
        #[serde(default)]
        baud_rate: Option<u32>,
        #[serde(default)]
        stop_action: StopActionKey,
    },
    /// JointState over zenoh (e.g. to ROS 2 through zenoh-bridge-ros2dds, or the sidecar).
    Zenoh {
        #[serde(default)]
        session: ZenohSection,
        /// ROS namespace, e.g. `/g1`.
        #[serde(default)]
        namespace: String,
        /// `cdr` (ROS 2 sensor_msgs/JointState) or `compact`.
        #[serde(default)]
        encoding: JointEncodingKey,
        #[serde(default)]
        stop_action: StopActionKey,
        /// How long a command stays valid on the robot side, ms (1..=60000; announced on
        /// `<command key>/validity`).
        #[serde(default = "default_command_valid_ms")]
        command_valid_ms: u64,
    },
    /// MIT-mode CAN motors (the robot's driver.toml gives the buses and motors).
    Can {
        /// `socketcan` (a Linux CAN interface) or `slcan` (a serial CAN adapter).
        transport: CanTransportKey,
        /// Bus name in driver.toml -> interface (`can0`) or serial device (`/dev/ttyACM0`).
        buses: BTreeMap<String, String>,
        /// SLCAN serial baud rate.
        #[serde(default = "default_slcan_baud")]
        slcan_baud_rate: u32,
        /// Position gain override for every motor (reloads live).
        #[serde(default)]
        kp: Option<f64>,
        /// Velocity gain override for every motor (reloads live).
        #[serde(default)]
        kd: Option<f64>,
        #[serde(default)]
        stop_action: StopActionKey,
    },
}

impl DriverSection {
    /// The kind's name as written in the file.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Mock { .. } => "mock",
            Self::Dynamixel { .. } => "dynamixel",
            Self::Zenoh { .. } => "zenoh",
            Self::Can { .. } => "can",
        }
    }

    /// What stop, a fault and dropping the driver do.
    pub fn stop_action(&self) -> symoflow_drivers::StopAction {
        let k = match self {
            Self::Mock { stop_action }
            | Self::Dynamixel { stop_action, .. }
            | Self::Zenoh { stop_action, .. }
            | Self::Can { stop_action, .. } => *stop_action,
        };
        match k {
            StopActionKey::DisableTorque => symoflow_drivers::StopAction::DisableTorque,
            StopActionKey::Hold => symoflow_drivers::StopAction::Hold,
            StopActionKey::Damp => symoflow_drivers::StopAction::Damp,
        }
    }
}

/// What stop, a fault and dropping the driver do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StopActionKey {
    #[default]
    DisableTorque,
    Hold,
    Damp,
}

/// JointState encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum JointEncodingKey {
    #[default]
    Cdr,
    Compact,
}

/// CAN transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CanTransportKey {
    Socketcan,
    Slcan,
}

/// Logs, status and the terminal line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TelemetrySection {
    /// `text` or `json` logs on stderr.
    #[serde(default)]
    pub log_format: LogFormat,
    /// tracing filter, e.g. `info` or `symoflow_daemon=debug`.
    #[serde(default = "default_log_level")]
    pub log_level: String,
    /// Publish the status on zenoh (needs `zenoh` endpoints).
    #[serde(default)]
    pub zenoh: ZenohSection,
    /// The status key; `{robot}` is replaced by the robot's name.
    #[serde(default = "default_status_key")]
    pub status_key: String,
    /// Status rate, Hz (0.1..=50).
    #[serde(default = "default_status_rate")]
    pub status_rate_hz: f64,
}

impl Default for TelemetrySection {
    fn default() -> Self {
        Self {
            log_format: LogFormat::Text,
            log_level: default_log_level(),
            zenoh: ZenohSection::default(),
            status_key: DEFAULT_STATUS_KEY.into(),
            status_rate_hz: DEFAULT_STATUS_RATE_HZ,
        }
    }
}

/// Log format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    #[default]
    Text,
    Json,
}

fn default_replay_speed() -> f64 {
    DEFAULT_REPLAY_SPEED
}
fn default_partner_key() -> String {
    DEFAULT_PARTNER_KEY.into()
}
fn default_partner_position() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}
fn default_max_jump() -> f64 {
    f64::from(DEFAULT_MAX_JUMP_M)
}
fn default_bone_tolerance() -> f64 {
    f64::from(DEFAULT_BONE_TOLERANCE)
}
fn default_calibration_frames() -> usize {
    DEFAULT_CALIBRATION_FRAMES
}
fn default_prompt() -> String {
    DEFAULT_PROMPT.into()
}
fn default_window() -> usize {
    DEFAULT_WINDOW_FRAMES
}
fn default_hop() -> usize {
    DEFAULT_HOP_FRAMES
}
fn default_horizon() -> usize {
    DEFAULT_HORIZON_FRAMES
}
fn default_steps() -> usize {
    DEFAULT_STEPS_PER_HOP
}
fn default_guidance() -> f32 {
    DEFAULT_GUIDANCE
}
fn default_temperature() -> f32 {
    DEFAULT_TEMPERATURE
}
fn default_position_fusion() -> f32 {
    symoflow_model::pipeline::DEFAULT_POSITION_FUSION
}
fn default_backend() -> String {
    DEFAULT_BACKEND.into()
}
fn default_contact_candidates() -> usize {
    DEFAULT_CONTACT_CANDIDATES
}
fn default_deadline_factor() -> f64 {
    DEFAULT_DEADLINE_FACTOR
}
fn default_prompt_key() -> String {
    DEFAULT_PROMPT_KEY.into()
}
fn default_rate() -> f64 {
    DEFAULT_CONTROL_RATE_HZ
}
fn default_crossfade() -> f64 {
    DEFAULT_CROSSFADE_MS
}
fn default_soft_start() -> f64 {
    DEFAULT_SOFT_START_S
}
fn default_command_valid_ms() -> u64 {
    symoflow_drivers::zenoh::DEFAULT_COMMAND_VALID_MS
}
fn default_slcan_baud() -> u32 {
    115_200
}
fn default_log_level() -> String {
    "info".into()
}
fn default_status_key() -> String {
    DEFAULT_STATUS_KEY.into()
}
fn default_status_rate() -> f64 {
    DEFAULT_STATUS_RATE_HZ
}

fn in_range(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::new(key, v, format!("must be in {lo}..={hi}")))
    }
}

fn frames_key(key: &str, v: usize, lo: usize, hi: usize) -> Result<(), ConfigError> {
    if v.is_multiple_of(4) && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::new(
            key,
            v,
            format!("must be a multiple of 4 in {lo}..={hi} frames"),
        ))
    }
}

/// Largest window the config accepts (the `paper` config's limit is 300 frames; a model's
/// own limit is checked when it loads).
pub const MAX_WINDOW_FRAMES: usize = 296;

impl DaemonConfig {
    /// Parses TOML text; `base_dir` resolves relative paths.
    pub fn from_toml_str(text: &str, base_dir: &Path) -> Result<Self, String> {
        let mut c: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        c.base_dir = base_dir.to_path_buf();
        Ok(c)
    }

    /// Reads and validates a config file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let c = Self::from_toml_str(&text, &base).map_err(|message| ConfigFileError::Parse {
            path: path.to_path_buf(),
            message: message.trim_end().to_string(),
        })?;
        c.validate().map_err(|error| ConfigFileError::Invalid {
            path: path.to_path_buf(),
            error,
        })?;
        Ok(c)
    }

    /// The robots folder: `robot.robots_dir` resolved against the file's folder, else the
    /// default ([`crate::paths::robots_dir`]).
    pub fn robots_dir(&self) -> PathBuf {
        self.robot
            .robots_dir
            .as_ref()
            .map_or_else(crate::paths::robots_dir, |d| self.resolve(d))
    }

    /// The model folder: `model.dir` resolved against the file's folder, else the shipped
    /// model ([`crate::paths::model_dir`]).
    pub fn model_dir(&self) -> PathBuf {
        self.model
            .dir
            .as_ref()
            .map_or_else(crate::paths::model_dir, |d| self.resolve(d))
    }

    /// A path from the file, resolved against its folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    /// Every value checked; the first problem is returned naming its key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let r = &self.robot;
        if r.name.is_empty() || r.name.contains(['/', '\\']) {
            return Err(ConfigError::new(
                "robot.name",
                format!("{:?}", r.name),
                "must be a robot folder name such as `op3` or `g1`",
            ));
        }
        let p = &self.partner;
        match p.source {
            PartnerSourceKind::Replay => {
                if p.file.is_none() {
                    return Err(ConfigError::new(
                        "partner.file",
                        "(missing)",
                        "a replay source needs a motion file (.bvh, .npy, .txt, .mvnx)",
                    ));
                }
            }
            PartnerSourceKind::Zenoh => {
                if p.key.is_empty() {
                    return Err(ConfigError::new(
                        "partner.key",
                        "\"\"",
                        "a zenoh key such as symoflow/partner/skeleton",
                    ));
                }
            }
            PartnerSourceKind::Natnet => {
                p.natnet.validate("partner.natnet.")?;
            }
            PartnerSourceKind::Mxtp => {
                p.mxtp.validate("partner.mxtp.")?;
            }
        }
        in_range("partner.speed", p.speed, 0.1, 10.0)?;
        for (i, v) in p.position_m.iter().enumerate() {
            in_range(&format!("partner.position_m[{i}]"), *v, -20.0, 20.0)?;
        }
        in_range("partner.yaw_rad", p.yaw_rad, -7.0, 7.0)?;
        in_range("partner.max_jump_m", p.max_jump_m, 0.01, 5.0)?;
        in_range("partner.bone_tolerance", p.bone_tolerance, 0.01, 1.0)?;
        if !(1..=300).contains(&p.calibration_frames) {
            return Err(ConfigError::new(
                "partner.calibration_frames",
                p.calibration_frames,
                "must be in 1..=300",
            ));
        }
        crate::partner::joint_map(self)?;
        self.validate_model()?;
        let c = &self.control;
        in_range(
            "control.rate_hz",
            c.rate_hz,
            CONTROL_RATE_RANGE_HZ.0,
            CONTROL_RATE_RANGE_HZ.1,
        )?;
        in_range("control.crossfade_ms", c.crossfade_ms, 0.0, 1000.0)?;
        in_range("control.soft_start_s", c.soft_start_s, 0.0, 10.0)?;
        if let Some(p) = c.realtime_priority {
            in_range("control.realtime_priority", f64::from(p), 1.0, 99.0)?;
        }
        if let DriverSection::Can { buses, kp, kd, .. } = &self.driver {
            if buses.is_empty() {
                return Err(ConfigError::new(
                    "driver.buses",
                    "{}",
                    "name the interface or serial device of every bus in the robot's driver.toml",
                ));
            }
            if let Some(kp) = kp {
                in_range("driver.kp", *kp, 0.0, 500.0)?;
            }
            if let Some(kd) = kd {
                in_range("driver.kd", *kd, 0.0, 5.0)?;
            }
        }
        if let DriverSection::Zenoh { session, .. } = &self.driver
            && !session.is_set()
        {
            return Err(ConfigError::new(
                "driver.session",
                "(no endpoints)",
                "name `listen` or `connect` endpoints, e.g. connect = [\"tcp/127.0.0.1:7447\"]",
            ));
        }
        self.safety.validate("safety.")?;
        if let Some(a) = &self.access {
            a.validate(self)?;
        }
        let t = &self.telemetry;
        in_range("telemetry.status_rate_hz", t.status_rate_hz, 0.1, 50.0)?;
        if t.log_level
            .parse::<tracing_subscriber::EnvFilter>()
            .is_err()
        {
            return Err(ConfigError::new(
                "telemetry.log_level",
                format!("{:?}", t.log_level),
                "a tracing filter such as `info` or `symoflow_daemon=debug`",
            ));
        }
        if t.status_key.is_empty() {
            return Err(ConfigError::new(
                "telemetry.status_key",
                "\"\"",
                "a zenoh key",
            ));
        }
        Ok(())
    }

    fn validate_model(&self) -> Result<(), ConfigError> {
        let m = &self.model;
        if m.prompt.trim().is_empty() {
            return Err(ConfigError::new(
                "model.prompt",
                "\"\"",
                "a sentence describing the interaction",
            ));
        }
        frames_key("model.hop_frames", m.hop_frames, 4, 64)?;
        frames_key("model.window_frames", m.window_frames, 8, MAX_WINDOW_FRAMES)?;
        frames_key("model.horizon_frames", m.horizon_frames, 0, 64)?;
        if m.hop_frames + m.horizon_frames > m.window_frames {
            return Err(ConfigError::new(
                "model.window_frames",
                m.window_frames,
                format!(
                    "must hold the hop and the horizon ({} + {} frames)",
                    m.hop_frames, m.horizon_frames
                ),
            ));
        }
        if !(1..=50).contains(&m.steps_per_hop) {
            return Err(ConfigError::new(
                "model.steps_per_hop",
                m.steps_per_hop,
                "must be in 1..=50",
            ));
        }
        in_range("model.guidance", f64::from(m.guidance), 1.0, 10.0)?;
        in_range("model.temperature", f64::from(m.temperature), 0.0, 5.0)?;
        in_range(
            "model.position_fusion",
            f64::from(m.position_fusion),
            0.0,
            1000.0,
        )?;
        in_range("model.deadline_factor", m.deadline_factor, 0.1, 10.0)?;
        if !(1..=16).contains(&m.contact_candidates) {
            return Err(ConfigError {
                key: "model.contact_candidates".into(),
                value: m.contact_candidates.to_string(),
                allowed: "must be in 1..=16 (1: no contact guidance)".into(),
            });
        }
        if let Some(t) = m.threads
            && !(1..=256).contains(&t)
        {
            return Err(ConfigError::new("model.threads", t, "must be in 1..=256"));
        }
        if !["flex", "ndarray"].contains(&m.backend.as_str()) {
            return Err(ConfigError::new(
                "model.backend",
                format!("{:?}", m.backend),
                "one of flex, ndarray",
            ));
        }
        Ok(())
    }

    /// The robot's name substituted into a `{robot}` key.
    pub fn key_for(&self, template: &str) -> String {
        template.replace("{robot}", &self.robot.name)
    }

    /// The keys whose change needs a restart, comparing `self` (running) with `new`.
    pub fn restart_keys(&self, new: &Self) -> Vec<&'static str> {
        let mut keys = Vec::new();
        if self.robot != new.robot {
            keys.push("robot");
        }
        if self.partner != new.partner {
            keys.push("partner");
        }
        let (mut a, mut b) = (self.model.clone(), new.model.clone());
        a.prompt.clear();
        b.prompt.clear();
        if a != b {
            keys.push("model (all but model.prompt)");
        }
        if self.control != new.control {
            keys.push("control");
        }
        let strip = |d: &DriverSection| match d.clone() {
            DriverSection::Can {
                transport,
                buses,
                slcan_baud_rate,
                stop_action,
                ..
            } => DriverSection::Can {
                transport,
                buses,
                slcan_baud_rate,
                kp: None,
                kd: None,
                stop_action,
            },
            other => other,
        };
        if strip(&self.driver) != strip(&new.driver) {
            keys.push("driver (all but driver.kp / driver.kd)");
        }
        if self.telemetry != new.telemetry {
            keys.push("telemetry");
        }
        if self.access != new.access {
            keys.push("access");
        }
        keys
    }

    /// The JSON Schema of the file.
    pub fn json_schema() -> serde_json::Value {
        serde_json::to_value(schemars::schema_for!(DaemonConfig)).unwrap_or_default()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[robot]
name = "op3"
[partner]
source = "replay"
file = "wave.npy"
[driver]
kind = "mock"
"#;

    fn parse(text: &str) -> Result<DaemonConfig, String> {
        let c = DaemonConfig::from_toml_str(text, Path::new("/cfg"))?;
        c.validate().map_err(|e| e.to_string())?;
        Ok(c)
    }

    #[test]
    fn minimal_config_takes_the_named_defaults() {
        let c = parse(MINIMAL).unwrap();
        assert_eq!(c.control.rate_hz, DEFAULT_CONTROL_RATE_HZ);
        assert_eq!(c.model.hop_frames, DEFAULT_HOP_FRAMES);
        assert_eq!(c.model.prompt, DEFAULT_PROMPT);
        assert_eq!(c.robot.mode, RobotMode::UpperBody);
        assert_eq!(
            c.resolve(c.partner.file.as_deref().unwrap()),
            Path::new("/cfg/wave.npy")
        );
    }

    #[test]
    fn a_realtime_priority_outside_1_to_99_is_refused_by_key() {
        for bad in ["0", "100"] {
            let e = parse(&format!(
                "{MINIMAL}\n[control]\nrealtime_priority = {bad}\n"
            ))
            .unwrap_err();
            assert!(
                e.contains("control.realtime_priority") && e.contains("1..=99"),
                "{e}"
            );
        }
        let e = parse(&format!("{MINIMAL}\n[control]\nrealtime_priority = 300\n")).unwrap_err();
        assert!(e.contains("realtime_priority"), "{e}");
        let c = parse(&format!("{MINIMAL}\n[control]\nrealtime_priority = 80\n")).unwrap();
        assert_eq!(c.control.realtime_priority, Some(80));
        assert_eq!(parse(MINIMAL).unwrap().control.realtime_priority, None);
    }

    #[test]
    fn unknown_keys_are_named() {
        let e = parse(&format!("{MINIMAL}\n[control]\nrate = 100\n")).unwrap_err();
        assert!(e.contains("rate"), "{e}");
        let e = parse(&MINIMAL.replace("[robot]", "[robot]\ncolour = 1")).unwrap_err();
        assert!(e.contains("colour"), "{e}");
        let e = parse(&MINIMAL.replace("kind = \"mock\"", "kind = \"ethercat\"")).unwrap_err();
        assert!(e.contains("ethercat"), "{e}");
    }

    #[test]
    fn bad_values_name_key_value_and_range() {
        let e = parse(&format!("{MINIMAL}\n[control]\nrate_hz = 1000\n")).unwrap_err();
        assert_eq!(
            e,
            "config key `control.rate_hz` = 1000: must be in 50..=500"
        );
        let e = parse(&format!("{MINIMAL}\n[model]\nhop_frames = 6\n")).unwrap_err();
        assert!(e.starts_with("config key `model.hop_frames` = 6"), "{e}");
        let e = parse(&format!("{MINIMAL}\n[safety]\nmax_step_rad = nan\n")).unwrap_err();
        assert!(
            e.contains("safety.max_step_rad") && e.contains("NaN"),
            "{e}"
        );
        let e = parse(&format!(
            "{MINIMAL}\n[model]\nwindow_frames = 8\nhop_frames = 8\n"
        ))
        .unwrap_err();
        assert!(e.contains("model.window_frames"), "{e}");
        let e = parse(&MINIMAL.replace("file = \"wave.npy\"", "")).unwrap_err();
        assert!(e.contains("partner.file"), "{e}");
        let e = parse(&format!("{MINIMAL}\n[model]\nmode = \"psychic\"\n")).unwrap_err();
        assert!(e.contains("psychic") && e.contains("anticipation"), "{e}");
        let c = parse(&format!("{MINIMAL}\n[model]\nmode = \"anticipation\"\n")).unwrap();
        assert_eq!(c.model.mode, EngineMode::Anticipation);
        let mut text = MINIMAL.to_string();
        text.push_str("\n[partner.joint_map]\nhips = \"Hips\"\n");
        let e = parse(&text).unwrap_err();
        assert!(e.contains("partner.joint_map.hips"), "{e}");
    }

    #[test]
    fn mocap_sources_name_their_missing_and_bad_keys() {
        let natnet = MINIMAL.replace("source = \"replay\"", "source = \"natnet\"");
        let e = parse(&natnet).unwrap_err();
        assert!(e.contains("partner.natnet.up_axis"), "{e}");
        let ok = format!("{natnet}\n[partner.natnet]\nup_axis = \"y\"\nbone_poses = \"local\"\n");
        let c = parse(&ok).unwrap();
        assert_eq!(c.partner.natnet.command_port, 1510);
        assert_eq!(c.partner.natnet.multicast_group, "239.255.42.99");
        for (line, key) in [
            (
                "multicast_group = \"10.0.0.1\"",
                "partner.natnet.multicast_group",
            ),
            ("server = \"motive.local\"", "partner.natnet.server"),
            ("preset = \"vicon\"", "partner.natnet.preset"),
            ("link_timeout_ms = 5", "partner.natnet.link_timeout_ms"),
            ("command_port = 0", "partner.natnet.command_port"),
        ] {
            let e = parse(&format!("{ok}{line}\n")).unwrap_err();
            assert!(e.contains(key), "{line}: {e}");
        }
        let e = parse(&format!("{ok}up = \"z\"\n")).unwrap_err();
        assert!(e.contains("up"), "{e}");
        let e = parse(&ok.replace("\"local\"", "\"relative\"")).unwrap_err();
        assert!(e.contains("relative"), "{e}");

        let mxtp = MINIMAL.replace("source = \"replay\"", "source = \"mxtp\"");
        let e = parse(&mxtp).unwrap_err();
        assert!(e.contains("partner.mxtp.position_unit"), "{e}");
        let ok = format!("{mxtp}\n[partner.mxtp]\nposition_unit = \"cm\"\n");
        assert_eq!(parse(&ok).unwrap().partner.mxtp.listen, "0.0.0.0:9763");
        let e = parse(&format!("{ok}listen = \"9763\"\n")).unwrap_err();
        assert!(e.contains("partner.mxtp.listen"), "{e}");
        let e = parse(&ok.replace("\"cm\"", "\"mm\"")).unwrap_err();
        assert!(e.contains("mm"), "{e}");
    }

    #[test]
    fn restart_keys_tell_live_from_restart() {
        let a = parse(MINIMAL).unwrap();
        let mut b = a.clone();
        b.model.prompt = "Two people shake hands.".into();
        b.safety.max_step_rad = Some(0.02);
        assert!(a.restart_keys(&b).is_empty());
        b.control.rate_hz = 200.0;
        assert_eq!(a.restart_keys(&b), vec!["control"]);
    }

    #[test]
    fn schema_names_every_section() {
        let s = DaemonConfig::json_schema().to_string();
        for k in [
            "robot",
            "partner",
            "model",
            "control",
            "driver",
            "safety",
            "telemetry",
        ] {
            assert!(s.contains(&format!("\"{k}\"")), "{k}");
        }
    }
}
