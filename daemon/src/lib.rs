//! symoflow-daemon: the daemon that lets a robot react to a person, as a library with a thin
//! binary (`symoflow`).
//!
//! [`Daemon::start`]`(config, clock)` starts the partner input (replay or zenoh), the
//! reaction engine (SyMoFlow's streaming online reaction on its own thread and thread pool),
//! the control loop (a dedicated thread at the configured rate: plan -> retarget -> limits ->
//! driver group) and returns a [`DaemonHandle`] (status, reload, stop). Tests run it
//! in-process; `symoflow run` runs it as a process.
//!
//! Modules: [`config`] (the TOML file, validation, JSON Schema), [`robot`] (MJCF +
//! retarget.toml + driver.toml as one type), [`input`] (partner sources and ingest),
//! [`engine`] (the model thread), [`plan`] (time-stamped plans, crossfade), [`control`] (the
//! loop), [`hardware`] (driver groups from the config), [`daemon`] (life cycle and status).

pub mod access;
pub mod bench;
pub mod config;
pub mod control;
pub mod daemon;
pub mod engine;
pub mod experiment;
pub mod hardware;
pub mod input;
pub mod partner;
pub mod paths;
pub mod plan;
pub mod record;
pub mod replay;
pub mod robot;
pub mod safety;
pub mod stats;

pub use config::DaemonConfig;
pub use daemon::{Daemon, DaemonHandle, ExitReason, Status};
