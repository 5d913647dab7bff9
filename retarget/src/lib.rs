//! symoflow-retarget: the robot side of symoflow. Reads a robot's kinematics from the same MJCF
//! file MuJoCo loads, computes forward kinematics and Jacobians, and retargets an SMPL-22 human
//! [`symoflow_motion::Motion`] onto robot joint trajectories.
//!
//! Units and frames: SI (m, rad, s); robot frame Z up, x forward, y left (MuJoCo's); quaternions
//! `w x y z` in MJCF and qpos; kinematics in f64 (`glam::DVec3` / `DQuat`), cross-checked
//! against MuJoCo's `mj_kinematics` to about 1e-15 m (`tests/mujoco_crosscheck.rs`).
//!
//! Safety: bad input is an error, never a panic: MJCF problems are [`MjcfError`]s naming the
//! file, line, element and attribute; anything that would change the kinematics but is not
//! implemented (`<frame>`, `<replicate>`, `<attach>`, `<composite>`, `<flexcomp>`, unknown
//! elements or joint types, `fusestatic`, `alignfree`, nested free joints) is
//! [`MjcfError::Unsupported`]; NaN joint vectors are [`KinematicsError`]s. Retargeted
//! trajectories respect the model's joint ranges (shrunk by the preset's margin) and the preset's
//! velocity limits by construction; the daemon's safety supervisor still checks them.
//!
//! # Kinematics
//! - [`RobotModel::from_file`] / [`RobotModel::from_xml_str`]: MJCF subset -> kinematic tree
//!   (`<compiler angle eulerseq autolimits>`, nested `<default>` classes with `class` /
//!   `childclass`, `<include file>` relative to the including file, several `<worldbody>`s,
//!   bodies with `pos` and `quat` / `axisangle` / `euler` / `xyaxes` / `zaxis`, hinge / slide /
//!   ball / free joints with `axis`, `pos`, `range`, `limited`, `ref`, sites and geoms with
//!   `fromto`). Degrees (MuJoCo's default) and radians are both supported.
//! - Accessors: [`RobotModel::bodies`] ([`Body`], index 0 = world), [`RobotModel::joints`]
//!   ([`Joint`], [`JointKind`], `qpos_adr`, `dof_adr`, `range`), [`RobotModel::sites`] ([`Site`]),
//!   [`RobotModel::geoms`] ([`Geom`], [`GeomType`]), `nq`, `nv`, `qpos0`, `body_id`,
//!   `joint_id`, `site_id`, `frame(name) -> FrameRef`, `scalar_joints`, `free_joint`.
//! - [`RobotModel::forward`]`(&qpos) -> ForwardKinematics` (world [`Pose`] of every body and
//!   site; a free joint's qpos is the base pose in the world).
//! - Jacobians (3 x nv position and rotation, [`Jacobian`]): [`RobotModel::jacobian_body`],
//!   [`RobotModel::jacobian_site`], [`RobotModel::jacobian_point`],
//!   [`RobotModel::jacobian_frame`]; columns follow MuJoCo's qvel (ball / free rotations in the
//!   child frame). [`RobotModel::integrate`] is MuJoCo's `mj_integratePos`.
//!
//! # Retargeting
//! - [`RetargetPreset::from_file`]: `robots/<robot>/retarget.toml` (tracked frames and weights,
//!   bone scale table, posture reference, velocity limits, IK and filter settings, upper-body
//!   joints); `deny_unknown_fields`, messages name the key.
//! - [`Retargeter::from_preset_file`]`(path, RetargetMode)` or [`Retargeter::new`]; then
//!   [`Retargeter::retarget`]`(&motion) -> JointTrajectory` for a whole motion, or
//!   [`Retargeter::begin`]`(HumanCalibration)` + [`Retargeter::step`]`(&frame, dt_s) -> qpos`
//!   for streaming. [`HumanCalibration::from_motion`] / [`HumanCalibration::from_frame`] measure
//!   the human (size from bone lengths, floor height, first-frame heading and position).
//! - Per frame: human joints to the robot frame (`symoflow_motion::frames::model_to_robot`), onto
//!   the human's floor, turned so the first frame faces +x, and rebuilt as a target skeleton with
//!   the human's bone directions and the *robot's* bone lengths (the preset's scale table times
//!   the SMPL rest lengths; pelvis -> hips and chest -> collars keep the reference skeleton's
//!   direction in the parent's frame), so what it asks is reachable whatever the human's
//!   proportions. Full body: its height comes from the feet (the lower ankle stands at the
//!   robot's ankle height when the human's is planted), and contact-aware feet: a human foot
//!   standing still on the floor is planted, its target held where it landed (weight x
//!   `contact.weight`), and the skeleton is placed on the held feet (so they do not slide);
//!   with no foot planted it moves on by the human's pelvis displacement, scaled. Then
//!   damped-least-squares IK (warm-started from the previous frame, more iterations on the
//!   first) on position and orientation targets with posture regularisation; joint ranges and
//!   velocity limits are enforced after every iteration and after the output filter.
//! - Output smoothing ([`filter`](crate::OutputFilter)): streaming ([`Retargeter::step`], the
//!   daemon) runs a causal filter ([`OneEuroFilter`] or the alpha-beta [`TrackingFilter`]),
//!   then pins planted feet back (fading in and out); whole clips ([`Retargeter::retarget`])
//!   with `filter.zero_phase_hz` are solved unfiltered and low-passed without lag
//!   ([`zero_phase_lowpass`]), planted feet pinned back unless the legs would touch, then the
//!   limits and the self-collision projection again. [`assess_smoothing`] measures both
//!   against the unsmoothed solve: lag (ms) and added error.
//! - Self-collision avoidance ([`SelfCollision`], preset `[self_collision]`): the MJCF's
//!   collision geoms (capsules, spheres, boxes; cylinders and ellipsoids as enclosing capsules
//!   and spheres) and exactly the pairs MuJoCo would collide (contype / conaffinity, welds, the
//!   parent filter, `<contact><exclude>`, `<pair>`; cross-checked against MuJoCo in
//!   `tests/mujoco_self_collision.rs`). Each IK step is a small quadratic program: pairs closer
//!   than margin + influence add `n . (J_a - J_b) dx >= 0.5 (margin - d)` (witness points'
//!   Jacobians along the normal), solved by projected Gauss-Seidel on the dual; after the
//!   output filter, a projection pushes any pair back out to the margin. On in upper-body mode
//!   (the fixed base) by default, in full-body mode with `full_body = true` (the g1 preset,
//!   with its own `full_body_margin_m`).
//!   [`closest_points_segments`] is the segment-segment kernel.
//! - [`RetargetMode::FullBody`] moves the free base and every joint;
//!   [`RetargetMode::UpperBody`] moves only the preset's `upper_body_joints`, the rest hold the
//!   posture reference and the base stays.
//! - [`Retargeter::check_limits`] counts range and velocity violations ([`LimitReport`]);
//!   [`Retargeter::tracking_errors`] / [`Retargeter::tracking_residuals`] give the per-target
//!   position errors for one frame's [`TargetFrame`] (from [`JointTrajectory::targets`] or
//!   [`Retargeter::last_targets`]; the residuals, in the human's facing frame, are what a
//!   preset's `position_offset_m` is fitted from); [`Retargeter::tracked_points`] gives target
//!   and robot positions per tracked frame.
//!
//! # Quality and export
//! - [`mean_abs_jerk`] (m/s^3) / [`mean_abs_jerk_scalar`]: the jitter measure, the same on the
//!   human targets and on the robot; [`ErrorStats`]: mean / max end-effector error;
//!   [`assess`]`(&retargeter, &motion, &traj) -> QualityReport` puts errors, jitter, limit
//!   violations and self-penetrating frames ([`Retargeter::self_collision_distances`]) of one
//!   retargeted motion together, with the hand/foot error and the planted-foot drift
//!   ([`FootDrift`]: how far the robot's feet slide while the human's are planted).
//! - [`trajectory_csv`] and [`trajectory_npz`] (numpy-loadable), columns named by
//!   [`qpos_names`].

mod collision;
mod error;
mod export;
mod filter;
mod mjcf;
mod model;
mod preset;
mod quality;
mod retarget;
mod xml;

pub use collision::{LinkShapes, PairDistance, PlacedGeom, SelfCollision, closest_points_segments};
pub use error::{KinematicsError, MjcfError, PresetError, RetargetError, SourceLocation};
pub use export::{ExportError, qpos_names, trajectory_csv, trajectory_npz};
pub use filter::{FilterKind, OneEuroFilter, OutputFilter, TrackingFilter, zero_phase_lowpass};
pub use model::{
    Body, ForwardKinematics, FrameRef, Geom, GeomType, Jacobian, Joint, JointKind, Pose,
    RobotModel, Site,
};
pub use preset::{
    ContactSettings, FilterSettings, IkSettings, Limits, Modes, Posture, RetargetPreset,
    ScaleTable, SelfCollisionSettings, TargetSpec,
};
pub use quality::{
    END_EFFECTORS, ErrorStats, FootDrift, PointQuality, QualityReport, SmoothingCost,
    SmoothingReport, assess, assess_smoothing, mean_abs_jerk, mean_abs_jerk_scalar,
};
pub use retarget::{
    HumanCalibration, JointTrajectory, LimitReport, RetargetMode, Retargeter, TargetFrame,
    TrackedPoint,
};
