//! The in-memory `sensor_msgs/msg/JointState` both wire encodings carry, and the errors of
//! decoding either of them.

use std::time::Duration;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds (ROS 2 time, UNIX epoch for wall
/// time, simulation time in the sidecar).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, PartialOrd, Ord)]
pub struct Stamp {
    pub sec: i32,
    /// Always below 1e9 in messages this crate writes.
    pub nanosec: u32,
}

impl Stamp {
    /// A stamp `t` after the epoch; saturates at `i32::MAX` seconds (year 2038) rather than
    /// wrapping, which ROS 2 time itself cannot represent either.
    pub fn from_duration(t: Duration) -> Self {
        Self {
            sec: i32::try_from(t.as_secs()).unwrap_or(i32::MAX),
            nanosec: t.subsec_nanos(),
        }
    }

    /// Nanoseconds since the epoch (negative before it).
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// The stamp of `ns` nanoseconds since the epoch; `None` outside the i32 seconds range.
    pub fn from_nanos(ns: i64) -> Option<Self> {
        let sec = i32::try_from(ns.div_euclid(1_000_000_000)).ok()?;
        let nanosec = u32::try_from(ns.rem_euclid(1_000_000_000)).ok()?;
        Some(Self { sec, nanosec })
    }
}

/// One `sensor_msgs/msg/JointState`. Per ROS convention each of `positions_rad`,
/// `velocities_rad_s` and `efforts_nm` is either empty (not carried) or has one value per
/// name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointStateMessage {
    pub stamp: Stamp,
    /// `header.frame_id` (CDR only; the compact encoding does not carry it).
    pub frame_id: String,
    pub names: Vec<String>,
    pub positions_rad: Vec<f64>,
    pub velocities_rad_s: Vec<f64>,
    pub efforts_nm: Vec<f64>,
}

impl JointStateMessage {
    /// A position-only message.
    pub fn positions(stamp: Stamp, names: Vec<String>, positions_rad: Vec<f64>) -> Self {
        Self {
            stamp,
            frame_id: String::new(),
            names,
            positions_rad,
            velocities_rad_s: Vec::new(),
            efforts_nm: Vec::new(),
        }
    }

    /// Checks the ROS shape rule (each vector empty or one value per name) and that every
    /// value is finite.
    pub fn validate(&self) -> Result<(), JointStateCodecError> {
        let n = self.names.len();
        for (quantity, values) in self.quantities() {
            if !values.is_empty() && values.len() != n {
                return Err(JointStateCodecError::LengthMismatch {
                    quantity,
                    names: n,
                    values: values.len(),
                });
            }
            for (name, &value) in self.names.iter().zip(values) {
                if !value.is_finite() {
                    return Err(JointStateCodecError::NotFinite {
                        joint: name.clone(),
                        quantity,
                        value,
                    });
                }
            }
        }
        Ok(())
    }

    pub(crate) fn quantities(&self) -> [(&'static str, &[f64]); 3] {
        [
            ("position", &self.positions_rad),
            ("velocity", &self.velocities_rad_s),
            ("effort", &self.efforts_nm),
        ]
    }
}

/// Which wire encoding a JointState travels in.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum JointStateEncoding {
    /// ROS 2 `sensor_msgs/msg/JointState` in XCDR1 little-endian, as zenoh-bridge-ros2dds
    /// routes it.
    #[default]
    Cdr,
    /// The project's compact encoding (see the module doc).
    Compact,
}

impl JointStateEncoding {
    /// Which encoding `bytes` claim to be, from their first four bytes.
    pub fn detect(bytes: &[u8]) -> Option<Self> {
        if bytes.starts_with(&crate::zenoh::cdr::CDR_LE_HEADER) {
            Some(Self::Cdr)
        } else if bytes.starts_with(&crate::zenoh::compact::MAGIC) {
            Some(Self::Compact)
        } else {
            None
        }
    }
}

/// A JointState could not be encoded or decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JointStateCodecError {
    /// Fewer bytes than the next field needs.
    #[error("truncated at byte {offset} reading {field}: {needed} bytes needed, {available} left")]
    Truncated {
        field: &'static str,
        offset: usize,
        needed: usize,
        available: usize,
    },
    /// Neither the CDR encapsulation header nor the compact magic.
    #[error("unknown payload: first bytes {found:02x?} are neither CDR_LE (00 01 00 00) nor SYJS")]
    UnknownPayload { found: Vec<u8> },
    /// A CDR encapsulation other than plain little-endian CDR (e.g. big-endian, XCDR2).
    #[error("unsupported CDR encapsulation {found:02x?}; only CDR_LE 00 01 00 00 is read")]
    UnsupportedEncapsulation { found: [u8; 4] },
    /// A compact message of a version this code does not know.
    #[error("compact JointState version {found}; this build reads version {supported}")]
    UnsupportedVersion { found: u8, supported: u8 },
    /// A string is not UTF-8 or its terminating NUL is missing.
    #[error("{field} at byte {offset}: {reason}")]
    BadString {
        field: &'static str,
        offset: usize,
        reason: &'static str,
    },
    /// A sequence count larger than the bytes left could hold (hostile or corrupt length).
    #[error("{field}: count {count} cannot fit in the {available} bytes left")]
    ImpossibleCount {
        field: &'static str,
        count: usize,
        available: usize,
    },
    /// A value vector is neither empty nor one value per name.
    #[error("{quantity}: {values} values for {names} names")]
    LengthMismatch {
        quantity: &'static str,
        names: usize,
        values: usize,
    },
    /// NaN or infinite value (refused on encode and on decode).
    #[error("joint `{joint}`: {quantity} {value} is not finite")]
    NotFinite {
        joint: String,
        quantity: &'static str,
        value: f64,
    },
    /// A value outside what the compact encoding's f32 can hold.
    #[error("joint `{joint}`: {quantity} {value} does not fit an f32")]
    OutOfRange {
        joint: String,
        quantity: &'static str,
        value: f64,
    },
    /// Too many joints or too long a name for the compact encoding's fields.
    #[error("{field}: {value} exceeds the limit {max}")]
    TooLarge {
        field: &'static str,
        value: usize,
        max: usize,
    },
    /// A compact message without names whose names id was not seen in an earlier message.
    #[error("compact message refers to names id {names_id:#010x}, not seen yet")]
    UnknownNames { names_id: u32 },
    /// Bytes left over after the last field.
    #[error("{extra} unexpected bytes after the message")]
    TrailingBytes { extra: usize },
}
