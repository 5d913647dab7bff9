//! Partner inputs: every source of the partner's skeleton behind one narrow trait
//! ([`PartnerSource`]), and the [`Ingest`] that turns what they deliver into the model's
//! partner frames.
//!
//! ```text
//! source (replay | zenoh | natnet | mxtp) --RawPartnerFrame--> Ingest --IngestedFrame-->
//!   PartnerHistory (bounded ring, shared with the engine)
//! ```
//! - A source yields [`RawPartnerFrame`]s: its own sequence number and timestamp, the
//!   injected clock's receive time, and the joints as it has them ([`RawJoints`]: SMPL-22
//!   in skeleton order, or named joints). It never blocks longer than the timeout it is given.
//! - [`Ingest`] maps named joints onto SMPL-22 (the user's joint map, else SMPL names),
//!   validates (finite, mapped, time increasing, no implausible jump, bone lengths against the
//!   calibration; a bad frame is dropped and counted by [`DropReason`]), places the partner in
//!   the robot frame and then the model frame, resamples to the model's 30 fps causally, and
//!   refits every frame onto the calibrated skeleton.
//!
//! Sources: [`ReplaySource`] (any motion file [`symoflow_motion::io::read_motion_file`]
//! reads, paced by the injected clock, optionally looped), [`ZenohPartnerSource`] (the
//! JSON skeleton message documented in [`zenoh`](self::zenoh)), [`NatNetSource`] (OptiTrack
//! Motive's NatNet stream, [`natnet`](self::natnet)) and [`MxtpSource`] (the Xsens MVN network
//! streamer, [`mxtp`](self::mxtp)). The two motion-capture sources map their skeletons onto
//! SMPL-22 with a bone preset kept as data ([`bone_map`](self::bone_map)) and report their
//! link ([`PartnerSource::link_status`]: connected, frame rate, drops by reason, latency).
//!
//! Units: metres, seconds ([`Duration`]); the robot frame is Z up, x forward; the model frame
//! is Y up (see [`symoflow_motion::frames`]).

use std::time::Duration;

pub use symoflow_drivers::Clock;

pub mod bone_map;
pub mod ingest;
pub mod link;
pub mod mxtp;
pub mod natnet;
pub mod replay;
pub mod zenoh;

pub use ingest::{
    BONE_TOLERANCE_FLOOR_M, DEFAULT_BONE_TOLERANCE, DEFAULT_CALIBRATION_FRAMES, DEFAULT_MAX_JUMP_M,
    DropCounters, DropReason, INPUT_RATE_WINDOW, Ingest, IngestConfig, IngestConfigError,
    IngestCounters, IngestedFrame, InputStats, JUMP_RESET_FRAMES, MAX_PENDING_FRAMES, MODEL_FPS,
    PartnerHistory, PartnerToRobot, Pulled,
};
pub use link::{LatencyStats, SourceLinkStatus};
pub use mxtp::{MxtpConfig, MxtpSource};
pub use natnet::{NatNetConfig, NatNetSource};
pub use replay::{ReplayOptions, ReplaySource};
pub use zenoh::{
    DEFAULT_PARTNER_KEY, PartnerDecodeError, PartnerMessage, ZenohPartnerConfig,
    ZenohPartnerSource, decode_partner_message, encode_partner_message,
};

/// One skeleton as a source delivered it, before mapping.
#[derive(Debug, Clone, PartialEq)]
pub struct RawPartnerFrame {
    /// The source's own counter (file frame index, message counter).
    pub seq: u64,
    /// The source's timestamp (file: frame / fps; zenoh: the message's stamp).
    pub source_time: Duration,
    /// The injected clock's `now()` when the frame arrived.
    pub receive_time: Duration,
    /// The joints, in the source's axes (see [`IngestConfig::up_axis`]).
    pub joints: RawJoints,
}

/// The joints of a [`RawPartnerFrame`].
// The SMPL-22 variant is ~600 bytes inline; boxing it would allocate once per source frame,
// and frames are moved only from the source to the ingest.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum RawJoints {
    /// SMPL-22 in skeleton order (positions m; rotations optional, local as
    /// [`symoflow_motion::Frame`] has them). The ingest checks rotations for finiteness but
    /// refits its own from the positions, so every source ends on the same skeleton.
    Smpl22 {
        positions: [glam::Vec3; 22],
        rotations: Option<[glam::Quat; 22]>,
    },
    /// Named joints (mapped onto SMPL-22 at ingest with the user's joint map, else SMPL names).
    Named(Vec<(String, glam::Vec3)>),
}

/// A source of the partner's skeleton.
pub trait PartnerSource: Send + std::fmt::Debug {
    /// A short name for logs and status (`replay:walk.bvh`, `zenoh:symoflow/partner/skeleton`).
    fn name(&self) -> &str;
    /// Waits at most `timeout` for the next frame. `Ok(None)`: nothing yet. `Err`: the source
    /// failed (file unreadable: fatal). A zenoh source reports decode errors as drops
    /// ([`PartnerSource::take_drops`]), not as `Err`.
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<RawPartnerFrame>, InputError>;
    /// A replay that ended (not looping) returns true; live sources never end.
    fn finished(&self) -> bool;
    /// Frames the source lost before they became frames (payloads that did not decode,
    /// sequence gaps), since the last call; [`Ingest::count_source_drops`] counts them.
    fn take_drops(&mut self) -> Vec<DropReason> {
        Vec::new()
    }
    /// A live motion-capture source's link (connected, frame rate, drops by reason, latency,
    /// reconnects), for the status; `None` for sources without one (replay, zenoh).
    fn link_status(&self) -> Option<SourceLinkStatus> {
        None
    }
}

/// A partner source that cannot deliver.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The motion file of a replay could not be read (the error names the file).
    #[error("partner replay: {0}")]
    Read(#[from] symoflow_motion::ReadError),
    /// A replay option is out of range.
    #[error("partner replay option `{key}` = {value}: {allowed}")]
    BadOption {
        key: &'static str,
        value: String,
        allowed: String,
    },
    /// A motion-capture source's config section is invalid (the error names the key).
    #[error("partner input: {0}")]
    Config(crate::config::ConfigError),
    /// A motion-capture source could not bind or join its socket.
    #[error("partner {what} at {addr}: {source}")]
    Socket {
        what: String,
        addr: String,
        #[source]
        source: std::io::Error,
    },
    /// zenoh refused (open, declare, receive) for this key.
    #[error("partner zenoh source on `{key}`: {source}")]
    Zenoh {
        key: String,
        #[source]
        source: symoflow_drivers::zenoh::ZenohError,
    },
}
