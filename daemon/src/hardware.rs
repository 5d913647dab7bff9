//! The driver group the config names, built from the robot's files: mock hardware (commands
//! echoed back as measured state), Dynamixel on a serial port, JointState over zenoh, or
//! MIT-mode CAN motors on SocketCAN / SLCAN — several buses become one group.

use std::sync::Arc;

use symoflow_drivers::can::{MitMotorGroup, SlcanTransport, SocketCanTransport};
use symoflow_drivers::dynamixel::DynamixelJointGroup;
use symoflow_drivers::mock::MockJointGroup;
use symoflow_drivers::multi::MultiGroup;
use symoflow_drivers::zenoh::{
    JointStateEncoding, Session, ZenohGroupConfig, ZenohJointConfig, ZenohJointGroup,
};
use symoflow_drivers::{Clock, DriverError, JointGroup, JointRange, LimitPolicy};

use symoflow_retarget::Retargeter;

use crate::config::{CanTransportKey, DaemonConfig, DriverSection, JointEncodingKey};
use crate::robot::RobotFiles;

/// A driver group could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum HardwareError {
    #[error("{0}")]
    Driver(#[from] DriverError),
    #[error("CAN transport for bus `{bus}` ({device}): {message}")]
    Transport {
        bus: String,
        device: String,
        message: String,
    },
    #[error("config key `driver.buses`: {0}")]
    Buses(String),
    #[error("{0}")]
    Access(String),
}

/// Opens (does not connect) the group the config names, joints in the driver file's order;
/// mock hardware starts in `retargeter`'s rest pose. A zenoh group's session opens here and
/// is added to `sessions` (whose access-control refusals the daemon reports).
pub fn open_group(
    config: &DaemonConfig,
    files: &RobotFiles,
    retargeter: &Retargeter,
    clock: Arc<dyn Clock>,
    sessions: &mut Vec<Session>,
) -> Result<Box<dyn JointGroup>, HardwareError> {
    let ranges = files.joint_ranges();
    let names = files.joint_names();
    let stop_action = config.driver.stop_action();
    match &config.driver {
        DriverSection::Mock { .. } => {
            // The mock starts in the retargeter's rest pose (qpos0 with the posture reference).
            let model = retargeter.model();
            let initial: Vec<f64> = names
                .iter()
                .map(|n| {
                    model
                        .joint_id(n)
                        .and_then(|id| retargeter.rest_qpos().get(model.joints()[id].qpos_adr))
                        .copied()
                        .unwrap_or(0.0)
                })
                .collect();
            let r: Vec<JointRange> = names
                .iter()
                .map(|n| {
                    let (lo, hi) = ranges
                        .get(n)
                        .copied()
                        .unwrap_or((-std::f64::consts::PI, std::f64::consts::PI));
                    JointRange {
                        min_rad: lo,
                        max_rad: hi,
                    }
                })
                .collect();
            let g = MockJointGroup::new(names, r, stop_action, initial)?.with_clock(clock);
            Ok(Box::new(g))
        }
        DriverSection::Dynamixel {
            port, baud_rate, ..
        } => {
            let mut cfg = files.driver.to_dynamixel_config(&ranges)?;
            cfg.stop_action = stop_action;
            cfg.limit_policy = LimitPolicy::Clamp;
            if let Some(b) = baud_rate {
                cfg.baud_rate = *b;
            }
            let path = match (port, &files.driver) {
                (Some(p), _) => config.resolve(p),
                (None, symoflow_drivers::robot_file::DriverFile::Dynamixel(f)) => f.port.clone(),
                (None, _) => {
                    return Err(HardwareError::Buses(
                        "the robot's driver.toml is not a Dynamixel bus".into(),
                    ));
                }
            };
            let g = DynamixelJointGroup::open(cfg, path)?.with_clock(clock);
            Ok(Box::new(g))
        }
        DriverSection::Zenoh {
            session,
            namespace,
            encoding,
            command_valid_ms,
            ..
        } => {
            let joints = names
                .iter()
                .map(|n| {
                    let mut j = ZenohJointConfig::new(n.clone());
                    if let Some((lo, hi)) = ranges.get(n) {
                        j.min_position_rad = *lo;
                        j.max_position_rad = *hi;
                    }
                    j
                })
                .collect();
            let session = config
                .zenoh_session(session)
                .map_err(|e| HardwareError::Access(e.to_string()))?;
            let mut cfg = ZenohGroupConfig::new(joints, session);
            cfg.namespace = namespace.clone();
            cfg.encoding = match encoding {
                JointEncodingKey::Cdr => JointStateEncoding::Cdr,
                JointEncodingKey::Compact => JointStateEncoding::Compact,
            };
            cfg.stop_action = stop_action;
            cfg.command_valid_ms = *command_valid_ms;
            let opened = cfg.session.open().map_err(DriverError::from)?;
            sessions.push(opened.clone());
            let g = ZenohJointGroup::new(cfg)?
                .with_session(opened)
                .with_clock(clock);
            Ok(Box::new(g))
        }
        DriverSection::Can {
            transport,
            buses,
            slcan_baud_rate,
            kp,
            kd,
            ..
        } => {
            let groups = files.driver.to_mit_group_configs(&ranges)?;
            for name in buses.keys() {
                if !groups.iter().any(|(b, _)| b == name) {
                    return Err(HardwareError::Buses(format!(
                        "bus `{name}` is not in the robot's driver.toml (buses: {})",
                        groups
                            .iter()
                            .map(|(b, _)| b.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )));
                }
            }
            let mut subs: Vec<(String, Box<dyn JointGroup>)> = Vec::new();
            for (bus, mut g) in groups {
                let device = buses.get(&bus).ok_or_else(|| {
                    HardwareError::Buses(format!(
                        "no device for bus `{bus}` of the robot's driver.toml"
                    ))
                })?;
                g.stop_action = stop_action;
                let terr = |e: symoflow_drivers::TransportError| HardwareError::Transport {
                    bus: bus.clone(),
                    device: device.clone(),
                    message: e.to_string(),
                };
                match transport {
                    CanTransportKey::Socketcan => {
                        let t = SocketCanTransport::open(device).map_err(terr)?;
                        subs.push((
                            bus.clone(),
                            Box::new(MitMotorGroup::new(g, t)?.with_clock(clock.clone())),
                        ));
                    }
                    CanTransportKey::Slcan => {
                        let mut t = SlcanTransport::open(device, *slcan_baud_rate).map_err(terr)?;
                        let bitrate = match &files.driver {
                            symoflow_drivers::robot_file::DriverFile::Can(f) => f.bitrate,
                            _ => 1_000_000,
                        };
                        t.start(bitrate).map_err(terr)?;
                        subs.push((
                            bus.clone(),
                            Box::new(MitMotorGroup::new(g, t)?.with_clock(clock.clone())),
                        ));
                    }
                }
            }
            let mut group = MultiGroup::new(subs, names)?;
            // The config's overrides, as a reload sets them later.
            group.set_gain_override(*kp, *kd)?;
            Ok(Box::new(group))
        }
    }
}
