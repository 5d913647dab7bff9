//! Per-joint Dynamixel configuration and the tick <-> SI conversions.
//!
//! `ticks = centre + zero_offset_ticks + sign * rad * ticks_per_turn / 2 pi`, with
//! `centre = ticks_per_turn / 2` (2048 for the X-series) and `sign = -1` for a reversed joint.

use std::f64::consts::{PI, TAU};

use serde::{Deserialize, Serialize};

use super::control_table::x_series;
use crate::error::DriverError;
use crate::joint::JointRange;

/// Default model: the XM430-W350 of the OP3-class humanoid.
pub const DEFAULT_MODEL_NUMBER: u16 = x_series::model_number::XM430_W350;
/// Default torque constant of an XM430-W350 (stall 4.1 N m at 2.3 A, 12 V): approximate.
pub const DEFAULT_TORQUE_CONSTANT_NM_PER_A: f64 = 1.78;

fn default_model_number() -> u16 {
    DEFAULT_MODEL_NUMBER
}
fn default_ticks_per_turn() -> u32 {
    x_series::TICKS_PER_TURN
}
fn default_min_rad() -> f64 {
    -PI
}
fn default_max_rad() -> f64 {
    PI
}
fn default_torque_constant() -> f64 {
    DEFAULT_TORQUE_CONSTANT_NM_PER_A
}
fn default_current_unit() -> f64 {
    x_series::CURRENT_UNIT_A
}

/// One servo of a Dynamixel joint group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamixelJointConfig {
    /// Joint name (as in the robot's MJCF).
    pub name: String,
    /// Servo id on the bus, 0..=252.
    pub id: u8,
    /// Expected Model_Number; the start-up check refuses any other.
    #[serde(default = "default_model_number")]
    pub model_number: u16,
    /// The servo turns the other way from the joint axis.
    #[serde(default)]
    pub reversed: bool,
    /// Ticks added to the centre so that joint 0 rad is the mechanical zero.
    #[serde(default)]
    pub zero_offset_ticks: i32,
    /// Encoder resolution.
    #[serde(default = "default_ticks_per_turn")]
    pub ticks_per_turn: u32,
    /// Lowest goal the driver ever sends, rad.
    #[serde(default = "default_min_rad")]
    pub min_position_rad: f64,
    /// Highest goal the driver ever sends, rad.
    #[serde(default = "default_max_rad")]
    pub max_position_rad: f64,
    /// Present_Current unit, A.
    #[serde(default = "default_current_unit")]
    pub current_unit_a: f64,
    /// Effort reported per ampere of present current, N m / A.
    #[serde(default = "default_torque_constant")]
    pub torque_constant_nm_per_a: f64,
}

impl DynamixelJointConfig {
    /// A joint with the X-series defaults and a range of +-pi.
    pub fn new(name: impl Into<String>, id: u8) -> Self {
        Self {
            name: name.into(),
            id,
            model_number: DEFAULT_MODEL_NUMBER,
            reversed: false,
            zero_offset_ticks: 0,
            ticks_per_turn: x_series::TICKS_PER_TURN,
            min_position_rad: -PI,
            max_position_rad: PI,
            current_unit_a: x_series::CURRENT_UNIT_A,
            torque_constant_nm_per_a: DEFAULT_TORQUE_CONSTANT_NM_PER_A,
        }
    }

    fn sign(&self) -> f64 {
        if self.reversed { -1.0 } else { 1.0 }
    }

    fn centre(&self) -> f64 {
        f64::from(self.ticks_per_turn / 2) + f64::from(self.zero_offset_ticks)
    }

    /// Goal ticks for a joint angle (rounded to the nearest tick).
    pub fn rad_to_ticks(&self, rad: f64) -> i32 {
        let ticks = self.centre() + self.sign() * rad * f64::from(self.ticks_per_turn) / TAU;
        // Saturating float->int cast; validated ranges keep it far from the bounds.
        ticks.round() as i32
    }

    /// Joint angle of a position in ticks.
    pub fn ticks_to_rad(&self, ticks: i32) -> f64 {
        self.sign() * (f64::from(ticks) - self.centre()) * TAU / f64::from(self.ticks_per_turn)
    }

    /// Joint velocity of a Present_Velocity value.
    pub fn velocity_to_rad_s(&self, units: i32) -> f64 {
        self.sign() * f64::from(units) * x_series::VELOCITY_UNIT_RAD_S
    }

    /// Joint effort of a Present_Current value.
    pub fn current_to_nm(&self, units: i16) -> f64 {
        self.sign() * f64::from(units) * self.current_unit_a * self.torque_constant_nm_per_a
    }

    /// The configured range.
    pub fn range(&self) -> JointRange {
        JointRange {
            min_rad: self.min_position_rad,
            max_rad: self.max_position_rad,
        }
    }

    /// Checks the values of one joint; `index` is its place in the group config.
    pub fn validate(&self, index: usize) -> Result<(), DriverError> {
        let key = |field: &str| format!("joints[{index}].{field}");
        if self.name.is_empty() {
            return Err(DriverError::Config {
                key: key("name"),
                message: "must not be empty".into(),
            });
        }
        if self.id > 252 {
            return Err(DriverError::Config {
                key: key("id"),
                message: format!("must be in 0..=252, got {}", self.id),
            });
        }
        if self.ticks_per_turn < 2 {
            return Err(DriverError::Config {
                key: key("ticks_per_turn"),
                message: "must be >= 2".into(),
            });
        }
        let (lo, hi) = (self.min_position_rad, self.max_position_rad);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(DriverError::Config {
                key: key("min_position_rad"),
                message: format!("need finite min < max, got [{lo}, {hi}]"),
            });
        }
        // Each end must map to a goal tick the servo's i32 register can hold.
        for (field, v) in [("min_position_rad", lo), ("max_position_rad", hi)] {
            let ticks = self.centre() + self.sign() * v * f64::from(self.ticks_per_turn) / TAU;
            if ticks.abs() > f64::from(i32::MAX) / 2.0 {
                return Err(DriverError::Config {
                    key: key(field),
                    message: format!("{v} rad does not fit the servo's position register"),
                });
            }
        }
        for (field, v) in [
            ("current_unit_a", self.current_unit_a),
            ("torque_constant_nm_per_a", self.torque_constant_nm_per_a),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(DriverError::Config {
                    key: key(field),
                    message: format!("must be finite and >= 0, got {v}"),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn centre_is_zero_and_a_quarter_turn_is_1024_ticks() {
        let j = DynamixelJointConfig::new("j", 1);
        assert_eq!(j.rad_to_ticks(0.0), 2048);
        assert_eq!(j.rad_to_ticks(PI / 2.0), 3072);
        assert_eq!(j.rad_to_ticks(-PI), 0);
        assert!((j.ticks_to_rad(4096) - PI).abs() < 1e-12);
    }

    #[test]
    fn direction_and_offset_apply() {
        let mut j = DynamixelJointConfig::new("j", 1);
        j.reversed = true;
        j.zero_offset_ticks = 100;
        assert_eq!(j.rad_to_ticks(0.0), 2148);
        assert_eq!(j.rad_to_ticks(PI / 2.0), 2148 - 1024);
        assert!((j.ticks_to_rad(2148 - 1024) - PI / 2.0).abs() < 1e-12);
        assert!(j.velocity_to_rad_s(10) < 0.0);
    }

    #[test]
    fn other_resolution() {
        let mut j = DynamixelJointConfig::new("j", 1);
        j.ticks_per_turn = 1_003_846;
        assert_eq!(j.rad_to_ticks(0.0), 501_923);
        assert!((j.ticks_to_rad(j.rad_to_ticks(1.0)) - 1.0).abs() < TAU / 1_003_846.0);
    }

    #[test]
    fn velocity_unit() {
        let j = DynamixelJointConfig::new("j", 1);
        // 1 unit = 0.229 rev/min.
        assert!((j.velocity_to_rad_s(100) - 22.9 * TAU / 60.0).abs() < 1e-9);
    }

    #[test]
    fn validation_names_the_key() {
        let mut j = DynamixelJointConfig::new("j", 1);
        j.min_position_rad = 1.0;
        j.max_position_rad = 0.0;
        match j.validate(3) {
            Err(DriverError::Config { key, .. }) => assert_eq!(key, "joints[3].min_position_rad"),
            other => panic!("{other:?}"),
        }
        let j = DynamixelJointConfig::new("j", 253);
        assert!(j.validate(0).is_err());
    }

    #[test]
    fn config_parses_with_defaults_and_refuses_unknown_keys() {
        let j: DynamixelJointConfig = toml::from_str("name = \"l_el\"\nid = 6").unwrap();
        assert_eq!(j, DynamixelJointConfig::new("l_el", 6));
        assert!(toml::from_str::<DynamixelJointConfig>("name = \"a\"\nid = 1\nspeed = 2").is_err());
    }

    proptest! {
        #[test]
        fn ticks_roundtrip_within_half_a_tick(rad in -3.0f64..3.0, offset in -500i32..500, rev in any::<bool>()) {
            let mut j = DynamixelJointConfig::new("j", 1);
            j.zero_offset_ticks = offset;
            j.reversed = rev;
            let back = j.ticks_to_rad(j.rad_to_ticks(rad));
            prop_assert!((back - rad).abs() <= 0.5 * TAU / 4096.0 + 1e-12);
        }
    }
}
