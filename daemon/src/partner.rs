//! The partner input the config names: a replay of a motion file, a zenoh skeleton stream,
//! OptiTrack Motive (NatNet) or Xsens MVN (MXTP), and the ingest (mapping, validation,
//! resampling, placement in the robot's frame) for it.

use std::collections::BTreeMap;
use std::sync::Arc;

use glam::Vec3;
use symoflow_drivers::Clock;
use symoflow_motion::bvh::UpAxis as MotionUpAxis;
use symoflow_motion::io::MotionReadOptions;
use symoflow_motion::skeleton::Joint;

use crate::config::{ConfigError, DaemonConfig, PartnerSourceKind};
use crate::input::PartnerSource;
use crate::input::ingest::{Ingest, IngestConfig, PartnerToRobot};
use crate::input::mxtp::MxtpSource;
use crate::input::natnet::NatNetSource;
use crate::input::replay::{ReplayOptions, ReplaySource};
use crate::input::zenoh::{ZenohPartnerConfig, ZenohPartnerSource};

/// The config's joint map as SMPL-22 joints; a key that is no SMPL-22 joint name is an error
/// naming it.
pub fn joint_map(config: &DaemonConfig) -> Result<BTreeMap<Joint, String>, ConfigError> {
    config
        .partner
        .joint_map
        .iter()
        .map(|(k, v)| {
            symoflow_motion::skeleton::joint_index(k)
                .and_then(|i| symoflow_motion::skeleton::JOINTS.get(i).copied())
                .map(|j| (j, v.clone()))
                .ok_or_else(|| ConfigError {
                    key: format!("partner.joint_map.{k}"),
                    value: format!("{k:?}"),
                    allowed: format!(
                        "keys are SMPL-22 joint names: {}",
                        symoflow_motion::skeleton::JOINT_NAMES.join(", ")
                    ),
                })
        })
        .collect()
}

/// Opens the partner source; a zenoh source's session is added to `sessions`. Without
/// endpoints of its own (`partner.zenoh`) it subscribes on `telemetry` (the daemon's
/// telemetry session) where there is one.
pub fn open_source(
    config: &DaemonConfig,
    clock: Arc<dyn Clock>,
    sessions: &mut Vec<symoflow_drivers::zenoh::Session>,
    telemetry: Option<&symoflow_drivers::zenoh::Session>,
) -> Result<Box<dyn PartnerSource>, crate::daemon::StartError> {
    let p = &config.partner;
    match p.source {
        PartnerSourceKind::Replay => {
            let file = p.file.as_ref().ok_or_else(|| ConfigError {
                key: "partner.file".into(),
                value: "(missing)".into(),
                allowed: "a motion file".into(),
            })?;
            let read = MotionReadOptions::with_joint_map(joint_map(config)?);
            let options = ReplayOptions {
                speed: p.speed,
                as_fast_as_possible: p.as_fast_as_possible,
                looped: p.looped,
                start_offset_s: 0.0,
            };
            Ok(Box::new(ReplaySource::open(
                &config.resolve(file),
                &read,
                options,
                clock,
            )?))
        }
        PartnerSourceKind::Zenoh => {
            let section = if p.zenoh.is_set() {
                &p.zenoh
            } else {
                &config.telemetry.zenoh
            };
            let cfg = ZenohPartnerConfig {
                session: config.zenoh_session(section)?,
                key: p.key.clone(),
                ..Default::default()
            };
            let session = match telemetry {
                Some(t) if !p.zenoh.is_set() => t.clone(),
                _ => {
                    let s =
                        cfg.session
                            .open()
                            .map_err(|source| crate::input::InputError::Zenoh {
                                key: cfg.key.clone(),
                                source,
                            })?;
                    sessions.push(s.clone());
                    s
                }
            };
            Ok(Box::new(ZenohPartnerSource::from_session(
                session,
                &cfg.key,
                cfg.capacity,
                clock,
            )?))
        }
        // Both map onto SMPL-22 themselves (bone preset + joint map) and deliver Y up.
        PartnerSourceKind::Natnet => Ok(Box::new(NatNetSource::open(
            &p.natnet,
            &joint_map(config)?,
            clock,
        )?)),
        PartnerSourceKind::Mxtp => Ok(Box::new(MxtpSource::open(
            &p.mxtp,
            &joint_map(config)?,
            clock,
        )?)),
    }
}

/// The ingest for the config's partner section.
pub fn ingest_for(config: &DaemonConfig) -> Result<Ingest, crate::daemon::StartError> {
    let p = &config.partner;
    let cfg = IngestConfig {
        joint_map: joint_map(config)?,
        // A replayed file is read Y up; a zenoh message states its own up axis and the
        // source turns Z-up ones; the NatNet and MXTP sources turn theirs per their config.
        up_axis: MotionUpAxis::Y,
        partner_to_robot: PartnerToRobot {
            position_m: Vec3::new(
                p.position_m[0] as f32,
                p.position_m[1] as f32,
                p.position_m[2] as f32,
            ),
            yaw_rad: p.yaw_rad as f32,
        },
        face_robot: p.face_robot,
        max_jump_m: p.max_jump_m as f32,
        bone_tolerance: p.bone_tolerance as f32,
        calibration_frames: p.calibration_frames,
    };
    Ingest::new(cfg).map_err(|e| {
        crate::daemon::StartError::Config(ConfigError {
            key: format!("partner.{}", e.key),
            value: e.value,
            allowed: e.allowed.to_string(),
        })
    })
}
