//! Random valid motions for property tests here and in the crates that build on this one, and
//! where the tests of every crate find the project's venv.

use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};

use crate::motion::{Frame, Motion};
use crate::rng::Rng;
use crate::skeleton::{self, NUM_JOINTS};

/// A random but kinematically valid motion: forward kinematics of smoothly varying random local
/// rotations (up to about 0.6 rad per joint) on the T-pose with bones scaled by +-10%, at 30 fps.
pub fn random_motion(seed: u64, frames: usize) -> Motion {
    let mut rng = Rng::new(seed);
    let mut scale = [1.0f32; NUM_JOINTS];
    for s in scale.iter_mut() {
        *s = rng.range(0.9, 1.1);
    }
    // Keep left and right bones equal so a mirrored motion stays the same body.
    for j in 0..NUM_JOINTS {
        let m = skeleton::MIRROR[j];
        if m < j {
            scale[j] = scale[m];
        }
    }
    random_motion_with(&mut rng, frames, &skeleton::rest_offsets_scaled(&scale))
}

/// A random motion on given rest offsets.
pub fn random_motion_with(rng: &mut Rng, frames: usize, offsets: &[Vec3; NUM_JOINTS]) -> Motion {
    let axis =
        |rng: &mut Rng| Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize_or(Vec3::Y);
    let base: Vec<(Vec3, f32)> = (0..NUM_JOINTS)
        .map(|_| (axis(rng), rng.range(-0.6, 0.6)))
        .collect();
    let drift: Vec<(Vec3, f32)> = (0..NUM_JOINTS)
        .map(|_| (axis(rng), rng.range(-0.05, 0.05)))
        .collect();
    let yaw0 = rng.range(-std::f32::consts::PI, std::f32::consts::PI);
    let root0 = Vec3::new(
        rng.range(-2.0, 2.0),
        rng.range(0.8, 1.0),
        rng.range(-2.0, 2.0),
    );
    let vel = Vec3::new(rng.range(-0.02, 0.02), 0.0, rng.range(-0.02, 0.02));
    let mut out = Vec::with_capacity(frames.max(1));
    for t in 0..frames.max(1) {
        let tf = t as f32;
        let mut rot = [Quat::IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let (a, ang) = base[j];
            let (b, d) = drift[j];
            rot[j] = Quat::from_axis_angle(a, ang) * Quat::from_axis_angle(b, d * tf);
        }
        // Root: mostly upright, with a heading.
        rot[0] = Quat::from_rotation_y(yaw0 + 0.01 * tf)
            * Quat::from_axis_angle(base[0].0, 0.15 * base[0].1);
        out.push(Frame::from_rotations(root0 + vel * tf, rot, offsets));
    }
    // At least one finite frame by construction, so this cannot fail.
    #[allow(clippy::expect_used)]
    Motion::new(30.0, out).expect("random motion is valid")
}

/// The repository root (the parent of this crate's folder).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The project venv's python: `$SYMOFLOW_VENV` (a relative path is taken from the repository
/// root), default `.venv` (what `scripts/setup-python.sh` creates). Callers assert that it
/// exists, with the set-up command in the message.
pub fn venv_python() -> PathBuf {
    let venv =
        std::env::var_os("SYMOFLOW_VENV").map_or_else(|| PathBuf::from(".venv"), PathBuf::from);
    let venv = if venv.is_absolute() {
        venv
    } else {
        repo_root().join(venv)
    };
    venv.join("bin").join("python")
}

/// MVN's 22 joints as MVNX lists them in `<joints>`: label, parent segment, child segment.
const MVN_JOINTS: [(&str, &str, &str); 22] = [
    ("jL5S1", "Pelvis", "L5"),
    ("jL4L3", "L5", "L3"),
    ("jL1T12", "L3", "T12"),
    ("jT9T8", "T12", "T8"),
    ("jT1C7", "T8", "Neck"),
    ("jC1Head", "Neck", "Head"),
    ("jRightT4Shoulder", "T8", "RightShoulder"),
    ("jRightShoulder", "RightShoulder", "RightUpperArm"),
    ("jRightElbow", "RightUpperArm", "RightForeArm"),
    ("jRightWrist", "RightForeArm", "RightHand"),
    ("jLeftT4Shoulder", "T8", "LeftShoulder"),
    ("jLeftShoulder", "LeftShoulder", "LeftUpperArm"),
    ("jLeftElbow", "LeftUpperArm", "LeftForeArm"),
    ("jLeftWrist", "LeftForeArm", "LeftHand"),
    ("jRightHip", "Pelvis", "RightUpperLeg"),
    ("jRightKnee", "RightUpperLeg", "RightLowerLeg"),
    ("jRightAnkle", "RightLowerLeg", "RightFoot"),
    ("jRightBallFoot", "RightFoot", "RightToe"),
    ("jLeftHip", "Pelvis", "LeftUpperLeg"),
    ("jLeftKnee", "LeftUpperLeg", "LeftLowerLeg"),
    ("jLeftAnkle", "LeftLowerLeg", "LeftFoot"),
    ("jLeftBallFoot", "LeftFoot", "LeftToe"),
];

/// `m` as an MVNX recording the way MVN Analyze writes one (test support for the MVNX reader
/// and the crates that replay files): the `<mvnx>` header with a `<subject>` at `m`'s frame
/// rate, the 23 segments with a point each, a sensor, the 22 joints, the ergonomic joint angles
/// and foot contact definitions, the three calibration frames (`identity`, `tpose`,
/// `tpose-isb`, which a reader skips), then one `normal` frame per motion frame (`time` in ms)
/// with `orientation` (identity quaternions), `position` (each SMPL joint, turned Z-up, at its
/// MVN segment of [`crate::mvnx::MVN_TO_SMPL`]; `L5` halfway from the pelvis to `L3`) and a
/// zero `velocity`, and the closing `<securityCode>`. The subject's children and a frame's come
/// in MVN's order, which PyPI's `mvnx` reader relies on (it indexes them by position; checked by
/// `motion/tests/mvnx.rs`). Reading it back gives `m`'s positions exactly.
pub fn mvnx_string(m: &Motion) -> String {
    use std::fmt::Write as _;

    use crate::frames::yup_to_zup;
    use crate::mvnx::{MVN_SEGMENTS, MVN_TO_SMPL};

    let n = MVN_SEGMENTS.len();
    let segment_positions = |p: &[Vec3; NUM_JOINTS]| -> Vec<Vec3> {
        MVN_SEGMENTS
            .iter()
            .map(|label| {
                let at = |name: &str| {
                    MVN_TO_SMPL
                        .iter()
                        .find(|(_, l)| *l == name)
                        .map_or(Vec3::ZERO, |(j, _)| p[*j as usize])
                };
                if *label == "L5" {
                    (at("Pelvis") + at("L3")) * 0.5
                } else {
                    at(label)
                }
            })
            .map(yup_to_zup)
            .collect()
    };
    let numbers = |values: &mut dyn Iterator<Item = f32>| -> String {
        values.map(|v| v.to_string()).collect::<Vec<_>>().join(" ")
    };
    let identity = numbers(&mut (0..n).flat_map(|_| [1.0, 0.0, 0.0, 0.0]));
    let zeros = numbers(&mut (0..3 * n).map(|_| 0.0));
    let rest = segment_positions(&skeleton::rest_positions_on_floor());
    let rest = numbers(&mut rest.iter().flat_map(|v| v.to_array()));

    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\" standalone=\"no\"?>\n");
    s.push_str("<mvnx version=\"4\" xmlns=\"http://www.xsens.com/mvn/mvnx\">\n");
    s.push_str(
        "<mvn version=\"2022.0.1\" build=\"Build 1234\"/>\n<comment>symoflow test</comment>\n",
    );
    let _ = writeln!(
        s,
        "<subject label=\"partner\" torsoColor=\"#ea6852\" frameRate=\"{}\" segmentCount=\"{n}\" \
         recDate=\"Mon Dec 21 12:00:00.000 2026\" originalFilename=\"partner.mvn\" \
         configuration=\"FullBody\" userScenario=\"noLevel\" processingQuality=\"HD\">",
        m.fps()
    );
    s.push_str("<comment></comment>\n<segments>\n");
    for (i, label) in MVN_SEGMENTS.iter().enumerate() {
        let _ = writeln!(
            s,
            "<segment label=\"{label}\" id=\"{}\">\n<points>\n<point label=\"p{label}\">\
             <pos_b>0.000000 0.000000 0.000000</pos_b></point>\n</points>\n</segment>",
            i + 1
        );
    }
    s.push_str("</segments>\n<sensors>\n<sensor label=\"Pelvis\"/>\n</sensors>\n<joints>\n");
    for (label, parent, child) in MVN_JOINTS {
        let _ = writeln!(
            s,
            "<joint label=\"{label}\">\n<connector1>{parent}/{label}</connector1>\n\
             <connector2>{child}/{label}</connector2>\n</joint>"
        );
    }
    s.push_str("</joints>\n<ergonomicJointAngles>\n");
    for (label, parent, child) in [
        ("T8_Head", "T8", "Head"),
        ("T8_LeftUpperArm", "T8", "LeftUpperArm"),
        ("T8_RightUpperArm", "T8", "RightUpperArm"),
        ("Pelvis_T8", "Pelvis", "T8"),
        ("Vertical_Pelvis", "Pelvis", "Pelvis"),
        ("Vertical_T8", "T8", "T8"),
    ] {
        let _ = writeln!(
            s,
            "<ergonomicJointAngle label=\"{label}\" parentSegment=\"{parent}\" childSegment=\"{child}\"/>"
        );
    }
    s.push_str("</ergonomicJointAngles>\n<footContactDefinition>\n");
    for (i, label) in [
        "LeftFoot_Heel",
        "LeftFoot_Toe",
        "RightFoot_Heel",
        "RightFoot_Toe",
    ]
    .iter()
    .enumerate()
    {
        let _ = writeln!(s, "<contactDefinition index=\"{i}\" label=\"{label}\"/>");
    }
    s.push_str("</footContactDefinition>\n");
    let _ = writeln!(
        s,
        "<frames segmentCount=\"{n}\" sensorCount=\"1\" jointCount=\"22\">"
    );
    for kind in ["identity", "tpose", "tpose-isb"] {
        let _ = writeln!(
            s,
            "<frame time=\"0\" index=\"\" tc=\"\" ms=\"\" type=\"{kind}\">\n\
             <orientation>{identity}</orientation>\n<position>{rest}</position>\n</frame>"
        );
    }
    for (i, f) in m.frames().iter().enumerate() {
        let time_ms = (i as f64 * 1000.0 / f64::from(m.fps())).round();
        let pos = segment_positions(&f.positions);
        let _ = writeln!(
            s,
            "<frame time=\"{time_ms}\" index=\"{i}\" tc=\"00:00:00:{i:02}\" ms=\"{}\" type=\"normal\">\n\
             <orientation>{identity}</orientation>\n<position>{}</position>\n\
             <velocity>{zeros}</velocity>\n</frame>",
            1_766_318_400_000u64 + time_ms as u64,
            numbers(&mut pos.iter().flat_map(|v| v.to_array()))
        );
    }
    s.push_str("</frames>\n</subject>\n<securityCode code=\"symoflow-test\"/>\n</mvnx>\n");
    s
}
