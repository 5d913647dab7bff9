//! Where the daemon finds the robots folder and the shipped model: `$SYMOFLOW_*` first, then
//! next to the binary (an installed layout: `bin/symoflow` beside `share/symoflow/...`), then
//! the source tree the binary was built from.

use std::path::{Path, PathBuf};

/// Environment variable naming the robots folder.
pub const ROBOTS_DIR_ENV: &str = "SYMOFLOW_ROBOTS_DIR";
/// Environment variable naming the default model folder.
pub const MODEL_DIR_ENV: &str = "SYMOFLOW_MODEL_DIR";

fn beside_binary(rel: &str) -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?.parent()?.join("share/symoflow").join(rel);
    dir.is_dir().then_some(dir)
}

/// The robots folder (one sub-folder per robot).
pub fn robots_dir() -> PathBuf {
    if let Some(d) = std::env::var_os(ROBOTS_DIR_ENV) {
        return PathBuf::from(d);
    }
    beside_binary("robots").unwrap_or_else(|| source_tree().join("robots"))
}

/// The shipped default model folder.
pub fn model_dir() -> PathBuf {
    if let Some(d) = std::env::var_os(MODEL_DIR_ENV) {
        return PathBuf::from(d);
    }
    beside_binary("model").unwrap_or_else(|| source_tree().join("model/default"))
}

/// The daemon's shipped configs.
pub fn configs_dir() -> PathBuf {
    source_tree().join("daemon/configs")
}

/// The source tree the binary was built from.
pub fn source_tree() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// Threads for the model: every core but one, so the control loop keeps a core.
pub fn default_model_threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .saturating_sub(1)
        .max(1)
}

/// The sidecar's Python: the venv `scripts/setup-python.sh` makes (`$SYMOFLOW_VENV`, else
/// `.venv`; a relative path is taken from the source tree).
pub fn venv_python() -> PathBuf {
    let venv =
        std::env::var_os("SYMOFLOW_VENV").map_or_else(|| PathBuf::from(".venv"), PathBuf::from);
    source_tree().join(venv).join("bin/python")
}

/// The sidecar's source folder (`python -m symoflow_sim` runs there).
pub fn sim_dir() -> PathBuf {
    source_tree().join("sim")
}
