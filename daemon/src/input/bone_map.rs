//! Named bones of a motion-capture skeleton -> SMPL-22 joint positions, by a preset kept as
//! data (`presets/*.toml`: Motive's skeleton, Xsens MVN's 23 segments) with the user's
//! `partner.joint_map` on top.
//!
//! A preset lists, per SMPL joint, alternatives tried in order: a bone name, or a point
//! `between` two bones (`A + at (B - A)`, for a joint the source has no bone for). The first
//! alternative whose bones are all present wins; names match exactly, else case-insensitively
//! when that is unique. A `joint_map` entry replaces the joint's alternatives with one name.
//! Resolution runs once per list of bone names ([`BonePreset::resolve`]); applying a resolved
//! [`BoneMap`] to a frame is index arithmetic.

use std::collections::BTreeMap;

use glam::Vec3;
use serde::Deserialize;
use symoflow_motion::NUM_JOINTS;
use symoflow_motion::skeleton::{JOINTS, Joint, joint_index};

/// The shipped presets: name and TOML text.
pub const PRESETS: &[(&str, &str)] = &[
    ("motive", include_str!("presets/motive.toml")),
    ("mvn", include_str!("presets/mvn.toml")),
];

/// One way to place an SMPL joint from the source's bones.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum BoneSource {
    /// That bone's position.
    Bone(String),
    /// `between[0] + at * (between[1] - between[0])`.
    Between { between: [String; 2], at: f32 },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PresetFile {
    description: String,
    joints: BTreeMap<String, Vec<BoneSource>>,
}

/// A preset that does not parse or leaves an SMPL joint out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PresetError {
    #[error("no bone preset `{0}` (known: motive, mvn)")]
    Unknown(String),
    #[error("bone preset `{name}`: {message}")]
    Invalid { name: String, message: String },
}

/// Per SMPL joint, the alternatives that place it.
#[derive(Debug, Clone, PartialEq)]
pub struct BonePreset {
    /// The preset's name (`motive`, `mvn`).
    pub name: String,
    /// What it maps.
    pub description: String,
    joints: [Vec<BoneSource>; NUM_JOINTS],
}

/// A preset resolved against one list of bone names: per SMPL joint, `(a, b, t)` indices into
/// that list (`a == b`, `t == 0` for a single bone).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneMap {
    index: [(usize, usize, f32); NUM_JOINTS],
}

impl BoneMap {
    /// SMPL-22 positions from the bone positions of the list it was resolved for (a shorter
    /// list gives NaN for what it lacks, which the ingest drops as non-finite).
    pub fn apply(&self, bones: &[Vec3]) -> [Vec3; NUM_JOINTS] {
        std::array::from_fn(|j| {
            let (a, b, t) = self.index[j];
            match (bones.get(a), bones.get(b)) {
                (Some(pa), Some(pb)) => pa.lerp(*pb, t),
                _ => Vec3::NAN,
            }
        })
    }
}

fn find(names: &[&str], want: &str) -> Option<usize> {
    names.iter().position(|n| *n == want).or_else(|| {
        let mut it = names
            .iter()
            .enumerate()
            .filter(|(_, n)| n.eq_ignore_ascii_case(want));
        match (it.next(), it.next()) {
            (Some((i, _)), None) => Some(i),
            _ => None,
        }
    })
}

impl BonePreset {
    /// A shipped preset by name.
    pub fn builtin(name: &str) -> Result<Self, PresetError> {
        let (_, text) = PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| PresetError::Unknown(name.to_string()))?;
        Self::from_toml(name, text)
    }

    /// A preset from its TOML text; every SMPL joint must be mapped, every key must be one.
    pub fn from_toml(name: &str, text: &str) -> Result<Self, PresetError> {
        let invalid = |message: String| PresetError::Invalid {
            name: name.to_string(),
            message,
        };
        let file: PresetFile = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        let mut joints: [Vec<BoneSource>; NUM_JOINTS] = Default::default();
        for (key, sources) in file.joints {
            let j =
                joint_index(&key).ok_or_else(|| invalid(format!("`{key}` is no SMPL joint")))?;
            if sources.is_empty() {
                return Err(invalid(format!("`{key}` lists no bone")));
            }
            for s in &sources {
                if let BoneSource::Between { at, .. } = s
                    && !(at.is_finite() && (0.0..=1.0).contains(at))
                {
                    return Err(invalid(format!("`{key}`: at = {at} is not in 0..=1")));
                }
            }
            joints[j] = sources;
        }
        if let Some(j) = joints.iter().position(Vec::is_empty) {
            return Err(invalid(format!(
                "SMPL joint `{}` is not mapped",
                JOINTS[j].name()
            )));
        }
        Ok(Self {
            name: name.to_string(),
            description: file.description,
            joints,
        })
    }

    /// The preset with the user's joint map on top: each listed joint takes that one bone.
    pub fn with_joint_map(mut self, joint_map: &BTreeMap<Joint, String>) -> Self {
        for (joint, bone) in joint_map {
            self.joints[joint.index()] = vec![BoneSource::Bone(bone.clone())];
        }
        self
    }

    /// The preset against one list of bone names, or the first SMPL joint none of whose
    /// alternatives is fully present.
    pub fn resolve(&self, names: &[&str]) -> Result<BoneMap, Joint> {
        let mut index = [(0usize, 0usize, 0f32); NUM_JOINTS];
        for (j, sources) in self.joints.iter().enumerate() {
            index[j] = sources
                .iter()
                .find_map(|s| match s {
                    BoneSource::Bone(n) => find(names, n).map(|i| (i, i, 0.0)),
                    BoneSource::Between { between, at } => {
                        Some((find(names, &between[0])?, find(names, &between[1])?, *at))
                    }
                })
                .ok_or(JOINTS[j])?;
        }
        Ok(BoneMap { index })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const MOTIVE_BONES: [&str; 21] = [
        "Hip",
        "Ab",
        "Chest",
        "Neck",
        "Head",
        "LShoulder",
        "LUArm",
        "LFArm",
        "LHand",
        "RShoulder",
        "RUArm",
        "RFArm",
        "RHand",
        "LThigh",
        "LShin",
        "LFoot",
        "LToe",
        "RThigh",
        "RShin",
        "RFoot",
        "RToe",
    ];

    #[test]
    fn shipped_presets_parse_and_map_every_joint() {
        for (name, _) in PRESETS {
            let p = BonePreset::builtin(name).unwrap();
            assert!(!p.description.is_empty());
        }
        assert!(matches!(
            BonePreset::builtin("vicon"),
            Err(PresetError::Unknown(_))
        ));
    }

    #[test]
    fn motive_bones_map_with_spine2_between_ab_and_chest() {
        let p = BonePreset::builtin("motive").unwrap();
        let map = p.resolve(&MOTIVE_BONES).unwrap();
        let bones: Vec<Vec3> = (0..21).map(|i| Vec3::splat(i as f32)).collect();
        let smpl = map.apply(&bones);
        assert_eq!(smpl[Joint::Pelvis.index()], Vec3::splat(0.0));
        assert_eq!(smpl[Joint::Spine1.index()], Vec3::splat(1.0));
        assert_eq!(smpl[Joint::Spine2.index()], Vec3::splat(1.5));
        assert_eq!(smpl[Joint::Spine3.index()], Vec3::splat(2.0));
        assert_eq!(smpl[Joint::RightWrist.index()], Vec3::splat(12.0));
        assert_eq!(smpl[Joint::LeftFoot.index()], Vec3::splat(16.0));
        // FBX names and another case resolve too.
        let fbx = [
            "hips",
            "Spine",
            "Spine1",
            "Neck",
            "Head",
            "LeftShoulder",
            "LeftArm",
            "LeftForeArm",
            "LeftHand",
            "RightShoulder",
            "RightArm",
            "RightForeArm",
            "RightHand",
            "LeftUpLeg",
            "LeftLeg",
            "LeftFoot",
            "LeftToeBase",
            "RightUpLeg",
            "RightLeg",
            "RightFoot",
            "RightToeBase",
        ];
        let smpl = p.resolve(&fbx).unwrap().apply(&bones);
        assert_eq!(smpl[Joint::Spine2.index()], Vec3::splat(1.5));
        assert_eq!(smpl[Joint::LeftShoulder.index()], Vec3::splat(6.0));
    }

    #[test]
    fn a_missing_bone_names_the_joint_and_the_joint_map_overrides() {
        let p = BonePreset::builtin("motive").unwrap();
        let no_head: Vec<&str> = MOTIVE_BONES
            .iter()
            .copied()
            .filter(|n| *n != "Head")
            .collect();
        assert_eq!(p.resolve(&no_head).unwrap_err(), Joint::Head);
        let mut jm = BTreeMap::new();
        jm.insert(Joint::Head, "Neck".to_string());
        let map = p.with_joint_map(&jm).resolve(&no_head).unwrap();
        let bones: Vec<Vec3> = (0..20).map(|i| Vec3::splat(i as f32)).collect();
        let smpl = map.apply(&bones);
        assert_eq!(smpl[Joint::Head.index()], smpl[Joint::Neck.index()]);
    }

    #[test]
    fn broken_presets_are_named() {
        let e = BonePreset::from_toml("x", "description = \"\"\n[joints]\npelvis = [\"Hip\"]\n")
            .unwrap_err();
        assert!(e.to_string().contains("left_hip"), "{e}");
        let e = BonePreset::from_toml("x", "description = \"\"\n[joints]\nhips = [\"Hip\"]\n")
            .unwrap_err();
        assert!(e.to_string().contains("hips"), "{e}");
    }
}
