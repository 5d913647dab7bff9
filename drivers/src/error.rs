//! The errors of every driver, codec and transport in this crate.
//!
//! Each variant carries the fields an operator needs to find the fault on the robot (joint
//! name, servo or motor id, register, the value that was refused) instead of a formatted string.

use std::io;
use std::path::PathBuf;

use crate::joint::StopAction;

/// A command or a bus exchange of a joint group failed.
///
/// Variants that come from the bus (`ServoNotResponding`, `WrongModel`, `HardwareError`,
/// `Checksum`, `Port`, `MotorNotResponding`, ...) are faults: the driver has already put the
/// group into its configured safe state (torque off, hold or damp) before returning them.
/// `InvalidTarget`, `TargetCount` and `NotEnabled` are refusals: nothing was sent.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// A target was NaN or infinite; the whole command was refused before any byte went out.
    #[error("joint `{joint}`: {quantity} target {value} is not finite; command refused")]
    InvalidTarget {
        joint: String,
        quantity: &'static str,
        value: f64,
    },
    /// A position target lay outside the joint's configured range and the policy is `Reject`.
    #[error("joint `{joint}`: target {value_rad} rad is outside [{min_rad}, {max_rad}] rad")]
    TargetOutOfRange {
        joint: String,
        value_rad: f64,
        min_rad: f64,
        max_rad: f64,
    },
    /// The command did not have one value per joint.
    #[error("{quantity}: expected {expected} values (one per joint), got {got}")]
    TargetCount {
        quantity: &'static str,
        expected: usize,
        got: usize,
    },
    /// The operation needs a state the group is not in (e.g. targets before `enable`).
    #[error("cannot {operation}: the joint group is {state}")]
    NotEnabled {
        operation: &'static str,
        state: GroupState,
    },
    /// The configuration is inconsistent; `key` names the offending field.
    #[error("config `{key}`: {message}")]
    Config { key: String, message: String },

    /// A servo did not answer in time (or another servo answered in its slot).
    #[error("joint `{joint}` (servo {servo_id}) did not answer during {operation}")]
    ServoNotResponding {
        joint: String,
        servo_id: u8,
        operation: &'static str,
    },
    /// The model number read from a servo is not the configured one.
    #[error("joint `{joint}` (servo {servo_id}): model number {found}, config expects {expected}")]
    WrongModel {
        joint: String,
        servo_id: u8,
        expected: u16,
        found: u16,
    },
    /// A servo reported a hardware error (alert bit, Hardware_Error_Status != 0).
    #[error(
        "joint `{joint}` (servo {servo_id}): hardware error status {status:#04x} during {operation}"
    )]
    HardwareError {
        joint: String,
        servo_id: u8,
        status: u8,
        operation: &'static str,
    },
    /// A status packet failed its CRC.
    #[error(
        "joint `{joint}` (servo {servo_id}): status packet CRC {received:#06x} != computed {computed:#06x}"
    )]
    Checksum {
        joint: String,
        servo_id: u8,
        received: u16,
        computed: u16,
    },
    /// A servo answered with an instruction error (error number in the status packet).
    #[error("joint `{joint}` (servo {servo_id}) refused {operation}: error number {error_number}")]
    ServoRefused {
        joint: String,
        servo_id: u8,
        error_number: u8,
        operation: &'static str,
    },
    /// A reply was structurally wrong (length, instruction, parameter count).
    #[error("joint `{joint}` (servo {servo_id}): malformed reply during {operation}: {detail}")]
    MalformedReply {
        joint: String,
        servo_id: u8,
        operation: &'static str,
        detail: String,
    },
    /// The serial port failed (unplugged, closed, I/O error).
    #[error("serial port failed during {operation}: {source}")]
    Port {
        operation: &'static str,
        #[source]
        source: io::Error,
    },
    /// The protocol library panicked on malformed input; caught so the daemon keeps running.
    #[error("the Dynamixel protocol library panicked during {operation} (malformed bus data)")]
    ProtocolPanic { operation: &'static str },

    /// A CAN motor did not send feedback within the timeout.
    #[error("joint `{joint}` (motor {motor_id}) sent no feedback within {timeout_ms} ms")]
    MotorNotResponding {
        joint: String,
        motor_id: u8,
        timeout_ms: u64,
    },
    /// A CAN motor reported a fault code in its feedback.
    #[error("joint `{joint}` (motor {motor_id}) reports fault code {code:#x}")]
    MotorFault {
        joint: String,
        motor_id: u8,
        code: u8,
    },
    /// No joint feedback arrived on a zenoh key within the timeout.
    #[error("no joint feedback on `{key}` within {timeout_ms} ms")]
    FeedbackTimeout { key: String, timeout_ms: u64 },
    /// A feedback message does not name one of the group's joints.
    #[error("feedback on `{key}` has no joint `{joint}`")]
    FeedbackMissingJoint { key: String, joint: String },
    /// The zenoh session, a key or a JointState payload failed.
    #[cfg(feature = "zenoh")]
    #[error(transparent)]
    Zenoh(#[from] crate::zenoh::ZenohError),
    /// The CAN transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A CAN codec refused a value or a frame.
    #[error(transparent)]
    Codec(#[from] CodecError),
    /// A [`MultiGroup`](crate::MultiGroup) could not be assembled (a configuration error).
    #[error(transparent)]
    MultiGroup(#[from] MultiGroupError),
    /// A joint group's measured state did not have one value per joint (a driver bug, found
    /// by a [`MultiGroup`](crate::MultiGroup) merging it); a fault.
    #[error("measured {quantity}: expected {expected} values (one per joint), got {got}")]
    StateCount {
        quantity: &'static str,
        expected: usize,
        got: usize,
    },
    /// The error of one sub-group of a [`MultiGroup`](crate::MultiGroup), with the bus it
    /// came from; [`DriverError::innermost`] reaches the sub-group's own error.
    #[error("bus `{bus}`: {source}")]
    OnBus {
        bus: String,
        #[source]
        source: Box<DriverError>,
    },
}

/// Where a joint group is in its life cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroupState {
    /// Not connected: no start-up checks have passed yet.
    Disconnected,
    /// Start-up checks passed; torque is off.
    Connected,
    /// Torque on, following targets.
    Enabled,
    /// Torque on, holding the position measured when `hold` was called.
    Holding,
    /// Damping (velocity zero / kd only); targets are refused until `enable`.
    Damping,
    /// A fault put the group into its safe state; only `connect` (the start-up checks again)
    /// leaves it, `disable` turns torque off but the group stays faulted.
    Faulted,
}

impl DriverError {
    /// A refusal, not a fault: the command was rejected before anything was sent, so the
    /// previous goal still stands and the group need not enter its safe state.
    pub fn is_refusal(&self) -> bool {
        match self {
            DriverError::OnBus { source, .. } => source.is_refusal(),
            other => matches!(
                other,
                DriverError::InvalidTarget { .. }
                    | DriverError::TargetOutOfRange { .. }
                    | DriverError::TargetCount { .. }
                    | DriverError::NotEnabled { .. }
                    | DriverError::Config { .. }
                    | DriverError::MultiGroup(_)
            ),
        }
    }

    /// The error under any [`DriverError::OnBus`] wrapping (itself when there is none), for
    /// matching on what went wrong whichever bus it was.
    pub fn innermost(&self) -> &DriverError {
        match self {
            DriverError::OnBus { source, .. } => source.innermost(),
            other => other,
        }
    }

    /// The bus named by an [`DriverError::OnBus`] wrapping, if any.
    pub fn bus(&self) -> Option<&str> {
        match self {
            DriverError::OnBus { bus, .. } => Some(bus),
            _ => None,
        }
    }
}

/// A robot driver file (`robots/<robot>/driver.toml`) could not be read, parsed or validated.
///
/// `key` is the dotted TOML path of the offending entry as the file spells it, with 0-based
/// indices into arrays of tables (`servo[3].id`, `models.DM4310.t_max_nm`); `line` is 1-based.
#[derive(Debug, thiserror::Error)]
pub enum RobotFileError {
    /// The file could not be read.
    #[error("cannot read robot driver file {}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The file is not valid TOML, does not match the schema, or fails validation.
    #[error("{}{}: {}{message}", path.display(), line_suffix(*line), key_prefix(key.as_deref()))]
    Invalid {
        path: PathBuf,
        /// 1-based line of the offending key, when it could be located.
        line: Option<usize>,
        /// Dotted key path, when the error is about one key.
        key: Option<String>,
        message: String,
    },
}

fn line_suffix(line: Option<usize>) -> String {
    line.map(|l| format!(":{l}")).unwrap_or_default()
}

fn key_prefix(key: Option<&str>) -> String {
    key.map(|k| format!("`{k}`: ")).unwrap_or_default()
}

/// A [`MultiGroup`](crate::MultiGroup) could not be assembled from its sub-groups.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MultiGroupError {
    /// No sub-group was given.
    #[error("a multi-bus group needs at least one sub-group")]
    NoSubGroups,
    /// Two sub-groups carry the same bus name.
    #[error("bus `{bus}` is given twice")]
    DuplicateBus { bus: String },
    /// A joint of the requested order is in no sub-group.
    #[error("joint `{joint}` is on none of the buses {buses:?}")]
    JointNotFound { joint: String, buses: Vec<String> },
    /// A joint is in two sub-groups (or twice in one).
    #[error("joint `{joint}` is on bus `{first_bus}` and again on bus `{second_bus}`")]
    JointOnSeveralBuses {
        joint: String,
        first_bus: String,
        second_bus: String,
    },
    /// A joint appears twice in the requested order.
    #[error("joint `{joint}` is named twice in the joint order")]
    DuplicateJoint { joint: String },
    /// A sub-group's joint is missing from the requested order (it would get no target).
    #[error("joint `{joint}` of bus `{bus}` is not in the joint order")]
    JointNotInOrder { joint: String, bus: String },
    /// The sub-groups disagree on what stopping does, so the group has no one stop action.
    #[error("bus `{bus}` stops with {found:?}, bus `{first_bus}` with {expected:?}")]
    StopActionMismatch {
        bus: String,
        found: StopAction,
        first_bus: String,
        expected: StopAction,
    },
}

impl GroupState {
    /// States in which the bus is up and the group answers (torque on or off).
    pub const CONNECTED: [GroupState; 4] = [
        GroupState::Connected,
        GroupState::Enabled,
        GroupState::Holding,
        GroupState::Damping,
    ];

    /// `Ok` when this state is one of `allowed`, else the refusal naming the operation.
    pub fn require(
        self,
        operation: &'static str,
        allowed: &[GroupState],
    ) -> Result<(), DriverError> {
        if allowed.contains(&self) {
            Ok(())
        } else {
            Err(DriverError::NotEnabled {
                operation,
                state: self,
            })
        }
    }
}

impl std::fmt::Display for GroupState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self {
            Self::Disconnected => "disconnected",
            Self::Connected => "connected (torque off)",
            Self::Enabled => "enabled",
            Self::Holding => "holding",
            Self::Damping => "damping",
            Self::Faulted => "faulted",
        };
        f.write_str(name)
    }
}

/// A pure codec refused a value or a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    /// A command value was NaN or infinite (never silently clamped).
    #[error("{field} = {value} is not finite")]
    NotFinite { field: &'static str, value: f64 },
    /// A frame had the wrong data length.
    #[error("{what}: expected {expected} data bytes, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A frame's identifier does not belong to this codec or command.
    #[error("{what}: unexpected CAN id {id:#x}")]
    UnexpectedId { what: &'static str, id: u32 },
    /// A value does not fit the field it is meant for (e.g. a 12-bit id above 0x7FF).
    #[error("{field} = {value} is outside 0..={max}")]
    OutOfField {
        field: &'static str,
        value: u64,
        max: u64,
    },
    /// Limits of a codec are not usable (min >= max, not finite).
    #[error("limit `{field}`: {message}")]
    BadLimits {
        field: &'static str,
        message: &'static str,
    },
}

/// A CAN transport (SocketCAN, SLCAN) failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The interface or port could not be opened.
    #[error("cannot open CAN interface `{interface}`: {source}")]
    Open {
        interface: String,
        #[source]
        source: io::Error,
    },
    /// Reading or writing failed.
    #[error("CAN transport I/O failed during {operation}: {source}")]
    Io {
        operation: &'static str,
        #[source]
        source: io::Error,
    },
    /// The SLCAN adapter answered BELL (0x07) to a command.
    #[error("SLCAN adapter refused `{command}`")]
    AdapterRefused { command: String },
    /// The SLCAN adapter did not acknowledge a command in time.
    #[error("SLCAN adapter did not acknowledge `{command}` within {timeout_ms} ms")]
    AdapterTimeout { command: String, timeout_ms: u64 },
    /// A line from the adapter was not valid SLCAN.
    #[error("malformed SLCAN line {line:?}: {reason}")]
    MalformedLine { line: String, reason: &'static str },
    /// The frame cannot be represented on this transport.
    #[error("frame not representable: {reason}")]
    Unsupported { reason: &'static str },
}

/// A Dynamixel packet could not be built or parsed (pure codec).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// The bytes do not start with `FF FF FD 00`.
    #[error("missing header FF FF FD 00")]
    Header,
    /// The length field is impossible (below the minimum or above the cap).
    #[error("length field {length} is invalid")]
    Length { length: usize },
    /// Fewer bytes than the length field announces.
    #[error("packet truncated: {needed} bytes needed, {available} available")]
    Truncated { needed: usize, available: usize },
    /// CRC mismatch.
    #[error("CRC {received:#06x} != computed {computed:#06x}")]
    Crc { received: u16, computed: u16 },
    /// The packet is not the kind that was expected (e.g. not a status packet).
    #[error("instruction {found:#04x}, expected {expected:#04x}")]
    Instruction { found: u8, expected: u8 },
    /// Parameters do not have the layout the instruction needs.
    #[error("parameters of instruction {instruction:#04x}: {reason}")]
    Parameters {
        instruction: u8,
        reason: &'static str,
    },
    /// The packet would exceed the protocol's length field.
    #[error("packet too long: {length} bytes")]
    TooLong { length: usize },
}
