//! OptiTrack NatNet (Motive's data stream) as a partner source: the client half of the
//! protocol over UDP, unicast or multicast.
//!
//! - **Handshake**: the client pings the server's command port (1510) from its command
//!   socket; the ping reply names the server's NatNet version, which decides the framing of
//!   every later message ([`decode::NatNetVersion`]). It then asks for the model definitions
//!   (skeleton names, bone names and parents) and asks again whenever a frame says the tracked
//!   models changed.
//! - **Data**: multicast: frames arrive on the data port (1511) from the group (239.255.42.99),
//!   joined on `local`; unicast: the server sends them to the command socket, which sends a
//!   keep-alive every second so the server keeps streaming.
//! - **Frames**: one skeleton (the configured one, else the first described one in the frame)
//!   becomes one [`RawPartnerFrame`]: its bones, composed to world positions when Motive sends
//!   local poses ([`decode::bone_positions`]), mapped onto SMPL-22 by a bone preset
//!   ([`crate::input::bone_map`], `motive` by default), turned Y up, timed by the frame's
//!   timestamp on a timeline that survives a server restart ([`crate::input::link::Timeline`]).
//! - **Reconnect**: no datagram for `link_timeout_ms`: the link is lost; the client pings every
//!   half timeout until the server answers, then asks for the definitions again.
//!
//! Bad datagrams and frames the client cannot use are counted by reason
//! ([`crate::input::link::SourceLinkStatus::drops`]) and reported to the ingest as drops;
//! nothing here stops the source after it opened.
//!
//! Units: metres (Motive streams metres), seconds.

pub mod decode;
pub mod encode;
pub mod from_smpl;

use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};

use glam::Vec3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use symoflow_motion::NUM_JOINTS;
use symoflow_motion::frames::zup_to_yup;
use symoflow_motion::skeleton::Joint;

use self::decode::{
    BonePoses, FrameOfData, ModelDefinitions, NatNetError, NatNetVersion, ServerMessage,
    SkeletonDescription, bone_positions, decode_server_message,
};
use super::bone_map::{BoneMap, BonePreset};
use super::link::{LinkMonitor, SourceLinkStatus, Timeline};
use super::{Clock, DropReason, InputError, PartnerSource, RawJoints, RawPartnerFrame};
use crate::config::ConfigError;

/// Motive's default command port.
pub const DEFAULT_COMMAND_PORT: u16 = 1510;
/// Motive's default data port.
pub const DEFAULT_DATA_PORT: u16 = 1511;
/// Motive's default multicast group.
pub const DEFAULT_MULTICAST_GROUP: &str = "239.255.42.99";
/// Default time without a datagram after which the link counts as lost, ms.
pub const DEFAULT_LINK_TIMEOUT_MS: u64 = 1000;
/// How often a unicast client says it is still there.
pub const KEEP_ALIVE_PERIOD: Duration = Duration::from_secs(1);
/// Least time between two model-definition requests.
const MODELDEF_RETRY: Duration = Duration::from_millis(500);
/// A frame number this far behind the last one means the server started over.
const FRAME_NUMBER_RESTART: i64 = 100;
/// Source drops held for the ingest between two `take_drops` (collapsed beyond).
const MAX_PENDING_DROPS: usize = 64;

/// How Motive streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum NatNetTransport {
    /// Frames to a multicast group (Motive's default).
    #[default]
    Multicast,
    /// Frames to each client that pinged.
    Unicast,
}

/// Which way is up in what Motive streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StreamUpAxis {
    /// Y up (Motive's default).
    Y,
    /// Z up (Motive's streaming "Up Axis: Z").
    Z,
}

/// `[partner.natnet]`: where Motive is and how its streaming pane is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NatNetConfig {
    /// Motive's IP address (the command port's host).
    #[serde(default = "default_server")]
    pub server: String,
    /// The local interface's IP address: the command socket binds to it, the multicast group
    /// is joined on it (0.0.0.0: any).
    #[serde(default = "default_local")]
    pub local: String,
    /// `multicast` (Motive's default) or `unicast`.
    #[serde(default)]
    pub transport: NatNetTransport,
    /// Motive's command port.
    #[serde(default = "default_command_port")]
    pub command_port: u16,
    /// Motive's data port (multicast).
    #[serde(default = "default_data_port")]
    pub data_port: u16,
    /// The multicast group (multicast).
    #[serde(default = "default_group")]
    pub multicast_group: String,
    /// Required: Motive's streaming "Up Axis", `y` or `z`.
    #[serde(default)]
    pub up_axis: Option<StreamUpAxis>,
    /// Required: Motive's "Skeleton Coordinates", `global` or `local`.
    #[serde(default)]
    pub bone_poses: Option<BonePoses>,
    /// The skeleton to follow, by name [default: the first described skeleton in the frame].
    #[serde(default)]
    pub skeleton: Option<String>,
    /// Bone preset onto SMPL-22 (`motive`); `partner.joint_map` overrides single joints.
    #[serde(default = "default_preset")]
    pub preset: String,
    /// Drop a frame in which a bone the mapping uses is not tracked.
    #[serde(default = "default_true")]
    pub require_tracked: bool,
    /// No datagram for this long: the link is lost and the client pings again, ms
    /// (100..=60000).
    #[serde(default = "default_link_timeout")]
    pub link_timeout_ms: u64,
}

fn default_server() -> String {
    "127.0.0.1".into()
}
fn default_local() -> String {
    "0.0.0.0".into()
}
fn default_command_port() -> u16 {
    DEFAULT_COMMAND_PORT
}
fn default_data_port() -> u16 {
    DEFAULT_DATA_PORT
}
fn default_group() -> String {
    DEFAULT_MULTICAST_GROUP.into()
}
fn default_preset() -> String {
    "motive".into()
}
fn default_true() -> bool {
    true
}
fn default_link_timeout() -> u64 {
    DEFAULT_LINK_TIMEOUT_MS
}

impl Default for NatNetConfig {
    fn default() -> Self {
        Self {
            server: default_server(),
            local: default_local(),
            transport: NatNetTransport::default(),
            command_port: DEFAULT_COMMAND_PORT,
            data_port: DEFAULT_DATA_PORT,
            multicast_group: default_group(),
            up_axis: None,
            bone_poses: None,
            skeleton: None,
            preset: default_preset(),
            require_tracked: true,
            link_timeout_ms: DEFAULT_LINK_TIMEOUT_MS,
        }
    }
}

/// The addresses of a validated [`NatNetConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NatNetAddresses {
    pub server: SocketAddr,
    pub local: IpAddr,
    pub group: Ipv4Addr,
}

impl NatNetConfig {
    /// Every value checked; errors name the key under `prefix` (`partner.natnet.`).
    pub fn validate(&self, prefix: &str) -> Result<NatNetAddresses, ConfigError> {
        let key = |k: &str| format!("{prefix}{k}");
        let server: IpAddr = self.server.parse().map_err(|_| {
            ConfigError::new(
                &key("server"),
                format!("{:?}", self.server),
                "Motive's IP address, e.g. \"192.168.1.10\" (host names are not looked up)",
            )
        })?;
        let local: IpAddr = self.local.parse().map_err(|_| {
            ConfigError::new(
                &key("local"),
                format!("{:?}", self.local),
                "this machine's IP address on Motive's network, or \"0.0.0.0\"",
            )
        })?;
        let group: Ipv4Addr = self
            .multicast_group
            .parse()
            .ok()
            .filter(Ipv4Addr::is_multicast)
            .ok_or_else(|| {
                ConfigError::new(
                    &key("multicast_group"),
                    format!("{:?}", self.multicast_group),
                    "an IPv4 multicast group (224.0.0.0/4), Motive's default 239.255.42.99",
                )
            })?;
        if self.command_port == 0 {
            return Err(ConfigError::new(
                &key("command_port"),
                0,
                "Motive's command port, 1510 by default",
            ));
        }
        if self.transport == NatNetTransport::Multicast && self.data_port == 0 {
            return Err(ConfigError::new(
                &key("data_port"),
                0,
                "Motive's data port, 1511 by default",
            ));
        }
        if self.up_axis.is_none() {
            return Err(ConfigError::new(
                &key("up_axis"),
                "(missing)",
                "say which axis Motive streams up (streaming pane, Up Axis): \"y\" (Motive's default) or \"z\"",
            ));
        }
        if self.bone_poses.is_none() {
            return Err(ConfigError::new(
                &key("bone_poses"),
                "(missing)",
                "say how Motive streams skeleton bones (streaming pane, Skeleton Coordinates): \"global\" or \"local\"",
            ));
        }
        if self.skeleton.as_ref().is_some_and(|s| s.trim().is_empty()) {
            return Err(ConfigError::new(
                &key("skeleton"),
                "\"\"",
                "a skeleton asset's name in Motive, or leave it out for the first",
            ));
        }
        BonePreset::builtin(&self.preset).map_err(|e| {
            ConfigError::new(&key("preset"), format!("{:?}", self.preset), e.to_string())
        })?;
        if !(100..=60_000).contains(&self.link_timeout_ms) {
            return Err(ConfigError::new(
                &key("link_timeout_ms"),
                self.link_timeout_ms,
                "must be in 100..=60000",
            ));
        }
        Ok(NatNetAddresses {
            server: SocketAddr::new(server, self.command_port),
            local,
            group,
        })
    }
}

/// Opens a UDP socket bound to `addr` with SO_REUSEADDR (several clients on one host share
/// the multicast data port).
fn bind_udp(addr: SocketAddr, reuse: bool) -> std::io::Result<UdpSocket> {
    let domain = socket2::Domain::for_address(addr);
    let s = socket2::Socket::new(domain, socket2::Type::DGRAM, Some(socket2::Protocol::UDP))?;
    if reuse {
        s.set_reuse_address(true)?;
    }
    // Motive's frames are a few kB at 120-360 Hz; a stalled reader should lose old frames in
    // the kernel, not block the server.
    let _ = s.set_recv_buffer_size(1 << 20);
    s.bind(&addr.into())?;
    Ok(s.into())
}

/// The skeleton being followed, resolved once per model definitions.
#[derive(Debug)]
struct Followed {
    description: SkeletonDescription,
    map: BoneMap,
}

/// The partner from Motive over NatNet.
#[derive(Debug)]
pub struct NatNetSource {
    name: String,
    config: NatNetConfig,
    up_axis: StreamUpAxis,
    bone_poses: BonePoses,
    server: SocketAddr,
    command: UdpSocket,
    data: Option<UdpSocket>,
    clock: Arc<dyn Clock>,
    preset: BonePreset,
    version: Option<NatNetVersion>,
    clock_hz: Option<u64>,
    models: Option<ModelDefinitions>,
    models_stale: bool,
    followed: Option<Followed>,
    /// Skeletons (by id) the preset could not map, with the joint that failed.
    unmappable: Option<(i32, Joint)>,
    last_heard: Option<Instant>,
    /// "The server never answered", logged once.
    silence: crate::input::link::SilenceWarning,
    last_ping: Option<Instant>,
    last_modeldef_request: Option<Instant>,
    last_keep_alive: Option<Instant>,
    last_frame_number: Option<i32>,
    timeline: Timeline,
    link: LinkMonitor,
    pending: Vec<DropReason>,
    buf: Vec<u8>,
}

impl NatNetSource {
    /// Binds the sockets (joining the multicast group) and pings the server. A config that
    /// does not validate, or a socket that cannot be bound, is an error; a server that does
    /// not answer is not (the client keeps pinging).
    pub fn open(
        config: &NatNetConfig,
        joint_map: &std::collections::BTreeMap<Joint, String>,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, InputError> {
        let addrs = config
            .validate("partner.natnet.")
            .map_err(InputError::Config)?;
        let socket_err = |what: &str, addr: String| {
            let what = what.to_string();
            move |source| InputError::Socket { what, addr, source }
        };
        let command_addr = SocketAddr::new(addrs.local, 0);
        let command = bind_udp(command_addr, false).map_err(socket_err(
            "NatNet command socket",
            command_addr.to_string(),
        ))?;
        let data = match config.transport {
            NatNetTransport::Unicast => None,
            NatNetTransport::Multicast => {
                let bind = SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), config.data_port);
                let s = bind_udp(bind, true)
                    .map_err(socket_err("NatNet data socket", bind.to_string()))?;
                let iface = match addrs.local {
                    IpAddr::V4(a) => a,
                    IpAddr::V6(_) => Ipv4Addr::UNSPECIFIED,
                };
                s.join_multicast_v4(&addrs.group, &iface)
                    .map_err(socket_err(
                        "NatNet multicast group",
                        format!("{} on {iface}", addrs.group),
                    ))?;
                Some(s)
            }
        };
        let preset = BonePreset::builtin(&config.preset)
            .map_err(|e| {
                InputError::Config(ConfigError::new(
                    "partner.natnet.preset",
                    &config.preset,
                    e.to_string(),
                ))
            })?
            .with_joint_map(joint_map);
        let name = format!("natnet:{}", addrs.server);
        let mut source = Self {
            link: LinkMonitor::new("natnet", addrs.server.to_string()),
            name,
            config: config.clone(),
            // Both checked by validate.
            up_axis: config.up_axis.unwrap_or(StreamUpAxis::Y),
            bone_poses: config.bone_poses.unwrap_or(BonePoses::Global),
            server: addrs.server,
            command,
            data,
            clock,
            preset,
            version: None,
            clock_hz: None,
            models: None,
            models_stale: true,
            followed: None,
            unmappable: None,
            last_heard: None,
            silence: crate::input::link::SilenceWarning::new(),
            last_ping: None,
            last_modeldef_request: None,
            last_keep_alive: None,
            last_frame_number: None,
            timeline: Timeline::default(),
            pending: Vec::new(),
            buf: vec![0u8; 65_536],
        };
        source.housekeeping(Instant::now());
        Ok(source)
    }

    /// The local address of the command socket (where a unicast server sends frames).
    pub fn command_addr(&self) -> Option<SocketAddr> {
        self.command.local_addr().ok()
    }

    /// The server's NatNet version, once it answered.
    pub fn server_version(&self) -> Option<NatNetVersion> {
        self.version
    }

    /// The model definitions held.
    pub fn models(&self) -> Option<&ModelDefinitions> {
        self.models.as_ref()
    }

    fn send(&mut self, datagram: &[u8]) {
        if self.command.send_to(datagram, self.server).is_err() {
            // No route yet (a cable out, the server's host down): the next ping retries.
            self.link.drop("send_failed");
        }
    }

    /// Pings while the server is unknown or lost, asks for stale definitions, keeps a unicast
    /// stream alive; marks the link lost after the timeout.
    fn housekeeping(&mut self, now: Instant) {
        let timeout = Duration::from_millis(self.config.link_timeout_ms);
        let lost = self
            .last_heard
            .is_none_or(|t| now.duration_since(t) > timeout);
        if self.silence.due(now, self.last_heard, timeout) {
            tracing::warn!(
                server = %self.server,
                transport = ?self.config.transport,
                "no answer from the NatNet server yet (is Motive streaming, with the same \
                 transmission type, and are UDP {} and {} open?); still pinging",
                self.config.command_port,
                self.config.data_port
            );
        }
        if lost && self.link.connected() {
            self.link.set_connected(false);
            // A restarted server may define its models anew.
            self.models_stale = true;
            tracing::warn!(server = %self.server, "NatNet link lost; pinging");
        }
        let ping_every = timeout / 2;
        if (lost || self.version.is_none())
            && self
                .last_ping
                .is_none_or(|t| now.duration_since(t) >= ping_every)
        {
            self.last_ping = Some(now);
            self.send(&encode::encode_connect(encode::CLIENT_NATNET_VERSION));
        }
        if self.version.is_some()
            && self.models_stale
            && self
                .last_modeldef_request
                .is_none_or(|t| now.duration_since(t) >= MODELDEF_RETRY)
        {
            self.last_modeldef_request = Some(now);
            self.send(&encode::encode_request_model_definitions());
        }
        if self.config.transport == NatNetTransport::Unicast
            && !lost
            && self
                .last_keep_alive
                .is_none_or(|t| now.duration_since(t) >= KEEP_ALIVE_PERIOD)
        {
            self.last_keep_alive = Some(now);
            self.send(&encode::encode_keep_alive());
        }
    }

    fn report(&mut self, reason: &str, drop: DropReason) {
        self.link.drop(reason);
        if self.pending.len() < MAX_PENDING_DROPS {
            self.pending.push(drop);
        }
    }

    fn report_decode(&mut self, e: &NatNetError) {
        self.report(
            e.kind(),
            DropReason::Decode {
                error: format!("NatNet: {e}"),
            },
        );
    }

    /// One datagram: server replies update the state, a usable frame comes back.
    pub fn take_datagram(&mut self, datagram: &[u8], now: Duration) -> Option<RawPartnerFrame> {
        self.link.datagram(now);
        self.last_heard = Some(Instant::now());
        if !self.link.connected() {
            self.link.set_connected(true);
        }
        match decode_server_message(datagram, self.version) {
            Ok(ServerMessage::ServerInfo(info)) => {
                if !info.natnet_version.supported() {
                    self.report_decode(&NatNetError::UnsupportedVersion {
                        version: info.natnet_version,
                    });
                    return None;
                }
                if self.version != Some(info.natnet_version) {
                    tracing::info!(
                        server = %self.server,
                        app = %info.app_name,
                        natnet = %info.natnet_version,
                        "NatNet server answered"
                    );
                    self.models_stale = true;
                }
                self.version = Some(info.natnet_version);
                self.clock_hz = info.clock_hz.filter(|hz| *hz > 0);
                self.link
                    .set_server_version(Some(info.natnet_version.to_string()));
                None
            }
            Ok(ServerMessage::ModelDefinitions(defs)) => {
                self.models = Some(defs);
                self.models_stale = false;
                self.followed = None;
                self.unmappable = None;
                None
            }
            Ok(ServerMessage::Frame(frame)) => self.take_frame(&frame, now),
            Ok(ServerMessage::Text { .. } | ServerMessage::Other { .. }) => None,
            Err(NatNetError::UnsupportedVersion { .. }) if self.version.is_none() => {
                self.report(
                    "no_server_version",
                    DropReason::Decode {
                        error: "NatNet: no ping reply from the server yet, its framing is unknown"
                            .into(),
                    },
                );
                None
            }
            Err(e) => {
                self.report_decode(&e);
                None
            }
        }
    }

    /// The index in `frame` of the skeleton to follow, with its mapping resolved in
    /// `self.followed`.
    fn follow(&mut self, frame: &FrameOfData) -> Option<usize> {
        let models = self.models.as_ref()?;
        let wanted = self.config.skeleton.as_deref();
        let (at, description) = frame.skeletons.iter().enumerate().find_map(|(i, pose)| {
            let d = models.skeletons.iter().find(|d| d.id == pose.id)?;
            wanted.is_none_or(|w| w == d.name).then_some((i, d))
        })?;
        if self
            .followed
            .as_ref()
            .is_none_or(|f| f.description.id != description.id)
        {
            let prefix = format!("{}_", description.name);
            let names: Vec<&str> = description
                .bones
                .iter()
                .map(|b| b.name.strip_prefix(&prefix).unwrap_or(&b.name))
                .collect();
            match self.preset.resolve(&names) {
                Ok(map) => {
                    self.followed = Some(Followed {
                        description: description.clone(),
                        map,
                    });
                }
                Err(joint) => {
                    self.unmappable = Some((description.id, joint));
                    return None;
                }
            }
        }
        Some(at)
    }

    fn take_frame(&mut self, frame: &FrameOfData, now: Duration) -> Option<RawPartnerFrame> {
        let mut restarted = false;
        if let Some(last) = self.last_frame_number {
            let (last, n) = (i64::from(last), i64::from(frame.frame_number));
            if n > last + 1 {
                let missed = (n - last - 1) as u64;
                self.link.drops("missed", missed);
                if self.pending.len() < MAX_PENDING_DROPS {
                    self.pending.push(DropReason::Missed { frames: missed });
                }
            } else if n < last - FRAME_NUMBER_RESTART {
                restarted = true;
            }
        }
        self.last_frame_number = Some(frame.frame_number);
        if frame.tracked_models_changed() {
            self.models_stale = true;
        }
        if self.models.is_none() {
            self.models_stale = true;
            self.report(
                "no_model_definition",
                DropReason::Decode {
                    error: "NatNet: no model definitions from the server yet".into(),
                },
            );
            return None;
        }
        self.unmappable = None;
        let bone_poses = self.bone_poses;
        let require = self.config.require_tracked;
        let Some(at) = self.follow(frame) else {
            if let Some((_, joint)) = self.unmappable {
                self.report("unmapped", DropReason::Unmapped { joint });
            } else {
                self.report(
                    "no_skeleton",
                    DropReason::Decode {
                        error: match &self.config.skeleton {
                            Some(s) => format!("NatNet: skeleton {s:?} is not in the frame"),
                            None => "NatNet: no described skeleton in the frame".into(),
                        },
                    },
                );
            }
            return None;
        };
        let followed = self.followed.as_ref()?;
        let bones = bone_positions(
            &followed.description,
            &frame.skeletons[at],
            bone_poses,
            require,
        );
        let map = followed.map;
        let bones = match bones {
            Ok(b) => b,
            Err(e) => {
                let reason = match e {
                    decode::BoneError::NotTracked(_) => "not_tracked",
                    _ => "bad_skeleton",
                };
                self.report(
                    reason,
                    DropReason::Decode {
                        error: format!("NatNet: {e}"),
                    },
                );
                return None;
            }
        };
        let positions: Vec<Vec3> = bones.iter().map(|(_, p)| *p).collect();
        let mut smpl = map.apply(&positions);
        if self.up_axis == StreamUpAxis::Z {
            smpl = smpl.map(zup_to_yup);
        }
        // Finite bones can still compose to infinity (local poses far out, a zero quaternion).
        if let Some(j) = smpl.iter().position(|p| !p.is_finite()) {
            self.report(
                "non_finite",
                DropReason::NonFinite {
                    joint: symoflow_motion::skeleton::JOINTS[j],
                },
            );
            return None;
        }
        let (source_time, new_epoch) = self.timeline.place(frame.timestamp_s, restarted);
        if new_epoch {
            self.link.restarted();
            tracing::info!(server = %self.server, "NatNet server timeline started over");
        }
        self.link
            .set_server_latency_ms(self.clock_hz.and_then(|hz| {
                frame
                    .transmit
                    .checked_sub(frame.camera_mid_exposure)
                    .filter(|_| frame.camera_mid_exposure > 0)
                    .map(|ticks| ticks as f64 * 1e3 / hz as f64)
            }));
        self.link.frame(source_time, now);
        Some(RawPartnerFrame {
            seq: u64::try_from(frame.frame_number).unwrap_or(0),
            source_time,
            receive_time: now,
            joints: RawJoints::Smpl22 {
                positions: smpl,
                rotations: None,
            },
        })
    }

    /// The next datagram from either socket within `wait` (real time).
    fn receive(&mut self, wait: Duration) -> Option<usize> {
        let wait = wait.max(Duration::from_millis(1));
        let primary = self.data.as_ref().unwrap_or(&self.command);
        let _ = primary.set_read_timeout(Some(wait.min(Duration::from_millis(10))));
        match primary.recv_from(&mut self.buf) {
            Ok((n, _)) => return Some(n),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => {
                // A transient error (an ICMP reply to a ping, an interface going down).
                self.link.drop("socket_error");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        if self.data.is_some() {
            // Replies to the command socket while frames come on the data socket.
            let _ = self.command.set_nonblocking(true);
            let got = self.command.recv_from(&mut self.buf).ok().map(|(n, _)| n);
            let _ = self.command.set_nonblocking(false);
            return got;
        }
        None
    }
}

impl PartnerSource for NatNetSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<RawPartnerFrame>, InputError> {
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            self.housekeeping(now);
            let left = deadline.saturating_duration_since(now);
            if let Some(n) = self.receive(left) {
                let buf = std::mem::take(&mut self.buf);
                let frame = self.take_datagram(&buf[..n], self.clock.now());
                self.buf = buf;
                if let Some(frame) = frame {
                    return Ok(Some(frame));
                }
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn finished(&self) -> bool {
        false
    }

    fn take_drops(&mut self) -> Vec<DropReason> {
        std::mem::take(&mut self.pending)
    }

    fn link_status(&self) -> Option<SourceLinkStatus> {
        Some(self.link.status(self.clock.now()))
    }
}

/// SMPL-22 positions a described skeleton's frame maps to (pure: what the source does per
/// frame, for tests and the benchmark).
pub fn skeleton_to_smpl(
    preset: &BonePreset,
    description: &SkeletonDescription,
    pose: &decode::SkeletonPose,
    bone_poses: BonePoses,
    up_axis: StreamUpAxis,
) -> Result<[Vec3; NUM_JOINTS], String> {
    let prefix = format!("{}_", description.name);
    let names: Vec<&str> = description
        .bones
        .iter()
        .map(|b| b.name.strip_prefix(&prefix).unwrap_or(&b.name))
        .collect();
    let map = preset
        .resolve(&names)
        .map_err(|j| format!("no bone for SMPL joint {}", j.name()))?;
    let bones = bone_positions(description, pose, bone_poses, false).map_err(|e| e.to_string())?;
    let positions: Vec<Vec3> = bones.iter().map(|(_, p)| *p).collect();
    let smpl = map.apply(&positions);
    Ok(match up_axis {
        StreamUpAxis::Y => smpl,
        StreamUpAxis::Z => smpl.map(zup_to_yup),
    })
}
