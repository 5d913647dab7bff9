//! symoflow-tests: end-to-end tests live in `tests/`; this library only holds helpers they share.

use std::path::PathBuf;

/// Path of the `symoflow` binary that cargo built for these tests.
///
/// Cargo sets `CARGO_BIN_EXE_*` only for the package that owns the binary, so the workspace
/// tests locate it beside their own test executable (`target/<profile>/symoflow`).
pub fn symoflow_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("SYMOFLOW_BIN") {
        return PathBuf::from(p);
    }
    let mut dir = std::env::current_exe().unwrap_or_default();
    dir.pop(); // test executable
    if dir.ends_with("deps") {
        dir.pop();
    }
    dir.join("symoflow")
}
