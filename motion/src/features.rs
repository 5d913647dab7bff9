//! Feature codecs: InterHuman's 262-d per-person feature (as InterGen's `process_motion_np`
//! computes it), its inverse, the two-person relative canonicalisation, and the VQ-VAE's
//! 12-numbers-per-joint layout.
//!
//! Input motions are Y-up ([`crate::Motion`]); InterGen's first step (Z-up -> Y-up) happens
//! when raw InterHuman files are read ([`crate::frames::zup_to_yup`]). Per person:
//! 1. subtract the person's own floor (lowest y over all frames and joints);
//! 2. subtract frame-0 pelvis x and z;
//! 3. rotate about y so that `cross(y, r_hip - l_hip)` at frame 0 points +z (the -z case is an
//!    exact half turn here, where InterGen's quaternion divides by zero);
//! 4. foot contacts on frames `0..T-2`: squared displacement to the next frame below
//!    [`CONTACT_VELOCITY_SQ`] and height below [`CONTACT_HEIGHT_M`];
//! 5. per frame (T-1 frames): `[0:66]` positions, `[66:132]` `p[t+1]-p[t]` (m/frame),
//!    `[132:258]` 21 local 6D rotations, `[258:262]` contacts `[l_ankle, l_foot, r_ankle, r_foot]`.
//!
//! Two persons: each is processed on its own floor, then person 2 is expressed in person 1's
//! frame: `p2 = rot(yaw1) * (p2_floored - t1)`.

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::error::MotionError;
use crate::motion::{Frame, InteractionClip, Motion, fit_rotations, mean_bone_lengths};
use crate::rotation::{self, Rot6, quat_to_rot6, yaw_quat};
use crate::skeleton::{self, FACING_HIPS, LEFT_FOOT_JOINTS, NUM_JOINTS, RIGHT_FOOT_JOINTS};

/// Width of the per-person InterHuman feature.
pub const FEATURE_DIM: usize = 262;
/// One frame of the 262-d feature.
pub type Feature262 = [f32; FEATURE_DIM];
/// Numbers per joint in the VQ-VAE layout: position 3, velocity 3, 6D rotation 6.
pub const JOINT_FEATURE_DIM: usize = 12;
/// One frame of the VQ layout: `[joint][12]`, the root's rotation row zero.
pub type JointFeatures = [[f32; JOINT_FEATURE_DIM]; NUM_JOINTS];

/// Column ranges of the 262-d feature.
pub mod columns {
    use std::ops::Range;
    pub const POSITIONS: Range<usize> = 0..66;
    pub const VELOCITIES: Range<usize> = 66..132;
    pub const ROTATIONS: Range<usize> = 132..258;
    pub const CONTACTS: Range<usize> = 258..262;
}

/// InterGen's contact threshold on the squared per-frame displacement (m^2).
pub const CONTACT_VELOCITY_SQ: f32 = 0.001;
/// Contact height thresholds (m): ankle joints, foot joints.
pub const CONTACT_HEIGHT_M: [f32; 2] = [0.12, 0.05];

/// The rigid transform that puts a person into a canonical frame:
/// `p_canon = rot_y(yaw) * (p - (origin_x, floor_y, origin_z))`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Canonicalisation {
    pub floor_y: f32,
    pub origin_x: f32,
    pub origin_z: f32,
    pub yaw_rad: f32,
}

impl Canonicalisation {
    /// The person's own canonical frame (steps 1-3 above).
    pub fn of_person(motion: &Motion) -> Self {
        let floor_y = motion.floor_height();
        let p0 = &motion.frames()[0].positions;
        let across = p0[FACING_HIPS[0]] - p0[FACING_HIPS[1]];
        let forward = Vec3::Y.cross(across);
        Self {
            floor_y,
            origin_x: p0[0].x,
            origin_z: p0[0].z,
            yaw_rad: rotation::yaw_to_face_z(forward),
        }
    }

    /// Person 2's frame for a pair: its own floor, person 1's origin and heading.
    pub fn relative_to(self, person1: &Canonicalisation) -> Self {
        Self {
            floor_y: self.floor_y,
            origin_x: person1.origin_x,
            origin_z: person1.origin_z,
            yaw_rad: person1.yaw_rad,
        }
    }

    pub fn rotation(&self) -> Quat {
        yaw_quat(self.yaw_rad)
    }
    fn offset(&self) -> Vec3 {
        Vec3::new(self.origin_x, self.floor_y, self.origin_z)
    }
    /// World point -> canonical point.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.rotation() * (p - self.offset())
    }
    /// World direction (e.g. a velocity) -> canonical direction.
    pub fn apply_vector(&self, v: Vec3) -> Vec3 {
        self.rotation() * v
    }
    /// Canonical point -> world point.
    pub fn invert(&self, p: Vec3) -> Vec3 {
        self.rotation().inverse() * p + self.offset()
    }
    /// The canonicalised motion (positions and root orientation).
    pub fn apply_motion(&self, motion: &Motion) -> Motion {
        let r = self.rotation();
        motion.transformed(r, -(r * self.offset()))
    }
}

/// Encode one person in its own canonical frame.
pub fn encode_person(motion: &Motion) -> Result<(Vec<Feature262>, Canonicalisation), MotionError> {
    let c = Canonicalisation::of_person(motion);
    Ok((encode_in_frame(motion, &c)?, c))
}

/// Encode a motion in a given canonical frame (T-1 feature frames from T motion frames).
pub fn encode_in_frame(
    motion: &Motion,
    c: &Canonicalisation,
) -> Result<Vec<Feature262>, MotionError> {
    let t = motion.len();
    if t < 2 {
        return Err(MotionError::WrongLength {
            what: "motion to encode",
            expected: 2,
            found: t,
        });
    }
    let pos: Vec<[Vec3; NUM_JOINTS]> = motion
        .frames()
        .iter()
        .map(|f| f.positions.map(|p| c.apply(p)))
        .collect();
    let mut out = Vec::with_capacity(t - 1);
    for i in 0..t - 1 {
        let mut f = [0.0f32; FEATURE_DIM];
        for j in 0..NUM_JOINTS {
            let p = pos[i][j];
            let v = pos[i + 1][j] - p;
            f[j * 3..j * 3 + 3].copy_from_slice(&p.to_array());
            f[66 + j * 3..66 + j * 3 + 3].copy_from_slice(&v.to_array());
        }
        let rots = &motion.frames()[i].rotations;
        for j in 1..NUM_JOINTS {
            let r6 = quat_to_rot6(rots[j]);
            f[132 + (j - 1) * 6..132 + j * 6].copy_from_slice(&r6);
        }
        let contact = |joint: usize, h: f32| -> f32 {
            let d = pos[i + 1][joint] - pos[i][joint];
            f32::from(d.length_squared() < CONTACT_VELOCITY_SQ && pos[i][joint].y < h)
        };
        f[258] = contact(LEFT_FOOT_JOINTS[0], CONTACT_HEIGHT_M[0]);
        f[259] = contact(LEFT_FOOT_JOINTS[1], CONTACT_HEIGHT_M[1]);
        f[260] = contact(RIGHT_FOOT_JOINTS[0], CONTACT_HEIGHT_M[0]);
        f[261] = contact(RIGHT_FOOT_JOINTS[1], CONTACT_HEIGHT_M[1]);
        out.push(f);
    }
    Ok(out)
}

/// Both persons of a clip: person 1 in its own frame, person 2 in person 1's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PairFeatures {
    pub person1: Vec<Feature262>,
    pub person2: Vec<Feature262>,
    pub frame1: Canonicalisation,
    pub frame2: Canonicalisation,
}

/// Encode a two-person clip with the relative canonicalisation.
pub fn encode_pair(clip: &InteractionClip) -> Result<PairFeatures, MotionError> {
    let [a, b] = &clip.persons;
    let frame1 = Canonicalisation::of_person(a);
    let frame2 = Canonicalisation::of_person(b).relative_to(&frame1);
    Ok(PairFeatures {
        person1: encode_in_frame(a, &frame1)?,
        person2: encode_in_frame(b, &frame2)?,
        frame1,
        frame2,
    })
}

fn check_features(features: &[Feature262]) -> Result<(), MotionError> {
    if features.is_empty() {
        return Err(MotionError::ZeroLength);
    }
    for (i, f) in features.iter().enumerate() {
        if let Some(col) = f.iter().position(|v| !v.is_finite()) {
            return Err(MotionError::BadFeature {
                frame: i,
                what: "262-d feature",
                reason: format!("non-finite value in column {col}"),
            });
        }
    }
    Ok(())
}

fn vec3_at(f: &Feature262, start: usize) -> Vec3 {
    Vec3::new(f[start], f[start + 1], f[start + 2])
}

/// Canonical positions of all T frames: the T-1 stored ones plus the last, recovered from the
/// last velocity.
pub fn canonical_positions(
    features: &[Feature262],
) -> Result<Vec<[Vec3; NUM_JOINTS]>, MotionError> {
    check_features(features)?;
    let mut out: Vec<[Vec3; NUM_JOINTS]> = features
        .iter()
        .map(|f| std::array::from_fn(|j| vec3_at(f, j * 3)))
        .collect();
    if let Some(last) = features.last() {
        out.push(std::array::from_fn(|j| {
            vec3_at(last, j * 3) + vec3_at(last, 66 + j * 3)
        }));
    }
    Ok(out)
}

/// The features with their position channels read together with their velocity channels:
/// the joint positions `p_0 .. p_T` minimising, per joint and axis,
/// `sum_t (p_t - x_t)^2 + weight * sum_t (p_(t+1) - p_t - v_t)^2` over the stored positions
/// `x_t` and velocities `v_t` of the `T` frames (a tridiagonal least-squares solve), written
/// back as positions `p_0 .. p_(T-1)` and velocities `p_(t+1) - p_t`. Everything else is kept.
///
/// A decoder emits both channels; its velocities are far smoother than its positions (a
/// SyMoFlow model's generated reactions, integrated velocities against position channels: 0.75
/// vs 3.6 m/s^2 mean joint acceleration, ground truth 0.78), while integrating them alone
/// drifts. `weight` sets where the positions stop
/// and the velocities take over: about `fps / (2 pi sqrt(weight))` Hz (32: ~0.8 Hz at 30
/// fps). 0 returns the features unchanged. Non-causal within the features given: every
/// output frame reads the whole span, no frame past it.
pub fn fuse_position_channels(
    features: &[Feature262],
    weight: f32,
) -> Result<Vec<Feature262>, MotionError> {
    check_features(features)?;
    if !(weight.is_finite() && weight >= 0.0) {
        return Err(MotionError::BadParameter {
            what: "the position fusion weight",
            value: weight,
        });
    }
    let mut out = features.to_vec();
    if weight == 0.0 {
        return Ok(out);
    }
    let t = features.len();
    let n = t + 1;
    let w = f64::from(weight);
    // The normal equations' diagonal (the same for every joint and axis); off-diagonal -w.
    let diag: Vec<f64> = (0..n)
        .map(|k| {
            let data = if k < t { 1.0 } else { 0.0 };
            let links = usize::from(k < t) + usize::from(k > 0);
            data + w * links as f64
        })
        .collect();
    // Thomas algorithm: the forward sweep's factors depend on the diagonal only.
    let mut c = vec![0.0f64; n];
    let mut m = vec![0.0f64; n];
    m[0] = diag[0];
    for k in 1..n {
        c[k - 1] = -w / m[k - 1];
        m[k] = diag[k] + w * c[k - 1];
    }
    let mut rhs = vec![0.0f64; n];
    let mut x = vec![0.0f64; n];
    for col in 0..66 {
        for (k, r) in rhs.iter_mut().enumerate() {
            let mut v = 0.0;
            if k < t {
                v += f64::from(features[k][col]) - w * f64::from(features[k][66 + col]);
            }
            if k > 0 {
                v += w * f64::from(features[k - 1][66 + col]);
            }
            *r = v;
        }
        // Forward substitution, then back.
        let mut d_prev = rhs[0] / m[0];
        x[0] = d_prev;
        for k in 1..n {
            d_prev = (rhs[k] + w * d_prev) / m[k];
            x[k] = d_prev;
        }
        for k in (0..n - 1).rev() {
            x[k] -= c[k] * x[k + 1];
        }
        for k in 0..t {
            out[k][col] = x[k] as f32;
            out[k][66 + col] = (x[k + 1] - x[k]) as f32;
        }
    }
    Ok(out)
}

/// Decode features back to world joint positions (T frames) with the frame they were encoded in.
pub fn decode_positions(
    features: &[Feature262],
    c: &Canonicalisation,
) -> Result<Vec<[Vec3; NUM_JOINTS]>, MotionError> {
    Ok(canonical_positions(features)?
        .into_iter()
        .map(|p| p.map(|q| c.invert(q)))
        .collect())
}

/// Decode features to a [`Motion`]: positions as [`decode_positions`], local rotations from the
/// 6D columns (the last frame repeats the one before), root orientation fitted from positions.
pub fn decode_motion(
    features: &[Feature262],
    c: &Canonicalisation,
    fps: f32,
) -> Result<Motion, MotionError> {
    let positions = decode_positions(features, c)?;
    let lengths = mean_bone_lengths(&positions);
    let offsets = skeleton::rest_offsets_with_lengths(&lengths);
    let mut frames = Vec::with_capacity(positions.len());
    for (i, p) in positions.iter().enumerate() {
        let f = &features[i.min(features.len() - 1)];
        let mut rot = fit_rotations(p, &offsets);
        for j in 1..NUM_JOINTS {
            let mut r6: Rot6 = [0.0; 6];
            r6.copy_from_slice(&f[132 + (j - 1) * 6..132 + j * 6]);
            rot[j] = rotation::rot6_to_quat(&r6).map_err(|e| MotionError::BadFeature {
                frame: i.min(features.len() - 1),
                what: "262-d feature",
                reason: format!("rotation of joint {}: {e}", skeleton::JOINT_NAMES[j]),
            })?;
        }
        frames.push(Frame {
            positions: *p,
            rotations: rot,
        });
    }
    Motion::new(fps, frames)
}

/// 262-d features -> 12-per-joint VQ layout (contacts dropped; root rotation row zero).
pub fn to_joint_layout(features: &[Feature262]) -> Vec<JointFeatures> {
    features
        .iter()
        .map(|f| {
            let mut out = [[0.0f32; JOINT_FEATURE_DIM]; NUM_JOINTS];
            for (j, row) in out.iter_mut().enumerate() {
                row[0..3].copy_from_slice(&f[j * 3..j * 3 + 3]);
                row[3..6].copy_from_slice(&f[66 + j * 3..66 + j * 3 + 3]);
                if j > 0 {
                    row[6..12].copy_from_slice(&f[132 + (j - 1) * 6..132 + j * 6]);
                }
            }
            out
        })
        .collect()
}

/// 12-per-joint VQ layout -> 262-d features; contacts are recomputed from the velocity and
/// height columns with InterGen's rule, so the round trip of encoded data is exact.
pub fn from_joint_layout(layout: &[JointFeatures]) -> Vec<Feature262> {
    layout
        .iter()
        .map(|jf| {
            let mut f = [0.0f32; FEATURE_DIM];
            for (j, row) in jf.iter().enumerate() {
                f[j * 3..j * 3 + 3].copy_from_slice(&row[0..3]);
                f[66 + j * 3..66 + j * 3 + 3].copy_from_slice(&row[3..6]);
                if j > 0 {
                    f[132 + (j - 1) * 6..132 + j * 6].copy_from_slice(&row[6..12]);
                }
            }
            let contact = |joint: usize, h: f32| -> f32 {
                let v = Vec3::from_slice(&jf[joint][3..6]);
                f32::from(v.length_squared() < CONTACT_VELOCITY_SQ && jf[joint][1] < h)
            };
            f[258] = contact(LEFT_FOOT_JOINTS[0], CONTACT_HEIGHT_M[0]);
            f[259] = contact(LEFT_FOOT_JOINTS[1], CONTACT_HEIGHT_M[1]);
            f[260] = contact(RIGHT_FOOT_JOINTS[0], CONTACT_HEIGHT_M[0]);
            f[261] = contact(RIGHT_FOOT_JOINTS[1], CONTACT_HEIGHT_M[1]);
            f
        })
        .collect()
}

/// Mirror 262-d features in place of mirroring the motion (x -> -x, left/right swapped,
/// contacts swapped); equal to encoding the mirrored motion when frame 0 faces +z.
pub fn mirror_features(features: &[Feature262]) -> Vec<Feature262> {
    features
        .iter()
        .map(|f| {
            let mut o = [0.0f32; FEATURE_DIM];
            for j in 0..NUM_JOINTS {
                let m = skeleton::MIRROR[j];
                for base in [0usize, 66] {
                    o[base + j * 3] = -f[base + m * 3];
                    o[base + j * 3 + 1] = f[base + m * 3 + 1];
                    o[base + j * 3 + 2] = f[base + m * 3 + 2];
                }
                if j > 0 {
                    let mut r6: Rot6 = [0.0; 6];
                    r6.copy_from_slice(&f[132 + (m - 1) * 6..132 + m * 6]);
                    o[132 + (j - 1) * 6..132 + j * 6].copy_from_slice(&rotation::mirror_rot6(&r6));
                }
            }
            o[258] = f[260];
            o[259] = f[261];
            o[260] = f[258];
            o[261] = f[259];
            o
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::testing::random_motion;
    use proptest::prelude::*;

    fn max_err(a: &[[Vec3; NUM_JOINTS]], b: &[[Vec3; NUM_JOINTS]]) -> f32 {
        a.iter()
            .zip(b)
            .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (*p - *q).length()))
            .fold(0.0, f32::max)
    }

    proptest! {
        #[test]
        fn encode_decode_round_trip_positions(seed in 0u64..100_000, len in 2usize..40) {
            let m = random_motion(seed, len);
            let (f, c) = encode_person(&m).unwrap();
            prop_assert_eq!(f.len(), len - 1);
            let back = decode_positions(&f, &c).unwrap();
            prop_assert_eq!(back.len(), len);
            let err = max_err(&back, &m.positions());
            prop_assert!(err < 1e-5, "max error {err} m");
        }

        #[test]
        fn canonical_frame_faces_z_on_floor_at_origin(seed in 0u64..100_000) {
            let m = random_motion(seed, 8);
            let (f, _) = encode_person(&m).unwrap();
            let p = canonical_positions(&f).unwrap();
            let floor = p.iter().flat_map(|q| q.iter().map(|v| v.y)).fold(f32::INFINITY, f32::min);
            prop_assert!(floor.abs() < 1e-5);
            prop_assert!(p[0][0].x.abs() < 1e-5 && p[0][0].z.abs() < 1e-5);
            let fwd = Vec3::Y.cross(p[0][2] - p[0][1]).normalize();
            prop_assert!((fwd - Vec3::Z).length() < 1e-4, "forward {fwd:?}");
        }

        #[test]
        fn joint_layout_round_trip_is_exact(seed in 0u64..100_000) {
            let (f, _) = encode_person(&random_motion(seed, 12)).unwrap();
            let back = from_joint_layout(&to_joint_layout(&f));
            prop_assert_eq!(back, f);
        }

        #[test]
        fn decoded_motion_keeps_local_rotations(seed in 0u64..100_000) {
            let m = random_motion(seed, 6);
            let (f, c) = encode_person(&m).unwrap();
            let d = decode_motion(&f, &c, 30.0).unwrap();
            for (a, b) in m.frames().iter().zip(d.frames()).take(5) {
                for j in 1..NUM_JOINTS {
                    prop_assert!(a.rotations[j].dot(b.rotations[j]).abs() > 1.0 - 1e-5);
                }
            }
        }

        #[test]
        fn person2_is_expressed_in_person1_frame(s1 in 0u64..10_000, s2 in 0u64..10_000) {
            let a = random_motion(s1, 10);
            let b = random_motion(s2 + 20_000, 10);
            let clip = InteractionClip::new("t", [a.clone(), b.clone()], vec![]).unwrap();
            let pf = encode_pair(&clip).unwrap();
            // Relative geometry survives: distance between the pelvises at every frame.
            let p1 = canonical_positions(&pf.person1).unwrap();
            let p2 = canonical_positions(&pf.person2).unwrap();
            for t in 0..10 {
                let world = a.frames()[t].positions[0] - b.frames()[t].positions[0];
                let canon = p1[t][0] - p2[t][0];
                // Each person keeps its own floor, so compare horizontal distances.
                let h = |v: Vec3| Vec3::new(v.x, 0.0, v.z).length();
                prop_assert!((h(world) - h(canon)).abs() < 1e-4);
            }
            let back = decode_positions(&pf.person2, &pf.frame2).unwrap();
            prop_assert!(max_err(&back, &b.positions()) < 1e-5);
        }
    }

    #[test]
    fn facing_minus_z_is_handled_exactly() {
        // Rotate a motion so that its frame-0 forward is exactly -z.
        let m = random_motion(3, 5);
        let c = Canonicalisation::of_person(&m);
        let facing_z = c.apply_motion(&m);
        let turned = facing_z.transformed(Quat::from_rotation_y(std::f32::consts::PI), Vec3::ZERO);
        let (f, c2) = encode_person(&turned).unwrap();
        assert!(f.iter().all(|r| r.iter().all(|v| v.is_finite())));
        assert!((c2.yaw_rad.abs() - std::f32::consts::PI).abs() < 1e-4);
        let p = canonical_positions(&f).unwrap();
        let fwd = Vec3::Y.cross(p[0][2] - p[0][1]).normalize();
        assert!((fwd - Vec3::Z).length() < 1e-4);
    }

    #[test]
    fn contacts_follow_intergen_thresholds() {
        // A still motion on the floor: every foot joint low enough is in contact.
        let m = random_motion(5, 2);
        let still = Motion::new(30.0, vec![m.frames()[0]; 4]).unwrap();
        let (f, _) = encode_person(&still).unwrap();
        let p = canonical_positions(&f).unwrap();
        for (col, (joint, h)) in [
            (258, (7, 0.12)),
            (259, (10, 0.05)),
            (260, (8, 0.12)),
            (261, (11, 0.05)),
        ] {
            let expect = f32::from(p[0][joint].y < h);
            assert_eq!(f[0][col], expect, "column {col}");
        }
        // A foot moving faster than sqrt(0.001) m/frame is not in contact.
        let mut frames = vec![still.frames()[0]; 3];
        frames[1].positions[10] += Vec3::new(0.04, 0.0, 0.0);
        let (f, _) = encode_person(&Motion::new(30.0, frames).unwrap()).unwrap();
        assert_eq!(f[0][259], 0.0);
    }

    #[test]
    fn mirrored_features_equal_features_of_mirrored_motion() {
        let m = random_motion(11, 6);
        let c = Canonicalisation::of_person(&m);
        let canon = c.apply_motion(&m);
        let (f, _) = encode_person(&canon).unwrap();
        let (fm, _) = encode_person(&canon.mirrored()).unwrap();
        let mirrored = mirror_features(&f);
        for (a, b) in fm.iter().zip(&mirrored) {
            for k in 0..FEATURE_DIM {
                assert!(
                    (a[k] - b[k]).abs() < 1e-4,
                    "column {k}: {} vs {}",
                    a[k],
                    b[k]
                );
            }
        }
    }

    #[test]
    fn short_or_bad_input_is_an_error() {
        let m = random_motion(1, 1);
        assert!(matches!(
            encode_person(&m),
            Err(MotionError::WrongLength { .. })
        ));
        let (mut f, c) = encode_person(&random_motion(1, 3)).unwrap();
        f[1][70] = f32::INFINITY;
        assert!(matches!(
            decode_positions(&f, &c),
            Err(MotionError::BadFeature { frame: 1, .. })
        ));
        assert!(matches!(
            decode_positions(&[], &c),
            Err(MotionError::ZeroLength)
        ));
    }
}
