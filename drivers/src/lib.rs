//! symoflow-drivers: the robot's actuator outputs behind one narrow trait, with pure byte
//! codecs separate from the transports that carry them, and recording fakes.
//!
//! # Safety behaviour
//! **Torque is disabled on stop** (or the joints hold / damp, per `stop_action` in the
//! config), on every bus fault, and when a driver is dropped. Every target is checked before
//! any byte goes out: NaN or infinite values refuse the whole command
//! ([`DriverError::InvalidTarget`]), and no goal outside a joint's configured range is ever
//! sent (clamped and counted, or refused with [`LimitPolicy::Reject`]). A fault from the bus
//! (servo or motor silent, wrong model, hardware error, CRC error, port gone) is a typed
//! [`DriverError`] naming the joint and id, after the group was put into its safe state;
//! nothing panics on bus data. Dynamixel servos also get their Bus_Watchdog armed, so they
//! stop by themselves if the daemon dies. A robot on several buses ([`MultiGroup`]) is never
//! left half driven: a fault on one bus puts every other bus into its stop action.
//!
//! # Units
//! | quantity | unit | names |
//! |---|---|---|
//! | joint position | rad | `positions_rad`, `min_position_rad` |
//! | joint velocity | rad/s | `velocities_rad_s`, `profile_velocity_rad_s` |
//! | joint effort | N m | `torques_nm`, `efforts_nm` |
//! | timeouts, watchdog | ms | `feedback_timeout_ms`, `watchdog_ms` |
//! | Dynamixel position | ticks (4096 a turn, 2048 = centre) | `zero_offset_ticks` |
//! | ODrive (codec only) | turns, turns/s | `position_turns`, `velocity_turns_s` |
//!
//! # Packet layouts in brief
//! - **Dynamixel protocol 2.0**: `FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L
//!   CRC_H`; LEN counts INST + params + CRC; status packets carry INST 0x55 and an error byte
//!   (bit 7 = hardware alert); CRC-16 poly 0x8005, init 0, not reflected; `FF FF FD` in the
//!   params is stuffed with an extra `FD`. Sync write: `addr(2) len(2) [id data]...`; sync
//!   read: `addr(2) len(2) id...`, answered in id order.
//! - **MIT mode** (Damiao, RobStride, CyberGear-MIT), 11-bit id = motor id: q u16, dq u12,
//!   kp u12, kd u12, tau u12 packed big-end first; reply `(err<<4)|id`, q u16, dq u12, tau
//!   u12, two temperatures; `FF x7` + `FC` enable, `FD` disable, `FE` zero, `FB` clear fault.
//! - **CyberGear private**: 29-bit id = type (28-24) | data 2 (23-8) | motor id (7-0); type 1
//!   motion (torque in the id, 4 big-endian u16 in the data), 2 feedback, 3 enable, 4 stop,
//!   6 set zero.
//! - **ODrive CANSimple**: 11-bit id = `node << 5 | cmd`, little-endian f32 / i16 payloads.
//! - **SLCAN**: `t<id3><len><data>\r`, `T<id8><len><data>\r`, `O\r`, `C\r`, `S8\r`; `\r` ok,
//!   BELL error.
//!
//! # Public entry points
//! - [`JointGroup`]: connect, enable (soft start from the measured pose), send_targets,
//!   read_state, hold, damp, disable, stop. Values: [`JointTargets`], [`JointState`],
//!   [`SoftStart`], [`StopAction`], [`LimitPolicy`]; time through [`Clock`]
//!   ([`SystemClock`], [`ManualClock`]).
//! - [`Lifecycle`]: the one life cycle of every driver (state checks, fault handling, stop on
//!   drop) over a [`GroupBus`], the bus-specific half; each driver is a `Lifecycle<...Bus>`.
//! - [`FakeJointGroup`]: records every call ([`JointGroupCall`]), scriptable failures (tests).
//! - [`MockJointGroup`]: echoes commands back as state, bounded counters ([`MockCounters`])
//!   and the last command only, for running the daemon for hours without hardware.
//! - [`MultiGroup`]: several groups (one per bus) as one [`JointGroup`] in one joint order;
//!   a fault on one bus stops the others ([`DriverError::OnBus`], [`MultiGroupError`]).
//! - [`robot_file::DriverFile`]: the typed `robots/<robot>/driver.toml` ([`RobotFileError`]),
//!   converted into [`dynamixel::DynamixelConfig`] or one [`can::MitGroupConfig`] per bus.
//! - [`dynamixel::DynamixelJointGroup`] with [`dynamixel::DynamixelConfig`]; the pure codec
//!   and [`dynamixel::x_series`] control table in [`dynamixel`]; feature `emulator`:
//!   `dynamixel::DynamixelEmulator`.
//! - [`can::MitMotorGroup`] over any [`can::CanTransport`] ([`can::SocketCanTransport`],
//!   [`can::SlcanTransport`], [`can::FakeCanTransport`]); codecs [`can::mit`],
//!   [`can::cybergear`], [`can::odrive`], [`can::slcan`].
//! - [`zenoh::ZenohJointGroup`]: JointState commands and feedback over zenoh (CDR under the
//!   zenoh-bridge-ros2dds key, or the compact encoding); codecs [`zenoh::encode_cdr`],
//!   [`zenoh::encode_compact`]; key builders [`zenoh::ros2dds_key`]; plain pub/sub for
//!   telemetry. Feature `zenoh` (default) for everything that opens a session.

mod error;
mod fake;
mod joint;
mod lifecycle;

pub mod can;
pub mod dynamixel;
pub mod mock;
pub mod multi;
pub mod robot_file;
pub mod zenoh;

pub use error::{
    CodecError, DriverError, GroupState, MultiGroupError, PacketError, RobotFileError,
    TransportError,
};
pub use fake::{FakeJointGroup, FakeOperation, JointGroupCall, ScriptedFailure};
pub use joint::{
    Clock, DEFAULT_SOFT_START_DURATION_S, DEFAULT_SOFT_START_RATE_HZ, JointGroup, JointRange,
    JointState, JointTargets, LimitPolicy, ManualClock, SoftStart, StopAction, SystemClock,
};
pub use lifecycle::{GroupBus, Lifecycle};
pub use mock::{MockCounters, MockJointGroup};
pub use multi::MultiGroup;
