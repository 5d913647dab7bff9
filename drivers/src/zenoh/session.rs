//! zenoh sessions from a small typed config, and the plain publisher / subscriber the
//! drivers and the daemon's telemetry share: raw bytes, or JointState in either encoding.

use std::time::Duration;

use ::zenoh::Wait as _;
use ::zenoh::handlers::{RingChannel, RingChannelHandler};
use ::zenoh::pubsub::{Publisher, Subscriber};
use ::zenoh::qos::CongestionControl;
use ::zenoh::sample::Sample;
use ::zenoh::{Config, Session};
use serde::{Deserialize, Serialize};

use super::access::{AccessControl, TlsSettings, UserPassword};
use super::cdr::{decode_cdr, encode_cdr};
use super::compact::{CompactDecoder, CompactEncoder, DEFAULT_NAMES_EVERY};
use super::keys::KeyError;
use super::message::{JointStateCodecError, JointStateEncoding, JointStateMessage};

/// Default depth of a subscriber's queue; when full the oldest sample is dropped.
pub const DEFAULT_SUBSCRIBER_CAPACITY: usize = 64;

/// A zenoh operation failed.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    /// zenoh itself refused (open, declare, put, receive).
    #[error("zenoh {operation} failed: {source}")]
    Session {
        operation: &'static str,
        #[source]
        source: ::zenoh::Error,
    },
    /// A session setting is not usable.
    #[error("zenoh config `{key}`: {message}")]
    Config { key: String, message: String },
    #[error(transparent)]
    Key(#[from] KeyError),
    /// A payload on `key` could not be decoded.
    #[error("payload on `{key}`: {source}")]
    Decode {
        key: String,
        #[source]
        source: JointStateCodecError,
    },
    /// A message could not be encoded (NaN, shape), so nothing was sent.
    #[error("JointState for `{key}` refused: {source}")]
    Encode {
        key: String,
        #[source]
        source: JointStateCodecError,
    },
    /// No free loopback port could be found.
    #[error("no free loopback port: {0}")]
    Port(#[source] std::io::Error),
}

fn session_err(operation: &'static str) -> impl FnOnce(::zenoh::Error) -> ZenohError {
    move |source| ZenohError::Session { operation, source }
}

/// How a node joins the zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohMode {
    /// Talks directly to the peers it connects to or that connect to it; no router needed.
    #[default]
    Peer,
    /// Talks only through a router (`zenohd`) it connects to.
    Client,
}

/// Session settings. The defaults open a peer that listens nowhere and scouts nothing:
/// every link is named explicitly, so no traffic leaves the configured endpoints.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSessionConfig {
    pub mode: ZenohMode,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (retried in the background by a peer until they answer).
    pub connect: Vec<String>,
    /// UDP multicast scouting (zenoh's default is on; ours is off).
    pub multicast_scouting: bool,
    /// Gossip scouting through connected peers (zenoh's default is on; ours is off).
    pub gossip_scouting: bool,
    /// This node's user name and password, for peers that require authentication.
    pub auth: Option<UserPassword>,
    /// Who may open a link to this node: `user:password` lines (zenoh's user / password
    /// authentication). A peer without a valid pair cannot connect.
    pub users_file: Option<std::path::PathBuf>,
    /// Who may publish on which keys ([`AccessControl`]); none: everyone, everywhere.
    pub access: Option<AccessControl>,
    /// Certificates for `tls/` endpoints (the `tls` cargo feature).
    pub tls: Option<TlsSettings>,
}

impl ZenohSessionConfig {
    /// A loopback peer listening on `127.0.0.1:port`.
    pub fn loopback_listener(port: u16) -> Self {
        Self {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            ..Self::default()
        }
    }

    /// A loopback peer connecting to `127.0.0.1:port` and listening nowhere.
    pub fn loopback_connector(port: u16) -> Self {
        Self {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..Self::default()
        }
    }

    /// Static validation, naming the offending key.
    pub fn validate(&self) -> Result<(), ZenohError> {
        for (key, endpoints) in [("listen", &self.listen), ("connect", &self.connect)] {
            for e in endpoints {
                if !e.contains('/') || e.contains(['"', '\\']) {
                    return Err(ZenohError::Config {
                        key: key.into(),
                        message: format!("`{e}` is not a zenoh endpoint like tcp/127.0.0.1:7447"),
                    });
                }
            }
        }
        let tls_endpoint = self
            .listen
            .iter()
            .chain(&self.connect)
            .find(|e| e.starts_with("tls/"));
        if let Some(e) = tls_endpoint {
            if !super::access::TLS_BUILT {
                return Err(ZenohError::Config {
                    key: "tls".into(),
                    message: format!(
                        "`{e}` needs zenoh's TLS transport: build symoflow with `--features tls`"
                    ),
                });
            }
            if self.tls.is_none() {
                return Err(ZenohError::Config {
                    key: "tls".into(),
                    message: format!("`{e}` needs certificates (`tls.ca_file`, ...)"),
                });
            }
        }
        if self.mode == ZenohMode::Client && self.connect.is_empty() {
            return Err(ZenohError::Config {
                key: "connect".into(),
                message: "client mode needs at least one router to connect to".into(),
            });
        }
        Ok(())
    }

    /// The zenoh `Config` these settings describe.
    pub fn to_zenoh(&self) -> Result<Config, ZenohError> {
        self.validate()?;
        let mut c = Config::default();
        let list = |v: &[String]| {
            let quoted: Vec<String> = v.iter().map(|e| format!("\"{e}\"")).collect();
            format!("[{}]", quoted.join(","))
        };
        let mode = match self.mode {
            ZenohMode::Peer => "\"peer\"",
            ZenohMode::Client => "\"client\"",
        };
        let settings = [
            ("mode", mode.to_string()),
            ("listen/endpoints", list(&self.listen)),
            ("connect/endpoints", list(&self.connect)),
            (
                "scouting/multicast/enabled",
                self.multicast_scouting.to_string(),
            ),
            ("scouting/gossip/enabled", self.gossip_scouting.to_string()),
        ];
        for (key, value) in settings {
            c.insert_json5(key, &value)
                .map_err(|e| ZenohError::Config {
                    key: key.into(),
                    message: e.to_string(),
                })?;
        }
        super::access::apply(
            &mut c,
            self.auth.as_ref(),
            self.users_file.as_ref(),
            self.access.as_ref(),
            self.tls.as_ref(),
        )?;
        Ok(c)
    }

    /// Opens a session.
    pub fn open(&self) -> Result<Session, ZenohError> {
        ::zenoh::open(self.to_zenoh()?)
            .wait()
            .map_err(session_err("open"))
    }
}

/// Waits up to `timeout` until the session has a link to at least one peer or router.
pub fn wait_for_link(session: &Session, timeout: Duration) -> bool {
    let until = std::time::Instant::now() + timeout;
    loop {
        let info = session.info();
        let linked =
            info.peers_zid().wait().next().is_some() || info.routers_zid().wait().next().is_some();
        if linked {
            return true;
        }
        if std::time::Instant::now() >= until {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A loopback TCP port that was free a moment ago (tests bind it right after).
pub fn free_loopback_port() -> Result<u16, ZenohError> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").map_err(ZenohError::Port)?;
    Ok(l.local_addr().map_err(ZenohError::Port)?.port())
}

/// Publishes raw payloads on one key, every one delivered in order: a put waits while the
/// link's queue is full (zenoh's `Block`) instead of dropping the new sample (zenoh's default
/// `Drop`, which under load loses the newest command and keeps the stale ones queued), and
/// is sent at once rather than batched (`express`). A compact JointState stream also needs
/// every message (names come every 50). A dead link is still caught: zenoh closes it after
/// its `wait_before_close` (5 s by default) and the feedback timeouts fault well before.
#[derive(Debug)]
pub struct ZenohPublisher {
    key: String,
    publisher: Publisher<'static>,
}

impl ZenohPublisher {
    pub fn declare(session: &Session, key: &str) -> Result<Self, ZenohError> {
        let publisher = session
            .declare_publisher(key.to_owned())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(session_err("declare publisher"))?;
        Ok(Self {
            key: key.to_owned(),
            publisher,
        })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// Whether a subscriber that matches the key is known (zenoh sends a sample only then).
    pub fn has_subscribers(&self) -> bool {
        self.publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching())
    }

    /// Waits up to `timeout` until [`Self::has_subscribers`].
    pub fn wait_for_subscribers(&self, timeout: Duration) -> bool {
        let until = std::time::Instant::now() + timeout;
        while !self.has_subscribers() {
            if std::time::Instant::now() >= until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        true
    }

    pub fn put(&self, payload: &[u8]) -> Result<(), ZenohError> {
        self.publisher
            .put(payload.to_vec())
            .wait()
            .map_err(session_err("put"))
    }
}

/// One received sample.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedPayload {
    /// The sample's own key (the subscription may be a wildcard).
    pub key: String,
    pub payload: Vec<u8>,
}

/// Receives raw payloads on a key expression, into a bounded queue that drops the oldest.
#[derive(Debug)]
pub struct ZenohSubscriber {
    key: String,
    subscriber: Subscriber<RingChannelHandler<Sample>>,
}

impl ZenohSubscriber {
    pub fn declare(session: &Session, key: &str, capacity: usize) -> Result<Self, ZenohError> {
        let subscriber = session
            .declare_subscriber(key.to_owned())
            .with(RingChannel::new(capacity.max(1)))
            .wait()
            .map_err(session_err("declare subscriber"))?;
        Ok(Self {
            key: key.to_owned(),
            subscriber,
        })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    fn convert(sample: Sample) -> ReceivedPayload {
        ReceivedPayload {
            key: sample.key_expr().as_str().to_owned(),
            payload: sample.payload().to_bytes().into_owned(),
        }
    }

    /// The next sample, waiting up to `timeout`; `None` when none came.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<ReceivedPayload>, ZenohError> {
        Ok(self
            .subscriber
            .recv_timeout(timeout)
            .map_err(session_err("receive"))?
            .map(Self::convert))
    }

    /// The next queued sample, without waiting.
    pub fn try_recv(&self) -> Result<Option<ReceivedPayload>, ZenohError> {
        Ok(self
            .subscriber
            .try_recv()
            .map_err(session_err("receive"))?
            .map(Self::convert))
    }
}

/// Runs a function on zenoh's own receive thread for every sample on a key expression: for a
/// message that must act the moment it arrives (the e-stop), not at the next poll of a queue.
/// Undeclared when dropped.
pub struct ZenohCallbackSubscriber {
    key: String,
    _subscriber: Subscriber<()>,
}

impl std::fmt::Debug for ZenohCallbackSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohCallbackSubscriber")
            .field("key", &self.key)
            .finish_non_exhaustive()
    }
}

impl ZenohCallbackSubscriber {
    /// `on_sample` must be quick and never block: it runs on zenoh's network thread.
    pub fn declare(
        session: &Session,
        key: &str,
        on_sample: impl Fn(ReceivedPayload) + Send + Sync + 'static,
    ) -> Result<Self, ZenohError> {
        let subscriber = session
            .declare_subscriber(key.to_owned())
            .callback(move |sample| on_sample(ZenohSubscriber::convert(sample)))
            .wait()
            .map_err(session_err("declare subscriber"))?;
        Ok(Self {
            key: key.to_owned(),
            _subscriber: subscriber,
        })
    }

    pub fn key(&self) -> &str {
        &self.key
    }
}

/// Publishes JointState messages in one encoding (a compact stream numbers its messages).
#[derive(Debug)]
pub struct JointStatePublisher {
    inner: ZenohPublisher,
    encoding: JointStateEncoding,
    compact: CompactEncoder,
}

impl JointStatePublisher {
    pub fn declare(
        session: &Session,
        key: &str,
        encoding: JointStateEncoding,
    ) -> Result<Self, ZenohError> {
        Ok(Self {
            inner: ZenohPublisher::declare(session, key)?,
            encoding,
            compact: CompactEncoder::new(DEFAULT_NAMES_EVERY),
        })
    }

    /// How often a compact stream repeats the names (default every 50 messages).
    pub fn with_names_every(mut self, names_every: u32) -> Self {
        self.compact = CompactEncoder::new(names_every);
        self
    }

    pub fn key(&self) -> &str {
        self.inner.key()
    }

    pub fn encoding(&self) -> JointStateEncoding {
        self.encoding
    }

    /// Encodes and sends; a message that does not validate (NaN, shape) is refused and
    /// nothing is sent.
    pub fn publish(&mut self, msg: &JointStateMessage) -> Result<(), ZenohError> {
        let bytes = match self.encoding {
            JointStateEncoding::Cdr => encode_cdr(msg),
            JointStateEncoding::Compact => self.compact.encode(msg),
        }
        .map_err(|source| ZenohError::Encode {
            key: self.inner.key().to_owned(),
            source,
        })?;
        self.inner.put(&bytes)
    }
}

/// One received JointState.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedJointState {
    pub key: String,
    pub encoding: JointStateEncoding,
    /// The compact stream's sequence number (CDR has none).
    pub seq: Option<u32>,
    pub message: JointStateMessage,
}

/// Decodes a payload in either encoding (told apart by their first bytes); `compact`
/// keeps the names a compact stream sent earlier.
pub fn decode_joint_state(
    payload: &[u8],
    compact: &mut CompactDecoder,
) -> Result<(JointStateEncoding, Option<u32>, JointStateMessage), JointStateCodecError> {
    match JointStateEncoding::detect(payload) {
        Some(JointStateEncoding::Cdr) => Ok((JointStateEncoding::Cdr, None, decode_cdr(payload)?)),
        Some(JointStateEncoding::Compact) => {
            let f = compact.decode(payload)?;
            Ok((JointStateEncoding::Compact, Some(f.seq), f.message))
        }
        None => {
            // Another CDR representation (big-endian, XCDR2) gets the decoder's precise error.
            if payload.first() == Some(&0) {
                return decode_cdr(payload).map(|m| (JointStateEncoding::Cdr, None, m));
            }
            Err(JointStateCodecError::UnknownPayload {
                found: payload.iter().take(4).copied().collect(),
            })
        }
    }
}

/// Receives JointState messages in either encoding.
#[derive(Debug)]
pub struct JointStateSubscriber {
    inner: ZenohSubscriber,
    compact: CompactDecoder,
}

impl JointStateSubscriber {
    pub fn declare(session: &Session, key: &str, capacity: usize) -> Result<Self, ZenohError> {
        Ok(Self {
            inner: ZenohSubscriber::declare(session, key, capacity)?,
            compact: CompactDecoder::default(),
        })
    }

    pub fn key(&self) -> &str {
        self.inner.key()
    }

    fn decode(&mut self, p: ReceivedPayload) -> Result<ReceivedJointState, ZenohError> {
        match decode_joint_state(&p.payload, &mut self.compact) {
            Ok((encoding, seq, message)) => Ok(ReceivedJointState {
                key: p.key,
                encoding,
                seq,
                message,
            }),
            Err(source) => Err(ZenohError::Decode { key: p.key, source }),
        }
    }

    /// The next message, waiting up to `timeout`. A payload that does not decode is an
    /// error for that sample only; the next call goes on with the queue.
    pub fn recv_timeout(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<ReceivedJointState>, ZenohError> {
        match self.inner.recv_timeout(timeout)? {
            Some(p) => self.decode(p).map(Some),
            None => Ok(None),
        }
    }

    /// The next queued message, without waiting.
    pub fn try_recv(&mut self) -> Result<Option<ReceivedJointState>, ZenohError> {
        match self.inner.try_recv()? {
            Some(p) => self.decode(p).map(Some),
            None => Ok(None),
        }
    }
}
