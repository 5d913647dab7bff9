//! CAN actuators: pure codecs for MIT-mode motors, the CyberGear private protocol and ODrive
//! CANSimple; transports behind [`CanTransport`] (SocketCAN, SLCAN, an in-memory fake); and a
//! MIT-mode motor group behind the [`JointGroup`](crate::JointGroup) trait.

mod frame;
mod motor_group;
mod slcan_impl;
mod socketcan_transport;
mod transport;

/// CyberGear private protocol codec.
pub mod cybergear;
/// MIT-mode codec (Damiao, RobStride, CyberGear-MIT).
pub mod mit;
/// ODrive CANSimple codec.
pub mod odrive;
/// SLCAN line codec and transport.
pub mod slcan {
    pub use super::slcan_impl::{
        BELL, CLOSE, DEFAULT_COMMAND_TIMEOUT_MS, OPEN, SlcanDecoder, SlcanEvent, SlcanTransport,
        bitrate_command, decode_line, encode_frame,
    };
}

pub use frame::{CanFrame, CanId, MAX_EXTENDED_ID, MAX_STANDARD_ID};
pub use motor_group::{
    DEFAULT_DAMP_KD, DEFAULT_FEEDBACK_TIMEOUT_MS, DEFAULT_KD, DEFAULT_KP, MitBus, MitGroupConfig,
    MitMotorConfig, MitMotorGroup,
};
pub use slcan_impl::SlcanTransport;
pub use socketcan_transport::{SocketCanTransport, from_socketcan, to_socketcan};
pub use transport::{CanResponder, CanTransport, FakeCanTransport};
