//! One source of limits: the robot's `safety.toml` (its defaults), the daemon config's
//! `[safety]` (the operator's overrides) and the MJCF ranges, resolved into one
//! [`SafetyLimits`] per robot and joint, every value validated with a message naming its key.
//!
//! Layers, later ones replace earlier ones key by key: built-in defaults -> the robot file's
//! all-joint values -> the robot file's `[joints.<name>]` -> the config's all-joint values ->
//! the config's `[safety.joints.<name>]`. Position limits are the MJCF range inside
//! `range_margin_rad`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use symoflow_drivers::StopAction;
use symoflow_motion::skeleton::JOINT_NAMES;
use symoflow_retarget::RobotModel;

use crate::config::ConfigError;

/// The robot folder's safety file.
pub const SAFETY_FILE: &str = "safety.toml";

/// Built-in defaults, used where neither the robot file nor the config names a value.
pub const DEFAULT_RANGE_MARGIN_RAD: f64 = 0.02;
pub const DEFAULT_VELOCITY_RAD_S: f64 = 2.0;
pub const DEFAULT_ACCELERATION_RAD_S2: f64 = 20.0;
pub const DEFAULT_MAX_DEVIATION_RAD: f64 = 0.5;
pub const DEFAULT_MAX_STEP_RAD: f64 = 0.05;
pub const DEFAULT_MIN_SEPARATION_M: f64 = 0.10;
pub const DEFAULT_SLOW_SEPARATION_M: f64 = 0.50;
pub const DEFAULT_CONTACT_SPEED_SCALE: f64 = 0.3;
pub const DEFAULT_HOLD_AFTER_MS: f64 = 500.0;
pub const DEFAULT_DISABLE_AFTER_MS: f64 = 3000.0;
pub const DEFAULT_OVERRUN_HOLD_AFTER_MS: f64 = 1000.0;
/// The commanded pose keeps the robot's own collision geoms this far apart (m): below the
/// retargeter's own margins (4 cm upper body, 2 cm full body), so the guard acts only on what
/// the filters and joint limits made of a collision-free target.
pub const DEFAULT_SELF_COLLISION_MIN_M: f64 = 0.01;
/// Radii of the partner's body parts, m: torso bones, head, upper and lower limbs, hands and
/// feet (spheres at the wrists and ankles' children).
pub const DEFAULT_PARTNER_RADII_M: PartnerRadii = PartnerRadii {
    torso_m: 0.14,
    head_m: 0.12,
    upper_arm_m: 0.06,
    forearm_m: 0.05,
    hand_m: 0.07,
    thigh_m: 0.08,
    shin_m: 0.06,
    foot_m: 0.05,
};

/// An optional value in `lo..=hi` (finite); the error names `prefix` + `name`.
fn check_range(
    prefix: &str,
    name: &str,
    v: Option<f64>,
    lo: f64,
    hi: f64,
) -> Result<(), ConfigError> {
    match v {
        Some(v) if !(v.is_finite() && (lo..=hi).contains(&v)) => Err(ConfigError {
            key: format!("{prefix}{name}"),
            value: v.to_string(),
            allowed: format!("must be in {lo}..={hi}"),
        }),
        _ => Ok(()),
    }
}

/// Per-joint values; every field optional so a layer replaces only what it names.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JointLimitValues {
    /// Margin inside the MJCF range at each end, rad (0..=0.5).
    pub range_margin_rad: Option<f64>,
    /// Largest speed, rad/s (0.01..=50).
    pub velocity_rad_s: Option<f64>,
    /// Largest acceleration, rad/s^2 (0.1..=10000).
    pub acceleration_rad_s2: Option<f64>,
    /// Largest jerk, rad/s^3 (optional; 1..=1e6).
    pub jerk_rad_s3: Option<f64>,
    /// Largest effort, N m (where the driver measures it; optional, 0.01..=1000): above it the
    /// joint stops pushing (its target goes to the measured position).
    pub effort_nm: Option<f64>,
    /// Largest distance of a target from the measured position, rad (0.01..=3.2).
    pub max_deviation_rad: Option<f64>,
}

impl JointLimitValues {
    fn over(&self, base: &JointLimitValues) -> JointLimitValues {
        JointLimitValues {
            range_margin_rad: self.range_margin_rad.or(base.range_margin_rad),
            velocity_rad_s: self.velocity_rad_s.or(base.velocity_rad_s),
            acceleration_rad_s2: self.acceleration_rad_s2.or(base.acceleration_rad_s2),
            jerk_rad_s3: self.jerk_rad_s3.or(base.jerk_rad_s3),
            effort_nm: self.effort_nm.or(base.effort_nm),
            max_deviation_rad: self.max_deviation_rad.or(base.max_deviation_rad),
        }
    }

    fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let check = |name: &str, v, lo, hi| check_range(prefix, name, v, lo, hi);
        check("range_margin_rad", self.range_margin_rad, 0.0, 0.5)?;
        check("velocity_rad_s", self.velocity_rad_s, 0.01, 50.0)?;
        check(
            "acceleration_rad_s2",
            self.acceleration_rad_s2,
            0.1,
            10_000.0,
        )?;
        check("jerk_rad_s3", self.jerk_rad_s3, 1.0, 1e6)?;
        check("effort_nm", self.effort_nm, 0.01, 1000.0)?;
        check("max_deviation_rad", self.max_deviation_rad, 0.01, 3.2)?;
        Ok(())
    }
}

/// An axis-aligned box in the robot's world frame that named end-effector frames (bodies or
/// sites) must stay in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceSpec {
    /// Body or site names of the MJCF.
    pub frames: Vec<String>,
    /// Lower corner (x, y, z), m.
    pub min_m: [f64; 3],
    /// Upper corner (x, y, z), m.
    pub max_m: [f64; 3],
}

/// A contact with the partner that is allowed (at reduced speed), e.g. a handshake.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AllowedContact {
    /// A body of the robot's MJCF (its collision geoms).
    pub robot: String,
    /// An SMPL-22 joint of the partner: its hand / foot sphere and the bone that ends there.
    pub partner: String,
    /// Speed scale (0..=1) while the two are within `separation.slow_m`.
    #[serde(default)]
    pub speed_scale: Option<f64>,
}

/// Radii of the partner's body capsules, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PartnerRadii {
    pub torso_m: f64,
    pub head_m: f64,
    pub upper_arm_m: f64,
    pub forearm_m: f64,
    pub hand_m: f64,
    pub thigh_m: f64,
    pub shin_m: f64,
    pub foot_m: f64,
}

/// Speed and separation monitoring.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SeparationSpec {
    /// Off: the partner's body is not monitored (a robot with nobody near it).
    pub enabled: Option<bool>,
    /// Protective separation, m (0..=2): no command brings a robot link closer to the
    /// partner's body than this; the speed is 0 there.
    pub min_m: Option<f64>,
    /// Full speed beyond this separation, m (> min_m, ..=5); linearly slower below it.
    pub slow_m: Option<f64>,
    /// Contacts allowed at reduced speed (replaces the robot file's list when given).
    pub allowed_contact: Option<Vec<AllowedContact>>,
    /// Radii of the partner's capsules.
    pub partner_radii: Option<PartnerRadii>,
}

/// The robot's own body: no command brings two of its collision geoms (the pairs MuJoCo would
/// collide) closer than `min_m`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SelfCollisionSpec {
    /// Off: the commanded pose is not checked against itself.
    pub enabled: Option<bool>,
    /// Smallest surface-to-surface distance, m (0..=0.2).
    pub min_m: Option<f64>,
}

/// What happens when the partner's stream goes stale.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WatchdogSpec {
    /// Hold the last command when no partner frame came for this long, ms (10..=60000).
    pub hold_after_ms: Option<f64>,
    /// Then the stale action, latched until `symoflow reset`, ms (> hold_after_ms).
    pub disable_after_ms: Option<f64>,
    /// `damp` or `disable_torque` (or `hold`).
    #[schemars(with = "Option<String>")]
    pub stale_action: Option<StopAction>,
    /// Hold the last command when the plan has been starved (hops overrunning) this long, ms
    /// (10..=60000); it follows again with the next plan.
    pub overrun_hold_after_ms: Option<f64>,
}

/// Safety values as a robot file or the daemon config writes them: every key optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SafetySpec {
    /// Every joint: margin inside the MJCF range, rad.
    pub range_margin_rad: Option<f64>,
    /// Every joint: largest speed, rad/s.
    pub velocity_rad_s: Option<f64>,
    /// Every joint: largest acceleration, rad/s^2.
    pub acceleration_rad_s2: Option<f64>,
    /// Every joint: largest jerk, rad/s^3 (optional).
    pub jerk_rad_s3: Option<f64>,
    /// Every joint: largest effort, N m (optional).
    pub effort_nm: Option<f64>,
    /// Every joint: largest distance of a target from the measured position, rad.
    pub max_deviation_rad: Option<f64>,
    /// Every joint: largest change of a target in one control tick, rad (0.001..=1).
    pub max_step_rad: Option<f64>,
    /// Per joint, by MJCF joint name.
    #[serde(default)]
    pub joints: BTreeMap<String, JointLimitValues>,
    /// End-effector workspace box.
    pub workspace: Option<WorkspaceSpec>,
    #[serde(default)]
    pub separation: SeparationSpec,
    #[serde(default)]
    pub self_collision: SelfCollisionSpec,
    #[serde(default)]
    pub watchdog: WatchdogSpec,
    /// What the e-stop does: `hold` (torque on at the pose), `damp` or `disable_torque`.
    #[schemars(with = "Option<String>")]
    pub estop_action: Option<StopAction>,
}

impl SafetySpec {
    fn all_joints(&self) -> JointLimitValues {
        JointLimitValues {
            range_margin_rad: self.range_margin_rad,
            velocity_rad_s: self.velocity_rad_s,
            acceleration_rad_s2: self.acceleration_rad_s2,
            jerk_rad_s3: self.jerk_rad_s3,
            effort_nm: self.effort_nm,
            max_deviation_rad: self.max_deviation_rad,
        }
    }

    /// Every value in its range (`prefix`: `safety.` in the daemon config, empty in a robot
    /// file).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        self.all_joints().validate(prefix)?;
        check_range(prefix, "max_step_rad", self.max_step_rad, 0.001, 1.0)?;
        for (name, j) in &self.joints {
            j.validate(&format!("{prefix}joints.{name}."))?;
        }
        if let Some(w) = &self.workspace {
            for k in 0..3 {
                let (lo, hi) = (w.min_m[k], w.max_m[k]);
                if !(lo.is_finite() && hi.is_finite() && lo < hi && lo.abs() <= 100.0) {
                    return Err(ConfigError {
                        key: format!("{prefix}workspace.min_m / max_m"),
                        value: format!("{:?} / {:?}", w.min_m, w.max_m),
                        allowed: "finite, min < max on every axis, within 100 m".into(),
                    });
                }
            }
            if w.frames.is_empty() {
                return Err(ConfigError {
                    key: format!("{prefix}workspace.frames"),
                    value: "[]".into(),
                    allowed: "at least one body or site name".into(),
                });
            }
        }
        let s = &self.separation;
        let check = |name: &str, v, lo, hi| check_range(prefix, name, v, lo, hi);
        check("separation.min_m", s.min_m, 0.0, 2.0)?;
        check("separation.slow_m", s.slow_m, 0.0, 5.0)?;
        for (i, c) in s.allowed_contact.iter().flatten().enumerate() {
            check(
                &format!("separation.allowed_contact[{i}].speed_scale"),
                c.speed_scale,
                0.0,
                1.0,
            )?;
            if symoflow_motion::skeleton::joint_index(&c.partner).is_none() {
                return Err(ConfigError {
                    key: format!("{prefix}separation.allowed_contact[{i}].partner"),
                    value: format!("{:?}", c.partner),
                    allowed: format!("an SMPL-22 joint: {}", JOINT_NAMES.join(", ")),
                });
            }
        }
        if let Some(r) = &s.partner_radii {
            for (name, v) in [
                ("torso_m", r.torso_m),
                ("head_m", r.head_m),
                ("upper_arm_m", r.upper_arm_m),
                ("forearm_m", r.forearm_m),
                ("hand_m", r.hand_m),
                ("thigh_m", r.thigh_m),
                ("shin_m", r.shin_m),
                ("foot_m", r.foot_m),
            ] {
                check(
                    &format!("separation.partner_radii.{name}"),
                    Some(v),
                    0.0,
                    0.5,
                )?;
            }
        }
        check("self_collision.min_m", self.self_collision.min_m, 0.0, 0.2)?;
        let w = &self.watchdog;
        check("watchdog.hold_after_ms", w.hold_after_ms, 10.0, 60_000.0)?;
        check(
            "watchdog.disable_after_ms",
            w.disable_after_ms,
            10.0,
            600_000.0,
        )?;
        check(
            "watchdog.overrun_hold_after_ms",
            w.overrun_hold_after_ms,
            10.0,
            60_000.0,
        )?;
        Ok(())
    }
}

/// The resolved limits of one joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointLimits {
    /// Allowed positions (the MJCF range inside the margin), rad.
    pub lo_rad: f64,
    pub hi_rad: f64,
    pub velocity_rad_s: f64,
    pub acceleration_rad_s2: f64,
    pub jerk_rad_s3: Option<f64>,
    pub effort_nm: Option<f64>,
    pub max_deviation_rad: f64,
    pub max_step_rad: f64,
}

/// A resolved allowed contact: robot body index, partner joint index, speed scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactRule {
    pub robot_body: usize,
    pub partner_joint: usize,
    pub speed_scale: f64,
}

/// The resolved workspace box: frames by index.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Workspace {
    pub frames: Vec<String>,
    #[serde(skip)]
    pub frame_refs: Vec<symoflow_retarget::FrameRef>,
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
}

/// Every limit the supervisor enforces, resolved for one robot (group joint order).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SafetyLimits {
    pub joints: Vec<String>,
    pub per_joint: Vec<JointLimits>,
    pub workspace: Option<Workspace>,
    pub separation_enabled: bool,
    pub min_separation_m: f64,
    pub slow_separation_m: f64,
    pub allowed_contacts: Vec<ContactRule>,
    pub partner_radii: PartnerRadii,
    /// The commanded pose's own collision geoms stay this far apart, m (None: not checked).
    pub self_collision_min_m: Option<f64>,
    pub hold_after_ms: f64,
    pub disable_after_ms: f64,
    pub stale_action: StopAction,
    pub overrun_hold_after_ms: f64,
    pub estop_action: StopAction,
}

/// The robot's `safety.toml` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SafetyFileError {
    #[error("{path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("{path}: {error}")]
    Invalid { path: PathBuf, error: ConfigError },
}

/// Reads `dir/safety.toml` (absent: no robot defaults, the built-in ones apply).
pub fn read_robot_file(dir: &Path) -> Result<SafetySpec, SafetyFileError> {
    let path = dir.join(SAFETY_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(SafetySpec::default()),
        Err(e) => {
            return Err(SafetyFileError::Read {
                path,
                message: e.to_string(),
            });
        }
    };
    let spec: SafetySpec = toml::from_str(&text).map_err(|e| SafetyFileError::Read {
        path: path.clone(),
        message: e.to_string(),
    })?;
    spec.validate("")
        .map_err(|error| SafetyFileError::Invalid { path, error })?;
    Ok(spec)
}

fn resolve_error(
    key: String,
    value: impl std::fmt::Display,
    allowed: impl Into<String>,
) -> ConfigError {
    ConfigError {
        key,
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// Resolves the layers for the group's `joints` against `model`. `robot` is the robot file's
/// spec (keys named without a prefix), `config` the daemon config's `[safety]`
/// (keys named `safety.`); a joint or frame name that is not in the model is an error naming
/// the key.
pub fn resolve(
    model: &RobotModel,
    joints: &[String],
    robot: &SafetySpec,
    config: &SafetySpec,
) -> Result<SafetyLimits, ConfigError> {
    robot.validate("")?;
    config.validate("safety.")?;
    for (spec, prefix) in [(robot, ""), (config, "safety.")] {
        for name in spec.joints.keys() {
            if model.joint_id(name).is_none() {
                return Err(resolve_error(
                    format!("{prefix}joints.{name}"),
                    format!("{name:?}"),
                    "a joint of the robot's MJCF",
                ));
            }
        }
    }
    let builtin = JointLimitValues {
        range_margin_rad: Some(DEFAULT_RANGE_MARGIN_RAD),
        velocity_rad_s: Some(DEFAULT_VELOCITY_RAD_S),
        acceleration_rad_s2: Some(DEFAULT_ACCELERATION_RAD_S2),
        jerk_rad_s3: None,
        effort_nm: None,
        max_deviation_rad: Some(DEFAULT_MAX_DEVIATION_RAD),
    };
    let max_step = config
        .max_step_rad
        .or(robot.max_step_rad)
        .unwrap_or(DEFAULT_MAX_STEP_RAD);
    let mut per_joint = Vec::with_capacity(joints.len());
    for name in joints {
        let id = model.joint_id(name).ok_or_else(|| {
            resolve_error(
                "driver joints".into(),
                format!("{name:?}"),
                "a joint of the robot's MJCF",
            )
        })?;
        let none = JointLimitValues::default();
        let v = config.joints.get(name).unwrap_or(&none).over(
            &config.all_joints().over(
                &robot
                    .joints
                    .get(name)
                    .unwrap_or(&none)
                    .over(&robot.all_joints().over(&builtin)),
            ),
        );
        let (lo, hi) = model.joints()[id]
            .range
            .unwrap_or((-std::f64::consts::PI, std::f64::consts::PI));
        let margin = v
            .range_margin_rad
            .unwrap_or(DEFAULT_RANGE_MARGIN_RAD)
            .min((hi - lo) / 2.0);
        per_joint.push(JointLimits {
            lo_rad: lo + margin,
            hi_rad: hi - margin,
            velocity_rad_s: v.velocity_rad_s.unwrap_or(DEFAULT_VELOCITY_RAD_S),
            acceleration_rad_s2: v.acceleration_rad_s2.unwrap_or(DEFAULT_ACCELERATION_RAD_S2),
            jerk_rad_s3: v.jerk_rad_s3,
            effort_nm: v.effort_nm,
            max_deviation_rad: v.max_deviation_rad.unwrap_or(DEFAULT_MAX_DEVIATION_RAD),
            max_step_rad: max_step,
        });
    }
    let (ws, ws_prefix) = match (&config.workspace, &robot.workspace) {
        (Some(w), _) => (Some(w), "safety."),
        (None, Some(w)) => (Some(w), ""),
        (None, None) => (None, ""),
    };
    let workspace = match ws {
        None => None,
        Some(w) => {
            let mut frame_refs = Vec::new();
            for f in &w.frames {
                frame_refs.push(model.frame(f).ok_or_else(|| {
                    resolve_error(
                        format!("{ws_prefix}workspace.frames"),
                        format!("{f:?}"),
                        "a body or site of the robot's MJCF",
                    )
                })?);
            }
            Some(Workspace {
                frames: w.frames.clone(),
                frame_refs,
                min_m: w.min_m,
                max_m: w.max_m,
            })
        }
    };
    let (s, r) = (&config.separation, &robot.separation);
    let min_m = s.min_m.or(r.min_m).unwrap_or(DEFAULT_MIN_SEPARATION_M);
    let slow_m = s.slow_m.or(r.slow_m).unwrap_or(DEFAULT_SLOW_SEPARATION_M);
    if slow_m <= min_m {
        return Err(resolve_error(
            "safety.separation.slow_m".into(),
            slow_m,
            format!("must be greater than separation.min_m ({min_m})"),
        ));
    }
    let (contacts, c_prefix) = match (&s.allowed_contact, &r.allowed_contact) {
        (Some(c), _) => (c.as_slice(), "safety."),
        (None, Some(c)) => (c.as_slice(), ""),
        (None, None) => (&[][..], ""),
    };
    let mut allowed_contacts = Vec::new();
    for (i, c) in contacts.iter().enumerate() {
        let robot_body = model.body_id(&c.robot).ok_or_else(|| {
            resolve_error(
                format!("{c_prefix}separation.allowed_contact[{i}].robot"),
                format!("{:?}", c.robot),
                "a body of the robot's MJCF",
            )
        })?;
        let partner_joint =
            symoflow_motion::skeleton::joint_index(&c.partner).ok_or_else(|| {
                resolve_error(
                    format!("{c_prefix}separation.allowed_contact[{i}].partner"),
                    format!("{:?}", c.partner),
                    "an SMPL-22 joint",
                )
            })?;
        allowed_contacts.push(ContactRule {
            robot_body,
            partner_joint,
            speed_scale: c.speed_scale.unwrap_or(DEFAULT_CONTACT_SPEED_SCALE),
        });
    }
    let (w, rw) = (&config.watchdog, &robot.watchdog);
    let hold_after_ms = w
        .hold_after_ms
        .or(rw.hold_after_ms)
        .unwrap_or(DEFAULT_HOLD_AFTER_MS);
    let disable_after_ms = w
        .disable_after_ms
        .or(rw.disable_after_ms)
        .unwrap_or(DEFAULT_DISABLE_AFTER_MS);
    if disable_after_ms <= hold_after_ms {
        return Err(resolve_error(
            "safety.watchdog.disable_after_ms".into(),
            disable_after_ms,
            format!("must be greater than watchdog.hold_after_ms ({hold_after_ms})"),
        ));
    }
    Ok(SafetyLimits {
        joints: joints.to_vec(),
        per_joint,
        workspace,
        separation_enabled: s.enabled.or(r.enabled).unwrap_or(true),
        min_separation_m: min_m,
        slow_separation_m: slow_m,
        allowed_contacts,
        partner_radii: s
            .partner_radii
            .or(r.partner_radii)
            .unwrap_or(DEFAULT_PARTNER_RADII_M),
        self_collision_min_m: {
            let (c, r) = (&config.self_collision, &robot.self_collision);
            c.enabled
                .or(r.enabled)
                .unwrap_or(true)
                .then(|| c.min_m.or(r.min_m).unwrap_or(DEFAULT_SELF_COLLISION_MIN_M))
        },
        hold_after_ms,
        disable_after_ms,
        stale_action: w
            .stale_action
            .or(rw.stale_action)
            .unwrap_or(StopAction::Damp),
        overrun_hold_after_ms: w
            .overrun_hold_after_ms
            .or(rw.overrun_hold_after_ms)
            .unwrap_or(DEFAULT_OVERRUN_HOLD_AFTER_MS),
        estop_action: config
            .estop_action
            .or(robot.estop_action)
            .unwrap_or(StopAction::Hold),
    })
}
