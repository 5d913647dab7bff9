//! A recording fake joint group, shipped in the library so the daemon's control loop and
//! supervisor can be tested without a bus (openrr's habit).
//!
//! It records every call with its values, follows targets instantly (state = last target),
//! applies the same target checks as the real drivers, and can be scripted to fail a given
//! operation once or from its n-th call on.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use crate::error::{DriverError, GroupState};
use crate::joint::{JointGroup, JointState, JointTargets, SoftStart, StopAction, check_targets};

/// One recorded call on a [`FakeJointGroup`].
#[derive(Debug, Clone, PartialEq)]
pub enum JointGroupCall {
    Connect,
    Enable {
        first_target: JointTargets,
        soft_start: SoftStart,
    },
    SendTargets(JointTargets),
    ReadState,
    Hold,
    Damp,
    Disable,
}

/// Which operation a scripted failure applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FakeOperation {
    Connect,
    Enable,
    SendTargets,
    ReadState,
    Hold,
    Damp,
    Disable,
}

/// A failure to inject: `operation` fails on its `nth` call from now (1 = next call).
#[derive(Debug, Clone)]
pub struct ScriptedFailure {
    pub operation: FakeOperation,
    pub nth: usize,
    /// The joint named in the returned `ServoNotResponding` error.
    pub joint: String,
}

#[derive(Debug)]
struct FakeInner {
    calls: Vec<JointGroupCall>,
    failures: VecDeque<ScriptedFailure>,
    state: GroupState,
    positions_rad: Vec<f64>,
}

/// A joint group that records every call. Clones share the same record, so a test can keep
/// one handle while the code under test owns another.
#[derive(Debug, Clone)]
pub struct FakeJointGroup {
    names: Vec<String>,
    stop_action: StopAction,
    inner: Arc<Mutex<FakeInner>>,
}

impl FakeJointGroup {
    /// A fake with these joints, all at 0 rad, stop action `DisableTorque`.
    pub fn new(names: Vec<String>) -> Self {
        let n = names.len();
        Self {
            names,
            stop_action: StopAction::DisableTorque,
            inner: Arc::new(Mutex::new(FakeInner {
                calls: Vec::new(),
                failures: VecDeque::new(),
                state: GroupState::Disconnected,
                positions_rad: vec![0.0; n],
            })),
        }
    }

    /// Sets the stop action reported by the fake (and used on scripted faults).
    pub fn with_stop_action(mut self, action: StopAction) -> Self {
        self.stop_action = action;
        self
    }

    /// Sets the measured positions (the pose the soft start starts from).
    pub fn set_positions(&self, positions_rad: Vec<f64>) {
        self.lock().positions_rad = positions_rad;
    }

    /// Scripts a failure.
    pub fn fail(&self, failure: ScriptedFailure) {
        self.lock().failures.push_back(failure);
    }

    /// Every call so far, in order.
    pub fn calls(&self) -> Vec<JointGroupCall> {
        self.lock().calls.clone()
    }

    /// Forgets the recorded calls.
    pub fn clear_calls(&self) {
        self.lock().calls.clear();
    }

    fn lock(&self) -> MutexGuard<'_, FakeInner> {
        // A panicking test thread must not hide the record from the others.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn record(&self, op: FakeOperation, call: JointGroupCall) -> Result<(), DriverError> {
        let mut inner = self.lock();
        inner.calls.push(call);
        let due = inner
            .failures
            .iter()
            .position(|f| f.operation == op && f.nth <= 1);
        for f in inner.failures.iter_mut() {
            if f.operation == op && f.nth > 1 {
                f.nth -= 1;
            }
        }
        if let Some(failure) = due.and_then(|pos| inner.failures.remove(pos)) {
            inner.state = GroupState::Faulted;
            return Err(DriverError::ServoNotResponding {
                joint: failure.joint,
                servo_id: 0,
                operation: "a scripted fake failure",
            });
        }
        Ok(())
    }

    fn require(&self, operation: &'static str, allowed: &[GroupState]) -> Result<(), DriverError> {
        let state = self.lock().state;
        if allowed.contains(&state) {
            Ok(())
        } else {
            Err(DriverError::NotEnabled { operation, state })
        }
    }
}

impl JointGroup for FakeJointGroup {
    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn state(&self) -> GroupState {
        self.lock().state
    }

    fn stop_action(&self) -> StopAction {
        self.stop_action
    }

    fn connect(&mut self) -> Result<(), DriverError> {
        self.record(FakeOperation::Connect, JointGroupCall::Connect)?;
        self.lock().state = GroupState::Connected;
        Ok(())
    }

    fn enable(
        &mut self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        check_targets(&self.names, first_target)?;
        soft_start.validate()?;
        self.require(
            "enable",
            &[
                GroupState::Connected,
                GroupState::Enabled,
                GroupState::Holding,
                GroupState::Damping,
                GroupState::Faulted,
            ],
        )?;
        self.record(
            FakeOperation::Enable,
            JointGroupCall::Enable {
                first_target: first_target.clone(),
                soft_start: *soft_start,
            },
        )?;
        let mut inner = self.lock();
        inner.positions_rad = first_target.positions_rad.clone();
        inner.state = GroupState::Enabled;
        Ok(())
    }

    fn send_targets(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        check_targets(&self.names, targets)?;
        self.require("send targets", &[GroupState::Enabled, GroupState::Holding])?;
        self.record(
            FakeOperation::SendTargets,
            JointGroupCall::SendTargets(targets.clone()),
        )?;
        let mut inner = self.lock();
        inner.positions_rad = targets.positions_rad.clone();
        inner.state = GroupState::Enabled;
        Ok(())
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        self.require(
            "read state",
            &[
                GroupState::Connected,
                GroupState::Enabled,
                GroupState::Holding,
                GroupState::Damping,
            ],
        )?;
        self.record(FakeOperation::ReadState, JointGroupCall::ReadState)?;
        let inner = self.lock();
        let n = inner.positions_rad.len();
        Ok(JointState {
            positions_rad: inner.positions_rad.clone(),
            velocities_rad_s: vec![0.0; n],
            efforts_nm: vec![0.0; n],
        })
    }

    fn hold(&mut self) -> Result<(), DriverError> {
        self.record(FakeOperation::Hold, JointGroupCall::Hold)?;
        self.lock().state = GroupState::Holding;
        Ok(())
    }

    fn damp(&mut self) -> Result<(), DriverError> {
        self.record(FakeOperation::Damp, JointGroupCall::Damp)?;
        self.lock().state = GroupState::Damping;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), DriverError> {
        self.record(FakeOperation::Disable, JointGroupCall::Disable)?;
        self.lock().state = GroupState::Connected;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn fake() -> FakeJointGroup {
        FakeJointGroup::new(vec!["a".into(), "b".into()])
    }

    #[test]
    fn records_every_call_with_values() {
        let mut g = fake();
        let handle = g.clone();
        g.connect().unwrap();
        let first = JointTargets::positions(vec![0.1, 0.2]);
        g.enable(&first, &SoftStart::IMMEDIATE).unwrap();
        g.send_targets(&JointTargets::positions(vec![0.3, 0.4]))
            .unwrap();
        let s = g.read_state().unwrap();
        assert_eq!(s.positions_rad, vec![0.3, 0.4]);
        g.stop().unwrap();
        assert_eq!(
            handle.calls(),
            vec![
                JointGroupCall::Connect,
                JointGroupCall::Enable {
                    first_target: first,
                    soft_start: SoftStart::IMMEDIATE
                },
                JointGroupCall::SendTargets(JointTargets::positions(vec![0.3, 0.4])),
                JointGroupCall::ReadState,
                JointGroupCall::Disable,
            ]
        );
        assert_eq!(handle.state(), GroupState::Connected);
    }

    #[test]
    fn scripted_failure_fires_on_the_nth_call_only() {
        let mut g = fake();
        g.connect().unwrap();
        g.enable(
            &JointTargets::positions(vec![0.0; 2]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        g.fail(ScriptedFailure {
            operation: FakeOperation::SendTargets,
            nth: 2,
            joint: "b".into(),
        });
        let t = JointTargets::positions(vec![0.0; 2]);
        g.send_targets(&t).unwrap();
        match g.send_targets(&t) {
            Err(DriverError::ServoNotResponding { joint, .. }) => assert_eq!(joint, "b"),
            other => panic!("{other:?}"),
        }
        assert_eq!(g.state(), GroupState::Faulted);
        // Faulted: targets are refused until enable.
        assert!(matches!(
            g.send_targets(&t),
            Err(DriverError::NotEnabled { .. })
        ));
        g.enable(&t, &SoftStart::IMMEDIATE).unwrap();
        g.send_targets(&t).unwrap();
    }

    #[test]
    fn nan_is_refused_and_not_recorded() {
        let mut g = fake();
        g.connect().unwrap();
        g.enable(
            &JointTargets::positions(vec![0.0; 2]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        g.clear_calls();
        assert!(
            g.send_targets(&JointTargets::positions(vec![f64::NAN, 0.0]))
                .is_err()
        );
        assert!(g.calls().is_empty());
    }

    #[test]
    fn stop_follows_the_stop_action() {
        let mut g = fake().with_stop_action(StopAction::Damp);
        g.connect().unwrap();
        g.stop().unwrap();
        assert_eq!(g.calls().last(), Some(&JointGroupCall::Damp));
        assert_eq!(g.state(), GroupState::Damping);
    }

    #[test]
    fn the_trait_is_object_safe() {
        let mut groups: Vec<Box<dyn JointGroup>> = vec![Box::new(fake()), Box::new(fake())];
        for g in &mut groups {
            g.connect().unwrap();
            assert_eq!(g.joint_names().len(), 2);
        }
    }

    #[test]
    fn fake_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<FakeJointGroup>();
    }
}
