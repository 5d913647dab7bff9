//! The partner's skeleton over zenoh: one JSON message per frame on one key.
//!
//! # The skeleton message
//! Key: `symoflow/partner/skeleton` by default ([`DEFAULT_PARTNER_KEY`]). Payload: UTF-8 JSON.
//!
//! ```json
//! {"seq": 12, "stamp_s": 1718000000.4, "up": "y", "joints": [[0.0, 0.93, 0.0], ...22 entries]}
//! {"seq": 12, "stamp_s": 1718000000.4, "up": "z", "names": ["Hips", "LeftUpLeg", ...],
//!  "joints": [[0.0, 0.0, 0.93], ...one per name]}
//! ```
//! | field | meaning |
//! |---|---|
//! | `seq` | the publisher's message counter (u64, +1 a message; gaps are counted as missed) |
//! | `stamp_s` | when the pose was captured, s on the publisher's clock (finite, >= 0, increasing; wall-clock time survives a publisher restart) |
//! | `up` | `"y"` (default; x left, z forward: SMPL / BVH) or `"z"` (InterHuman's raw axes; turned to Y up with `motion::frames::zup_to_yup`) |
//! | `joints` | positions, m: without `names`, exactly 22 in SMPL-22 order (`pelvis, left_hip, right_hip, spine1, left_knee, right_knee, spine2, left_ankle, right_ankle, spine3, left_foot, right_foot, neck, left_collar, right_collar, head, left_shoulder, right_shoulder, left_elbow, right_elbow, left_wrist, right_wrist`) |
//! | `names` | optional: one name per joint, mapped onto SMPL-22 at ingest by the config's `joint_map` (SMPL names need no map) |
//!
//! Other keys are ignored. A payload that does not decode (not JSON, wrong joint count, a
//! negative stamp) is counted as a drop ([`super::DropReason::Decode`]) and never stops the
//! source. The example publisher `python -m symoflow_sim.partner_pub` streams an InterHuman
//! person file in this format.

use std::sync::Arc;
use std::time::{Duration, Instant};

use glam::Vec3;
use serde::{Deserialize, Serialize};
use symoflow_drivers::zenoh::{
    DEFAULT_SUBSCRIBER_CAPACITY, Session, ZenohSessionConfig, ZenohSubscriber,
};
use symoflow_motion::NUM_JOINTS;
use symoflow_motion::bvh::UpAxis;
use symoflow_motion::frames::zup_to_yup;

use super::{Clock, DropReason, InputError, PartnerSource, RawJoints, RawPartnerFrame};

/// Default key of the partner skeleton.
pub const DEFAULT_PARTNER_KEY: &str = "symoflow/partner/skeleton";

/// One skeleton message, as on the wire (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartnerMessage {
    /// The publisher's message counter.
    pub seq: u64,
    /// Capture time on the publisher's clock, s.
    pub stamp_s: f64,
    /// Up axis of `joints`.
    #[serde(default)]
    pub up: UpAxis,
    /// Joint names, one per entry of `joints`; absent: SMPL-22 order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
    /// Joint positions, m.
    pub joints: Vec<[f32; 3]>,
}

/// A payload that is not a skeleton message.
#[derive(Debug, thiserror::Error)]
pub enum PartnerDecodeError {
    /// Not JSON of the message's shape.
    #[error("not a skeleton message: {0}")]
    Json(#[from] serde_json::Error),
    /// `stamp_s` is negative or not finite.
    #[error("stamp_s {stamp_s} is not a finite time >= 0")]
    BadStamp { stamp_s: f64 },
    /// Without `names`, `joints` must hold the 22 SMPL joints.
    #[error("{found} joints without names; SMPL-22 order needs {expected}")]
    JointCount { expected: usize, found: usize },
    /// `names` and `joints` differ in length.
    #[error("{names} names for {joints} joints")]
    NamesMismatch { names: usize, joints: usize },
}

/// Decodes one payload.
pub fn decode_partner_message(payload: &[u8]) -> Result<PartnerMessage, PartnerDecodeError> {
    let m: PartnerMessage = serde_json::from_slice(payload)?;
    if !(m.stamp_s.is_finite() && m.stamp_s >= 0.0) {
        return Err(PartnerDecodeError::BadStamp { stamp_s: m.stamp_s });
    }
    match &m.names {
        None if m.joints.len() != NUM_JOINTS => Err(PartnerDecodeError::JointCount {
            expected: NUM_JOINTS,
            found: m.joints.len(),
        }),
        Some(names) if names.len() != m.joints.len() => Err(PartnerDecodeError::NamesMismatch {
            names: names.len(),
            joints: m.joints.len(),
        }),
        _ => Ok(m),
    }
}

/// Encodes one message (what a Rust publisher or a test sends).
pub fn encode_partner_message(message: &PartnerMessage) -> Vec<u8> {
    // Serialising plain numbers, strings and vectors cannot fail.
    serde_json::to_vec(message).unwrap_or_default()
}

impl PartnerMessage {
    /// The frame this message describes, Y up, received at `receive_time`.
    pub fn to_raw(&self, receive_time: Duration) -> RawPartnerFrame {
        let p = |v: &[f32; 3]| {
            let v = Vec3::from_array(*v);
            match self.up {
                UpAxis::Y => v,
                UpAxis::Z => zup_to_yup(v),
            }
        };
        let joints = match &self.names {
            Some(names) => RawJoints::Named(
                names
                    .iter()
                    .cloned()
                    .zip(self.joints.iter().map(p))
                    .collect(),
            ),
            None => RawJoints::Smpl22 {
                positions: std::array::from_fn(|j| self.joints.get(j).map_or(Vec3::NAN, p)),
                rotations: None,
            },
        };
        RawPartnerFrame {
            seq: self.seq,
            // Checked finite and >= 0 by the decoder; saturates for absurd stamps.
            source_time: Duration::try_from_secs_f64(self.stamp_s).unwrap_or(Duration::MAX),
            receive_time,
            joints,
        }
    }
}

/// Where the zenoh partner source listens.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohPartnerConfig {
    /// The session (endpoints, mode; scouting off by default).
    pub session: ZenohSessionConfig,
    /// The skeleton key.
    pub key: String,
    /// Queue depth; when full the oldest message goes (and shows as a sequence gap).
    pub capacity: usize,
}

impl Default for ZenohPartnerConfig {
    fn default() -> Self {
        Self {
            session: ZenohSessionConfig::default(),
            key: DEFAULT_PARTNER_KEY.to_string(),
            capacity: DEFAULT_SUBSCRIBER_CAPACITY,
        }
    }
}

/// The partner skeleton from a zenoh key.
#[derive(Debug)]
pub struct ZenohPartnerSource {
    name: String,
    key: String,
    // Kept so the subscription lives as long as the source.
    _session: Session,
    subscriber: ZenohSubscriber,
    clock: Arc<dyn Clock>,
    last_seq: Option<u64>,
    received: u64,
    decode_errors: u64,
    missed: u64,
    restarts: u64,
    pending_decode: u64,
    last_decode_error: String,
    pending_missed: u64,
}

impl ZenohPartnerSource {
    /// Opens a session and subscribes.
    pub fn open(config: &ZenohPartnerConfig, clock: Arc<dyn Clock>) -> Result<Self, InputError> {
        let session = config.session.open().map_err(|source| InputError::Zenoh {
            key: config.key.clone(),
            source,
        })?;
        Self::from_session(session, &config.key, config.capacity, clock)
    }

    /// Subscribes on a session the daemon already has (status, drivers share it).
    pub fn from_session(
        session: Session,
        key: &str,
        capacity: usize,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, InputError> {
        let subscriber = ZenohSubscriber::declare(&session, key, capacity).map_err(|source| {
            InputError::Zenoh {
                key: key.to_string(),
                source,
            }
        })?;
        Ok(Self {
            name: format!("zenoh:{key}"),
            key: key.to_string(),
            _session: session,
            subscriber,
            clock,
            last_seq: None,
            received: 0,
            decode_errors: 0,
            missed: 0,
            restarts: 0,
            pending_decode: 0,
            last_decode_error: String::new(),
            pending_missed: 0,
        })
    }

    /// The subscribed key.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Payloads received (decoded or not).
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Payloads that did not decode.
    pub fn decode_errors(&self) -> u64 {
        self.decode_errors
    }

    /// Messages the publisher numbered but that never arrived.
    pub fn missed(&self) -> u64 {
        self.missed
    }

    /// Times the publisher's `seq` went back (a restarted publisher).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    fn take(&mut self, payload: &[u8]) -> Option<RawPartnerFrame> {
        self.received += 1;
        match decode_partner_message(payload) {
            Ok(m) => {
                match self.last_seq {
                    Some(last) if m.seq > last + 1 => {
                        self.missed += m.seq - last - 1;
                        self.pending_missed += m.seq - last - 1;
                    }
                    Some(last) if m.seq <= last => self.restarts += 1,
                    _ => {}
                }
                self.last_seq = Some(m.seq);
                Some(m.to_raw(self.clock.now()))
            }
            Err(e) => {
                self.decode_errors += 1;
                self.pending_decode += 1;
                self.last_decode_error = e.to_string();
                None
            }
        }
    }
}

impl PartnerSource for ZenohPartnerSource {
    fn name(&self) -> &str {
        &self.name
    }

    /// Waits on the subscription (real time: it is an I/O wait) for the next message that
    /// decodes; payloads that do not are counted and skipped.
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<RawPartnerFrame>, InputError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let got = if left.is_zero() {
                self.subscriber.try_recv()
            } else {
                self.subscriber.recv_timeout(left)
            }
            .map_err(|source| InputError::Zenoh {
                key: self.key.clone(),
                source,
            })?;
            match got {
                None => return Ok(None),
                Some(p) => {
                    if let Some(frame) = self.take(&p.payload) {
                        return Ok(Some(frame));
                    }
                    if left.is_zero() {
                        return Ok(None);
                    }
                }
            }
        }
    }

    fn finished(&self) -> bool {
        false
    }

    fn take_drops(&mut self) -> Vec<DropReason> {
        let mut out: Vec<DropReason> = (0..std::mem::take(&mut self.pending_decode))
            .map(|_| DropReason::Decode {
                error: self.last_decode_error.clone(),
            })
            .collect();
        let missed = std::mem::take(&mut self.pending_missed);
        if missed > 0 {
            out.push(DropReason::Missed { frames: missed });
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn smpl_message(seq: u64) -> PartnerMessage {
        PartnerMessage {
            seq,
            stamp_s: seq as f64 / 30.0,
            up: UpAxis::Y,
            names: None,
            joints: (0..NUM_JOINTS).map(|j| [j as f32, 1.0, 2.0]).collect(),
        }
    }

    #[test]
    fn messages_round_trip_and_bad_ones_are_named() {
        let m = smpl_message(3);
        let bytes = encode_partner_message(&m);
        assert_eq!(decode_partner_message(&bytes).unwrap(), m);
        let text = String::from_utf8(bytes).unwrap();
        assert!(
            text.contains("\"stamp_s\"") && !text.contains("names"),
            "{text}"
        );

        let mut short = smpl_message(0);
        short.joints.pop();
        assert!(matches!(
            decode_partner_message(&encode_partner_message(&short)),
            Err(PartnerDecodeError::JointCount {
                expected: 22,
                found: 21
            })
        ));
        let mut named = smpl_message(0);
        named.names = Some(vec!["a".into()]);
        assert!(matches!(
            decode_partner_message(&encode_partner_message(&named)),
            Err(PartnerDecodeError::NamesMismatch {
                names: 1,
                joints: 22
            })
        ));
        let mut late = smpl_message(0);
        late.stamp_s = -1.0;
        assert!(matches!(
            decode_partner_message(&encode_partner_message(&late)),
            Err(PartnerDecodeError::BadStamp { .. })
        ));
        assert!(matches!(
            decode_partner_message(b"\x00\x01garbage"),
            Err(PartnerDecodeError::Json(_))
        ));
        // Python's json.dumps writes NaN as a bare token, which is not JSON.
        assert!(decode_partner_message(br#"{"seq":0,"stamp_s":NaN,"joints":[]}"#).is_err());
    }

    #[test]
    fn z_up_messages_arrive_y_up_and_names_are_kept() {
        let json = br#"{"seq": 7, "stamp_s": 0.5, "up": "z", "names": ["Hips", "Head"],
                        "joints": [[1, 2, 3], [0, 0, 1.7]], "frame_id": "mocap"}"#;
        let m = decode_partner_message(json).unwrap();
        let raw = m.to_raw(Duration::from_secs(9));
        assert_eq!(raw.seq, 7);
        assert_eq!(raw.source_time, Duration::from_millis(500));
        assert_eq!(raw.receive_time, Duration::from_secs(9));
        match raw.joints {
            RawJoints::Named(j) => {
                assert_eq!(
                    j[0],
                    ("Hips".to_string(), zup_to_yup(Vec3::new(1.0, 2.0, 3.0)))
                );
                assert_eq!(j[1].1, Vec3::new(0.0, 1.7, 0.0));
            }
            other => panic!("{other:?}"),
        }
    }
}
