//! symoflow-retarget: MJCF subset -> kinematic tree, forward kinematics and Jacobians, and
//! damped-least-squares retargeting of an SMPL-22 [`symoflow_motion::Motion`] onto robot joint
//! trajectories. Filled by the retargeting issue.
