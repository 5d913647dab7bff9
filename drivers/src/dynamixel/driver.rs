//! The Dynamixel X-series joint group over the `dynamixel2` crate's `Bus` on a serial port.
//!
//! Start-up: ping every id (model number must match the config), Hardware_Error_Status must
//! be 0, torque off, Operating_Mode = position, Bus_Watchdog cleared. Enable: read the present
//! position, write goal = present, torque on, arm the Bus_Watchdog (so the servos stop by
//! themselves if the daemon dies), then ramp to the first target. Each cycle: one sync write
//! of goals (optionally with profile acceleration / velocity) and one sync read of present
//! current, velocity and position. Any bus fault puts the group into its stop action (torque
//! off by default) and returns a typed error; nothing in here panics on bus data.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use dynamixel2::instructions::SyncWriteData;
use dynamixel2::serial2::SerialPort;
use dynamixel2::{Bus, InvalidMessage, ReadError, TransferError, WriteError};
use serde::{Deserialize, Serialize};

use super::control_table::x_series;
use super::units::DynamixelJointConfig;
use crate::error::{DriverError, GroupState};
use crate::joint::{
    JointRange, JointState, JointTargets, LimitPolicy, SoftStart, StopAction, apply_limits,
};
use crate::lifecycle::{GroupBus, Lifecycle};

/// Default baud rate of an OP3-class bus.
pub const DEFAULT_BAUD_RATE: u32 = 1_000_000;
/// Default Bus_Watchdog: 100 ms (5 units) without a packet and the servos stop.
pub const DEFAULT_WATCHDOG_MS: u32 = 100;
/// Read and write buffer of the bus: room for 20+ servos with profiles and byte stuffing.
const BUS_BUFFER_BYTES: usize = 2048;

fn default_baud_rate() -> u32 {
    DEFAULT_BAUD_RATE
}
fn default_watchdog_ms() -> u32 {
    DEFAULT_WATCHDOG_MS
}
fn default_read_retries() -> u8 {
    DEFAULT_READ_RETRIES
}

/// Default retries of an exchange that timed out or failed its CRC before it is a fault: one
/// lost reply on a noisy bus (or a descheduled peer) should not drop the robot.
pub const DEFAULT_READ_RETRIES: u8 = 1;

/// A Dynamixel joint group: one serial bus, its servos and its safety behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamixelConfig {
    /// Serial baud rate (used when the driver opens the port by path).
    #[serde(default = "default_baud_rate")]
    pub baud_rate: u32,
    /// The servos, in joint order.
    pub joints: Vec<DynamixelJointConfig>,
    /// Bus_Watchdog period, ms: a multiple of 20 in 20..=2540, or 0 to leave it off.
    #[serde(default = "default_watchdog_ms")]
    pub watchdog_ms: u32,
    /// Profile_Velocity sent with every goal, rad/s (none = the servo's own setting).
    #[serde(default)]
    pub profile_velocity_rad_s: Option<f64>,
    /// Profile_Acceleration sent with every goal, rad/s^2.
    #[serde(default)]
    pub profile_acceleration_rad_s2: Option<f64>,
    /// What stop, a fault and dropping the driver do.
    #[serde(default)]
    pub stop_action: StopAction,
    /// What happens to goals outside a joint's range.
    #[serde(default)]
    pub limit_policy: LimitPolicy,
    /// Extra tries of a read or checked write that got no reply or a bad CRC (0..=5).
    #[serde(default = "default_read_retries")]
    pub read_retries: u8,
}

impl DynamixelConfig {
    /// A config with the defaults for these joints.
    pub fn new(joints: Vec<DynamixelJointConfig>) -> Self {
        Self {
            baud_rate: DEFAULT_BAUD_RATE,
            joints,
            watchdog_ms: DEFAULT_WATCHDOG_MS,
            profile_velocity_rad_s: None,
            profile_acceleration_rad_s2: None,
            stop_action: StopAction::DisableTorque,
            limit_policy: LimitPolicy::Clamp,
            read_retries: DEFAULT_READ_RETRIES,
        }
    }

    /// Static validation: every key that is wrong is named.
    pub fn validate(&self) -> Result<(), DriverError> {
        let err = |key: &str, message: String| DriverError::Config {
            key: key.into(),
            message,
        };
        if self.joints.is_empty() {
            return Err(err("joints", "at least one joint is needed".into()));
        }
        for (i, j) in self.joints.iter().enumerate() {
            j.validate(i)?;
            for (k, other) in self.joints.iter().enumerate().take(i) {
                if other.id == j.id {
                    return Err(err(
                        &format!("joints[{i}].id"),
                        format!("id {} is already used by joints[{k}]", j.id),
                    ));
                }
                if other.name == j.name {
                    return Err(err(
                        &format!("joints[{i}].name"),
                        format!("`{}` is already used by joints[{k}]", j.name),
                    ));
                }
            }
        }
        if self.read_retries > 5 {
            return Err(err(
                "read_retries",
                format!("must be in 0..=5, got {}", self.read_retries),
            ));
        }
        if self.baud_rate == 0 {
            return Err(err("baud_rate", "must be > 0".into()));
        }
        let w = self.watchdog_ms;
        let unit = x_series::WATCHDOG_UNIT_MS;
        if w != 0 && (!w.is_multiple_of(unit) || w / unit > x_series::WATCHDOG_MAX_UNITS) {
            return Err(err(
                "watchdog_ms",
                format!("must be 0 or a multiple of {unit} in {unit}..=2540, got {w}"),
            ));
        }
        for (key, v) in [
            ("profile_velocity_rad_s", self.profile_velocity_rad_s),
            (
                "profile_acceleration_rad_s2",
                self.profile_acceleration_rad_s2,
            ),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(err(key, format!("must be finite and > 0, got {v}")));
            }
        }
        Ok(())
    }

    fn watchdog_units(&self) -> u8 {
        // validate() bounds this to 0..=127.
        u8::try_from(self.watchdog_ms / x_series::WATCHDOG_UNIT_MS).unwrap_or(0)
    }
}

type DxlBus = Bus<Vec<u8>, Vec<u8>>;

#[derive(Debug)]
enum PortSource {
    Path(PathBuf),
    Port(Option<SerialPort>),
}

/// One servo's present block, decoded.
#[derive(Debug, Clone, Copy)]
struct Present {
    current: i16,
    velocity: i32,
    position: i32,
}

/// A Dynamixel X-series joint group (see the module doc for the sequence of every operation):
/// [`DynamixelBus`] under the shared [`Lifecycle`].
pub type DynamixelJointGroup = Lifecycle<DynamixelBus>;

impl DynamixelJointGroup {
    /// A group on an already open serial port (e.g. one end of `SerialPort::pair()`).
    pub fn new(config: DynamixelConfig, port: SerialPort) -> Result<Self, DriverError> {
        DynamixelBus::build(config, PortSource::Port(Some(port))).map(Lifecycle::from_bus)
    }

    /// A group on the serial device at `path`, opened at `config.baud_rate` by `connect`.
    pub fn open(config: DynamixelConfig, path: impl Into<PathBuf>) -> Result<Self, DriverError> {
        DynamixelBus::build(config, PortSource::Path(path.into())).map(Lifecycle::from_bus)
    }

    /// The configuration.
    pub fn config(&self) -> &DynamixelConfig {
        &self.bus().config
    }

    /// How many goals were clamped to a joint range so far.
    pub fn clamp_count(&self) -> u64 {
        self.bus().clamp_count
    }
}

/// The bus half of a [`DynamixelJointGroup`]: one serial bus and its servos.
#[derive(Debug)]
pub struct DynamixelBus {
    config: DynamixelConfig,
    names: Vec<String>,
    ranges: Vec<JointRange>,
    ids: Vec<u8>,
    source: PortSource,
    bus: Option<DxlBus>,
    last_present: Option<Vec<i32>>,
    clamp_count: u64,
}

fn guarded<T>(operation: &'static str, f: impl FnOnce() -> T) -> Result<T, DriverError> {
    // dynamixel2 0.9.1 subtracted from the length field of a status packet without checking
    // it, so line noise could panic inside it; the patched copy (third_party/dynamixel2)
    // checks it and returns an error. Kept as the last line: any other panic inside the
    // crate still reaches the daemon as an error, never as an unwinding control thread.
    catch_unwind(AssertUnwindSafe(f)).map_err(|_| DriverError::ProtocolPanic { operation })
}

fn map_write(operation: &'static str, e: WriteError) -> DriverError {
    match e {
        WriteError::BufferTooSmall(b) => DriverError::Config {
            key: "joints".into(),
            message: format!(
                "a {operation} packet needs {} bytes, the bus buffer holds {}",
                b.required_size, b.total_size
            ),
        },
        WriteError::DiscardBuffer(source) | WriteError::Write(source) => {
            DriverError::Port { operation, source }
        }
    }
}

impl DynamixelBus {
    fn build(config: DynamixelConfig, source: PortSource) -> Result<Self, DriverError> {
        config.validate()?;
        Ok(Self {
            names: config.joints.iter().map(|j| j.name.clone()).collect(),
            ranges: config.joints.iter().map(|j| j.range()).collect(),
            ids: config.joints.iter().map(|j| j.id).collect(),
            config,
            source,
            bus: None,
            last_present: None,
            clamp_count: 0,
        })
    }

    fn bus(&mut self, operation: &'static str) -> Result<&mut DxlBus, DriverError> {
        // No port before `connect` opened it.
        self.bus.as_mut().ok_or(DriverError::NotEnabled {
            operation,
            state: GroupState::Disconnected,
        })
    }

    fn open_bus(&mut self) -> Result<(), DriverError> {
        if self.bus.is_some() {
            return Ok(());
        }
        let bus = match &mut self.source {
            PortSource::Path(path) => DxlBus::open_with_buffers(
                path.as_path(),
                self.config.baud_rate,
                vec![0; BUS_BUFFER_BYTES],
                vec![0; BUS_BUFFER_BYTES],
            )
            .map_err(|source| DriverError::Port {
                operation: "open",
                source,
            })?,
            PortSource::Port(port) => {
                let port = port.take().ok_or_else(|| DriverError::Port {
                    operation: "open",
                    source: std::io::Error::other("the serial port was lost by an earlier failure"),
                })?;
                DxlBus::with_buffers(port, vec![0; BUS_BUFFER_BYTES], vec![0; BUS_BUFFER_BYTES])
                    .map_err(|e| DriverError::Port {
                        operation: "open",
                        source: match e {
                            dynamixel2::InitializeError::GetConfiguration(e)
                            | dynamixel2::InitializeError::GetBaudRate(e) => e,
                        },
                    })?
            }
        };
        self.bus = Some(bus);
        Ok(())
    }

    /// Runs `f` again (up to `read_retries` times) when the bus lost or garbled a reply.
    fn with_retries<R>(
        &mut self,
        mut f: impl FnMut(&mut Self) -> Result<R, DriverError>,
    ) -> Result<R, DriverError> {
        let mut left = self.config.read_retries;
        loop {
            match f(self) {
                Err(
                    DriverError::ServoNotResponding { .. }
                    | DriverError::Checksum { .. }
                    | DriverError::MalformedReply { .. },
                ) if left > 0 => left -= 1,
                other => return other,
            }
        }
    }

    fn map_read(&self, index: usize, operation: &'static str, e: ReadError) -> DriverError {
        let joint = self.names[index].clone();
        let servo_id = self.ids[index];
        match e {
            ReadError::Io(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                DriverError::ServoNotResponding {
                    joint,
                    servo_id,
                    operation,
                }
            }
            ReadError::Io(source) => DriverError::Port { operation, source },
            ReadError::BufferFull(b) => DriverError::MalformedReply {
                joint,
                servo_id,
                operation,
                detail: format!("reply of {} bytes overflows the buffer", b.required_size),
            },
            ReadError::InvalidMessage(InvalidMessage::InvalidChecksum(c)) => {
                DriverError::Checksum {
                    joint,
                    servo_id,
                    received: c.message,
                    computed: c.computed,
                }
            }
            // Another servo's reply in this servo's slot: this one did not answer.
            ReadError::InvalidMessage(InvalidMessage::InvalidPacketId(_)) => {
                DriverError::ServoNotResponding {
                    joint,
                    servo_id,
                    operation,
                }
            }
            ReadError::InvalidMessage(m) => DriverError::MalformedReply {
                joint,
                servo_id,
                operation,
                detail: format!("{m:?}"),
            },
            ReadError::MotorError(m) => DriverError::ServoRefused {
                joint,
                servo_id,
                error_number: m.error_number(),
                operation,
            },
        }
    }

    fn map_transfer(&self, index: usize, operation: &'static str, e: TransferError) -> DriverError {
        match e {
            TransferError::WriteError(w) => map_write(operation, w),
            TransferError::ReadError(r) => self.map_read(index, operation, r),
        }
    }

    /// Reads Hardware_Error_Status of one servo and turns a non-zero value into an error.
    fn check_hardware(&mut self, index: usize, operation: &'static str) -> Result<(), DriverError> {
        self.with_retries(|s| s.check_hardware_once(index, operation))
    }

    fn check_hardware_once(
        &mut self,
        index: usize,
        operation: &'static str,
    ) -> Result<(), DriverError> {
        let id = self.ids[index];
        let bus = self.bus(operation)?;
        let r = guarded(operation, || {
            bus.read_u8(id, x_series::HARDWARE_ERROR_STATUS.address)
        })?;
        match r {
            Ok(resp) if resp.data == 0 && !resp.alert => Ok(()),
            Ok(resp) => Err(DriverError::HardwareError {
                joint: self.names[index].clone(),
                servo_id: id,
                status: resp.data,
                operation,
            }),
            Err(e) => Err(self.map_transfer(index, operation, e)),
        }
    }

    /// Writes one byte to one servo and waits for its status.
    fn write_u8_checked(
        &mut self,
        index: usize,
        address: u16,
        value: u8,
        operation: &'static str,
    ) -> Result<(), DriverError> {
        self.with_retries(|s| s.write_u8_checked_once(index, address, value, operation))
    }

    fn write_u8_checked_once(
        &mut self,
        index: usize,
        address: u16,
        value: u8,
        operation: &'static str,
    ) -> Result<(), DriverError> {
        let id = self.ids[index];
        let bus = self.bus(operation)?;
        match guarded(operation, || bus.write_u8(id, address, value))? {
            Ok(resp) if resp.alert => self.check_hardware(index, operation).and_then(|_| {
                // The alert bit was set but the status reads 0: still a hardware alert.
                Err(DriverError::HardwareError {
                    joint: self.names[index].clone(),
                    servo_id: id,
                    status: 0,
                    operation,
                })
            }),
            Ok(_) => Ok(()),
            Err(e) => Err(self.map_transfer(index, operation, e)),
        }
    }

    fn write_u8_each(
        &mut self,
        address: u16,
        value: u8,
        operation: &'static str,
    ) -> Result<(), DriverError> {
        for i in 0..self.ids.len() {
            self.write_u8_checked(i, address, value, operation)?;
        }
        Ok(())
    }

    /// Broadcast: reaches every servo that still listens, needs no reply.
    fn sync_write_u8_all(
        &mut self,
        address: u16,
        value: u8,
        operation: &'static str,
    ) -> Result<(), DriverError> {
        let data: Vec<SyncWriteData<u8>> = self
            .ids
            .iter()
            .map(|&motor_id| SyncWriteData {
                motor_id,
                data: value,
            })
            .collect();
        let bus = self.bus(operation)?;
        guarded(operation, || bus.sync_write_u8(address, &data))?
            .map_err(|e| map_write(operation, e))
    }

    fn sync_write_u32_all(
        &mut self,
        address: u16,
        values: &[u32],
        operation: &'static str,
    ) -> Result<(), DriverError> {
        let data: Vec<SyncWriteData<u32>> = self
            .ids
            .iter()
            .zip(values)
            .map(|(&motor_id, &data)| SyncWriteData { motor_id, data })
            .collect();
        let bus = self.bus(operation)?;
        guarded(operation, || bus.sync_write_u32(address, &data))?
            .map_err(|e| map_write(operation, e))
    }

    /// One sync write of goal ticks, with the profile registers when configured.
    fn sync_write_goal_ticks(&mut self, ticks: &[i32]) -> Result<(), DriverError> {
        const OP: &str = "sync write of goal positions";
        let profile = self.config.profile_velocity_rad_s.is_some()
            || self.config.profile_acceleration_rad_s2.is_some();
        if !profile {
            // The register is a two's-complement i32.
            let raw: Vec<u32> = ticks.iter().map(|&t| t as u32).collect();
            return self.sync_write_u32_all(x_series::GOAL_POSITION.address, &raw, OP);
        }
        let units = |v: Option<f64>, unit: f64| -> u32 {
            // 0 means "no limit" to the servo, so a configured limit is at least 1 unit.
            v.map_or(0, |v| {
                (v / unit).round().clamp(1.0, f64::from(i32::MAX)) as u32
            })
        };
        let acc = units(
            self.config.profile_acceleration_rad_s2,
            x_series::ACCELERATION_UNIT_RAD_S2,
        );
        let vel = units(
            self.config.profile_velocity_rad_s,
            x_series::VELOCITY_UNIT_RAD_S,
        );
        let data: Vec<SyncWriteData<[u8; 12]>> = self
            .ids
            .iter()
            .zip(ticks)
            .map(|(&motor_id, &t)| {
                let mut d = [0u8; 12];
                d[0..4].copy_from_slice(&acc.to_le_bytes());
                d[4..8].copy_from_slice(&vel.to_le_bytes());
                d[8..12].copy_from_slice(&t.to_le_bytes());
                SyncWriteData { motor_id, data: d }
            })
            .collect();
        let bus = self.bus(OP)?;
        guarded(OP, || {
            bus.sync_write(x_series::PROFILE_ACCELERATION.address, 12, &data)
        })?
        .map_err(|e| map_write(OP, e))
    }

    /// One sync read of the present block of every servo.
    fn sync_read_present(&mut self, operation: &'static str) -> Result<Vec<Present>, DriverError> {
        self.with_retries(|s| s.sync_read_present_once(operation))
    }

    fn sync_read_present_once(
        &mut self,
        operation: &'static str,
    ) -> Result<Vec<Present>, DriverError> {
        let ids = self.ids.clone();
        let block = x_series::PRESENT_BLOCK;
        let bus = self.bus(operation)?;
        let mut replies: Vec<Result<(bool, Vec<u8>), ReadError>> = Vec::with_capacity(ids.len());
        guarded(operation, || {
            bus.sync_read_cb(&ids, block.address, block.size, |r| {
                replies.push(r.map(|resp| (resp.alert, resp.data.to_vec())));
            })
        })?
        .map_err(|e| map_write(operation, e))?;
        let mut out = Vec::with_capacity(ids.len());
        let mut alert = None;
        for (i, reply) in replies.into_iter().enumerate() {
            let (a, data) = reply.map_err(|e| self.map_read(i, operation, e))?;
            if a && alert.is_none() {
                alert = Some(i);
            }
            if data.len() != usize::from(block.size) {
                return Err(DriverError::MalformedReply {
                    joint: self.names[i].clone(),
                    servo_id: ids[i],
                    operation,
                    detail: format!("{} bytes, expected {}", data.len(), block.size),
                });
            }
            out.push(Present {
                current: i16::from_le_bytes([data[0], data[1]]),
                velocity: i32::from_le_bytes([data[2], data[3], data[4], data[5]]),
                position: i32::from_le_bytes([data[6], data[7], data[8], data[9]]),
            });
        }
        if out.len() != ids.len() {
            // dynamixel2 reports one result per id; fewer means a reply went missing.
            let i = out.len();
            return Err(DriverError::ServoNotResponding {
                joint: self.names[i].clone(),
                servo_id: ids[i],
                operation,
            });
        }
        if let Some(i) = alert {
            self.check_hardware(i, operation)?;
            return Err(DriverError::HardwareError {
                joint: self.names[i].clone(),
                servo_id: ids[i],
                status: 0,
                operation,
            });
        }
        self.last_present = Some(out.iter().map(|p| p.position).collect());
        Ok(out)
    }

    fn goal_ticks(&self, positions_rad: &[f64]) -> Vec<i32> {
        self.config
            .joints
            .iter()
            .zip(positions_rad)
            .map(|(j, &rad)| j.rad_to_ticks(rad))
            .collect()
    }

    /// Checked, limited goals; the only path by which goals reach the bus.
    fn write_goals(&mut self, positions_rad: &[f64]) -> Result<(), DriverError> {
        let (limited, clamped) = apply_limits(
            &self.names,
            &self.ranges,
            self.config.limit_policy,
            positions_rad,
        )?;
        self.clamp_count += clamped as u64;
        let ticks = self.goal_ticks(&limited);
        self.sync_write_goal_ticks(&ticks)
    }

    /// Goals = the present position as ticks (no conversion round trip).
    fn write_goals_at_present(&mut self, operation: &'static str) -> Result<(), DriverError> {
        let present = self.sync_read_present(operation)?;
        // Stay inside the configured range even if the joint was pushed outside it.
        let ticks: Vec<i32> = present
            .iter()
            .zip(&self.config.joints)
            .map(|(p, j)| {
                let (lo, hi) = (
                    j.rad_to_ticks(j.min_position_rad),
                    j.rad_to_ticks(j.max_position_rad),
                );
                p.position.clamp(lo.min(hi), lo.max(hi))
            })
            .collect();
        self.sync_write_goal_ticks(&ticks)
    }

    /// Torque off, position mode, goal = present, torque on, watchdog armed.
    fn torque_on_at_present(
        &mut self,
        operation: &'static str,
        from: GroupState,
    ) -> Result<(), DriverError> {
        if matches!(from, GroupState::Damping | GroupState::Connected) {
            self.sync_write_u8_all(x_series::TORQUE_ENABLE.address, 0, operation)?;
            self.write_u8_each(
                x_series::OPERATING_MODE.address,
                x_series::operating_mode::POSITION,
                operation,
            )?;
        }
        self.write_goals_at_present(operation)?;
        self.write_u8_each(x_series::TORQUE_ENABLE.address, 1, operation)?;
        let units = self.config.watchdog_units();
        if units > 0 {
            // 0 first: a tripped watchdog (0xFF) only clears through 0.
            self.write_u8_each(x_series::BUS_WATCHDOG.address, 0, operation)?;
            self.write_u8_each(x_series::BUS_WATCHDOG.address, units, operation)?;
        }
        Ok(())
    }

    /// Damping with broadcasts only, for use when some servo may not answer.
    fn damp_broadcast(&mut self) -> Result<(), DriverError> {
        const OP: &str = "damp";
        self.sync_write_u8_all(x_series::TORQUE_ENABLE.address, 0, OP)?;
        self.sync_write_u8_all(
            x_series::OPERATING_MODE.address,
            x_series::operating_mode::VELOCITY,
            OP,
        )?;
        let zeros = vec![0u32; self.ids.len()];
        self.sync_write_u32_all(x_series::GOAL_VELOCITY.address, &zeros, OP)?;
        self.sync_write_u8_all(x_series::TORQUE_ENABLE.address, 1, OP)
    }
}

impl GroupBus for DynamixelBus {
    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn stop_action(&self) -> StopAction {
        self.config.stop_action
    }

    /// Opens the port (once; the same port after a fault) and runs the start-up checks.
    fn connect(&mut self) -> Result<(), DriverError> {
        const OP: &str = "start-up checks";
        self.open_bus()?;
        for i in 0..self.ids.len() {
            let id = self.ids[i];
            let ping = self.with_retries(|s| {
                let bus = s.bus(OP)?;
                guarded(OP, || bus.ping(id))?.map_err(|e| s.map_transfer(i, OP, e))
            })?;
            let expected = self.config.joints[i].model_number;
            if ping.data.model != expected {
                return Err(DriverError::WrongModel {
                    joint: self.names[i].clone(),
                    servo_id: id,
                    expected,
                    found: ping.data.model,
                });
            }
            self.check_hardware(i, OP)?;
        }
        self.write_u8_each(x_series::TORQUE_ENABLE.address, 0, OP)?;
        self.write_u8_each(
            x_series::OPERATING_MODE.address,
            x_series::operating_mode::POSITION,
            OP,
        )?;
        self.write_u8_each(x_series::BUS_WATCHDOG.address, 0, OP)?;
        Ok(())
    }

    /// A soft start whose waypoints are further apart than the watchdog would trip it; an
    /// out-of-range first target (policy `Reject`) is refused before torque comes on.
    fn check_enable(
        &self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        if self.config.watchdog_ms > 0
            && soft_start.duration_s > 0.0
            && 1000.0 / soft_start.rate_hz >= f64::from(self.config.watchdog_ms)
        {
            return Err(DriverError::Config {
                key: "soft_start.rate_hz".into(),
                message: format!(
                    "waypoints every {:.0} ms would trip the {} ms bus watchdog",
                    1000.0 / soft_start.rate_hz,
                    self.config.watchdog_ms
                ),
            });
        }
        apply_limits(
            &self.names,
            &self.ranges,
            self.config.limit_policy,
            &first_target.positions_rad,
        )
        .map(|_| ())
    }

    fn torque_on(&mut self, from: GroupState) -> Result<Vec<f64>, DriverError> {
        self.torque_on_at_present("enable", from)?;
        // The sync read of the present block above filled it.
        let ticks = self.last_present.as_deref().unwrap_or_default();
        Ok(self
            .config
            .joints
            .iter()
            .zip(ticks)
            .map(|(j, &t)| j.ticks_to_rad(t))
            .collect())
    }

    fn send(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        self.write_goals(&targets.positions_rad)
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        let present = self.sync_read_present("sync read of present state")?;
        let mut s = JointState {
            positions_rad: Vec::with_capacity(present.len()),
            velocities_rad_s: Vec::with_capacity(present.len()),
            efforts_nm: Vec::with_capacity(present.len()),
        };
        for (p, j) in present.iter().zip(&self.config.joints) {
            s.positions_rad.push(j.ticks_to_rad(p.position));
            s.velocities_rad_s.push(j.velocity_to_rad_s(p.velocity));
            s.efforts_nm.push(j.current_to_nm(p.current));
        }
        Ok(s)
    }

    fn hold(&mut self, from: GroupState) -> Result<(), DriverError> {
        if matches!(from, GroupState::Enabled | GroupState::Holding) {
            self.write_goals_at_present("hold")
        } else {
            self.torque_on_at_present("hold", from)
        }
    }

    fn damp(&mut self, _from: GroupState) -> Result<(), DriverError> {
        const OP: &str = "damp";
        self.sync_write_u8_all(x_series::TORQUE_ENABLE.address, 0, OP)?;
        self.write_u8_each(
            x_series::OPERATING_MODE.address,
            x_series::operating_mode::VELOCITY,
            OP,
        )?;
        let zeros = vec![0u32; self.ids.len()];
        self.sync_write_u32_all(x_series::GOAL_VELOCITY.address, &zeros, OP)?;
        self.write_u8_each(x_series::TORQUE_ENABLE.address, 1, OP)
    }

    /// A broadcast: reaches every servo that still listens. No port: nothing to turn off.
    fn disable(&mut self) -> Result<(), DriverError> {
        if self.bus.is_none() {
            return Ok(());
        }
        self.sync_write_u8_all(x_series::TORQUE_ENABLE.address, 0, "torque off")
    }

    /// Broadcasts only (no servo's reply is awaited): hold re-sends the last goals read,
    /// torque off when none was read.
    fn fault_stop(&mut self, action: StopAction) -> Result<(), DriverError> {
        if self.bus.is_none() {
            return Ok(());
        }
        const OFF: &str = "fault torque off";
        match action {
            StopAction::DisableTorque => {
                self.sync_write_u8_all(x_series::TORQUE_ENABLE.address, 0, OFF)
            }
            StopAction::Hold => match self.last_present.clone() {
                Some(ticks) => self.sync_write_goal_ticks(&ticks),
                None => self.sync_write_u8_all(x_series::TORQUE_ENABLE.address, 0, OFF),
            },
            StopAction::Damp => self.damp_broadcast(),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::joint::JointGroup;

    fn joints(n: u8) -> Vec<DynamixelJointConfig> {
        (1..=n)
            .map(|i| DynamixelJointConfig::new(format!("j{i}"), i))
            .collect()
    }

    #[test]
    fn config_validation_names_keys() {
        let mut c = DynamixelConfig::new(joints(3));
        assert!(c.validate().is_ok());
        c.watchdog_ms = 30;
        assert!(
            matches!(c.validate(), Err(DriverError::Config { key, .. }) if key == "watchdog_ms")
        );
        c.watchdog_ms = 2560;
        assert!(c.validate().is_err());
        c.watchdog_ms = 2540;
        assert!(c.validate().is_ok());
        c.joints[2].id = 1;
        assert!(
            matches!(c.validate(), Err(DriverError::Config { key, .. }) if key == "joints[2].id")
        );
        let mut c = DynamixelConfig::new(joints(2));
        c.profile_velocity_rad_s = Some(f64::NAN);
        assert!(c.validate().is_err());
        assert!(DynamixelConfig::new(vec![]).validate().is_err());
    }

    #[test]
    fn config_parses_from_toml() {
        let text = r#"
            watchdog_ms = 200
            stop_action = "hold"
            [[joints]]
            name = "head_pan"
            id = 19
            [[joints]]
            name = "head_tilt"
            id = 20
            reversed = true
        "#;
        let c: DynamixelConfig = toml::from_str(text).unwrap();
        assert_eq!(c.joints.len(), 2);
        assert_eq!(c.stop_action, StopAction::Hold);
        assert_eq!(c.watchdog_units(), 10);
        assert!(c.joints[1].reversed);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn a_group_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<DynamixelJointGroup>();
    }

    #[test]
    fn opening_a_missing_device_is_a_port_error() {
        let mut g =
            DynamixelJointGroup::open(DynamixelConfig::new(joints(1)), "/dev/symoflow-missing")
                .unwrap();
        assert!(matches!(
            g.connect(),
            Err(DriverError::Port {
                operation: "open",
                ..
            })
        ));
        assert_eq!(g.state(), GroupState::Faulted);
    }
}
