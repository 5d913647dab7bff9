//! A group of MIT-mode CAN motors (Damiao-style) over any [`CanTransport`].
//!
//! Every command frame is answered by one feedback frame, so each cycle sends one command
//! per motor and then collects one reply per motor within `feedback_timeout_ms`. A motor
//! that stays silent, or reports a fault code, is a typed error and the whole group goes to
//! its stop action (disable by default).

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::frame::{CanFrame, CanId};
use super::mit::{self, MitCommand, MitFeedback, MitLimits, MitModel};
use super::transport::CanTransport;
use crate::error::{DriverError, GroupState};
use crate::joint::{
    JointRange, JointState, JointTargets, LimitPolicy, SoftStart, StopAction, apply_limits,
};
use crate::lifecycle::{GroupBus, Lifecycle};

/// Default wait for one round of feedback.
pub const DEFAULT_FEEDBACK_TIMEOUT_MS: u64 = 20;
/// Default position gain.
pub const DEFAULT_KP: f64 = 20.0;
/// Default velocity gain.
pub const DEFAULT_KD: f64 = 1.0;
/// Default damping gain of `damp`.
pub const DEFAULT_DAMP_KD: f64 = 2.0;

fn default_kp() -> f64 {
    DEFAULT_KP
}
fn default_kd() -> f64 {
    DEFAULT_KD
}
fn default_damp_kd() -> f64 {
    DEFAULT_DAMP_KD
}
fn default_min() -> f64 {
    -std::f64::consts::PI
}
fn default_max() -> f64 {
    std::f64::consts::PI
}
fn default_timeout() -> u64 {
    DEFAULT_FEEDBACK_TIMEOUT_MS
}

/// One MIT-mode motor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MitMotorConfig {
    pub name: String,
    /// CAN id of the motor's commands (1..=0x7FF); its feedback carries the low 4 bits.
    pub motor_id: u16,
    pub model: MitModel,
    #[serde(default)]
    pub reversed: bool,
    /// Motor angle at joint zero, rad.
    #[serde(default)]
    pub zero_offset_rad: f64,
    #[serde(default = "default_min")]
    pub min_position_rad: f64,
    #[serde(default = "default_max")]
    pub max_position_rad: f64,
    #[serde(default = "default_kp")]
    pub kp: f64,
    #[serde(default = "default_kd")]
    pub kd: f64,
    /// kd of `damp` (kp = 0).
    #[serde(default = "default_damp_kd")]
    pub damp_kd: f64,
}

impl MitMotorConfig {
    /// A motor with the default gains and a range of +-pi.
    pub fn new(name: impl Into<String>, motor_id: u16, model: MitModel) -> Self {
        Self {
            name: name.into(),
            motor_id,
            model,
            reversed: false,
            zero_offset_rad: 0.0,
            min_position_rad: default_min(),
            max_position_rad: default_max(),
            kp: DEFAULT_KP,
            kd: DEFAULT_KD,
            damp_kd: DEFAULT_DAMP_KD,
        }
    }

    fn sign(&self) -> f64 {
        if self.reversed { -1.0 } else { 1.0 }
    }
}

/// A group of MIT-mode motors on one bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MitGroupConfig {
    pub motors: Vec<MitMotorConfig>,
    #[serde(default = "default_timeout")]
    pub feedback_timeout_ms: u64,
    /// The 11-bit id the motors answer on (Damiao's MST_ID). None: any standard-id 8-byte
    /// frame that is not one of the group's own command ids.
    #[serde(default)]
    pub feedback_id: Option<u16>,
    #[serde(default)]
    pub stop_action: StopAction,
    #[serde(default)]
    pub limit_policy: LimitPolicy,
    /// The motors' own command timeout, ms (Damiao register 9, written at every enable; None:
    /// left as the motor has it). A motor that gets no command for this long disables itself:
    /// what stops the robot when the daemon dies.
    #[serde(default)]
    pub command_timeout_ms: Option<u32>,
}

impl MitGroupConfig {
    /// Defaults for these motors.
    pub fn new(motors: Vec<MitMotorConfig>) -> Self {
        Self {
            motors,
            feedback_timeout_ms: DEFAULT_FEEDBACK_TIMEOUT_MS,
            feedback_id: None,
            stop_action: StopAction::DisableTorque,
            limit_policy: LimitPolicy::Clamp,
            command_timeout_ms: None,
        }
    }

    /// Static validation, naming the offending key.
    pub fn validate(&self) -> Result<(), DriverError> {
        let err = |key: String, message: String| DriverError::Config { key, message };
        if self.motors.is_empty() {
            return Err(err("motors".into(), "at least one motor is needed".into()));
        }
        if let Some(id) = self.feedback_id
            && id > 0x7FF
        {
            return Err(err(
                "feedback_id".into(),
                format!("must be <= 0x7FF, got {id}"),
            ));
        }
        if let Some(t) = self.command_timeout_ms
            && !(1..=60_000).contains(&t)
        {
            return Err(err(
                "command_timeout_ms".into(),
                format!("must be in 1..=60000, got {t}"),
            ));
        }
        if self.feedback_timeout_ms == 0 || self.feedback_timeout_ms > 10_000 {
            return Err(err(
                "feedback_timeout_ms".into(),
                format!("must be in 1..=10000, got {}", self.feedback_timeout_ms),
            ));
        }
        for (i, m) in self.motors.iter().enumerate() {
            let key = |f: &str| format!("motors[{i}].{f}");
            if m.motor_id == 0 || m.motor_id > 0x7FF {
                return Err(err(
                    key("motor_id"),
                    format!("must be in 1..=0x7FF, got {}", m.motor_id),
                ));
            }
            let limits = m.model.limits();
            let (lo, hi) = (m.min_position_rad, m.max_position_rad);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(err(
                    key("min_position_rad"),
                    format!("need finite min < max, got [{lo}, {hi}]"),
                ));
            }
            for v in [lo, hi] {
                let motor = m.sign() * v + m.zero_offset_rad;
                if !motor.is_finite() || motor.abs() > limits.position_max_rad {
                    return Err(err(
                        key("max_position_rad"),
                        format!(
                            "{v} rad is beyond the model's +-{} rad",
                            limits.position_max_rad
                        ),
                    ));
                }
            }
            for (f, v, max) in [
                ("kp", m.kp, mit::KP_MAX),
                ("kd", m.kd, mit::KD_MAX),
                ("damp_kd", m.damp_kd, mit::KD_MAX),
            ] {
                if !(v.is_finite() && (0.0..=max).contains(&v)) {
                    return Err(err(key(f), format!("must be in [0, {max}], got {v}")));
                }
            }
            for (k, other) in self.motors.iter().enumerate().take(i) {
                if other.motor_id & 0xF == m.motor_id & 0xF {
                    return Err(err(
                        key("motor_id"),
                        format!(
                            "feedback carries 4 id bits: {} collides with motors[{k}]",
                            m.motor_id
                        ),
                    ));
                }
                if other.name == m.name {
                    return Err(err(
                        key("name"),
                        format!("`{}` is already used by motors[{k}]", m.name),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// MIT-mode motors behind the [`JointGroup`](crate::JointGroup) trait: [`MitBus`] under the
/// shared [`Lifecycle`].
pub type MitMotorGroup<T> = Lifecycle<MitBus<T>>;

/// Every state: clearing motor faults is allowed whatever the group believes.
const ANY_STATE: [GroupState; 6] = [
    GroupState::Disconnected,
    GroupState::Connected,
    GroupState::Enabled,
    GroupState::Holding,
    GroupState::Damping,
    GroupState::Faulted,
];

impl<T: CanTransport> MitMotorGroup<T> {
    /// A group on `transport` (already started, e.g. `SlcanTransport::start`).
    pub fn new(config: MitGroupConfig, transport: T) -> Result<Self, DriverError> {
        Ok(Lifecycle::from_bus(MitBus::new(config, transport)?))
    }

    /// The transport (e.g. to inspect a fake's record).
    pub fn transport(&self) -> &T {
        &self.bus().transport
    }

    /// How many goals were clamped to a joint range so far.
    pub fn clamp_count(&self) -> u64 {
        self.bus().clamp_count
    }

    /// The last feedback of every motor (motor-side units, as received).
    pub fn last_feedback(&self) -> &[Option<MitFeedback>] {
        &self.bus().feedback
    }

    /// Makes the present position every motor's zero (torque must be off: `Connected`).
    pub fn set_zero(&mut self) -> Result<(), DriverError> {
        self.operate(
            "set zero",
            &[GroupState::Connected],
            |bus, _| bus.broadcast_special(mit::SET_ZERO, true),
            |s| s,
        )
    }

    /// Clears latched motor faults (then `enable` again).
    pub fn clear_faults(&mut self) -> Result<(), DriverError> {
        self.operate(
            "clear faults",
            &ANY_STATE,
            |bus, _| bus.broadcast_special(mit::CLEAR_FAULT, true),
            |s| {
                if s == GroupState::Faulted {
                    GroupState::Connected
                } else {
                    s
                }
            },
        )
    }
}

/// The bus half of a [`MitMotorGroup`]: MIT-mode motors on one CAN transport.
#[derive(Debug)]
pub struct MitBus<T: CanTransport> {
    config: MitGroupConfig,
    names: Vec<String>,
    ranges: Vec<JointRange>,
    limits: Vec<MitLimits>,
    transport: T,
    feedback: Vec<Option<MitFeedback>>,
    clamp_count: u64,
    /// Every motor's `(kp, kd)` as configured, restored when an override is lifted.
    file_gains: Vec<(f64, f64)>,
}

impl<T: CanTransport> MitBus<T> {
    fn new(config: MitGroupConfig, transport: T) -> Result<Self, DriverError> {
        config.validate()?;
        let n = config.motors.len();
        Ok(Self {
            names: config.motors.iter().map(|m| m.name.clone()).collect(),
            ranges: config
                .motors
                .iter()
                .map(|m| JointRange {
                    min_rad: m.min_position_rad,
                    max_rad: m.max_position_rad,
                })
                .collect(),
            limits: config.motors.iter().map(|m| m.model.limits()).collect(),
            file_gains: config.motors.iter().map(|m| (m.kp, m.kd)).collect(),
            config,
            transport,
            feedback: vec![None; n],
            clamp_count: 0,
        })
    }

    fn id(&self, i: usize) -> CanId {
        // validate() keeps motor ids within 11 bits.
        CanId::Standard(self.config.motors[i].motor_id)
    }

    /// Sends one frame per motor, then collects one reply per motor.
    fn exchange(&mut self, frames: &[CanFrame]) -> Result<(), DriverError> {
        for f in frames {
            self.transport.send(f)?;
        }
        self.collect()
    }

    fn collect(&mut self) -> Result<(), DriverError> {
        let n = self.config.motors.len();
        let mut got = vec![false; n];
        let timeout = Duration::from_millis(self.config.feedback_timeout_ms);
        let deadline = Instant::now() + timeout;
        while got.iter().any(|g| !g) {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(frame) = self.transport.receive(left)? else {
                break;
            };
            let CanId::Standard(raw_id) = frame.id() else {
                continue;
            };
            let from_motor = match self.config.feedback_id {
                Some(id) => raw_id == id,
                // Another controller's command to one of our motors is not feedback.
                None => !self.config.motors.iter().any(|m| m.motor_id == raw_id),
            };
            if frame.data().len() != 8 || !from_motor {
                continue;
            }
            let nibble = frame.data()[0] & 0xF;
            let Some(i) = self
                .config
                .motors
                .iter()
                .position(|m| (m.motor_id & 0xF) as u8 == nibble)
            else {
                continue;
            };
            let fb = mit::decode_feedback(frame.data(), &self.limits[i])?;
            self.feedback[i] = Some(fb);
            got[i] = true;
            if fb.is_fault() {
                return Err(DriverError::MotorFault {
                    joint: self.names[i].clone(),
                    motor_id: (self.config.motors[i].motor_id & 0xFF) as u8,
                    code: fb.error,
                });
            }
        }
        if let Some(i) = got.iter().position(|g| !g) {
            return Err(DriverError::MotorNotResponding {
                joint: self.names[i].clone(),
                motor_id: (self.config.motors[i].motor_id & 0xFF) as u8,
                timeout_ms: self.config.feedback_timeout_ms,
            });
        }
        Ok(())
    }

    fn broadcast_special(&mut self, data: [u8; 8], wait: bool) -> Result<(), DriverError> {
        let frames: Vec<CanFrame> = (0..self.names.len())
            .map(|i| CanFrame::new8(self.id(i), data))
            .collect();
        if wait {
            self.exchange(&frames)
        } else {
            for f in &frames {
                self.transport.send(f)?;
            }
            Ok(())
        }
    }

    fn joint_position(&self, i: usize) -> Option<f64> {
        let m = &self.config.motors[i];
        self.feedback[i].map(|fb| m.sign() * (fb.position_rad - m.zero_offset_rad))
    }

    /// MIT frames for joint-space targets (positions already limited).
    fn command_frames(
        &self,
        positions_rad: &[f64],
        velocities_rad_s: Option<&[f64]>,
        torques_nm: Option<&[f64]>,
        gains: impl Fn(&MitMotorConfig) -> (f64, f64),
    ) -> Result<Vec<CanFrame>, DriverError> {
        let mut frames = Vec::with_capacity(positions_rad.len());
        for (i, m) in self.config.motors.iter().enumerate() {
            let (kp, kd) = gains(m);
            let cmd = MitCommand {
                position_rad: m.sign() * positions_rad[i] + m.zero_offset_rad,
                velocity_rad_s: m.sign() * velocities_rad_s.map_or(0.0, |v| v[i]),
                kp,
                kd,
                torque_nm: m.sign() * torques_nm.map_or(0.0, |t| t[i]),
            };
            frames.push(CanFrame::new8(
                self.id(i),
                mit::encode_command(&cmd, &self.limits[i])?,
            ));
        }
        Ok(frames)
    }

    fn send_positions(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        let (limited, clamped) = apply_limits(
            &self.names,
            &self.ranges,
            self.config.limit_policy,
            &targets.positions_rad,
        )?;
        self.clamp_count += clamped as u64;
        let frames = self.command_frames(
            &limited,
            targets.velocities_rad_s.as_deref(),
            targets.torques_nm.as_deref(),
            |m| (m.kp, m.kd),
        )?;
        self.exchange(&frames)
    }

    fn present_positions(&self) -> Vec<f64> {
        (0..self.names.len())
            .map(|i| {
                let p = self.joint_position(i).unwrap_or(0.0);
                p.clamp(self.ranges[i].min_rad, self.ranges[i].max_rad)
            })
            .collect()
    }

    fn hold_frames(&self) -> Result<Vec<CanFrame>, DriverError> {
        let p = self.present_positions();
        self.command_frames(&p, None, None, |m| (m.kp, m.kd))
    }

    fn damp_frames(&self) -> Result<Vec<CanFrame>, DriverError> {
        let p = self.present_positions();
        self.command_frames(&p, None, None, |m| (0.0, m.damp_kd))
    }

    /// Writes the motors' command timeout (if configured), then drops whatever they answer
    /// within the feedback timeout: a register reply is not MIT feedback.
    fn write_command_timeout(&mut self) -> Result<(), DriverError> {
        let Some(ms) = self.config.command_timeout_ms else {
            return Ok(());
        };
        let value = ms.saturating_mul(mit::TIMEOUT_UNITS_PER_MS);
        for m in &self.config.motors {
            let data = mit::encode_register_write(m.motor_id, mit::RID_TIMEOUT, value);
            self.transport
                .send(&CanFrame::new8(CanId::Standard(mit::REGISTER_ID), data))?;
        }
        let deadline = Instant::now() + Duration::from_millis(self.config.feedback_timeout_ms);
        while Instant::now() < deadline
            && self
                .transport
                .receive(deadline.saturating_duration_since(Instant::now()))?
                .is_some()
        {}
        Ok(())
    }
}

impl<T: CanTransport> GroupBus for MitBus<T> {
    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn stop_action(&self) -> StopAction {
        self.config.stop_action
    }

    /// Sends disable to every motor and requires an answer from each.
    fn connect(&mut self) -> Result<(), DriverError> {
        self.broadcast_special(mit::DISABLE, true)
    }

    /// Refuses an out-of-range first target (policy `Reject`) before torque comes on.
    fn check_enable(
        &self,
        first_target: &JointTargets,
        _soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        apply_limits(
            &self.names,
            &self.ranges,
            self.config.limit_policy,
            &first_target.positions_rad,
        )
        .map(|_| ())
    }

    /// The motors' command timeout, enable, then a hold where the motors are (so torque comes
    /// on without a jump); the ramp starts from there.
    fn torque_on(&mut self, _from: GroupState) -> Result<Vec<f64>, DriverError> {
        self.write_command_timeout()?;
        self.broadcast_special(mit::ENABLE, true)?;
        let hold = self.hold_frames()?;
        self.exchange(&hold)?;
        Ok(self.present_positions())
    }

    fn send(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        self.send_positions(targets)
    }

    /// The state from the latest feedback round (every command is answered).
    fn read_state(&mut self) -> Result<JointState, DriverError> {
        let mut s = JointState::default();
        for (i, m) in self.config.motors.iter().enumerate() {
            let Some(fb) = self.feedback[i] else {
                return Err(DriverError::MotorNotResponding {
                    joint: self.names[i].clone(),
                    motor_id: (m.motor_id & 0xFF) as u8,
                    timeout_ms: self.config.feedback_timeout_ms,
                });
            };
            s.positions_rad
                .push(m.sign() * (fb.position_rad - m.zero_offset_rad));
            s.velocities_rad_s.push(m.sign() * fb.velocity_rad_s);
            s.efforts_nm.push(m.sign() * fb.torque_nm);
        }
        Ok(s)
    }

    fn hold(&mut self, from: GroupState) -> Result<(), DriverError> {
        if from == GroupState::Connected {
            self.broadcast_special(mit::ENABLE, true)?;
        }
        let frames = self.hold_frames()?;
        self.exchange(&frames)
    }

    fn damp(&mut self, from: GroupState) -> Result<(), DriverError> {
        if from == GroupState::Connected {
            self.broadcast_special(mit::ENABLE, true)?;
        }
        let frames = self.damp_frames()?;
        self.exchange(&frames)
    }

    fn disable(&mut self) -> Result<(), DriverError> {
        // Every motor is sent its disable frame before the wait for replies can fail.
        self.broadcast_special(mit::DISABLE, true)
    }

    /// Damping: the damp command again (fresh feedback, and the motors' own timeout fed).
    fn refresh(&mut self, state: GroupState) -> Result<(), DriverError> {
        if state != GroupState::Damping {
            return Ok(());
        }
        let frames = self.damp_frames()?;
        self.exchange(&frames)
    }

    /// The action's frames to every motor, without waiting for replies (a silent motor must
    /// not keep the others from theirs).
    fn fault_stop(&mut self, action: StopAction) -> Result<(), DriverError> {
        let frames = match action {
            StopAction::DisableTorque => (0..self.names.len())
                .map(|i| CanFrame::new8(self.id(i), mit::DISABLE))
                .collect(),
            StopAction::Hold => self.hold_frames()?,
            StopAction::Damp => self.damp_frames()?,
        };
        let mut first_error = None;
        for f in &frames {
            if let Err(e) = self.transport.send(f) {
                first_error.get_or_insert(e);
            }
        }
        first_error.map_or(Ok(()), |e| Err(e.into()))
    }

    fn set_gain_override(&mut self, kp: Option<f64>, kd: Option<f64>) -> Result<(), DriverError> {
        for (key, value, max) in [
            ("driver.kp", kp, mit::KP_MAX),
            ("driver.kd", kd, mit::KD_MAX),
        ] {
            if let Some(v) = value
                && !(v.is_finite() && (0.0..=max).contains(&v))
            {
                return Err(DriverError::Config {
                    key: key.into(),
                    message: format!("{v} is outside the MIT range [0, {max}]"),
                });
            }
        }
        for (m, &(file_kp, file_kd)) in self.config.motors.iter_mut().zip(&self.file_gains) {
            m.kp = kp.unwrap_or(file_kp);
            m.kd = kd.unwrap_or(file_kd);
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::can::transport::FakeCanTransport;
    use crate::joint::{JointGroup, ManualClock};

    /// Ideal MIT motors: they go where commanded and answer every frame.
    fn motors_peer(ids: &[u16], silent: Arc<AtomicBool>) -> FakeCanTransport {
        let ids = ids.to_vec();
        let pos = Arc::new(Mutex::new(vec![0.3f64; ids.len()]));
        let enabled = Arc::new(Mutex::new(vec![false; ids.len()]));
        let limits = MitModel::Dm4310.limits();
        FakeCanTransport::new(Box::new(move |f: &CanFrame| {
            let raw = f.id().raw() as u16;
            let Some(i) = ids.iter().position(|&m| m == raw) else {
                return vec![];
            };
            if i == 1 && silent.load(Ordering::Relaxed) {
                return vec![];
            }
            let data: [u8; 8] = f.data().try_into().unwrap();
            let mut p = pos.lock().unwrap();
            let mut e = enabled.lock().unwrap();
            match data {
                mit::ENABLE => e[i] = true,
                mit::DISABLE => e[i] = false,
                mit::SET_ZERO => p[i] = 0.0,
                mit::CLEAR_FAULT => {}
                _ => {
                    if e[i] {
                        let c = mit::decode_command(&data, &limits).unwrap();
                        if c.kp > 0.0 {
                            p[i] = c.position_rad;
                        }
                    }
                }
            }
            let fb = MitFeedback {
                motor_id: (raw & 0xF) as u8,
                error: u8::from(e[i]),
                position_rad: p[i],
                velocity_rad_s: 0.0,
                torque_nm: 0.0,
                mosfet_temp_c: 30,
                rotor_temp_c: 30,
            };
            vec![CanFrame::new8(
                CanId::Standard(0),
                mit::encode_feedback(&fb, &limits).unwrap(),
            )]
        }))
    }

    fn group(silent: Arc<AtomicBool>) -> MitMotorGroup<FakeCanTransport> {
        let cfg = MitGroupConfig::new(vec![
            MitMotorConfig::new("hip", 1, MitModel::Dm4310),
            MitMotorConfig::new("knee", 2, MitModel::Dm4310),
        ]);
        MitMotorGroup::new(cfg, motors_peer(&[1, 2], silent))
            .unwrap()
            .with_clock(Arc::new(ManualClock::new()))
    }

    #[test]
    fn refresh_resends_the_damp_command_only_while_damping() {
        let mut g = group(Arc::new(AtomicBool::new(false)));
        let sent = g.transport().sent_frames();
        g.connect().unwrap();
        g.enable(
            &JointTargets::positions(vec![0.3, 0.3]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        sent.lock().unwrap().clear();
        g.refresh().unwrap();
        assert!(
            sent.lock().unwrap().is_empty(),
            "enabled: nothing to keep alive"
        );
        g.damp().unwrap();
        sent.lock().unwrap().clear();
        g.refresh().unwrap();
        let frames = sent.lock().unwrap().clone();
        assert_eq!(frames.len(), 2, "one damp command per motor");
        let limits = MitModel::Dm4310.limits();
        for f in &frames {
            let data: [u8; 8] = f.data().try_into().unwrap();
            let c = mit::decode_command(&data, &limits).unwrap();
            assert_eq!(c.kp, 0.0);
            assert!(c.kd > 0.0);
        }
        assert_eq!(g.state(), GroupState::Damping);
    }

    #[test]
    fn the_motors_command_timeout_is_written_before_every_enable() {
        let cfg = MitGroupConfig {
            command_timeout_ms: Some(100),
            ..MitGroupConfig::new(vec![
                MitMotorConfig::new("hip", 1, MitModel::Dm4310),
                MitMotorConfig::new("knee", 0x102, MitModel::Dm4310),
            ])
        };
        let mut g = MitMotorGroup::new(
            cfg,
            motors_peer(&[1, 0x102], Arc::new(AtomicBool::new(false))),
        )
        .unwrap()
        .with_clock(Arc::new(ManualClock::new()));
        let sent = g.transport().sent_frames();
        g.connect().unwrap();
        sent.lock().unwrap().clear();
        g.enable(
            &JointTargets::positions(vec![0.3, 0.3]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        let frames = sent.lock().unwrap().clone();
        // 100 ms = 2000 units of 50 us, little-endian; the motor id split low / high.
        let want = [
            [0x01, 0x00, 0x55, 0x09, 0xD0, 0x07, 0x00, 0x00],
            [0x02, 0x01, 0x55, 0x09, 0xD0, 0x07, 0x00, 0x00],
        ];
        for (f, w) in frames.iter().zip(&want) {
            assert_eq!(f.id(), CanId::Standard(0x7FF));
            assert_eq!(f.data(), w);
        }
        // Then the enable frames, and the group is enabled.
        assert_eq!(frames[2].data(), &mit::ENABLE[..]);
        assert_eq!(g.state(), GroupState::Enabled);
        let bad = MitGroupConfig {
            command_timeout_ms: Some(0),
            ..MitGroupConfig::new(vec![MitMotorConfig::new("hip", 1, MitModel::Dm4310)])
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("command_timeout_ms")
        );
    }

    #[test]
    fn a_gain_override_reaches_the_next_command_and_lifting_it_restores_the_file() {
        let mut g = group(Arc::new(AtomicBool::new(false)));
        let sent = g.transport().sent_frames();
        g.connect().unwrap();
        let s = g.read_state().unwrap();
        g.enable(
            &JointTargets::positions(s.positions_rad.clone()),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        let limits = MitModel::Dm4310.limits();
        let last_gains = |g: &mut MitMotorGroup<FakeCanTransport>| {
            sent.lock().unwrap().clear();
            g.send_targets(&JointTargets::positions(vec![0.1, 0.2]))
                .unwrap();
            let frames = sent.lock().unwrap().clone();
            assert_eq!(frames.len(), 2);
            frames
                .iter()
                .map(|f| {
                    let data: [u8; 8] = f.data().try_into().unwrap();
                    let c = mit::decode_command(&data, &limits).unwrap();
                    (c.kp, c.kd)
                })
                .collect::<Vec<_>>()
        };
        // The wire carries 12 bits: kp in steps of 500 / 4095, kd of 5 / 4095.
        let near = |a: &[(f64, f64)], kp: f64, kd: f64| {
            a.iter()
                .all(|&(p, d)| (p - kp).abs() < 0.13 && (d - kd).abs() < 0.0013)
        };
        let file = last_gains(&mut g);
        assert!(near(&file, DEFAULT_KP, DEFAULT_KD), "{file:?}");
        g.set_gain_override(Some(42.0), None).unwrap();
        let over = last_gains(&mut g);
        assert!(near(&over, 42.0, DEFAULT_KD), "{over:?}");
        // Out of range or NaN: refused naming the key, the running gains stay.
        for (kp, kd, key) in [
            (Some(600.0), None, "driver.kp"),
            (None, Some(f64::NAN), "driver.kd"),
        ] {
            let e = g.set_gain_override(kp, kd).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        assert_eq!(last_gains(&mut g), over);
        g.set_gain_override(None, None).unwrap();
        assert_eq!(last_gains(&mut g), file);
    }

    #[test]
    fn enable_soft_starts_from_the_measured_pose() {
        let mut g = group(Arc::new(AtomicBool::new(false)));
        g.connect().unwrap();
        let s = g.read_state().unwrap();
        assert!((s.positions_rad[0] - 0.3).abs() < 1e-3);
        let soft = SoftStart {
            duration_s: 0.1,
            rate_hz: 100.0,
        };
        g.enable(&JointTargets::positions(vec![1.0, -1.0]), &soft)
            .unwrap();
        let s = g.read_state().unwrap();
        assert!((s.positions_rad[0] - 1.0).abs() < 1e-3);
        assert!((s.positions_rad[1] + 1.0).abs() < 1e-3);
        let sent = g.transport().sent_frames();
        let sent = sent.lock().unwrap();
        // 2 disable + 2 enable + 2 hold + 10 waypoints x 2.
        assert_eq!(sent.len(), 2 + 2 + 2 + 20);
        // The first waypoint of motor 1 is close to its measured 0.3 rad, not the target.
        let first = mit::decode_command(sent[6].data(), &MitModel::Dm4310.limits()).unwrap();
        assert!(first.position_rad < 0.4, "{}", first.position_rad);
    }

    #[test]
    fn silent_motor_is_a_typed_error_and_disables_the_group() {
        let silent = Arc::new(AtomicBool::new(false));
        let mut g = group(Arc::clone(&silent));
        g.connect().unwrap();
        g.enable(
            &JointTargets::positions(vec![0.0, 0.0]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        silent.store(true, Ordering::Relaxed);
        match g.send_targets(&JointTargets::positions(vec![0.1, 0.1])) {
            Err(DriverError::MotorNotResponding {
                joint, motor_id, ..
            }) => {
                assert_eq!(joint, "knee");
                assert_eq!(motor_id, 2);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(g.state(), GroupState::Faulted);
        let sent = g.transport().sent_frames();
        let sent = sent.lock().unwrap();
        let tail: Vec<_> = sent[sent.len() - 2..]
            .iter()
            .map(|f| f.data().to_vec())
            .collect();
        assert_eq!(tail, vec![mit::DISABLE.to_vec(), mit::DISABLE.to_vec()]);
    }

    #[test]
    fn nan_and_range() {
        let mut g = group(Arc::new(AtomicBool::new(false)));
        g.connect().unwrap();
        g.enable(
            &JointTargets::positions(vec![0.0, 0.0]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        let before = g.transport().sent_frames().lock().unwrap().len();
        let mut t = JointTargets::positions(vec![0.0, 0.0]);
        t.velocities_rad_s = Some(vec![f64::NAN, 0.0]);
        assert!(matches!(
            g.send_targets(&t),
            Err(DriverError::InvalidTarget { .. })
        ));
        assert_eq!(g.transport().sent_frames().lock().unwrap().len(), before);
        assert_eq!(g.state(), GroupState::Enabled);
        g.send_targets(&JointTargets::positions(vec![10.0, -10.0]))
            .unwrap();
        assert_eq!(g.clamp_count(), 2);
        let s = g.read_state().unwrap();
        assert!((s.positions_rad[0] - std::f64::consts::PI).abs() < 1e-3);
    }

    #[test]
    fn set_zero_needs_torque_off() {
        let mut g = group(Arc::new(AtomicBool::new(false)));
        g.connect().unwrap();
        g.set_zero().unwrap();
        assert!(g.read_state().unwrap().positions_rad[0].abs() < 1e-3);
        g.enable(
            &JointTargets::positions(vec![0.0, 0.0]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        assert!(matches!(g.set_zero(), Err(DriverError::NotEnabled { .. })));
    }

    #[test]
    fn feedback_on_another_id_is_not_feedback() {
        let cfg = MitGroupConfig {
            feedback_id: Some(0x11),
            ..MitGroupConfig::new(vec![MitMotorConfig::new("hip", 1, MitModel::Dm4310)])
        };
        // The peer answers on id 0, not the configured 0x11.
        let mut g =
            MitMotorGroup::new(cfg, motors_peer(&[1], Arc::new(AtomicBool::new(false)))).unwrap();
        assert!(matches!(
            g.connect(),
            Err(DriverError::MotorNotResponding { motor_id: 1, .. })
        ));
    }

    #[test]
    fn damp_sends_kd_only() {
        let mut g = group(Arc::new(AtomicBool::new(false)));
        g.connect().unwrap();
        g.damp().unwrap();
        let sent = g.transport().sent_frames();
        let last = *sent.lock().unwrap().last().unwrap();
        let c = mit::decode_command(last.data(), &MitModel::Dm4310.limits()).unwrap();
        assert_eq!(c.kp, 0.0);
        assert!((c.kd - DEFAULT_DAMP_KD).abs() < 0.01);
        assert_eq!(g.state(), GroupState::Damping);
    }

    #[test]
    fn config_validation() {
        let mut c = MitGroupConfig::new(vec![
            MitMotorConfig::new("a", 1, MitModel::Dm4310),
            MitMotorConfig::new("b", 17, MitModel::Dm4310),
        ]);
        assert!(
            matches!(c.validate(), Err(DriverError::Config { key, .. }) if key == "motors[1].motor_id")
        );
        c.motors[1].motor_id = 2;
        assert!(c.validate().is_ok());
        c.motors[1].kp = 600.0;
        assert!(c.validate().is_err());
        c.motors[1].kp = 10.0;
        c.motors[1].max_position_rad = 20.0;
        assert!(c.validate().is_err());
        let parsed: MitGroupConfig =
            toml::from_str("[[motors]]\nname = \"hip\"\nmotor_id = 1\nmodel = \"dm8009\"\n")
                .unwrap();
        assert_eq!(parsed.motors[0].model, MitModel::Dm8009);
    }
}
