//! [`ZenohJointGroup`]: a joint group whose bus is zenoh. Commands go out as JointState
//! position targets (CDR under the bridge's key, or the compact encoding); the measured
//! state comes back as JointState on a feedback key, matched to the group's joints by name.
//!
//! JointState has no field for torque on / off, so the group uses its shape (the sidecar
//! implements the same rule):
//! | command | meaning |
//! |---|---|
//! | `position` set (velocity / effort optional feed-forward) | follow these targets |
//! | `position` empty, `velocity` all zero | damp |
//! | `position`, `velocity`, `effort` all empty (names only) | torque off |
//! `hold` sends the last measured positions as targets.

use std::time::{Duration, Instant};

use ::zenoh::Session;
use serde::{Deserialize, Serialize};

use super::keys::{DEFAULT_COMMAND_TOPIC, DEFAULT_FEEDBACK_TOPIC, compact_key, ros2dds_key};
use super::message::{JointStateCodecError, JointStateEncoding, JointStateMessage, Stamp};
use super::session::{
    DEFAULT_SUBSCRIBER_CAPACITY, JointStatePublisher, JointStateSubscriber, ZenohError,
    ZenohSessionConfig,
};
use crate::error::{DriverError, GroupState};
use crate::joint::{
    JointRange, JointState, JointTargets, LimitPolicy, SoftStart, StopAction, apply_limits,
};
use crate::lifecycle::{GroupBus, Lifecycle};

/// Default wait for a feedback message after a command.
pub const DEFAULT_FEEDBACK_TIMEOUT_MS: u64 = 100;
/// Default wait at `connect` for the first feedback (the robot side may still be starting).
pub const DEFAULT_CONNECT_TIMEOUT_MS: u64 = 3000;
/// Default time a command stays valid on the robot side: past it without a newer one, the
/// robot should stop (the daemon died or the link broke).
pub const DEFAULT_COMMAND_VALID_MS: u64 = 200;
/// How often the validity is announced again (for a robot side that starts later).
pub const VALIDITY_REPEAT: Duration = Duration::from_secs(1);
/// Suffix of the key the validity is announced on, after the command key.
pub const VALIDITY_SUFFIX: &str = "/validity";

fn default_min() -> f64 {
    -std::f64::consts::PI
}
fn default_max() -> f64 {
    std::f64::consts::PI
}
fn default_namespace() -> String {
    "/".into()
}
fn default_command_topic() -> String {
    DEFAULT_COMMAND_TOPIC.into()
}
fn default_feedback_topic() -> String {
    DEFAULT_FEEDBACK_TOPIC.into()
}
fn default_feedback_timeout() -> u64 {
    DEFAULT_FEEDBACK_TIMEOUT_MS
}
fn default_connect_timeout() -> u64 {
    DEFAULT_CONNECT_TIMEOUT_MS
}
fn default_command_valid() -> u64 {
    DEFAULT_COMMAND_VALID_MS
}
fn default_names_every() -> u32 {
    super::compact::DEFAULT_NAMES_EVERY
}

/// One joint of the group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohJointConfig {
    /// The name in JointState messages (both directions).
    pub name: String,
    #[serde(default = "default_min")]
    pub min_position_rad: f64,
    #[serde(default = "default_max")]
    pub max_position_rad: f64,
}

impl ZenohJointConfig {
    /// A joint with a range of +-pi.
    pub fn new(name: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            min_position_rad: default_min(),
            max_position_rad: default_max(),
        }
    }
}

/// The group's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohGroupConfig {
    pub joints: Vec<ZenohJointConfig>,
    #[serde(default)]
    pub session: ZenohSessionConfig,
    #[serde(default)]
    pub encoding: JointStateEncoding,
    /// The ROS namespace of zenoh-bridge-ros2dds (`/` for none); also used by the compact
    /// keys.
    #[serde(default = "default_namespace")]
    pub namespace: String,
    #[serde(default = "default_command_topic")]
    pub command_topic: String,
    #[serde(default = "default_feedback_topic")]
    pub feedback_topic: String,
    /// `header.frame_id` of the commands.
    #[serde(default)]
    pub frame_id: String,
    #[serde(default = "default_feedback_timeout")]
    pub feedback_timeout_ms: u64,
    #[serde(default = "default_connect_timeout")]
    pub connect_timeout_ms: u64,
    /// Compact encoding: a names-carrying message every this many commands.
    #[serde(default = "default_names_every")]
    pub names_every: u32,
    #[serde(default)]
    pub stop_action: StopAction,
    #[serde(default)]
    pub limit_policy: LimitPolicy,
    /// How long a command stays valid on the robot side, ms (1..=60000): announced as JSON
    /// `{"command_key": K, "valid_for_ms": N}` on `<command key>/validity` at enable and every
    /// second while enabled. A robot side that gets no newer command within it should stop.
    #[serde(default = "default_command_valid")]
    pub command_valid_ms: u64,
}

impl ZenohGroupConfig {
    /// Defaults (CDR, root namespace, `/joint_command` and `/joint_states`) for these joints.
    pub fn new(joints: Vec<ZenohJointConfig>, session: ZenohSessionConfig) -> Self {
        Self {
            joints,
            session,
            encoding: JointStateEncoding::Cdr,
            namespace: default_namespace(),
            command_topic: default_command_topic(),
            feedback_topic: default_feedback_topic(),
            frame_id: String::new(),
            feedback_timeout_ms: DEFAULT_FEEDBACK_TIMEOUT_MS,
            connect_timeout_ms: DEFAULT_CONNECT_TIMEOUT_MS,
            names_every: default_names_every(),
            stop_action: StopAction::DisableTorque,
            limit_policy: LimitPolicy::Clamp,
            command_valid_ms: DEFAULT_COMMAND_VALID_MS,
        }
    }

    /// The key the command validity is announced on.
    pub fn validity_key(&self) -> Result<String, ZenohError> {
        Ok(format!("{}{VALIDITY_SUFFIX}", self.command_key()?))
    }

    fn key(&self, topic: &str) -> Result<String, ZenohError> {
        Ok(match self.encoding {
            JointStateEncoding::Cdr => ros2dds_key(&self.namespace, topic)?,
            JointStateEncoding::Compact => compact_key(&self.namespace, topic)?,
        })
    }

    /// The key commands are published on.
    pub fn command_key(&self) -> Result<String, ZenohError> {
        self.key(&self.command_topic)
    }

    /// The key feedback is expected on.
    pub fn feedback_key(&self) -> Result<String, ZenohError> {
        self.key(&self.feedback_topic)
    }

    /// Static validation, naming the offending key.
    pub fn validate(&self) -> Result<(), DriverError> {
        let err = |key: String, message: String| DriverError::Config { key, message };
        if self.joints.is_empty() {
            return Err(err("joints".into(), "at least one joint is needed".into()));
        }
        for (i, j) in self.joints.iter().enumerate() {
            if j.name.is_empty() || j.name.contains('\0') {
                return Err(err(
                    format!("joints[{i}].name"),
                    "must be non-empty, without NUL".into(),
                ));
            }
            if self.joints[..i].iter().any(|o| o.name == j.name) {
                return Err(err(
                    format!("joints[{i}].name"),
                    format!("`{}` appears twice", j.name),
                ));
            }
            if !(j.min_position_rad.is_finite()
                && j.max_position_rad.is_finite()
                && j.min_position_rad < j.max_position_rad)
            {
                return Err(err(
                    format!("joints[{i}]"),
                    "min_position_rad < max_position_rad, both finite".into(),
                ));
            }
        }
        for (key, ms) in [
            ("feedback_timeout_ms", self.feedback_timeout_ms),
            ("connect_timeout_ms", self.connect_timeout_ms),
            ("command_valid_ms", self.command_valid_ms),
        ] {
            if !(1..=60_000).contains(&ms) {
                return Err(err(key.into(), format!("must be in 1..=60000, got {ms}")));
            }
        }
        for r in [self.command_key(), self.feedback_key()] {
            r.map_err(|e| {
                err(
                    "command_topic / feedback_topic / namespace".into(),
                    e.to_string(),
                )
            })?;
        }
        if self.command_key().ok() == self.feedback_key().ok() {
            return Err(err(
                "feedback_topic".into(),
                "must differ from command_topic".into(),
            ));
        }
        self.session
            .validate()
            .map_err(|e| err("session".into(), e.to_string()))
    }
}

/// What the group has done, for telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ZenohGroupCounters {
    pub commands_sent: u64,
    pub feedback_received: u64,
    /// Feedback messages that did not decode or lacked positions (skipped).
    pub feedback_rejected: u64,
    /// Targets clamped to a joint's range.
    pub targets_clamped: u64,
}

struct Link {
    session: Session,
    publisher: JointStatePublisher,
    subscriber: JointStateSubscriber,
    validity: super::session::ZenohPublisher,
    /// When the validity was last announced.
    validity_sent: Option<Instant>,
}

/// A joint group over zenoh: [`ZenohBus`] under the shared [`Lifecycle`].
pub type ZenohJointGroup = Lifecycle<ZenohBus>;

impl ZenohJointGroup {
    /// Validates the config; opens nothing until `connect`.
    pub fn new(cfg: ZenohGroupConfig) -> Result<Self, DriverError> {
        ZenohBus::new(cfg).map(Lifecycle::from_bus)
    }

    /// Uses an existing session (e.g. the daemon's) instead of opening one from the config.
    pub fn with_session(mut self, session: Session) -> Self {
        self.bus_mut().shared_session = Some(session);
        self
    }

    /// The key commands are published on.
    pub fn command_key(&self) -> &str {
        &self.bus().command_key
    }

    /// The key feedback is expected on.
    pub fn feedback_key(&self) -> &str {
        &self.bus().feedback_key
    }

    /// What the group has done so far.
    pub fn counters(&self) -> ZenohGroupCounters {
        self.bus().counters
    }
}

/// The bus half of a [`ZenohJointGroup`]: its session, keys and latest feedback.
pub struct ZenohBus {
    cfg: ZenohGroupConfig,
    names: Vec<String>,
    ranges: Vec<JointRange>,
    command_key: String,
    feedback_key: String,
    shared_session: Option<Session>,
    link: Option<Link>,
    /// The newest measured state and whether it arrived since the last command / read.
    latest: Option<JointState>,
    fresh: bool,
    /// Feedback names -> index in the message, for the group's joint order.
    order: Option<(Vec<String>, Vec<usize>)>,
    counters: ZenohGroupCounters,
    started: Instant,
}

impl std::fmt::Debug for ZenohBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohBus")
            .field("command_key", &self.command_key)
            .field("feedback_key", &self.feedback_key)
            .field("linked", &self.link.is_some())
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl ZenohBus {
    fn new(cfg: ZenohGroupConfig) -> Result<Self, DriverError> {
        cfg.validate()?;
        let command_key = cfg.command_key()?;
        let feedback_key = cfg.feedback_key()?;
        Ok(Self {
            names: cfg.joints.iter().map(|j| j.name.clone()).collect(),
            ranges: cfg
                .joints
                .iter()
                .map(|j| JointRange {
                    min_rad: j.min_position_rad,
                    max_rad: j.max_position_rad,
                })
                .collect(),
            command_key,
            feedback_key,
            cfg,
            shared_session: None,
            link: None,
            latest: None,
            fresh: false,
            order: None,
            counters: ZenohGroupCounters::default(),
            started: Instant::now(),
        })
    }

    fn link(&mut self, operation: &'static str) -> Result<&mut Link, DriverError> {
        // No link before `connect` made one (or after it failed).
        self.link.as_mut().ok_or(DriverError::NotEnabled {
            operation,
            state: GroupState::Disconnected,
        })
    }

    fn stamp(&self) -> Stamp {
        Stamp::from_duration(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap_or(self.started.elapsed()),
        )
    }

    fn publish(
        &mut self,
        positions: Vec<f64>,
        velocities: Vec<f64>,
        efforts: Vec<f64>,
    ) -> Result<(), DriverError> {
        let msg = JointStateMessage {
            stamp: self.stamp(),
            frame_id: self.cfg.frame_id.clone(),
            names: self.names.clone(),
            positions_rad: positions,
            velocities_rad_s: velocities,
            efforts_nm: efforts,
        };
        // Feedback queued before this command describes the robot before it: not fresh.
        self.drain()?;
        self.fresh = false;
        let (key, valid_ms) = (self.command_key.clone(), self.cfg.command_valid_ms);
        let link = self.link("send")?;
        if link
            .validity_sent
            .is_none_or(|t| t.elapsed() >= VALIDITY_REPEAT)
        {
            let text = format!(
                "{{\"command_key\":\"{}\",\"valid_for_ms\":{valid_ms}}}",
                key.replace('\\', "\\\\").replace('"', "\\\"")
            );
            link.validity.put(text.as_bytes())?;
            link.validity_sent = Some(Instant::now());
        }
        link.publisher.publish(&msg)?;
        self.counters.commands_sent += 1;
        Ok(())
    }

    /// Maps a feedback message onto the group's joints; `None` (counted) if it has no
    /// positions. A joint missing from it is an error.
    fn map_feedback(&mut self, msg: &JointStateMessage) -> Result<Option<JointState>, DriverError> {
        if msg.positions_rad.is_empty() {
            self.counters.feedback_rejected += 1;
            return Ok(None);
        }
        if self
            .order
            .as_ref()
            .is_none_or(|(names, _)| names != &msg.names)
        {
            let mut idx = Vec::with_capacity(self.names.len());
            for joint in &self.names {
                let Some(i) = msg.names.iter().position(|n| n == joint) else {
                    return Err(DriverError::FeedbackMissingJoint {
                        key: self.feedback_key.clone(),
                        joint: joint.clone(),
                    });
                };
                idx.push(i);
            }
            self.order = Some((msg.names.clone(), idx));
        }
        let idx = self
            .order
            .as_ref()
            .map(|(_, i)| i.as_slice())
            .unwrap_or(&[]);
        // Quantities a robot does not report stay zero (ROS: empty = not measured).
        let pick = |v: &[f64]| -> Vec<f64> {
            idx.iter()
                .map(|&i| v.get(i).copied().unwrap_or(0.0))
                .collect()
        };
        Ok(Some(JointState {
            positions_rad: pick(&msg.positions_rad),
            velocities_rad_s: pick(&msg.velocities_rad_s),
            efforts_nm: pick(&msg.efforts_nm),
        }))
    }

    fn accept(
        &mut self,
        r: Result<Option<super::session::ReceivedJointState>, ZenohError>,
    ) -> Result<Option<()>, DriverError> {
        match r {
            Ok(Some(m)) => {
                if let Some(s) = self.map_feedback(&m.message)? {
                    self.counters.feedback_received += 1;
                    self.latest = Some(s);
                    self.fresh = true;
                }
                Ok(Some(()))
            }
            Ok(None) => Ok(None),
            Err(ZenohError::Decode { source, .. }) => {
                // A compact stream's first messages may predate the names; others are noise.
                if !matches!(source, JointStateCodecError::UnknownNames { .. }) {
                    self.counters.feedback_rejected += 1;
                }
                Ok(Some(()))
            }
            Err(e) => Err(e.into()),
        }
    }

    fn drain(&mut self) -> Result<(), DriverError> {
        loop {
            let r = self.link("read feedback")?.subscriber.try_recv();
            if self.accept(r)?.is_none() {
                return Ok(());
            }
        }
    }

    /// Waits until feedback newer than the last command (or read) arrived, then returns the
    /// newest queued state.
    fn wait_fresh(&mut self, timeout_ms: u64) -> Result<JointState, DriverError> {
        let deadline = Instant::now() + Duration::from_millis(timeout_ms);
        self.drain()?;
        while !self.fresh {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(DriverError::FeedbackTimeout {
                    key: self.feedback_key.clone(),
                    timeout_ms,
                });
            }
            let r = self.link("read feedback")?.subscriber.recv_timeout(left);
            self.accept(r)?;
            if self.fresh {
                self.drain()?;
            }
        }
        self.fresh = false;
        self.latest.clone().ok_or(DriverError::FeedbackTimeout {
            key: self.feedback_key.clone(),
            timeout_ms,
        })
    }

    fn send_stop_action(&mut self, action: StopAction) -> Result<(), DriverError> {
        let n = self.names.len();
        match action {
            StopAction::DisableTorque => self.publish(Vec::new(), Vec::new(), Vec::new()),
            StopAction::Damp => self.publish(Vec::new(), vec![0.0; n], Vec::new()),
            StopAction::Hold => match self.latest.clone() {
                Some(s) => self.publish(s.positions_rad, Vec::new(), Vec::new()),
                // Nothing measured to hold at: torque off is the safe fallback.
                None => self.publish(Vec::new(), Vec::new(), Vec::new()),
            },
        }
    }

    fn limited(&mut self, targets: &JointTargets) -> Result<Vec<f64>, DriverError> {
        let (positions, clamped) = apply_limits(
            &self.names,
            &self.ranges,
            self.cfg.limit_policy,
            &targets.positions_rad,
        )?;
        self.counters.targets_clamped += clamped as u64;
        Ok(positions)
    }

    fn open_link(&mut self) -> Result<(), DriverError> {
        let session = match &self.shared_session {
            Some(s) => s.clone(),
            None => self.cfg.session.open()?,
        };
        let subscriber = JointStateSubscriber::declare(
            &session,
            &self.feedback_key,
            DEFAULT_SUBSCRIBER_CAPACITY,
        )?;
        let publisher =
            JointStatePublisher::declare(&session, &self.command_key, self.cfg.encoding)?
                .with_names_every(self.cfg.names_every);
        let validity = super::session::ZenohPublisher::declare(
            &session,
            &format!("{}{VALIDITY_SUFFIX}", self.command_key),
        )?;
        self.link = Some(Link {
            session,
            publisher,
            subscriber,
            validity,
            validity_sent: None,
        });
        self.order = None;
        self.fresh = false;
        self.wait_fresh(self.cfg.connect_timeout_ms).map(|_| ())
    }
}

impl GroupBus for ZenohBus {
    /// A failed connect drops the link it made: nothing is left open to stop.
    const FAILED_CONNECT: GroupState = GroupState::Disconnected;

    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn stop_action(&self) -> StopAction {
        self.cfg.stop_action
    }

    /// Declares the publishers and the subscriber, then waits for the first feedback.
    fn connect(&mut self) -> Result<(), DriverError> {
        let r = self.open_link();
        if r.is_err() {
            self.link = None;
        }
        r
    }

    /// Refuses an out-of-range first target (policy `Reject`) before anything is sent.
    fn check_enable(
        &self,
        first_target: &JointTargets,
        _soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        apply_limits(
            &self.names,
            &self.ranges,
            self.cfg.limit_policy,
            &first_target.positions_rad,
        )
        .map(|_| ())
    }

    /// JointState has no torque on: the robot side follows the first position command. The
    /// ramp starts from fresh feedback, clamped into range like the other drivers' hold (its
    /// waypoints go through the limits).
    fn torque_on(&mut self, _from: GroupState) -> Result<Vec<f64>, DriverError> {
        let measured = self.wait_fresh(self.cfg.feedback_timeout_ms)?;
        Ok(measured
            .positions_rad
            .iter()
            .zip(&self.ranges)
            .map(|(p, r)| p.clamp(r.min_rad, r.max_rad))
            .collect())
    }

    fn send(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        let positions = self.limited(targets)?;
        self.publish(
            positions,
            targets.velocities_rad_s.clone().unwrap_or_default(),
            targets.torques_nm.clone().unwrap_or_default(),
        )
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        self.wait_fresh(self.cfg.feedback_timeout_ms)
    }

    /// The last measured positions as targets, from fresh feedback.
    fn hold(&mut self, _from: GroupState) -> Result<(), DriverError> {
        let s = self.wait_fresh(self.cfg.feedback_timeout_ms)?;
        self.publish(s.positions_rad, Vec::new(), Vec::new())
    }

    fn damp(&mut self, _from: GroupState) -> Result<(), DriverError> {
        let n = self.names.len();
        self.publish(Vec::new(), vec![0.0; n], Vec::new())
    }

    fn disable(&mut self) -> Result<(), DriverError> {
        self.publish(Vec::new(), Vec::new(), Vec::new())
    }

    /// One publish, no feedback awaited (the link may be the fault).
    fn fault_stop(&mut self, action: StopAction) -> Result<(), DriverError> {
        self.send_stop_action(action)
    }
}

impl Drop for ZenohBus {
    /// Runs after the life cycle's own drop has sent the stop action.
    fn drop(&mut self) {
        if let Some(link) = self.link.take() {
            drop(link.publisher);
            drop(link.subscriber);
            if self.shared_session.is_none() {
                // Flushes the stop command before the session goes.
                use ::zenoh::Wait as _;
                let _ = link.session.close().wait();
            }
        }
    }
}
