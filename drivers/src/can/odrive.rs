//! ODrive CANSimple codec: 11-bit id = `node << 5 | cmd`, little-endian payloads.
//!
//! Units are ODrive's own (turns, turns/s, N m), named in every field. Layouts: heartbeat
//! 0x001 (u32 axis error, u8 axis state, u8 procedure result, u8 trajectory-done flag),
//! e-stop 0x002 (no data), set axis state 0x007 (u32), encoder estimates 0x009 (f32 pos,
//! f32 vel), set input pos 0x00C (f32 pos, i16 vel_ff x 0.001, i16 torque_ff x 0.001), set
//! input vel 0x00D (f32 vel, f32 torque_ff).

use super::frame::{CanFrame, CanId};
use crate::error::CodecError;

/// Command ids.
pub mod cmd {
    pub const HEARTBEAT: u8 = 0x001;
    pub const ESTOP: u8 = 0x002;
    pub const SET_AXIS_STATE: u8 = 0x007;
    pub const ENCODER_ESTIMATES: u8 = 0x009;
    pub const SET_INPUT_POS: u8 = 0x00C;
    pub const SET_INPUT_VEL: u8 = 0x00D;
}

/// Axis states for `set_axis_state`.
pub mod axis_state {
    pub const IDLE: u32 = 1;
    pub const CLOSED_LOOP_CONTROL: u32 = 8;
}

/// Largest node id (6 bits).
pub const MAX_NODE_ID: u8 = 0x3F;
/// Scale of the i16 feed-forward fields of Set_Input_Pos.
pub const FEED_FORWARD_SCALE: f64 = 0.001;

/// The 11-bit id for `node` and `cmd`.
pub fn arbitration_id(node: u8, cmd: u8) -> Result<CanId, CodecError> {
    if node > MAX_NODE_ID {
        return Err(CodecError::OutOfField {
            field: "ODrive node id",
            value: u64::from(node),
            max: u64::from(MAX_NODE_ID),
        });
    }
    if cmd > 0x1F {
        return Err(CodecError::OutOfField {
            field: "ODrive command id",
            value: u64::from(cmd),
            max: 0x1F,
        });
    }
    Ok(CanId::Standard(u16::from(node) << 5 | u16::from(cmd)))
}

/// `(node, cmd)` of a standard id.
pub fn split_id(id: CanId) -> Result<(u8, u8), CodecError> {
    match id {
        CanId::Standard(raw) => Ok(((raw >> 5) as u8 & MAX_NODE_ID, (raw & 0x1F) as u8)),
        CanId::Extended(raw) => Err(CodecError::UnexpectedId {
            what: "ODrive CANSimple",
            id: raw,
        }),
    }
}

fn f32_field(field: &'static str, v: f64) -> Result<f32, CodecError> {
    let f = v as f32;
    if !v.is_finite() || !f.is_finite() {
        return Err(CodecError::NotFinite { field, value: v });
    }
    Ok(f)
}

fn i16_field(field: &'static str, v: f64) -> Result<i16, CodecError> {
    if !v.is_finite() {
        return Err(CodecError::NotFinite { field, value: v });
    }
    Ok((v / FEED_FORWARD_SCALE)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16)
}

fn expect(frame: &CanFrame, want: u8, len: usize, what: &'static str) -> Result<u8, CodecError> {
    let (node, c) = split_id(frame.id())?;
    if c != want {
        return Err(CodecError::UnexpectedId {
            what,
            id: frame.id().raw(),
        });
    }
    if frame.data().len() < len {
        return Err(CodecError::Length {
            what,
            expected: len,
            got: frame.data().len(),
        });
    }
    Ok(node)
}

fn f32_at(d: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

/// Set_Input_Vel.
pub fn set_input_vel(
    node: u8,
    velocity_turns_s: f64,
    torque_ff_nm: f64,
) -> Result<CanFrame, CodecError> {
    let v = f32_field("velocity_turns_s", velocity_turns_s)?;
    let t = f32_field("torque_ff_nm", torque_ff_nm)?;
    let mut d = [0u8; 8];
    d[0..4].copy_from_slice(&v.to_le_bytes());
    d[4..8].copy_from_slice(&t.to_le_bytes());
    Ok(CanFrame::new8(arbitration_id(node, cmd::SET_INPUT_VEL)?, d))
}

/// Decodes Set_Input_Vel: `(node, velocity turns/s, torque ff N m)`.
pub fn decode_set_input_vel(frame: &CanFrame) -> Result<(u8, f32, f32), CodecError> {
    let node = expect(frame, cmd::SET_INPUT_VEL, 8, "ODrive Set_Input_Vel")?;
    let d = frame.data();
    Ok((node, f32_at(d, 0), f32_at(d, 4)))
}

/// Set_Input_Pos (feed-forwards clamp to the i16 x 0.001 range, +-32.767).
pub fn set_input_pos(
    node: u8,
    position_turns: f64,
    velocity_ff_turns_s: f64,
    torque_ff_nm: f64,
) -> Result<CanFrame, CodecError> {
    let p = f32_field("position_turns", position_turns)?;
    let v = i16_field("velocity_ff_turns_s", velocity_ff_turns_s)?;
    let t = i16_field("torque_ff_nm", torque_ff_nm)?;
    let mut d = [0u8; 8];
    d[0..4].copy_from_slice(&p.to_le_bytes());
    d[4..6].copy_from_slice(&v.to_le_bytes());
    d[6..8].copy_from_slice(&t.to_le_bytes());
    Ok(CanFrame::new8(arbitration_id(node, cmd::SET_INPUT_POS)?, d))
}

/// Decodes Set_Input_Pos: `(node, position turns, velocity ff turns/s, torque ff N m)`.
pub fn decode_set_input_pos(frame: &CanFrame) -> Result<(u8, f32, f64, f64), CodecError> {
    let node = expect(frame, cmd::SET_INPUT_POS, 8, "ODrive Set_Input_Pos")?;
    let d = frame.data();
    let v = i16::from_le_bytes([d[4], d[5]]);
    let t = i16::from_le_bytes([d[6], d[7]]);
    Ok((
        node,
        f32_at(d, 0),
        f64::from(v) * FEED_FORWARD_SCALE,
        f64::from(t) * FEED_FORWARD_SCALE,
    ))
}

/// Set_Axis_State.
pub fn set_axis_state(node: u8, state: u32) -> Result<CanFrame, CodecError> {
    let mut d = [0u8; 8];
    d[0..4].copy_from_slice(&state.to_le_bytes());
    CanFrame::new(arbitration_id(node, cmd::SET_AXIS_STATE)?, &d[..4])
}

/// Estop (no data).
pub fn estop(node: u8) -> Result<CanFrame, CodecError> {
    CanFrame::new(arbitration_id(node, cmd::ESTOP)?, &[])
}

/// The cyclic heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    pub axis_error: u32,
    pub axis_state: u8,
    pub procedure_result: u8,
    pub trajectory_done: bool,
}

/// Encodes a heartbeat (what an ODrive sends).
pub fn encode_heartbeat(node: u8, hb: &Heartbeat) -> Result<CanFrame, CodecError> {
    let mut d = [0u8; 8];
    d[0..4].copy_from_slice(&hb.axis_error.to_le_bytes());
    d[4] = hb.axis_state;
    d[5] = hb.procedure_result;
    d[6] = u8::from(hb.trajectory_done);
    Ok(CanFrame::new8(arbitration_id(node, cmd::HEARTBEAT)?, d))
}

/// Decodes a heartbeat: `(node, heartbeat)`.
pub fn decode_heartbeat(frame: &CanFrame) -> Result<(u8, Heartbeat), CodecError> {
    let node = expect(frame, cmd::HEARTBEAT, 7, "ODrive heartbeat")?;
    let d = frame.data();
    Ok((
        node,
        Heartbeat {
            axis_error: u32::from_le_bytes([d[0], d[1], d[2], d[3]]),
            axis_state: d[4],
            procedure_result: d[5],
            trajectory_done: d[6] & 1 != 0,
        },
    ))
}

/// Encoder estimates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderEstimates {
    pub position_turns: f32,
    pub velocity_turns_s: f32,
}

/// Encodes encoder estimates (what an ODrive sends).
pub fn encode_encoder_estimates(node: u8, e: &EncoderEstimates) -> Result<CanFrame, CodecError> {
    let mut d = [0u8; 8];
    d[0..4].copy_from_slice(&e.position_turns.to_le_bytes());
    d[4..8].copy_from_slice(&e.velocity_turns_s.to_le_bytes());
    Ok(CanFrame::new8(
        arbitration_id(node, cmd::ENCODER_ESTIMATES)?,
        d,
    ))
}

/// Decodes encoder estimates: `(node, estimates)`.
pub fn decode_encoder_estimates(frame: &CanFrame) -> Result<(u8, EncoderEstimates), CodecError> {
    let node = expect(frame, cmd::ENCODER_ESTIMATES, 8, "ODrive encoder estimates")?;
    let d = frame.data();
    Ok((
        node,
        EncoderEstimates {
            position_turns: f32_at(d, 0),
            velocity_turns_s: f32_at(d, 4),
        },
    ))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn published_set_input_vel_vector() {
        let f = set_input_vel(1, -2.5, 0.25).unwrap();
        assert_eq!(f.id(), CanId::Standard(0x02D));
        assert_eq!(f.data(), &[0x00, 0x00, 0x20, 0xC0, 0x00, 0x00, 0x80, 0x3E]);
        assert_eq!(decode_set_input_vel(&f).unwrap(), (1, -2.5, 0.25));
    }

    #[test]
    fn ids_and_small_frames() {
        assert_eq!(
            arbitration_id(3, cmd::HEARTBEAT).unwrap(),
            CanId::Standard(0x061)
        );
        assert!(arbitration_id(0x40, 1).is_err());
        assert_eq!(split_id(CanId::Standard(0x02D)).unwrap(), (1, 0x0D));
        let e = estop(2).unwrap();
        assert_eq!((e.id(), e.data().len()), (CanId::Standard(0x042), 0));
        let s = set_axis_state(1, axis_state::CLOSED_LOOP_CONTROL).unwrap();
        assert_eq!(s.id(), CanId::Standard(0x027));
        assert_eq!(s.data(), &[8, 0, 0, 0]);
    }

    #[test]
    fn set_input_pos_layout_and_clamp() {
        let f = set_input_pos(1, 1.0, 0.5, -100.0).unwrap();
        assert_eq!(f.id(), CanId::Standard(0x02C));
        // 1.0f32 = 00 00 80 3F; 500 = F4 01; -100 N m clamps to i16::MIN = 00 80.
        assert_eq!(f.data(), &[0x00, 0x00, 0x80, 0x3F, 0xF4, 0x01, 0x00, 0x80]);
        assert!(matches!(
            set_input_pos(1, f64::NAN, 0.0, 0.0),
            Err(CodecError::NotFinite {
                field: "position_turns",
                ..
            })
        ));
        assert!(set_input_vel(1, 1e300, 0.0).is_err());
    }

    #[test]
    fn heartbeat_and_estimates() {
        let hb = Heartbeat {
            axis_error: 0x0000_0100,
            axis_state: 8,
            procedure_result: 0,
            trajectory_done: true,
        };
        let f = encode_heartbeat(4, &hb).unwrap();
        assert_eq!(f.data(), &[0x00, 0x01, 0x00, 0x00, 8, 0, 1, 0]);
        assert_eq!(decode_heartbeat(&f).unwrap(), (4, hb));
        let e = EncoderEstimates {
            position_turns: 0.5,
            velocity_turns_s: -1.0,
        };
        let f = encode_encoder_estimates(4, &e).unwrap();
        assert_eq!(f.data(), &[0, 0, 0, 0x3F, 0, 0, 0x80, 0xBF]);
        assert_eq!(decode_encoder_estimates(&f).unwrap(), (4, e));
        assert!(decode_heartbeat(&f).is_err());
    }

    proptest! {
        #[test]
        fn set_input_pos_roundtrip(node in 0u8..64, p in -1e4f64..1e4, v in -40.0f64..40.0, t in -40.0f64..40.0) {
            let (n, bp, bv, bt) = decode_set_input_pos(&set_input_pos(node, p, v, t).unwrap()).unwrap();
            prop_assert_eq!(n, node);
            prop_assert!((f64::from(bp) - p).abs() <= p.abs() * 1e-7 + 1e-9);
            prop_assert!((bv - v.clamp(-32.768, 32.767)).abs() <= FEED_FORWARD_SCALE);
            prop_assert!((bt - t.clamp(-32.768, 32.767)).abs() <= FEED_FORWARD_SCALE);
        }
    }
}
