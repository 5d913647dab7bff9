//! A recording fake joint group, shipped in the library so the daemon's control loop and
//! supervisor can be tested without a bus (openrr's habit).
//!
//! It records every call with its values, follows targets instantly (state = last target),
//! runs the real drivers' [`Lifecycle`] (state checks, target checks, faults), and can be
//! scripted to fail a given operation once or on its n-th call.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use crate::error::{DriverError, GroupState};
use crate::joint::{Clock, JointGroup, JointState, JointTargets, SoftStart, StopAction};
use crate::lifecycle::{GroupBus, Lifecycle};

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

/// The bus half of a [`FakeJointGroup`]: the record, the scripted failures, the pose.
#[derive(Debug)]
struct FakeBus {
    names: Vec<String>,
    stop_action: StopAction,
    calls: Vec<JointGroupCall>,
    failures: VecDeque<ScriptedFailure>,
    positions_rad: Vec<f64>,
}

impl FakeBus {
    fn record(&mut self, op: FakeOperation, call: JointGroupCall) -> Result<(), DriverError> {
        self.calls.push(call);
        let due = self
            .failures
            .iter()
            .position(|f| f.operation == op && f.nth <= 1);
        for f in self.failures.iter_mut() {
            if f.operation == op && f.nth > 1 {
                f.nth -= 1;
            }
        }
        match due.and_then(|pos| self.failures.remove(pos)) {
            Some(failure) => Err(DriverError::ServoNotResponding {
                joint: failure.joint,
                servo_id: 0,
                operation: "a scripted fake failure",
            }),
            None => Ok(()),
        }
    }
}

impl GroupBus for FakeBus {
    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn stop_action(&self) -> StopAction {
        self.stop_action
    }

    fn connect(&mut self) -> Result<(), DriverError> {
        self.record(FakeOperation::Connect, JointGroupCall::Connect)
    }

    fn torque_on(&mut self, _from: GroupState) -> Result<Vec<f64>, DriverError> {
        Ok(self.positions_rad.clone())
    }

    /// No ramp: the enable is recorded as one call and the joints are at the target at once.
    fn ramp(
        &mut self,
        _from_rad: &[f64],
        first_target: &JointTargets,
        soft_start: &SoftStart,
        _clock: &dyn Clock,
    ) -> Result<(), DriverError> {
        self.record(
            FakeOperation::Enable,
            JointGroupCall::Enable {
                first_target: first_target.clone(),
                soft_start: *soft_start,
            },
        )?;
        self.positions_rad = first_target.positions_rad.clone();
        Ok(())
    }

    fn send(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        self.record(
            FakeOperation::SendTargets,
            JointGroupCall::SendTargets(targets.clone()),
        )?;
        self.positions_rad = targets.positions_rad.clone();
        Ok(())
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        self.record(FakeOperation::ReadState, JointGroupCall::ReadState)?;
        let n = self.positions_rad.len();
        Ok(JointState {
            positions_rad: self.positions_rad.clone(),
            velocities_rad_s: vec![0.0; n],
            efforts_nm: vec![0.0; n],
        })
    }

    fn hold(&mut self, _from: GroupState) -> Result<(), DriverError> {
        self.record(FakeOperation::Hold, JointGroupCall::Hold)
    }

    fn damp(&mut self, _from: GroupState) -> Result<(), DriverError> {
        self.record(FakeOperation::Damp, JointGroupCall::Damp)
    }

    fn disable(&mut self) -> Result<(), DriverError> {
        self.record(FakeOperation::Disable, JointGroupCall::Disable)
    }

    /// A scripted failure stands for a bus that is gone: the stop after it reaches nothing
    /// and is not recorded.
    fn fault_stop(&mut self, _action: StopAction) -> Result<(), DriverError> {
        Ok(())
    }
}

/// A joint group that records every call, under the drivers' own [`Lifecycle`]. Clones share
/// the same group and record, so a test can keep one handle while the code under test owns
/// another.
#[derive(Debug, Clone)]
pub struct FakeJointGroup {
    names: Vec<String>,
    inner: Arc<Mutex<Lifecycle<FakeBus>>>,
}

impl FakeJointGroup {
    /// A fake with these joints, all at 0 rad, stop action `DisableTorque`.
    pub fn new(names: Vec<String>) -> Self {
        let bus = FakeBus {
            positions_rad: vec![0.0; names.len()],
            names: names.clone(),
            stop_action: StopAction::DisableTorque,
            calls: Vec::new(),
            failures: VecDeque::new(),
        };
        Self {
            names,
            inner: Arc::new(Mutex::new(Lifecycle::from_bus(bus))),
        }
    }

    /// Sets the stop action reported by the fake (and used on scripted faults).
    pub fn with_stop_action(self, action: StopAction) -> Self {
        self.lock().bus_mut().stop_action = action;
        self
    }

    /// Sets the measured positions (the pose the soft start starts from).
    pub fn set_positions(&self, positions_rad: Vec<f64>) {
        self.lock().bus_mut().positions_rad = positions_rad;
    }

    /// Scripts a failure.
    pub fn fail(&self, failure: ScriptedFailure) {
        self.lock().bus_mut().failures.push_back(failure);
    }

    /// Every call so far, in order.
    pub fn calls(&self) -> Vec<JointGroupCall> {
        self.lock().bus().calls.clone()
    }

    /// Forgets the recorded calls.
    pub fn clear_calls(&self) {
        self.lock().bus_mut().calls.clear();
    }

    fn lock(&self) -> MutexGuard<'_, Lifecycle<FakeBus>> {
        // A panicking test thread must not hide the record from the others.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl JointGroup for FakeJointGroup {
    fn joint_names(&self) -> &[String] {
        &self.names
    }

    fn state(&self) -> GroupState {
        self.lock().state()
    }

    fn stop_action(&self) -> StopAction {
        self.lock().stop_action()
    }

    fn connect(&mut self) -> Result<(), DriverError> {
        self.lock().connect()
    }

    fn enable(
        &mut self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        self.lock().enable(first_target, soft_start)
    }

    fn send_targets(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        self.lock().send_targets(targets)
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        self.lock().read_state()
    }

    fn hold(&mut self) -> Result<(), DriverError> {
        self.lock().hold()
    }

    fn damp(&mut self) -> Result<(), DriverError> {
        self.lock().damp()
    }

    fn disable(&mut self) -> Result<(), DriverError> {
        self.lock().disable()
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
        // Faulted: targets and enable are refused until connect, as on a real bus.
        assert!(matches!(
            g.send_targets(&t),
            Err(DriverError::NotEnabled { .. })
        ));
        assert!(matches!(
            g.enable(&t, &SoftStart::IMMEDIATE),
            Err(DriverError::NotEnabled {
                state: GroupState::Faulted,
                ..
            })
        ));
        g.connect().unwrap();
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
