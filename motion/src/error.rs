//! Error types. Every reader wraps what went wrong in a [`ReadError`] that names the file, so a
//! user with a folder of clips knows which one to fix.

use std::path::{Path, PathBuf};

/// A motion value that is not valid motion.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    #[error("clip has no frames")]
    ZeroLength,
    #[error("frame rate {fps} is not a positive finite number")]
    BadFps { fps: f32 },
    #[error("non-finite {what} at frame {frame}, joint {joint}")]
    NonFinite {
        what: &'static str,
        frame: usize,
        joint: &'static str,
    },
    #[error("person 1 has {person1} frames but person 2 has {person2}")]
    FrameCountMismatch { person1: usize, person2: usize },
    #[error("person 1 is at {person1} fps but person 2 at {person2} fps")]
    FpsMismatch { person1: f32, person2: f32 },
    #[error("{what} has {found} frames, expected {expected}")]
    WrongLength {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("{what} must be finite and >= 0, got {value}")]
    BadParameter { what: &'static str, value: f32 },
    #[error("feature vector at frame {frame} is not a valid {what}: {reason}")]
    BadFeature {
        frame: usize,
        what: &'static str,
        reason: String,
    },
}

/// What went wrong while reading a file; see [`ReadError`] for the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadErrorKind {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("not a .npy file or unsupported header: {0}")]
    BadNpyHeader(String),
    #[error("npy dtype {found:?} is not a float array (expected '<f4' or '<f8')")]
    WrongDtype { found: String },
    #[error("file is truncated: the header promises {expected} bytes of data, found {found}")]
    Truncated { expected: usize, found: usize },
    #[error("expected {expected}, found shape {found:?}")]
    WrongShape { expected: String, found: Vec<usize> },
    #[error("non-finite value at frame {frame}, column {column}")]
    NonFinite { frame: usize, column: usize },
    #[error("line {line}: {message}")]
    Parse { line: usize, message: String },
    /// One frame of a recording (MVNX) is wrong: `frame` is 0-based among the motion's frames,
    /// `line` the line of `element` in the file.
    #[error("frame {frame} (line {line}), <{element}>: {message}")]
    BadFrame {
        frame: usize,
        line: u32,
        element: String,
        message: String,
    },
    #[error("joint {name:?} is not known to the mapping")]
    UnknownJoint { name: String },
    #[error("no source joint maps onto SMPL joint {joint:?}")]
    MissingJoint { joint: &'static str },
    #[error("clip has no frames")]
    ZeroLength,
    #[error("person 1 has {person1} frames but person 2 has {person2}")]
    FrameCountMismatch { person1: usize, person2: usize },
    #[error("{0}")]
    Motion(#[from] MotionError),
    #[error("{0}")]
    Invalid(String),
}

/// A file that could not be read, and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct ReadError {
    pub path: PathBuf,
    pub kind: ReadErrorKind,
}

impl ReadError {
    pub fn new(path: impl AsRef<Path>, kind: impl Into<ReadErrorKind>) -> Self {
        Self {
            path: path.as_ref().to_path_buf(),
            kind: kind.into(),
        }
    }
}

/// A file that could not be written, and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct WriteError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

impl WriteError {
    pub fn new(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Self {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }
}

/// Attach a path to an I/O result.
pub(crate) fn read_io<T>(path: &Path, r: std::io::Result<T>) -> Result<T, ReadError> {
    r.map_err(|e| ReadError::new(path, e))
}
