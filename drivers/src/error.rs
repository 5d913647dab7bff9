//! The errors of every driver, codec and transport in this crate.
//!
//! Each variant carries the fields an operator needs to find the fault on the robot (joint
//! name, servo or motor id, register, the value that was refused) instead of a formatted string.

use std::io;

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
    /// A fault put the group into its safe state; `enable` (or `connect`) is needed again.
    Faulted,
}

impl DriverError {
    /// A refusal, not a fault: the command was rejected before anything was sent, so the
    /// previous goal still stands and the group need not enter its safe state.
    pub fn is_refusal(&self) -> bool {
        matches!(
            self,
            DriverError::InvalidTarget { .. }
                | DriverError::TargetOutOfRange { .. }
                | DriverError::TargetCount { .. }
                | DriverError::NotEnabled { .. }
                | DriverError::Config { .. }
        )
    }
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
