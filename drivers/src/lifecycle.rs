//! The joint-group life cycle, written once: [`Lifecycle`] owns the state machine, the
//! state checks, the target checks, fault handling, `stop` and the stop on drop, over a
//! [`GroupBus`] that only knows how to talk to its hardware.
//!
//! | operation | allowed in | then | a bus fault |
//! |---|---|---|---|
//! | `connect` | any | Connected | stop action (torque off), [`GroupBus::FAILED_CONNECT`] |
//! | `enable` | Connected, Enabled, Holding, Damping | Enabled | stop action, Faulted |
//! | `send_targets` | Enabled, Holding | Enabled | stop action, Faulted |
//! | `read_state`, `refresh` | Connected, Enabled, Holding, Damping | unchanged | stop action, Faulted |
//! | `hold` / `damp` | Connected, Enabled, Holding, Damping | Holding / Damping | stop action, Faulted |
//! | `disable` | any (before `connect`: nothing to do) | Connected (Faulted stays Faulted) | Faulted |
//!
//! "Stop action" after a fault is the configured one while torque may be on (Enabled,
//! Holding, Damping) and torque off otherwise, sent best effort ([`GroupBus::fault_stop`]): the
//! bus may be what failed, so its own error is dropped and the original one returned. A
//! refusal ([`DriverError::is_refusal`]) is not a fault: nothing was sent, the state stays.
//! Faulted is left only by `connect` (the start-up checks again), so `disable` after a fault
//! turns torque off but keeps the group Faulted.

use std::sync::Arc;

use crate::error::{DriverError, GroupState};
use crate::joint::{
    Clock, JointGroup, JointState, JointTargets, SoftStart, StopAction, SystemClock, check_targets,
};

/// The bus-specific half of a joint group: the bytes of every operation, no state machine.
///
/// [`Lifecycle`] calls each method only in a state that allows it, after the targets were
/// checked (one finite value per joint), and handles every error it returns. Methods that
/// depend on where the group comes from get the present state (`from`).
pub trait GroupBus: Send {
    /// The state a failed `connect` leaves: `Faulted` (the bus may be half set up), or
    /// `Disconnected` for a bus whose failed connect closes it again.
    const FAILED_CONNECT: GroupState = GroupState::Faulted;

    /// Joint names, in the order of every target and state vector.
    fn joint_names(&self) -> &[String];

    /// What `stop`, a fault and dropping the group do.
    fn stop_action(&self) -> StopAction;

    /// Opens the bus and runs the start-up checks; torque stays off.
    fn connect(&mut self) -> Result<(), DriverError>;

    /// Bus-specific refusals of an `enable`, before anything is sent (a first target out of
    /// range under `LimitPolicy::Reject`, a soft start too slow for a watchdog). Default: none.
    fn check_enable(
        &self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        let _ = (first_target, soft_start);
        Ok(())
    }

    /// Torque on holding the measured position; returns the pose (rad, joint order) the soft
    /// start ramps from.
    fn torque_on(&mut self, from: GroupState) -> Result<Vec<f64>, DriverError>;

    /// The soft start from `from_rad` to `first_target`, torque already on. Default: every
    /// waypoint through [`send`](Self::send), `clock` sleeping between them.
    fn ramp(
        &mut self,
        from_rad: &[f64],
        first_target: &JointTargets,
        soft_start: &SoftStart,
        clock: &dyn Clock,
    ) -> Result<(), DriverError> {
        let waypoints = soft_start.waypoints(from_rad, &first_target.positions_rad);
        let last = waypoints.len().saturating_sub(1);
        for (k, waypoint) in waypoints.into_iter().enumerate() {
            let targets = JointTargets::positions(waypoint);
            // A measured pose is bus data: a non-finite one must not go out as a goal.
            check_targets(self.joint_names(), &targets)?;
            self.send(&targets)?;
            if k < last {
                clock.sleep(soft_start.period());
            }
        }
        Ok(())
    }

    /// Sends one command (finite, one value per joint: checked); applies the limit policy.
    fn send(&mut self, targets: &JointTargets) -> Result<(), DriverError>;

    /// Reads the present state of every joint.
    fn read_state(&mut self) -> Result<JointState, DriverError>;

    /// Holds the present position with torque on.
    fn hold(&mut self, from: GroupState) -> Result<(), DriverError>;

    /// Damps: the joints resist motion without holding a pose.
    fn damp(&mut self, from: GroupState) -> Result<(), DriverError>;

    /// Torque off.
    fn disable(&mut self) -> Result<(), DriverError>;

    /// Keeps the safe state `state` alive on a tick with nothing to send (see
    /// [`JointGroup::refresh`]). Default: nothing to do.
    fn refresh(&mut self, state: GroupState) -> Result<(), DriverError> {
        let _ = state;
        Ok(())
    }

    /// Performs `action` after a fault: what still reaches a bus that may have failed
    /// (broadcasts, no waiting for replies). Its error is dropped by the caller.
    fn fault_stop(&mut self, action: StopAction) -> Result<(), DriverError>;

    /// See [`JointGroup::set_gain_override`]. Default: refused, no gains travel with commands.
    fn set_gain_override(&mut self, kp: Option<f64>, kd: Option<f64>) -> Result<(), DriverError> {
        let _ = (kp, kd);
        Err(DriverError::Config {
            key: "driver.kp / driver.kd".into(),
            message: "this driver sends no gains with its commands".into(),
        })
    }
}

/// A [`JointGroup`] over any [`GroupBus`]: the one life cycle of every driver (see the
/// module doc for its table). Drivers name their instance, e.g.
/// [`MitMotorGroup<T>`](crate::can::MitMotorGroup) is `Lifecycle<MitBus<T>>`.
#[derive(Debug)]
pub struct Lifecycle<B: GroupBus> {
    bus: B,
    state: GroupState,
    clock: Arc<dyn Clock>,
}

impl<B: GroupBus> Lifecycle<B> {
    /// A disconnected group on `bus`, soft starts on the wall clock.
    pub fn from_bus(bus: B) -> Self {
        Self {
            bus,
            state: GroupState::Disconnected,
            clock: Arc::new(SystemClock),
        }
    }

    /// Uses `clock` for the soft-start waits.
    pub fn with_clock(mut self, clock: Arc<dyn Clock>) -> Self {
        self.clock = clock;
        self
    }

    pub(crate) fn bus(&self) -> &B {
        &self.bus
    }

    pub(crate) fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    fn torque_may_be_on(&self) -> bool {
        matches!(
            self.state,
            GroupState::Enabled | GroupState::Holding | GroupState::Damping
        )
    }

    /// A fault: the stop action best effort (torque off if torque was off), Faulted; the
    /// original error back. A refusal passes through untouched.
    fn fault(&mut self, error: DriverError) -> DriverError {
        if error.is_refusal() {
            return error;
        }
        let action = if self.torque_may_be_on() {
            self.bus.stop_action()
        } else {
            StopAction::DisableTorque
        };
        // The bus may be what failed: the error that matters is the one being returned.
        let _ = self.bus.fault_stop(action);
        self.state = GroupState::Faulted;
        error
    }

    /// One bus operation under the life cycle: refused unless the state is in `allowed`,
    /// `next` of the state on success, a fault on a bus error. For driver-specific
    /// operations (e.g. the MIT group's set zero).
    pub(crate) fn operate<R>(
        &mut self,
        operation: &'static str,
        allowed: &[GroupState],
        run: impl FnOnce(&mut B, GroupState) -> Result<R, DriverError>,
        next: impl FnOnce(GroupState) -> GroupState,
    ) -> Result<R, DriverError> {
        self.state.require(operation, allowed)?;
        match run(&mut self.bus, self.state) {
            Ok(r) => {
                self.state = next(self.state);
                Ok(r)
            }
            Err(e) => Err(self.fault(e)),
        }
    }
}

impl<B: GroupBus> JointGroup for Lifecycle<B> {
    fn joint_names(&self) -> &[String] {
        self.bus.joint_names()
    }

    fn state(&self) -> GroupState {
        self.state
    }

    fn stop_action(&self) -> StopAction {
        self.bus.stop_action()
    }

    /// Also after a fault (it is the way out of Faulted): the start-up checks again.
    fn connect(&mut self) -> Result<(), DriverError> {
        self.state = GroupState::Disconnected;
        match self.bus.connect() {
            Ok(()) => {
                self.state = GroupState::Connected;
                Ok(())
            }
            Err(e) if e.is_refusal() => Err(e),
            Err(e) => {
                let e = self.fault(e);
                self.state = B::FAILED_CONNECT;
                Err(e)
            }
        }
    }

    fn enable(
        &mut self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        check_targets(self.bus.joint_names(), first_target)?;
        soft_start.validate()?;
        self.bus.check_enable(first_target, soft_start)?;
        self.state.require("enable", &GroupState::CONNECTED)?;
        let from = match self.bus.torque_on(self.state) {
            Ok(from) => from,
            Err(e) => return Err(self.fault(e)),
        };
        self.state = GroupState::Enabled;
        let ramp = self
            .bus
            .ramp(&from, first_target, soft_start, self.clock.as_ref());
        ramp.map_err(|e| self.fault(e))
    }

    fn send_targets(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        check_targets(self.bus.joint_names(), targets)?;
        self.operate(
            "send targets",
            &[GroupState::Enabled, GroupState::Holding],
            |bus, _| bus.send(targets),
            |_| GroupState::Enabled,
        )
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        self.operate(
            "read state",
            &GroupState::CONNECTED,
            |bus, _| bus.read_state(),
            |s| s,
        )
    }

    fn hold(&mut self) -> Result<(), DriverError> {
        self.operate(
            "hold",
            &GroupState::CONNECTED,
            |bus, from| bus.hold(from),
            |_| GroupState::Holding,
        )
    }

    fn damp(&mut self) -> Result<(), DriverError> {
        self.operate(
            "damp",
            &GroupState::CONNECTED,
            |bus, from| bus.damp(from),
            |_| GroupState::Damping,
        )
    }

    /// Torque off in any state, so a stop is always safe to call; before `connect` nothing
    /// was opened and there is nothing to turn off.
    fn disable(&mut self) -> Result<(), DriverError> {
        if self.state == GroupState::Disconnected {
            return Ok(());
        }
        match self.bus.disable() {
            Ok(()) => {
                if self.state != GroupState::Faulted {
                    self.state = GroupState::Connected;
                }
                Ok(())
            }
            Err(e) => {
                // The torque-off was the best effort; nothing safer is left to send.
                if !e.is_refusal() {
                    self.state = GroupState::Faulted;
                }
                Err(e)
            }
        }
    }

    fn set_gain_override(&mut self, kp: Option<f64>, kd: Option<f64>) -> Result<(), DriverError> {
        self.bus.set_gain_override(kp, kd)
    }

    fn refresh(&mut self) -> Result<(), DriverError> {
        if !GroupState::CONNECTED.contains(&self.state) {
            return Ok(());
        }
        self.operate(
            "refresh",
            &GroupState::CONNECTED,
            |bus, state| bus.refresh(state),
            |s| s,
        )
    }
}

impl<B: GroupBus> Drop for Lifecycle<B> {
    /// Dropping the group is a stop: the configured stop action, best effort, while torque
    /// may be on.
    fn drop(&mut self) {
        if self.torque_may_be_on() {
            let _ = self.stop();
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use std::sync::Mutex;
    use std::time::Duration;

    use super::*;
    use crate::joint::ManualClock;

    /// What reached the test bus, in order.
    #[derive(Debug, Clone, PartialEq)]
    enum Event {
        Connect,
        TorqueOn(GroupState),
        Send(Vec<f64>),
        Read,
        Hold(GroupState),
        Damp(GroupState),
        Disable,
        Refresh(GroupState),
        FaultStop(StopAction),
    }

    /// Which bus operation a test makes fail.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    enum Op {
        Connect,
        TorqueOn,
        Send,
        Read,
        Hold,
        Damp,
        Disable,
        Refresh,
        FaultStop,
    }

    #[derive(Debug, Default)]
    struct Record {
        events: Vec<Event>,
        failing: Vec<Op>,
    }

    /// Two joints at 0.5 rad; every operation is logged and can be told to fail. The log is
    /// shared so a test still sees it after the group is dropped.
    #[derive(Debug)]
    struct TestBus {
        names: Vec<String>,
        stop_action: StopAction,
        record: Arc<Mutex<Record>>,
    }

    fn bus_fault() -> DriverError {
        DriverError::MotorNotResponding {
            joint: "b".into(),
            motor_id: 2,
            timeout_ms: 20,
        }
    }

    impl TestBus {
        fn op(&self, op: Op, event: Event) -> Result<(), DriverError> {
            let mut r = self.record.lock().unwrap();
            r.events.push(event);
            if r.failing.contains(&op) {
                Err(bus_fault())
            } else {
                Ok(())
            }
        }
    }

    impl GroupBus for TestBus {
        fn joint_names(&self) -> &[String] {
            &self.names
        }
        fn stop_action(&self) -> StopAction {
            self.stop_action
        }
        fn connect(&mut self) -> Result<(), DriverError> {
            self.op(Op::Connect, Event::Connect)
        }
        fn check_enable(&self, first: &JointTargets, _: &SoftStart) -> Result<(), DriverError> {
            // Stands for a limit policy `Reject` at 10 rad.
            match first.positions_rad.iter().find(|p| p.abs() > 10.0) {
                Some(&p) => Err(DriverError::TargetOutOfRange {
                    joint: "a".into(),
                    value_rad: p,
                    min_rad: -10.0,
                    max_rad: 10.0,
                }),
                None => Ok(()),
            }
        }
        fn torque_on(&mut self, from: GroupState) -> Result<Vec<f64>, DriverError> {
            self.op(Op::TorqueOn, Event::TorqueOn(from))?;
            Ok(vec![0.5, 0.5])
        }
        fn send(&mut self, t: &JointTargets) -> Result<(), DriverError> {
            self.op(Op::Send, Event::Send(t.positions_rad.clone()))
        }
        fn read_state(&mut self) -> Result<JointState, DriverError> {
            self.op(Op::Read, Event::Read)?;
            Ok(JointState {
                positions_rad: vec![0.5; 2],
                velocities_rad_s: vec![0.0; 2],
                efforts_nm: vec![0.0; 2],
            })
        }
        fn hold(&mut self, from: GroupState) -> Result<(), DriverError> {
            self.op(Op::Hold, Event::Hold(from))
        }
        fn damp(&mut self, from: GroupState) -> Result<(), DriverError> {
            self.op(Op::Damp, Event::Damp(from))
        }
        fn disable(&mut self) -> Result<(), DriverError> {
            self.op(Op::Disable, Event::Disable)
        }
        fn refresh(&mut self, state: GroupState) -> Result<(), DriverError> {
            self.op(Op::Refresh, Event::Refresh(state))
        }
        fn fault_stop(&mut self, action: StopAction) -> Result<(), DriverError> {
            self.op(Op::FaultStop, Event::FaultStop(action))
        }
    }

    struct Fixture {
        group: Lifecycle<TestBus>,
        record: Arc<Mutex<Record>>,
        clock: ManualClock,
    }

    impl Fixture {
        fn new(stop_action: StopAction) -> Self {
            let record = Arc::new(Mutex::new(Record::default()));
            let clock = ManualClock::new();
            let bus = TestBus {
                names: vec!["a".into(), "b".into()],
                stop_action,
                record: Arc::clone(&record),
            };
            Self {
                group: Lifecycle::from_bus(bus).with_clock(Arc::new(clock.clone())),
                record,
                clock,
            }
        }

        fn enabled(stop_action: StopAction) -> Self {
            let mut f = Self::new(stop_action);
            f.group.connect().unwrap();
            f.group
                .enable(&targets(0.0), &SoftStart::IMMEDIATE)
                .unwrap();
            f.take();
            f
        }

        fn fail(&self, op: Op) {
            self.record.lock().unwrap().failing.push(op);
        }

        /// The events so far, forgotten.
        fn take(&self) -> Vec<Event> {
            std::mem::take(&mut self.record.lock().unwrap().events)
        }
    }

    fn targets(p: f64) -> JointTargets {
        JointTargets::positions(vec![p, p])
    }

    #[test]
    fn every_transition_of_the_life_cycle() {
        use GroupState::*;
        let mut f = Fixture::new(StopAction::DisableTorque);
        let g = &mut f.group;
        assert_eq!(g.state(), Disconnected);
        g.connect().unwrap();
        assert_eq!(g.state(), Connected);
        g.read_state().unwrap();
        assert_eq!(g.state(), Connected);
        let soft = SoftStart {
            duration_s: 0.1,
            rate_hz: 50.0,
        };
        g.enable(&targets(1.0), &soft).unwrap();
        assert_eq!(g.state(), Enabled);
        g.send_targets(&targets(0.9)).unwrap();
        g.hold().unwrap();
        assert_eq!(g.state(), Holding);
        // A new command from Holding follows again.
        g.send_targets(&targets(0.8)).unwrap();
        assert_eq!(g.state(), Enabled);
        g.damp().unwrap();
        assert_eq!(g.state(), Damping);
        g.refresh().unwrap();
        g.enable(&targets(0.0), &SoftStart::IMMEDIATE).unwrap();
        assert_eq!(g.state(), Enabled);
        g.disable().unwrap();
        assert_eq!(g.state(), Connected);
        g.hold().unwrap();
        assert_eq!(g.state(), Holding);
        g.stop().unwrap();
        assert_eq!(g.state(), Connected);
        let events = f.take();
        // Torque on from Connected, then 5 waypoints from the measured 0.5 rad to 1.0 rad.
        assert_eq!(
            events[..3],
            [Event::Connect, Event::Read, Event::TorqueOn(Connected)]
        );
        let ramp: Vec<f64> = events[3..8]
            .iter()
            .map(|e| match e {
                Event::Send(p) => p[0],
                other => panic!("{other:?}"),
            })
            .collect();
        assert!(
            ramp.windows(2).all(|w| w[1] > w[0]) && ramp[0] > 0.5,
            "{ramp:?}"
        );
        assert_eq!(ramp[4], 1.0);
        assert_eq!(
            events[8..],
            [
                Event::Send(vec![0.9, 0.9]),
                Event::Hold(Enabled),
                Event::Send(vec![0.8, 0.8]),
                Event::Damp(Enabled),
                Event::Refresh(Damping),
                Event::TorqueOn(Damping),
                Event::Send(vec![0.0, 0.0]),
                Event::Disable,
                Event::Hold(Connected),
                Event::Disable,
            ]
        );
        // Four sleeps between five waypoints.
        assert_eq!(f.clock.now(), Duration::from_millis(80));
    }

    #[test]
    fn a_refused_operation_names_the_operation_and_the_state_and_sends_nothing() {
        use GroupState::*;
        let mut f = Fixture::new(StopAction::Damp);
        let refused = |r: Result<(), DriverError>, op: &str, state: GroupState| {
            let e = r.unwrap_err();
            let text = e.to_string();
            assert!(
                text.contains(op) && text.contains(&state.to_string()),
                "{text}"
            );
            match e {
                DriverError::NotEnabled {
                    operation,
                    state: s,
                } => assert_eq!((operation, s), (op, state)),
                other => panic!("{op} in {state}: {other:?}"),
            }
        };
        let t = targets(0.0);
        refused(f.group.send_targets(&t), "send targets", Disconnected);
        refused(
            f.group.enable(&t, &SoftStart::IMMEDIATE),
            "enable",
            Disconnected,
        );
        refused(f.group.read_state().map(|_| ()), "read state", Disconnected);
        refused(f.group.hold(), "hold", Disconnected);
        refused(f.group.damp(), "damp", Disconnected);
        f.group.connect().unwrap();
        refused(f.group.send_targets(&t), "send targets", Connected);
        f.group.damp().unwrap();
        refused(f.group.send_targets(&t), "send targets", Damping);
        f.fail(Op::Read);
        assert!(f.group.read_state().is_err());
        assert_eq!(f.group.state(), Faulted);
        refused(f.group.send_targets(&t), "send targets", Faulted);
        refused(f.group.enable(&t, &SoftStart::IMMEDIATE), "enable", Faulted);
        refused(f.group.hold(), "hold", Faulted);
        // Only the operations that were allowed reached the bus.
        assert_eq!(
            f.take(),
            [
                Event::Connect,
                Event::Damp(Connected),
                Event::Read,
                Event::FaultStop(StopAction::Damp),
            ]
        );
    }

    #[test]
    fn bad_targets_are_refused_before_the_bus_in_any_state() {
        let mut f = Fixture::enabled(StopAction::DisableTorque);
        for bad in [
            JointTargets::positions(vec![0.0, f64::NAN]),
            JointTargets::positions(vec![0.0]),
            JointTargets {
                torques_nm: Some(vec![f64::INFINITY, 0.0]),
                ..targets(0.0)
            },
        ] {
            assert!(f.group.send_targets(&bad).unwrap_err().is_refusal());
            assert!(
                f.group
                    .enable(&bad, &SoftStart::IMMEDIATE)
                    .unwrap_err()
                    .is_refusal()
            );
        }
        // The bus's own enable check (a range under Reject) comes before torque on too.
        assert!(matches!(
            f.group.enable(&targets(11.0), &SoftStart::IMMEDIATE),
            Err(DriverError::TargetOutOfRange { .. })
        ));
        assert!(f.take().is_empty());
        assert_eq!(f.group.state(), GroupState::Enabled);
    }

    #[test]
    fn a_bus_fault_during_send_performs_the_stop_action_and_leaves_faulted() {
        for action in [
            StopAction::DisableTorque,
            StopAction::Hold,
            StopAction::Damp,
        ] {
            let mut f = Fixture::enabled(action);
            f.fail(Op::Send);
            let e = f.group.send_targets(&targets(0.2)).unwrap_err();
            assert!(matches!(e, DriverError::MotorNotResponding { .. }), "{e}");
            assert_eq!(f.group.state(), GroupState::Faulted);
            assert_eq!(
                f.take(),
                [Event::Send(vec![0.2, 0.2]), Event::FaultStop(action)]
            );
        }
    }

    #[test]
    fn a_fault_with_torque_off_turns_torque_off_not_on() {
        let mut f = Fixture::new(StopAction::Damp);
        f.group.connect().unwrap();
        f.fail(Op::TorqueOn);
        assert!(
            f.group
                .enable(&targets(0.0), &SoftStart::IMMEDIATE)
                .is_err()
        );
        assert_eq!(f.group.state(), GroupState::Faulted);
        assert_eq!(
            f.take()[1..],
            [
                Event::TorqueOn(GroupState::Connected),
                Event::FaultStop(StopAction::DisableTorque)
            ]
        );
    }

    #[test]
    fn a_fault_during_the_soft_start_is_a_fault_with_torque_on() {
        let mut f = Fixture::new(StopAction::Hold);
        f.group.connect().unwrap();
        f.fail(Op::Send);
        assert!(
            f.group
                .enable(&targets(0.0), &SoftStart::IMMEDIATE)
                .is_err()
        );
        assert_eq!(f.group.state(), GroupState::Faulted);
        assert_eq!(f.take().last(), Some(&Event::FaultStop(StopAction::Hold)));
    }

    #[test]
    fn a_failing_stop_action_during_a_fault_still_returns_the_original_error() {
        let mut f = Fixture::enabled(StopAction::Hold);
        f.fail(Op::Hold);
        f.fail(Op::FaultStop);
        let e = f.group.hold().unwrap_err();
        assert!(
            matches!(e, DriverError::MotorNotResponding { ref joint, .. } if joint == "b"),
            "{e}"
        );
        assert_eq!(f.group.state(), GroupState::Faulted);
        assert_eq!(
            f.take(),
            [
                Event::Hold(GroupState::Enabled),
                Event::FaultStop(StopAction::Hold)
            ]
        );
    }

    #[test]
    fn a_failed_connect_turns_torque_off_and_leaves_the_buses_state() {
        let mut f = Fixture::enabled(StopAction::Damp);
        f.fail(Op::Connect);
        assert!(f.group.connect().is_err());
        assert_eq!(f.group.state(), GroupState::Faulted);
        assert_eq!(
            f.take(),
            [Event::Connect, Event::FaultStop(StopAction::DisableTorque)]
        );
    }

    #[test]
    fn faulted_is_left_by_connect_only() {
        let mut f = Fixture::enabled(StopAction::DisableTorque);
        f.fail(Op::Read);
        assert!(f.group.read_state().is_err());
        f.record.lock().unwrap().failing.clear();
        // Torque off again (the daemon's stop after a fault), but the group stays faulted.
        f.group.stop().unwrap();
        assert_eq!(f.group.state(), GroupState::Faulted);
        f.group.refresh().unwrap();
        f.group.connect().unwrap();
        assert_eq!(f.group.state(), GroupState::Connected);
        assert_eq!(
            f.take(),
            [
                Event::Read,
                Event::FaultStop(StopAction::DisableTorque),
                Event::Disable,
                Event::Connect
            ]
        );
    }

    #[test]
    fn disable_before_connect_sends_nothing_and_a_failed_disable_faults() {
        let mut f = Fixture::new(StopAction::DisableTorque);
        f.group.disable().unwrap();
        f.group.stop().unwrap();
        assert_eq!(f.group.state(), GroupState::Disconnected);
        assert!(f.take().is_empty());
        f.group.connect().unwrap();
        f.fail(Op::Disable);
        assert!(f.group.disable().is_err());
        assert_eq!(f.group.state(), GroupState::Faulted);
        // The torque-off itself was the best effort: no second stop after it.
        assert_eq!(f.take(), [Event::Connect, Event::Disable]);
    }

    #[test]
    fn refresh_runs_in_connected_states_and_its_failure_is_a_fault() {
        let mut f = Fixture::new(StopAction::Damp);
        f.group.refresh().unwrap();
        assert!(f.take().is_empty(), "nothing to keep alive before connect");
        f.group.connect().unwrap();
        f.group.damp().unwrap();
        f.fail(Op::Refresh);
        assert!(f.group.refresh().is_err());
        assert_eq!(f.group.state(), GroupState::Faulted);
        assert_eq!(
            f.take()[2..],
            [
                Event::Refresh(GroupState::Damping),
                Event::FaultStop(StopAction::Damp)
            ]
        );
    }

    #[test]
    fn a_refusal_from_the_bus_is_not_a_fault() {
        let mut f = Fixture::enabled(StopAction::DisableTorque);
        let e = f
            .group
            .operate(
                "refuse",
                &GroupState::CONNECTED,
                |_, _| -> Result<(), _> {
                    Err(DriverError::Config {
                        key: "k".into(),
                        message: "no".into(),
                    })
                },
                |_| GroupState::Damping,
            )
            .unwrap_err();
        assert!(e.is_refusal());
        assert_eq!(f.group.state(), GroupState::Enabled);
        assert!(f.take().is_empty());
    }

    #[test]
    fn drop_stops_a_group_with_torque_on_and_leaves_a_connected_one_alone() {
        for (action, want) in [
            (StopAction::DisableTorque, Event::Disable),
            (StopAction::Hold, Event::Hold(GroupState::Enabled)),
            (StopAction::Damp, Event::Damp(GroupState::Enabled)),
        ] {
            let f = Fixture::enabled(action);
            let record = Arc::clone(&f.record);
            drop(f);
            assert_eq!(record.lock().unwrap().events, [want]);
        }
        let mut f = Fixture::new(StopAction::Hold);
        f.group.connect().unwrap();
        f.take();
        let record = Arc::clone(&f.record);
        drop(f);
        assert!(record.lock().unwrap().events.is_empty());
    }

    #[test]
    fn a_lifecycle_is_a_send_joint_group() {
        fn assert_send<T: Send>() {}
        assert_send::<Lifecycle<TestBus>>();
        let f = Fixture::new(StopAction::Damp);
        let g: Box<dyn JointGroup> = Box::new(f.group);
        assert_eq!(g.joint_names(), ["a", "b"]);
        assert_eq!(g.stop_action(), StopAction::Damp);
        let mut g = g;
        assert!(g.set_gain_override(Some(1.0), None).is_err());
    }
}
