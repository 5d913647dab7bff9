//! NatNet wire messages, decoded: pure functions over bytes, no I/O.
//!
//! Every message is `u16 message id, u16 payload bytes` (little-endian) and the payload.
//! Layouts follow the published NatNet SDK sample client (NatNet 3.0 and later):
//!
//! | message | id | payload |
//! |---|---|---|
//! | connect / ping | 0 | client name and requested version (see [`super::encode::encode_connect`]) |
//! | server info (ping reply) | 1 | app name `char[256]`, app version `u8[4]`, NatNet version `u8[4]`; newer servers add clock Hz `u64`, data port `u16`, multicast `u8`, group `u8[4]` |
//! | request model definitions | 4 | empty |
//! | model definitions | 5 | `i32` count, then per description `i32` type (0 marker set, 1 rigid body, 2 skeleton, 3 force plate, 4 device, 5 camera, 6 asset), from 4.1 `i32` byte size, the description |
//! | frame of data | 7 | frame number, marker sets, unlabeled markers, rigid bodies, skeletons, (4.1+) assets, labeled markers, force plates, devices, suffix (timecode, timestamp, camera timestamps) |
//! | keep-alive | 10 | empty |
//!
//! From NatNet 4.1 every section of a frame (after its `i32` count) and every model
//! description (after its type) is preceded by its byte size; [`NatNetVersion`] (from the
//! server's ping reply) decides which framing a payload has.
//!
//! A rigid body or skeleton bone pose is 38 bytes: `i32` id, position `f32[3]` (m), rotation
//! quaternion `f32[4]` (x y z w), mean marker error `f32` (m), `i16` params (bit 0: tracking
//! valid). A bone's id is `skeleton_id << 16 | bone_id`; the bone id matches the bone's
//! description in the model definitions, which also names its parent (0: none).
//!
//! Decoding never panics and never allocates more than the datagram could hold: every count is
//! checked against the bytes left before anything is reserved. NaN or infinite poses and
//! timestamps are errors ([`NatNetError::NonFinite`]).

use glam::{Quat, Vec3};
use serde::Serialize;

/// Client -> server: connect / ping.
pub const NAT_CONNECT: u16 = 0;
/// Server -> client: the ping reply.
pub const NAT_SERVERINFO: u16 = 1;
/// Client -> server: a text command.
pub const NAT_REQUEST: u16 = 2;
/// Server -> client: a command's reply.
pub const NAT_RESPONSE: u16 = 3;
/// Client -> server: send the model definitions.
pub const NAT_REQUEST_MODELDEF: u16 = 4;
/// Server -> client: the model definitions.
pub const NAT_MODELDEF: u16 = 5;
/// Client -> server: send one frame.
pub const NAT_REQUEST_FRAMEOFDATA: u16 = 6;
/// Server -> client: one frame of data.
pub const NAT_FRAMEOFDATA: u16 = 7;
/// Server -> client: a log line.
pub const NAT_MESSAGESTRING: u16 = 8;
/// Client -> server: disconnect.
pub const NAT_DISCONNECT: u16 = 9;
/// Client -> server (unicast): keep streaming to me.
pub const NAT_KEEPALIVE: u16 = 10;
/// Server -> client: the request was not understood.
pub const NAT_UNRECOGNIZED_REQUEST: u16 = 100;

/// The largest UDP payload; a NatNet message cannot be longer.
pub const MAX_DATAGRAM_BYTES: usize = 65_507;
/// Bytes of one rigid-body (or bone) pose from NatNet 3.0 on.
pub const RIGID_BODY_POSE_BYTES: usize = 38;
/// Bytes of the fixed part of a server-info payload.
pub const SERVER_INFO_BYTES: usize = 264;
/// Length of the name fields of server info.
pub const NAME_BYTES: usize = 256;

/// A NatNet stream version `major.minor.build.revision`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct NatNetVersion(pub [u8; 4]);

impl NatNetVersion {
    /// `major.minor.0.0`.
    pub const fn new(major: u8, minor: u8) -> Self {
        Self([major, minor, 0, 0])
    }
    /// Major version.
    pub fn major(self) -> u8 {
        self.0[0]
    }
    /// Minor version.
    pub fn minor(self) -> u8 {
        self.0[1]
    }
    /// 4.1 and later: sections and descriptions are preceded by their byte size, and frames
    /// carry an asset section.
    pub fn sized_sections(self) -> bool {
        (self.major() == 4 && self.minor() >= 1) || self.major() > 4
    }
    /// 4.0 and later: rigid-body descriptions name their markers, the frame suffix carries a
    /// precision timestamp (as the SDK's sample client reads it).
    pub fn four(self) -> bool {
        self.major() >= 4
    }
    /// Versions this decoder reads: 3.0 and later.
    pub fn supported(self) -> bool {
        self.major() >= 3
    }
}

impl std::fmt::Display for NatNetVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [a, b, c, d] = self.0;
        write!(f, "{a}.{b}.{c}.{d}")
    }
}

/// A datagram that is not a valid NatNet message of the expected shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NatNetError {
    /// Shorter than the 4-byte message header.
    #[error("datagram of {len} bytes has no 4-byte NatNet header")]
    NoHeader { len: usize },
    /// Longer than any UDP datagram.
    #[error("datagram of {len} bytes is over the {MAX_DATAGRAM_BYTES}-byte UDP limit")]
    Oversized { len: usize },
    /// The payload ends inside a field.
    #[error("{what} at byte {offset} needs {need} bytes, {available} left")]
    Truncated {
        what: &'static str,
        offset: usize,
        need: usize,
        available: usize,
    },
    /// A count is negative or promises more items than the bytes left could hold.
    #[error("{what} count {count} at byte {offset} does not fit the {available} bytes left")]
    BadCount {
        what: &'static str,
        count: i64,
        offset: usize,
        available: usize,
    },
    /// A string runs to the end of the payload without its terminating NUL.
    #[error("{what} at byte {offset} has no terminating NUL")]
    Unterminated { what: &'static str, offset: usize },
    /// A 4.1 section's declared byte size differs from what its items took.
    #[error("{what} declares {declared} bytes, its items take {parsed}")]
    SectionSize {
        what: &'static str,
        declared: i64,
        parsed: usize,
    },
    /// A server speaking a NatNet version this decoder does not read.
    #[error("NatNet {version} is not supported (3.0 and later are)")]
    UnsupportedVersion { version: NatNetVersion },
    /// A model description of a type this decoder does not know (before 4.1 it cannot be
    /// skipped).
    #[error("unknown model description type {kind} at byte {offset}")]
    UnknownDescription { kind: i32, offset: usize },
    /// The message is another one than the decoder expects.
    #[error("message id {id}, expected {expected}")]
    WrongMessage { id: u16, expected: u16 },
    /// A pose or timestamp is NaN or infinite.
    #[error("{what} is not finite")]
    NonFinite { what: &'static str },
    /// Bytes left over after the message's last field.
    #[error("{extra} bytes after the end of {what}")]
    TrailingBytes { what: &'static str, extra: usize },
}

impl NatNetError {
    /// A short snake_case name per variant, for drop counters by reason.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::NoHeader { .. } => "no_header",
            Self::Oversized { .. } => "oversized",
            Self::Truncated { .. } => "truncated",
            Self::BadCount { .. } => "bad_count",
            Self::Unterminated { .. } => "unterminated_string",
            Self::SectionSize { .. } => "section_size",
            Self::UnsupportedVersion { .. } => "unsupported_version",
            Self::UnknownDescription { .. } => "unknown_description",
            Self::WrongMessage { .. } => "wrong_message",
            Self::NonFinite { .. } => "non_finite",
            Self::TrailingBytes { .. } => "trailing_bytes",
        }
    }
}

/// The server's ping reply.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServerInfo {
    /// The server application (`Motive`).
    pub app_name: String,
    /// The application's version.
    pub app_version: [u8; 4],
    /// The NatNet version it streams: decides the framing.
    pub natnet_version: NatNetVersion,
    /// Ticks per second of the camera timestamps in frames (newer servers).
    pub clock_hz: Option<u64>,
    /// The data port it streams to (newer servers).
    pub data_port: Option<u16>,
    /// Whether it streams multicast (newer servers).
    pub multicast: Option<bool>,
    /// Its multicast group (newer servers).
    pub multicast_group: Option<[u8; 4]>,
}

/// One rigid body's or skeleton bone's pose in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RigidBodyPose {
    /// The id as sent (bones: `skeleton_id << 16 | bone_id`).
    pub id: i32,
    /// Position, m (Motive's axes and, for bones, local or global as Motive is set).
    pub position: Vec3,
    /// Rotation.
    pub rotation: Quat,
    /// Mean marker error, m.
    pub mean_error: f32,
    /// Params bit 0: the solver tracked it this frame.
    pub tracking_valid: bool,
}

impl RigidBodyPose {
    /// The bone id (low 16 bits of the id).
    pub fn bone_id(&self) -> i32 {
        self.id & 0xffff
    }
}

/// One skeleton in a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SkeletonPose {
    /// The skeleton's id (matches its description).
    pub id: i32,
    /// Its bones.
    pub bones: Vec<RigidBodyPose>,
}

/// A named set of marker positions in a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerSet {
    pub name: String,
    pub markers: Vec<Vec3>,
}

/// A labeled marker in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LabeledMarker {
    /// `model_id << 16 | marker_id`.
    pub id: i32,
    pub position: Vec3,
    pub size: f32,
    pub params: i16,
    pub residual: f32,
}

/// One frame of data.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameOfData {
    pub frame_number: i32,
    pub marker_sets: Vec<MarkerSet>,
    pub unlabeled_markers: Vec<Vec3>,
    pub rigid_bodies: Vec<RigidBodyPose>,
    pub skeletons: Vec<SkeletonPose>,
    /// Assets (4.1+), counted, not decoded.
    pub asset_count: usize,
    pub labeled_markers: Vec<LabeledMarker>,
    /// Force plates and devices, counted, not decoded.
    pub force_plate_count: usize,
    pub device_count: usize,
    pub timecode: u32,
    pub timecode_sub: u32,
    /// Seconds since the server started streaming (its own clock).
    pub timestamp_s: f64,
    /// Server clock ticks (see [`ServerInfo::clock_hz`]) at the cameras' mid-exposure.
    pub camera_mid_exposure: u64,
    /// Server clock ticks when the camera data arrived.
    pub camera_data_received: u64,
    /// Server clock ticks when this frame was sent.
    pub transmit: u64,
    /// Precision timestamp (4.0+): seconds and fraction.
    pub precision_timestamp: Option<(u32, u32)>,
    /// Params: bit 0 recording, bit 1 tracked models changed (ask for the definitions again).
    pub params: i16,
}

impl FrameOfData {
    /// The server re-defined its models: the definitions held are stale.
    pub fn tracked_models_changed(&self) -> bool {
        self.params & 0x02 != 0
    }
}

/// A skeleton bone's description.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoneDescription {
    pub name: String,
    /// The bone id (matches [`RigidBodyPose::bone_id`]).
    pub id: i32,
    /// The parent bone's id; 0 (or the bone's own id, or one not in the skeleton): a root.
    pub parent_id: i32,
    /// Offset from the parent at rest, m.
    pub offset: Vec3,
}

/// A skeleton's description.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SkeletonDescription {
    pub name: String,
    pub id: i32,
    pub bones: Vec<BoneDescription>,
}

/// What the model definitions hold (skeletons in full, the others by name or count).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct ModelDefinitions {
    /// Marker set names.
    pub marker_sets: Vec<String>,
    /// Rigid bodies (bones' layout: name, id, parent, offset).
    pub rigid_bodies: Vec<BoneDescription>,
    pub skeletons: Vec<SkeletonDescription>,
    /// Force plates, devices, cameras and assets, counted.
    pub other_count: usize,
}

/// A decoded message from a server.
#[derive(Debug, Clone, PartialEq)]
pub enum ServerMessage {
    ServerInfo(ServerInfo),
    ModelDefinitions(ModelDefinitions),
    Frame(FrameOfData),
    /// A command reply or log line (text, or a 4-byte code shown as a number).
    Text {
        id: u16,
        text: String,
    },
    /// A message id this client does not act on.
    Other {
        id: u16,
    },
}

/// A bounds-checked little-endian reader over one payload.
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }
    pub(crate) fn pos(&self) -> usize {
        self.pos
    }
    pub(crate) fn left(&self) -> usize {
        self.buf.len() - self.pos
    }
    pub(crate) fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], NatNetError> {
        if self.left() < n {
            return Err(NatNetError::Truncated {
                what,
                offset: self.pos,
                need: n,
                available: self.left(),
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], NatNetError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8, NatNetError> {
        Ok(self.array::<1>(what)?[0])
    }
    pub(crate) fn i16(&mut self, what: &'static str) -> Result<i16, NatNetError> {
        Ok(i16::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, NatNetError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn i32(&mut self, what: &'static str) -> Result<i32, NatNetError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, NatNetError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u64(&mut self, what: &'static str) -> Result<u64, NatNetError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn f32(&mut self, what: &'static str) -> Result<f32, NatNetError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, NatNetError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn vec3(&mut self, what: &'static str) -> Result<Vec3, NatNetError> {
        Ok(Vec3::new(self.f32(what)?, self.f32(what)?, self.f32(what)?))
    }
    fn quat_xyzw(&mut self, what: &'static str) -> Result<Quat, NatNetError> {
        let (x, y, z, w) = (
            self.f32(what)?,
            self.f32(what)?,
            self.f32(what)?,
            self.f32(what)?,
        );
        Ok(Quat::from_xyzw(x, y, z, w))
    }
    /// A NUL-terminated string (lossy UTF-8).
    fn cstr(&mut self, what: &'static str) -> Result<String, NatNetError> {
        let rest = &self.buf[self.pos..];
        let end = rest
            .iter()
            .position(|b| *b == 0)
            .ok_or(NatNetError::Unterminated {
                what,
                offset: self.pos,
            })?;
        let s = String::from_utf8_lossy(&rest[..end]).into_owned();
        self.pos += end + 1;
        Ok(s)
    }
    /// A count whose every item takes at least `min_item_bytes`: checked against the bytes left
    /// so that nothing is reserved beyond what the payload can hold.
    pub(crate) fn count(
        &mut self,
        what: &'static str,
        min_item_bytes: usize,
    ) -> Result<usize, NatNetError> {
        let offset = self.pos;
        let n = self.i32(what)?;
        let bad = NatNetError::BadCount {
            what,
            count: i64::from(n),
            offset,
            available: self.left(),
        };
        let n = usize::try_from(n).map_err(|_| bad.clone())?;
        if n.saturating_mul(min_item_bytes.max(1)) > self.left() {
            return Err(bad);
        }
        Ok(n)
    }
    /// A 4.1 section size: checked against the bytes left.
    fn section_size(&mut self, what: &'static str) -> Result<usize, NatNetError> {
        let offset = self.pos;
        let n = self.i32(what)?;
        let bad = NatNetError::BadCount {
            what,
            count: i64::from(n),
            offset,
            available: self.left(),
        };
        let n = usize::try_from(n).map_err(|_| bad.clone())?;
        if n > self.left() {
            return Err(bad);
        }
        Ok(n)
    }
}

/// Splits a datagram into its message id and payload. The payload is what the header's byte
/// count says; a header promising more than the datagram holds is [`NatNetError::Truncated`],
/// bytes past it are ignored (some servers pad).
pub fn split_message(datagram: &[u8]) -> Result<(u16, &[u8]), NatNetError> {
    if datagram.len() > MAX_DATAGRAM_BYTES {
        return Err(NatNetError::Oversized {
            len: datagram.len(),
        });
    }
    let mut r = Reader::new(datagram);
    let (id, n) = match (r.u16("message id"), r.u16("byte count")) {
        (Ok(id), Ok(n)) => (id, usize::from(n)),
        _ => {
            return Err(NatNetError::NoHeader {
                len: datagram.len(),
            });
        }
    };
    Ok((id, r.take(n, "payload")?))
}

/// Decodes a datagram from a server. `version` is the server's NatNet version (from its
/// ping reply): frames and model definitions need it; the ping reply itself does not.
pub fn decode_server_message(
    datagram: &[u8],
    version: Option<NatNetVersion>,
) -> Result<ServerMessage, NatNetError> {
    let (id, payload) = split_message(datagram)?;
    let need_version = |v: Option<NatNetVersion>| {
        v.ok_or(NatNetError::UnsupportedVersion {
            version: NatNetVersion([0; 4]),
        })
    };
    Ok(match id {
        NAT_SERVERINFO => ServerMessage::ServerInfo(decode_server_info(payload)?),
        NAT_MODELDEF => ServerMessage::ModelDefinitions(decode_model_definitions(
            payload,
            need_version(version)?,
        )?),
        NAT_FRAMEOFDATA => ServerMessage::Frame(decode_frame(payload, need_version(version)?)?),
        NAT_RESPONSE | NAT_MESSAGESTRING => {
            let text = if id == NAT_RESPONSE && payload.len() == 4 {
                i32::from_le_bytes([payload[0], payload[1], payload[2], payload[3]]).to_string()
            } else {
                let end = payload
                    .iter()
                    .position(|b| *b == 0)
                    .unwrap_or(payload.len());
                String::from_utf8_lossy(&payload[..end]).into_owned()
            };
            ServerMessage::Text { id, text }
        }
        other => ServerMessage::Other { id: other },
    })
}

/// The payload of a server-info message (the ping reply).
pub fn decode_server_info(payload: &[u8]) -> Result<ServerInfo, NatNetError> {
    let mut r = Reader::new(payload);
    let name = r.take(NAME_BYTES, "application name")?;
    let end = name.iter().position(|b| *b == 0).unwrap_or(name.len());
    let app_name = String::from_utf8_lossy(&name[..end]).into_owned();
    let app_version = r.array::<4>("application version")?;
    let natnet_version = NatNetVersion(r.array::<4>("NatNet version")?);
    // The tail newer servers send: all of it or none.
    let (clock_hz, data_port, multicast, multicast_group) = if r.left() >= 15 {
        (
            Some(r.u64("clock frequency")?),
            Some(r.u16("data port")?),
            Some(r.u8("multicast flag")? != 0),
            Some(r.array::<4>("multicast group")?),
        )
    } else {
        (None, None, None, None)
    };
    Ok(ServerInfo {
        app_name,
        app_version,
        natnet_version,
        clock_hz,
        data_port,
        multicast,
        multicast_group,
    })
}

fn finite_vec(v: Vec3, what: &'static str) -> Result<Vec3, NatNetError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(NatNetError::NonFinite { what })
    }
}

fn rigid_body_pose(r: &mut Reader<'_>, what: &'static str) -> Result<RigidBodyPose, NatNetError> {
    let id = r.i32(what)?;
    let position = r.vec3(what)?;
    let rotation = r.quat_xyzw(what)?;
    let mean_error = r.f32(what)?;
    let params = r.i16(what)?;
    Ok(RigidBodyPose {
        id,
        position,
        rotation,
        mean_error,
        tracking_valid: params & 0x01 != 0,
    })
}

/// Runs `body` over one section: from 4.1 the section's byte size is read first and checked
/// against what `body` consumed.
fn section<T>(
    r: &mut Reader<'_>,
    version: NatNetVersion,
    what: &'static str,
    body: impl FnOnce(&mut Reader<'_>) -> Result<T, NatNetError>,
) -> Result<T, NatNetError> {
    if !version.sized_sections() {
        return body(r);
    }
    let declared = r.section_size(what)?;
    let start = r.pos();
    let out = body(r)?;
    let parsed = r.pos() - start;
    if parsed != declared {
        return Err(NatNetError::SectionSize {
            what,
            declared: declared as i64,
            parsed,
        });
    }
    Ok(out)
}

/// The payload of a frame-of-data message.
pub fn decode_frame(payload: &[u8], version: NatNetVersion) -> Result<FrameOfData, NatNetError> {
    if !version.supported() {
        return Err(NatNetError::UnsupportedVersion { version });
    }
    let mut r = Reader::new(payload);
    let frame_number = r.i32("frame number")?;

    // Marker sets: name (at least its NUL) and a count each.
    let n = r.count("marker set", 5)?;
    let marker_sets = section(&mut r, version, "marker set section", |r| {
        let mut sets = Vec::with_capacity(n);
        for _ in 0..n {
            let name = r.cstr("marker set name")?;
            let m = r.count("marker", 12)?;
            let mut markers = Vec::with_capacity(m);
            for _ in 0..m {
                markers.push(r.vec3("marker position")?);
            }
            sets.push(MarkerSet { name, markers });
        }
        Ok(sets)
    })?;

    let n = r.count("unlabeled marker", 12)?;
    let unlabeled_markers = section(&mut r, version, "unlabeled marker section", |r| {
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push(r.vec3("unlabeled marker")?);
        }
        Ok(v)
    })?;

    let n = r.count("rigid body", RIGID_BODY_POSE_BYTES)?;
    let rigid_bodies = section(&mut r, version, "rigid body section", |r| {
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push(rigid_body_pose(r, "rigid body")?);
        }
        Ok(v)
    })?;

    let n = r.count("skeleton", 8)?;
    let skeletons = section(&mut r, version, "skeleton section", |r| {
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            let id = r.i32("skeleton id")?;
            let b = r.count("bone", RIGID_BODY_POSE_BYTES)?;
            let mut bones = Vec::with_capacity(b);
            for _ in 0..b {
                let bone = rigid_body_pose(r, "bone")?;
                finite_vec(bone.position, "bone position")?;
                if !bone.rotation.is_finite() {
                    return Err(NatNetError::NonFinite {
                        what: "bone rotation",
                    });
                }
                bones.push(bone);
            }
            v.push(SkeletonPose { id, bones });
        }
        Ok(v)
    })?;

    let asset_count = if version.sized_sections() {
        let n = r.count("asset", 12)?;
        section(&mut r, version, "asset section", |r| {
            for _ in 0..n {
                r.i32("asset id")?;
                let b = r.count("asset rigid body", RIGID_BODY_POSE_BYTES)?;
                r.take(b * RIGID_BODY_POSE_BYTES, "asset rigid bodies")?;
                let m = r.count("asset marker", 26)?;
                r.take(m * 26, "asset markers")?;
            }
            Ok(n)
        })?
    } else {
        0
    };

    let n = r.count("labeled marker", 26)?;
    let labeled_markers = section(&mut r, version, "labeled marker section", |r| {
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push(LabeledMarker {
                id: r.i32("labeled marker id")?,
                position: r.vec3("labeled marker position")?,
                size: r.f32("labeled marker size")?,
                params: r.i16("labeled marker params")?,
                residual: r.f32("labeled marker residual")?,
            });
        }
        Ok(v)
    })?;

    // Force plates and devices share a layout: id, channels, per channel frames of f32.
    let analog = |r: &mut Reader<'_>, what: &'static str| -> Result<usize, NatNetError> {
        let n = r.count(what, 8)?;
        section(r, version, what, |r| {
            for _ in 0..n {
                r.i32("analog id")?;
                let ch = r.count("analog channel", 4)?;
                for _ in 0..ch {
                    let f = r.count("analog frame", 4)?;
                    r.take(f * 4, "analog frames")?;
                }
            }
            Ok(n)
        })
    };
    let force_plate_count = analog(&mut r, "force plate")?;
    let device_count = analog(&mut r, "device")?;

    let timecode = r.u32("timecode")?;
    let timecode_sub = r.u32("timecode sub")?;
    let timestamp_s = r.f64("timestamp")?;
    if !timestamp_s.is_finite() {
        return Err(NatNetError::NonFinite { what: "timestamp" });
    }
    let camera_mid_exposure = r.u64("mid-exposure timestamp")?;
    let camera_data_received = r.u64("data-received timestamp")?;
    let transmit = r.u64("transmit timestamp")?;
    let precision_timestamp = if version.four() {
        Some((r.u32("precision seconds")?, r.u32("precision fraction")?))
    } else {
        None
    };
    let params = r.i16("frame params")?;
    // The SDK's C sample writes a 4-byte end-of-data tag; accept it, or nothing.
    match r.left() {
        0 | 4 => {}
        extra => {
            return Err(NatNetError::TrailingBytes {
                what: "frame",
                extra,
            });
        }
    }
    Ok(FrameOfData {
        frame_number,
        marker_sets,
        unlabeled_markers,
        rigid_bodies,
        skeletons,
        asset_count,
        labeled_markers,
        force_plate_count,
        device_count,
        timecode,
        timecode_sub,
        timestamp_s,
        camera_mid_exposure,
        camera_data_received,
        transmit,
        precision_timestamp,
        params,
    })
}

fn rigid_body_description(
    r: &mut Reader<'_>,
    version: NatNetVersion,
) -> Result<BoneDescription, NatNetError> {
    let name = r.cstr("rigid body name")?;
    let id = r.i32("rigid body id")?;
    let parent_id = r.i32("parent id")?;
    let offset = r.vec3("offset")?;
    let m = r.count("rigid body marker", 16)?;
    r.take(m * 16, "rigid body marker offsets and labels")?;
    if version.four() {
        for _ in 0..m {
            r.cstr("rigid body marker name")?;
        }
    }
    Ok(BoneDescription {
        name,
        id,
        parent_id,
        offset,
    })
}

/// The payload of a model-definitions message.
pub fn decode_model_definitions(
    payload: &[u8],
    version: NatNetVersion,
) -> Result<ModelDefinitions, NatNetError> {
    if !version.supported() {
        return Err(NatNetError::UnsupportedVersion { version });
    }
    let mut r = Reader::new(payload);
    let n = r.count("description", 4)?;
    let mut out = ModelDefinitions::default();
    for _ in 0..n {
        let type_offset = r.pos();
        let kind = r.i32("description type")?;
        let sized = if version.sized_sections() {
            let size = r.section_size("description size")?;
            Some((size, r.pos()))
        } else {
            None
        };
        match kind {
            0 => {
                out.marker_sets.push(r.cstr("marker set name")?);
                let m = r.count("marker name", 1)?;
                for _ in 0..m {
                    r.cstr("marker name")?;
                }
            }
            1 => out
                .rigid_bodies
                .push(rigid_body_description(&mut r, version)?),
            2 => {
                let name = r.cstr("skeleton name")?;
                let id = r.i32("skeleton id")?;
                // A bone description is at least 29 bytes (empty name, ids, offset, count).
                let b = r.count("bone description", 29)?;
                let mut bones = Vec::with_capacity(b);
                for _ in 0..b {
                    let bone = rigid_body_description(&mut r, version)?;
                    finite_vec(bone.offset, "bone offset")?;
                    bones.push(bone);
                }
                out.skeletons.push(SkeletonDescription { name, id, bones });
            }
            _ if sized.is_some() => {
                // Known or not, 4.1 says how long it is.
                if let Some((size, _)) = sized {
                    r.take(size, "description")?;
                }
                out.other_count += 1;
                continue;
            }
            3 => {
                r.i32("force plate id")?;
                r.cstr("force plate serial")?;
                // width, length, origin, 12x12 calibration, 4 corners, plate type, data type.
                r.take(4 * (2 + 3 + 144 + 12) + 8, "force plate geometry")?;
                let c = r.count("force plate channel", 1)?;
                for _ in 0..c {
                    r.cstr("force plate channel name")?;
                }
                out.other_count += 1;
            }
            4 => {
                r.i32("device id")?;
                r.cstr("device name")?;
                r.cstr("device serial")?;
                r.take(8, "device types")?;
                let c = r.count("device channel", 1)?;
                for _ in 0..c {
                    r.cstr("device channel name")?;
                }
                out.other_count += 1;
            }
            5 => {
                r.cstr("camera name")?;
                r.take(28, "camera pose")?;
                out.other_count += 1;
            }
            kind => {
                return Err(NatNetError::UnknownDescription {
                    kind,
                    offset: type_offset,
                });
            }
        }
        if let Some((size, start)) = sized {
            let parsed = r.pos() - start;
            if parsed != size {
                return Err(NatNetError::SectionSize {
                    what: "description",
                    declared: size as i64,
                    parsed,
                });
            }
        }
    }
    if r.left() > 0 {
        return Err(NatNetError::TrailingBytes {
            what: "model definitions",
            extra: r.left(),
        });
    }
    Ok(out)
}

/// Which frame Motive streams skeleton bones in.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum BonePoses {
    /// Every bone in world coordinates (Motive's "Skeleton Coordinates: Global").
    Global,
    /// Each bone relative to its parent (Motive's "Local"): composed down the hierarchy.
    Local,
}

/// Global positions of a skeleton's bones, named, in the order of its description. Local
/// poses are composed parent to child (`p = p_parent + q_parent * p_local`,
/// `q = q_parent * q_local`). A bone of the description missing from the frame, a parent
/// cycle, or a bone not tracked while `require_tracked` is an error naming the bone.
pub fn bone_positions(
    description: &SkeletonDescription,
    pose: &SkeletonPose,
    poses: BonePoses,
    require_tracked: bool,
) -> Result<Vec<(String, Vec3)>, BoneError> {
    let n = description.bones.len();
    let find = |id: i32| {
        description
            .bones
            .iter()
            .position(|b| b.id & 0xffff == id & 0xffff)
    };
    // The frame's pose of each described bone.
    let mut local: Vec<(Vec3, Quat)> = Vec::with_capacity(n);
    for bone in &description.bones {
        let p = pose
            .bones
            .iter()
            .find(|p| p.bone_id() == bone.id & 0xffff)
            .ok_or_else(|| BoneError::Missing(bone.name.clone()))?;
        if require_tracked && !p.tracking_valid {
            return Err(BoneError::NotTracked(bone.name.clone()));
        }
        local.push((p.position, p.rotation.normalize()));
    }
    if poses == BonePoses::Global {
        return Ok(description
            .bones
            .iter()
            .zip(&local)
            .map(|(b, (p, _))| (b.name.clone(), *p))
            .collect());
    }
    let parent: Vec<Option<usize>> = description
        .bones
        .iter()
        .map(|b| {
            find(b.parent_id).filter(|_| b.parent_id & 0xffff != b.id & 0xffff && b.parent_id != 0)
        })
        .collect();
    let mut global: Vec<Option<(Vec3, Quat)>> = vec![None; n];
    for start in 0..n {
        // Walk up to a resolved ancestor or a root, then resolve back down.
        let mut chain = Vec::new();
        let mut at = Some(start);
        while let Some(i) = at {
            if global[i].is_some() {
                break;
            }
            if chain.len() > n {
                return Err(BoneError::Cycle(description.bones[start].name.clone()));
            }
            chain.push(i);
            at = parent[i];
        }
        for &i in chain.iter().rev() {
            let (lp, lq) = local[i];
            global[i] = Some(match parent[i].and_then(|p| global[p]) {
                Some((pp, pq)) => (pp + pq * lp, pq * lq),
                None => (lp, lq),
            });
        }
    }
    Ok(description
        .bones
        .iter()
        .zip(global)
        .map(|(b, g)| (b.name.clone(), g.map_or(Vec3::NAN, |g| g.0)))
        .collect())
}

/// Why a skeleton's frame could not be turned into bone positions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoneError {
    #[error("bone {0} of the description is not in the frame")]
    Missing(String),
    #[error("bone {0} is not tracked in this frame")]
    NotTracked(String),
    #[error("bone {0}'s parents form a cycle")]
    Cycle(String),
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn reader_counts_cannot_promise_more_than_the_bytes_left() {
        let mut b = i32::MAX.to_le_bytes().to_vec();
        b.extend([0u8; 40]);
        let e = Reader::new(&b).count("bone", 38).unwrap_err();
        assert!(matches!(e, NatNetError::BadCount { count, .. } if count == i64::from(i32::MAX)));
        let e = Reader::new(&(-1i32).to_le_bytes())
            .count("x", 1)
            .unwrap_err();
        assert_eq!(e.kind(), "bad_count");
        let mut ok = 1i32.to_le_bytes().to_vec();
        ok.extend([0u8; 38]);
        assert_eq!(Reader::new(&ok).count("bone", 38).unwrap(), 1);
    }

    #[test]
    fn header_shorter_or_longer_than_the_datagram() {
        assert_eq!(
            split_message(&[7, 0]).unwrap_err(),
            NatNetError::NoHeader { len: 2 }
        );
        assert_eq!(
            split_message(&[7, 0, 3, 0, 1]).unwrap_err().kind(),
            "truncated"
        );
        let (id, p) = split_message(&[7, 0, 1, 0, 9, 9]).unwrap();
        assert_eq!((id, p), (7, &[9u8][..]));
        let big = vec![0u8; MAX_DATAGRAM_BYTES + 1];
        assert_eq!(split_message(&big).unwrap_err().kind(), "oversized");
    }

    #[test]
    fn versions_decide_the_framing() {
        assert!(!NatNetVersion::new(3, 1).sized_sections());
        assert!(!NatNetVersion::new(4, 0).sized_sections());
        assert!(NatNetVersion::new(4, 1).sized_sections());
        assert!(NatNetVersion::new(5, 0).sized_sections());
        assert!(!NatNetVersion::new(2, 10).supported());
        assert_eq!(NatNetVersion([4, 1, 0, 2]).to_string(), "4.1.0.2");
    }

    fn skeleton(parents: &[i32]) -> SkeletonDescription {
        SkeletonDescription {
            name: "S".into(),
            id: 1,
            bones: parents
                .iter()
                .enumerate()
                .map(|(i, p)| BoneDescription {
                    name: format!("b{}", i + 1),
                    id: i as i32 + 1,
                    parent_id: *p,
                    offset: Vec3::ZERO,
                })
                .collect(),
        }
    }

    fn pose(n: usize, p: Vec3, q: Quat) -> SkeletonPose {
        SkeletonPose {
            id: 1,
            bones: (0..n)
                .map(|i| RigidBodyPose {
                    id: (1 << 16) | (i as i32 + 1),
                    position: p,
                    rotation: q,
                    mean_error: 0.0,
                    tracking_valid: true,
                })
                .collect(),
        }
    }

    #[test]
    fn local_poses_compose_down_the_hierarchy() {
        // A chain b1 <- b2 <- b3, each 1 m along its parent's x, each turned 90 deg about z.
        let d = skeleton(&[0, 1, 2]);
        let q = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let p = pose(3, Vec3::X, q);
        let g = bone_positions(&d, &p, BonePoses::Local, true).unwrap();
        assert!((g[0].1 - Vec3::X).length() < 1e-6);
        assert!((g[1].1 - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-6);
        assert!((g[2].1 - Vec3::new(0.0, 1.0, 0.0)).length() < 1e-6);
        let g = bone_positions(&d, &p, BonePoses::Global, true).unwrap();
        assert!(g.iter().all(|(_, v)| *v == Vec3::X));
    }

    #[test]
    fn missing_untracked_and_cyclic_bones_are_named() {
        let d = skeleton(&[0, 1]);
        let p = pose(1, Vec3::ZERO, Quat::IDENTITY);
        assert_eq!(
            bone_positions(&d, &p, BonePoses::Global, true).unwrap_err(),
            BoneError::Missing("b2".into())
        );
        let mut p = pose(2, Vec3::ZERO, Quat::IDENTITY);
        p.bones[1].tracking_valid = false;
        assert_eq!(
            bone_positions(&d, &p, BonePoses::Global, true).unwrap_err(),
            BoneError::NotTracked("b2".into())
        );
        assert!(bone_positions(&d, &p, BonePoses::Global, false).is_ok());
        let d = skeleton(&[2, 1]);
        let p = pose(2, Vec3::X, Quat::IDENTITY);
        assert!(matches!(
            bone_positions(&d, &p, BonePoses::Local, true),
            Err(BoneError::Cycle(_))
        ));
    }
}
