//! A mock joint group: hardware that does exactly what it is told, as ros2_control's mock
//! components do, so the daemon can run its whole control path without a bus.
//!
//! Commands are echoed back as the measured state: position = the last commanded position
//! (after the limit policy), velocity = its finite difference over the injected [`Clock`],
//! effort 0. The life cycle, state checks, target checks and limits are the real drivers'
//! (`connect` -> `enable` with a soft start through [`SoftStart::waypoints`] on the clock ->
//! `send_targets` ... -> `hold` / `damp` / `disable` / `stop`). Unlike
//! [`FakeJointGroup`](crate::FakeJointGroup), which records every call for tests, nothing here
//! grows with run time: counters and the last command only, so a daemon can run on it for hours.
//! It never faults (there is no bus to fail).

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crate::error::{DriverError, GroupState};
use crate::joint::{
    Clock, JointGroup, JointRange, JointState, JointTargets, LimitPolicy, SoftStart, StopAction,
    SystemClock, apply_limits, check_targets,
};

/// What a [`MockJointGroup`] has done so far: bounded, whatever the run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MockCounters {
    /// Commands `send_targets` accepted.
    pub commands: u64,
    /// Soft-start waypoints `enable` applied.
    pub soft_start_waypoints: u64,
    /// Joint positions clamped to their range (one per joint and command, waypoints included).
    pub clamped_positions: u64,
    /// Commands and enables refused before anything changed (not finite, wrong count, out of
    /// range under `LimitPolicy::Reject`, wrong state).
    pub refused: u64,
}

#[derive(Debug)]
struct MockInner {
    state: GroupState,
    positions_rad: Vec<f64>,
    velocities_rad_s: Vec<f64>,
    /// Clock time of the last position update (the base of the finite difference).
    moved_at: Option<Duration>,
    last_command: Option<JointTargets>,
    counters: MockCounters,
}

/// A joint group that echoes commands back as state (see the module doc). Clones share the
/// same joints, so a test or a status task can keep a handle while the control loop owns the
/// group.
#[derive(Debug, Clone)]
pub struct MockJointGroup {
    names: Vec<String>,
    ranges: Vec<JointRange>,
    stop_action: StopAction,
    limit_policy: LimitPolicy,
    clock: Arc<dyn Clock>,
    inner: Arc<Mutex<MockInner>>,
}

fn config_err(key: String, message: String) -> DriverError {
    DriverError::Config { key, message }
}

impl MockJointGroup {
    /// A mock of these joints, with one range each (the MJCF's), the stop action the daemon
    /// configured, and the pose the robot "rests" in before `enable` (rad). Limit policy
    /// `Clamp`, the wall clock; see [`with_limit_policy`](Self::with_limit_policy) and
    /// [`with_clock`](Self::with_clock).
    pub fn new(
        names: Vec<String>,
        ranges: Vec<JointRange>,
        stop_action: StopAction,
        initial_positions_rad: Vec<f64>,
    ) -> Result<Self, DriverError> {
        if names.is_empty() {
            return Err(config_err(
                "names".into(),
                "at least one joint is needed".into(),
            ));
        }
        for (key, len) in [
            ("ranges", ranges.len()),
            ("initial_positions_rad", initial_positions_rad.len()),
        ] {
            if len != names.len() {
                return Err(config_err(
                    key.into(),
                    format!("{len} values for {} joints", names.len()),
                ));
            }
        }
        for (i, name) in names.iter().enumerate() {
            if name.is_empty() {
                return Err(config_err(
                    format!("names[{i}]"),
                    "must not be empty".into(),
                ));
            }
            if let Some(k) = names[..i].iter().position(|n| n == name) {
                return Err(config_err(
                    format!("names[{i}]"),
                    format!("`{name}` is already names[{k}]"),
                ));
            }
            let JointRange { min_rad, max_rad } = ranges[i];
            if !(min_rad.is_finite() && max_rad.is_finite() && min_rad < max_rad) {
                return Err(config_err(
                    format!("ranges[{i}]"),
                    format!("`{name}`: need finite min < max, got [{min_rad}, {max_rad}] rad"),
                ));
            }
            if !initial_positions_rad[i].is_finite() {
                return Err(config_err(
                    format!("initial_positions_rad[{i}]"),
                    format!("`{name}`: {} is not finite", initial_positions_rad[i]),
                ));
            }
        }
        let n = names.len();
        Ok(Self {
            names,
            ranges,
            stop_action,
            limit_policy: LimitPolicy::Clamp,
            clock: Arc::new(SystemClock),
            inner: Arc::new(Mutex::new(MockInner {
                state: GroupState::Disconnected,
                positions_rad: initial_positions_rad,
                velocities_rad_s: vec![0.0; n],
                moved_at: None,
                last_command: None,
                counters: MockCounters::default(),
            })),
        })
    }

    /// Uses `policy` for targets outside a joint's range.
    pub fn with_limit_policy(mut self, policy: LimitPolicy) -> Self {
        self.limit_policy = policy;
        self
    }

    /// Uses `clock` for the soft-start waits and the velocity's finite difference.
    pub fn with_clock(mut self, clock: Arc<dyn Clock>) -> Self {
        self.clock = clock;
        self
    }

    /// The counters so far.
    pub fn counters(&self) -> MockCounters {
        self.lock().counters
    }

    /// How many joint positions were clamped to their range so far (the real drivers'
    /// `clamp_count`).
    pub fn clamp_count(&self) -> u64 {
        self.lock().counters.clamped_positions
    }

    /// The last command applied, positions after the limit policy: the last accepted
    /// `send_targets`, or the last soft-start waypoint of `enable` if that came later.
    pub fn last_command(&self) -> Option<JointTargets> {
        self.lock().last_command.clone()
    }

    /// The joint ranges, in joint order.
    pub fn ranges(&self) -> &[JointRange] {
        &self.ranges
    }

    fn lock(&self) -> MutexGuard<'_, MockInner> {
        // A panicking thread must not hide the state from the others.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Counts a refusal and passes it on.
    fn refuse(&self, e: DriverError) -> DriverError {
        self.lock().counters.refused += 1;
        e
    }

    fn require(&self, operation: &'static str, allowed: &[GroupState]) -> Result<(), DriverError> {
        let state = self.lock().state;
        state.require(operation, allowed)
    }

    /// Moves the joints to `targets` (positions already limited) at the clock's present time.
    fn apply(&self, inner: &mut MockInner, targets: JointTargets) {
        let now = self.clock.now();
        let dt_s = inner
            .moved_at
            .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
        for ((v, old), new) in inner
            .velocities_rad_s
            .iter_mut()
            .zip(&inner.positions_rad)
            .zip(&targets.positions_rad)
        {
            // A clock that did not move gives no velocity rather than an infinite one.
            *v = if dt_s > 0.0 { (new - old) / dt_s } else { 0.0 };
        }
        inner.positions_rad.clone_from(&targets.positions_rad);
        inner.moved_at = Some(now);
        inner.last_command = Some(targets);
    }

    /// The joints stop where they are (hold, damp, torque off in the mock's world).
    fn come_to_rest(&self, inner: &mut MockInner, state: GroupState) {
        inner.velocities_rad_s.iter_mut().for_each(|v| *v = 0.0);
        inner.moved_at = Some(self.clock.now());
        inner.state = state;
    }

    fn limited(&self, positions_rad: &[f64]) -> Result<(Vec<f64>, usize), DriverError> {
        apply_limits(&self.names, &self.ranges, self.limit_policy, positions_rad)
    }
}

impl JointGroup for MockJointGroup {
    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn state(&self) -> GroupState {
        self.lock().state
    }

    fn stop_action(&self) -> StopAction {
        self.stop_action
    }

    /// Always succeeds: torque off, joints where they are.
    fn connect(&mut self) -> Result<(), DriverError> {
        let mut inner = self.lock();
        self.come_to_rest(&mut inner, GroupState::Connected);
        Ok(())
    }

    fn enable(
        &mut self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        check_targets(&self.names, first_target).map_err(|e| self.refuse(e))?;
        soft_start.validate().map_err(|e| self.refuse(e))?;
        // Refuse an out-of-range first target before "torque" comes on, as the drivers do.
        self.limited(&first_target.positions_rad)
            .map_err(|e| self.refuse(e))?;
        self.require("enable", &GroupState::CONNECTED)
            .map_err(|e| self.refuse(e))?;
        // The ramp starts from the measured pose, clamped into range like the drivers' hold.
        let from: Vec<f64> = {
            let mut inner = self.lock();
            inner.state = GroupState::Enabled;
            inner
                .positions_rad
                .iter()
                .zip(&self.ranges)
                .map(|(p, r)| p.clamp(r.min_rad, r.max_rad))
                .collect()
        };
        let waypoints = soft_start.waypoints(&from, &first_target.positions_rad);
        let last = waypoints.len().saturating_sub(1);
        for (k, wp) in waypoints.into_iter().enumerate() {
            let (positions_rad, clamped) = self.limited(&wp)?;
            {
                let mut inner = self.lock();
                inner.counters.soft_start_waypoints += 1;
                inner.counters.clamped_positions += clamped as u64;
                self.apply(&mut inner, JointTargets::positions(positions_rad));
            }
            // Not under the lock: a wall-clock sleep must not block the handles.
            if k < last {
                self.clock.sleep(soft_start.period());
            }
        }
        Ok(())
    }

    fn send_targets(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        check_targets(&self.names, targets).map_err(|e| self.refuse(e))?;
        self.require("send targets", &[GroupState::Enabled, GroupState::Holding])
            .map_err(|e| self.refuse(e))?;
        let (positions_rad, clamped) = self
            .limited(&targets.positions_rad)
            .map_err(|e| self.refuse(e))?;
        let mut inner = self.lock();
        inner.counters.commands += 1;
        inner.counters.clamped_positions += clamped as u64;
        self.apply(
            &mut inner,
            JointTargets {
                positions_rad,
                velocities_rad_s: targets.velocities_rad_s.clone(),
                torques_nm: targets.torques_nm.clone(),
            },
        );
        inner.state = GroupState::Enabled;
        Ok(())
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        self.require("read state", &GroupState::CONNECTED)?;
        let inner = self.lock();
        Ok(JointState {
            positions_rad: inner.positions_rad.clone(),
            velocities_rad_s: inner.velocities_rad_s.clone(),
            efforts_nm: vec![0.0; self.names.len()],
        })
    }

    fn hold(&mut self) -> Result<(), DriverError> {
        self.require("hold", &GroupState::CONNECTED)?;
        let mut inner = self.lock();
        self.come_to_rest(&mut inner, GroupState::Holding);
        Ok(())
    }

    fn damp(&mut self) -> Result<(), DriverError> {
        self.require("damp", &GroupState::CONNECTED)?;
        let mut inner = self.lock();
        self.come_to_rest(&mut inner, GroupState::Damping);
        Ok(())
    }

    /// Torque off; before `connect` there is nothing to turn off and it is a no-op (as the
    /// Dynamixel driver without an open bus), so a stop is always safe to call.
    fn disable(&mut self) -> Result<(), DriverError> {
        let mut inner = self.lock();
        if inner.state != GroupState::Disconnected {
            self.come_to_rest(&mut inner, GroupState::Connected);
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::joint::ManualClock;

    fn mock(clock: &ManualClock) -> MockJointGroup {
        let range = JointRange {
            min_rad: -1.0,
            max_rad: 1.0,
        };
        MockJointGroup::new(
            vec!["hip".into(), "knee".into()],
            vec![range; 2],
            StopAction::Hold,
            vec![0.2, -0.4],
        )
        .unwrap()
        .with_clock(Arc::new(clock.clone()))
    }

    fn enabled(clock: &ManualClock) -> MockJointGroup {
        let mut g = mock(clock);
        g.connect().unwrap();
        g.enable(
            &JointTargets::positions(vec![0.0, 0.0]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        g
    }

    #[test]
    fn commands_are_echoed_with_a_finite_difference_velocity() {
        let clock = ManualClock::new();
        let mut g = enabled(&clock);
        clock.advance(Duration::from_millis(10));
        g.send_targets(&JointTargets::positions(vec![0.05, -0.02]))
            .unwrap();
        let s = g.read_state().unwrap();
        assert_eq!(s.positions_rad, vec![0.05, -0.02]);
        assert!((s.velocities_rad_s[0] - 5.0).abs() < 1e-9, "{s:?}");
        assert!((s.velocities_rad_s[1] + 2.0).abs() < 1e-9, "{s:?}");
        assert_eq!(s.efforts_nm, vec![0.0, 0.0]);
        // Same instant: no infinite velocity.
        g.send_targets(&JointTargets::positions(vec![0.1, 0.0]))
            .unwrap();
        assert_eq!(g.read_state().unwrap().velocities_rad_s, vec![0.0, 0.0]);
    }

    #[test]
    fn enable_ramps_from_the_rest_pose_on_the_clock() {
        let clock = ManualClock::new();
        let mut g = mock(&clock);
        assert!(matches!(
            g.enable(
                &JointTargets::positions(vec![0.0; 2]),
                &SoftStart::IMMEDIATE
            ),
            Err(DriverError::NotEnabled { .. })
        ));
        g.connect().unwrap();
        assert_eq!(g.read_state().unwrap().positions_rad, vec![0.2, -0.4]);
        let soft = SoftStart {
            duration_s: 0.2,
            rate_hz: 50.0,
        };
        g.enable(&JointTargets::positions(vec![0.6, 0.6]), &soft)
            .unwrap();
        assert_eq!(g.state(), GroupState::Enabled);
        let c = g.counters();
        assert_eq!(c.soft_start_waypoints, 10);
        assert_eq!(c.refused, 1);
        // 9 sleeps of 20 ms between 10 waypoints.
        assert_eq!(clock.now(), Duration::from_millis(180));
        assert_eq!(g.last_command().unwrap().positions_rad, vec![0.6, 0.6]);
        // The last step of the cosine ramp, 0.9 -> 1.0 of the way, over one 20 ms period:
        // slow (the mean is 0.4 rad / 0.18 s = 2.2 rad/s).
        let blend = |s: f64| 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
        let want = 0.4 * (blend(1.0) - blend(0.9)) / 0.02;
        let v = g.read_state().unwrap().velocities_rad_s[0];
        assert!((v - want).abs() < 1e-9, "{v} vs {want}");
        assert!(want < 0.5);
    }

    #[test]
    fn limits_clamp_and_count_or_reject() {
        let clock = ManualClock::new();
        let mut g = enabled(&clock);
        g.send_targets(&JointTargets::positions(vec![3.0, -0.5]))
            .unwrap();
        assert_eq!(g.read_state().unwrap().positions_rad, vec![1.0, -0.5]);
        assert_eq!(g.clamp_count(), 1);
        let mut g = g.with_limit_policy(LimitPolicy::Reject);
        assert!(matches!(
            g.send_targets(&JointTargets::positions(vec![0.0, -2.0])),
            Err(DriverError::TargetOutOfRange { ref joint, .. }) if joint == "knee"
        ));
        // Refused: the previous command stands.
        assert_eq!(g.read_state().unwrap().positions_rad, vec![1.0, -0.5]);
        let mut nan = JointTargets::positions(vec![0.0, 0.0]);
        nan.torques_nm = Some(vec![f64::NAN, 0.0]);
        assert!(matches!(
            g.send_targets(&nan),
            Err(DriverError::InvalidTarget {
                quantity: "torque",
                ..
            })
        ));
        let c = g.counters();
        assert_eq!((c.commands, c.refused), (1, 2));
    }

    #[test]
    fn life_cycle_and_state_checks() {
        let clock = ManualClock::new();
        let mut g = mock(&clock);
        let t = JointTargets::positions(vec![0.0, 0.0]);
        assert!(matches!(
            g.read_state(),
            Err(DriverError::NotEnabled { .. })
        ));
        // A stop before connect is harmless.
        g.disable().unwrap();
        assert_eq!(g.state(), GroupState::Disconnected);
        g.connect().unwrap();
        assert!(g.send_targets(&t).is_err());
        g.enable(&t, &SoftStart::IMMEDIATE).unwrap();
        clock.advance(Duration::from_millis(10));
        g.send_targets(&JointTargets::positions(vec![0.1, 0.1]))
            .unwrap();
        g.hold().unwrap();
        assert_eq!(g.state(), GroupState::Holding);
        assert_eq!(g.read_state().unwrap().velocities_rad_s, vec![0.0, 0.0]);
        // Holding accepts targets (and is Enabled again), damping does not.
        g.send_targets(&t).unwrap();
        assert_eq!(g.state(), GroupState::Enabled);
        g.damp().unwrap();
        assert!(matches!(
            g.send_targets(&t),
            Err(DriverError::NotEnabled {
                state: GroupState::Damping,
                ..
            })
        ));
        // Stop follows the stop action (Hold).
        g.stop().unwrap();
        assert_eq!(g.state(), GroupState::Holding);
        g.disable().unwrap();
        assert_eq!(g.state(), GroupState::Connected);
        assert_eq!(g.read_state().unwrap().positions_rad, vec![0.0, 0.0]);
    }

    #[test]
    fn memory_stays_bounded_over_a_long_run() {
        let clock = ManualClock::new();
        let mut g = enabled(&clock);
        let handle = g.clone();
        for k in 0..100_000u32 {
            clock.advance(Duration::from_millis(2));
            let p = 0.5 * (f64::from(k) * 0.001).sin();
            g.send_targets(&JointTargets::positions(vec![p, -p]))
                .unwrap();
        }
        let c = handle.counters();
        assert_eq!(c.commands, 100_000);
        // The only per-command record is the last one.
        let last = handle.last_command().unwrap();
        let p = 0.5 * (99_999.0f64 * 0.001).sin();
        assert_eq!(last.positions_rad, vec![p, -p]);
    }

    #[test]
    fn constructor_names_the_bad_key() {
        let r = JointRange {
            min_rad: -1.0,
            max_rad: 1.0,
        };
        let bad =
            |names: Vec<&str>, ranges: Vec<JointRange>, init: Vec<f64>| match MockJointGroup::new(
                names.into_iter().map(String::from).collect(),
                ranges,
                StopAction::DisableTorque,
                init,
            ) {
                Err(DriverError::Config { key, .. }) => key,
                other => panic!("{other:?}"),
            };
        assert_eq!(bad(vec!["a", "b"], vec![r], vec![0.0; 2]), "ranges");
        assert_eq!(bad(vec!["a", "a"], vec![r; 2], vec![0.0; 2]), "names[1]");
        let flipped = JointRange {
            min_rad: 1.0,
            max_rad: -1.0,
        };
        assert_eq!(
            bad(vec!["a", "b"], vec![r, flipped], vec![0.0; 2]),
            "ranges[1]"
        );
        assert_eq!(
            bad(vec!["a"], vec![r], vec![f64::NAN]),
            "initial_positions_rad[0]"
        );
    }

    #[test]
    fn mock_is_send_and_object_safe() {
        fn assert_send<T: Send>() {}
        assert_send::<MockJointGroup>();
        let clock = ManualClock::new();
        let g: Box<dyn JointGroup> = Box::new(mock(&clock));
        assert_eq!(g.joint_names().len(), 2);
    }
}
