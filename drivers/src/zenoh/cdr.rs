//! `sensor_msgs/msg/JointState` in CDR (XCDR1, little-endian), byte for byte what a ROS 2
//! node publishes through DDS and zenoh-bridge-ros2dds routes as a zenoh payload.
//!
//! Layout after the 4-byte encapsulation header `00 01 00 00` (CDR_LE, options 0). Offsets
//! for alignment count from the first byte after the header; each primitive is aligned to
//! its own size (u32/i32 to 4, f64 to 8), and an empty sequence has no element padding.
//!
//! | field | wire |
//! |---|---|
//! | header.stamp.sec | i32 |
//! | header.stamp.nanosec | u32 |
//! | header.frame_id | u32 length incl. NUL, bytes, NUL |
//! | name | u32 count, then per string: align 4, u32 length incl. NUL, bytes, NUL |
//! | position, velocity, effort | align 4, u32 count; if count > 0: align 8, count x f64 |
//!
//! Decoding ignores bytes after the last field (DDS may pad a sample to a multiple of 4).

use super::message::{JointStateCodecError, JointStateMessage, Stamp};

/// Encapsulation header: representation id CDR_LE (0x0001), options 0.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Encodes a message (refused if `validate` fails or a string holds a NUL).
pub fn encode_cdr(msg: &JointStateMessage) -> Result<Vec<u8>, JointStateCodecError> {
    msg.validate()?;
    let mut w = Writer::new();
    w.u32(msg.stamp.sec as u32);
    w.u32(msg.stamp.nanosec);
    w.string("header.frame_id", &msg.frame_id)?;
    w.u32(count(msg.names.len())?);
    for name in &msg.names {
        w.string("name", name)?;
    }
    for (_, values) in msg.quantities() {
        w.f64_sequence(values)?;
    }
    Ok(w.buf)
}

/// Decodes a message; the result passed `validate` (finite values, ROS shape rule).
pub fn decode_cdr(bytes: &[u8]) -> Result<JointStateMessage, JointStateCodecError> {
    if bytes.len() < 4 {
        return Err(JointStateCodecError::Truncated {
            field: "encapsulation header",
            offset: 0,
            needed: 4,
            available: bytes.len(),
        });
    }
    let header = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if header != CDR_LE_HEADER {
        // Options bytes are reserved; only the representation id decides what follows.
        if header[..2] != CDR_LE_HEADER[..2] {
            return Err(JointStateCodecError::UnsupportedEncapsulation { found: header });
        }
    }
    let mut r = Reader {
        body: &bytes[4..],
        pos: 0,
    };
    let sec = r.u32("header.stamp.sec")? as i32;
    let nanosec = r.u32("header.stamp.nanosec")?;
    let frame_id = r.string("header.frame_id")?;
    let n = r.count("name", 8)?;
    let mut names = Vec::with_capacity(n);
    for _ in 0..n {
        names.push(r.string("name")?);
    }
    let positions_rad = r.f64_sequence("position")?;
    let velocities_rad_s = r.f64_sequence("velocity")?;
    let efforts_nm = r.f64_sequence("effort")?;
    let msg = JointStateMessage {
        stamp: Stamp { sec, nanosec },
        frame_id,
        names,
        positions_rad,
        velocities_rad_s,
        efforts_nm,
    };
    msg.validate()?;
    Ok(msg)
}

fn count(n: usize) -> Result<u32, JointStateCodecError> {
    u32::try_from(n).map_err(|_| JointStateCodecError::TooLarge {
        field: "sequence length",
        value: n,
        max: u32::MAX as usize,
    })
}

struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    fn new() -> Self {
        Self {
            buf: CDR_LE_HEADER.to_vec(),
        }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - CDR_LE_HEADER.len()).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    fn string(&mut self, field: &'static str, s: &str) -> Result<(), JointStateCodecError> {
        if s.contains('\0') {
            return Err(JointStateCodecError::BadString {
                field,
                offset: self.buf.len() - CDR_LE_HEADER.len(),
                reason: "contains a NUL byte",
            });
        }
        self.u32(count(s.len() + 1)?);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        Ok(())
    }

    fn f64_sequence(&mut self, values: &[f64]) -> Result<(), JointStateCodecError> {
        self.u32(count(values.len())?);
        if !values.is_empty() {
            self.align(8);
            for v in values {
                self.buf.extend_from_slice(&v.to_le_bytes());
            }
        }
        Ok(())
    }
}

struct Reader<'a> {
    body: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn align(&mut self, n: usize) {
        self.pos = self.pos.div_ceil(n) * n;
    }

    fn take(&mut self, field: &'static str, n: usize) -> Result<&[u8], JointStateCodecError> {
        let available = self.body.len().saturating_sub(self.pos);
        if available < n {
            return Err(JointStateCodecError::Truncated {
                field,
                offset: self.pos,
                needed: n,
                available,
            });
        }
        let s = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, JointStateCodecError> {
        self.align(4);
        let b = self.take(field, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A sequence count, checked against the bytes left so a corrupt length cannot make the
    /// decoder allocate gigabytes.
    fn count(
        &mut self,
        field: &'static str,
        min_element: usize,
    ) -> Result<usize, JointStateCodecError> {
        let n = self.u32(field)? as usize;
        let available = self.body.len().saturating_sub(self.pos);
        if n.saturating_mul(min_element) > available {
            return Err(JointStateCodecError::ImpossibleCount {
                field,
                count: n,
                available,
            });
        }
        Ok(n)
    }

    fn string(&mut self, field: &'static str) -> Result<String, JointStateCodecError> {
        let len = self.u32(field)? as usize;
        let offset = self.pos;
        // Some writers send length 0 for the empty string; CDR proper sends 1 (the NUL).
        if len == 0 {
            return Ok(String::new());
        }
        let bytes = self.take(field, len)?;
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(JointStateCodecError::BadString {
                field,
                offset,
                reason: "missing terminating NUL",
            });
        }
        String::from_utf8(text.to_vec()).map_err(|_| JointStateCodecError::BadString {
            field,
            offset,
            reason: "not UTF-8",
        })
    }

    fn f64_sequence(&mut self, field: &'static str) -> Result<Vec<f64>, JointStateCodecError> {
        let n = self.count(field, 8)?;
        if n == 0 {
            return Ok(Vec::new());
        }
        self.align(8);
        let bytes = self.take(field, n * 8)?;
        Ok(bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    /// Derived by hand from the layout in the module doc (offsets after the header):
    /// stamp {1, 2}; frame_id "" = len 1 + NUL @8..13, pad to 16; name count 1 @16; "a" =
    /// len 2 @20, 61 00 @24, pad to 28; position count 1 @28, 1.0 @32 (already 8-aligned);
    /// velocity count 0 @40; effort count 0 @44.
    const SMALL: &str = "00 01 00 00
        01 00 00 00  02 00 00 00
        01 00 00 00  00 00 00 00
        01 00 00 00
        02 00 00 00  61 00 00 00
        01 00 00 00  00 00 00 00  00 00 f0 3f
        00 00 00 00
        00 00 00 00";

    fn small() -> JointStateMessage {
        JointStateMessage {
            stamp: Stamp { sec: 1, nanosec: 2 },
            frame_id: String::new(),
            names: vec!["a".into()],
            positions_rad: vec![1.0],
            velocities_rad_s: vec![],
            efforts_nm: vec![],
        }
    }

    /// The case that needs f64 padding: stamp {1_700_000_000 = 0x6553F100, 250_000_000 =
    /// 0x0EE6B280}; frame_id "base" = len 5 @8, 62 61 73 65 00 @12..17, pad to 20; name
    /// count 1 @20; "j1" = len 3 @24, 6a 31 00 @28, pad to 32; position count 1 @32, pad 4
    /// to 40, 0.5 = 0x3FE0.. @40; velocity count 0 @48; effort count 1 @52, -2.0 = 0xC000..
    /// @56 (8-aligned).
    const PADDED: &str = "00 01 00 00
        00 f1 53 65  80 b2 e6 0e
        05 00 00 00  62 61 73 65  00 00 00 00
        01 00 00 00
        03 00 00 00  6a 31 00 00
        01 00 00 00  00 00 00 00  00 00 00 00 00 00 e0 3f
        00 00 00 00
        01 00 00 00  00 00 00 00 00 00 00 c0";

    fn padded() -> JointStateMessage {
        JointStateMessage {
            stamp: Stamp {
                sec: 1_700_000_000,
                nanosec: 250_000_000,
            },
            frame_id: "base".into(),
            names: vec!["j1".into()],
            positions_rad: vec![0.5],
            velocities_rad_s: vec![],
            efforts_nm: vec![-2.0],
        }
    }

    #[test]
    fn encodes_the_hand_derived_vectors() {
        assert_eq!(encode_cdr(&small()).unwrap(), hex(SMALL));
        assert_eq!(encode_cdr(&padded()).unwrap(), hex(PADDED));
        assert_eq!(hex(SMALL).len(), 52);
        assert_eq!(hex(PADDED).len(), 68);
    }

    #[test]
    fn decodes_the_hand_derived_vectors() {
        assert_eq!(decode_cdr(&hex(SMALL)).unwrap(), small());
        assert_eq!(decode_cdr(&hex(PADDED)).unwrap(), padded());
    }

    #[test]
    fn ignores_dds_tail_padding_and_accepts_zero_length_strings() {
        let mut b = hex(PADDED);
        b.extend_from_slice(&[0, 0]);
        assert_eq!(decode_cdr(&b).unwrap(), padded());
        // frame_id written with length 0 instead of 1 + NUL: names follow at offset 12.
        let b = hex(
            "00 01 00 00  01 00 00 00 02 00 00 00  00 00 00 00  00 00 00 00
                     00 00 00 00  00 00 00 00  00 00 00 00",
        );
        let m = decode_cdr(&b).unwrap();
        assert_eq!(m.frame_id, "");
        assert!(m.names.is_empty());
    }

    #[test]
    fn round_trips_a_twenty_joint_message() {
        let names: Vec<String> = (0..20).map(|i| format!("joint_{i}")).collect();
        let msg = JointStateMessage {
            stamp: Stamp {
                sec: -3,
                nanosec: 999_999_999,
            },
            frame_id: "torso".into(),
            positions_rad: (0..20).map(|i| f64::from(i) * 0.1 - 1.0).collect(),
            velocities_rad_s: (0..20).map(|i| f64::from(i) * -0.01).collect(),
            efforts_nm: (0..20).map(|i| f64::from(i) * 1e-3).collect(),
            names,
        };
        let b = encode_cdr(&msg).unwrap();
        assert_eq!(decode_cdr(&b).unwrap(), msg);
        // Every truncation is an error, never a panic.
        for cut in 0..b.len() {
            assert!(decode_cdr(&b[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn refuses_bad_input() {
        let mut m = small();
        m.positions_rad[0] = f64::NAN;
        assert!(matches!(
            encode_cdr(&m),
            Err(JointStateCodecError::NotFinite { .. })
        ));
        let mut m = small();
        m.velocities_rad_s = vec![1.0, 2.0];
        assert!(matches!(
            encode_cdr(&m),
            Err(JointStateCodecError::LengthMismatch { .. })
        ));
        let mut m = small();
        m.names[0] = "a\0b".into();
        assert!(matches!(
            encode_cdr(&m),
            Err(JointStateCodecError::BadString { .. })
        ));
        // Big-endian CDR.
        let mut b = hex(SMALL);
        b[1] = 0x00;
        assert!(matches!(
            decode_cdr(&b),
            Err(JointStateCodecError::UnsupportedEncapsulation { .. })
        ));
        // A NaN on the wire.
        let mut b = hex(SMALL);
        b[36..44].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(matches!(
            decode_cdr(&b),
            Err(JointStateCodecError::NotFinite { .. })
        ));
        // A hostile name count.
        let mut b = hex(SMALL);
        b[20..24].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            decode_cdr(&b),
            Err(JointStateCodecError::ImpossibleCount { .. })
        ));
        // A string without its NUL.
        let mut b = hex(SMALL);
        b[29] = b'x';
        assert!(matches!(
            decode_cdr(&b),
            Err(JointStateCodecError::BadString { .. })
        ));
    }
}
