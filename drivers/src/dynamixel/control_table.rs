//! The X-series control table (XM430 / XL430 / XH430 / XM540, protocol 2.0) as constants:
//! address and size of each register, operating modes, model numbers and units.
//!
//! Addresses below 64 are EEPROM: the servo refuses writes there while torque is on.

/// A register: its address and size in bytes (multi-byte registers are little-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Register {
    pub address: u16,
    pub size: u16,
}

const fn reg(address: u16, size: u16) -> Register {
    Register { address, size }
}

/// X-series registers.
pub mod x_series {
    use super::{Register, reg};

    pub const MODEL_NUMBER: Register = reg(0, 2);
    pub const MODEL_INFORMATION: Register = reg(2, 4);
    pub const FIRMWARE_VERSION: Register = reg(6, 1);
    pub const ID: Register = reg(7, 1);
    pub const BAUD_RATE: Register = reg(8, 1);
    pub const RETURN_DELAY_TIME: Register = reg(9, 1);
    pub const DRIVE_MODE: Register = reg(10, 1);
    pub const OPERATING_MODE: Register = reg(11, 1);
    pub const HOMING_OFFSET: Register = reg(20, 4);
    pub const MOVING_THRESHOLD: Register = reg(24, 4);
    pub const TEMPERATURE_LIMIT: Register = reg(31, 1);
    pub const MAX_VOLTAGE_LIMIT: Register = reg(32, 2);
    pub const MIN_VOLTAGE_LIMIT: Register = reg(34, 2);
    pub const PWM_LIMIT: Register = reg(36, 2);
    pub const CURRENT_LIMIT: Register = reg(38, 2);
    pub const VELOCITY_LIMIT: Register = reg(44, 4);
    pub const MAX_POSITION_LIMIT: Register = reg(48, 4);
    pub const MIN_POSITION_LIMIT: Register = reg(52, 4);
    pub const SHUTDOWN: Register = reg(63, 1);
    /// First RAM address: below it, writes need torque off.
    pub const RAM_START: u16 = 64;
    pub const TORQUE_ENABLE: Register = reg(64, 1);
    pub const LED: Register = reg(65, 1);
    pub const STATUS_RETURN_LEVEL: Register = reg(68, 1);
    pub const REGISTERED_INSTRUCTION: Register = reg(69, 1);
    pub const HARDWARE_ERROR_STATUS: Register = reg(70, 1);
    pub const VELOCITY_I_GAIN: Register = reg(76, 2);
    pub const VELOCITY_P_GAIN: Register = reg(78, 2);
    pub const POSITION_D_GAIN: Register = reg(80, 2);
    pub const POSITION_I_GAIN: Register = reg(82, 2);
    pub const POSITION_P_GAIN: Register = reg(84, 2);
    /// Units of 20 ms; 0 disables; the servo writes 0xFF (-1) when it trips.
    pub const BUS_WATCHDOG: Register = reg(98, 1);
    pub const GOAL_PWM: Register = reg(100, 2);
    pub const GOAL_CURRENT: Register = reg(102, 2);
    pub const GOAL_VELOCITY: Register = reg(104, 4);
    pub const PROFILE_ACCELERATION: Register = reg(108, 4);
    pub const PROFILE_VELOCITY: Register = reg(112, 4);
    pub const GOAL_POSITION: Register = reg(116, 4);
    pub const REALTIME_TICK: Register = reg(120, 2);
    pub const MOVING: Register = reg(122, 1);
    pub const MOVING_STATUS: Register = reg(123, 1);
    pub const PRESENT_PWM: Register = reg(124, 2);
    pub const PRESENT_CURRENT: Register = reg(126, 2);
    pub const PRESENT_VELOCITY: Register = reg(128, 4);
    pub const PRESENT_POSITION: Register = reg(132, 4);
    pub const VELOCITY_TRAJECTORY: Register = reg(136, 4);
    pub const POSITION_TRAJECTORY: Register = reg(140, 4);
    pub const PRESENT_INPUT_VOLTAGE: Register = reg(144, 2);
    pub const PRESENT_TEMPERATURE: Register = reg(146, 1);
    /// One past the last register this crate uses; the emulator's table size.
    pub const TABLE_END: u16 = 147;

    /// Present current, velocity and position are contiguous: one sync read covers them.
    pub const PRESENT_BLOCK: Register = reg(126, 10);

    /// The Bus_Watchdog unit.
    pub const WATCHDOG_UNIT_MS: u32 = 20;
    /// Largest Bus_Watchdog value (127 units = 2.54 s).
    pub const WATCHDOG_MAX_UNITS: u32 = 127;

    /// Operating_Mode values.
    pub mod operating_mode {
        pub const CURRENT: u8 = 0;
        pub const VELOCITY: u8 = 1;
        pub const POSITION: u8 = 3;
        pub const EXTENDED_POSITION: u8 = 4;
        pub const CURRENT_BASED_POSITION: u8 = 5;
        pub const PWM: u8 = 16;
    }

    /// Model_Number values of common X-series servos (check the servo's manual page).
    pub mod model_number {
        pub const XL430_W250: u16 = 1060;
        pub const XM430_W210: u16 = 1030;
        pub const XM430_W350: u16 = 1020;
        pub const XH430_W350: u16 = 1010;
        pub const XM540_W270: u16 = 1120;
    }

    /// Hardware_Error_Status bits.
    pub mod hardware_error {
        pub const INPUT_VOLTAGE: u8 = 1 << 0;
        pub const OVERHEATING: u8 = 1 << 2;
        pub const MOTOR_ENCODER: u8 = 1 << 3;
        pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
        pub const OVERLOAD: u8 = 1 << 5;
    }

    /// The serial rates an X-series Baud_Rate register can select (values 0..=7), bit/s.
    pub const BAUD_RATES_BPS: [u32; 8] = [
        9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
    ];

    /// Encoder ticks per turn of the X-series (12-bit magnetic encoder).
    pub const TICKS_PER_TURN: u32 = 4096;
    /// Present/Goal_Velocity and Profile_Velocity unit: 0.229 rev/min.
    pub const VELOCITY_UNIT_RAD_S: f64 = 0.229 * std::f64::consts::TAU / 60.0;
    /// Profile_Acceleration unit: 214.577 rev/min^2.
    pub const ACCELERATION_UNIT_RAD_S2: f64 = 214.577 * std::f64::consts::TAU / 3600.0;
    /// Present_Current unit of the XM430 series: 2.69 mA.
    pub const CURRENT_UNIT_A: f64 = 0.00269;
}

#[cfg(test)]
mod tests {
    use super::x_series::*;

    #[test]
    fn present_block_covers_current_velocity_position() {
        assert_eq!(PRESENT_BLOCK.address, PRESENT_CURRENT.address);
        assert_eq!(
            PRESENT_CURRENT.address + PRESENT_CURRENT.size,
            PRESENT_VELOCITY.address
        );
        assert_eq!(
            PRESENT_VELOCITY.address + PRESENT_VELOCITY.size,
            PRESENT_POSITION.address
        );
        assert_eq!(
            PRESENT_BLOCK.address + PRESENT_BLOCK.size,
            PRESENT_POSITION.address + PRESENT_POSITION.size
        );
        // The profile registers sit right before the goal, so one write carries all three.
        assert_eq!(PROFILE_ACCELERATION.address + 4, PROFILE_VELOCITY.address);
        assert_eq!(PROFILE_VELOCITY.address + 4, GOAL_POSITION.address);
    }

    #[test]
    fn reference_addresses() {
        assert_eq!(OPERATING_MODE.address, 11);
        assert_eq!(TORQUE_ENABLE.address, 64);
        assert_eq!(HARDWARE_ERROR_STATUS.address, 70);
        assert_eq!(BUS_WATCHDOG.address, 98);
        assert_eq!(GOAL_POSITION.address, 116);
        assert_eq!(PRESENT_POSITION.address, 132);
        assert_eq!(PRESENT_TEMPERATURE.address, 146);
        const { assert!(PRESENT_TEMPERATURE.address < TABLE_END) };
    }
}
