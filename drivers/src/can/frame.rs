//! A classic CAN 2.0 data frame, independent of any transport crate, so codecs are pure and
//! the same frame goes out over SocketCAN or SLCAN.

use crate::error::CodecError;

/// Largest 11-bit identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// Largest 29-bit identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// A CAN identifier: 11-bit standard or 29-bit extended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CanId {
    Standard(u16),
    Extended(u32),
}

impl CanId {
    /// An 11-bit id; refuses values above 0x7FF.
    pub fn standard(id: u32) -> Result<Self, CodecError> {
        if id > MAX_STANDARD_ID {
            return Err(CodecError::OutOfField {
                field: "standard CAN id",
                value: u64::from(id),
                max: u64::from(MAX_STANDARD_ID),
            });
        }
        Ok(Self::Standard(id as u16))
    }

    /// A 29-bit id; refuses values above 0x1FFFFFFF.
    pub fn extended(id: u32) -> Result<Self, CodecError> {
        if id > MAX_EXTENDED_ID {
            return Err(CodecError::OutOfField {
                field: "extended CAN id",
                value: u64::from(id),
                max: u64::from(MAX_EXTENDED_ID),
            });
        }
        Ok(Self::Extended(id))
    }

    /// The raw identifier value.
    pub fn raw(&self) -> u32 {
        match *self {
            Self::Standard(id) => u32::from(id),
            Self::Extended(id) => id,
        }
    }

    /// Whether this is a 29-bit id.
    pub fn is_extended(&self) -> bool {
        matches!(self, Self::Extended(_))
    }
}

/// A data frame with 0..=8 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A frame; refuses more than 8 data bytes.
    pub fn new(id: CanId, data: &[u8]) -> Result<Self, CodecError> {
        if data.len() > 8 {
            return Err(CodecError::Length {
                what: "CAN frame",
                expected: 8,
                got: data.len(),
            });
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: d,
        })
    }

    /// A frame with exactly 8 bytes (the common motor-command case; cannot fail).
    pub fn new8(id: CanId, data: [u8; 8]) -> Self {
        Self { id, len: 8, data }
    }

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_range_checked() {
        assert!(CanId::standard(0x7FF).is_ok());
        assert!(CanId::standard(0x800).is_err());
        assert!(CanId::extended(0x1FFF_FFFF).is_ok());
        assert!(CanId::extended(0x2000_0000).is_err());
    }

    #[test]
    fn frames_hold_at_most_eight_bytes() {
        let id = CanId::Standard(1);
        assert!(CanFrame::new(id, &[0; 9]).is_err());
        let f = CanFrame::new(id, &[1, 2, 3]).map_err(|e| e.to_string());
        assert_eq!(f.map(|f| f.data().to_vec()), Ok(vec![1, 2, 3]));
    }
}
