//! symoflow-drivers: actuator outputs behind narrow traits, with recording fakes.
//! (Full module doc is written at the end of the drivers issue.)

mod error;
mod fake;
mod joint;

pub mod can;
pub mod dynamixel;

pub use error::{CodecError, DriverError, GroupState, PacketError, TransportError};
pub use fake::{FakeJointGroup, FakeOperation, JointGroupCall, ScriptedFailure};
pub use joint::{
    Clock, DEFAULT_SOFT_START_DURATION_S, DEFAULT_SOFT_START_RATE_HZ, JointGroup, JointRange,
    JointState, JointTargets, LimitPolicy, ManualClock, SoftStart, StopAction, SystemClock,
};
