//! The one place that chooses a reader for a human motion file, and the user's joint map.
//!
//! [`read_motion_file`] reads any supported file onto SMPL-22 by its extension:
//!
//! | extension | format | reader |
//! |---|---|---|
//! | `.bvh` | BVH, any hierarchy (presets, `joint_map` overrides) | [`crate::bvh::read_bvh_file`] |
//! | `.npy` | InterHuman processed person `(T, 492)`, Z-up | [`crate::interhuman::read_person`] |
//! | `.txt`, `.json` | DeepMimic `humanoid3d_*` clip | [`crate::deepmimic::read_deepmimic_file`] |
//! | `.mvnx` | Xsens MVN recording (23 segments, Z-up XML) | [`crate::mvnx::read_mvnx_file`] |
//!
//! Every CLI command and the daemon's replay go through it, so they accept the same files and
//! fail with the same messages. [`parse_joint_map`] reads the `--joint-map` flag
//! (`pelvis=Hips,left_wrist=LeftHand`): SMPL-22 joint names on the left, source joint names on
//! the right.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::bvh::{self, BvhReadOptions};
use crate::error::{ReadError, ReadErrorKind};
use crate::motion::Motion;
use crate::skeleton::{JOINT_NAMES, JOINTS, Joint};
use crate::{deepmimic, interhuman, mvnx};

/// The extensions [`read_motion_file`] knows, as an error message lists them.
pub const MOTION_FILE_EXTENSIONS: &str =
    ".bvh, .npy (InterHuman person), .txt (DeepMimic) or .mvnx (Xsens MVN)";

/// A human motion file format, told by the file's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionFormat {
    /// BVH motion capture (`.bvh`), mapped onto SMPL-22 by name presets and the joint map.
    Bvh,
    /// An InterHuman processed person file (`.npy`, `(T, 492)`, Z-up, 30 fps).
    InterHumanPerson,
    /// A DeepMimic humanoid clip (`.txt`, or `.json`: the content is JSON either way).
    DeepMimic,
    /// An Xsens MVN recording (`.mvnx`, XML, 23 segments, Z-up), mapped onto SMPL-22.
    Mvnx,
}

impl MotionFormat {
    /// The format of a path by its extension (ASCII case ignored); `None` for any other.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "bvh" => Some(Self::Bvh),
            "npy" => Some(Self::InterHumanPerson),
            "txt" | "json" => Some(Self::DeepMimic),
            "mvnx" => Some(Self::Mvnx),
            _ => None,
        }
    }

    /// A short human name of the format.
    pub fn description(self) -> &'static str {
        match self {
            Self::Bvh => "BVH (mapped onto SMPL-22)",
            Self::InterHumanPerson => "InterHuman processed person (T, 492)",
            Self::DeepMimic => "DeepMimic clip (mapped onto SMPL-22)",
            Self::Mvnx => "Xsens MVNX recording (mapped onto SMPL-22)",
        }
    }
}

/// How [`read_motion_file`] reads a file. Only BVH files take options today; the others are
/// SMPL-22 already (InterHuman) or have one fixed skeleton (DeepMimic, MVNX).
///
/// In TOML: `[bvh]` with the keys of [`BvhReadOptions`] (`preset`, `unit`, `up_axis`,
/// `[bvh.joint_map]`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionReadOptions {
    /// Preset, unit, up axis and joint-name overrides of a BVH file.
    pub bvh: BvhReadOptions,
}

impl MotionReadOptions {
    /// Default options with a BVH joint map (SMPL-22 joint -> source joint name).
    pub fn with_joint_map(joint_map: BTreeMap<Joint, String>) -> Self {
        Self {
            bvh: BvhReadOptions {
                joint_map,
                ..BvhReadOptions::default()
            },
        }
    }
}

/// Reads a human motion file onto SMPL-22 (Y up, metres), the reader chosen by the extension
/// ([`MotionFormat::from_path`]).
///
/// Errors name the file: a missing file, an unknown extension (listing the known ones), a
/// joint map given for a format that has no joint names to map (InterHuman, DeepMimic, MVNX), and
/// whatever the format's reader finds wrong.
pub fn read_motion_file(path: &Path, options: &MotionReadOptions) -> Result<Motion, ReadError> {
    let format = MotionFormat::from_path(path).ok_or_else(|| {
        ReadError::new(
            path,
            ReadErrorKind::Invalid(format!(
                "unknown motion format (expected {MOTION_FILE_EXTENSIONS})"
            )),
        )
    })?;
    if !path.is_file() {
        return Err(ReadError::new(
            path,
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!("no such file (a {} motion file)", format.description()),
            ),
        ));
    }
    if format != MotionFormat::Bvh && !options.bvh.joint_map.is_empty() {
        return Err(ReadError::new(
            path,
            ReadErrorKind::Invalid(format!(
                "a joint map applies to BVH files only; a {} file has a fixed skeleton",
                format.description()
            )),
        ));
    }
    match format {
        MotionFormat::Bvh => bvh::read_bvh_file(path, &options.bvh),
        MotionFormat::InterHumanPerson => interhuman::read_person(path),
        MotionFormat::DeepMimic => deepmimic::read_deepmimic_file(path),
        MotionFormat::Mvnx => mvnx::read_mvnx_file(path),
    }
}

/// A `--joint-map` string that is not a joint map.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JointMapError {
    /// An entry without `=`.
    #[error("joint map entry {entry:?} is not SMPL_JOINT=SOURCE_JOINT (e.g. left_wrist=LeftHand)")]
    NotAPair { entry: String },
    /// The left side is not an SMPL-22 joint name.
    #[error("joint map: {name:?} is not an SMPL-22 joint (valid: {valid})")]
    UnknownJoint { name: String, valid: String },
    /// The right side is empty.
    #[error("joint map: SMPL joint {joint} has an empty source joint name")]
    EmptySource { joint: &'static str },
    /// The same SMPL joint twice.
    #[error("joint map: SMPL joint {joint} is mapped twice ({first:?} and {second:?})")]
    Duplicate {
        joint: &'static str,
        first: String,
        second: String,
    },
}

/// Parses `pelvis=Hips,left_wrist=LeftHand` into SMPL-22 joint -> source joint name.
///
/// Entries are separated by commas; spaces around names are ignored; an empty string is an
/// empty map. The SMPL side uses the snake_case names of [`crate::skeleton::JOINT_NAMES`]
/// (ASCII case ignored); the source side is kept as written (the BVH reader also accepts a
/// unique case-insensitive match).
pub fn parse_joint_map(text: &str) -> Result<BTreeMap<Joint, String>, JointMapError> {
    let mut map = BTreeMap::new();
    for entry in text.split(',').map(str::trim).filter(|e| !e.is_empty()) {
        let (smpl, source) = entry
            .split_once('=')
            .ok_or_else(|| JointMapError::NotAPair {
                entry: entry.to_string(),
            })?;
        let (smpl, source) = (smpl.trim(), source.trim());
        let joint = JOINTS
            .into_iter()
            .find(|j| j.name().eq_ignore_ascii_case(smpl))
            .ok_or_else(|| JointMapError::UnknownJoint {
                name: smpl.to_string(),
                valid: JOINT_NAMES.join(", "),
            })?;
        if source.is_empty() {
            return Err(JointMapError::EmptySource {
                joint: joint.name(),
            });
        }
        if let Some(first) = map.insert(joint, source.to_string()) {
            return Err(JointMapError::Duplicate {
                joint: joint.name(),
                first,
                second: source.to_string(),
            });
        }
    }
    Ok(map)
}
