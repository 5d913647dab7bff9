//! Subcommand implementations.
pub mod data;
