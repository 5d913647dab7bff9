//! SocketCAN transport over the `socketcan` crate (Linux `can0`, `vcan0`, ...).

use std::time::{Duration, Instant};

use socketcan::{CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, StandardId};

use super::frame::{CanFrame, CanId};
use super::transport::CanTransport;
use crate::error::TransportError;

/// A raw CAN socket bound to one interface.
#[derive(Debug)]
pub struct SocketCanTransport {
    socket: CanSocket,
    interface: String,
}

impl SocketCanTransport {
    /// Opens `interface`; a missing interface (ENODEV) or no CAN in the kernel
    /// (EAFNOSUPPORT) is `TransportError::Open`.
    pub fn open(interface: &str) -> Result<Self, TransportError> {
        let socket = CanSocket::open(interface).map_err(|source| TransportError::Open {
            interface: interface.to_string(),
            source,
        })?;
        Ok(Self {
            socket,
            interface: interface.to_string(),
        })
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.interface
    }
}

/// Our frame as a `socketcan` frame.
pub fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanFrame, TransportError> {
    let id: Id = match frame.id() {
        CanId::Standard(raw) => StandardId::new(raw).map(Id::Standard),
        CanId::Extended(raw) => ExtendedId::new(raw).map(Id::Extended),
    }
    .ok_or(TransportError::Unsupported {
        reason: "CAN id out of range",
    })?;
    socketcan::CanFrame::new(id, frame.data()).ok_or(TransportError::Unsupported {
        reason: "more than 8 data bytes",
    })
}

/// A `socketcan` data frame as ours (`None` for remote and error frames).
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Option<CanFrame> {
    match frame {
        socketcan::CanFrame::Data(d) => {
            let id = match d.id() {
                Id::Standard(s) => CanId::Standard(s.as_raw()),
                Id::Extended(e) => CanId::Extended(e.as_raw()),
            };
            CanFrame::new(id, d.data()).ok()
        }
        _ => None,
    }
}

impl CanTransport for SocketCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let f = to_socketcan(frame)?;
        self.socket
            .write_frame(&f)
            .map_err(|source| TransportError::Io {
                operation: "SocketCAN write",
                source,
            })
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let Some(left) = deadline.checked_duration_since(Instant::now()) else {
                return Ok(None);
            };
            match self.socket.read_frame_timeout(left) {
                Ok(f) => {
                    if let Some(frame) = from_socketcan(&f) {
                        return Ok(Some(frame));
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return Ok(None),
                Err(source) => {
                    return Err(TransportError::Io {
                        operation: "SocketCAN read",
                        source,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn missing_interface_is_a_typed_error() {
        match SocketCanTransport::open("symoflowcan9") {
            Err(TransportError::Open { interface, source }) => {
                assert_eq!(interface, "symoflowcan9");
                assert!(source.raw_os_error().is_some(), "{source}");
            }
            Ok(_) => panic!("an interface named symoflowcan9 should not exist"),
            Err(other) => panic!("{other:?}"),
        }
    }

    #[test]
    fn frames_convert_both_ways() {
        for f in [
            CanFrame::new(CanId::Standard(0x141), &[1, 2, 3]).unwrap(),
            CanFrame::new(CanId::Extended(0x0300_007F), &[0; 8]).unwrap(),
        ] {
            let s = to_socketcan(&f).unwrap();
            assert_eq!(from_socketcan(&s), Some(f));
        }
    }
}
