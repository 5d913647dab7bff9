//! CyberGear private protocol (1 Mbit/s, 29-bit ids).
//!
//! Id = comm type (bits 28-24) | data 2 (bits 23-8) | motor id (bits 7-0). Type 1 motion:
//! data 2 = torque u16 over [-12, 12] N m, data = big-endian u16 angle [-4 pi, 4 pi] rad,
//! velocity [-30, 30] rad/s, kp [0, 500], kd [0, 5]. Type 2 feedback: data 2 = mode (2 bits),
//! fault bits (6), motor id (8); the id's low byte is the host id; data = big-endian u16
//! angle, velocity, torque, then temperature x 10. Types 3 enable, 4 stop (first data byte 1
//! also clears a fault), 6 set zero (first data byte 1); their data 2 is the host id.

use std::f64::consts::PI;

use super::frame::{CanFrame, CanId};
use super::mit::{float_to_uint, uint_to_float};
use crate::error::CodecError;

/// Communication types.
pub mod comm_type {
    pub const GET_ID: u8 = 0;
    pub const MOTION: u8 = 1;
    pub const FEEDBACK: u8 = 2;
    pub const ENABLE: u8 = 3;
    pub const STOP: u8 = 4;
    pub const SET_ZERO: u8 = 6;
}

pub const POSITION_MAX_RAD: f64 = 4.0 * PI;
pub const VELOCITY_MAX_RAD_S: f64 = 30.0;
pub const TORQUE_MAX_NM: f64 = 12.0;
pub const KP_MAX: f64 = 500.0;
pub const KD_MAX: f64 = 5.0;

/// The three fields of a 29-bit CyberGear id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CyberGearId {
    /// 5 bits.
    pub comm_type: u8,
    pub data2: u16,
    pub motor_id: u8,
}

impl CyberGearId {
    /// The raw 29-bit id.
    pub fn raw(&self) -> u32 {
        u32::from(self.comm_type & 0x1F) << 24
            | u32::from(self.data2) << 8
            | u32::from(self.motor_id)
    }

    /// Splits a raw id.
    pub fn from_raw(raw: u32) -> Self {
        Self {
            comm_type: ((raw >> 24) & 0x1F) as u8,
            data2: ((raw >> 8) & 0xFFFF) as u16,
            motor_id: (raw & 0xFF) as u8,
        }
    }

    fn frame(&self, data: [u8; 8]) -> CanFrame {
        // comm_type is masked to 5 bits, so the id is always <= 0x1FFFFFFF.
        CanFrame::new8(CanId::Extended(self.raw()), data)
    }
}

/// A motion (type 1) command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CyberGearMotion {
    pub position_rad: f64,
    pub velocity_rad_s: f64,
    pub kp: f64,
    pub kd: f64,
    pub torque_nm: f64,
}

/// A feedback (type 2) frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CyberGearFeedback {
    /// The host id the frame is addressed to (id bits 7-0).
    pub host_id: u8,
    /// The motor that sent it (id bits 15-8).
    pub motor_id: u8,
    /// Fault bits (id bits 21-16): under-voltage, over-current, over-temperature, encoder,
    /// stall, uncalibrated.
    pub fault_bits: u8,
    /// Mode (id bits 23-22): 0 reset, 1 calibration, 2 running.
    pub mode: u8,
    pub position_rad: f64,
    pub velocity_rad_s: f64,
    pub torque_nm: f64,
    pub temperature_c: f64,
}

fn be(u: u32) -> [u8; 2] {
    (u as u16).to_be_bytes()
}

fn extended_id(frame: &CanFrame, what: &'static str) -> Result<CyberGearId, CodecError> {
    match frame.id() {
        CanId::Extended(raw) => Ok(CyberGearId::from_raw(raw)),
        CanId::Standard(id) => Err(CodecError::UnexpectedId {
            what,
            id: u32::from(id),
        }),
    }
}

fn data8(frame: &CanFrame, what: &'static str) -> Result<[u8; 8], CodecError> {
    frame.data().try_into().map_err(|_| CodecError::Length {
        what,
        expected: 8,
        got: frame.data().len(),
    })
}

/// A type-1 motion frame.
pub fn motion_frame(motor_id: u8, m: &CyberGearMotion) -> Result<CanFrame, CodecError> {
    let tau = float_to_uint("torque_nm", m.torque_nm, -TORQUE_MAX_NM, TORQUE_MAX_NM, 16)?;
    let q = float_to_uint(
        "position_rad",
        m.position_rad,
        -POSITION_MAX_RAD,
        POSITION_MAX_RAD,
        16,
    )?;
    let v = float_to_uint(
        "velocity_rad_s",
        m.velocity_rad_s,
        -VELOCITY_MAX_RAD_S,
        VELOCITY_MAX_RAD_S,
        16,
    )?;
    let kp = float_to_uint("kp", m.kp, 0.0, KP_MAX, 16)?;
    let kd = float_to_uint("kd", m.kd, 0.0, KD_MAX, 16)?;
    let mut data = [0u8; 8];
    data[0..2].copy_from_slice(&be(q));
    data[2..4].copy_from_slice(&be(v));
    data[4..6].copy_from_slice(&be(kp));
    data[6..8].copy_from_slice(&be(kd));
    Ok(CyberGearId {
        comm_type: comm_type::MOTION,
        data2: tau as u16,
        motor_id,
    }
    .frame(data))
}

/// Decodes a type-1 motion frame: `(motor id, command)`.
pub fn decode_motion(frame: &CanFrame) -> Result<(u8, CyberGearMotion), CodecError> {
    let id = extended_id(frame, "CyberGear motion")?;
    if id.comm_type != comm_type::MOTION {
        return Err(CodecError::UnexpectedId {
            what: "CyberGear motion",
            id: id.raw(),
        });
    }
    let d = data8(frame, "CyberGear motion")?;
    let u = |i: usize| u32::from(u16::from_be_bytes([d[i], d[i + 1]]));
    Ok((
        id.motor_id,
        CyberGearMotion {
            position_rad: uint_to_float(u(0), -POSITION_MAX_RAD, POSITION_MAX_RAD, 16),
            velocity_rad_s: uint_to_float(u(2), -VELOCITY_MAX_RAD_S, VELOCITY_MAX_RAD_S, 16),
            kp: uint_to_float(u(4), 0.0, KP_MAX, 16),
            kd: uint_to_float(u(6), 0.0, KD_MAX, 16),
            torque_nm: uint_to_float(u32::from(id.data2), -TORQUE_MAX_NM, TORQUE_MAX_NM, 16),
        },
    ))
}

/// Type 3: enable.
pub fn enable_frame(motor_id: u8, host_id: u8) -> CanFrame {
    CyberGearId {
        comm_type: comm_type::ENABLE,
        data2: u16::from(host_id),
        motor_id,
    }
    .frame([0; 8])
}

/// Type 4: stop (optionally clearing a fault).
pub fn stop_frame(motor_id: u8, host_id: u8, clear_fault: bool) -> CanFrame {
    let mut data = [0u8; 8];
    data[0] = u8::from(clear_fault);
    CyberGearId {
        comm_type: comm_type::STOP,
        data2: u16::from(host_id),
        motor_id,
    }
    .frame(data)
}

/// Type 6: the present position becomes zero.
pub fn set_zero_frame(motor_id: u8, host_id: u8) -> CanFrame {
    let mut data = [0u8; 8];
    data[0] = 1;
    CyberGearId {
        comm_type: comm_type::SET_ZERO,
        data2: u16::from(host_id),
        motor_id,
    }
    .frame(data)
}

/// Encodes a type-2 feedback frame (what a motor or an emulator sends).
pub fn encode_feedback(fb: &CyberGearFeedback) -> Result<CanFrame, CodecError> {
    let q = float_to_uint(
        "position_rad",
        fb.position_rad,
        -POSITION_MAX_RAD,
        POSITION_MAX_RAD,
        16,
    )?;
    let v = float_to_uint(
        "velocity_rad_s",
        fb.velocity_rad_s,
        -VELOCITY_MAX_RAD_S,
        VELOCITY_MAX_RAD_S,
        16,
    )?;
    let t = float_to_uint("torque_nm", fb.torque_nm, -TORQUE_MAX_NM, TORQUE_MAX_NM, 16)?;
    if !fb.temperature_c.is_finite() {
        return Err(CodecError::NotFinite {
            field: "temperature_c",
            value: fb.temperature_c,
        });
    }
    let temp = (fb.temperature_c * 10.0).round().clamp(0.0, 65535.0) as u16;
    let mut data = [0u8; 8];
    data[0..2].copy_from_slice(&be(q));
    data[2..4].copy_from_slice(&be(v));
    data[4..6].copy_from_slice(&be(t));
    data[6..8].copy_from_slice(&temp.to_be_bytes());
    let data2 = u16::from(fb.mode & 0x3) << 14
        | u16::from(fb.fault_bits & 0x3F) << 8
        | u16::from(fb.motor_id);
    Ok(CyberGearId {
        comm_type: comm_type::FEEDBACK,
        data2,
        motor_id: fb.host_id,
    }
    .frame(data))
}

/// Decodes a type-2 feedback frame.
pub fn decode_feedback(frame: &CanFrame) -> Result<CyberGearFeedback, CodecError> {
    let id = extended_id(frame, "CyberGear feedback")?;
    if id.comm_type != comm_type::FEEDBACK {
        return Err(CodecError::UnexpectedId {
            what: "CyberGear feedback",
            id: id.raw(),
        });
    }
    let d = data8(frame, "CyberGear feedback")?;
    let u = |i: usize| u32::from(u16::from_be_bytes([d[i], d[i + 1]]));
    Ok(CyberGearFeedback {
        host_id: id.motor_id,
        motor_id: (id.data2 & 0xFF) as u8,
        fault_bits: ((id.data2 >> 8) & 0x3F) as u8,
        mode: ((id.data2 >> 14) & 0x3) as u8,
        position_rad: uint_to_float(u(0), -POSITION_MAX_RAD, POSITION_MAX_RAD, 16),
        velocity_rad_s: uint_to_float(u(2), -VELOCITY_MAX_RAD_S, VELOCITY_MAX_RAD_S, 16),
        torque_nm: uint_to_float(u(4), -TORQUE_MAX_NM, TORQUE_MAX_NM, 16),
        temperature_c: f64::from(u16::from_be_bytes([d[6], d[7]])) / 10.0,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn id_fields_pack_as_documented() {
        let id = CyberGearId {
            comm_type: 3,
            data2: 0x00FD,
            motor_id: 0x7F,
        };
        assert_eq!(id.raw(), 0x0300_FD7F);
        assert_eq!(CyberGearId::from_raw(0x0300_FD7F), id);
    }

    #[test]
    fn hand_computed_frames() {
        let f = enable_frame(0x7F, 0);
        assert_eq!(f.id(), CanId::Extended(0x0300_007F));
        assert_eq!(f.data(), &[0; 8]);
        let f = stop_frame(1, 0xFD, true);
        assert_eq!(f.id(), CanId::Extended(0x0400_FD01));
        assert_eq!(f.data()[0], 1);
        let f = set_zero_frame(5, 0);
        assert_eq!(f.id(), CanId::Extended(0x0600_0005));
        assert_eq!(f.data(), &[1, 0, 0, 0, 0, 0, 0, 0]);
        // Zero motion: every signed field mid-scale (0x7FFF), gains 0.
        let zero = CyberGearMotion {
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            kp: 0.0,
            kd: 0.0,
            torque_nm: 0.0,
        };
        let f = motion_frame(1, &zero).unwrap();
        assert_eq!(f.id(), CanId::Extended(0x017F_FF01));
        assert_eq!(f.data(), &[0x7F, 0xFF, 0x7F, 0xFF, 0, 0, 0, 0]);
        // Full-scale torque lands in the id.
        let f = motion_frame(
            1,
            &CyberGearMotion {
                torque_nm: 12.0,
                ..zero
            },
        )
        .unwrap();
        assert_eq!(f.id(), CanId::Extended(0x01FF_FF01));
    }

    #[test]
    fn feedback_layout() {
        // Motor 0x7F to host 0, mode 2 (running), no faults, temperature 31.5 C.
        let data = [0x80, 0x00, 0x7F, 0xFF, 0x7F, 0xFF, 0x01, 0x3B];
        let f = CanFrame::new8(CanId::Extended(0x0280_7F00), data);
        let fb = decode_feedback(&f).unwrap();
        assert_eq!(
            (fb.motor_id, fb.host_id, fb.mode, fb.fault_bits),
            (0x7F, 0, 2, 0)
        );
        assert!((fb.temperature_c - 31.5).abs() < 1e-12);
        assert!(fb.position_rad > 0.0 && fb.position_rad < 1e-3);
        assert!(decode_feedback(&enable_frame(1, 0)).is_err());
    }

    #[test]
    fn nan_is_refused() {
        let m = CyberGearMotion {
            position_rad: 0.0,
            velocity_rad_s: f64::NAN,
            kp: 0.0,
            kd: 0.0,
            torque_nm: 0.0,
        };
        assert!(matches!(
            motion_frame(1, &m),
            Err(CodecError::NotFinite {
                field: "velocity_rad_s",
                ..
            })
        ));
    }

    proptest! {
        #[test]
        fn motion_roundtrip(id in any::<u8>(), q in -20.0f64..20.0, v in -40.0f64..40.0,
            kp in 0.0f64..500.0, kd in 0.0f64..5.0, t in -15.0f64..15.0) {
            let m = CyberGearMotion { position_rad: q, velocity_rad_s: v, kp, kd, torque_nm: t };
            let (back_id, d) = decode_motion(&motion_frame(id, &m).unwrap()).unwrap();
            prop_assert_eq!(back_id, id);
            let step = |span: f64| span / 65535.0 + 1e-9;
            prop_assert!((d.position_rad - q.clamp(-POSITION_MAX_RAD, POSITION_MAX_RAD)).abs() <= step(2.0 * POSITION_MAX_RAD));
            prop_assert!((d.velocity_rad_s - v.clamp(-30.0, 30.0)).abs() <= step(60.0));
            prop_assert!((d.kp - kp).abs() <= step(KP_MAX));
            prop_assert!((d.kd - kd).abs() <= step(KD_MAX));
            prop_assert!((d.torque_nm - t.clamp(-12.0, 12.0)).abs() <= step(24.0));
        }

        #[test]
        fn feedback_roundtrip(host in any::<u8>(), motor in any::<u8>(), faults in 0u8..64, mode in 0u8..4,
            q in -12.0f64..12.0, v in -30.0f64..30.0, t in -12.0f64..12.0, temp in 0.0f64..100.0) {
            let fb = CyberGearFeedback { host_id: host, motor_id: motor, fault_bits: faults, mode,
                position_rad: q, velocity_rad_s: v, torque_nm: t, temperature_c: temp };
            let d = decode_feedback(&encode_feedback(&fb).unwrap()).unwrap();
            prop_assert_eq!((d.host_id, d.motor_id, d.fault_bits, d.mode), (host, motor, faults, mode));
            prop_assert!((d.position_rad - q).abs() <= 8.0 * PI / 65535.0 + 1e-9);
            prop_assert!((d.temperature_c - temp).abs() <= 0.05 + 1e-9);
        }
    }
}
