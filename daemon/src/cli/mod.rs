//! Subcommand implementations.
pub mod bench;
pub mod data;
pub mod eval;
pub mod generate;
pub mod retarget;
pub mod run;
pub mod train;
