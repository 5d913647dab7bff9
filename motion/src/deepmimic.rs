//! DeepMimic `humanoid3d_*.txt` clips (the format pybullet ships), mapped onto SMPL-22.
//!
//! A clip is JSON `{"Loop": "wrap" | "none", "Frames": [[44 numbers], ...]}`. One frame:
//!
//! | columns | value |
//! |---|---|
//! | `[0]` | frame duration (s); the last frame's is 0 by DeepMimic's convention |
//! | `[1:4]` | root position (m, world Y up, floor at y = 0) |
//! | `[4:8]` | root orientation, quaternion `(w, x, y, z)` |
//! | `[8:12]`, `[12:16]` | chest, neck quaternions (local to the parent body) |
//! | `[16:20]`, `[20]`, `[21:25]` | right hip quaternion, right knee angle, right ankle quaternion |
//! | `[25:29]`, `[29]` | right shoulder quaternion, right elbow angle |
//! | `[30:34]`, `[34]`, `[35:39]` | left hip, left knee, left ankle |
//! | `[39:43]`, `[43]` | left shoulder, left elbow |
//!
//! Knee and elbow angles are radians about the body's local z; flexion is negative at the knee
//! and positive at the elbow (the URDF's limits are `[-pi, 0]` and `[0, pi]`). The character
//! faces +x with y up, so its **right is +z and its left is -z**. The output [`Motion`] keeps
//! that world frame (Y up, metres, the floor at y = 0): the canonicalisation of
//! [`crate::features`] turns it to face +z, no axis change is needed because both frames are
//! right-handed with y up.
//!
//! Skeleton (pybullet's `humanoid/humanoid.urdf` at scale 0.25, metres, parent body frame):
//! chest (0, 0.2362, 0) from root, neck (0, 0.2239, 0) from chest, hips (0, 0, +-0.0849) from
//! root, knee (0, -0.4215, 0), ankle (0, -0.4099, 0), shoulders (-0.0241, 0.2435, +-0.1831) from
//! chest, elbow (0, -0.2748, 0), wrist (0, -0.2589, 0).
//!
//! SMPL-22 placement. Pelvis, hips, knees, ankles, spine2 (= the chest joint), neck, shoulders,
//! elbows and wrists are DeepMimic joints. The other joints are rigid offsets in one DeepMimic
//! body's frame from a joint of that body (or of its parent body, at the joint they share), so
//! every SMPL bone has a constant length:
//!
//! | SMPL joint | body | offset (m, x fwd, y up, z right) | why |
//! |---|---|---|---|
//! | spine1 | root | (0, 0.115, 0) | splits root -> chest about as SMPL splits pelvis -> spine2 (0.13 / 0.14) |
//! | spine3 | chest | (0, 0.12, 0) | halfway up the chest, 0.12 m below the shoulders as SMPL's spine3 sits 0.1 m below its own, so the collars branch sideways |
//! | collars | chest | (-0.012, 0.19, +-0.085) | 45% of the way out to the shoulder and 5 cm below it, as SMPL's collars |
//! | head | neck | (0.045, 0.09, 0) | SMPL's head joint: 0.1 m above the neck, tilted forward (rest direction (0, 0.88, 0.47)) |
//! | feet (toes) | ankle | (0.12, -0.035, 0) | the ball of the foot: the URDF's foot box reaches 0.13 m forward and 0.05 m down, so the joint sits 1.5 cm above the sole |
//!
//! Frame rate: `1 / duration` of the first frame, snapped to the nearest whole number when within
//! 0.5% (files round durations to six decimals: 1/60 is written 0.016666). The pybullet clips run
//! at 16, 24, 30 or 60 fps; their frames share one duration except one frame of `roll` (twice as
//! long: a dropped frame), which this reader does not resample.
//!
//! Quaternions are normalised (several pybullet clips store norms up to 40% off one); a near-zero
//! one is an error. Bad input is a [`ReadErrorKind`], never a panic.

use std::path::Path;

use glam::{DQuat, DVec3, Vec3};

use crate::error::{ReadError, ReadErrorKind, read_io};
use crate::motion::Motion;
use crate::skeleton::{Joint, NUM_JOINTS};

/// The 15 humanoid clips in pybullet 3.2.7's `pybullet_data/data/motions/` (what
/// `scripts/fetch-mocap.sh` extracts).
pub const DEEPMIMIC_CLIPS: [&str; 15] = [
    "humanoid3d_backflip.txt",
    "humanoid3d_cartwheel.txt",
    "humanoid3d_crawl.txt",
    "humanoid3d_dance_a.txt",
    "humanoid3d_dance_b.txt",
    "humanoid3d_getup_facedown.txt",
    "humanoid3d_getup_faceup.txt",
    "humanoid3d_jump.txt",
    "humanoid3d_kick.txt",
    "humanoid3d_punch.txt",
    "humanoid3d_roll.txt",
    "humanoid3d_run.txt",
    "humanoid3d_spin.txt",
    "humanoid3d_spinkick.txt",
    "humanoid3d_walk.txt",
];

/// Numbers in one frame of a humanoid clip.
pub const DEEPMIMIC_FRAME_VALUES: usize = 44;

// DeepMimic humanoid offsets (m), each in its parent body's frame.
const CHEST: DVec3 = DVec3::new(0.0, 0.2362, 0.0);
const NECK: DVec3 = DVec3::new(0.0, 0.2239, 0.0);
const RIGHT_HIP: DVec3 = DVec3::new(0.0, 0.0, 0.0849);
const KNEE: DVec3 = DVec3::new(0.0, -0.4215, 0.0);
const ANKLE: DVec3 = DVec3::new(0.0, -0.4099, 0.0);
const RIGHT_SHOULDER: DVec3 = DVec3::new(-0.0241, 0.2435, 0.1831);
const ELBOW: DVec3 = DVec3::new(0.0, -0.2748, 0.0);
const WRIST: DVec3 = DVec3::new(0.0, -0.2589, 0.0);

// Synthesised SMPL joints (m), see the table in the module doc. Right side; left has z negated.
const SPINE1_IN_ROOT: DVec3 = DVec3::new(0.0, 0.115, 0.0);
const SPINE3_IN_CHEST: DVec3 = DVec3::new(0.0, 0.12, 0.0);
const RIGHT_COLLAR_IN_CHEST: DVec3 = DVec3::new(-0.012, 0.19, 0.085);
const HEAD_IN_NECK: DVec3 = DVec3::new(0.045, 0.09, 0.0);
const TOE_IN_ANKLE: DVec3 = DVec3::new(0.12, -0.035, 0.0);

/// Roots farther than this from the origin are corrupt data, and f32 positions there could no
/// longer hold bone lengths to 0.1 mm.
const MAX_ROOT_DISTANCE_M: f64 = 1.0e4;
/// Quaternions shorter than this carry no orientation.
const MIN_QUAT_NORM: f64 = 1.0e-3;

/// One frame's joint values, quaternions normalised.
#[derive(Debug, Clone, Copy)]
struct Pose {
    root_position: DVec3,
    root: DQuat,
    chest: DQuat,
    neck: DQuat,
    legs: [Limb; 2],
    arms: [Limb; 2],
}

/// A ball joint, a hinge about local z, and (legs only) a ball joint below the hinge.
#[derive(Debug, Clone, Copy)]
struct Limb {
    upper: DQuat,
    hinge_rad: f64,
    lower: DQuat,
}

/// Side of the body: DeepMimic stores right first; `sign` is the side's z in the body frame.
#[derive(Debug, Clone, Copy)]
enum Side {
    Right,
    Left,
}

impl Side {
    fn sign(self) -> f64 {
        match self {
            Side::Right => 1.0,
            Side::Left => -1.0,
        }
    }
}

fn mirror_z(v: DVec3, side: Side) -> DVec3 {
    DVec3::new(v.x, v.y, v.z * side.sign())
}

/// Where `scripts/fetch-mocap.sh` puts the real DeepMimic clips: `$SYMOFLOW_DEEPMIMIC_DIR`,
/// else `${SYMOFLOW_CACHE:-$HOME/.cache/symoflow}/deepmimic`.
pub fn default_clip_dir() -> std::path::PathBuf {
    use std::path::PathBuf;
    if let Some(d) = std::env::var_os("SYMOFLOW_DEEPMIMIC_DIR") {
        return PathBuf::from(d);
    }
    let cache = std::env::var_os("SYMOFLOW_CACHE").map_or_else(
        || PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/symoflow"),
        PathBuf::from,
    );
    cache.join("deepmimic")
}

/// Read a DeepMimic humanoid clip from a file.
pub fn read_deepmimic_file(path: &Path) -> Result<Motion, ReadError> {
    let text = read_io(path, std::fs::read_to_string(path))?;
    parse_deepmimic(&text).map_err(|kind| ReadError::new(path, kind))
}

/// Parse the text of a DeepMimic humanoid clip into an SMPL-22 [`Motion`].
pub fn parse_deepmimic(text: &str) -> Result<Motion, ReadErrorKind> {
    #[derive(serde::Deserialize)]
    struct ClipFile {
        #[serde(rename = "Frames")]
        frames: Vec<Vec<serde_json::Value>>,
    }
    let clip: ClipFile = serde_json::from_str(text).map_err(json_error)?;
    let n = clip.frames.len();
    if n == 0 {
        return Err(ReadErrorKind::ZeroLength);
    }
    let mut positions = Vec::with_capacity(n);
    let mut first_duration_s = 0.0f64;
    for (i, raw) in clip.frames.iter().enumerate() {
        let values = frame_values(i, raw)?;
        let duration_s = values[0];
        // DeepMimic leaves the last frame's duration at 0: nothing follows it.
        let is_last_of_many = n > 1 && i == n - 1;
        if duration_s < 0.0 || (duration_s == 0.0 && !is_last_of_many) {
            return Err(ReadErrorKind::Invalid(format!(
                "frame {i}: frame duration {duration_s} s is not positive"
            )));
        }
        if i == 0 {
            first_duration_s = duration_s;
        }
        positions.push(smpl_positions(&pose(i, &values)?));
    }
    Motion::from_positions(fps_of(first_duration_s), positions).map_err(ReadErrorKind::Motion)
}

/// serde_json's message already ends with the position; keep the column, move the line.
fn json_error(e: serde_json::Error) -> ReadErrorKind {
    let full = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let message = match full.strip_suffix(&suffix) {
        Some(m) => format!("{m} (column {})", e.column()),
        None => full,
    };
    ReadErrorKind::Parse {
        line: e.line(),
        message,
    }
}

/// The 44 numbers of frame `i`, each finite as an f32.
fn frame_values(
    i: usize,
    raw: &[serde_json::Value],
) -> Result<[f64; DEEPMIMIC_FRAME_VALUES], ReadErrorKind> {
    if raw.len() != DEEPMIMIC_FRAME_VALUES {
        return Err(ReadErrorKind::WrongShape {
            expected: format!("{DEEPMIMIC_FRAME_VALUES} values in frame {i}"),
            found: vec![raw.len()],
        });
    }
    let mut out = [0.0f64; DEEPMIMIC_FRAME_VALUES];
    for (column, v) in raw.iter().enumerate() {
        let x = v.as_f64().ok_or_else(|| {
            ReadErrorKind::Invalid(format!(
                "frame {i}, column {column}: expected a number, found {}",
                json_kind(v)
            ))
        })?;
        if !(x.is_finite() && x.abs() <= f64::from(f32::MAX)) {
            return Err(ReadErrorKind::NonFinite { frame: i, column });
        }
        out[column] = x;
    }
    Ok(out)
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// Frames per second from a frame duration, snapped to a whole rate when the file rounded it.
fn fps_of(duration_s: f64) -> f32 {
    let fps = 1.0 / duration_s;
    let whole = fps.round();
    if whole >= 1.0 && (fps - whole).abs() <= 0.005 * whole {
        whole as f32
    } else {
        fps as f32
    }
}

fn pose(i: usize, v: &[f64; DEEPMIMIC_FRAME_VALUES]) -> Result<Pose, ReadErrorKind> {
    let quat = |start: usize, joint: &str| -> Result<DQuat, ReadErrorKind> {
        // Stored (w, x, y, z).
        let q = DQuat::from_xyzw(v[start + 1], v[start + 2], v[start + 3], v[start]);
        let norm = q.length();
        if norm < MIN_QUAT_NORM {
            return Err(ReadErrorKind::Invalid(format!(
                "frame {i}: the {joint} quaternion (columns {start}..{}) is zero (norm {norm:e})",
                start + 4
            )));
        }
        Ok(q / norm)
    };
    let root_position = DVec3::new(v[1], v[2], v[3]);
    if root_position.length() > MAX_ROOT_DISTANCE_M {
        return Err(ReadErrorKind::Invalid(format!(
            "frame {i}: root position {root_position:?} m is more than {MAX_ROOT_DISTANCE_M} m \
             from the origin"
        )));
    }
    Ok(Pose {
        root_position,
        root: quat(4, "root")?,
        chest: quat(8, "chest")?,
        neck: quat(12, "neck")?,
        legs: [
            Limb {
                upper: quat(16, "right_hip")?,
                hinge_rad: v[20],
                lower: quat(21, "right_ankle")?,
            },
            Limb {
                upper: quat(30, "left_hip")?,
                hinge_rad: v[34],
                lower: quat(35, "left_ankle")?,
            },
        ],
        arms: [
            Limb {
                upper: quat(25, "right_shoulder")?,
                hinge_rad: v[29],
                lower: DQuat::IDENTITY,
            },
            Limb {
                upper: quat(39, "left_shoulder")?,
                hinge_rad: v[43],
                lower: DQuat::IDENTITY,
            },
        ],
    })
}

/// Forward kinematics of the DeepMimic humanoid, then the SMPL-22 placement of the module doc.
fn smpl_positions(pose: &Pose) -> [Vec3; NUM_JOINTS] {
    let mut p = [DVec3::ZERO; NUM_JOINTS];
    let set = |p: &mut [DVec3; NUM_JOINTS], j: Joint, v: DVec3| p[j.index()] = v;

    let root_r = pose.root;
    let root_p = pose.root_position;
    let chest_r = root_r * pose.chest;
    let chest_p = root_p + root_r * CHEST;
    let neck_r = chest_r * pose.neck;
    let neck_p = chest_p + chest_r * NECK;

    set(&mut p, Joint::Pelvis, root_p);
    set(&mut p, Joint::Spine1, root_p + root_r * SPINE1_IN_ROOT);
    set(&mut p, Joint::Spine2, chest_p);
    set(&mut p, Joint::Spine3, chest_p + chest_r * SPINE3_IN_CHEST);
    set(&mut p, Joint::Neck, neck_p);
    set(&mut p, Joint::Head, neck_p + neck_r * HEAD_IN_NECK);

    for (k, side) in [Side::Right, Side::Left].into_iter().enumerate() {
        let (hip, knee, ankle, foot, collar, shoulder, elbow, wrist) = match side {
            Side::Right => (
                Joint::RightHip,
                Joint::RightKnee,
                Joint::RightAnkle,
                Joint::RightFoot,
                Joint::RightCollar,
                Joint::RightShoulder,
                Joint::RightElbow,
                Joint::RightWrist,
            ),
            Side::Left => (
                Joint::LeftHip,
                Joint::LeftKnee,
                Joint::LeftAnkle,
                Joint::LeftFoot,
                Joint::LeftCollar,
                Joint::LeftShoulder,
                Joint::LeftElbow,
                Joint::LeftWrist,
            ),
        };
        let leg = pose.legs[k];
        let hip_p = root_p + root_r * mirror_z(RIGHT_HIP, side);
        let hip_r = root_r * leg.upper;
        let knee_p = hip_p + hip_r * KNEE;
        let knee_r = hip_r * DQuat::from_rotation_z(leg.hinge_rad);
        let ankle_p = knee_p + knee_r * ANKLE;
        let ankle_r = knee_r * leg.lower;
        set(&mut p, hip, hip_p);
        set(&mut p, knee, knee_p);
        set(&mut p, ankle, ankle_p);
        set(&mut p, foot, ankle_p + ankle_r * TOE_IN_ANKLE);

        let arm = pose.arms[k];
        let shoulder_p = chest_p + chest_r * mirror_z(RIGHT_SHOULDER, side);
        let shoulder_r = chest_r * arm.upper;
        let elbow_p = shoulder_p + shoulder_r * ELBOW;
        let elbow_r = shoulder_r * DQuat::from_rotation_z(arm.hinge_rad);
        set(
            &mut p,
            collar,
            chest_p + chest_r * mirror_z(RIGHT_COLLAR_IN_CHEST, side),
        );
        set(&mut p, shoulder, shoulder_p);
        set(&mut p, elbow, elbow_p);
        set(&mut p, wrist, elbow_p + elbow_r * WRIST);
    }
    p.map(|v| v.as_vec3())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::features::Canonicalisation;
    use crate::skeleton::{JOINT_NAMES, MIRROR, PARENTS};

    const REST: &str = include_str!("../tests/data/deepmimic/rest.txt");
    const KNEE_BENT: &str = include_str!("../tests/data/deepmimic/right_knee_90.txt");
    const STEP: &str = include_str!("../tests/data/deepmimic/step.txt");

    fn fixture(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/deepmimic")
            .join(name)
    }

    fn close(a: Vec3, b: Vec3) -> bool {
        (a - b).length() < 1e-5
    }

    /// A 44-value frame: identity everywhere, root at 0.9 m.
    fn rest_frame(duration: f64) -> Vec<f64> {
        let mut v = vec![0.0; DEEPMIMIC_FRAME_VALUES];
        v[0] = duration;
        v[2] = 0.9;
        for start in [4, 8, 12, 16, 21, 25, 30, 35, 39] {
            v[start] = 1.0;
        }
        v
    }

    fn clip(frames: &[Vec<f64>]) -> String {
        serde_json::json!({"Loop": "wrap", "Frames": frames}).to_string()
    }

    #[test]
    fn rest_frame_places_smpl_joints_on_the_characters_sides() {
        let m = parse_deepmimic(REST).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(m.fps(), 30.0);
        let p = m.frames()[0].positions;
        let at = |j: Joint| p[j.index()];
        let root = Vec3::new(0.0, 0.9, 0.0);
        assert!(close(at(Joint::Pelvis), root));
        // The character's left is -z, its right +z.
        assert!(close(
            at(Joint::LeftHip),
            root + Vec3::new(0.0, 0.0, -0.0849)
        ));
        assert!(close(
            at(Joint::RightHip),
            root + Vec3::new(0.0, 0.0, 0.0849)
        ));
        assert!(close(
            at(Joint::LeftKnee),
            root + Vec3::new(0.0, -0.4215, -0.0849)
        ));
        assert!(close(
            at(Joint::LeftAnkle),
            root + Vec3::new(0.0, -0.8314, -0.0849)
        ));
        assert!(close(
            at(Joint::LeftFoot),
            root + Vec3::new(0.12, -0.8664, -0.0849)
        ));
        let chest = root + Vec3::new(0.0, 0.2362, 0.0);
        assert!(close(at(Joint::Spine1), root + Vec3::new(0.0, 0.115, 0.0)));
        assert!(close(at(Joint::Spine2), chest));
        assert!(close(at(Joint::Spine3), chest + Vec3::new(0.0, 0.12, 0.0)));
        assert!(close(at(Joint::Neck), chest + Vec3::new(0.0, 0.2239, 0.0)));
        assert!(close(
            at(Joint::Head),
            chest + Vec3::new(0.045, 0.3139, 0.0)
        ));
        let l_shoulder = chest + Vec3::new(-0.0241, 0.2435, -0.1831);
        assert!(close(at(Joint::LeftShoulder), l_shoulder));
        assert!(close(
            at(Joint::RightShoulder),
            l_shoulder * Vec3::new(1.0, 1.0, -1.0)
        ));
        assert!(close(
            at(Joint::LeftCollar),
            chest + Vec3::new(-0.012, 0.19, -0.085)
        ));
        assert!(close(
            at(Joint::LeftElbow),
            l_shoulder - Vec3::new(0.0, 0.2748, 0.0)
        ));
        assert!(close(
            at(Joint::LeftWrist),
            l_shoulder - Vec3::new(0.0, 0.5337, 0.0)
        ));
        // Standing on the floor: toes 1.5 cm up, pelvis at a human height above them.
        assert!((at(Joint::LeftFoot).y - 0.0336).abs() < 1e-5);

        // In the canonical frame (+x = body's left, +z forward) every left joint is at +x, every
        // right one at -x, and the toes and the face point forward.
        let c = Canonicalisation::of_person(&m);
        let q = c.apply_motion(&m).frames()[0].positions;
        for j in 0..NUM_JOINTS {
            let name = JOINT_NAMES[j];
            if name.starts_with("left_") {
                assert!(q[j].x > 0.05, "{name} at {:?}", q[j]);
                assert!((q[j] - q[MIRROR[j]] * Vec3::new(-1.0, 1.0, 1.0)).length() < 1e-5);
            } else if !name.starts_with("right_") {
                assert!(q[j].x.abs() < 1e-5, "{name} at {:?}", q[j]);
            }
        }
        assert!(q[Joint::LeftFoot.index()].z - q[Joint::LeftAnkle.index()].z > 0.1);
        assert!(q[Joint::Head.index()].z - q[Joint::Neck.index()].z > 0.04);
    }

    #[test]
    fn negative_knee_angle_bends_the_shin_backwards() {
        let m = parse_deepmimic(KNEE_BENT).unwrap();
        let p = m.frames()[0].positions;
        let (knee, ankle) = (p[Joint::RightKnee.index()], p[Joint::RightAnkle.index()]);
        // 90 degrees of flexion (-pi/2): the shin is horizontal and points back (-x, the
        // character faces +x), at knee height.
        assert!(
            close(ankle, knee + Vec3::new(-0.4099, 0.0, 0.0)),
            "{knee:?} {ankle:?}"
        );
        // The foot hangs from the ankle: toes point down, not forward.
        let toe = p[Joint::RightFoot.index()];
        assert!(close(toe, ankle + Vec3::new(-0.035, -0.12, 0.0)), "{toe:?}");
        // The other leg is straight.
        let (lk, la) = (p[Joint::LeftKnee.index()], p[Joint::LeftAnkle.index()]);
        assert!(close(la, lk + Vec3::new(0.0, -0.4099, 0.0)));
    }

    #[test]
    fn positive_elbow_angle_brings_the_forearm_forward() {
        let mut f = rest_frame(0.02);
        f[43] = std::f64::consts::FRAC_PI_2;
        let m = parse_deepmimic(&clip(&[f])).unwrap();
        assert_eq!(m.fps(), 50.0);
        let p = m.frames()[0].positions;
        let (e, w) = (p[Joint::LeftElbow.index()], p[Joint::LeftWrist.index()]);
        assert!(close(w, e + Vec3::new(0.2589, 0.0, 0.0)), "{e:?} {w:?}");
    }

    #[test]
    fn step_fixture_keeps_bone_lengths_and_root_rotation_turns_the_body() {
        let m = read_deepmimic_file(&fixture("step.txt")).unwrap();
        assert_eq!(m.len(), 3);
        assert_eq!(m.fps(), 60.0);
        assert!(m.bone_length_stats().max_deviation_m < 1e-5);
        assert_eq!(m, parse_deepmimic(STEP).unwrap());
        // Frame 2 turns the root 90 degrees about y: the character faces -z, its left is -x.
        let p = m.frames()[2].positions;
        let across = p[Joint::LeftHip.index()] - p[Joint::RightHip.index()];
        assert!(close(across, Vec3::new(-0.1698, 0.0, 0.0)), "{across:?}");
        let toe = p[Joint::LeftFoot.index()] - p[Joint::LeftAnkle.index()];
        assert!(toe.z < -0.1, "{toe:?}");
        // The fitted SMPL rotations point every bone the right way, except the pelvis -> hip and
        // spine3 -> collar bones: those hang off a three-child joint whose frame is set by the
        // spine and the left-right line, and DeepMimic's hips (level with the pelvis) and
        // collars sit at other angles than SMPL's T-pose puts them.
        let off = crate::skeleton::rest_offsets_with_lengths(&m.bone_length_stats().mean_m);
        let fixed_by_parent = [
            Joint::LeftHip,
            Joint::RightHip,
            Joint::LeftCollar,
            Joint::RightCollar,
        ];
        for f in m.frames() {
            let g = f.global_rotations();
            for j in 1..NUM_JOINTS {
                let p = PARENTS[j].unwrap();
                let fitted = (g[p] * off[j]).normalize();
                let actual = (f.positions[j] - f.positions[p]).normalize();
                let angle = fitted.angle_between(actual);
                if fixed_by_parent.iter().any(|x| x.index() == j) {
                    assert!(angle < 1.0, "{}: {angle} rad", JOINT_NAMES[j]);
                } else {
                    assert!(angle < 1e-3, "{}: {angle} rad", JOINT_NAMES[j]);
                }
            }
        }
    }

    #[test]
    fn unnormalised_quaternions_are_normalised() {
        let mut f = rest_frame(1.0 / 30.0);
        for x in &mut f[8..12] {
            *x *= 1.4;
        }
        let a = parse_deepmimic(&clip(&[rest_frame(1.0 / 30.0)])).unwrap();
        let b = parse_deepmimic(&clip(&[f])).unwrap();
        for j in 0..NUM_JOINTS {
            assert!(close(
                a.frames()[0].positions[j],
                b.frames()[0].positions[j]
            ));
        }
    }

    #[test]
    fn frame_rate_snaps_rounded_durations_only() {
        assert_eq!(fps_of(0.016666), 60.0);
        assert_eq!(fps_of(0.0625), 16.0);
        assert_eq!(fps_of(0.041667), 24.0);
        assert!((fps_of(0.0307) - 32.573).abs() < 1e-3);
    }

    #[test]
    fn not_json_or_missing_frames_is_a_parse_error_with_line() {
        for (text, line) in [
            ("", 1),
            ("{\n\"Loop\": \"wrap\",\n\"Frames\": [[1, 2,\n", 4),
            ("{\"Loop\": \"wrap\",\n \"Frame\": []\n}", 3),
            ("[1, 2, 3]", 1),
            ("{\"Frames\": [1, 2]}", 1),
        ] {
            match parse_deepmimic(text) {
                Err(ReadErrorKind::Parse { line: l, message }) => {
                    assert_eq!(l, line, "{text:?}: {message}");
                }
                other => panic!("{text:?}: {other:?}"),
            }
        }
        let err = parse_deepmimic("{\"Loop\": \"wrap\"}").unwrap_err();
        assert!(err.to_string().contains("Frames"), "{err}");
    }

    #[test]
    fn wrong_value_count_names_the_frame() {
        let mut frames = vec![rest_frame(0.03); 3];
        frames[1].pop();
        let err = parse_deepmimic(&clip(&frames)).unwrap_err();
        match &err {
            ReadErrorKind::WrongShape { expected, found } => {
                assert_eq!(expected, "44 values in frame 1");
                assert_eq!(found, &vec![43]);
            }
            other => panic!("{other:?}"),
        }
        let err = read_deepmimic_file(&fixture("bad_short_frame.txt")).unwrap_err();
        assert!(err.path.ends_with("bad_short_frame.txt"));
        assert!(
            matches!(&err.kind, ReadErrorKind::WrongShape { found, .. } if found == &vec![7]),
            "{err}"
        );
    }

    #[test]
    fn nulls_strings_and_huge_values_are_rejected() {
        let text = read_to_string(&fixture("bad_null.txt"));
        match parse_deepmimic(&text).unwrap_err() {
            ReadErrorKind::Invalid(msg) => {
                assert!(
                    msg.contains("frame 1, column 17") && msg.contains("null"),
                    "{msg}"
                );
            }
            other => panic!("{other:?}"),
        }
        let text = clip(&[rest_frame(0.03)]).replacen("0.9", "\"0.9\"", 1);
        assert!(matches!(
            parse_deepmimic(&text).unwrap_err(),
            ReadErrorKind::Invalid(msg) if msg.contains("column 2") && msg.contains("string")
        ));
        let mut f = rest_frame(0.03);
        f[6] = 1e300;
        assert!(matches!(
            parse_deepmimic(&clip(&[f])).unwrap_err(),
            ReadErrorKind::NonFinite {
                frame: 0,
                column: 6
            }
        ));
        // Beyond f64: serde_json refuses the number itself.
        let text = clip(&[rest_frame(0.03)]).replacen("0.9", "1e999", 1);
        assert!(matches!(
            parse_deepmimic(&text).unwrap_err(),
            ReadErrorKind::Parse { line: 1, .. }
        ));
        let mut f = rest_frame(0.03);
        f[1] = 3.0e4;
        assert!(matches!(
            parse_deepmimic(&clip(&[f])).unwrap_err(),
            ReadErrorKind::Invalid(msg) if msg.contains("frame 0") && msg.contains("root position")
        ));
    }

    #[test]
    fn zero_frames_is_zero_length() {
        assert!(matches!(
            parse_deepmimic("{\"Loop\": \"none\", \"Frames\": []}").unwrap_err(),
            ReadErrorKind::ZeroLength
        ));
    }

    #[test]
    fn non_positive_durations_are_rejected_except_the_last_frames_zero() {
        // The last frame's 0 is DeepMimic's convention.
        let ok = parse_deepmimic(&clip(&[rest_frame(0.05), rest_frame(0.0)])).unwrap();
        assert_eq!(ok.fps(), 20.0);
        for frames in [
            vec![rest_frame(0.0), rest_frame(0.0)],
            vec![rest_frame(0.05), rest_frame(-0.05)],
            vec![rest_frame(0.05), rest_frame(0.0), rest_frame(0.05)],
            vec![rest_frame(0.0)],
        ] {
            let err = parse_deepmimic(&clip(&frames)).unwrap_err();
            assert!(
                matches!(&err, ReadErrorKind::Invalid(msg) if msg.contains("duration")),
                "{err:?}"
            );
        }
    }

    #[test]
    fn zero_quaternion_names_frame_and_joint() {
        let mut frames = vec![rest_frame(0.03); 4];
        frames[2][35] = 0.0; // left ankle's w: now all zero
        match parse_deepmimic(&clip(&frames)).unwrap_err() {
            ReadErrorKind::Invalid(msg) => {
                assert!(
                    msg.contains("frame 2") && msg.contains("left_ankle"),
                    "{msg}"
                );
            }
            other => panic!("{other:?}"),
        }
        let text = read_to_string(&fixture("bad_zero_quat.txt"));
        match parse_deepmimic(&text).unwrap_err() {
            ReadErrorKind::Invalid(msg) => {
                assert!(msg.contains("frame 0") && msg.contains("root"), "{msg}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let err = read_deepmimic_file(&fixture("no_such_clip.txt")).unwrap_err();
        assert!(matches!(err.kind, ReadErrorKind::Io(_)));
        assert!(err.to_string().contains("no_such_clip.txt"));
    }

    fn read_to_string(p: &Path) -> String {
        std::fs::read_to_string(p).unwrap()
    }
}
