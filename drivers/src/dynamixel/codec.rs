//! Pure Dynamixel protocol 2.0 codec: CRC-16, byte stuffing, instruction and status packets,
//! and the parameter layouts of read / write / sync read / sync write. No I/O.
//!
//! Packet: `FF FF FD 00 | ID | LEN_L LEN_H | INST | (ERR) | params | CRC_L CRC_H`, where LEN
//! counts INST (+ ERR for a status) + stuffed params + 2 CRC bytes, and the CRC (polynomial
//! 0x8005, init 0, not reflected) covers everything from the header to the last stuffed
//! parameter. Stuffing inserts `FD` after every `FF FF FD` inside the parameters.

use crate::error::PacketError;

/// The 4-byte packet prefix.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast id (no status packet is returned, except for ping and sync/bulk reads).
pub const BROADCAST_ID: u8 = 0xFE;
/// Largest packet body accepted from the wire; longer length fields are treated as noise.
pub const MAX_BODY_LEN: usize = 4096;

/// Instruction codes.
pub mod instruction {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REG_WRITE: u8 = 0x04;
    pub const ACTION: u8 = 0x05;
    pub const FACTORY_RESET: u8 = 0x06;
    pub const REBOOT: u8 = 0x08;
    pub const CLEAR: u8 = 0x10;
    pub const STATUS: u8 = 0x55;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
    pub const FAST_SYNC_READ: u8 = 0x8A;
    pub const BULK_READ: u8 = 0x92;
    pub const BULK_WRITE: u8 = 0x93;
}

/// Error numbers of the status packet's error byte (bit 7 is the hardware alert).
pub mod status_error {
    pub const RESULT_FAIL: u8 = 0x01;
    pub const INSTRUCTION: u8 = 0x02;
    pub const CRC: u8 = 0x03;
    pub const DATA_RANGE: u8 = 0x04;
    pub const DATA_LENGTH: u8 = 0x05;
    pub const DATA_LIMIT: u8 = 0x06;
    pub const ACCESS: u8 = 0x07;
    /// Bit 7: the servo has a hardware error (see Hardware_Error_Status).
    pub const ALERT: u8 = 0x80;
}

/// CRC-16 of protocol 2.0 (CRC-16/BUYPASS: poly 0x8005, init 0, no reflection, no xor-out).
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &byte in data {
        crc ^= u16::from(byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Inserts `FD` after every `FF FF FD` so the header cannot appear inside the parameters.
pub fn stuff(params: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(params.len() + params.len() / 3);
    for (i, &b) in params.iter().enumerate() {
        out.push(b);
        if b == 0xFD && i >= 2 && params[i - 2] == 0xFF && params[i - 1] == 0xFF {
            out.push(0xFD);
        }
    }
    out
}

/// Removes the `FD` that [`stuff`] inserted (`FF FF FD FD` -> `FF FF FD`).
pub fn unstuff(stuffed: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(stuffed.len());
    let mut i = 0;
    while i < stuffed.len() {
        let b = stuffed[i];
        out.push(b);
        let n = out.len();
        if b == 0xFD
            && n >= 3
            && out[n - 3] == 0xFF
            && out[n - 2] == 0xFF
            && stuffed.get(i + 1) == Some(&0xFD)
        {
            i += 1;
        }
        i += 1;
    }
    out
}

fn encode(id: u8, prefix: &[u8], params: &[u8]) -> Result<Vec<u8>, PacketError> {
    let stuffed = stuff(params);
    let length = prefix.len() + stuffed.len() + 2;
    let length_field = u16::try_from(length).map_err(|_| PacketError::TooLong { length })?;
    let mut out = Vec::with_capacity(7 + length);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&length_field.to_le_bytes());
    out.extend_from_slice(prefix);
    out.extend_from_slice(&stuffed);
    let crc = crc16(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// Builds an instruction packet (stuffed, with CRC).
pub fn encode_instruction(id: u8, instruction: u8, params: &[u8]) -> Result<Vec<u8>, PacketError> {
    encode(id, &[instruction], params)
}

/// Builds a status packet (what a servo sends back).
pub fn encode_status(id: u8, error: u8, params: &[u8]) -> Result<Vec<u8>, PacketError> {
    encode(id, &[instruction::STATUS, error], params)
}

/// A decoded packet, before it is read as an instruction or a status.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawPacket {
    pub id: u8,
    pub instruction: u8,
    /// Everything after INST, unstuffed (for a status: the error byte, then the parameters).
    pub body: Vec<u8>,
}

/// An instruction packet (host to servo).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InstructionPacket {
    pub id: u8,
    pub instruction: u8,
    pub params: Vec<u8>,
}

/// A status packet (servo to host).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusPacket {
    pub id: u8,
    /// The raw error byte: bit 7 = hardware alert, bits 0-6 = error number.
    pub error: u8,
    pub params: Vec<u8>,
}

impl StatusPacket {
    /// The hardware-alert bit.
    pub fn alert(&self) -> bool {
        self.error & status_error::ALERT != 0
    }

    /// The instruction error number (0 = none).
    pub fn error_number(&self) -> u8 {
        self.error & !status_error::ALERT
    }
}

/// One step of decoding a byte stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeStep {
    /// Not enough bytes yet for a whole packet.
    NeedMore,
    /// `n` (>= 1) leading bytes are not the start of a packet: drop them.
    Skip(usize),
    /// A packet, and how many bytes it used.
    Packet { packet: RawPacket, consumed: usize },
    /// A packet-shaped run of `consumed` bytes that failed (CRC, length): drop it.
    Corrupt { error: PacketError, consumed: usize },
}

/// Decodes the first packet of `buf` (a receive buffer that may hold noise, parts of packets
/// or several packets).
pub fn decode_packet(buf: &[u8]) -> DecodeStep {
    if buf.is_empty() {
        return DecodeStep::NeedMore;
    }
    // Find the first possible header start, allowing a partial header at the end.
    let start = (0..buf.len()).find(|&i| {
        let n = (buf.len() - i).min(4);
        buf[i..i + n] == HEADER[..n]
    });
    match start {
        None => return DecodeStep::Skip(buf.len()),
        Some(s) if s > 0 => return DecodeStep::Skip(s),
        Some(_) => {}
    }
    if buf.len() < 7 {
        return DecodeStep::NeedMore;
    }
    let length = usize::from(u16::from_le_bytes([buf[5], buf[6]]));
    if !(3..=MAX_BODY_LEN).contains(&length) {
        // Drop the header only, so a real packet right behind it is still found.
        return DecodeStep::Corrupt {
            error: PacketError::Length { length },
            consumed: 4,
        };
    }
    let total = 7 + length;
    if buf.len() < total {
        return DecodeStep::NeedMore;
    }
    let received = u16::from_le_bytes([buf[total - 2], buf[total - 1]]);
    let computed = crc16(&buf[..total - 2]);
    if received != computed {
        return DecodeStep::Corrupt {
            error: PacketError::Crc { received, computed },
            consumed: total,
        };
    }
    let instruction = buf[7];
    let raw_body = &buf[8..total - 2];
    // Stuffing applies to the parameters only: a status packet's error byte is not stuffed.
    let body = if instruction == instruction::STATUS && !raw_body.is_empty() {
        let mut b = vec![raw_body[0]];
        b.extend(unstuff(&raw_body[1..]));
        b
    } else {
        unstuff(raw_body)
    };
    DecodeStep::Packet {
        packet: RawPacket {
            id: buf[4],
            instruction,
            body,
        },
        consumed: total,
    }
}

fn decode_whole(bytes: &[u8]) -> Result<RawPacket, PacketError> {
    match decode_packet(bytes) {
        DecodeStep::Packet { packet, .. } => Ok(packet),
        DecodeStep::Corrupt { error, .. } => Err(error),
        DecodeStep::Skip(_) => Err(PacketError::Header),
        DecodeStep::NeedMore => {
            let needed = if bytes.len() >= 7 {
                7 + usize::from(u16::from_le_bytes([bytes[5], bytes[6]]))
            } else {
                7
            };
            Err(PacketError::Truncated {
                needed,
                available: bytes.len(),
            })
        }
    }
}

/// Parses one complete instruction packet.
pub fn parse_instruction(bytes: &[u8]) -> Result<InstructionPacket, PacketError> {
    let raw = decode_whole(bytes)?;
    if raw.instruction == instruction::STATUS {
        return Err(PacketError::Instruction {
            found: raw.instruction,
            expected: instruction::PING,
        });
    }
    Ok(InstructionPacket {
        id: raw.id,
        instruction: raw.instruction,
        params: raw.body,
    })
}

/// Parses one complete status packet.
pub fn parse_status(bytes: &[u8]) -> Result<StatusPacket, PacketError> {
    let raw = decode_whole(bytes)?;
    status_from_raw(raw)
}

/// Reads a decoded packet as a status packet.
pub fn status_from_raw(raw: RawPacket) -> Result<StatusPacket, PacketError> {
    if raw.instruction != instruction::STATUS {
        return Err(PacketError::Instruction {
            found: raw.instruction,
            expected: instruction::STATUS,
        });
    }
    let Some((&error, params)) = raw.body.split_first() else {
        return Err(PacketError::Length { length: 3 });
    };
    Ok(StatusPacket {
        id: raw.id,
        error,
        params: params.to_vec(),
    })
}

/// READ parameters: `addr(2) len(2)`.
pub fn read_params(address: u16, length: u16) -> [u8; 4] {
    let a = address.to_le_bytes();
    let l = length.to_le_bytes();
    [a[0], a[1], l[0], l[1]]
}

/// WRITE parameters: `addr(2) data...`.
pub fn write_params(address: u16, data: &[u8]) -> Vec<u8> {
    let mut out = address.to_le_bytes().to_vec();
    out.extend_from_slice(data);
    out
}

/// SYNC_READ parameters: `addr(2) len(2) id...`.
pub fn sync_read_params(address: u16, length: u16, ids: &[u8]) -> Vec<u8> {
    let mut out = read_params(address, length).to_vec();
    out.extend_from_slice(ids);
    out
}

/// SYNC_WRITE parameters: `addr(2) len(2)` then `[id, data(len)]...`.
pub fn sync_write_params(
    address: u16,
    length: u16,
    entries: &[(u8, &[u8])],
) -> Result<Vec<u8>, PacketError> {
    let mut out = read_params(address, length).to_vec();
    for (id, data) in entries {
        if data.len() != usize::from(length) {
            return Err(PacketError::Parameters {
                instruction: instruction::SYNC_WRITE,
                reason: "an entry's data length differs from the declared length",
            });
        }
        out.push(*id);
        out.extend_from_slice(data);
    }
    Ok(out)
}

/// Parsed READ parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadRequest {
    pub address: u16,
    pub length: u16,
}

/// Parses READ parameters.
pub fn parse_read_params(params: &[u8]) -> Result<ReadRequest, PacketError> {
    if params.len() != 4 {
        return Err(PacketError::Parameters {
            instruction: instruction::READ,
            reason: "expected addr(2) len(2)",
        });
    }
    Ok(ReadRequest {
        address: u16::from_le_bytes([params[0], params[1]]),
        length: u16::from_le_bytes([params[2], params[3]]),
    })
}

/// Parsed WRITE parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WriteRequest {
    pub address: u16,
    pub data: Vec<u8>,
}

/// Parses WRITE parameters.
pub fn parse_write_params(params: &[u8]) -> Result<WriteRequest, PacketError> {
    if params.len() < 3 {
        return Err(PacketError::Parameters {
            instruction: instruction::WRITE,
            reason: "expected addr(2) and at least one data byte",
        });
    }
    Ok(WriteRequest {
        address: u16::from_le_bytes([params[0], params[1]]),
        data: params[2..].to_vec(),
    })
}

/// Parsed SYNC_READ parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SyncReadRequest {
    pub address: u16,
    pub length: u16,
    pub ids: Vec<u8>,
}

/// Parses SYNC_READ parameters.
pub fn parse_sync_read_params(params: &[u8]) -> Result<SyncReadRequest, PacketError> {
    if params.len() < 5 {
        return Err(PacketError::Parameters {
            instruction: instruction::SYNC_READ,
            reason: "expected addr(2) len(2) and at least one id",
        });
    }
    let r = parse_read_params(&params[..4]).map_err(|_| PacketError::Parameters {
        instruction: instruction::SYNC_READ,
        reason: "bad addr/len",
    })?;
    Ok(SyncReadRequest {
        address: r.address,
        length: r.length,
        ids: params[4..].to_vec(),
    })
}

/// Parsed SYNC_WRITE parameters.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SyncWriteRequest {
    pub address: u16,
    pub length: u16,
    pub entries: Vec<(u8, Vec<u8>)>,
}

/// Parses SYNC_WRITE parameters.
pub fn parse_sync_write_params(params: &[u8]) -> Result<SyncWriteRequest, PacketError> {
    let bad = |reason| PacketError::Parameters {
        instruction: instruction::SYNC_WRITE,
        reason,
    };
    if params.len() < 4 {
        return Err(bad("expected addr(2) len(2)"));
    }
    let address = u16::from_le_bytes([params[0], params[1]]);
    let length = u16::from_le_bytes([params[2], params[3]]);
    let stride = 1 + usize::from(length);
    let rest = &params[4..];
    if length == 0 || rest.is_empty() || !rest.len().is_multiple_of(stride) {
        return Err(bad("entries are not whole [id, data(len)] records"));
    }
    let entries = rest
        .chunks_exact(stride)
        .map(|c| (c[0], c[1..].to_vec()))
        .collect();
    Ok(SyncWriteRequest {
        address,
        length,
        entries,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0xFEE8);
        assert_eq!(crc16(&[]), 0);
    }

    #[test]
    fn crc_matches_the_dynamixel2_crate() {
        let data: Vec<u8> = (0u8..=255).collect();
        assert_eq!(
            crc16(&data),
            dynamixel2::checksum::calculate_checksum(0, &data)
        );
    }

    #[test]
    fn ping_id1_bytes() {
        assert_eq!(
            encode_instruction(1, instruction::PING, &[]).unwrap(),
            hex("FF FF FD 00 01 03 00 01 19 4E")
        );
    }

    // Packets from the protocol 2.0 manual's examples.
    #[test]
    fn manual_read_present_position_bytes() {
        let p = encode_instruction(1, instruction::READ, &read_params(132, 4)).unwrap();
        assert_eq!(p, hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"));
        let parsed = parse_instruction(&p).unwrap();
        assert_eq!(
            parse_read_params(&parsed.params).unwrap(),
            ReadRequest {
                address: 132,
                length: 4
            }
        );
    }

    #[test]
    fn manual_status_packets() {
        let ping_reply = hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D");
        let s = parse_status(&ping_reply).unwrap();
        assert_eq!(s.id, 1);
        assert_eq!(s.error, 0);
        assert_eq!(s.params, vec![0x06, 0x04, 0x26]);
        assert_eq!(
            encode_status(1, 0, &[0x06, 0x04, 0x26]).unwrap(),
            ping_reply
        );

        let read_reply = hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0");
        let s = parse_status(&read_reply).unwrap();
        assert_eq!(u32::from_le_bytes(s.params.try_into().unwrap()), 166);
    }

    #[test]
    fn manual_write_and_sync_packets() {
        let w = encode_instruction(
            1,
            instruction::WRITE,
            &write_params(116, &512u32.to_le_bytes()),
        )
        .unwrap();
        assert_eq!(w, hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"));

        let a = 150u32.to_le_bytes();
        let b = 170u32.to_le_bytes();
        let params = sync_write_params(116, 4, &[(1, &a), (2, &b)]).unwrap();
        let sw = encode_instruction(BROADCAST_ID, instruction::SYNC_WRITE, &params).unwrap();
        assert_eq!(
            sw,
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
        );
        let parsed = parse_sync_write_params(&parse_instruction(&sw).unwrap().params).unwrap();
        assert_eq!(parsed.entries, vec![(1, a.to_vec()), (2, b.to_vec())]);

        let sr = encode_instruction(
            BROADCAST_ID,
            instruction::SYNC_READ,
            &sync_read_params(132, 4, &[1, 2]),
        )
        .unwrap();
        assert_eq!(sr, hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"));
    }

    #[test]
    fn stuffing_inserts_and_removes_fd() {
        assert_eq!(stuff(&[0xFF, 0xFF, 0xFD]), vec![0xFF, 0xFF, 0xFD, 0xFD]);
        assert_eq!(stuff(&[0xFF, 0xFD, 0xFF]), vec![0xFF, 0xFD, 0xFF]);
        assert_eq!(
            stuff(&[1, 0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD]),
            vec![1, 0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD]
        );
        assert_eq!(
            unstuff(&[0xFF, 0xFF, 0xFD, 0xFD, 7]),
            vec![0xFF, 0xFF, 0xFD, 7]
        );
        // A stuffed packet's length field counts the stuffed bytes.
        let p = encode_instruction(1, instruction::WRITE, &[0x00, 0x00, 0xFF, 0xFF, 0xFD]).unwrap();
        assert_eq!(u16::from_le_bytes([p[5], p[6]]), 1 + 6 + 2);
        let back = parse_instruction(&p).unwrap();
        assert_eq!(back.params, vec![0x00, 0x00, 0xFF, 0xFF, 0xFD]);
    }

    #[test]
    fn decoder_skips_noise_and_reports_corruption() {
        let mut stream = vec![0x00, 0x12, 0xFF];
        let ping = encode_instruction(7, instruction::PING, &[]).unwrap();
        stream.extend(&ping);
        // The stray FF is not a header start: FF FF FF is not FF FF FD.
        assert_eq!(decode_packet(&stream), DecodeStep::Skip(3));
        assert_eq!(decode_packet(&[0x01, 0xFF, 0xFF]), DecodeStep::Skip(1));
        let rest = &stream[3..];
        match decode_packet(rest) {
            DecodeStep::Packet { packet, consumed } => {
                assert_eq!(packet.id, 7);
                assert_eq!(consumed, ping.len());
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(decode_packet(&ping[..6]), DecodeStep::NeedMore);
        // Never Skip(0): a stream loop would spin on it.
        assert_eq!(decode_packet(&[]), DecodeStep::NeedMore);
        let mut bad = ping.clone();
        *bad.last_mut().unwrap() ^= 0x01;
        assert!(matches!(
            decode_packet(&bad),
            DecodeStep::Corrupt {
                error: PacketError::Crc { .. },
                consumed: 10
            }
        ));
        assert!(matches!(parse_status(&bad), Err(PacketError::Crc { .. })));
        assert!(matches!(
            parse_status(&ping),
            Err(PacketError::Instruction { .. })
        ));
        let short_len = [0xFF, 0xFF, 0xFD, 0x00, 1, 0x01, 0x00, 0x55];
        assert!(matches!(
            decode_packet(&short_len),
            DecodeStep::Corrupt {
                error: PacketError::Length { length: 1 },
                consumed: 4
            }
        ));
    }

    #[test]
    fn sync_write_layout_checks_lengths() {
        assert!(sync_write_params(116, 4, &[(1, &[1, 2, 3])]).is_err());
        assert!(parse_sync_write_params(&[0x74, 0, 4, 0, 1, 2, 3]).is_err());
        let r = parse_sync_read_params(&sync_read_params(126, 10, &[3, 4, 5])).unwrap();
        assert_eq!(r.ids, vec![3, 4, 5]);
        assert_eq!(r.length, 10);
    }

    proptest! {
        #[test]
        fn stuff_roundtrip(data in proptest::collection::vec(prop_oneof![Just(0xFFu8), Just(0xFDu8), any::<u8>()], 0..64)) {
            let stuffed = stuff(&data);
            prop_assert_eq!(unstuff(&stuffed), data.clone());
            // After stuffing no FF FF FD is followed by anything but FD.
            for w in stuffed.windows(4) {
                if w[..3] == [0xFF, 0xFF, 0xFD] {
                    prop_assert_eq!(w[3], 0xFD);
                }
            }
        }

        #[test]
        fn instruction_roundtrip(id in 0u8..=0xFE, inst in 1u8..0x54, data in proptest::collection::vec(any::<u8>(), 0..40)) {
            let p = encode_instruction(id, inst, &data).unwrap();
            let back = parse_instruction(&p).unwrap();
            prop_assert_eq!(back, InstructionPacket { id, instruction: inst, params: data });
        }

        #[test]
        fn status_roundtrip(id in 0u8..0xFE, err in any::<u8>(), data in proptest::collection::vec(any::<u8>(), 0..40)) {
            let p = encode_status(id, err, &data).unwrap();
            let back = parse_status(&p).unwrap();
            prop_assert_eq!(back, StatusPacket { id, error: err, params: data });
        }
    }
}
