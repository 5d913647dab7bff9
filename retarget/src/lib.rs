//! symoflow-retarget: the robot side of symoflow.
//!
//! TODO module doc (filled at the end).

mod error;
mod filter;
mod mjcf;
mod model;
mod preset;
mod retarget;
mod xml;

pub use error::{KinematicsError, MjcfError, PresetError, RetargetError, SourceLocation};
pub use filter::OneEuroFilter;
pub use model::{
    Body, ForwardKinematics, FrameRef, Geom, GeomType, Jacobian, Joint, JointKind, Pose,
    RobotModel, Site,
};
pub use preset::{
    FilterSettings, IkSettings, Limits, Modes, Posture, RetargetPreset, ScaleTable, TargetSpec,
};
pub use retarget::{HumanCalibration, JointTrajectory, LimitReport, RetargetMode, Retargeter};
