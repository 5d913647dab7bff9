//! SLCAN (LAWICEL ASCII over a serial port): a pure line codec and a transport over serial2.
//!
//! Frames: `t<id:3 hex><len:1><data:2*len hex>\r` (11-bit), `T<id:8 hex><len><data>\r`
//! (29-bit); commands `O\r` open, `C\r` close, `S0`..`S8\r` bitrate (`S8` = 1 Mbit/s). The
//! adapter answers `\r` (ok; some send `z\r` / `Z\r` after a transmit) or BELL `\x07` (error).

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

use serial2::SerialPort;

use super::frame::{CanFrame, CanId};
use super::transport::CanTransport;
use crate::error::TransportError;

/// Open the channel.
pub const OPEN: &[u8] = b"O\r";
/// Close the channel.
pub const CLOSE: &[u8] = b"C\r";
/// The adapter's error answer.
pub const BELL: u8 = 0x07;

/// The `S<n>\r` command for a bitrate (10 k ... 1 M bit/s).
pub fn bitrate_command(bitrate: u32) -> Result<&'static [u8], TransportError> {
    Ok(match bitrate {
        10_000 => b"S0\r",
        20_000 => b"S1\r",
        50_000 => b"S2\r",
        100_000 => b"S3\r",
        125_000 => b"S4\r",
        250_000 => b"S5\r",
        500_000 => b"S6\r",
        800_000 => b"S7\r",
        1_000_000 => b"S8\r",
        _ => {
            return Err(TransportError::Unsupported {
                reason: "SLCAN bitrates are 10k, 20k, 50k, 100k, 125k, 250k, 500k, 800k, 1M",
            });
        }
    })
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// The SLCAN line for a frame, `\r` included.
pub fn encode_frame(frame: &CanFrame) -> Vec<u8> {
    let data = frame.data();
    let mut out = Vec::with_capacity(1 + 8 + 1 + 2 * data.len() + 1);
    let (kind, digits, id) = match frame.id() {
        CanId::Standard(id) => (b't', 3, u32::from(id)),
        CanId::Extended(id) => (b'T', 8, id),
    };
    out.push(kind);
    for k in (0..digits).rev() {
        out.push(HEX[((id >> (4 * k)) & 0xF) as usize]);
    }
    out.push(b'0' + data.len() as u8);
    for &b in data {
        out.push(HEX[usize::from(b >> 4)]);
        out.push(HEX[usize::from(b & 0xF)]);
    }
    out.push(b'\r');
    out
}

/// One thing the adapter said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SlcanEvent {
    /// A received data frame.
    Frame(CanFrame),
    /// `\r`, `z\r` or `Z\r`.
    Ack,
    /// BELL.
    Nack,
    /// Any other line (version, status, remote frames): passed on, not interpreted.
    Other(String),
}

fn hex_value(line: &str, s: &[u8]) -> Result<u32, TransportError> {
    let mut v: u32 = 0;
    for &c in s {
        let d = (c as char)
            .to_digit(16)
            .ok_or(TransportError::MalformedLine {
                line: line.to_string(),
                reason: "not a hex digit",
            })?;
        v = v << 4 | d;
    }
    Ok(v)
}

/// Decodes one line (without its `\r`).
pub fn decode_line(line: &[u8]) -> Result<SlcanEvent, TransportError> {
    let text = String::from_utf8_lossy(line).into_owned();
    let malformed = |reason| TransportError::MalformedLine {
        line: text.clone(),
        reason,
    };
    let (digits, extended) = match line.first() {
        None => return Ok(SlcanEvent::Ack),
        Some(b'z' | b'Z') if line.len() == 1 => return Ok(SlcanEvent::Ack),
        Some(b't') => (3, false),
        Some(b'T') => (8, true),
        Some(_) => return Ok(SlcanEvent::Other(text)),
    };
    if line.len() < 1 + digits + 1 {
        return Err(malformed("too short for id and length"));
    }
    let id = hex_value(&text, &line[1..1 + digits])?;
    let len = (line[1 + digits] as char)
        .to_digit(10)
        .filter(|&l| l <= 8)
        .ok_or_else(|| malformed("length digit is not 0..=8"))? as usize;
    let data_start = 2 + digits;
    let data_end = data_start + 2 * len;
    // An adapter with timestamps on appends 4 hex digits.
    if line.len() != data_end && line.len() != data_end + 4 {
        return Err(malformed("data length does not match the length digit"));
    }
    let mut data = [0u8; 8];
    for k in 0..len {
        data[k] = hex_value(&text, &line[data_start + 2 * k..data_start + 2 * k + 2])? as u8;
    }
    let can_id = if extended {
        CanId::extended(id)
    } else {
        CanId::standard(id)
    }
    .map_err(|_| malformed("id out of range"))?;
    let frame = CanFrame::new(can_id, &data[..len]).map_err(|_| malformed("bad length"))?;
    Ok(SlcanEvent::Frame(frame))
}

/// Longer than any SLCAN line (the longest, an extended frame with 8 data bytes and a
/// timestamp, is 30 bytes): a decoder holds at most this much of an unterminated line.
pub const MAX_LINE_BYTES: usize = 64;

/// Splits a byte stream from the adapter into events.
#[derive(Debug, Default)]
pub struct SlcanDecoder {
    buf: Vec<u8>,
}

impl SlcanDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend(bytes.iter().filter(|&&b| b != b'\n'));
    }

    /// The next complete event, if any.
    pub fn next_event(&mut self) -> Option<Result<SlcanEvent, TransportError>> {
        if self.buf.first() == Some(&BELL) {
            self.buf.remove(0);
            return Some(Ok(SlcanEvent::Nack));
        }
        let Some(end) = self.buf.iter().position(|&b| b == b'\r' || b == BELL) else {
            // Line noise without a terminator never grows the buffer past one line.
            if self.buf.len() > MAX_LINE_BYTES {
                let n = self.buf.len();
                self.buf.clear();
                return Some(Err(TransportError::MalformedLine {
                    line: format!("{n} bytes"),
                    reason: "longer than any SLCAN line, no CR: dropped",
                }));
            }
            return None;
        };
        if end > MAX_LINE_BYTES {
            self.buf.drain(..=end);
            return Some(Err(TransportError::MalformedLine {
                line: format!("{end} bytes"),
                reason: "longer than any SLCAN line: dropped",
            }));
        }
        if self.buf[end] == BELL {
            // A BELL after partial garbage: drop the garbage, report the BELL next.
            self.buf.drain(..end);
            return Some(Err(TransportError::MalformedLine {
                line: String::new(),
                reason: "garbage before BELL",
            }));
        }
        let line: Vec<u8> = self.buf.drain(..=end).take(end).collect();
        Some(decode_line(&line))
    }
}

/// Default wait for the adapter's answer to a command.
pub const DEFAULT_COMMAND_TIMEOUT_MS: u64 = 200;

/// An SLCAN adapter on a serial port.
#[derive(Debug)]
pub struct SlcanTransport {
    port: SerialPort,
    decoder: SlcanDecoder,
    pending: VecDeque<CanFrame>,
    malformed_lines: u64,
}

impl SlcanTransport {
    /// Opens the adapter's serial device (the baud rate matters only on real UARTs).
    pub fn open(path: impl AsRef<Path>, baud_rate: u32) -> Result<Self, TransportError> {
        let path = path.as_ref();
        let port = SerialPort::open(path, baud_rate).map_err(|source| TransportError::Open {
            interface: path.display().to_string(),
            source,
        })?;
        Ok(Self::from_port(port))
    }

    /// Uses an open port (e.g. one end of `SerialPort::pair()`).
    pub fn from_port(port: SerialPort) -> Self {
        Self {
            port,
            decoder: SlcanDecoder::new(),
            pending: VecDeque::new(),
            malformed_lines: 0,
        }
    }

    /// Lines from the adapter that were not valid SLCAN (skipped, counted).
    pub fn malformed_lines(&self) -> u64 {
        self.malformed_lines
    }

    /// Closes (ignoring a refusal: it may be closed already), sets the bitrate, opens.
    pub fn start(&mut self, bitrate: u32) -> Result<(), TransportError> {
        let timeout = Duration::from_millis(DEFAULT_COMMAND_TIMEOUT_MS);
        match self.command(CLOSE, timeout) {
            Ok(()) | Err(TransportError::AdapterRefused { .. }) => {}
            Err(e) => return Err(e),
        }
        self.command(bitrate_command(bitrate)?, timeout)?;
        self.command(OPEN, timeout)
    }

    /// Closes the channel.
    pub fn stop(&mut self) -> Result<(), TransportError> {
        self.command(CLOSE, Duration::from_millis(DEFAULT_COMMAND_TIMEOUT_MS))
    }

    /// Sends a command and waits for its `\r` / BELL; frames seen meanwhile are kept.
    pub fn command(&mut self, command: &[u8], timeout: Duration) -> Result<(), TransportError> {
        let name = String::from_utf8_lossy(command).trim_end().to_string();
        self.write(command, "SLCAN command")?;
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(event) = self.decoder.next_event() {
                match event {
                    Ok(SlcanEvent::Ack) => return Ok(()),
                    Ok(SlcanEvent::Nack) => {
                        return Err(TransportError::AdapterRefused { command: name });
                    }
                    Ok(SlcanEvent::Frame(f)) => self.pending.push_back(f),
                    Ok(SlcanEvent::Other(_)) => {}
                    Err(_) => self.malformed_lines += 1,
                }
            }
            if !self.fill(deadline)? {
                return Err(TransportError::AdapterTimeout {
                    command: name,
                    timeout_ms: timeout.as_millis() as u64,
                });
            }
        }
    }

    fn write(&mut self, bytes: &[u8], operation: &'static str) -> Result<(), TransportError> {
        self.port
            .write_all(bytes)
            .map_err(|source| TransportError::Io { operation, source })
    }

    /// Reads once before `deadline`; false when the deadline passed with nothing read.
    fn fill(&mut self, deadline: Instant) -> Result<bool, TransportError> {
        let Some(left) = deadline.checked_duration_since(Instant::now()) else {
            return Ok(false);
        };
        self.port
            .set_read_timeout(left.max(Duration::from_micros(100)))
            .map_err(|source| TransportError::Io {
                operation: "SLCAN read timeout",
                source,
            })?;
        let mut chunk = [0u8; 512];
        match self.port.read(&mut chunk) {
            Ok(0) => Err(TransportError::Io {
                operation: "SLCAN read",
                source: std::io::Error::from(std::io::ErrorKind::UnexpectedEof),
            }),
            Ok(n) => {
                self.decoder.push(&chunk[..n]);
                Ok(true)
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => Ok(false),
            Err(source) => Err(TransportError::Io {
                operation: "SLCAN read",
                source,
            }),
        }
    }
}

impl CanTransport for SlcanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.write(&encode_frame(frame), "SLCAN transmit")
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.pending.pop_front() {
                return Ok(Some(f));
            }
            while let Some(event) = self.decoder.next_event() {
                match event {
                    Ok(SlcanEvent::Frame(f)) => return Ok(Some(f)),
                    Ok(SlcanEvent::Nack) => {
                        return Err(TransportError::AdapterRefused {
                            command: "transmit".into(),
                        });
                    }
                    Ok(SlcanEvent::Ack | SlcanEvent::Other(_)) => {}
                    Err(_) => self.malformed_lines += 1,
                }
            }
            if !self.fill(deadline)? {
                return Ok(None);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn encodes_the_documented_lines() {
        let f = CanFrame::new(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        assert_eq!(encode_frame(&f), b"t1234DEADBEEF\r");
        let f = CanFrame::new(CanId::Extended(0x0300_007F), &[]).unwrap();
        assert_eq!(encode_frame(&f), b"T0300007F0\r");
        assert_eq!(bitrate_command(1_000_000).unwrap(), b"S8\r");
        assert!(bitrate_command(42).is_err());
    }

    #[test]
    fn a_stream_without_cr_never_grows_the_buffer_past_one_line_and_decoding_resumes() {
        let mut d = SlcanDecoder::new();
        let mut errors = 0;
        for _ in 0..1000 {
            d.push(&[b'A'; 50]);
            while let Some(e) = d.next_event() {
                assert!(e.is_err());
                errors += 1;
            }
            assert!(d.buf.len() <= MAX_LINE_BYTES + 50, "{}", d.buf.len());
        }
        assert!(errors > 0);
        // An over-long line ended by CR is dropped as one error; the next line decodes.
        d.push(b"\r");
        while d.next_event().is_some_and(|e| e.is_err()) {}
        d.push(&[b'B'; 100]);
        d.push(b"\rt0011AA\r");
        let e = d.next_event().unwrap().unwrap_err().to_string();
        assert!(e.contains("longer than any SLCAN line"), "{e}");
        match d.next_event().unwrap().unwrap() {
            SlcanEvent::Frame(f) => assert_eq!(f.data(), &[0xAA]),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn decodes_frames_acks_and_errors() {
        let mut d = SlcanDecoder::new();
        d.push(b"t0018112233445566778");
        assert!(d.next_event().is_none());
        d.push(b"8\r\r\x07z\rV1013\r");
        match d.next_event().unwrap().unwrap() {
            SlcanEvent::Frame(f) => {
                assert_eq!(f.id(), CanId::Standard(0x001));
                assert_eq!(f.data(), &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(d.next_event().unwrap().unwrap(), SlcanEvent::Ack);
        assert_eq!(d.next_event().unwrap().unwrap(), SlcanEvent::Nack);
        assert_eq!(d.next_event().unwrap().unwrap(), SlcanEvent::Ack);
        assert_eq!(
            d.next_event().unwrap().unwrap(),
            SlcanEvent::Other("V1013".into())
        );
        assert!(d.next_event().is_none());
    }

    #[test]
    fn malformed_lines_are_typed_errors() {
        assert!(matches!(
            decode_line(b"t12G0"),
            Err(TransportError::MalformedLine { .. })
        ));
        assert!(decode_line(b"t1239").is_err());
        assert!(decode_line(b"t1232AA").is_err());
        assert!(decode_line(b"t8000").is_err());
        // Timestamped frame: 4 extra hex digits are accepted.
        assert!(matches!(
            decode_line(b"t1231AA1234"),
            Ok(SlcanEvent::Frame(_))
        ));
    }

    fn any_frame() -> impl Strategy<Value = CanFrame> {
        (
            any::<bool>(),
            any::<u32>(),
            proptest::collection::vec(any::<u8>(), 0..=8),
        )
            .prop_map(|(ext, id, data)| {
                let id = if ext {
                    CanId::Extended(id & 0x1FFF_FFFF)
                } else {
                    CanId::Standard((id & 0x7FF) as u16)
                };
                CanFrame::new(id, &data).unwrap()
            })
    }

    proptest! {
        #[test]
        fn line_roundtrip(f in any_frame()) {
            let line = encode_frame(&f);
            prop_assert_eq!(line.last(), Some(&b'\r'));
            prop_assert_eq!(decode_line(&line[..line.len() - 1]).unwrap(), SlcanEvent::Frame(f));
        }

        /// Arbitrary bytes in arbitrary chunks (line noise, truncated lines): every event is a
        /// frame, a reply or a typed error, never a panic, and what the decoder holds after
        /// the events are drained is at most one line; a valid line after the noise decodes.
        #[test]
        fn arbitrary_bytes_give_typed_events_and_a_bounded_buffer(
            chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..120), 0..40),
            f in any_frame(),
        ) {
            let mut d = SlcanDecoder::new();
            for c in &chunks {
                d.push(c);
                while d.next_event().is_some() {}
                prop_assert!(d.buf.len() <= MAX_LINE_BYTES, "{} bytes held", d.buf.len());
            }
            // A CR ends whatever noise is pending; the next line is the frame.
            d.push(b"\r");
            while d.next_event().is_some() {}
            d.push(&encode_frame(&f));
            prop_assert_eq!(d.next_event().map(|e| e.ok()), Some(Some(SlcanEvent::Frame(f))));
        }
    }
}
