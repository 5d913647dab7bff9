//! zenoh / ROS 2: `sensor_msgs/msg/JointState` out and in, in CDR under the key
//! zenoh-bridge-ros2dds uses (so ROS 2 tools behind the bridge see it), or in the project's
//! compact encoding where ROS is not wanted.
//!
//! # Encodings
//! - **CDR** ([`encode_cdr`], [`decode_cdr`]): XCDR1 little-endian with the 4-byte
//!   encapsulation header `00 01 00 00`; `std_msgs/Header` (`builtin_interfaces/Time` sec
//!   i32, nanosec u32, frame_id string), then `name` string[], `position`, `velocity`,
//!   `effort` float64[]. Alignment counts from after the header; strings are u32 length
//!   (with NUL) + bytes + NUL; f64 elements align to 8. Layout table and hand-derived byte
//!   vectors in `cdr.rs`.
//! - **Compact** ([`encode_compact`], [`CompactEncoder`], [`CompactDecoder`]), version 1:
//!   `SYJS`, version u8, flags u8, count u16, seq u32, stamp i64 ns, names id u32
//!   (FNV-1a), then the names (only when they change and every
//!   [`DEFAULT_NAMES_EVERY`] messages, else referred to by id) and f32 values; little-endian,
//!   unpadded. 20 joints, positions only, names by id: 104 bytes.
//! - A receiver tells them apart by the first four bytes ([`JointStateEncoding::detect`]).
//!
//! # Keys
//! [`ros2dds_key`]: ROS topic `/a/b` -> `a/b`, the bridge's `namespace` prepended
//! (`/bot1` + `/joint_states` -> `bot1/joint_states`). [`compact_key`]: `symoflow/<ns>/<topic>`.
//! Defaults: commands on `/joint_command`, feedback on `/joint_states`.
//!
//! # Sessions
//! [`ZenohSessionConfig`] defaults to a peer with no listen or connect endpoints and both
//! scouting modes off: every link is explicit. Peers on loopback need no router
//! (`loopback_listener(port)` on one side, `loopback_connector(port)` on the other).
//!
//! # Who may publish
//! [`AccessControl`] (in `access.rs`): zenoh's own ACL on the session, generated from
//! per-key publisher lists (`user:`, `cert:`, `interface:`, `zid:` subjects), user /
//! password authentication ([`ZenohSessionConfig::users_file`], [`UserPassword`]), TLS
//! ([`TlsSettings`], the `tls` feature), and the refusals zenoh counted
//! ([`access_refusals`]).
//!
//! # Entry points
//! - [`ZenohJointGroup`] ([`ZenohGroupConfig`]): the [`crate::JointGroup`] over zenoh.
//!   Non-finite targets are refused before anything is sent; no feedback within
//!   `feedback_timeout_ms` is [`crate::DriverError::FeedbackTimeout`] and the stop action.
//! - Plain pub/sub for telemetry: [`ZenohPublisher`] / [`ZenohSubscriber`] (bytes),
//!   [`JointStatePublisher`] / [`JointStateSubscriber`] (either encoding), bounded queues
//!   that drop the oldest sample. Publishers send every sample in order (zenoh's `Block`
//!   congestion control, `express`): zenoh's default `Drop` would lose the newest command
//!   under load.
//!
//! The codecs and keys are always built; sessions and the group need the `zenoh` feature
//! (on by default).

mod cdr;
mod compact;
mod keys;
mod message;

#[cfg(feature = "zenoh")]
mod access;
#[cfg(feature = "zenoh")]
mod group;
#[cfg(feature = "zenoh")]
mod session;

pub use cdr::{CDR_LE_HEADER, decode_cdr, encode_cdr};
pub use compact::{
    CompactDecoder, CompactEncoder, CompactFrame, DEFAULT_NAMES_EVERY, HEADER_LEN, MAGIC, VERSION,
    decode_compact, encode_compact, names_id,
};
pub use keys::{
    COMPACT_PREFIX, DEFAULT_COMMAND_TOPIC, DEFAULT_FEEDBACK_TOPIC, KeyError, compact_key,
    ros2dds_key,
};
pub use message::{JointStateCodecError, JointStateEncoding, JointStateMessage, Stamp};

#[cfg(feature = "zenoh")]
pub use ::zenoh::Session;
#[cfg(feature = "zenoh")]
pub use access::{
    AccessControl, AccessRule, Refusals, Subject, SubjectError, TLS_BUILT, TlsSettings,
    UserPassword, access_refusals, check_users_file, parse_refusals,
};
#[cfg(feature = "zenoh")]
pub use group::{
    DEFAULT_COMMAND_VALID_MS, DEFAULT_CONNECT_TIMEOUT_MS, DEFAULT_FEEDBACK_TIMEOUT_MS,
    VALIDITY_SUFFIX, ZenohBus, ZenohGroupConfig, ZenohGroupCounters, ZenohJointConfig,
    ZenohJointGroup,
};
#[cfg(feature = "zenoh")]
pub use session::{
    DEFAULT_SUBSCRIBER_CAPACITY, JointStatePublisher, JointStateSubscriber, ReceivedJointState,
    ReceivedPayload, ZenohCallbackSubscriber, ZenohError, ZenohMode, ZenohPublisher,
    ZenohSessionConfig, ZenohSubscriber, decode_joint_state, free_loopback_port, wait_for_link,
};
