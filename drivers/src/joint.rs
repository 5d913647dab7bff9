//! The narrow joint-group trait every actuator backend implements, the values it exchanges
//! (targets and state in rad, rad/s, N m), the soft-start ramp, limit policies and the
//! injected clock.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::{DriverError, GroupState};

/// One command for every joint of a group, in the group's joint order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointTargets {
    /// Goal positions, rad.
    pub positions_rad: Vec<f64>,
    /// Velocity feed-forward, rad/s (used by MIT-mode motors; ignored by position servos).
    pub velocities_rad_s: Option<Vec<f64>>,
    /// Torque feed-forward, N m (used by MIT-mode motors; ignored by position servos).
    pub torques_nm: Option<Vec<f64>>,
}

impl JointTargets {
    /// Position-only targets.
    pub fn positions(positions_rad: Vec<f64>) -> Self {
        Self {
            positions_rad,
            velocities_rad_s: None,
            torques_nm: None,
        }
    }
}

/// Measured state of every joint of a group, in the group's joint order.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// rad
    pub positions_rad: Vec<f64>,
    /// rad/s
    pub velocities_rad_s: Vec<f64>,
    /// N m (for Dynamixel servos: present current times the configured torque constant).
    pub efforts_nm: Vec<f64>,
}

/// What a driver does on `stop`, on a fault and when it is dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopAction {
    /// Torque off: the joints go limp (the servo's own default).
    #[default]
    DisableTorque,
    /// Torque on at the last measured position.
    Hold,
    /// Velocity-zero / kd-only damping: the joints resist motion but do not hold a pose.
    Damp,
}

/// What a driver does with a position target outside the joint's configured range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitPolicy {
    /// Clamp to the range and count the clamp (the supervisor should have clamped already).
    #[default]
    Clamp,
    /// Refuse the whole command with `DriverError::TargetOutOfRange`.
    Reject,
}

/// Default soft-start duration: slow enough for a humanoid arm, short enough for tests to bear.
pub const DEFAULT_SOFT_START_DURATION_S: f64 = 2.0;
/// Default rate of the soft-start waypoints.
pub const DEFAULT_SOFT_START_RATE_HZ: f64 = 50.0;

/// Ramp from the measured pose to the first target when torque comes on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SoftStart {
    /// Time from the measured pose to the first target, s. 0 jumps straight to the target.
    pub duration_s: f64,
    /// Waypoint rate, Hz.
    pub rate_hz: f64,
}

impl Default for SoftStart {
    fn default() -> Self {
        Self {
            duration_s: DEFAULT_SOFT_START_DURATION_S,
            rate_hz: DEFAULT_SOFT_START_RATE_HZ,
        }
    }
}

impl SoftStart {
    /// A soft start that goes straight to the target.
    pub const IMMEDIATE: Self = Self {
        duration_s: 0.0,
        rate_hz: DEFAULT_SOFT_START_RATE_HZ,
    };

    /// Checks the values (finite, duration >= 0, rate > 0).
    pub fn validate(&self) -> Result<(), DriverError> {
        if !self.duration_s.is_finite() || self.duration_s < 0.0 {
            return Err(DriverError::Config {
                key: "soft_start.duration_s".into(),
                message: format!("must be finite and >= 0, got {}", self.duration_s),
            });
        }
        if !self.rate_hz.is_finite() || self.rate_hz <= 0.0 || self.rate_hz > 10_000.0 {
            return Err(DriverError::Config {
                key: "soft_start.rate_hz".into(),
                message: format!("must be in (0, 10000], got {}", self.rate_hz),
            });
        }
        Ok(())
    }

    /// Time between waypoints.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }

    /// The waypoints from `from_rad` to `to_rad`, excluding the start and ending exactly on
    /// the target; smooth (cosine) in time so the ramp starts and ends at zero velocity.
    pub fn waypoints(&self, from_rad: &[f64], to_rad: &[f64]) -> Vec<Vec<f64>> {
        let steps = (self.duration_s * self.rate_hz).ceil().max(1.0) as usize;
        (1..=steps)
            .map(|k| {
                let s = k as f64 / steps as f64;
                let blend = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
                from_rad
                    .iter()
                    .zip(to_rad)
                    .map(|(a, b)| a + (b - a) * blend)
                    .collect()
            })
            .collect()
    }
}

/// A source of time and sleep, injected so soft starts and waits run instantly in tests.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// Time since an arbitrary fixed origin.
    fn now(&self) -> Duration;
    /// Waits for `duration`.
    fn sleep(&self, duration: Duration);
}

/// The wall clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> Duration {
        use std::sync::OnceLock;
        use std::time::Instant;
        static ORIGIN: OnceLock<Instant> = OnceLock::new();
        ORIGIN.get_or_init(Instant::now).elapsed()
    }

    fn sleep(&self, duration: Duration) {
        std::thread::sleep(duration);
    }
}

/// A clock that only moves when slept on: deterministic and instant.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    now: Arc<Mutex<Duration>>,
}

impl ManualClock {
    /// A clock at zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward.
    pub fn advance(&self, duration: Duration) {
        let mut now = self.now.lock().unwrap_or_else(|poison| poison.into_inner());
        *now += duration;
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        *self.now.lock().unwrap_or_else(|poison| poison.into_inner())
    }

    fn sleep(&self, duration: Duration) {
        self.advance(duration);
    }
}

/// A group of joints on one bus, driven together.
///
/// Life cycle: `connect` (start-up checks, torque stays off) -> `enable` (torque on at the
/// measured pose, soft start to the first target) -> `send_targets` / `read_state` ... ->
/// `disable` (torque off). `hold` and `damp` are safe states reachable from any connected
/// state. A fault from the bus leaves the group `Faulted`, already in its `stop_action` state.
pub trait JointGroup: Send {
    /// Joint names, in the order of every target and state vector.
    fn joint_names(&self) -> &[String];

    /// Where the group is in its life cycle.
    fn state(&self) -> GroupState;

    /// What `stop`, a fault and dropping the driver do.
    fn stop_action(&self) -> StopAction;

    /// Opens the bus and runs the start-up checks; torque stays off.
    fn connect(&mut self) -> Result<(), DriverError>;

    /// Torque on at the measured position, then a ramp to `first_target` over `soft_start`.
    fn enable(
        &mut self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError>;

    /// Sends one command. Non-finite values are refused before any byte goes out.
    fn send_targets(&mut self, targets: &JointTargets) -> Result<(), DriverError>;

    /// Reads the present state of every joint.
    fn read_state(&mut self) -> Result<JointState, DriverError>;

    /// Holds the present position with torque on.
    fn hold(&mut self) -> Result<(), DriverError>;

    /// Damps: the joints resist motion without holding a pose.
    fn damp(&mut self) -> Result<(), DriverError>;

    /// Torque off.
    fn disable(&mut self) -> Result<(), DriverError>;

    /// Overrides the position gain `kp` and velocity gain `kd` of every motor from the next
    /// command on; `None` restores the robot file's own value. A value out of the motors'
    /// range is refused and nothing changes. Drivers whose motors take no gains with each
    /// command refuse it.
    fn set_gain_override(&mut self, kp: Option<f64>, kd: Option<f64>) -> Result<(), DriverError> {
        let _ = (kp, kd);
        Err(DriverError::Config {
            key: "driver.kp / driver.kd".into(),
            message: "this driver sends no gains with its commands".into(),
        })
    }

    /// Keeps a safe state alive on a tick with no command to send (`hold` / `damp` after an
    /// e-stop): a bus whose motors time out without commands (MIT motors with their own
    /// command timeout) is sent its safe-state command again. Default: nothing to do (a
    /// Dynamixel servo keeps its state, and reading it feeds its bus watchdog).
    fn refresh(&mut self) -> Result<(), DriverError> {
        Ok(())
    }

    /// Performs the configured stop action.
    fn stop(&mut self) -> Result<(), DriverError> {
        match self.stop_action() {
            StopAction::DisableTorque => self.disable(),
            StopAction::Hold => self.hold(),
            StopAction::Damp => self.damp(),
        }
    }
}

/// Per-joint position range used by the drivers' limit checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointRange {
    pub min_rad: f64,
    pub max_rad: f64,
}

/// Checks that a command has one finite value per joint; refuses it otherwise.
pub(crate) fn check_targets(names: &[String], targets: &JointTargets) -> Result<(), DriverError> {
    check_vector(names, "position", &targets.positions_rad)?;
    if let Some(v) = &targets.velocities_rad_s {
        check_vector(names, "velocity", v)?;
    }
    if let Some(t) = &targets.torques_nm {
        check_vector(names, "torque", t)?;
    }
    Ok(())
}

fn check_vector(
    names: &[String],
    quantity: &'static str,
    values: &[f64],
) -> Result<(), DriverError> {
    if values.len() != names.len() {
        return Err(DriverError::TargetCount {
            quantity,
            expected: names.len(),
            got: values.len(),
        });
    }
    for (name, &value) in names.iter().zip(values) {
        if !value.is_finite() {
            return Err(DriverError::InvalidTarget {
                joint: name.clone(),
                quantity,
                value,
            });
        }
    }
    Ok(())
}

/// Applies the limit policy to finite positions; returns the positions to send and how many
/// were clamped.
pub(crate) fn apply_limits(
    names: &[String],
    ranges: &[JointRange],
    policy: LimitPolicy,
    positions_rad: &[f64],
) -> Result<(Vec<f64>, usize), DriverError> {
    let mut clamped = 0;
    let mut out = Vec::with_capacity(positions_rad.len());
    for ((name, range), &value) in names.iter().zip(ranges).zip(positions_rad) {
        if value < range.min_rad || value > range.max_rad {
            if policy == LimitPolicy::Reject {
                return Err(DriverError::TargetOutOfRange {
                    joint: name.clone(),
                    value_rad: value,
                    min_rad: range.min_rad,
                    max_rad: range.max_rad,
                });
            }
            clamped += 1;
            out.push(value.clamp(range.min_rad, range.max_rad));
        } else {
            out.push(value);
        }
    }
    Ok((out, clamped))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("j{i}")).collect()
    }

    #[test]
    fn soft_start_ends_on_target_and_is_monotone() {
        let ramp = SoftStart {
            duration_s: 0.5,
            rate_hz: 20.0,
        };
        let wps = ramp.waypoints(&[0.0, 1.0], &[1.0, -1.0]);
        assert_eq!(wps.len(), 10);
        assert_eq!(wps.last().unwrap(), &vec![1.0, -1.0]);
        for pair in wps.windows(2) {
            assert!(pair[1][0] >= pair[0][0]);
            assert!(pair[1][1] <= pair[0][1]);
        }
        // Cosine blend: the first step is much smaller than the middle one.
        let first = wps[0][0];
        let middle = wps[5][0] - wps[4][0];
        assert!(first < middle / 3.0, "{first} vs {middle}");
    }

    #[test]
    fn immediate_soft_start_is_one_waypoint() {
        let wps = SoftStart::IMMEDIATE.waypoints(&[0.3], &[0.7]);
        assert_eq!(wps, vec![vec![0.7]]);
    }

    #[test]
    fn soft_start_validation_names_the_key() {
        let bad = SoftStart {
            duration_s: f64::NAN,
            rate_hz: 10.0,
        };
        match bad.validate() {
            Err(DriverError::Config { key, .. }) => assert_eq!(key, "soft_start.duration_s"),
            other => panic!("{other:?}"),
        }
        let bad = SoftStart {
            duration_s: 1.0,
            rate_hz: 0.0,
        };
        assert!(bad.validate().is_err());
        assert!(SoftStart::default().validate().is_ok());
    }

    #[test]
    fn non_finite_targets_are_refused_with_the_joint_name() {
        let n = names(3);
        let t = JointTargets::positions(vec![0.0, f64::INFINITY, 0.0]);
        match check_targets(&n, &t) {
            Err(DriverError::InvalidTarget {
                joint, quantity, ..
            }) => {
                assert_eq!(joint, "j1");
                assert_eq!(quantity, "position");
            }
            other => panic!("{other:?}"),
        }
        let mut t = JointTargets::positions(vec![0.0; 3]);
        t.torques_nm = Some(vec![0.0, 0.0, f64::NAN]);
        assert!(matches!(
            check_targets(&n, &t),
            Err(DriverError::InvalidTarget {
                quantity: "torque",
                ..
            })
        ));
        let t = JointTargets::positions(vec![0.0; 2]);
        assert!(matches!(
            check_targets(&n, &t),
            Err(DriverError::TargetCount {
                expected: 3,
                got: 2,
                ..
            })
        ));
    }

    #[test]
    fn limits_clamp_or_reject() {
        let n = names(2);
        let r = [JointRange {
            min_rad: -1.0,
            max_rad: 1.0,
        }; 2];
        let (out, clamped) = apply_limits(&n, &r, LimitPolicy::Clamp, &[2.0, 0.5]).unwrap();
        assert_eq!(out, vec![1.0, 0.5]);
        assert_eq!(clamped, 1);
        assert!(matches!(
            apply_limits(&n, &r, LimitPolicy::Reject, &[0.0, -1.5]),
            Err(DriverError::TargetOutOfRange { ref joint, .. }) if joint == "j1"
        ));
    }

    #[test]
    fn manual_clock_moves_only_when_slept() {
        let c = ManualClock::new();
        assert_eq!(c.now(), Duration::ZERO);
        c.sleep(Duration::from_millis(20));
        assert_eq!(c.now(), Duration::from_millis(20));
    }

    #[test]
    fn stop_action_parses_from_config_text() {
        #[derive(Deserialize)]
        struct W {
            a: StopAction,
        }
        let w: W = toml::from_str("a = \"damp\"").unwrap();
        assert_eq!(w.a, StopAction::Damp);
    }
}
