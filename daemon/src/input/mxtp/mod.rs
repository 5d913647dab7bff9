//! The Xsens MVN network streamer ("MXTP", UDP, big-endian) as a partner source.
//!
//! MVN sends datagrams to this machine's port (9763 by default); there is no handshake. The
//! source listens, decodes each datagram ([`decode`]), reassembles samples split over several
//! datagrams by character and sample counter, keeps the configured character's quaternion-pose
//! samples (type 02), maps the 23 body segments onto SMPL-22 with a bone preset (`mvn` by
//! default, `partner.joint_map` on top), scales the positions from the configured unit
//! (centimetres by the spec; some streamers send metres) to metres, and turns MVN's Z up into
//! Y up. Samples are timed by their time code (ms) on a timeline that survives a restarted
//! recording; the link counts as lost after `link_timeout_ms` without a datagram and as back
//! at the next one (nothing to reconnect: the socket stays bound).
//!
//! Other message types (Euler pose, joint angles, ...) are counted (`other_type`) and skipped,
//! not reported to the ingest as lost frames: MVN streams them beside the pose.

pub mod decode;
pub mod from_smpl;

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use symoflow_motion::frames::zup_to_yup;
use symoflow_motion::skeleton::Joint;

use self::decode::{
    DEFAULT_MXTP_PORT, MVN_SEGMENTS, MxtpError, PoseSample, Reassembler, decode_header,
    decode_pose_items,
};
use super::bone_map::{BoneMap, BonePreset};
use super::link::{LinkMonitor, SourceLinkStatus, Timeline};
use super::{Clock, DropReason, InputError, PartnerSource, RawJoints, RawPartnerFrame};
use crate::config::ConfigError;

/// Default link timeout, ms.
pub const DEFAULT_LINK_TIMEOUT_MS: u64 = 1000;
/// Source drops held for the ingest between two `take_drops`.
const MAX_PENDING_DROPS: usize = 64;
/// A sample counter this far behind the last one means the streamer started over.
const COUNTER_RESTART: u32 = 100;

/// The unit of MXTP positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum LengthUnit {
    /// Centimetres (what the MVN streamer spec states).
    Cm,
    /// Metres (what some streamers and re-broadcasters send).
    M,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn metres(self) -> f32 {
        match self {
            Self::Cm => 0.01,
            Self::M => 1.0,
        }
    }
}

/// `[partner.mxtp]`: where to listen and what MVN sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MxtpConfig {
    /// Address and port to listen on (MVN's "Network Streamer" target port).
    #[serde(default = "default_listen")]
    pub listen: String,
    /// Required: the unit of the streamed positions, `cm` (the spec) or `m`.
    #[serde(default)]
    pub position_unit: Option<LengthUnit>,
    /// The character (actor) to follow, when MVN streams several.
    #[serde(default)]
    pub character_id: u8,
    /// Bone preset onto SMPL-22 (`mvn`); `partner.joint_map` overrides single joints with
    /// segment names (`Pelvis`, `L5`, ..., `LeftToe`).
    #[serde(default = "default_preset")]
    pub preset: String,
    /// No datagram for this long: the link counts as lost, ms (100..=60000).
    #[serde(default = "default_link_timeout")]
    pub link_timeout_ms: u64,
}

fn default_listen() -> String {
    format!("0.0.0.0:{DEFAULT_MXTP_PORT}")
}
fn default_preset() -> String {
    "mvn".into()
}
fn default_link_timeout() -> u64 {
    DEFAULT_LINK_TIMEOUT_MS
}

impl Default for MxtpConfig {
    fn default() -> Self {
        Self {
            listen: default_listen(),
            position_unit: None,
            character_id: 0,
            preset: default_preset(),
            link_timeout_ms: DEFAULT_LINK_TIMEOUT_MS,
        }
    }
}

impl MxtpConfig {
    /// Every value checked; errors name the key under `prefix` (`partner.mxtp.`).
    pub fn validate(&self, prefix: &str) -> Result<SocketAddr, ConfigError> {
        let key = |k: &str| format!("{prefix}{k}");
        let listen: SocketAddr = self.listen.parse().map_err(|_| {
            ConfigError::new(
                &key("listen"),
                format!("{:?}", self.listen),
                "an address and port such as \"0.0.0.0:9763\"",
            )
        })?;
        if self.position_unit.is_none() {
            return Err(ConfigError::new(
                &key("position_unit"),
                "(missing)",
                "say what unit MVN streams positions in: \"cm\" (the MVN spec) or \"m\" (some streamers)",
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
        Ok(listen)
    }
}

/// The SMPL-22 mapping of the 23 MVN segments with `preset` (and the user's joint map on it).
pub fn segment_map(preset: &BonePreset) -> Result<BoneMap, Joint> {
    preset.resolve(&MVN_SEGMENTS)
}

/// Y-up SMPL-22 positions in metres of one pose sample (pure: what the source does per sample).
pub fn sample_to_smpl(
    sample: &PoseSample,
    map: &BoneMap,
    unit: LengthUnit,
) -> Result<[glam::Vec3; 22], MxtpError> {
    let body = sample.body_positions()?;
    let scale = unit.metres();
    Ok(map.apply(&body).map(|p| zup_to_yup(p * scale)))
}

/// The partner from Xsens MVN.
#[derive(Debug)]
pub struct MxtpSource {
    name: String,
    config: MxtpConfig,
    unit: LengthUnit,
    socket: UdpSocket,
    clock: Arc<dyn Clock>,
    map: BoneMap,
    reassembler: Reassembler,
    last_counter: Option<u32>,
    last_heard: Option<Instant>,
    /// "Nothing ever arrived", logged once.
    silence: crate::input::link::SilenceWarning,
    timeline: Timeline,
    link: LinkMonitor,
    pending: Vec<DropReason>,
    buf: Vec<u8>,
}

impl MxtpSource {
    /// Binds the listening socket.
    pub fn open(
        config: &MxtpConfig,
        joint_map: &std::collections::BTreeMap<Joint, String>,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, InputError> {
        let listen = config
            .validate("partner.mxtp.")
            .map_err(InputError::Config)?;
        let preset = BonePreset::builtin(&config.preset)
            .map_err(|e| {
                InputError::Config(ConfigError::new(
                    "partner.mxtp.preset",
                    &config.preset,
                    e.to_string(),
                ))
            })?
            .with_joint_map(joint_map);
        let map = segment_map(&preset).map_err(|joint| {
            InputError::Config(ConfigError::new(
                &format!("partner.joint_map.{}", joint.name()),
                "(none)",
                format!("a segment of MVN's 23: {}", MVN_SEGMENTS.join(", ")),
            ))
        })?;
        let socket = UdpSocket::bind(listen).map_err(|source| InputError::Socket {
            what: "MXTP socket".into(),
            addr: listen.to_string(),
            source,
        })?;
        let local = socket.local_addr().map_or(listen, |a| a);
        Ok(Self {
            name: format!("mxtp:{local}"),
            link: LinkMonitor::new("mxtp", local.to_string()),
            config: config.clone(),
            unit: config.position_unit.unwrap_or(LengthUnit::Cm),
            socket,
            clock,
            map,
            reassembler: Reassembler::default(),
            last_counter: None,
            last_heard: None,
            silence: crate::input::link::SilenceWarning::new(),
            timeline: Timeline::default(),
            pending: Vec::new(),
            buf: vec![0u8; 65_536],
        })
    }

    /// The bound address (port 0 in the config: the one the system chose).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }

    fn report(&mut self, reason: &str, drop: Option<DropReason>) {
        self.link.drop(reason);
        if let Some(d) = drop
            && self.pending.len() < MAX_PENDING_DROPS
        {
            self.pending.push(d);
        }
    }

    /// One datagram; a completed sample of the followed character comes back as a frame.
    pub fn take_datagram(&mut self, datagram: &[u8], now: Duration) -> Option<RawPartnerFrame> {
        self.link.datagram(now);
        self.last_heard = Some(Instant::now());
        if !self.link.connected() {
            self.link.set_connected(true);
        }
        let decoded = decode_header(datagram).and_then(|(h, p)| Ok((h, decode_pose_items(&h, p)?)));
        let (header, items) = match decoded {
            Ok(x) => x,
            Err(MxtpError::OtherType(_)) => {
                self.report("other_type", None);
                return None;
            }
            Err(e) => {
                self.report(
                    e.kind(),
                    Some(DropReason::Decode {
                        error: format!("MXTP: {e}"),
                    }),
                );
                return None;
            }
        };
        if header.character_id != self.config.character_id {
            self.report("other_character", None);
            return None;
        }
        let done = match self.reassembler.push(header, items) {
            Ok(d) => d,
            Err(e) => {
                self.report(
                    e.kind(),
                    Some(DropReason::Decode {
                        error: format!("MXTP: {e}"),
                    }),
                );
                return None;
            }
        };
        // Their counters show as a gap when the next sample is taken.
        self.link.drops("incomplete_sample", done.abandoned);
        let sample = done.sample?;
        self.take_sample(&sample, now)
    }

    fn take_sample(&mut self, sample: &PoseSample, now: Duration) -> Option<RawPartnerFrame> {
        let mut restarted = false;
        if let Some(last) = self.last_counter {
            if sample.sample_counter > last.saturating_add(1) {
                // Lost datagrams and samples the reassembler gave up on alike.
                let missed = u64::from(sample.sample_counter - last - 1);
                self.link.drops("missed", missed);
                if self.pending.len() < MAX_PENDING_DROPS {
                    self.pending.push(DropReason::Missed { frames: missed });
                }
            } else if sample.sample_counter.saturating_add(COUNTER_RESTART) < last {
                restarted = true;
            }
        }
        self.last_counter = Some(sample.sample_counter);
        let positions = match sample_to_smpl(sample, &self.map, self.unit) {
            Ok(p) => p,
            Err(e) => {
                self.report(
                    e.kind(),
                    Some(DropReason::Decode {
                        error: format!("MXTP: {e}"),
                    }),
                );
                return None;
            }
        };
        if let Some(j) = positions.iter().position(|p| !p.is_finite()) {
            self.report(
                "non_finite",
                Some(DropReason::NonFinite {
                    joint: symoflow_motion::skeleton::JOINTS[j],
                }),
            );
            return None;
        }
        let (source_time, new_epoch) = self
            .timeline
            .place(f64::from(sample.time_code_ms) / 1e3, restarted);
        if new_epoch {
            self.link.restarted();
            tracing::info!(endpoint = %self.name, "MXTP stream started over");
        }
        self.link.frame(source_time, now);
        Some(RawPartnerFrame {
            seq: u64::from(sample.sample_counter),
            source_time,
            receive_time: now,
            joints: RawJoints::Smpl22 {
                positions,
                rotations: None,
            },
        })
    }
}

impl PartnerSource for MxtpSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<RawPartnerFrame>, InputError> {
        let deadline = Instant::now() + timeout;
        let link_timeout = Duration::from_millis(self.config.link_timeout_ms);
        loop {
            let now = Instant::now();
            if self.silence.due(now, self.last_heard, link_timeout) {
                tracing::warn!(
                    endpoint = %self.name,
                    "no MXTP datagram yet (is MVN's network streamer sending UDP here, and is \
                     the port open?)"
                );
            }
            if self.link.connected()
                && self
                    .last_heard
                    .is_none_or(|t| now.duration_since(t) > link_timeout)
            {
                self.link.set_connected(false);
                tracing::warn!(endpoint = %self.name, "MXTP stream silent");
            }
            let wait = deadline
                .saturating_duration_since(now)
                .clamp(Duration::from_millis(1), Duration::from_millis(50));
            let _ = self.socket.set_read_timeout(Some(wait));
            match self.socket.recv_from(&mut self.buf) {
                Ok((n, _)) => {
                    let buf = std::mem::take(&mut self.buf);
                    let frame = self.take_datagram(&buf[..n], self.clock.now());
                    self.buf = buf;
                    if let Some(frame) = frame {
                        return Ok(Some(frame));
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => {
                    self.link.drop("socket_error");
                    std::thread::sleep(Duration::from_millis(5));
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
