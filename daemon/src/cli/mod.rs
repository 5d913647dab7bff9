//! Subcommand implementations.
pub mod bench;
pub mod data;
pub mod estop;
pub mod eval;
pub mod experiment;
pub mod generate;
pub mod replay;
pub mod retarget;
pub mod run;
pub mod train;

use std::path::PathBuf;

/// The Python with the sidecar's packages: `--python`, else the venv of
/// scripts/setup-python.sh; an error that says how to make it when it is not there.
pub fn sidecar_python(arg: Option<&PathBuf>) -> Result<PathBuf> {
    let python = arg
        .cloned()
        .unwrap_or_else(symoflow_daemon::paths::venv_python);
    if !python.is_file() {
        bail!(
            "{}: no Python with the sidecar's packages there (run scripts/setup-python.sh, or \
             pass --python)",
            python.display()
        );
    }
    Ok(python)
}

use anyhow::{Context as _, Result, bail};
use symoflow_drivers::zenoh::{Session, UserPassword, ZenohSessionConfig};

/// How a command-line client logs in to a daemon's zenoh endpoint (its `[access]`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohLogin {
    /// User name, where the daemon's [access] users_file requires one.
    #[arg(long, requires = "password_file")]
    pub user: Option<String>,
    /// File whose first line is the password of --user.
    #[arg(long, requires = "user")]
    pub password_file: Option<PathBuf>,
}

impl ZenohLogin {
    /// Opens a session to `endpoint` and waits until a link to it is up: a client that
    /// thinks it published while nobody listened (wrong endpoint, refused login) says so.
    pub fn open(&self, endpoint: &str, wait: std::time::Duration) -> Result<Session> {
        let auth = match (&self.user, &self.password_file) {
            (Some(user), Some(file)) => {
                let text = std::fs::read_to_string(file)
                    .with_context(|| format!("reading --password-file {}", file.display()))?;
                let password = text.lines().next().unwrap_or("").trim_end().to_owned();
                if password.is_empty() {
                    bail!(
                        "--password-file {}: the first line is empty",
                        file.display()
                    );
                }
                Some(UserPassword {
                    user: user.clone(),
                    password,
                })
            }
            _ => None,
        };
        let session = ZenohSessionConfig {
            connect: vec![endpoint.to_owned()],
            auth,
            ..Default::default()
        }
        .open()
        .with_context(|| format!("opening a zenoh session to {endpoint}"))?;
        if !symoflow_drivers::zenoh::wait_for_link(&session, wait) {
            bail!(
                "no zenoh link to {endpoint} within {:.1} s: nothing listens there, or it refused \
                 this login (--user / --password-file)",
                wait.as_secs_f64()
            );
        }
        Ok(session)
    }
}
