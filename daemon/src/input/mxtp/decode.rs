//! Xsens MVN network streamer ("MXTP") datagrams: pure decoding, encoding and the reassembly
//! of samples split over several datagrams. No I/O.
//!
//! Every datagram is big-endian: a 24-byte header, then `payload size` bytes.
//!
//! | bytes | field |
//! |---|---|
//! | 0..6 | `MXTP` and the message type as two ASCII digits (`02`: quaternion pose) |
//! | 6..10 | `u32` sample counter |
//! | 10 | `u8` datagram counter: index within the sample, bit 7 set on the sample's last datagram |
//! | 11 | `u8` items in this datagram |
//! | 12..16 | `u32` time code, ms since the start of the recording |
//! | 16 | `u8` character id |
//! | 17 | `u8` body segments (23) |
//! | 18 | `u8` props |
//! | 19 | `u8` finger segments |
//! | 20..22 | reserved |
//! | 22..24 | `u16` payload size, bytes |
//!
//! Type 02 items are 32 bytes: `i32` segment id (1-based, [`MVN_SEGMENTS`] order), position
//! `f32[3]` (Z up; centimetres by the spec, metres from some streamers: the config says which),
//! orientation quaternion `f32[4]` (w x y z). A sample's items are the body segments, then
//! props, then finger segments, in datagram order.
//!
//! Decoding never panics and reserves nothing the datagram cannot hold; NaN or infinite
//! values are errors.

use std::collections::VecDeque;

use glam::{Quat, Vec3};
use serde::Serialize;

/// Bytes of the header.
pub const HEADER_BYTES: usize = 24;
/// Bytes of one type-02 item.
pub const POSE_ITEM_BYTES: usize = 32;
/// Message type: quaternion pose.
pub const TYPE_POSE_QUATERNION: u8 = 2;
/// The MVN streamer's default UDP port.
pub const DEFAULT_MXTP_PORT: u16 = 9763;
/// Datagram-counter bit: last datagram of the sample.
pub const LAST_DATAGRAM: u8 = 0x80;
/// Samples waiting for their other datagrams; an older incomplete one is dropped.
pub const MAX_PENDING_SAMPLES: usize = 4;
/// Largest UDP payload.
pub const MAX_DATAGRAM_BYTES: usize = 65_507;

/// The 23 MVN body segments, by id - 1 (the motion library's list, which MVNX files share).
pub use symoflow_motion::mvnx::MVN_SEGMENTS;

/// A datagram that is not a valid MXTP datagram.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MxtpError {
    #[error("datagram of {len} bytes is shorter than the {HEADER_BYTES}-byte MXTP header")]
    Truncated { len: usize },
    #[error("datagram of {len} bytes is over the UDP limit")]
    Oversized { len: usize },
    #[error("datagram does not start with MXTP")]
    BadMagic,
    #[error("message type {0:?} is not two decimal digits")]
    BadType([u8; 2]),
    #[error("header says {declared} payload bytes, the datagram has {actual}")]
    PayloadSize { declared: usize, actual: usize },
    #[error("{items} items of {item_bytes} bytes do not fill a {payload}-byte payload")]
    ItemCount {
        items: usize,
        item_bytes: usize,
        payload: usize,
    },
    #[error("message type {0} is not the quaternion pose (02)")]
    OtherType(u8),
    #[error("{what} is not finite")]
    NonFinite { what: &'static str },
    #[error("body segment {id} is missing or repeated in the sample")]
    BadSegments { id: i32 },
    #[error("sample {sample}: {items} items for {expected} segments, props and fingers")]
    TooManyItems {
        sample: u32,
        items: usize,
        expected: usize,
    },
}

impl MxtpError {
    /// A short snake_case name per variant, for drop counters by reason.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Truncated { .. } => "truncated",
            Self::Oversized { .. } => "oversized",
            Self::BadMagic => "bad_magic",
            Self::BadType(_) => "bad_type",
            Self::PayloadSize { .. } => "payload_size",
            Self::ItemCount { .. } => "item_count",
            Self::OtherType(_) => "other_type",
            Self::NonFinite { .. } => "non_finite",
            Self::BadSegments { .. } => "bad_segments",
            Self::TooManyItems { .. } => "too_many_items",
        }
    }
}

/// The 24-byte header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MxtpHeader {
    pub message_type: u8,
    pub sample_counter: u32,
    /// Index of this datagram within the sample (bits 0-6 of the datagram counter).
    pub datagram_index: u8,
    /// Bit 7 of the datagram counter.
    pub last_datagram: bool,
    pub item_count: u8,
    pub time_code_ms: u32,
    pub character_id: u8,
    pub body_segments: u8,
    pub props: u8,
    pub finger_segments: u8,
    pub payload_bytes: u16,
}

/// One segment's pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentPose {
    /// 1-based segment id.
    pub id: i32,
    /// Position, in the streamer's unit, Z up.
    pub position: Vec3,
    pub rotation: Quat,
}

/// A whole sample: every datagram's items, in order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseSample {
    pub sample_counter: u32,
    pub time_code_ms: u32,
    pub character_id: u8,
    pub body_segments: u8,
    pub props: u8,
    pub finger_segments: u8,
    pub items: Vec<SegmentPose>,
}

impl PoseSample {
    /// The body segments' positions in [`MVN_SEGMENTS`] order; every id `1..=body_segments`
    /// exactly once among the first `body_segments` items, else [`MxtpError::BadSegments`].
    pub fn body_positions(&self) -> Result<[Vec3; 23], MxtpError> {
        let mut out = [Vec3::NAN; 23];
        let mut seen = [false; 23];
        let n = usize::from(self.body_segments).min(self.items.len());
        for item in &self.items[..n] {
            // Ids come off the wire: `i32::MIN - 1` must not overflow (found by the fuzz run).
            let Some(slot) = usize::try_from(item.id)
                .ok()
                .and_then(|i| i.checked_sub(1))
                .filter(|i| *i < 23)
            else {
                continue;
            };
            if seen[slot] {
                return Err(MxtpError::BadSegments { id: item.id });
            }
            seen[slot] = true;
            out[slot] = item.position;
        }
        match seen.iter().position(|s| !s) {
            Some(missing) => Err(MxtpError::BadSegments {
                id: missing as i32 + 1,
            }),
            None => Ok(out),
        }
    }
}

fn be_u32(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

fn be_f32(b: &[u8]) -> f32 {
    f32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

/// The header and payload of one datagram (any message type).
pub fn decode_header(datagram: &[u8]) -> Result<(MxtpHeader, &[u8]), MxtpError> {
    if datagram.len() > MAX_DATAGRAM_BYTES {
        return Err(MxtpError::Oversized {
            len: datagram.len(),
        });
    }
    if datagram.len() < HEADER_BYTES {
        return Err(MxtpError::Truncated {
            len: datagram.len(),
        });
    }
    let h = &datagram[..HEADER_BYTES];
    if &h[..4] != b"MXTP" {
        return Err(MxtpError::BadMagic);
    }
    let digits = [h[4], h[5]];
    if !digits.iter().all(u8::is_ascii_digit) {
        return Err(MxtpError::BadType(digits));
    }
    let header = MxtpHeader {
        message_type: (h[4] - b'0') * 10 + (h[5] - b'0'),
        sample_counter: be_u32(&h[6..10]),
        datagram_index: h[10] & !LAST_DATAGRAM,
        last_datagram: h[10] & LAST_DATAGRAM != 0,
        item_count: h[11],
        time_code_ms: be_u32(&h[12..16]),
        character_id: h[16],
        body_segments: h[17],
        props: h[18],
        finger_segments: h[19],
        payload_bytes: u16::from_be_bytes([h[22], h[23]]),
    };
    let payload = &datagram[HEADER_BYTES..];
    if usize::from(header.payload_bytes) != payload.len() {
        return Err(MxtpError::PayloadSize {
            declared: usize::from(header.payload_bytes),
            actual: payload.len(),
        });
    }
    Ok((header, payload))
}

/// The items of a type-02 datagram.
pub fn decode_pose_items(
    header: &MxtpHeader,
    payload: &[u8],
) -> Result<Vec<SegmentPose>, MxtpError> {
    if header.message_type != TYPE_POSE_QUATERNION {
        return Err(MxtpError::OtherType(header.message_type));
    }
    let items = usize::from(header.item_count);
    if items * POSE_ITEM_BYTES != payload.len() {
        return Err(MxtpError::ItemCount {
            items,
            item_bytes: POSE_ITEM_BYTES,
            payload: payload.len(),
        });
    }
    payload
        .chunks_exact(POSE_ITEM_BYTES)
        .map(|c| {
            let id = i32::from_be_bytes([c[0], c[1], c[2], c[3]]);
            let f = |i: usize| be_f32(&c[4 + 4 * i..8 + 4 * i]);
            let position = Vec3::new(f(0), f(1), f(2));
            let rotation = Quat::from_xyzw(f(4), f(5), f(6), f(3));
            if !position.is_finite() {
                return Err(MxtpError::NonFinite {
                    what: "segment position",
                });
            }
            if !rotation.is_finite() {
                return Err(MxtpError::NonFinite {
                    what: "segment orientation",
                });
            }
            Ok(SegmentPose {
                id,
                position,
                rotation,
            })
        })
        .collect()
}

/// Splits a pose sample into type-02 datagrams of at most `items_per_datagram` items each
/// (at least 1, at most 255), as a streamer sends it.
pub fn encode_pose_sample(sample: &PoseSample, items_per_datagram: usize) -> Vec<Vec<u8>> {
    let per = items_per_datagram.clamp(1, 255);
    let chunks: Vec<&[SegmentPose]> = if sample.items.is_empty() {
        vec![&[]]
    } else {
        sample.items.chunks(per).collect()
    };
    let last = chunks.len() - 1;
    chunks
        .iter()
        .enumerate()
        .map(|(i, items)| {
            let mut d = Vec::with_capacity(HEADER_BYTES + items.len() * POSE_ITEM_BYTES);
            d.extend(b"MXTP02");
            d.extend(sample.sample_counter.to_be_bytes());
            let index = (i as u8) & !LAST_DATAGRAM;
            d.push(if i == last {
                index | LAST_DATAGRAM
            } else {
                index
            });
            d.push(items.len() as u8);
            d.extend(sample.time_code_ms.to_be_bytes());
            d.extend([
                sample.character_id,
                sample.body_segments,
                sample.props,
                sample.finger_segments,
                0,
                0,
            ]);
            d.extend(((items.len() * POSE_ITEM_BYTES) as u16).to_be_bytes());
            for s in *items {
                d.extend(s.id.to_be_bytes());
                for x in s.position.to_array() {
                    d.extend(x.to_be_bytes());
                }
                for x in [s.rotation.w, s.rotation.x, s.rotation.y, s.rotation.z] {
                    d.extend(x.to_be_bytes());
                }
            }
            d
        })
        .collect()
}

#[derive(Debug)]
struct Partial {
    character_id: u8,
    sample_counter: u32,
    header: MxtpHeader,
    parts: Vec<Option<Vec<SegmentPose>>>,
    last_index: Option<u8>,
    items: usize,
}

/// Puts samples split over several datagrams back together, by character and sample counter.
/// At most [`MAX_PENDING_SAMPLES`] wait; when one more starts, the oldest is given up.
#[derive(Debug, Default)]
pub struct Reassembler {
    pending: VecDeque<Partial>,
}

/// What one [`Reassembler::push`] gave.
#[derive(Debug, Default)]
pub struct Reassembled {
    /// The sample this datagram completed.
    pub sample: Option<PoseSample>,
    /// Incomplete samples given up to make room, or overtaken by this completed one.
    pub abandoned: u64,
}

impl Reassembler {
    /// Takes one decoded type-02 datagram.
    pub fn push(
        &mut self,
        header: MxtpHeader,
        items: Vec<SegmentPose>,
    ) -> Result<Reassembled, MxtpError> {
        let mut out = Reassembled::default();
        let key = (header.character_id, header.sample_counter);
        let at = match self
            .pending
            .iter()
            .position(|p| (p.character_id, p.sample_counter) == key)
        {
            Some(i) => i,
            None => {
                if self.pending.len() >= MAX_PENDING_SAMPLES {
                    self.pending.pop_front();
                    out.abandoned += 1;
                }
                self.pending.push_back(Partial {
                    character_id: header.character_id,
                    sample_counter: header.sample_counter,
                    header,
                    parts: Vec::new(),
                    last_index: None,
                    items: 0,
                });
                self.pending.len() - 1
            }
        };
        let p = &mut self.pending[at];
        let limit = usize::from(header.body_segments)
            + usize::from(header.props)
            + usize::from(header.finger_segments);
        p.items += items.len();
        if p.items > limit {
            let sample = p.sample_counter;
            let items = p.items;
            self.pending.remove(at);
            return Err(MxtpError::TooManyItems {
                sample,
                items,
                expected: limit,
            });
        }
        let i = usize::from(header.datagram_index);
        if p.parts.len() <= i {
            p.parts.resize(i + 1, None);
        }
        p.parts[i] = Some(items);
        if header.last_datagram {
            p.last_index = Some(header.datagram_index);
        }
        let complete = p.last_index.is_some_and(|l| {
            p.parts.len() == usize::from(l) + 1 && p.parts.iter().all(Option::is_some)
        });
        if complete && let Some(p) = self.pending.remove(at) {
            // Older samples of this character that are still incomplete will not be.
            let before = self.pending.len();
            self.pending.retain(|q| {
                q.character_id != p.character_id || q.sample_counter > p.sample_counter
            });
            out.abandoned += (before - self.pending.len()) as u64;
            out.sample = Some(PoseSample {
                sample_counter: p.sample_counter,
                time_code_ms: p.header.time_code_ms,
                character_id: p.character_id,
                body_segments: p.header.body_segments,
                props: p.header.props,
                finger_segments: p.header.finger_segments,
                items: p.parts.into_iter().flatten().flatten().collect(),
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn sample(counter: u32) -> PoseSample {
        PoseSample {
            sample_counter: counter,
            time_code_ms: 1000 + counter,
            character_id: 0,
            body_segments: 23,
            props: 0,
            finger_segments: 0,
            items: (1..=23)
                .map(|id| SegmentPose {
                    id,
                    position: Vec3::new(id as f32, -(id as f32), 100.0 + id as f32),
                    rotation: Quat::from_rotation_z(0.1 * id as f32),
                })
                .collect(),
        }
    }

    #[test]
    fn extreme_segment_ids_are_bad_segments_not_an_overflow() {
        for id in [i32::MIN, -1, 0, 24, i32::MAX] {
            let mut s = sample(1);
            s.items[4].id = id;
            assert!(
                matches!(s.body_positions(), Err(MxtpError::BadSegments { id: 5 })),
                "id {id}: {:?}",
                s.body_positions()
            );
        }
    }

    fn decode_all(datagrams: &[Vec<u8>], r: &mut Reassembler) -> Vec<PoseSample> {
        datagrams
            .iter()
            .filter_map(|d| {
                let (h, p) = decode_header(d).unwrap();
                let items = decode_pose_items(&h, p).unwrap();
                r.push(h, items).unwrap().sample
            })
            .collect()
    }

    #[test]
    fn a_sample_split_over_three_datagrams_comes_back_whole() {
        let s = sample(7);
        let d = encode_pose_sample(&s, 10);
        assert_eq!(d.len(), 3);
        assert_eq!(d[0][10], 0);
        assert_eq!(d[2][10], 0x82);
        assert_eq!(d[0].len(), HEADER_BYTES + 10 * POSE_ITEM_BYTES);
        let mut r = Reassembler::default();
        // Out of order: the last one first.
        let got = decode_all(&[d[2].clone(), d[0].clone(), d[1].clone()], &mut r);
        assert_eq!(got, vec![s.clone()]);
        assert_eq!(
            got[0].body_positions().unwrap()[22],
            Vec3::new(23.0, -23.0, 123.0)
        );
    }

    #[test]
    fn a_sample_missing_a_datagram_is_given_up_when_a_later_one_completes() {
        let mut r = Reassembler::default();
        let a = encode_pose_sample(&sample(1), 12);
        let (h, p) = decode_header(&a[0]).unwrap();
        assert!(
            r.push(h, decode_pose_items(&h, p).unwrap())
                .unwrap()
                .sample
                .is_none()
        );
        let mut abandoned = 0;
        for d in encode_pose_sample(&sample(2), 12) {
            let (h, p) = decode_header(&d).unwrap();
            abandoned += r
                .push(h, decode_pose_items(&h, p).unwrap())
                .unwrap()
                .abandoned;
        }
        assert_eq!(abandoned, 1);
        assert!(r.pending.is_empty());
    }

    #[test]
    fn bad_datagrams_are_typed_errors() {
        let d = &encode_pose_sample(&sample(1), 23)[0];
        assert_eq!(decode_header(&d[..10]).unwrap_err().kind(), "truncated");
        assert_eq!(decode_header(&d[..100]).unwrap_err().kind(), "payload_size");
        let mut bad = d.clone();
        bad[0] = b'X';
        assert_eq!(decode_header(&bad).unwrap_err(), MxtpError::BadMagic);
        let mut bad = d.clone();
        bad[5] = b'x';
        assert_eq!(decode_header(&bad).unwrap_err().kind(), "bad_type");
        let mut bad = d.clone();
        bad[11] = 22;
        let (h, p) = decode_header(&bad).unwrap();
        assert_eq!(decode_pose_items(&h, p).unwrap_err().kind(), "item_count");
        let mut bad = d.clone();
        bad[HEADER_BYTES + 4..HEADER_BYTES + 8].copy_from_slice(&f32::NAN.to_be_bytes());
        let (h, p) = decode_header(&bad).unwrap();
        assert_eq!(decode_pose_items(&h, p).unwrap_err().kind(), "non_finite");
        let mut other = d.clone();
        other[4..6].copy_from_slice(b"20");
        let (h, p) = decode_header(&other).unwrap();
        assert_eq!(
            decode_pose_items(&h, p).unwrap_err(),
            MxtpError::OtherType(20)
        );
        let mut s = sample(1);
        s.items[3].id = 1;
        assert_eq!(
            s.body_positions().unwrap_err(),
            MxtpError::BadSegments { id: 1 }
        );
    }
}
