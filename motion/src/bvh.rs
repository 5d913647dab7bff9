//! BVH motion capture files: read any hierarchy onto SMPL-22, write SMPL-22 motion.
//!
//! Reading is three steps, each usable on its own (`symoflow data inspect` prints the first two):
//! 1. [`parse_bvh`] / [`read_bvh_raw`]: the file as written ([`BvhFile`]: joints, parents,
//!    offsets, channels, frame values), any hierarchy, any channel count and order per joint,
//!    one or several `ROOT`s, any joint name as the root.
//! 2. [`BvhFile::mapping`]: a name preset ([`Preset`]; auto-selected as the one that maps the
//!    most SMPL joints, ties to the more specific) plus the caller's `joint_map` overrides give a
//!    source joint for each SMPL joint; absent optional joints are synthesised
//!    ([`SYNTHESISABLE_JOINTS`], [`REQUIRED_JOINTS`], [`Synthesis`]).
//! 3. [`BvhFile::to_motion`]: forward kinematics, units to metres ([`Unit`], auto-detected from
//!    the rest-pose size unless given), Z-up files turned Y-up ([`UpAxis`]), then
//!    [`Motion::from_positions`] at `fps = 1 / Frame Time`.
//!
//! Kinematics (the de-facto rules of motion-capture tools):
//! - A joint's local transform is a translation then a rotation. The translation is its
//!   `OFFSET`, except that a position channel (`Xposition`, ...) *replaces* the offset's
//!   component on its axis: exporters write absolute root positions, and the position channels
//!   of non-root joints (Rokoko- or LaFAN1-style files) repeat the offset. With the usual zero
//!   root offset this equals the "offset + channel" reading.
//! - Rotation channels compose in the order listed, intrinsically: `R = R_first * R_second *
//!   R_third`, angles in degrees. Position and rotation channels may come in any order and
//!   number; the values of a frame row follow the `CHANNELS` declarations in file order.
//!
//! Only joint *positions* cross over: SMPL rotations are refitted on the SMPL T-pose from them,
//! so the source's bone twist (rotation about a bone's own axis) is not carried over, and a
//! source rest pose other than a T-pose does not matter.
//!
//! Writing ([`bvh_string`], [`write_bvh_file`]): SMPL joint names, metres, Y up.
//!
//! Bad input is a [`ReadErrorKind`], never a panic: syntax errors are
//! [`ReadErrorKind::Parse`] with the line; too few or too many frame rows is
//! [`MotionError::WrongLength`](crate::MotionError::WrongLength); `Frames: 0` is
//! [`ReadErrorKind::ZeroLength`]; a NaN or infinite value is [`ReadErrorKind::NonFinite`]; a
//! `joint_map` entry naming no joint of the file is [`ReadErrorKind::UnknownJoint`]; a required
//! SMPL joint without a source is [`ReadErrorKind::MissingJoint`].

mod mapping;
mod parse;
mod write;

use std::collections::BTreeMap;
use std::path::Path;

use glam::DVec3;
use serde::{Deserialize, Serialize};

pub use mapping::{
    JointMapping, JointSource, Preset, REQUIRED_JOINTS, SYNTHESISABLE_JOINTS, Synthesis,
};
pub use parse::{BvhFile, BvhJoint, BvhPose, Channel, parse_bvh};
pub use write::bvh_string;

use crate::error::{ReadError, ReadErrorKind, WriteError, read_io};
use crate::frames;
use crate::motion::Motion;
use crate::npy::write_atomic;
use crate::skeleton::{Joint, NUM_JOINTS};

/// Height the unit auto-detection expects a person to have (m).
const TYPICAL_EXTENT_M: f64 = 1.7;

/// Length unit of a file's offsets and position channels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unit {
    #[serde(alias = "m", alias = "meters")]
    Metres,
    #[serde(alias = "cm", alias = "centimeters")]
    Centimetres,
    #[serde(alias = "mm", alias = "millimeters")]
    Millimetres,
    #[serde(alias = "in", alias = "inch")]
    Inches,
    /// The CMU ASF length unit, 1/0.45 inch (0.056444 m), which the common CMU BVH
    /// conversions keep (a person is about 30 units tall).
    Cmu,
    /// Any other scale: metres per file unit (TOML: `unit = { metres_per_unit = 0.05 }`).
    MetresPerUnit(f64),
}

impl Unit {
    pub fn metres_per_unit(self) -> f64 {
        match self {
            Unit::Metres => 1.0,
            Unit::Centimetres => 0.01,
            Unit::Millimetres => 0.001,
            Unit::Inches => 0.0254,
            Unit::Cmu => 0.0254 / 0.45,
            Unit::MetresPerUnit(s) => s,
        }
    }
}

/// Which file axis points up. BVH is Y-up in practice; Z-up files are turned with
/// [`frames::zup_to_yup`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    #[default]
    #[serde(alias = "Y")]
    Y,
    #[serde(alias = "Z")]
    Z,
}

impl UpAxis {
    /// The up direction in the file's own axes.
    fn vector(self) -> DVec3 {
        match self {
            UpAxis::Y => DVec3::Y,
            UpAxis::Z => DVec3::Z,
        }
    }
}

/// How to read a BVH file onto SMPL-22. Every field is optional in config:
/// ```toml
/// preset = "mixamo"            # smpl | lafan1 | mixamo | cmu | generic; absent: auto
/// unit = "cm"                  # m | cm | mm | in | cmu | { metres_per_unit = 0.05 }; absent: auto
/// up_axis = "y"                # y | z
/// [joint_map]                  # SMPL joint name -> source joint name, wins over the preset
/// left_wrist = "LeftHandEnd"
/// ```
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BvhReadOptions {
    /// Name preset; `None` picks the one that maps the most joints.
    pub preset: Option<Preset>,
    /// Length unit; `None` detects it from the rest-pose size ([`BvhFile::detect_unit`]).
    pub unit: Option<Unit>,
    pub up_axis: UpAxis,
    /// Overrides: SMPL joint -> exact source joint name (a unique case-insensitive match is
    /// accepted too).
    pub joint_map: BTreeMap<Joint, String>,
}

impl BvhFile {
    /// Largest side of the rest pose's bounding box, End Sites included, in file units.
    pub fn rest_extent(&self) -> f64 {
        mapping::rest_extent(self)
    }

    /// The unit that makes the rest pose about a person's size (1.7 m): metres, centimetres,
    /// millimetres or CMU units, whichever is nearest on a log scale. Inches are never guessed
    /// (they would be confused with a small person in centimetres); name them explicitly.
    pub fn detect_unit(&self) -> Unit {
        let mut extent = self.rest_extent();
        if extent <= 0.0 || extent.is_nan() {
            extent = self.pose(0).map_or(0.0, |p| {
                let lo = p.positions.iter().fold(DVec3::INFINITY, |a, b| a.min(*b));
                let hi = p
                    .positions
                    .iter()
                    .fold(DVec3::NEG_INFINITY, |a, b| a.max(*b));
                (hi - lo).max_element()
            });
        }
        if !(extent.is_finite() && extent > 0.0) {
            return Unit::Metres;
        }
        let miss = |u: &Unit| (extent * u.metres_per_unit() / TYPICAL_EXTENT_M).ln().abs();
        [
            Unit::Metres,
            Unit::Centimetres,
            Unit::Millimetres,
            Unit::Cmu,
        ]
        .into_iter()
        .min_by(|a, b| miss(a).total_cmp(&miss(b)))
        .unwrap_or(Unit::Metres)
    }

    /// Number of SMPL joints each preset maps directly (before synthesis), in
    /// [`Preset::ALL`] order.
    pub fn preset_scores(&self) -> [(Preset, usize); 5] {
        mapping::preset_scores(self)
    }

    /// The SMPL mapping that [`BvhFile::to_motion`] would use with these options.
    pub fn mapping(&self, opts: &BvhReadOptions) -> Result<JointMapping, ReadErrorKind> {
        mapping::resolve(self, opts.preset, &opts.joint_map, opts.up_axis.vector()).map(|r| r.0)
    }

    /// The file as an SMPL-22 [`Motion`] (Y-up metres, `fps = 1 / Frame Time`), with the
    /// mapping that produced it.
    pub fn to_motion(
        &self,
        opts: &BvhReadOptions,
    ) -> Result<(Motion, JointMapping), ReadErrorKind> {
        let unit = opts.unit.unwrap_or_else(|| self.detect_unit());
        let scale = unit.metres_per_unit();
        if !(scale.is_finite() && scale > 0.0) {
            return Err(ReadErrorKind::Invalid(format!(
                "unit scale {scale} is not a positive number of metres per unit"
            )));
        }
        let (mapping, placements) =
            mapping::resolve(self, opts.preset, &opts.joint_map, opts.up_axis.vector())?;
        let positions: Vec<[glam::Vec3; NUM_JOINTS]> = (0..self.num_frames())
            .filter_map(|f| self.pose(f))
            .map(|pose| {
                placements.map(|pl| {
                    let p = pose.positions[pl.anchor] + pose.rotations[pl.anchor] * pl.local;
                    let p = (p * scale).as_vec3();
                    match opts.up_axis {
                        UpAxis::Y => p,
                        UpAxis::Z => frames::zup_to_yup(p),
                    }
                })
            })
            .collect();
        let motion = Motion::from_positions(self.fps() as f32, positions)?;
        Ok((motion, mapping))
    }
}

/// Read and parse a BVH file without mapping it. Bytes that are not UTF-8 (Latin-1 joint
/// names) are replaced rather than rejected.
pub fn read_bvh_raw(path: &Path) -> Result<BvhFile, ReadError> {
    let bytes = read_io(path, std::fs::read(path))?;
    parse_bvh(&String::from_utf8_lossy(&bytes)).map_err(|k| ReadError::new(path, k))
}

/// Read a BVH file onto SMPL-22.
pub fn read_bvh_file(path: &Path, opts: &BvhReadOptions) -> Result<Motion, ReadError> {
    read_bvh_file_with_mapping(path, opts).map(|(m, _)| m)
}

/// [`read_bvh_file`], also returning the mapping used.
pub fn read_bvh_file_with_mapping(
    path: &Path,
    opts: &BvhReadOptions,
) -> Result<(Motion, JointMapping), ReadError> {
    read_bvh_raw(path)?
        .to_motion(opts)
        .map_err(|k| ReadError::new(path, k))
}

/// Write an SMPL-22 motion as BVH (metres, SMPL joint names; see [`bvh_string`]), atomically.
pub fn write_bvh_file(path: &Path, motion: &Motion) -> Result<(), WriteError> {
    write_atomic(path, bvh_string(motion).as_bytes())
}
