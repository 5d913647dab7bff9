//! Retargeting an SMPL-22 [`Motion`] onto a robot: per-frame damped-least-squares IK over the
//! MJCF kinematics, with joint-range and velocity limits, posture regularisation, warm start and
//! a one-euro output filter.
//!
//! Per frame: the human's joints are taken to the robot frame (`model_to_robot`), put on the
//! floor (the motion's own floor height, not a fixed offset), turned so the first frame faces the
//! robot's +x (a human facing away does not flip the solution), and rebuilt bone by bone with the
//! preset's scale table; the tracked robot frames are then pulled onto these targets.

use glam::{DMat3, DQuat, DVec3};
use symoflow_motion::frames::model_to_robot;
use symoflow_motion::motion::global_rotations;
use symoflow_motion::skeleton::{self, JOINT_NAMES, Joint as SmplJoint, NUM_JOINTS, PARENTS};
use symoflow_motion::{Frame, Motion};

use crate::collision::{LinkShapes, PairDistance, PlacedGeom, SelfCollision};
use crate::error::{PresetError, RetargetError};
use crate::filter::{FilterKind, OneEuroFilter, OutputFilter, TrackingFilter, zero_phase_lowpass};
use crate::model::{ForwardKinematics, FrameRef, RobotModel};
use crate::preset::RetargetPreset;

/// Which part of the robot follows the human.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RetargetMode {
    /// Every joint and the free base.
    #[default]
    FullBody,
    /// Only the preset's `upper_body_joints`; the base stays at its standing pose and the other
    /// joints hold the posture reference. Targets are relative to the human's pelvis.
    UpperBody,
}

/// First-frame IK iterations, as a multiple of the per-frame count: the first frame has no warm
/// start, and too few iterations there collapse the pose.
const FIRST_FRAME_ITERATION_FACTOR: usize = 5;

/// Fraction of a pair's distance to the margin that one IK iteration may close (a velocity
/// damper): the linearised distance is only good nearby, and closing the whole gap in one step
/// overshoots where the witness points jump along a surface.
const SELF_COLLISION_GAIN: f64 = 0.5;
/// Projected Gauss-Seidel sweeps over the (few) active collision constraints of one step.
const CONSTRAINT_SWEEPS: usize = 30;
/// A collision constraint that the unconstrained step satisfies by more than this (m) is not
/// part of the step's quadratic program.
const INACTIVE_CONSTRAINT_SLACK_M: f64 = 0.01;
/// Iterations that put a planted foot back on its target after a smoothing, and the distance
/// (m) below which it counts as there.
const PIN_ITERATIONS: usize = 3;
const PIN_TOLERANCE_M: f64 = 1e-4;
/// Iterations of the post-filter projection that pushes pairs back out to the margin.
const PROJECTION_ITERATIONS: usize = 12;
/// How far inside the margin (m) the projection leaves a pair.
const PROJECTION_TOLERANCE_M: f64 = 1e-4;

/// Bones fixed in their parent's rigid body: pelvis -> hips, upper chest -> collars.
const RIGID_BONES: [usize; 4] = [
    SmplJoint::LeftHip.index(),
    SmplJoint::RightHip.index(),
    SmplJoint::LeftCollar.index(),
    SmplJoint::RightCollar.index(),
];

/// How one human maps onto the robot, measured from their motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanCalibration {
    /// Multiplies every human length before the preset's bone scales (reference / measured
    /// pelvis height).
    pub size_scale: f64,
    /// Height of the human's floor (m, robot z).
    pub floor_height_m: f64,
    /// Heading (rad about robot z) that is turned to the robot's +x.
    pub heading_rad: f64,
    /// Human pelvis position (robot frame, xy) that maps onto the robot's origin.
    pub origin: DVec3,
    /// Height (m) of the human's ankles above that floor when a foot is planted: what maps onto
    /// the robot's standing ankle height in full-body mode.
    pub ankle_height_m: f64,
}

/// Fraction of a clip's frames whose lower ankle is below the planted-ankle height measured by
/// [`HumanCalibration::from_motion`]: a low percentile, so a few frames of marker noise below
/// the usual stance do not set it.
const PLANTED_ANKLE_PERCENTILE: f64 = 0.1;

/// The lower of the two ankles' heights (m, model frame y) of a frame.
fn lower_ankle_y(frame: &Frame) -> f32 {
    frame.positions[SmplJoint::LeftAnkle.index()]
        .y
        .min(frame.positions[SmplJoint::RightAnkle.index()].y)
}

fn to_robot(v: glam::Vec3) -> DVec3 {
    model_to_robot(v).as_dvec3()
}

/// Pelvis height above the lowest joint of the rest pose built from `lengths`.
fn rest_pelvis_height(lengths: &[f32; NUM_JOINTS]) -> f64 {
    let offsets = skeleton::rest_offsets_with_lengths(lengths);
    let mut pos = [DVec3::ZERO; NUM_JOINTS];
    let mut lowest = 0.0f64;
    for j in 1..NUM_JOINTS {
        if let Some(p) = PARENTS[j] {
            pos[j] = pos[p] + offsets[j].as_dvec3();
            lowest = lowest.min(pos[j].y);
        }
    }
    -lowest
}

/// Heading of a pose (robot frame): the facing direction from hips and shoulders.
fn heading(p: &[DVec3; NUM_JOINTS]) -> f64 {
    let across = (p[SmplJoint::LeftHip.index()] - p[SmplJoint::RightHip.index()])
        + (p[SmplJoint::LeftShoulder.index()] - p[SmplJoint::RightShoulder.index()]);
    let forward = across.cross(DVec3::Z);
    forward.y.atan2(forward.x)
}

impl HumanCalibration {
    /// Measures a human from a whole motion: mean bone lengths, floor height, first-frame
    /// heading and position.
    pub fn from_motion(motion: &Motion, preset: &RetargetPreset) -> Result<Self, RetargetError> {
        let first = motion
            .frames()
            .first()
            .ok_or_else(|| RetargetError::BadInput("empty motion".to_string()))?;
        let lengths = motion.bone_length_stats().mean_m;
        let floor = f64::from(motion.floor_height());
        let mut ankles: Vec<f64> = motion
            .frames()
            .iter()
            .map(|f| f64::from(lower_ankle_y(f)) - floor)
            .collect();
        ankles.sort_by(f64::total_cmp);
        // Truncation picks the percentile's frame; at least the lowest one.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let k = ((ankles.len() as f64 * PLANTED_ANKLE_PERCENTILE) as usize).min(ankles.len() - 1);
        Self::measure(first, &lengths, floor, ankles[k], preset)
    }

    /// Measures a human from one frame (for streaming): its bone lengths, its lowest joint as the
    /// floor, its heading and position.
    pub fn from_frame(frame: &Frame, preset: &RetargetPreset) -> Result<Self, RetargetError> {
        let mut lengths = [0.0f32; NUM_JOINTS];
        for j in 1..NUM_JOINTS {
            if let Some(p) = PARENTS[j] {
                lengths[j] = (frame.positions[j] - frame.positions[p]).length();
            }
        }
        let floor = frame
            .positions
            .iter()
            .map(|p| p.y)
            .fold(f32::INFINITY, f32::min);
        let ankle = f64::from(lower_ankle_y(frame) - floor);
        Self::measure(frame, &lengths, f64::from(floor), ankle, preset)
    }

    fn measure(
        frame: &Frame,
        lengths: &[f32; NUM_JOINTS],
        floor_height_m: f64,
        ankle_height_m: f64,
        preset: &RetargetPreset,
    ) -> Result<Self, RetargetError> {
        let measured = rest_pelvis_height(lengths);
        if !(measured.is_finite() && measured > 0.05) {
            return Err(RetargetError::BadInput(format!(
                "pelvis height from the bone lengths is {measured} m"
            )));
        }
        let p: [DVec3; NUM_JOINTS] = std::array::from_fn(|j| to_robot(frame.positions[j]));
        let origin = DVec3::new(p[0].x, p[0].y, 0.0);
        Ok(HumanCalibration {
            size_scale: preset.scale.reference_human_pelvis_height_m / measured,
            floor_height_m,
            heading_rad: heading(&p),
            origin,
            ankle_height_m,
        })
    }
}

/// A robot trajectory: one full `qpos` per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    /// Frames per second (the motion's).
    pub fps: f32,
    /// Names of the hinge and slide joints, in qpos order.
    pub joint_names: Vec<String>,
    /// Their qpos indices.
    pub joint_qpos: Vec<usize>,
    /// Full qpos per frame (free base included when the model has one).
    pub qpos: Vec<Vec<f64>>,
    /// The targets each frame was solved for (empty when the trajectory was not made by
    /// [`Retargeter::retarget`]).
    pub targets: Vec<TargetFrame>,
}

/// What one frame asked of the robot: the tracked frames' targets as the IK saw them (a planted
/// foot's held target included).
#[derive(Debug, Clone, PartialEq)]
pub struct TargetFrame {
    /// Per tracked frame, in the preset's target order: its scaled target (robot frame, m).
    pub positions: Vec<DVec3>,
    /// Per tracked frame: whether it is a foot held by a contact.
    pub planted: Vec<bool>,
    /// The human's facing (yaw, rad about robot z) in the target skeleton.
    pub facing_rad: f64,
}

impl JointTrajectory {
    /// The hinge and slide joint positions of frame `i`, in `joint_names` order.
    pub fn joint_positions(&self, i: usize) -> Option<Vec<f64>> {
        self.qpos
            .get(i)
            .map(|q| self.joint_qpos.iter().map(|&a| q[a]).collect())
    }
}

/// One tracked robot frame at one instant: see [`Retargeter::tracked_points`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedPoint {
    /// The SMPL-22 joint it follows.
    pub human: &'static str,
    /// The scaled human target (robot frame, m).
    pub target: DVec3,
    /// The robot frame's position (robot frame, m).
    pub robot: DVec3,
}

/// Joint-limit check of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LimitReport {
    /// Samples outside a joint's range.
    pub range_violations: usize,
    /// Frame-to-frame steps faster than a joint's velocity limit.
    pub velocity_violations: usize,
    /// Largest |velocity| / limit seen.
    pub max_velocity_ratio: f64,
}

/// The targets of one frame, robot frame.
struct HumanTargets {
    /// Per SMPL-22 joint.
    positions: [DVec3; NUM_JOINTS],
    /// Per SMPL-22 joint: global rotation relative to the T-pose rest.
    rotations: [DQuat; NUM_JOINTS],
    /// The human's facing (yaw only), for the targets' position offsets.
    facing: DQuat,
    /// Per SMPL-22 joint: the human's own position (robot frame, on their floor, unscaled).
    human: [DVec3; NUM_JOINTS],
    /// Per SMPL-22 joint: held by a foot contact (its position is the held one).
    planted: [bool; NUM_JOINTS],
}

impl HumanTargets {
    fn position(&self, t: &TargetState) -> DVec3 {
        self.positions[t.human] + self.facing * t.position_offset
    }
}

/// A foot's contact state while streaming.
#[derive(Debug, Clone, Copy, Default)]
struct FootContact {
    planted: bool,
    /// The held target while planted.
    held: DVec3,
    /// After lift-off: held minus the human's target at lift-off, fading out.
    release_offset: DVec3,
    release_left_s: f64,
    /// The human's ankle (robot frame, unscaled) in the previous frame.
    last: Option<DVec3>,
    /// Streaming: how much the foot is pinned after the filter (0..1, ramps with contact).
    pin: f64,
}

/// A scalar (hinge or slide) joint the IK may move.
#[derive(Debug, Clone)]
struct ActiveJoint {
    qpos: usize,
    dof: usize,
    lo: f64,
    hi: f64,
    max_velocity: f64,
    reference: f64,
}

/// The retargeter of one robot; holds the warm start and filter state between frames.
#[derive(Debug)]
pub struct Retargeter {
    model: RobotModel,
    preset: RetargetPreset,
    mode: RetargetMode,
    targets: Vec<TargetState>,
    active: Vec<ActiveJoint>,
    /// Dofs of the free base that the IK moves (empty in upper-body mode).
    base_dofs: Vec<usize>,
    /// Length (m) of the target skeleton's bone ending at each SMPL-22 joint: the preset's scale
    /// times the reference human's (SMPL rest) length, i.e. the robot's own proportions.
    bone_length: [f64; NUM_JOINTS],
    /// The reference (SMPL rest) skeleton's offsets (model frame) with those lengths.
    rest_offsets: [DVec3; NUM_JOINTS],
    /// Full-body mode: the feet that carry the robot (see [`Foot`]).
    feet: Vec<Foot>,
    /// Their contact state (same order).
    contacts: Vec<FootContact>,
    /// Full body: the last frame's root target and the human's root then (robot frame).
    root_track: Option<(DVec3, DVec3)>,
    /// The targets of the last frame solved.
    last_targets: Option<TargetFrame>,
    rest_qpos: Vec<f64>,
    calibration: Option<HumanCalibration>,
    previous: Option<Vec<f64>>,
    /// Inside [`Retargeter::retarget`] with a zero-phase filter: `step` leaves the streaming
    /// filter out.
    whole_clip: bool,
    /// The output before `previous` (for the IK's acceleration regularisation).
    before_previous: Option<Vec<f64>>,
    filters: Vec<OutputFilter>,
    /// The pairs the IK keeps apart (those its joints can move), when the preset enables it.
    avoidance: Option<SelfCollision>,
    /// Every pair MuJoCo would collide in this mode, for reporting.
    collision_report: SelfCollision,
}

/// A tracked ankle in full-body mode: where it stands when the robot stands.
#[derive(Debug, Clone, Copy)]
struct Foot {
    /// The SMPL-22 ankle joint.
    human: usize,
    /// Height (m) of its robot frame above the robot's floor in the rest pose (the floor: the
    /// lowest point of the collision geoms there).
    rest_height_m: f64,
    /// Its target's robot frame and `position_offset_m` (in the human's facing frame).
    frame: FrameRef,
    position_offset: DVec3,
}

#[derive(Debug, Clone)]
struct TargetState {
    human: usize,
    frame: FrameRef,
    position_weight: f64,
    orientation_weight: f64,
    offset: DQuat,
    position_offset: DVec3,
}

/// The rotation that `model_to_robot` applies, as a quaternion.
fn model_to_robot_quat() -> DQuat {
    let m = DMat3::from_cols(
        to_robot(glam::Vec3::X),
        to_robot(glam::Vec3::Y),
        to_robot(glam::Vec3::Z),
    );
    DQuat::from_mat3(&m)
}

/// The Cholesky factor `l` (lower, row-major) of a symmetric positive definite `h` (n x n,
/// row-major); `None` when `h` is not positive definite.
fn cholesky(h: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = h[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// `l^-1 g` (forward substitution) with the factor of [`cholesky`].
fn forward_substitute(l: &[f64], g: &[f64], n: usize) -> Vec<f64> {
    let mut y = vec![0.0; n];
    for i in 0..n {
        let mut s = g[i];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    y
}

/// `l^-T y` (back substitution) with the factor of [`cholesky`].
fn back_substitute(l: &[f64], y: &[f64], n: usize) -> Vec<f64> {
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    x
}

/// Solves `l l^T x = g` with the factor of [`cholesky`].
fn cholesky_solve(l: &[f64], g: &[f64], n: usize) -> Vec<f64> {
    back_substitute(l, &forward_substitute(l, g, n), n)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The step `x` of the quadratic program `min 1/2 x^T H x - g^T x` subject to `a_k . x >= b_k`,
/// given its unconstrained solution `x` and `H = L L^T` through `forward(v) = L^-1 v` and
/// `back(y) = L^-T y`: projected Gauss-Seidel on the dual (`lambda >= 0`), exact enough for the
/// handful of constraints one frame has. With `y_k = L^-1 a_k` the dual's matrix is
/// `y_k . y_j` and the correction `L^-T sum lambda_k y_k`: one forward substitution per
/// constraint and one back substitution in all.
fn constrained_step(
    mut x: Vec<f64>,
    rows: &[(Vec<f64>, f64)],
    forward: &dyn Fn(&[f64]) -> Vec<f64>,
    back: &dyn Fn(&[f64]) -> Vec<f64>,
) -> Vec<f64> {
    let residual: Vec<f64> = rows.iter().map(|(a, b)| b - dot(a, &x)).collect();
    if residual.iter().all(|&r| r <= 0.0) {
        return x;
    }
    // Constraints the unconstrained step leaves well clear are left out: the corrections of the
    // others move a pair by millimetres, not by this much.
    let (rows, residual): (Vec<&(Vec<f64>, f64)>, Vec<f64>) = rows
        .iter()
        .zip(residual)
        .filter(|(_, r)| *r > -INACTIVE_CONSTRAINT_SLACK_M)
        .unzip();
    let y: Vec<Vec<f64>> = rows.iter().map(|(a, _)| forward(a)).collect();
    let m = rows.len();
    let mut mm = vec![0.0; m * m];
    for k in 0..m {
        for j in 0..=k {
            let v = dot(&y[k], &y[j]);
            mm[k * m + j] = v;
            mm[j * m + k] = v;
        }
    }
    let mut lambda = vec![0.0; m];
    for _ in 0..CONSTRAINT_SWEEPS {
        for k in 0..m {
            let diag = mm[k * m + k];
            if diag <= 1e-12 {
                continue;
            }
            let mlam: f64 = (0..m).map(|j| mm[k * m + j] * lambda[j]).sum();
            lambda[k] = (lambda[k] + (residual[k] - mlam) / diag).max(0.0);
        }
    }
    let mut sum = vec![0.0; x.len()];
    for (l, yk) in lambda.iter().zip(&y) {
        if *l > 0.0 {
            for (s, v) in sum.iter_mut().zip(yk) {
                *s += l * v;
            }
        }
    }
    for (xi, v) in x.iter_mut().zip(back(&sum)) {
        *xi += v;
    }
    x
}

impl Retargeter {
    /// Reads a preset file and the MJCF it names.
    pub fn from_preset_file(
        path: impl AsRef<std::path::Path>,
        mode: RetargetMode,
    ) -> Result<Self, RetargetError> {
        let preset = RetargetPreset::from_file(path)?;
        let model = RobotModel::from_file(preset.mjcf_path())?;
        Self::new(model, preset, mode)
    }

    /// A retargeter for `model` with `preset`; checks every name of the preset against the model.
    pub fn new(
        model: RobotModel,
        preset: RetargetPreset,
        mode: RetargetMode,
    ) -> Result<Self, RetargetError> {
        preset.validate_against(&model).map_err(|message| {
            RetargetError::Preset(PresetError::Invalid {
                file: preset.dir.join("retarget.toml"),
                message,
            })
        })?;
        let mut bone_scale = [preset.scale.default; NUM_JOINTS];
        for (name, &s) in &preset.scale.bones {
            if let Some(j) = skeleton::joint_index(name) {
                bone_scale[j] = s;
            }
        }
        let bone_length: [f64; NUM_JOINTS] =
            std::array::from_fn(|j| bone_scale[j] * f64::from(skeleton::REST_BONE_LENGTHS_M[j]));
        let unit = skeleton::rest_offsets_with_lengths(&[1.0; NUM_JOINTS]);
        let rest_offsets: [DVec3; NUM_JOINTS] =
            std::array::from_fn(|j| unit[j].as_dvec3() * bone_length[j]);
        let upper: Vec<usize> = preset
            .modes
            .upper_body_joints
            .iter()
            .filter_map(|n| model.joint_id(n))
            .collect();
        let margin = preset.limits.range_margin_rad;
        let mut rest_qpos = model.qpos0().to_vec();
        let mut active = Vec::new();
        for (id, j) in model.scalar_joints() {
            let reference = preset
                .posture
                .reference
                .get(&j.name)
                .copied()
                .unwrap_or(j.reference);
            let (lo, hi) = match j.range {
                Some((lo, hi)) if hi - lo > 2.0 * margin => (lo + margin, hi - margin),
                Some((lo, hi)) => (lo, hi),
                None => (f64::NEG_INFINITY, f64::INFINITY),
            };
            let reference = reference.clamp(lo, hi);
            rest_qpos[j.qpos_adr] = reference;
            if mode == RetargetMode::UpperBody && !upper.contains(&id) {
                continue;
            }
            let max_velocity = preset
                .limits
                .velocity_rad_s
                .get(&j.name)
                .copied()
                .unwrap_or(preset.limits.default_velocity_rad_s);
            active.push(ActiveJoint {
                qpos: j.qpos_adr,
                dof: j.dof_adr,
                lo,
                hi,
                max_velocity,
                reference,
            });
        }
        let base_dofs = match (mode, model.free_joint()) {
            (RetargetMode::FullBody, Some(f)) => {
                let d = model.joints()[f].dof_adr;
                (d..d + 6).collect()
            }
            _ => Vec::new(),
        };
        let base_body = model.body_id(&preset.base_body).unwrap_or(0);
        let mut targets = Vec::new();
        for t in &preset.target {
            let (Some(human), Some(frame)) =
                (skeleton::joint_index(&t.human), model.frame(&t.robot))
            else {
                continue;
            };
            if mode == RetargetMode::UpperBody {
                // Lower-body targets and the (fixed) base are not tracked in upper-body mode.
                let b = model.frame_body(frame);
                let moved_by_active = {
                    let mut b = b;
                    let mut found = false;
                    while b != 0 {
                        found |= model.bodies()[b]
                            .joints
                            .iter()
                            .any(|j| active.iter().any(|a| a.qpos == model.joints()[*j].qpos_adr));
                        b = model.bodies()[b].parent;
                    }
                    found
                };
                if b == base_body || !moved_by_active {
                    continue;
                }
            }
            let [w, x, y, z] = t.orientation_offset_wxyz;
            targets.push(TargetState {
                human,
                frame,
                position_weight: t.position_weight,
                orientation_weight: t.orientation_weight,
                offset: DQuat::from_xyzw(x, y, z, w).normalize(),
                position_offset: DVec3::from_array(t.position_offset_m),
            });
        }
        let feet = if base_dofs.is_empty() {
            Vec::new()
        } else {
            let fk = model.forward(&rest_qpos)?;
            let mut placed = Vec::new();
            LinkShapes::new(&model).place(&fk, &mut placed);
            let floor = placed
                .iter()
                .map(PlacedGeom::lowest_z)
                .fold(f64::INFINITY, f64::min);
            targets
                .iter()
                .filter(|t| {
                    t.human == SmplJoint::LeftAnkle.index()
                        || t.human == SmplJoint::RightAnkle.index()
                })
                .filter_map(|t| {
                    let z = fk.frame(t.frame)?.pos.z;
                    (floor.is_finite()).then_some(Foot {
                        human: t.human,
                        rest_height_m: z - floor,
                        frame: t.frame,
                        position_offset: t.position_offset,
                    })
                })
                .collect()
        };
        let f = &preset.filter;
        // Active joints, then the base's position (3) and orientation quaternion (4).
        let filters = (0..active.len() + 7)
            .map(|_| match f.kind {
                FilterKind::OneEuro => OutputFilter::OneEuro(OneEuroFilter::new(
                    f.min_cutoff_hz,
                    f.beta,
                    f.d_cutoff_hz,
                )),
                FilterKind::Tracking => OutputFilter::Tracking(TrackingFilter::new(f.bandwidth_hz)),
            })
            .collect();
        // Upper-body mode plays on the fixed-base scene: the base is welded to the world there,
        // which changes MuJoCo's parent filter for the base's children.
        let fixed_base = mode == RetargetMode::UpperBody;
        let mut moving = vec![false; model.nv()];
        for &d in base_dofs.iter().chain(active.iter().map(|a| &a.dof)) {
            moving[d] = true;
        }
        let sc = &preset.self_collision;
        let avoidance = (sc.enabled && (mode == RetargetMode::UpperBody || sc.full_body))
            .then(|| SelfCollision::new(&model, fixed_base, &moving));
        let collision_report = SelfCollision::new(&model, fixed_base, &vec![true; model.nv()]);
        Ok(Retargeter {
            model,
            preset,
            mode,
            targets,
            active,
            base_dofs,
            bone_length,
            rest_offsets,
            contacts: vec![FootContact::default(); feet.len()],
            root_track: None,
            feet,
            last_targets: None,
            rest_qpos,
            calibration: None,
            previous: None,
            before_previous: None,
            whole_clip: false,
            filters,
            avoidance,
            collision_report,
        })
    }

    /// The self-collision pairs the IK keeps apart (`None` when the preset turns avoidance off).
    pub fn self_collision(&self) -> Option<&SelfCollision> {
        self.avoidance.as_ref()
    }

    /// Signed distances (m) of every geom pair MuJoCo would collide in this mode (fixed base in
    /// upper-body mode), whether or not avoidance is on.
    pub fn self_collision_distances(
        &self,
        qpos: &[f64],
    ) -> Result<Vec<PairDistance>, RetargetError> {
        let fk = self.model.forward(qpos)?;
        Ok(self.collision_report.distances(&fk))
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The preset.
    pub fn preset(&self) -> &RetargetPreset {
        &self.preset
    }

    /// The robot's rest pose for this preset: qpos0 with the posture reference.
    pub fn rest_qpos(&self) -> &[f64] {
        &self.rest_qpos
    }

    /// Starts a new stream with `calibration` (forgets warm start and filter state).
    pub fn begin(&mut self, calibration: HumanCalibration) {
        self.calibration = Some(calibration);
        self.previous = None;
        self.before_previous = None;
        self.last_targets = None;
        self.contacts.fill(FootContact::default());
        self.root_track = None;
        for f in &mut self.filters {
            f.reset();
        }
    }

    /// Retargets a whole motion (calibrated on the motion itself). With the preset's
    /// `filter.zero_phase_hz` (full-body mode, or upper-body with `zero_phase_upper_body`), the
    /// frames are solved without the streaming filter and the whole trajectory is then
    /// low-passed without lag ([`Retargeter::smooth_whole_clip`]).
    pub fn retarget(&mut self, motion: &Motion) -> Result<JointTrajectory, RetargetError> {
        self.begin(HumanCalibration::from_motion(motion, &self.preset)?);
        let fps = f64::from(motion.fps());
        let dt = 1.0 / fps;
        let f = &self.preset.filter;
        self.whole_clip = f.enabled
            && f.zero_phase_hz > 0.0
            && (self.mode == RetargetMode::FullBody || f.zero_phase_upper_body);
        let solved = self.solve_frames(motion, dt);
        let whole_clip = std::mem::replace(&mut self.whole_clip, false);
        let (mut qpos, targets) = solved?;
        if whole_clip {
            self.smooth_whole_clip(&mut qpos, &targets, fps)?;
        }
        Ok(self.trajectory(motion.fps(), qpos, targets))
    }

    /// Retargets a whole motion frame by frame exactly as a stream is (calibrated on the motion
    /// itself, the streaming filter, no look-ahead): what the daemon's robot receives.
    pub fn retarget_streaming(
        &mut self,
        motion: &Motion,
    ) -> Result<JointTrajectory, RetargetError> {
        self.begin(HumanCalibration::from_motion(motion, &self.preset)?);
        let (qpos, targets) = self.solve_frames(motion, 1.0 / f64::from(motion.fps()))?;
        Ok(self.trajectory(motion.fps(), qpos, targets))
    }

    /// Every frame of `motion` through [`Retargeter::step`], `dt_s` apart: the qpos and the
    /// targets of each.
    fn solve_frames(
        &mut self,
        motion: &Motion,
        dt_s: f64,
    ) -> Result<(Vec<Vec<f64>>, Vec<TargetFrame>), RetargetError> {
        let mut qpos = Vec::with_capacity(motion.len());
        let mut targets = Vec::with_capacity(motion.len());
        for frame in motion.frames() {
            qpos.push(self.step(frame, dt_s)?);
            targets.extend(self.last_targets.clone());
        }
        Ok((qpos, targets))
    }

    /// A trajectory of this robot from solved frames.
    fn trajectory(
        &self,
        fps: f32,
        qpos: Vec<Vec<f64>>,
        targets: Vec<TargetFrame>,
    ) -> JointTrajectory {
        let (joint_names, joint_qpos) = self
            .model
            .scalar_joints()
            .map(|(_, j)| (j.name.clone(), j.qpos_adr))
            .unzip();
        JointTrajectory {
            fps,
            joint_names,
            joint_qpos,
            qpos,
            targets,
        }
    }

    /// The same robot, preset and mode with every output smoothing off (no filter, no IK
    /// acceleration regularisation): the reference a smoothing's lag is measured against.
    pub fn without_smoothing(&self) -> Result<Retargeter, RetargetError> {
        let mut preset = self.preset.clone();
        preset.filter.enabled = false;
        preset.ik.smoothing_s = 0.0;
        Retargeter::new(self.model.clone(), preset, self.mode)
    }

    /// The zero-phase low-pass of a solved clip: every active joint and the base position and
    /// orientation (quaternion components on one hemisphere, renormalised), then frame by frame
    /// the joint ranges, the velocity limits, the planted feet put back on their held targets
    /// and the self-collision projection, as a streamed frame gets them after its filter.
    fn smooth_whole_clip(
        &mut self,
        qpos: &mut [Vec<f64>],
        targets: &[TargetFrame],
        fps: f64,
    ) -> Result<(), RetargetError> {
        let cutoff = self.preset.filter.zero_phase_hz;
        let mut columns: Vec<usize> = self.active.iter().map(|a| a.qpos).collect();
        let base = match (self.base_dofs.is_empty(), self.model.free_joint()) {
            (false, Some(f)) => Some(self.model.joints()[f].qpos_adr),
            _ => None,
        };
        if let Some(adr) = base {
            for k in 1..qpos.len() {
                let (a, b) = (&qpos[k - 1][adr + 3..adr + 7], &qpos[k][adr + 3..adr + 7]);
                if dot(a, b) < 0.0 {
                    for v in &mut qpos[k][adr + 3..adr + 7] {
                        *v = -*v;
                    }
                }
            }
            columns.extend(adr..adr + 7);
        }
        for c in columns {
            let series: Vec<f64> = qpos.iter().map(|q| q[c]).collect();
            for (q, v) in qpos
                .iter_mut()
                .zip(zero_phase_lowpass(&series, cutoff, fps))
            {
                q[c] = v;
            }
        }
        let dt = 1.0 / fps;
        if let Some(adr) = base {
            for q in qpos.iter_mut() {
                let r = DQuat::from_xyzw(q[adr + 4], q[adr + 5], q[adr + 6], q[adr + 3]);
                let r = if r.length() > 1e-9 {
                    r.normalize()
                } else {
                    DQuat::IDENTITY
                };
                q[adr + 3..adr + 7].copy_from_slice(&[r.w, r.x, r.y, r.z]);
            }
        }
        // No velocity limit against a previous frame while the corrections are measured.
        self.previous = None;
        self.ramp_foot_pins(qpos, targets, fps)?;
        for k in 0..qpos.len() {
            let mut q = std::mem::take(&mut qpos[k]);
            for a in &self.active {
                q[a.qpos] = self.limit(a, q[a.qpos], dt);
            }
            if let Some(frame) = targets.get(k) {
                let pins: Vec<(FrameRef, DVec3, f64)> = self
                    .targets
                    .iter()
                    .zip(frame.positions.iter().zip(&frame.planted))
                    .filter(|(_, (_, planted))| **planted)
                    .map(|(t, (p, _))| (t.frame, *p, 1.0))
                    .collect();
                let mut pinned = q.clone();
                self.pin_feet(&mut pinned, &pins, dt)?;
                if !self.collides(&pinned)? {
                    q = pinned;
                }
            }
            self.project_out_of_collision(&mut q, dt)?;
            self.previous = Some(q.clone());
            qpos[k] = q;
        }
        Ok(())
    }

    /// The targets (robot frame) of one frame: per SMPL-22 joint a position and orientation.
    fn human_targets(&self, frame: &Frame, cal: &HumanCalibration) -> HumanTargets {
        let mut p: [DVec3; NUM_JOINTS] = std::array::from_fn(|j| to_robot(frame.positions[j]));
        for v in &mut p {
            v.z -= cal.floor_height_m;
        }
        let (align, root) = match self.mode {
            RetargetMode::FullBody => {
                let align = DQuat::from_rotation_z(-cal.heading_rad);
                let ratio = self.preset.scale.robot_base_height_m
                    / self.preset.scale.reference_human_pelvis_height_m;
                (align, align * (p[0] - cal.origin) * cal.size_scale * ratio)
            }
            RetargetMode::UpperBody => {
                let base = self
                    .model
                    .body_id(&self.preset.base_body)
                    .and_then(|b| {
                        self.model
                            .forward(&self.rest_qpos)
                            .ok()
                            .and_then(|fk| fk.body(b))
                    })
                    .map_or(DVec3::ZERO, |pose| pose.pos);
                (DQuat::from_rotation_z(-heading(&p)), base)
            }
        };
        let c = model_to_robot_quat();
        let global = global_rotations(&frame.rotations);
        let r: [DQuat; NUM_JOINTS] = std::array::from_fn(|j| {
            let g = global[j].as_dquat();
            (align * c * g * c.inverse()).normalize()
        });
        // The human's bone directions with the robot's bone lengths: the target skeleton has
        // the robot's proportions whatever the human's, so what it asks is within reach. Bones
        // fixed in their parent's body (pelvis -> hips, chest -> collars) keep the reference
        // skeleton's direction in that body: skeletons place their hip joints differently (a
        // BVH's hips often level with its root, SMPL's below it), the robot has one geometry.
        let mut t = [DVec3::ZERO; NUM_JOINTS];
        t[0] = root;
        for j in 1..NUM_JOINTS {
            if let Some(parent) = PARENTS[j] {
                let bone = if RIGID_BONES.contains(&j) {
                    r[parent] * (c * self.rest_offsets[j])
                } else {
                    align * (p[j] - p[parent]).normalize_or_zero() * self.bone_length[j]
                };
                t[j] = t[parent] + bone;
            }
        }
        // Full body: the height comes from the feet. Each ankle wants the robot's standing ankle
        // height plus the human's ankle rise above their planted height (scaled); the skeleton
        // is lifted until no ankle is below what it wants, so the lower foot stands on the
        // floor exactly when the human's does and a jump lifts the robot.
        if !self.feet.is_empty() {
            let scale = self.root_scale(cal);
            let lift = self
                .feet
                .iter()
                .map(|f| {
                    let want =
                        (f.rest_height_m + scale * (p[f.human].z - cal.ankle_height_m)).max(0.0);
                    want - t[f.human].z
                })
                .fold(f64::NEG_INFINITY, f64::max);
            for v in &mut t {
                v.z += lift;
            }
        }
        HumanTargets {
            facing: DQuat::from_rotation_z(heading(&t)),
            positions: t,
            rotations: r,
            human: p,
            planted: [false; NUM_JOINTS],
        }
    }

    /// Retargets one frame, `dt_s` after the previous one; returns the full qpos. Call
    /// [`Retargeter::begin`] first (or use [`Retargeter::retarget`]).
    pub fn step(&mut self, frame: &Frame, dt_s: f64) -> Result<Vec<f64>, RetargetError> {
        if frame.positions.iter().any(|p| !p.is_finite())
            || frame.rotations.iter().any(|q| !q.is_finite())
        {
            return Err(RetargetError::BadInput(
                "a joint position or rotation is not finite".to_string(),
            ));
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(RetargetError::BadInput(format!(
                "dt_s = {dt_s}: must be > 0"
            )));
        }
        let cal = match self.calibration {
            Some(c) => c,
            None => {
                let c = HumanCalibration::from_frame(frame, &self.preset)?;
                self.calibration = Some(c);
                c
            }
        };
        let mut targets = self.human_targets(frame, &cal);
        self.place_on_feet(&mut targets, &cal, dt_s);
        let first = self.previous.is_none();
        let mut q = match &self.previous {
            Some(prev) => prev.clone(),
            None => {
                let mut q = self.rest_qpos.clone();
                if let (RetargetMode::FullBody, Some(f)) = (self.mode, self.model.free_joint()) {
                    let a = self.model.joints()[f].qpos_adr;
                    q[a..a + 3].copy_from_slice(&targets.positions[0].to_array());
                    let r = targets.rotations[0];
                    q[a + 3..a + 7].copy_from_slice(&[r.w, r.x, r.y, r.z]);
                }
                q
            }
        };
        let iterations = self.preset.ik.iterations
            * if first {
                FIRST_FRAME_ITERATION_FACTOR
            } else {
                1
            };
        for _ in 0..iterations {
            self.ik_iteration(&mut q, &targets, dt_s, first)?;
        }
        if self.preset.filter.enabled && !self.whole_clip {
            self.output_filter(&mut q, dt_s);
            // The filter lags the whole body, planted feet included: put them back, the pin
            // fading in over a quarter of contact.release_s after a landing (a foot that slides
            // while it fades in is what the pin is for) and out over all of it after a lift-off.
            let ramp = self.preset.contact.release_s;
            let step = if ramp > 0.0 { dt_s / ramp } else { 1.0 };
            let mut pins: Vec<(FrameRef, DVec3, f64)> = Vec::new();
            for k in 0..self.feet.len() {
                let state = &mut self.contacts[k];
                state.pin = if state.planted {
                    (state.pin + 4.0 * step).min(1.0)
                } else {
                    (state.pin - step).max(0.0)
                };
                let pin = state.pin;
                if pin > 0.0 {
                    let w = pin * pin * (3.0 - 2.0 * pin);
                    pins.push((self.feet[k].frame, self.following(&targets, k), w));
                }
            }
            self.pin_feet(&mut q, &pins, dt_s)?;
        }
        // The filter's lag can cut a corner between two clear poses: push pairs back out. (A
        // whole clip is projected after its zero-phase pass instead.)
        if !self.whole_clip {
            self.project_out_of_collision(&mut q, dt_s)?;
        }
        self.before_previous = self.previous.replace(q.clone());
        self.last_targets = Some(self.target_frame(&targets));
        Ok(q)
    }

    /// The targets of the last frame [`Retargeter::step`] solved (`None` before the first).
    pub fn last_targets(&self) -> Option<&TargetFrame> {
        self.last_targets.as_ref()
    }

    fn target_frame(&self, targets: &HumanTargets) -> TargetFrame {
        let facing = targets.facing * DVec3::X;
        TargetFrame {
            positions: self.targets.iter().map(|t| targets.position(t)).collect(),
            planted: self
                .targets
                .iter()
                .map(|t| targets.planted[t.human])
                .collect(),
            facing_rad: facing.y.atan2(facing.x),
        }
    }

    /// Full body: where the target skeleton stands, and its planted feet.
    ///
    /// A human foot standing still on the floor is planted: its target is held where it landed
    /// (and weighs `contact.weight` times more in the IK), and the skeleton is placed on the
    /// held feet (horizontally; the height comes from the feet already): the planted ankles'
    /// targets are where the skeleton's ankles are, so what the robot is asked to do is
    /// reachable and its feet do not slide. With no foot planted (a jump, a stride's flight),
    /// the skeleton moves on by the human's pelvis displacement, scaled. After lift-off a held
    /// target blends back into the skeleton's ankle over `contact.release_s`. Contact uses this
    /// frame and the one before (it streams), on the human's own ankle: within
    /// `contact.height_m` of their planted height and slower than `contact.speed_m_s`
    /// horizontally to land; 1.5 x the height or 2 x the speed to lift off.
    fn place_on_feet(&mut self, targets: &mut HumanTargets, cal: &HumanCalibration, dt_s: f64) {
        if self.feet.is_empty() {
            return;
        }
        let c = &self.preset.contact;
        let scale = self.root_scale(cal);
        // Which feet land, stay or lift off this frame (human data only).
        let mut anchored = Vec::new();
        let mut landed = Vec::new();
        let mut lifted = Vec::new();
        for (k, (foot, state)) in self.feet.iter().zip(self.contacts.iter_mut()).enumerate() {
            let ankle = targets.human[foot.human];
            let height = ankle.z - cal.ankle_height_m;
            let speed = state.last.map_or(f64::INFINITY, |last| {
                (ankle - last).truncate().length() / dt_s
            });
            state.last = Some(ankle);
            if !c.enabled {
                continue;
            }
            if state.planted {
                if height > 1.5 * c.height_m || speed > 2.0 * c.speed_m_s {
                    state.planted = false;
                    state.release_left_s = c.release_s;
                    lifted.push(k);
                } else {
                    anchored.push(k);
                }
            } else if height < c.height_m && speed < c.speed_m_s {
                state.planted = true;
                landed.push(k);
            }
        }
        // Place the skeleton: on the feet that stay planted, else by the pelvis's displacement.
        let human_root = targets.human[0];
        let shift = if anchored.is_empty() {
            match self.root_track {
                Some((root, last_human)) => {
                    let align = DQuat::from_rotation_z(-cal.heading_rad);
                    let moved = align * (human_root - last_human) * scale;
                    root + moved - targets.positions[0]
                }
                None => DVec3::ZERO,
            }
        } else {
            let sum: DVec3 = anchored
                .iter()
                .map(|&k| self.contacts[k].held - self.following(targets, k))
                .sum();
            sum / anchored.len() as f64
        };
        let shift = DVec3::new(shift.x, shift.y, 0.0);
        for v in &mut targets.positions {
            *v += shift;
        }
        self.root_track = Some((targets.positions[0], human_root));
        for k in 0..self.feet.len() {
            let following = self.following(targets, k);
            let j = self.feet[k].human;
            let state = &mut self.contacts[k];
            if landed.contains(&k) {
                // Where the target is now, a fading release included: no jump.
                let fade = if c.release_s > 0.0 {
                    (state.release_left_s / c.release_s).max(0.0)
                } else {
                    0.0
                };
                state.held = following + state.release_offset * fade;
                state.release_left_s = 0.0;
            }
            if lifted.contains(&k) {
                // Measured once the skeleton is placed.
                state.release_offset = state.held - following;
            }
            if state.planted {
                targets.positions[j] = state.held - targets.facing * self.feet[k].position_offset;
                targets.planted[j] = true;
            } else if state.release_left_s > 0.0 && c.release_s > 0.0 {
                targets.positions[j] += state.release_offset * (state.release_left_s / c.release_s);
                state.release_left_s -= dt_s;
            }
        }
    }

    /// Full body: how far the target skeleton's root moves per metre the human's pelvis moves
    /// (their size scale times the robot's base height over the reference pelvis height).
    fn root_scale(&self, cal: &HumanCalibration) -> f64 {
        cal.size_scale * self.preset.scale.robot_base_height_m
            / self.preset.scale.reference_human_pelvis_height_m
    }

    /// The one-euro filter on the active joints and the base pose.
    fn output_filter(&mut self, q: &mut [f64], dt_s: f64) {
        // Output filter, then the limits again: the filter must not push a joint past them.
        for (k, a) in self.active.iter().enumerate() {
            let y = self.filters[k].filter(q[a.qpos], dt_s);
            q[a.qpos] = self.limit(a, y, dt_s);
        }
        if let (false, Some(f)) = (self.base_dofs.is_empty(), self.model.free_joint()) {
            let adr = self.model.joints()[f].qpos_adr;
            let nf = self.active.len();
            for k in 0..3 {
                q[adr + k] = self.filters[nf + k].filter(q[adr + k], dt_s);
            }
            // The base orientation moves every tracked frame: left unfiltered, its jitter shows
            // up in all of them. Filtered component-wise on the hemisphere of the previous
            // output (q and -q are the same rotation), then renormalised.
            let mut r = DQuat::from_xyzw(q[adr + 4], q[adr + 5], q[adr + 6], q[adr + 3]);
            if let Some(prev) = &self.previous {
                let p =
                    DQuat::from_xyzw(prev[adr + 4], prev[adr + 5], prev[adr + 6], prev[adr + 3]);
                if p.dot(r) < 0.0 {
                    r = -r;
                }
            }
            let c = [r.w, r.x, r.y, r.z];
            let f: [f64; 4] = std::array::from_fn(|k| self.filters[nf + 3 + k].filter(c[k], dt_s));
            let r = DQuat::from_xyzw(f[1], f[2], f[3], f[0]);
            if r.length() > 1e-9 {
                let r = r.normalize();
                q[adr + 3..adr + 7].copy_from_slice(&[r.w, r.x, r.y, r.z]);
            }
        }
    }

    /// Whole clip, after the low-pass: each planted foot's correction back onto its held target
    /// (the joint change [`Retargeter::pin_feet`] makes), added to its frames, and faded in
    /// before each landing and out after each lift-off over `contact.release_s` (smoothstep),
    /// so the legs do not jump where a contact starts or ends. Per foot, so one foot's
    /// correction does not move the other leg.
    fn ramp_foot_pins(
        &self,
        qpos: &mut [Vec<f64>],
        targets: &[TargetFrame],
        fps: f64,
    ) -> Result<(), RetargetError> {
        let n = qpos.len().min(targets.len());
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let fade = (self.preset.contact.release_s * fps).round().max(1.0) as usize;
        let dt = 1.0 / fps;
        for (i, t) in self.targets.iter().enumerate() {
            let planted: Vec<bool> = (0..n)
                .map(|k| targets[k].planted.get(i).copied().unwrap_or(false))
                .collect();
            if !planted.contains(&true) {
                continue;
            }
            // The correction in each planted frame (joint deltas of the active joints).
            let mut delta: Vec<Option<Vec<f64>>> = vec![None; n];
            for k in (0..n).filter(|&k| planted[k]) {
                let mut q = qpos[k].clone();
                self.pin_feet(&mut q, &[(t.frame, targets[k].positions[i], 1.0)], dt)?;
                // A held foot the legs cannot reach without touching each other (a crossing
                // step) stays where the collision-aware solve put it.
                if self.collides(&q)? {
                    continue;
                }
                delta[k] = Some(
                    self.active
                        .iter()
                        .map(|a| q[a.qpos] - qpos[k][a.qpos])
                        .collect(),
                );
            }
            let mut ramped: Vec<Option<(f64, usize)>> = vec![None; n];
            for k in (0..n).filter(|&k| planted[k]) {
                let edge = (k > 0 && !planted[k - 1]) || (k + 1 < n && !planted[k + 1]);
                if !edge {
                    continue;
                }
                for m in k.saturating_sub(fade)..=(k + fade).min(n - 1) {
                    if planted[m] {
                        continue;
                    }
                    let x = 1.0 - m.abs_diff(k) as f64 / (fade + 1) as f64;
                    let w = x * x * (3.0 - 2.0 * x);
                    if ramped[m].is_none_or(|(best, _)| w > best) {
                        ramped[m] = Some((w, k));
                    }
                }
            }
            for k in 0..n {
                let (w, from) = match (planted[k], ramped[k]) {
                    (true, _) => (1.0, k),
                    (false, Some((w, from))) => (w, from),
                    (false, None) => continue,
                };
                if let Some(d) = &delta[from] {
                    for (a, dv) in self.active.iter().zip(d) {
                        qpos[k][a.qpos] += w * dv;
                    }
                }
            }
        }
        Ok(())
    }

    /// The self-collision margin (m) of this mode.
    fn collision_margin(&self) -> f64 {
        let s = &self.preset.self_collision;
        match self.mode {
            RetargetMode::FullBody => s.full_body_margin_m.unwrap_or(s.margin_m),
            RetargetMode::UpperBody => s.margin_m,
        }
    }

    /// Whether some pair the IK keeps apart is closer than the margin in `q` (false without
    /// avoidance).
    fn collides(&self, q: &[f64]) -> Result<bool, RetargetError> {
        let Some(sc) = &self.avoidance else {
            return Ok(false);
        };
        let fk = self.model.forward(q)?;
        let mut near = Vec::new();
        sc.near(&fk, self.collision_margin() - 1e-3, &mut near);
        Ok(!near.is_empty())
    }

    /// Puts planted feet back on their held targets after a smoothing moved them: a few damped
    /// least-squares steps on each foot's position over the active joints of its own chain
    /// (the base and the rest of the body stay), within the joint ranges and velocity limits.
    fn pin_feet(
        &self,
        q: &mut [f64],
        pins: &[(FrameRef, DVec3, f64)],
        dt_s: f64,
    ) -> Result<(), RetargetError> {
        if pins.is_empty() {
            return Ok(());
        }
        let damping = self.preset.ik.damping * self.preset.ik.damping;
        for _ in 0..PIN_ITERATIONS {
            let fk = self.model.forward(q)?;
            let mut moved = false;
            for &(frame, target, weight) in pins {
                let Some(pose) = fk.frame(frame) else {
                    continue;
                };
                let err = (target - pose.pos) * weight;
                if err.length() < PIN_TOLERANCE_M {
                    continue;
                }
                let jac = self.model.jacobian_frame(&fk, frame)?;
                let cols: Vec<(usize, DVec3)> = self
                    .active
                    .iter()
                    .enumerate()
                    .map(|(k, a)| (k, jac.pos_column(a.dof)))
                    .filter(|(_, c)| *c != DVec3::ZERO)
                    .collect();
                let mut a = DMat3::from_diagonal(DVec3::splat(damping));
                for (_, c) in &cols {
                    a += DMat3::from_cols(*c * c.x, *c * c.y, *c * c.z);
                }
                if a.determinant().abs() < 1e-15 {
                    continue;
                }
                let y = a.inverse() * err;
                for (k, c) in cols {
                    let joint = &self.active[k];
                    q[joint.qpos] = self.limit(joint, q[joint.qpos] + c.dot(y), dt_s);
                }
                moved = true;
            }
            if !moved {
                break;
            }
        }
        Ok(())
    }

    /// Where foot `k`'s target follows the skeleton (its ankle plus the target's offset).
    fn following(&self, targets: &HumanTargets, k: usize) -> DVec3 {
        let foot = &self.feet[k];
        targets.positions[foot.human] + targets.facing * foot.position_offset
    }

    /// Clamps a joint value to its range and (after the first frame) to its velocity limit.
    fn limit(&self, a: &ActiveJoint, v: f64, dt_s: f64) -> f64 {
        let mut v = v.clamp(a.lo, a.hi);
        if let Some(prev) = &self.previous {
            let step = a.max_velocity * dt_s;
            v = v.clamp(prev[a.qpos] - step, prev[a.qpos] + step);
        }
        v
    }

    /// The dofs the IK moves, in its column order: the base's, then the active joints'.
    fn ik_dofs(&self) -> Vec<usize> {
        self.base_dofs
            .iter()
            .copied()
            .chain(self.active.iter().map(|a| a.dof))
            .collect()
    }

    /// Collision constraints `a . dx >= b` on a step over `dofs`, from the pairs closer than
    /// `within`: `a` is the normal times the witness points' Jacobian difference, `b` the part
    /// `gain` of the way to the margin.
    fn collision_rows(
        &self,
        sc: &SelfCollision,
        fk: &ForwardKinematics,
        dofs: &[usize],
        within: f64,
        target: f64,
        gain: f64,
    ) -> Result<Vec<(Vec<f64>, f64)>, RetargetError> {
        let mut near = Vec::new();
        sc.near(fk, within, &mut near);
        let mut rows = Vec::with_capacity(near.len());
        let mut full = vec![0.0; self.model.nv()];
        for c in &near {
            full.fill(0.0);
            let (ba, bb) = c.bodies;
            self.model
                .add_point_velocity_along(fk, ba, c.point_a, c.normal, 1.0, &mut full);
            self.model
                .add_point_velocity_along(fk, bb, c.point_b, c.normal, -1.0, &mut full);
            let a: Vec<f64> = dofs.iter().map(|&d| full[d]).collect();
            if dot(&a, &a) > 1e-12 {
                rows.push((a, gain * (target - c.distance)));
            }
        }
        Ok(rows)
    }

    /// Moves the active joints the least (in joint space) that brings every pair back to the
    /// margin, within the joint ranges and velocity limits.
    fn project_out_of_collision(&self, q: &mut [f64], dt_s: f64) -> Result<(), RetargetError> {
        let Some(sc) = &self.avoidance else {
            return Ok(());
        };
        let s = &self.preset.self_collision;
        let margin = self.collision_margin();
        let dofs: Vec<usize> = self.active.iter().map(|a| a.dof).collect();
        for _ in 0..PROJECTION_ITERATIONS {
            let fk = self.model.forward(q)?;
            // Pairs just outside the margin are constraints too: pushing one pair out must not
            // push its neighbour in (a hand between hip and thigh).
            let rows = self.collision_rows(sc, &fk, &dofs, margin + s.influence_m, margin, 1.0)?;
            // Out to the margin within a tenth of a millimetre: a pair projected exactly onto
            // it stays a hair inside by rounding and would keep the loop going.
            if rows.iter().all(|(_, b)| *b <= PROJECTION_TOLERANCE_M) {
                break;
            }
            let identity = |v: &[f64]| v.to_vec();
            let dx = constrained_step(vec![0.0; dofs.len()], &rows, &identity, &identity);
            for (a, d) in self.active.iter().zip(&dx) {
                q[a.qpos] = self.limit(a, q[a.qpos] + d, dt_s);
            }
        }
        Ok(())
    }

    fn ik_iteration(
        &self,
        q: &mut [f64],
        targets: &HumanTargets,
        dt_s: f64,
        first: bool,
    ) -> Result<(), RetargetError> {
        let fk = self.model.forward(q)?;
        // Columns: the base dofs, then the active joints.
        let dofs = self.ik_dofs();
        let n = dofs.len();
        if n == 0 {
            return Ok(());
        }
        let mut h = vec![0.0; n * n];
        let mut g = vec![0.0; n];
        // A target's Jacobian is zero outside its chain (a hand does not depend on the legs):
        // accumulating only the non-zero columns halves the cost of a full-body frame.
        let mut nz: Vec<(usize, DVec3)> = Vec::with_capacity(n);
        let mut add_rows = |err: DVec3, jac: &dyn Fn(usize) -> DVec3, w: f64| {
            nz.clear();
            nz.extend(
                dofs.iter()
                    .enumerate()
                    .map(|(i, &d)| (i, jac(d)))
                    .filter(|(_, c)| *c != DVec3::ZERO),
            );
            for (a, &(i, ci)) in nz.iter().enumerate() {
                g[i] += w * ci.dot(err);
                for &(j, cj) in &nz[..=a] {
                    let v = w * ci.dot(cj);
                    h[i * n + j] += v;
                    if i != j {
                        h[j * n + i] += v;
                    }
                }
            }
        };
        for t in &self.targets {
            // The Jacobian call checks the frame index and reports a bad one.
            let jac = self.model.jacobian_frame(&fk, t.frame)?;
            let Some(pose) = fk.frame(t.frame) else {
                continue;
            };
            if t.position_weight > 0.0 {
                let err = targets.position(t) - pose.pos;
                let w = if targets.planted[t.human] {
                    t.position_weight * self.preset.contact.weight
                } else {
                    t.position_weight
                };
                add_rows(err, &|d| jac.pos_column(d), w);
            }
            if t.orientation_weight > 0.0 {
                let want = (targets.rotations[t.human] * t.offset).normalize();
                let mut dq = want * pose.rot.inverse();
                if dq.w < 0.0 {
                    dq = -dq;
                }
                add_rows(
                    dq.to_scaled_axis(),
                    &|d| jac.rot_column(d),
                    t.orientation_weight,
                );
            }
        }
        let damping = self.preset.ik.damping * self.preset.ik.damping;
        let nb = self.base_dofs.len();
        for i in 0..n {
            h[i * n + i] += damping;
        }
        let wpost = self.preset.posture.weight;
        for (k, a) in self.active.iter().enumerate() {
            let i = nb + k;
            h[i * n + i] += wpost;
            g[i] += wpost * (a.reference - q[a.qpos]);
        }
        let smoothing = self.preset.ik.smoothing_s;
        if let (false, Some(p1), Some(p2)) = (
            first || smoothing <= 0.0,
            &self.previous,
            &self.before_previous,
        ) {
            let w = (smoothing / dt_s).powi(4);
            for (k, a) in self.active.iter().enumerate() {
                let i = nb + k;
                let predicted = 2.0 * p1[a.qpos] - p2[a.qpos];
                h[i * n + i] += w;
                g[i] += w * (predicted - q[a.qpos]);
            }
        }
        let Some(l) = cholesky(&h, n) else {
            return Ok(());
        };
        let mut dx = cholesky_solve(&l, &g, n);
        if let Some(sc) = &self.avoidance {
            let s = &self.preset.self_collision;
            let margin = self.collision_margin();
            let rows = self.collision_rows(
                sc,
                &fk,
                &dofs,
                margin + s.influence_m,
                margin,
                SELF_COLLISION_GAIN,
            )?;
            if !rows.is_empty() {
                dx = constrained_step(dx, &rows, &|v| forward_substitute(&l, v, n), &|y| {
                    back_substitute(&l, y, n)
                });
            }
        }
        let mut qvel = vec![0.0; self.model.nv()];
        for (i, &d) in dofs.iter().enumerate() {
            qvel[d] = dx[i];
        }
        self.model.integrate(q, &qvel, 1.0)?;
        for a in &self.active {
            q[a.qpos] = if first {
                q[a.qpos].clamp(a.lo, a.hi)
            } else {
                self.limit(a, q[a.qpos], dt_s)
            };
        }
        Ok(())
    }

    /// Counts joint-range and velocity violations in a trajectory of this robot (with a
    /// tolerance of 1e-9 for rounding).
    pub fn check_limits(&self, traj: &JointTrajectory) -> LimitReport {
        let mut report = LimitReport::default();
        let dt = 1.0 / f64::from(traj.fps);
        for (i, q) in traj.qpos.iter().enumerate() {
            for (_, j) in self.model.scalar_joints() {
                let v = q[j.qpos_adr];
                if let Some((lo, hi)) = j.range
                    && (v < lo - 1e-9 || v > hi + 1e-9)
                {
                    report.range_violations += 1;
                }
            }
            if i == 0 {
                continue;
            }
            for a in &self.active {
                let vel = (q[a.qpos] - traj.qpos[i - 1][a.qpos]).abs() / dt;
                let ratio = vel / a.max_velocity;
                report.max_velocity_ratio = report.max_velocity_ratio.max(ratio);
                if ratio > 1.0 + 1e-9 {
                    report.velocity_violations += 1;
                }
            }
        }
        report
    }

    /// Position error (m) of every tracked frame for the targets of one frame
    /// ([`JointTrajectory::targets`], [`Retargeter::last_targets`]) and a robot qpos, in target
    /// order (for tests and telemetry).
    pub fn tracking_errors(
        &self,
        targets: &TargetFrame,
        qpos: &[f64],
    ) -> Result<Vec<(String, f64)>, RetargetError> {
        Ok(self
            .tracking_residuals(targets, qpos)?
            .into_iter()
            .map(|(name, r)| (name, r.length()))
            .collect())
    }

    /// Per tracked frame, in target order: the SMPL-22 joint's name, its target and the robot
    /// frame's position (robot frame, m), for the targets of one frame. The two positions are
    /// what the quality metrics (error, jitter) compare.
    pub fn tracked_points(
        &self,
        targets: &TargetFrame,
        qpos: &[f64],
    ) -> Result<Vec<TrackedPoint>, RetargetError> {
        if targets.positions.len() != self.targets.len() {
            return Err(RetargetError::BadInput(format!(
                "{} targets for {} tracked frames",
                targets.positions.len(),
                self.targets.len()
            )));
        }
        let fk = self.model.forward(qpos)?;
        Ok(self
            .targets
            .iter()
            .zip(&targets.positions)
            .filter_map(|(t, &target)| {
                fk.frame(t.frame).map(|p| TrackedPoint {
                    human: JOINT_NAMES[t.human],
                    target,
                    robot: p.pos,
                })
            })
            .collect())
    }

    /// The mode this retargeter runs in.
    pub fn mode(&self) -> RetargetMode {
        self.mode
    }

    /// Robot frame position minus its target (m), in the human's facing frame (x forward, y
    /// left, z up), per tracked frame in target order: the data to fit `position_offset_m` from.
    pub fn tracking_residuals(
        &self,
        targets: &TargetFrame,
        qpos: &[f64],
    ) -> Result<Vec<(String, DVec3)>, RetargetError> {
        let to_facing = DQuat::from_rotation_z(-targets.facing_rad);
        Ok(self
            .tracked_points(targets, qpos)?
            .into_iter()
            .map(|p| (p.human.to_string(), to_facing * (p.robot - p.target)))
            .collect())
    }
}
