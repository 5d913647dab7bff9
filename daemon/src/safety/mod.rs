//! Safety: one source of limits ([`limits`]), the partner's body and its separation from the
//! robot ([`body`]), the latching e-stop ([`latch`]), the pure-logic [`supervisor`], the local
//! e-stop / reset socket ([`socket`]) and [`SupervisedGroup`], the one wrapper through which
//! the control loop reaches a driver group.

pub mod body;
pub mod latch;
pub mod limits;
pub mod socket;
pub mod supervisor;

use std::sync::Arc;
use std::time::Duration;

use symoflow_drivers::{DriverError, JointGroup, JointState, JointTargets, SoftStart, StopAction};
use symoflow_retarget::RobotModel;

pub use body::{PartnerBody, Separation};
pub use latch::{LatchState, ResetRefused, SafetyLatch};
pub use limits::{SafetyLimits, SafetySpec};
pub use supervisor::{
    GroupAction, Intervention, PartnerSnapshot, SafetyState, Supervisor, SupervisorError,
    SupervisorStats, TickInput,
};

/// A driver group behind its supervisor: the only way the control loop commands a group.
///
/// Life cycle: [`SupervisedGroup::start`] connects, reads the measured pose and enables at
/// it; every [`SupervisedGroup::tick`] passes the plan's targets through the supervisor and
/// performs what it decides (send, stop action, re-enable, nothing), then reads the state;
/// [`SupervisedGroup::stop`] performs the group's stop action; a fault performs it too.
pub struct SupervisedGroup {
    group: Box<dyn JointGroup>,
    supervisor: Supervisor,
    measured: JointState,
}

impl std::fmt::Debug for SupervisedGroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SupervisedGroup")
            .field("joints", &self.group.joint_names())
            .field("state", &self.supervisor.state())
            .finish_non_exhaustive()
    }
}

/// The supervised group could not start.
#[derive(Debug, thiserror::Error)]
pub enum SupervisedError {
    #[error("driver: {0}")]
    Driver(#[from] DriverError),
    #[error("supervisor: {0}")]
    Supervisor(#[from] SupervisorError),
}

impl SupervisedGroup {
    /// Connects `group`, reads its measured pose and holds it with torque on. `fixed_base`:
    /// the robot's base is welded to the world (upper-body mode), for its self-collision pairs.
    pub fn start(
        mut group: Box<dyn JointGroup>,
        limits: Arc<SafetyLimits>,
        model: RobotModel,
        latch: Arc<SafetyLatch>,
        period: Duration,
        soft_start: Duration,
        fixed_base: bool,
    ) -> Result<Self, SupervisedError> {
        if group.joint_names() != limits.joints.as_slice() {
            return Err(SupervisorError::Joints {
                limits: limits.joints.clone(),
                group: group.joint_names().to_vec(),
            }
            .into());
        }
        group.connect()?;
        let measured = group.read_state()?;
        if measured.positions_rad.iter().any(|v| !v.is_finite()) {
            return Err(DriverError::Config {
                key: "measured state".into(),
                message: format!(
                    "the group reported non-finite positions {:?}: not enabling",
                    measured.positions_rad
                ),
            }
            .into());
        }
        group.enable(
            &JointTargets::positions(measured.positions_rad.clone()),
            &SoftStart::IMMEDIATE,
        )?;
        let supervisor = Supervisor::new(
            limits,
            model,
            latch,
            period,
            soft_start,
            &measured.positions_rad,
            fixed_base,
        )?;
        Ok(Self {
            group,
            supervisor,
            measured,
        })
    }

    /// Joint names in command order.
    pub fn joint_names(&self) -> &[String] {
        self.group.joint_names()
    }

    /// The last measured state.
    pub fn measured(&self) -> &JointState {
        &self.measured
    }

    /// The supervisor (its state, stats and limits).
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// New limits from the next tick.
    pub fn set_limits(&mut self, limits: Arc<SafetyLimits>) -> Result<(), SupervisorError> {
        self.supervisor.set_limits(limits)
    }

    /// A gain override for the group (see [`JointGroup::set_gain_override`]).
    pub fn set_gain_override(
        &mut self,
        kp: Option<f64>,
        kd: Option<f64>,
    ) -> Result<(), DriverError> {
        self.group.set_gain_override(kp, kd)
    }

    /// One tick: `proposed` (the plan's targets, group order) through the supervisor, to the
    /// group; returns what was sent (None: nothing this tick) and reads the measured state.
    /// A driver error leaves the group in its stop action.
    pub fn tick(
        &mut self,
        now: Duration,
        proposed: Option<&[f64]>,
        qpos: &[f64],
        partner: Option<&PartnerSnapshot>,
        starved_for: Option<Duration>,
    ) -> Result<Option<Vec<f64>>, DriverError> {
        let input = TickInput {
            now,
            proposed,
            qpos,
            measured: &self.measured,
            partner,
            starved_for,
        };
        let action = self.supervisor.step(&input);
        let sent = match action {
            GroupAction::Send(t) => {
                // With the command's own velocity as feed-forward (a PD joint controller or a
                // MIT motor then follows a moving target without the lag of a bare spring;
                // position servos ignore it).
                let targets = JointTargets {
                    positions_rad: t.clone(),
                    velocities_rad_s: Some(self.supervisor.last_velocity().to_vec()),
                    torques_nm: None,
                };
                let r = self.group.send_targets(&targets);
                self.check(r)?;
                Some(t)
            }
            GroupAction::Stop(a) => {
                let r = match a {
                    StopAction::Hold => self.group.hold(),
                    StopAction::Damp => self.group.damp(),
                    StopAction::DisableTorque => self.group.disable(),
                };
                self.check(r)?;
                None
            }
            GroupAction::Enable(pose) => {
                let r = self.group.enable(
                    &JointTargets::positions(pose.clone()),
                    &SoftStart::IMMEDIATE,
                );
                self.check(r)?;
                Some(pose)
            }
            GroupAction::Nothing => {
                // Latched in damp / disable: keep that state alive where the bus needs it.
                let r = self.group.refresh();
                self.check(r)?;
                None
            }
        };
        let state = self.group.read_state();
        self.measured = self.check(state)?;
        Ok(sent)
    }

    /// On a driver error, the group's stop action (the control loop logs and counts the
    /// fault itself).
    fn check<T>(&mut self, r: Result<T, DriverError>) -> Result<T, DriverError> {
        if r.is_err()
            && let Err(e2) = self.group.stop()
        {
            tracing::error!(error = %e2, "stop after the fault failed too");
        }
        r
    }

    /// Performs the group's stop action.
    pub fn stop(&mut self) -> Result<(), DriverError> {
        self.group.stop()
    }
}
