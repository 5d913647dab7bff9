//! Motion types: [`Frame`], [`Motion`] (one person) and [`InteractionClip`] (two persons).
//!
//! World frame of a [`Motion`]: **Y up**, metres, radians (the model's convention; Z-up sources
//! are converted at load by [`crate::frames`]). Rotations follow the SMPL convention on the
//! T-pose rest of [`crate::skeleton`]: `rotations[0]` is the root (pelvis) orientation in the
//! world, `rotations[j]` for `j > 0` is joint `j`'s rotation relative to its parent; a joint's
//! rotation turns the bones to its children.

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::error::MotionError;
use crate::rotation::rotation_between;
use crate::skeleton::{self, JOINT_NAMES, NUM_JOINTS, PARENTS};

/// One frame of one person.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// World joint positions (m).
    pub positions: [Vec3; NUM_JOINTS],
    /// `[0]`: root orientation in the world; `[j]`: local rotation of joint `j` to its parent.
    pub rotations: [Quat; NUM_JOINTS],
}

/// One person's motion: a frame rate and at least one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    fps: f32,
    frames: Vec<Frame>,
}

/// A two-person interaction with its captions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InteractionClip {
    /// Clip identifier (the file stem in the InterHuman layout).
    pub id: String,
    /// The two persons; same fps and frame count.
    pub persons: [Motion; 2],
    /// Caption lines (InterHuman keeps about three per clip).
    pub captions: Vec<String>,
}

/// Summary of bone lengths over a motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoneLengthStats {
    /// Mean length of each bone (joint to parent), 0 for the root.
    pub mean_m: [f32; NUM_JOINTS],
    /// Largest deviation from the mean of any bone in any frame.
    pub max_deviation_m: f32,
}

impl Frame {
    /// Positions by forward kinematics from a root position, rotations and rest offsets.
    pub fn from_rotations(
        root: Vec3,
        rotations: [Quat; NUM_JOINTS],
        offsets: &[Vec3; NUM_JOINTS],
    ) -> Self {
        Self {
            positions: forward_kinematics(root, &rotations, offsets),
            rotations,
        }
    }

    /// World (global) rotation of every joint.
    pub fn global_rotations(&self) -> [Quat; NUM_JOINTS] {
        global_rotations(&self.rotations)
    }

    fn check_finite(&self, frame: usize) -> Result<(), MotionError> {
        for j in 0..NUM_JOINTS {
            if !self.positions[j].is_finite() {
                return Err(MotionError::NonFinite {
                    what: "position",
                    frame,
                    joint: JOINT_NAMES[j],
                });
            }
            if !self.rotations[j].is_finite() {
                return Err(MotionError::NonFinite {
                    what: "rotation",
                    frame,
                    joint: JOINT_NAMES[j],
                });
            }
        }
        Ok(())
    }
}

/// Global rotations from root orientation + local rotations.
pub fn global_rotations(local: &[Quat; NUM_JOINTS]) -> [Quat; NUM_JOINTS] {
    let mut g = [Quat::IDENTITY; NUM_JOINTS];
    g[0] = local[0];
    for j in 1..NUM_JOINTS {
        let p = PARENTS[j].unwrap_or(0);
        g[j] = g[p] * local[j];
    }
    g
}

/// Forward kinematics: joint positions from root position, rotations and rest offsets.
pub fn forward_kinematics(
    root: Vec3,
    local: &[Quat; NUM_JOINTS],
    offsets: &[Vec3; NUM_JOINTS],
) -> [Vec3; NUM_JOINTS] {
    let g = global_rotations(local);
    let mut p = [Vec3::ZERO; NUM_JOINTS];
    p[0] = root;
    for j in 1..NUM_JOINTS {
        let par = PARENTS[j].unwrap_or(0);
        p[j] = p[par] + g[par] * offsets[j];
    }
    p
}

/// Fit SMPL-convention rotations to joint positions.
///
/// Joints with one child get the shortest-arc swing relative to their parent (no twist: joint
/// positions cannot tell it); the pelvis and spine3, which have three children, get the frame
/// spanned by their primary child (spine1, neck) and the line across their side children (hips,
/// collars). Leaf joints keep their parent's orientation. With `offsets` equal to the motion's
/// rest shape, forward kinematics of the result reproduces every position whose bone was
/// aligned exactly (all of them for a rigid body of that shape).
pub fn fit_rotations(
    positions: &[Vec3; NUM_JOINTS],
    offsets: &[Vec3; NUM_JOINTS],
) -> [Quat; NUM_JOINTS] {
    let mut global = [Quat::IDENTITY; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        let parent_g = PARENTS[j].map_or(Quat::IDENTITY, |p| global[p]);
        global[j] = match j {
            0 => triad(positions, offsets, 0, 3, (2, 1)),
            9 => triad(positions, offsets, 9, 12, (14, 13)),
            _ => match skeleton::children(j).next() {
                Some(c) => {
                    let rest = parent_g * offsets[c];
                    let actual = positions[c] - positions[j];
                    (rotation_between(rest, actual) * parent_g).normalize()
                }
                None => parent_g,
            },
        };
    }
    let mut local = [Quat::IDENTITY; NUM_JOINTS];
    local[0] = global[0];
    for j in 1..NUM_JOINTS {
        let p = PARENTS[j].unwrap_or(0);
        local[j] = (global[p].inverse() * global[j]).normalize();
    }
    local
}

/// Orientation aligning the rest frame {primary child, side line} with the observed one.
fn triad(
    pos: &[Vec3; NUM_JOINTS],
    off: &[Vec3; NUM_JOINTS],
    j: usize,
    primary: usize,
    side: (usize, usize),
) -> Quat {
    let frame = |u1: Vec3, u2: Vec3| -> Option<glam::Mat3> {
        let e1 = u1.try_normalize()?;
        let e2 = (u2 - e1 * e1.dot(u2)).try_normalize()?;
        Some(glam::Mat3::from_cols(e1, e2, e1.cross(e2)))
    };
    let rest = frame(off[primary], off[side.0] - off[side.1]);
    let actual = frame(pos[primary] - pos[j], pos[side.0] - pos[side.1]);
    match (rest, actual) {
        (Some(r), Some(a)) => Quat::from_mat3(&(a * r.transpose())).normalize(),
        _ => Quat::IDENTITY,
    }
}

impl Motion {
    /// A motion from frames; checks fps, length and that every value is finite.
    pub fn new(fps: f32, frames: Vec<Frame>) -> Result<Self, MotionError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(MotionError::BadFps { fps });
        }
        if frames.is_empty() {
            return Err(MotionError::ZeroLength);
        }
        for (i, f) in frames.iter().enumerate() {
            f.check_finite(i)?;
        }
        Ok(Self { fps, frames })
    }

    /// A motion from joint positions alone; rotations are fitted ([`fit_rotations`]) on the
    /// T-pose with this motion's own mean bone lengths.
    pub fn from_positions(
        fps: f32,
        positions: Vec<[Vec3; NUM_JOINTS]>,
    ) -> Result<Self, MotionError> {
        for (frame, p) in positions.iter().enumerate() {
            if let Some(j) = p.iter().position(|v| !v.is_finite()) {
                return Err(MotionError::NonFinite {
                    what: "position",
                    frame,
                    joint: JOINT_NAMES[j],
                });
            }
        }
        let lengths = mean_bone_lengths(&positions);
        let offsets = skeleton::rest_offsets_with_lengths(&lengths);
        let frames = positions
            .into_iter()
            .map(|p| Frame {
                rotations: fit_rotations(&p, &offsets),
                positions: p,
            })
            .collect();
        Self::new(fps, frames)
    }

    pub fn fps(&self) -> f32 {
        self.fps
    }
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }
    /// Mutable access for in-place transforms; callers keep values finite.
    pub fn frames_mut(&mut self) -> &mut [Frame] {
        &mut self.frames
    }
    pub fn into_frames(self) -> Vec<Frame> {
        self.frames
    }
    /// Number of frames (at least 1).
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    /// Always false: a motion has at least one frame.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
    /// Duration in seconds, `frames / fps`.
    pub fn duration_s(&self) -> f32 {
        self.frames.len() as f32 / self.fps
    }
    /// Joint positions of every frame.
    pub fn positions(&self) -> Vec<[Vec3; NUM_JOINTS]> {
        self.frames.iter().map(|f| f.positions).collect()
    }

    /// Frames `start..end` as a new motion.
    pub fn slice(&self, start: usize, end: usize) -> Result<Self, MotionError> {
        let end = end.min(self.frames.len());
        Self::new(
            self.fps,
            self.frames.get(start..end).unwrap_or(&[]).to_vec(),
        )
    }

    /// Mean and worst deviation of every bone length.
    pub fn bone_length_stats(&self) -> BoneLengthStats {
        let pos = self.positions();
        let mean = mean_bone_lengths(&pos);
        let mut dev = 0.0f32;
        for p in &pos {
            for j in 1..NUM_JOINTS {
                let l = (p[j] - p[PARENTS[j].unwrap_or(0)]).length();
                dev = dev.max((l - mean[j]).abs());
            }
        }
        BoneLengthStats {
            mean_m: mean,
            max_deviation_m: dev,
        }
    }

    /// Lowest joint height over the clip (m).
    pub fn floor_height(&self) -> f32 {
        self.frames
            .iter()
            .flat_map(|f| f.positions.iter().map(|p| p.y))
            .fold(f32::INFINITY, f32::min)
    }

    /// Apply a rigid transform `p -> rot * p + trans` (about the world origin) to every frame.
    pub fn transformed(&self, rot: Quat, trans: Vec3) -> Self {
        let mut out = self.clone();
        for f in &mut out.frames {
            for p in &mut f.positions {
                *p = rot * *p + trans;
            }
            f.rotations[0] = (rot * f.rotations[0]).normalize();
        }
        out
    }

    /// Left/right mirror: x -> -x in the world, left and right joints swapped.
    pub fn mirrored(&self) -> Self {
        let mut out = self.clone();
        for f in &mut out.frames {
            let src = *f;
            for j in 0..NUM_JOINTS {
                let m = skeleton::MIRROR[j];
                let p = src.positions[m];
                f.positions[j] = Vec3::new(-p.x, p.y, p.z);
                f.rotations[j] = crate::rotation::mirror_quat(src.rotations[m]);
            }
        }
        out
    }
}

/// Mean length of each bone over a sequence of poses.
pub fn mean_bone_lengths(positions: &[[Vec3; NUM_JOINTS]]) -> [f32; NUM_JOINTS] {
    let mut sum = [0.0f64; NUM_JOINTS];
    for p in positions {
        for j in 1..NUM_JOINTS {
            sum[j] += f64::from((p[j] - p[PARENTS[j].unwrap_or(0)]).length());
        }
    }
    let n = positions.len().max(1) as f64;
    let mut out = [0.0f32; NUM_JOINTS];
    for j in 1..NUM_JOINTS {
        out[j] = (sum[j] / n) as f32;
    }
    out
}

impl InteractionClip {
    /// A clip of two persons; they must share fps and frame count.
    pub fn new(
        id: impl Into<String>,
        persons: [Motion; 2],
        captions: Vec<String>,
    ) -> Result<Self, MotionError> {
        let [a, b] = &persons;
        if a.len() != b.len() {
            return Err(MotionError::FrameCountMismatch {
                person1: a.len(),
                person2: b.len(),
            });
        }
        if (a.fps - b.fps).abs() > 1e-3 {
            return Err(MotionError::FpsMismatch {
                person1: a.fps,
                person2: b.fps,
            });
        }
        Ok(Self {
            id: id.into(),
            persons,
            captions,
        })
    }

    /// Number of frames (both persons share it).
    pub fn len(&self) -> usize {
        self.persons[0].len()
    }
    /// Always false: a clip has at least one frame.
    pub fn is_empty(&self) -> bool {
        self.persons[0].is_empty()
    }
    pub fn fps(&self) -> f32 {
        self.persons[0].fps
    }

    /// Mirror both persons and the captions (left/right, clockwise/counterclockwise).
    pub fn mirrored(&self) -> Self {
        Self {
            id: self.id.clone(),
            persons: [self.persons[0].mirrored(), self.persons[1].mirrored()],
            captions: self
                .captions
                .iter()
                .map(|c| crate::text::mirror_caption(c))
                .collect(),
        }
    }

    /// The same clip with the persons' order swapped (augmentation).
    pub fn swapped(&self) -> Self {
        Self {
            id: self.id.clone(),
            persons: [self.persons[1].clone(), self.persons[0].clone()],
            captions: self.captions.clone(),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::testing::random_motion;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn fitted_rotations_reproduce_rigid_positions(seed in 0u64..10_000) {
            let m = random_motion(seed, 3);
            let fitted = Motion::from_positions(m.fps(), m.positions()).unwrap();
            let lengths = m.bone_length_stats().mean_m;
            let off = skeleton::rest_offsets_with_lengths(&lengths);
            for f in fitted.frames() {
                let fk = forward_kinematics(f.positions[0], &f.rotations, &off);
                for j in 0..NUM_JOINTS {
                    prop_assert!((fk[j] - f.positions[j]).length() < 1e-4, "joint {j}: {:?} vs {:?}", fk[j], f.positions[j]);
                }
            }
        }

        #[test]
        fn mirror_twice_is_identity(seed in 0u64..10_000) {
            let m = random_motion(seed, 4);
            let mm = m.mirrored().mirrored();
            for (a, b) in m.frames().iter().zip(mm.frames()) {
                for j in 0..NUM_JOINTS {
                    prop_assert!((a.positions[j] - b.positions[j]).length() < 1e-6);
                    prop_assert!(a.rotations[j].dot(b.rotations[j]).abs() > 1.0 - 1e-6);
                }
            }
        }

        #[test]
        fn mirrored_rotations_give_mirrored_positions(seed in 0u64..10_000) {
            // On a left/right symmetric body, FK of mirrored rotations is the mirrored pose.
            let mut lengths = skeleton::REST_BONE_LENGTHS_M;
            for j in 0..NUM_JOINTS {
                lengths[j] = 0.5 * (skeleton::REST_BONE_LENGTHS_M[j] + skeleton::REST_BONE_LENGTHS_M[skeleton::MIRROR[j]]);
            }
            let off = skeleton::rest_offsets_with_lengths(&lengths);
            let m = crate::testing::random_motion_with(&mut crate::rng::Rng::new(seed), 2, &off).mirrored();
            for f in m.frames() {
                let fk = forward_kinematics(f.positions[0], &f.rotations, &off);
                for j in 0..NUM_JOINTS {
                    prop_assert!((fk[j] - f.positions[j]).length() < 1e-5, "joint {j}");
                }
            }
        }
    }

    #[test]
    fn non_finite_values_are_rejected_with_frame_and_joint() {
        let m = random_motion(1, 5);
        let mut frames = m.frames().to_vec();
        frames[3].positions[20].y = f32::NAN;
        let err = Motion::new(30.0, frames).unwrap_err();
        assert_eq!(
            err,
            MotionError::NonFinite {
                what: "position",
                frame: 3,
                joint: "left_wrist"
            }
        );
        assert_eq!(
            Motion::new(30.0, vec![]).unwrap_err(),
            MotionError::ZeroLength
        );
        assert!(matches!(
            Motion::new(0.0, m.frames().to_vec()),
            Err(MotionError::BadFps { .. })
        ));
        assert!(matches!(
            Motion::new(f32::INFINITY, m.frames().to_vec()),
            Err(MotionError::BadFps { .. })
        ));
    }

    #[test]
    fn clip_requires_matching_persons() {
        let a = random_motion(1, 5);
        let b = random_motion(2, 6);
        assert_eq!(
            InteractionClip::new("x", [a, b], vec![]).unwrap_err(),
            MotionError::FrameCountMismatch {
                person1: 5,
                person2: 6
            }
        );
    }
}
