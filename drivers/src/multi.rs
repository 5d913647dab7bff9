//! One joint group over several buses: a robot whose joints are spread over several groups
//! (the G1's four CAN buses, each a `MitMotorGroup`) is driven as one [`JointGroup`] in one
//! joint order.
//!
//! Commands are split by joint onto the sub-groups and their states merged back. Every life
//! cycle operation goes to every sub-group. A fault on one bus puts every other sub-group that
//! has torque on into its stop action, so the robot is never left half driven; the error
//! names the bus ([`DriverError::OnBus`]) around the sub-group's own error (which names the
//! joint and id).

use std::collections::HashMap;

use crate::error::{DriverError, GroupState, MultiGroupError};
use crate::joint::{JointGroup, JointState, JointTargets, SoftStart, StopAction, check_targets};

/// One bus of a [`MultiGroup`].
struct SubGroup {
    bus: String,
    group: Box<dyn JointGroup>,
    /// For each joint of the sub-group, in its own order: its index in the multi-group's order.
    index: Vec<usize>,
}

impl SubGroup {
    fn wrap(&self, e: DriverError) -> DriverError {
        DriverError::OnBus {
            bus: self.bus.clone(),
            source: Box::new(e),
        }
    }

    fn torque_on(&self) -> bool {
        matches!(
            self.group.state(),
            GroupState::Enabled | GroupState::Holding | GroupState::Damping
        )
    }

    /// This sub-group's part of a per-joint vector in the multi-group's order.
    fn part(&self, values: &[f64]) -> Vec<f64> {
        self.index.iter().map(|&k| values[k]).collect()
    }

    fn targets(&self, t: &JointTargets) -> JointTargets {
        JointTargets {
            positions_rad: self.part(&t.positions_rad),
            velocities_rad_s: t.velocities_rad_s.as_deref().map(|v| self.part(v)),
            torques_nm: t.torques_nm.as_deref().map(|v| self.part(v)),
        }
    }
}

/// How far a state is from following targets; the multi-group reports its sub-groups' worst.
fn severity(state: GroupState) -> u8 {
    match state {
        GroupState::Enabled => 0,
        GroupState::Holding => 1,
        GroupState::Damping => 2,
        GroupState::Connected => 3,
        GroupState::Disconnected => 4,
        GroupState::Faulted => 5,
    }
}

/// Several joint groups (one per bus) behind one [`JointGroup`] in a given joint order.
///
/// - `send_targets` checks counts, finiteness and every sub-group's state first, then sends
///   each sub-group its part in sub-group order. A refusal that only a sub-group can make (its
///   own range under `LimitPolicy::Reject`) comes after the sub-groups before it took their
///   part; the previous goal of the refusing bus stands.
/// - `enable` starts every sub-group's soft start at once, one thread per bus, so the buses
///   ramp together (in turn, the first ones would sit without commands for the others' ramps,
///   long enough to trip a Dynamixel bus watchdog). If any fails, every sub-group that came
///   on is stopped once all ramps have returned.
/// - `hold`, `damp`, `disable`, `stop` reach every sub-group even when one fails; the first
///   error is returned.
/// - `state` is the worst of the sub-groups (Faulted, Disconnected, Connected, Damping,
///   Holding, Enabled, from worst); `stop_action` is the sub-groups' one (they must agree).
pub struct MultiGroup {
    names: Vec<String>,
    subs: Vec<SubGroup>,
    stop_action: StopAction,
}

impl std::fmt::Debug for MultiGroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("MultiGroup");
        d.field("names", &self.names);
        for s in &self.subs {
            d.field(&s.bus, &(s.group.state(), s.group.joint_names()));
        }
        d.finish()
    }
}

impl MultiGroup {
    /// Groups `(bus name, group)` under one joint order. Every name of `joint_order` must be
    /// a joint of exactly one sub-group, every sub-group joint must be in `joint_order`, and
    /// the sub-groups must share one stop action; else [`DriverError::MultiGroup`] says which
    /// joint or bus is wrong ([`MultiGroupError`]).
    pub fn new(
        groups: Vec<(String, Box<dyn JointGroup>)>,
        joint_order: Vec<String>,
    ) -> Result<Self, DriverError> {
        Ok(Self::assemble(groups, joint_order)?)
    }

    fn assemble(
        groups: Vec<(String, Box<dyn JointGroup>)>,
        joint_order: Vec<String>,
    ) -> Result<Self, MultiGroupError> {
        let Some((first_bus, first_group)) = groups.first() else {
            return Err(MultiGroupError::NoSubGroups);
        };
        let stop_action = first_group.stop_action();
        let first_bus = first_bus.clone();
        // joint -> (sub-group, index in it)
        let mut owner: HashMap<&str, (usize, usize)> = HashMap::new();
        for (g, (bus, group)) in groups.iter().enumerate() {
            if groups[..g].iter().any(|(b, _)| b == bus) {
                return Err(MultiGroupError::DuplicateBus { bus: bus.clone() });
            }
            if group.stop_action() != stop_action {
                return Err(MultiGroupError::StopActionMismatch {
                    bus: bus.clone(),
                    found: group.stop_action(),
                    first_bus,
                    expected: stop_action,
                });
            }
            for (j, joint) in group.joint_names().iter().enumerate() {
                if let Some((other, _)) = owner.insert(joint, (g, j)) {
                    return Err(MultiGroupError::JointOnSeveralBuses {
                        joint: joint.clone(),
                        first_bus: groups[other].0.clone(),
                        second_bus: bus.clone(),
                    });
                }
            }
        }
        let mut index: Vec<Vec<Option<usize>>> = groups
            .iter()
            .map(|(_, g)| vec![None; g.joint_names().len()])
            .collect();
        for (k, joint) in joint_order.iter().enumerate() {
            let Some(&(g, j)) = owner.get(joint.as_str()) else {
                return Err(MultiGroupError::JointNotFound {
                    joint: joint.clone(),
                    buses: groups.iter().map(|(b, _)| b.clone()).collect(),
                });
            };
            if index[g][j].replace(k).is_some() {
                return Err(MultiGroupError::DuplicateJoint {
                    joint: joint.clone(),
                });
            }
        }
        let mut subs = Vec::with_capacity(groups.len());
        for ((bus, group), index) in groups.into_iter().zip(index) {
            let mut resolved = Vec::with_capacity(index.len());
            for (j, k) in index.into_iter().enumerate() {
                let Some(k) = k else {
                    return Err(MultiGroupError::JointNotInOrder {
                        joint: group.joint_names()[j].clone(),
                        bus,
                    });
                };
                resolved.push(k);
            }
            subs.push(SubGroup {
                bus,
                group,
                index: resolved,
            });
        }
        Ok(Self {
            names: joint_order,
            subs,
            stop_action,
        })
    }

    /// The bus names, in sub-group order.
    pub fn buses(&self) -> Vec<&str> {
        self.subs.iter().map(|s| s.bus.as_str()).collect()
    }

    /// The bus a joint is on.
    pub fn bus_of(&self, joint: &str) -> Option<&str> {
        let k = self.names.iter().position(|n| n == joint)?;
        self.subs
            .iter()
            .find(|s| s.index.contains(&k))
            .map(|s| s.bus.as_str())
    }

    /// The sub-group of a bus (e.g. to read its state or counters).
    pub fn sub_group(&self, bus: &str) -> Option<&dyn JointGroup> {
        self.subs
            .iter()
            .find(|s| s.bus == bus)
            .map(|s| s.group.as_ref())
    }

    /// Puts every sub-group but `except` that has torque on into its stop action. Best
    /// effort: the fault being reported is the one that matters, and a sub-group whose stop
    /// fails shows as `Faulted` in [`JointGroup::state`].
    fn stop_others(&mut self, except: usize) {
        for (i, s) in self.subs.iter_mut().enumerate() {
            if i != except && s.torque_on() {
                let _ = s.group.stop();
            }
        }
    }

    /// The error of sub-group `i`, after stopping the others if it is a fault.
    fn failed(&mut self, i: usize, e: DriverError) -> DriverError {
        if !e.is_refusal() {
            self.stop_others(i);
        }
        self.subs[i].wrap(e)
    }

    /// Runs `op` on every sub-group; the first error, wrapped with its bus, after stopping
    /// the others if it was a fault.
    fn on_every_bus(
        &mut self,
        op: impl Fn(&mut dyn JointGroup) -> Result<(), DriverError>,
    ) -> Result<(), DriverError> {
        let mut first: Option<(usize, DriverError)> = None;
        for (i, s) in self.subs.iter_mut().enumerate() {
            if let Err(e) = op(s.group.as_mut())
                && first.is_none()
            {
                first = Some((i, e));
            }
        }
        match first {
            None => Ok(()),
            Some((i, e)) => Err(self.failed(i, e)),
        }
    }
}

impl JointGroup for MultiGroup {
    fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// The override on every bus (each checks the same MIT ranges, so either all take it or
    /// the first refuses before any changed).
    fn set_gain_override(&mut self, kp: Option<f64>, kd: Option<f64>) -> Result<(), DriverError> {
        for s in &mut self.subs {
            s.group.set_gain_override(kp, kd).map_err(|e| s.wrap(e))?;
        }
        Ok(())
    }

    fn refresh(&mut self) -> Result<(), DriverError> {
        for i in 0..self.subs.len() {
            if let Err(e) = self.subs[i].group.refresh() {
                return Err(self.failed(i, e));
            }
        }
        Ok(())
    }

    fn state(&self) -> GroupState {
        self.subs
            .iter()
            .map(|s| s.group.state())
            .max_by_key(|&st| severity(st))
            .unwrap_or(GroupState::Disconnected)
    }

    fn stop_action(&self) -> StopAction {
        self.stop_action
    }

    /// Connects every sub-group in turn; stops at the first that fails.
    fn connect(&mut self) -> Result<(), DriverError> {
        for i in 0..self.subs.len() {
            if let Err(e) = self.subs[i].group.connect() {
                return Err(self.failed(i, e));
            }
        }
        Ok(())
    }

    fn enable(
        &mut self,
        first_target: &JointTargets,
        soft_start: &SoftStart,
    ) -> Result<(), DriverError> {
        check_targets(&self.names, first_target)?;
        soft_start.validate()?;
        for s in &self.subs {
            s.group
                .state()
                .require("enable", &GroupState::CONNECTED)
                .map_err(|e| s.wrap(e))?;
        }
        let parts: Vec<JointTargets> = self.subs.iter().map(|s| s.targets(first_target)).collect();
        let results: Vec<Result<(), DriverError>> = if self.subs.len() == 1 {
            vec![self.subs[0].group.enable(&parts[0], soft_start)]
        } else {
            std::thread::scope(|scope| {
                let running: Vec<_> = self
                    .subs
                    .iter_mut()
                    .zip(&parts)
                    .map(|(s, part)| scope.spawn(move || s.group.enable(part, soft_start)))
                    .collect();
                running
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .collect()
            })
        };
        let Some(i) = results.iter().position(Result::is_err) else {
            return Ok(());
        };
        // Whatever failed, no bus stays on alone: the others go to their stop action.
        self.stop_others(i);
        match results.into_iter().nth(i) {
            Some(Err(e)) => Err(self.subs[i].wrap(e)),
            _ => Ok(()),
        }
    }

    fn send_targets(&mut self, targets: &JointTargets) -> Result<(), DriverError> {
        check_targets(&self.names, targets)?;
        for s in &self.subs {
            s.group
                .state()
                .require("send targets", &[GroupState::Enabled, GroupState::Holding])
                .map_err(|e| s.wrap(e))?;
        }
        for i in 0..self.subs.len() {
            let part = self.subs[i].targets(targets);
            if let Err(e) = self.subs[i].group.send_targets(&part) {
                return Err(self.failed(i, e));
            }
        }
        Ok(())
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        let n = self.names.len();
        let mut out = JointState {
            positions_rad: vec![0.0; n],
            velocities_rad_s: vec![0.0; n],
            efforts_nm: vec![0.0; n],
        };
        for i in 0..self.subs.len() {
            let s = &mut self.subs[i];
            let state = s.group.read_state().and_then(|st| {
                for (quantity, got) in [
                    ("position", st.positions_rad.len()),
                    ("velocity", st.velocities_rad_s.len()),
                    ("effort", st.efforts_nm.len()),
                ] {
                    if got != s.index.len() {
                        return Err(DriverError::StateCount {
                            quantity,
                            expected: s.index.len(),
                            got,
                        });
                    }
                }
                Ok(st)
            });
            match state {
                Ok(st) => {
                    for (j, &k) in s.index.iter().enumerate() {
                        out.positions_rad[k] = st.positions_rad[j];
                        out.velocities_rad_s[k] = st.velocities_rad_s[j];
                        out.efforts_nm[k] = st.efforts_nm[j];
                    }
                }
                Err(e) => return Err(self.failed(i, e)),
            }
        }
        Ok(out)
    }

    fn hold(&mut self) -> Result<(), DriverError> {
        self.on_every_bus(|g| g.hold())
    }

    fn damp(&mut self) -> Result<(), DriverError> {
        self.on_every_bus(|g| g.damp())
    }

    fn disable(&mut self) -> Result<(), DriverError> {
        self.on_every_bus(|g| g.disable())
    }

    /// Every sub-group's own stop (they share one stop action).
    fn stop(&mut self) -> Result<(), DriverError> {
        self.on_every_bus(|g| g.stop())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::fake::{FakeJointGroup, FakeOperation, JointGroupCall, ScriptedFailure};

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| (*s).to_owned()).collect()
    }

    /// Two buses, joints interleaved in the multi order: legs a1 b1 a2 b2.
    fn two_buses(action: StopAction) -> (MultiGroup, FakeJointGroup, FakeJointGroup) {
        let a = FakeJointGroup::new(names(&["a1", "a2"])).with_stop_action(action);
        let b = FakeJointGroup::new(names(&["b1", "b2"])).with_stop_action(action);
        let m = MultiGroup::new(
            vec![
                ("can0".into(), Box::new(a.clone()) as Box<dyn JointGroup>),
                ("can1".into(), Box::new(b.clone())),
            ],
            names(&["a1", "b1", "a2", "b2"]),
        )
        .unwrap();
        (m, a, b)
    }

    fn enabled(action: StopAction) -> (MultiGroup, FakeJointGroup, FakeJointGroup) {
        let (mut m, a, b) = two_buses(action);
        m.connect().unwrap();
        m.enable(
            &JointTargets::positions(vec![0.0; 4]),
            &SoftStart::IMMEDIATE,
        )
        .unwrap();
        a.clear_calls();
        b.clear_calls();
        (m, a, b)
    }

    #[test]
    fn targets_are_split_and_state_merged_by_name() {
        let (mut m, a, b) = enabled(StopAction::DisableTorque);
        let t = JointTargets {
            positions_rad: vec![0.1, 0.2, 0.3, 0.4],
            velocities_rad_s: Some(vec![1.0, 2.0, 3.0, 4.0]),
            torques_nm: None,
        };
        m.send_targets(&t).unwrap();
        assert_eq!(
            a.calls(),
            vec![JointGroupCall::SendTargets(JointTargets {
                positions_rad: vec![0.1, 0.3],
                velocities_rad_s: Some(vec![1.0, 3.0]),
                torques_nm: None,
            })]
        );
        assert_eq!(
            b.calls(),
            vec![JointGroupCall::SendTargets(JointTargets {
                positions_rad: vec![0.2, 0.4],
                velocities_rad_s: Some(vec![2.0, 4.0]),
                torques_nm: None,
            })]
        );
        let s = m.read_state().unwrap();
        assert_eq!(s.positions_rad, vec![0.1, 0.2, 0.3, 0.4]);
        assert_eq!(m.bus_of("b2"), Some("can1"));
        assert_eq!(m.buses(), vec!["can0", "can1"]);
    }

    #[test]
    fn a_fault_on_one_bus_stops_the_others_and_names_the_bus() {
        let (mut m, a, b) = enabled(StopAction::Damp);
        b.fail(ScriptedFailure {
            operation: FakeOperation::SendTargets,
            nth: 1,
            joint: "b2".into(),
        });
        let err = m
            .send_targets(&JointTargets::positions(vec![0.1; 4]))
            .unwrap_err();
        assert_eq!(err.bus(), Some("can1"));
        assert!(matches!(
            err.innermost(),
            DriverError::ServoNotResponding { joint, .. } if joint == "b2"
        ));
        assert!(!err.is_refusal());
        assert!(err.to_string().contains("can1"), "{err}");
        // can0 took its part, then was put into its stop action (damp).
        assert_eq!(a.calls().last(), Some(&JointGroupCall::Damp));
        assert_eq!(a.state(), GroupState::Damping);
        assert_eq!(m.state(), GroupState::Faulted);
        // Everything is refused until enable again.
        assert!(
            m.send_targets(&JointTargets::positions(vec![0.0; 4]))
                .is_err()
        );
    }

    #[test]
    fn a_read_fault_stops_the_others() {
        let (mut m, a, b) = enabled(StopAction::DisableTorque);
        a.fail(ScriptedFailure {
            operation: FakeOperation::ReadState,
            nth: 1,
            joint: "a1".into(),
        });
        let err = m.read_state().unwrap_err();
        assert_eq!(err.bus(), Some("can0"));
        assert_eq!(b.calls(), vec![JointGroupCall::Disable]);
        assert_eq!(b.state(), GroupState::Connected);
    }

    #[test]
    fn a_refusal_stops_nothing() {
        let (mut m, a, b) = enabled(StopAction::DisableTorque);
        // NaN: refused before any sub-group sees it, naming the joint.
        let err = m
            .send_targets(&JointTargets::positions(vec![0.0, 0.0, f64::NAN, 0.0]))
            .unwrap_err();
        assert!(matches!(err, DriverError::InvalidTarget { ref joint, .. } if joint == "a2"));
        assert!(a.calls().is_empty() && b.calls().is_empty());
        // One bus damping: nothing is sent to either.
        let mut b_handle = b.clone();
        b_handle.damp().unwrap();
        b.clear_calls();
        let err = m
            .send_targets(&JointTargets::positions(vec![0.0; 4]))
            .unwrap_err();
        assert!(err.is_refusal());
        assert_eq!(err.bus(), Some("can1"));
        assert!(a.calls().is_empty() && b.calls().is_empty());
        assert_eq!(a.state(), GroupState::Enabled);
        assert_eq!(m.state(), GroupState::Damping);
    }

    #[test]
    fn enable_reaches_every_bus_and_a_failed_enable_stops_the_rest() {
        let (mut m, a, b) = two_buses(StopAction::Hold);
        m.connect().unwrap();
        b.fail(ScriptedFailure {
            operation: FakeOperation::Enable,
            nth: 1,
            joint: "b1".into(),
        });
        let first = JointTargets::positions(vec![0.1, 0.2, 0.3, 0.4]);
        let err = m.enable(&first, &SoftStart::IMMEDIATE).unwrap_err();
        assert_eq!(err.bus(), Some("can1"));
        assert_eq!(
            a.calls()[1],
            JointGroupCall::Enable {
                first_target: JointTargets::positions(vec![0.1, 0.3]),
                soft_start: SoftStart::IMMEDIATE,
            }
        );
        assert_eq!(a.calls().last(), Some(&JointGroupCall::Hold));
        // Enable needs every bus connected: can1 is faulted, so nothing is sent.
        a.clear_calls();
        assert!(matches!(
            m.enable(&first, &SoftStart::IMMEDIATE)
                .unwrap_err()
                .innermost(),
            DriverError::NotEnabled {
                state: GroupState::Faulted,
                ..
            }
        ));
        assert!(a.calls().is_empty());
        m.connect().unwrap();
        m.enable(&first, &SoftStart::IMMEDIATE).unwrap();
        assert_eq!(m.state(), GroupState::Enabled);
    }

    #[test]
    fn safe_states_reach_every_bus_even_after_a_failure() {
        let (mut m, a, b) = enabled(StopAction::DisableTorque);
        a.fail(ScriptedFailure {
            operation: FakeOperation::Hold,
            nth: 1,
            joint: "a2".into(),
        });
        let err = m.hold().unwrap_err();
        assert_eq!(err.bus(), Some("can0"));
        // can1 held, then went to its stop action because can0 faulted.
        assert_eq!(
            b.calls(),
            vec![JointGroupCall::Hold, JointGroupCall::Disable]
        );
        m.stop().unwrap();
        assert_eq!(a.calls().last(), Some(&JointGroupCall::Disable));
        // can0's torque went off too, but a faulted bus stays faulted until connect.
        assert_eq!(b.state(), GroupState::Connected);
        assert_eq!(m.state(), GroupState::Faulted);
        m.connect().unwrap();
        assert_eq!(m.state(), GroupState::Connected);
    }

    #[test]
    fn stop_and_state_follow_the_sub_groups() {
        let (mut m, a, b) = enabled(StopAction::Damp);
        assert_eq!(m.stop_action(), StopAction::Damp);
        m.stop().unwrap();
        assert_eq!(a.calls(), vec![JointGroupCall::Damp]);
        assert_eq!(b.calls(), vec![JointGroupCall::Damp]);
        assert_eq!(m.state(), GroupState::Damping);
        m.disable().unwrap();
        assert_eq!(m.state(), GroupState::Connected);
    }

    #[test]
    fn construction_errors_name_the_joint_or_bus() {
        let fake =
            |list: &[&str]| Box::new(FakeJointGroup::new(names(list))) as Box<dyn JointGroup>;
        let err = |groups: Vec<(String, Box<dyn JointGroup>)>, order: &[&str]| match MultiGroup::new(
            groups,
            names(order),
        ) {
            Err(DriverError::MultiGroup(e)) => e,
            other => panic!("{other:?}"),
        };
        assert_eq!(
            err(vec![("can0".into(), fake(&["a"]))], &["a", "x"]),
            MultiGroupError::JointNotFound {
                joint: "x".into(),
                buses: vec!["can0".into()]
            }
        );
        assert_eq!(
            err(
                vec![("can0".into(), fake(&["a"])), ("can1".into(), fake(&["a"]))],
                &["a"]
            ),
            MultiGroupError::JointOnSeveralBuses {
                joint: "a".into(),
                first_bus: "can0".into(),
                second_bus: "can1".into()
            }
        );
        assert_eq!(
            err(vec![("can0".into(), fake(&["a", "b"]))], &["a"]),
            MultiGroupError::JointNotInOrder {
                joint: "b".into(),
                bus: "can0".into()
            }
        );
        assert_eq!(
            err(vec![("can0".into(), fake(&["a"]))], &["a", "a"]),
            MultiGroupError::DuplicateJoint { joint: "a".into() }
        );
        assert_eq!(
            err(
                vec![("can0".into(), fake(&["a"])), ("can0".into(), fake(&["b"]))],
                &["a", "b"]
            ),
            MultiGroupError::DuplicateBus { bus: "can0".into() }
        );
        let holding =
            Box::new(FakeJointGroup::new(names(&["b"])).with_stop_action(StopAction::Hold));
        assert!(matches!(
            err(
                vec![("can0".into(), fake(&["a"])), ("can1".into(), holding)],
                &["a", "b"]
            ),
            MultiGroupError::StopActionMismatch { ref bus, .. } if bus == "can1"
        ));
        assert_eq!(err(vec![], &[]), MultiGroupError::NoSubGroups);
    }

    #[test]
    fn a_multi_group_is_a_joint_group() {
        fn assert_send<T: Send>() {}
        assert_send::<MultiGroup>();
        let (m, _, _) = two_buses(StopAction::DisableTorque);
        let g: Box<dyn JointGroup> = Box::new(m);
        assert_eq!(g.joint_names().len(), 4);
        assert_eq!(g.state(), GroupState::Disconnected);
    }
}
