//! symoflow-tests: end-to-end tests live in `tests/`; this library only holds helpers they share.

use std::path::{Path, PathBuf};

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

/// Run the `symoflow` binary with `args`, without the environment variables in `unset` (so a
/// developer's settings do not leak into a test).
#[allow(clippy::expect_used)] // a test helper: failing loudly is its job
pub fn run_symoflow(args: &[&str], unset: &[&str]) -> std::process::Output {
    let mut cmd = std::process::Command::new(symoflow_bin());
    cmd.args(args);
    for var in unset {
        cmd.env_remove(var);
    }
    cmd.output()
        .expect("the symoflow binary runs (build it with cargo build --workspace --all-targets)")
}

/// A path as the `&str` a command line takes (test paths are UTF-8).
#[allow(clippy::expect_used)] // a test helper: failing loudly is its job
pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}

/// The repository root (the parent of this crate).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// The project venv's python (see [`symoflow_motion::testing::venv_python`]).
pub fn venv_python() -> PathBuf {
    symoflow_motion::testing::venv_python()
}

/// The stdout of a `symoflow` run that must have succeeded; else a panic that shows the status,
/// stdout and stderr.
#[allow(clippy::panic)] // a test helper: failing loudly is its job
pub fn expect_success(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The stderr of a `symoflow` run that must have failed.
pub fn expect_failure(out: &std::process::Output) -> String {
    assert!(!out.status.success(), "expected a failure");
    String::from_utf8_lossy(&out.stderr).into_owned()
}
