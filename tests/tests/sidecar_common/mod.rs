//! The MuJoCo sidecar as a child process for the end-to-end tests: started from the project's
//! venv (a missing venv fails the test with the command to run, never skips it), SIGTERM and
//! a bounded wait on stop, killed on drop.

#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const START_TIMEOUT: Duration = Duration::from_secs(30);
const STOP_TIMEOUT: Duration = Duration::from_secs(10);

pub use symoflow_tests::{repo_root, venv_python};

/// The sidecar child: SIGTERM then kill on drop, so no test failure leaves it running.
pub struct Sidecar {
    child: Child,
    pub link: PathBuf,
    report: PathBuf,
    stderr: PathBuf,
}

impl Sidecar {
    /// Starts `python -m symoflow_sim` with `args` (robot, scene, mode) and a report in
    /// `dir`; `link_flag` names the pty link option (`--dynamixel-pty` or `--slcan-pty`).
    pub fn start(dir: &Path, link_flag: &str, args: &[&str]) -> Self {
        let link = dir.join("bus");
        let mut all: Vec<String> = args.iter().map(|a| (*a).to_owned()).collect();
        all.push(link_flag.to_owned());
        all.push(link.to_str().unwrap().to_owned());
        let mut s = Self::spawn(dir, &all, &link);
        s.link = link;
        s
    }

    /// Starts `python -m symoflow_sim ARGS --report DIR/report.json` and waits (bounded) until
    /// `ready` exists (a pty link or a `--ready-file`).
    pub fn spawn(dir: &Path, args: &[String], ready: &Path) -> Self {
        let python = venv_python();
        assert!(
            python.exists(),
            "{} is missing: run scripts/setup-python.sh to create the sidecar's venv",
            python.display()
        );
        let report = dir.join("report.json");
        let stderr = dir.join("sidecar.stderr");
        let child = Command::new(&python)
            .args(["-m", "symoflow_sim"])
            .args(args)
            .arg("--report")
            .arg(&report)
            // A bound on the child's life even if this process is killed.
            .args(["--duration-s", "180"])
            .current_dir(repo_root().join("sim"))
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .expect("start the sidecar");
        let mut s = Self {
            child,
            link: ready.to_path_buf(),
            report,
            stderr,
        };
        let deadline = Instant::now() + START_TIMEOUT;
        while std::fs::symlink_metadata(ready).is_err() {
            if let Some(status) = s.child.try_wait().unwrap() {
                panic!("sidecar exited with {status}: {}", s.stderr_text());
            }
            assert!(
                Instant::now() < deadline,
                "the sidecar was not ready ({}) within {START_TIMEOUT:?}: {}",
                ready.display(),
                s.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        s
    }

    pub fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// The child's process id (for fault injection: SIGSTOP, SIGKILL).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGKILL: the sidecar dies mid-motion, its report unwritten.
    pub fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// SIGTERM, wait (bounded), and the JSON report.
    pub fn stop(mut self) -> serde_json::Value {
        let pid = self.child.id().to_string();
        let sent = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        assert!(sent.success());
        let deadline = Instant::now() + STOP_TIMEOUT;
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            assert!(Instant::now() < deadline, "sidecar ignored SIGTERM");
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(
            status.success(),
            "sidecar: {status}: {}",
            self.stderr_text()
        );
        let text = std::fs::read_to_string(&self.report).unwrap();
        serde_json::from_str(&text).unwrap()
    }
}

impl Drop for Sidecar {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
