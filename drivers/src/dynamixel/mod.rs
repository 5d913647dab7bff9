//! Dynamixel protocol 2.0: the pure codec, the X-series control table, per-joint unit
//! conversion, the joint-group driver over `dynamixel2`, and (feature `emulator`) a servo
//! emulator for tests.

mod codec;
mod control_table;
mod driver;
#[cfg(any(test, feature = "emulator"))]
mod emulator;
mod units;

pub use codec::{
    BROADCAST_ID, DecodeStep, HEADER, InstructionPacket, MAX_BODY_LEN, RawPacket, ReadRequest,
    StatusPacket, SyncReadRequest, SyncWriteRequest, WriteRequest, crc16, decode_packet,
    encode_instruction, encode_status, instruction, parse_instruction, parse_read_params,
    parse_status, parse_sync_read_params, parse_sync_write_params, parse_write_params, read_params,
    status_error, status_from_raw, stuff, sync_read_params, sync_write_params, unstuff,
    write_params,
};
pub use control_table::{Register, x_series};
pub use driver::{
    DEFAULT_BAUD_RATE, DEFAULT_READ_RETRIES, DEFAULT_WATCHDOG_MS, DynamixelBus, DynamixelConfig,
    DynamixelJointGroup,
};
#[cfg(any(test, feature = "emulator"))]
pub use emulator::{DynamixelEmulator, EmulatorCounters, Misbehaviour};
pub use units::{DEFAULT_MODEL_NUMBER, DEFAULT_TORQUE_CONSTANT_NM_PER_A, DynamixelJointConfig};
