//! Retarget presets (`robots/<robot>/retarget.toml`): which robot frames track which SMPL-22
//! joints, the human-to-robot scale table, posture reference, velocity limits, IK and filter
//! settings, and the joints of the upper-body mode. Parsed with `deny_unknown_fields` and checked
//! against the robot model (every name must exist).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::filter::FilterKind;
use symoflow_motion::skeleton::JOINT_NAMES;

use crate::error::PresetError;
use crate::model::RobotModel;

/// IK damping when the preset does not set it (m; the DLS lambda).
pub const DEFAULT_IK_DAMPING: f64 = 0.05;
/// IK iterations per frame when the preset does not set it.
pub const DEFAULT_IK_ITERATIONS: usize = 12;
/// Self-collision margin when the preset does not set it (m): the IK keeps every collision pair
/// at least this far apart (surface to surface).
pub const DEFAULT_SELF_COLLISION_MARGIN_M: f64 = 0.015;
/// Pairs closer than margin + this (m) enter the IK's step as constraints.
pub const DEFAULT_SELF_COLLISION_INFLUENCE_M: f64 = 0.02;
/// Largest accepted self-collision margin (m): more keeps a hand off the body it must reach.
pub const MAX_SELF_COLLISION_MARGIN_M: f64 = 0.2;
/// Largest accepted influence distance (m).
pub const MAX_SELF_COLLISION_INFLUENCE_M: f64 = 1.0;
/// One-euro filter defaults.
pub const DEFAULT_FILTER_MIN_CUTOFF_HZ: f64 = 2.0;
/// Tracking filter default bandwidth (Hz).
pub const DEFAULT_FILTER_BANDWIDTH_HZ: f64 = 2.0;
/// One-euro filter defaults.
pub const DEFAULT_FILTER_BETA: f64 = 0.3;
/// One-euro filter defaults.
pub const DEFAULT_FILTER_D_CUTOFF_HZ: f64 = 1.0;

/// A whole retarget preset.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RetargetPreset {
    /// Robot name (the folder under `robots/`).
    pub robot: String,
    /// The MJCF file, relative to the preset file.
    pub mjcf: PathBuf,
    /// The robot's base body (the one with the free joint).
    pub base_body: String,
    /// Human-to-robot scaling.
    pub scale: ScaleTable,
    /// Tracked frames.
    pub target: Vec<TargetSpec>,
    /// Posture regularisation.
    pub posture: Posture,
    /// Joint limits used by the IK.
    pub limits: Limits,
    /// Mode definitions.
    pub modes: Modes,
    /// IK settings.
    #[serde(default)]
    pub ik: IkSettings,
    /// Output filter settings.
    #[serde(default)]
    pub filter: FilterSettings,
    /// Self-collision avoidance (on unless the preset turns it off).
    #[serde(default)]
    pub self_collision: SelfCollisionSettings,
    /// Planted feet in full-body mode (on unless the preset turns it off).
    #[serde(default)]
    pub contact: ContactSettings,
    /// The folder of the preset file (set by [`RetargetPreset::from_file`]).
    #[serde(skip)]
    pub dir: PathBuf,
}

/// Human-to-robot scale table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScaleTable {
    /// Pelvis height (m, above the lowest joint in the rest pose) of the human the table was
    /// written for.
    pub reference_human_pelvis_height_m: f64,
    /// Robot base height (m) that the reference human's pelvis height maps onto.
    pub robot_base_height_m: f64,
    /// Bone scale for SMPL joints not in `bones`.
    pub default: f64,
    /// Robot length / human length of the bone ending at each SMPL-22 joint.
    #[serde(default)]
    pub bones: BTreeMap<String, f64>,
}

/// One tracked frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// SMPL-22 joint name.
    pub human: String,
    /// Robot body or site name.
    pub robot: String,
    /// Weight of the position error (per metre).
    #[serde(default)]
    pub position_weight: f64,
    /// Weight of the orientation error (per radian).
    #[serde(default)]
    pub orientation_weight: f64,
    /// Robot frame orientation (w x y z) when the human joint is in its T-pose rest.
    #[serde(default = "identity_wxyz")]
    pub orientation_offset_wxyz: [f64; 4],
    /// Added to the position target (m), in the human's facing frame (x forward, y left, z up):
    /// corrects where the robot's proportions put a frame differently from the scaled human's.
    #[serde(default)]
    pub position_offset_m: [f64; 3],
}

fn identity_wxyz() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

/// Posture regularisation.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Posture {
    /// Weight of the pull towards `reference`, per joint.
    pub weight: f64,
    /// Reference angles (rad); joints not listed: 0.
    #[serde(default)]
    pub reference: BTreeMap<String, f64>,
}

/// Joint limits used by the IK.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Velocity limit (rad/s or m/s) of joints not in `velocity_rad_s`.
    pub default_velocity_rad_s: f64,
    /// Per-joint velocity limits.
    #[serde(default)]
    pub velocity_rad_s: BTreeMap<String, f64>,
    /// The model's joint ranges are shrunk by this at each end.
    #[serde(default)]
    pub range_margin_rad: f64,
}

/// Mode definitions.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Modes {
    /// Joints that move in upper-body mode.
    pub upper_body_joints: Vec<String>,
}

/// IK settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IkSettings {
    /// Damping of the least squares (lambda).
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// Iterations per frame.
    #[serde(default = "default_iterations")]
    pub iterations: usize,
    /// Acceleration regularisation (s): each frame's solve is also pulled towards the
    /// constant-velocity prediction from the two frames before it, with weight
    /// `(smoothing_s / dt)^4` per joint (rad^2 counted like m^2). It damps frame-to-frame noise
    /// but, unlike a low-pass filter, does not lag a motion of constant velocity. 0 turns it off.
    #[serde(default)]
    pub smoothing_s: f64,
}

fn default_damping() -> f64 {
    DEFAULT_IK_DAMPING
}
fn default_iterations() -> usize {
    DEFAULT_IK_ITERATIONS
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            damping: DEFAULT_IK_DAMPING,
            iterations: DEFAULT_IK_ITERATIONS,
            smoothing_s: 0.0,
        }
    }
}

/// One-euro filter settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterSettings {
    /// Whether the output filter runs.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Which filter: `one_euro` (the default) or `tracking`.
    #[serde(default)]
    pub kind: FilterKind,
    /// Whole-clip retargeting ([`crate::Retargeter::retarget`], where every frame is known):
    /// instead of the streaming filter, a zero-phase low-pass of the solved trajectory at this
    /// cut-off (Hz; [`crate::zero_phase_lowpass`]), then the joint ranges, velocity
    /// limits and self-collision projection again. 0: the streaming filter there too.
    #[serde(default)]
    pub zero_phase_hz: f64,
    /// Also in upper-body mode (off by default: a fixed-base robot's arms then follow the human
    /// without the streaming filter's lag, faster than the G1's position actuators track
    /// without brushing its hips: 19 against 7 of 1620 DeepMimic frames touching in MuJoCo,
    /// tests/tests/retarget_cli.rs).
    #[serde(default)]
    pub zero_phase_upper_body: bool,
    /// The tracking filter's bandwidth (Hz).
    #[serde(default = "default_bandwidth")]
    pub bandwidth_hz: f64,
    /// Cut-off at rest (Hz).
    #[serde(default = "default_min_cutoff")]
    pub min_cutoff_hz: f64,
    /// Cut-off increase per unit speed.
    #[serde(default = "default_beta")]
    pub beta: f64,
    /// Cut-off of the speed estimate (Hz).
    #[serde(default = "default_d_cutoff")]
    pub d_cutoff_hz: f64,
}

fn default_bandwidth() -> f64 {
    DEFAULT_FILTER_BANDWIDTH_HZ
}
fn default_min_cutoff() -> f64 {
    DEFAULT_FILTER_MIN_CUTOFF_HZ
}
fn default_beta() -> f64 {
    DEFAULT_FILTER_BETA
}
fn default_d_cutoff() -> f64 {
    DEFAULT_FILTER_D_CUTOFF_HZ
}

impl Default for FilterSettings {
    fn default() -> Self {
        FilterSettings {
            enabled: true,
            kind: FilterKind::OneEuro,
            zero_phase_hz: 0.0,
            zero_phase_upper_body: false,
            bandwidth_hz: DEFAULT_FILTER_BANDWIDTH_HZ,
            min_cutoff_hz: DEFAULT_FILTER_MIN_CUTOFF_HZ,
            beta: DEFAULT_FILTER_BETA,
            d_cutoff_hz: DEFAULT_FILTER_D_CUTOFF_HZ,
        }
    }
}

/// Self-collision avoidance: the IK keeps the MJCF's collision geoms apart (the pairs MuJoCo
/// would collide), by at least `margin_m`; in upper-body mode unless `enabled = false`, in
/// full-body mode only with `full_body = true`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelfCollisionSettings {
    /// Whether the IK avoids self-collision.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Smallest surface-to-surface distance (m) the IK allows between a collision pair.
    #[serde(default = "default_self_collision_margin")]
    pub margin_m: f64,
    /// The margin in full-body mode (m; default `margin_m`): standing and stepping put the legs
    /// close together, which an upper-body margin sized for lagging arms would forbid.
    #[serde(default)]
    pub full_body_margin_m: Option<f64>,
    /// Pairs closer than `margin_m` + this (m) constrain the IK's step; farther ones are not
    /// measured beyond a bounding-sphere test.
    #[serde(default = "default_self_collision_influence")]
    pub influence_m: f64,
    /// Also in full-body mode (upper-body mode, the fixed base, always has it when `enabled`).
    /// Off by default: with the floating base, the constraints switching on and off frame to
    /// frame on lying and rolling clips raised the robot's jitter above the human's on 3 of the
    /// 15 DeepMimic clips (g1 getup_faceup 145 -> 655 m/s^3).
    #[serde(default)]
    pub full_body: bool,
}

/// Contact-aware foot targets in full-body mode: a human foot that stands still on the floor is
/// held where it landed (its target stops following the human's foot frame by frame) and
/// weighted more, so the robot's foot stays put under it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactSettings {
    /// Whether planted feet are held.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// A foot is planted when its ankle is less than this (m, human) above the human's
    /// planted-ankle height ...
    #[serde(default = "default_contact_height")]
    pub height_m: f64,
    /// ... and moves horizontally slower than this (m/s, human). It lifts off above 1.5 x the
    /// height or 2 x the speed (hysteresis, so noise does not flicker it).
    #[serde(default = "default_contact_speed")]
    pub speed_m_s: f64,
    /// Multiplies the ankle target's position weight while the foot is planted.
    #[serde(default = "default_contact_weight")]
    pub weight: f64,
    /// After lift-off, the held target blends back into the human's foot over this time (s):
    /// the target never jumps.
    #[serde(default = "default_contact_release")]
    pub release_s: f64,
}

fn default_contact_height() -> f64 {
    0.03
}
fn default_contact_speed() -> f64 {
    0.3
}
fn default_contact_weight() -> f64 {
    10.0
}
fn default_contact_release() -> f64 {
    0.2
}

impl Default for ContactSettings {
    fn default() -> Self {
        ContactSettings {
            enabled: true,
            height_m: default_contact_height(),
            speed_m_s: default_contact_speed(),
            weight: default_contact_weight(),
            release_s: default_contact_release(),
        }
    }
}

fn default_true() -> bool {
    true
}
fn default_self_collision_margin() -> f64 {
    DEFAULT_SELF_COLLISION_MARGIN_M
}
fn default_self_collision_influence() -> f64 {
    DEFAULT_SELF_COLLISION_INFLUENCE_M
}

impl Default for SelfCollisionSettings {
    fn default() -> Self {
        SelfCollisionSettings {
            enabled: true,
            margin_m: DEFAULT_SELF_COLLISION_MARGIN_M,
            full_body_margin_m: None,
            influence_m: DEFAULT_SELF_COLLISION_INFLUENCE_M,
            full_body: false,
        }
    }
}

impl RetargetPreset {
    /// Reads and statically validates a preset file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<RetargetPreset, PresetError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| PresetError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let mut preset: RetargetPreset = toml::from_str(&text).map_err(|e| PresetError::Toml {
            file: path.to_path_buf(),
            message: e.to_string(),
        })?;
        preset.dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        preset.validate().map_err(|message| PresetError::Invalid {
            file: path.to_path_buf(),
            message,
        })?;
        Ok(preset)
    }

    /// The MJCF path, resolved against the preset's folder.
    pub fn mjcf_path(&self) -> PathBuf {
        self.dir.join(&self.mjcf)
    }

    /// Checks values that need no robot model; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{key} = {v}: must be > 0"))
            }
        };
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{key} = {v}: must be >= 0"))
            }
        };
        positive(
            "scale.reference_human_pelvis_height_m",
            self.scale.reference_human_pelvis_height_m,
        )?;
        positive("scale.robot_base_height_m", self.scale.robot_base_height_m)?;
        positive("scale.default", self.scale.default)?;
        for (name, &v) in &self.scale.bones {
            if !JOINT_NAMES.contains(&name.as_str()) {
                return Err(format!("scale.bones.{name}: not an SMPL-22 joint"));
            }
            positive(&format!("scale.bones.{name}"), v)?;
        }
        if self.target.is_empty() {
            return Err("target: at least one [[target]] is needed".to_string());
        }
        for (i, t) in self.target.iter().enumerate() {
            if !JOINT_NAMES.contains(&t.human.as_str()) {
                return Err(format!(
                    "target[{i}].human = \"{}\": not an SMPL-22 joint",
                    t.human
                ));
            }
            non_negative(&format!("target[{i}].position_weight"), t.position_weight)?;
            non_negative(
                &format!("target[{i}].orientation_weight"),
                t.orientation_weight,
            )?;
            if t.position_offset_m.iter().any(|v| !v.is_finite()) {
                return Err(format!("target[{i}].position_offset_m: not finite"));
            }
            let n: f64 = t.orientation_offset_wxyz.iter().map(|v| v * v).sum();
            if !(n.is_finite() && n > 1e-12) {
                return Err(format!(
                    "target[{i}].orientation_offset_wxyz: zero quaternion"
                ));
            }
        }
        non_negative("posture.weight", self.posture.weight)?;
        positive(
            "limits.default_velocity_rad_s",
            self.limits.default_velocity_rad_s,
        )?;
        for (name, &v) in &self.limits.velocity_rad_s {
            positive(&format!("limits.velocity_rad_s.{name}"), v)?;
        }
        non_negative("limits.range_margin_rad", self.limits.range_margin_rad)?;
        non_negative("ik.damping", self.ik.damping)?;
        if self.ik.iterations == 0 || self.ik.iterations > 1000 {
            return Err(format!(
                "ik.iterations = {}: must be in 1..=1000",
                self.ik.iterations
            ));
        }
        let within = |key: &str, v: f64, max: f64| {
            if v.is_finite() && (0.0..=max).contains(&v) {
                Ok(())
            } else {
                Err(format!("{key} = {v}: must be in 0..={max} (m)"))
            }
        };
        within(
            "self_collision.margin_m",
            self.self_collision.margin_m,
            MAX_SELF_COLLISION_MARGIN_M,
        )?;
        if let Some(m) = self.self_collision.full_body_margin_m {
            within(
                "self_collision.full_body_margin_m",
                m,
                MAX_SELF_COLLISION_MARGIN_M,
            )?;
        }
        within(
            "self_collision.influence_m",
            self.self_collision.influence_m,
            MAX_SELF_COLLISION_INFLUENCE_M,
        )?;
        positive("filter.min_cutoff_hz", self.filter.min_cutoff_hz)?;
        non_negative("filter.beta", self.filter.beta)?;
        positive("filter.d_cutoff_hz", self.filter.d_cutoff_hz)?;
        positive("filter.bandwidth_hz", self.filter.bandwidth_hz)?;
        non_negative("filter.zero_phase_hz", self.filter.zero_phase_hz)?;
        non_negative("ik.smoothing_s", self.ik.smoothing_s)?;
        positive("contact.height_m", self.contact.height_m)?;
        positive("contact.speed_m_s", self.contact.speed_m_s)?;
        positive("contact.weight", self.contact.weight)?;
        non_negative("contact.release_s", self.contact.release_s)?;
        Ok(())
    }

    /// Checks every name against the model (robot frames, joints, the base body).
    pub fn validate_against(&self, model: &RobotModel) -> Result<(), String> {
        if model.body_id(&self.base_body).is_none() {
            return Err(format!("base_body = \"{}\": no such body", self.base_body));
        }
        for (i, t) in self.target.iter().enumerate() {
            if model.frame(&t.robot).is_none() {
                return Err(format!(
                    "target[{i}].robot = \"{}\": no such body or site",
                    t.robot
                ));
            }
        }
        let joint = |key: String, name: &str| {
            if model.joint_id(name).is_some() {
                Ok(())
            } else {
                Err(format!("{key}: no joint '{name}'"))
            }
        };
        for name in self.posture.reference.keys() {
            joint(format!("posture.reference.{name}"), name)?;
        }
        for name in self.limits.velocity_rad_s.keys() {
            joint(format!("limits.velocity_rad_s.{name}"), name)?;
        }
        for name in &self.modes.upper_body_joints {
            joint("modes.upper_body_joints".to_string(), name)?;
        }
        Ok(())
    }
}
