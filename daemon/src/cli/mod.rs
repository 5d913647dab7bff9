//! Subcommand implementations.
pub mod bench;
pub mod data;
pub mod retarget;
