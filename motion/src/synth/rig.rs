//! A procedural rig on the SMPL-22 T-pose: a few meaningful controls per frame ([`PoseSpec`])
//! become local joint rotations, and positions always come from
//! [`crate::motion::forward_kinematics`], so bone lengths are exactly those of the body.
//!
//! Legs and arms are placed by analytic two-bone IK (hip-knee-ankle, shoulder-elbow-wrist):
//! planted feet stay where they are while the pelvis sways, bows or twists, and hands reach
//! world targets exactly when the target is within reach. The pelvis height is solved from the
//! foot targets so that a planted (flat) foot's lowest joint sits at y = 0.
//!
//! Angle conventions (body frame, +X left, +Y up, +Z forward): pitch > 0 bends forward, yaw > 0
//! turns to the left, roll > 0 leans to the right.

use glam::{Quat, Vec3};

use crate::motion::{Frame, forward_kinematics};
use crate::rotation::rotation_between;
use crate::skeleton::{self, NUM_JOINTS};

/// Body side index: 0 = left, 1 = right (per-joint pairs are `left + side`).
pub(crate) const LEFT: usize = 0;
pub(crate) const RIGHT: usize = 1;

/// +1 for the left side (+X in the body frame), -1 for the right.
pub(crate) fn side_sign(side: usize) -> f32 {
    if side == LEFT { 1.0 } else { -1.0 }
}

/// Knee extension of a standing leg: slightly bent, as people stand.
const LEG_EXTENSION: f32 = 0.993;
/// Forward detour (m) of a hand halfway between hanging and its target.
const ARM_BULGE_M: f32 = 0.18;
/// Fraction of the full arm length a relaxed, hanging arm spans.
const RELAXED_ARM_EXTENSION: f32 = 0.95;

/// Minimum-jerk profile on [0, 1] (zero velocity and acceleration at both ends).
pub(crate) fn minjerk(u: f32) -> f32 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
}

/// Cubic smoothstep on [0, 1].
fn smoothstep(u: f32) -> f32 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// 0 before `t0`, 1 after `t0 + dur`, minimum-jerk in between.
pub(crate) fn ramp(t: f32, t0: f32, dur: f32) -> f32 {
    if dur <= 1e-6 {
        return if t >= t0 { 1.0 } else { 0.0 };
    }
    minjerk((t - t0) / dur)
}

/// Rises over `rise` from `t0`, holds for `hold`, falls over `fall`.
pub(crate) fn pulse(t: f32, t0: f32, rise: f32, hold: f32, fall: f32) -> f32 {
    ramp(t, t0, rise) - ramp(t, t0 + rise + hold, fall)
}

/// Rotation for (pitch, yaw, roll) in the body convention, applied yaw, then pitch, then roll.
pub(crate) fn euler(pitch: f32, yaw: f32, roll: f32) -> Quat {
    Quat::from_rotation_y(yaw) * Quat::from_rotation_x(pitch) * Quat::from_rotation_z(roll)
}

/// One person's body: rest offsets of the scaled T-pose and derived lengths.
#[derive(Debug, Clone)]
pub(crate) struct Body {
    pub offsets: [Vec3; NUM_JOINTS],
    /// Mean bone scale, used for radii and body-relative distances.
    pub scale: f32,
    /// Upper arm + forearm length per side (m).
    pub arm_len: [f32; 2],
    /// Thigh + shin length per side (m).
    pub leg_len: [f32; 2],
    /// Height of the ankle joint above the floor when the foot is flat (m).
    pub foot_drop: f32,
}

impl Body {
    pub fn new(bone_scale: &[f32; NUM_JOINTS]) -> Self {
        let offsets = skeleton::rest_offsets_scaled(bone_scale);
        let scale = bone_scale[1..].iter().sum::<f32>() / (NUM_JOINTS - 1) as f32;
        let arm_len = [
            offsets[18].length() + offsets[20].length(),
            offsets[19].length() + offsets[21].length(),
        ];
        let leg_len = [
            offsets[4].length() + offsets[7].length(),
            offsets[5].length() + offsets[8].length(),
        ];
        // The foot bone points down-forward from the ankle; a flat foot (ankle at its rest
        // orientation about the heading) puts the foot joint this far below the ankle.
        let foot_drop = (-offsets[10].y).max(-offsets[11].y);
        Self {
            offsets,
            scale,
            arm_len,
            leg_len,
            foot_drop,
        }
    }

    /// Pose a frame: solve pelvis height, leg IK, spine, neck and arm IK, then run FK.
    pub fn pose(&self, spec: &PoseSpec) -> Frame {
        let off = &self.offsets;
        let heading = Quat::from_rotation_y(spec.yaw);
        let q0 = (heading * euler(spec.hip_tilt.x, 0.0, spec.hip_tilt.y)).normalize();

        // Pelvis height: as high as both legs allow at LEG_EXTENSION, then the crouch offset.
        let ankle_t = [0, 1].map(|k| {
            let f = &spec.feet[k];
            Vec3::new(f.pos.x, self.foot_drop + f.pos.y.max(0.0), f.pos.z)
        });
        let mut pelvis_y = f32::INFINITY;
        for k in 0..2 {
            let rel_hip = q0 * off[1 + k];
            let hip_xz = Vec3::new(spec.pelvis.x + rel_hip.x, 0.0, spec.pelvis.z + rel_hip.z);
            let h2 = (hip_xz - Vec3::new(ankle_t[k].x, 0.0, ankle_t[k].z)).length_squared();
            let reach = LEG_EXTENSION * self.leg_len[k];
            let dy = (reach * reach - h2).max(0.0).sqrt();
            pelvis_y = pelvis_y.min(ankle_t[k].y + dy - rel_hip.y);
        }
        let root = Vec3::new(spec.pelvis.x, pelvis_y + spec.pelvis.y, spec.pelvis.z);

        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        local[0] = q0;

        // Legs.
        for k in 0..2 {
            let (hip, knee, ankle) = (1 + k, 4 + k, 7 + k);
            let p_hip = root + q0 * off[hip];
            let foot_rot = Quat::from_rotation_y(spec.feet[k].yaw);
            let pole = foot_rot * Vec3::new(side_sign(k) * 0.1, 0.0, 1.0);
            let ik = two_bone(q0, p_hip, off[knee], off[ankle], ankle_t[k], pole);
            local[hip] = ik.upper_local;
            local[knee] = ik.mid_local;
            local[ankle] = (ik.mid_global.inverse() * foot_rot).normalize();
        }

        // Spine, neck, head.
        let s = spec.spine / 3.0;
        let seg = euler(s.x, s.y, s.z);
        local[3] = seg;
        local[6] = seg;
        local[9] = seg;
        let n = spec.neck;
        local[12] = euler(0.6 * n.x, 0.6 * n.y, 0.6 * n.z);
        local[15] = euler(0.4 * n.x, 0.4 * n.y, 0.4 * n.z);

        // Arms: the chain pelvis -> spine3 -> collar -> shoulder gives the IK root.
        let g3 = q0 * local[3];
        let g6 = g3 * local[6];
        let g9 = g6 * local[9];
        let p3 = root + q0 * off[3];
        let p6 = p3 + g3 * off[6];
        let p9 = p6 + g6 * off[9];
        for k in 0..2 {
            let (collar, shoulder, elbow, wrist) = (13 + k, 16 + k, 18 + k, 20 + k);
            let g_collar = g9 * local[collar];
            let p_collar = p9 + g9 * off[collar];
            let p_shoulder = p_collar + g_collar * off[shoulder];
            let arm = &spec.arms[k];
            let sg = side_sign(k);
            let relaxed = p_shoulder
                + heading * Vec3::new(sg * 0.06 * self.scale, 0.0, 0.04 * self.scale + arm.swing)
                + Vec3::new(0.0, -RELAXED_ARM_EXTENSION * self.arm_len[k], 0.0);
            let relaxed_pole = heading * Vec3::new(sg * 0.3, 0.0, -1.0);
            let w = arm.weight.clamp(0.0, 1.0);
            // Bulge forward mid-blend where the straight path would pass close to the
            // shoulder (a hand rising from the hip to above the head), so the elbow does not
            // swing round; far paths keep their line, so reaching never overshoots the arm.
            let straight = relaxed.lerp(arm.target, w);
            let near = (straight - p_shoulder).length() / self.arm_len[k];
            let room = 1.0 - smoothstep((near - 0.55) / 0.3);
            let bulge = heading * Vec3::Z * (4.0 * w * (1.0 - w) * ARM_BULGE_M * self.scale * room);
            let target = straight + bulge;
            let pole = relaxed_pole
                .lerp(arm.pole, w)
                .try_normalize()
                .unwrap_or(relaxed_pole);
            let ik = two_bone(g_collar, p_shoulder, off[elbow], off[wrist], target, pole);
            local[shoulder] = ik.upper_local;
            local[elbow] = ik.mid_local;
        }

        Frame {
            positions: forward_kinematics(root, &local, off),
            rotations: local,
        }
    }

    /// World position of both shoulders for a spec (arms do not move the shoulders).
    pub fn shoulders(&self, spec: &PoseSpec) -> [Vec3; 2] {
        let f = self.pose(spec);
        [f.positions[16], f.positions[17]]
    }
}

/// Result of [`two_bone`].
struct TwoBone {
    upper_local: Quat,
    mid_local: Quat,
    mid_global: Quat,
}

/// Analytic two-bone IK: local rotations of the upper joint (relative to `parent_g`) and the
/// middle joint so that the chain `root -> mid -> end` ends at `target` (clamped to the reach),
/// with the middle joint bending towards `pole`.
fn two_bone(
    parent_g: Quat,
    root: Vec3,
    off_mid: Vec3,
    off_end: Vec3,
    target: Vec3,
    pole: Vec3,
) -> TwoBone {
    let (l1, l2) = (off_mid.length(), off_end.length());
    let to = target - root;
    let u = to
        .try_normalize()
        .unwrap_or_else(|| (parent_g * off_mid).normalize_or(Vec3::NEG_Y));
    let d = to
        .length()
        .clamp((l1 - l2).abs() + 1e-4, (l1 + l2) * 0.9999);
    let cos_a = ((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)).clamp(-1.0, 1.0);
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    let n = (pole - u * u.dot(pole))
        .try_normalize()
        .unwrap_or_else(|| u.any_orthonormal_vector());
    let mid = root + (u * cos_a + n * sin_a) * l1;
    let end = root + u * d;
    let g_up = (rotation_between(parent_g * off_mid, mid - root) * parent_g).normalize();
    let g_mid = (rotation_between(g_up * off_end, end - mid) * g_up).normalize();
    TwoBone {
        upper_local: (parent_g.inverse() * g_up).normalize(),
        mid_local: (g_up.inverse() * g_mid).normalize(),
        mid_global: g_mid,
    }
}

/// A foot: ankle ground position (x, z) with `y` the lift above the floor, and its heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FootPose {
    pub pos: Vec3,
    pub yaw: f32,
}

/// An arm: world wrist target blended with the relaxed hanging pose by `weight` (0 = relaxed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ArmPose {
    pub target: Vec3,
    pub weight: f32,
    /// Direction the elbow bends towards while the target is active.
    pub pole: Vec3,
    /// Forward offset of the relaxed hand (m), for arm swing while walking.
    pub swing: f32,
}

impl ArmPose {
    pub const RELAXED: ArmPose = ArmPose {
        target: Vec3::ZERO,
        weight: 0.0,
        pole: Vec3::NEG_Y,
        swing: 0.0,
    };
}

/// The controls of one frame of one person.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PoseSpec {
    /// World x, z of the pelvis; `y` lowers (< 0) the pelvis below its standing height.
    pub pelvis: Vec3,
    /// Heading (rad about +Y; 0 faces +Z).
    pub yaw: f32,
    /// Pelvis (x) forward pitch, (y) roll to the right, on top of the heading.
    pub hip_tilt: glam::Vec2,
    /// Whole-spine (x) pitch, (y) yaw, (z) roll, spread over spine1..spine3.
    pub spine: Vec3,
    /// Neck + head (x) pitch down, (y) yaw left, (z) roll.
    pub neck: Vec3,
    /// [left, right].
    pub feet: [FootPose; 2],
    /// [left, right].
    pub arms: [ArmPose; 2],
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn standing(body: &Body) -> PoseSpec {
        let w = 0.085;
        PoseSpec {
            pelvis: Vec3::ZERO,
            yaw: 0.0,
            hip_tilt: glam::Vec2::ZERO,
            spine: Vec3::ZERO,
            neck: Vec3::ZERO,
            feet: [
                FootPose {
                    pos: Vec3::new(w * body.scale, 0.0, -0.02),
                    yaw: 0.0,
                },
                FootPose {
                    pos: Vec3::new(-w * body.scale, 0.0, -0.02),
                    yaw: 0.0,
                },
            ],
            arms: [ArmPose::RELAXED; 2],
        }
    }

    #[test]
    fn planted_feet_touch_the_floor_and_targets_are_reached() {
        let body = Body::new(&[1.05; NUM_JOINTS]);
        let mut spec = standing(&body);
        spec.hip_tilt.x = 0.6;
        spec.pelvis.z = -0.08;
        spec.spine.y = 0.3;
        let target = Vec3::new(-0.1, 1.1, 0.4);
        spec.arms[RIGHT] = ArmPose {
            target,
            weight: 1.0,
            pole: Vec3::new(-1.0, -1.0, 0.0),
            swing: 0.0,
        };
        let f = body.pose(&spec);
        let low = f
            .positions
            .iter()
            .map(|p| p.y)
            .fold(f32::INFINITY, f32::min);
        assert!(low.abs() < 1e-4, "lowest joint {low}");
        assert!((f.positions[21] - target).length() < 1e-3);
        assert!((f.positions[7] - Vec3::new(0.085 * 1.05, body.foot_drop, -0.02)).length() < 1e-4);
        let pelvis_h = f.positions[0].y;
        assert!((0.75..1.05).contains(&pelvis_h), "pelvis {pelvis_h}");
    }

    #[test]
    fn envelopes_are_smooth_and_bounded() {
        assert_eq!(minjerk(0.0), 0.0);
        assert_eq!(minjerk(1.0), 1.0);
        assert!((minjerk(0.5) - 0.5).abs() < 1e-6);
        assert_eq!(pulse(5.0, 0.0, 1.0, 1.0, 1.0), 0.0);
        assert!((pulse(1.5, 0.0, 1.0, 1.0, 1.0) - 1.0).abs() < 1e-6);
    }
}
