//! Error types of the crate. Every MJCF error names the file, the line, the element and (where
//! one is at fault) the attribute, so a broken robot file is fixed without guessing.

use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;

/// Where an XML element came from: its file (after `<include>` expansion) and 1-based line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceLocation {
    /// The file the element was read from.
    pub file: Arc<PathBuf>,
    /// 1-based line of the element's start tag.
    pub line: u32,
}

impl fmt::Display for SourceLocation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.file.display(), self.line)
    }
}

/// An MJCF file that cannot be read into a kinematic tree.
#[derive(Debug, thiserror::Error)]
pub enum MjcfError {
    /// The file (or an included file) cannot be read.
    #[error("{}: cannot read: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not well-formed XML.
    #[error("{}: XML syntax error: {message}", file.display())]
    Xml {
        /// The file.
        file: PathBuf,
        /// roxmltree's message (with line and column).
        message: String,
    },
    /// An element (or attribute value) that would change the kinematics in a way this reader does
    /// not implement. Reading it anyway would give silently wrong kinematics.
    #[error("{at}: <{element}>: unsupported: {reason}")]
    Unsupported {
        /// Where.
        at: SourceLocation,
        /// The element's tag name.
        element: String,
        /// What is not supported.
        reason: String,
    },
    /// An attribute whose value cannot be used.
    #[error("{at}: <{element} {attribute}=\"{value}\">: {reason}")]
    BadAttribute {
        /// Where.
        at: SourceLocation,
        /// The element's tag name.
        element: String,
        /// The attribute's name.
        attribute: String,
        /// The attribute's value as written (or as inherited from a default class).
        value: String,
        /// Why it cannot be used.
        reason: String,
    },
    /// A structural problem: a missing attribute, an unknown class, a duplicate name, an include
    /// cycle, a misplaced element.
    #[error("{at}: <{element}>: {reason}")]
    Invalid {
        /// Where.
        at: SourceLocation,
        /// The element's tag name.
        element: String,
        /// What is wrong.
        reason: String,
    },
}

/// Bad input to forward kinematics or the Jacobians.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The joint vector does not have `nq` entries.
    #[error("qpos has {got} entries, the model has nq = {expected}")]
    QposLength {
        /// The model's nq.
        expected: usize,
        /// The given length.
        got: usize,
    },
    /// A NaN or infinite entry.
    #[error("qpos[{index}] = {value} is not finite")]
    NotFinite {
        /// Index into qpos.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A ball or free joint's quaternion of (nearly) zero norm.
    #[error("joint '{joint}': its quaternion at qpos[{index}..{}] has zero norm", index + 4)]
    ZeroQuaternion {
        /// The joint's name.
        joint: String,
        /// First qpos index of the quaternion.
        index: usize,
    },
    /// A body, site or joint index out of range.
    #[error("{kind} index {index} out of range (the model has {count})")]
    BadIndex {
        /// "body", "site" or "joint".
        kind: &'static str,
        /// The index.
        index: usize,
        /// How many the model has.
        count: usize,
    },
}

/// A retarget preset that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PresetError {
    /// The file cannot be read.
    #[error("{}: cannot read: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML for a preset (unknown key, wrong type, ...).
    #[error("{}: {message}", file.display())]
    Toml {
        /// The file.
        file: PathBuf,
        /// The TOML parser's message (names the key).
        message: String,
    },
    /// A value out of range or a name the robot does not have.
    #[error("{}: {message}", file.display())]
    Invalid {
        /// The file.
        file: PathBuf,
        /// What is wrong, naming the key.
        message: String,
    },
}

/// Retargeting failed.
#[derive(Debug, thiserror::Error)]
pub enum RetargetError {
    /// The preset is unusable.
    #[error(transparent)]
    Preset(#[from] PresetError),
    /// The robot file is unusable.
    #[error(transparent)]
    Mjcf(#[from] MjcfError),
    /// Kinematics failed (a NaN crept in, for instance).
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The human input is unusable.
    #[error("human input: {0}")]
    BadInput(String),
}
