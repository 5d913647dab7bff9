//! `symoflow estop` and `symoflow reset`: the local e-stop and its release, through each
//! running daemon's Unix socket (or, for the e-stop, the zenoh e-stop topic).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Result, bail};
use clap::Args;
use symoflow_daemon::safety::socket::{self, DaemonSocket};

#[derive(Debug, Args)]
pub struct EstopArgs {
    /// Only the daemons of this robot [default: every daemon of this user on this machine].
    #[arg(long)]
    pub robot: Option<String>,
    /// One daemon's socket (as its log prints it) instead of looking them up.
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Also (or, with no local daemon, only) press the e-stop on the zenoh e-stop topic of
    /// `--robot`, through this endpoint (e.g. tcp/192.168.1.20:7447).
    #[arg(long, requires = "robot")]
    pub connect: Option<String>,
    /// With --connect: send `released` instead (the e-stop stays latched until a reset).
    #[arg(long, requires = "connect")]
    pub release: bool,
    #[command(flatten)]
    pub login: super::ZenohLogin,
}

#[derive(Debug, Args)]
pub struct ResetArgs {
    /// Only the daemons of this robot [default: every daemon of this user on this machine].
    #[arg(long)]
    pub robot: Option<String>,
    /// One daemon's socket instead of looking them up.
    #[arg(long)]
    pub socket: Option<PathBuf>,
}

fn targets(robot: Option<&str>, socket: Option<&PathBuf>) -> Vec<DaemonSocket> {
    match socket {
        Some(p) => vec![DaemonSocket {
            robot: robot.unwrap_or("?").to_string(),
            pid: 0,
            path: p.clone(),
        }],
        None => socket::find_daemons(&socket::runtime_dir(), robot),
    }
}

fn none_found(robot: Option<&str>) -> String {
    format!(
        "no running daemon{} found in {}",
        robot.map(|r| format!(" of robot {r}")).unwrap_or_default(),
        socket::runtime_dir().display()
    )
}

/// Sends `line` to every target; the answers, and the count of daemons that answered.
#[allow(clippy::print_stdout)]
fn send_all(targets: &[DaemonSocket], line: &str) -> (usize, Vec<String>) {
    let mut ok = 0;
    let mut failed = Vec::new();
    for t in targets {
        match socket::request(&t.path, line) {
            Ok(answer) => {
                println!("{} (pid {}): {answer}", t.robot, t.pid);
                if answer == "latched" || answer == "released" {
                    ok += 1;
                } else {
                    failed.push(format!("{} (pid {}): {answer}", t.robot, t.pid));
                }
            }
            // A socket left by a daemon that died: nobody to stop there.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                let _ = std::fs::remove_file(&t.path);
            }
            Err(e) => failed.push(format!("{}: {e}", t.path.display())),
        }
    }
    (ok, failed)
}

#[allow(clippy::print_stdout)]
pub fn estop(args: EstopArgs) -> Result<()> {
    let list = targets(args.robot.as_deref(), args.socket.as_ref());
    let (ok, failed) = send_all(&list, "estop");
    let mut zenoh_sent = false;
    if let (Some(endpoint), Some(robot)) = (&args.connect, &args.robot) {
        use symoflow_drivers::zenoh::ZenohPublisher;
        let session = args.login.open(endpoint, Duration::from_secs(3))?;
        let key = socket::ESTOP_KEY.replace("{robot}", robot);
        let publisher = ZenohPublisher::declare(&session, &key)?;
        let payload: &[u8] = if args.release {
            b"released"
        } else {
            b"pressed"
        };
        publisher.put(payload)?;
        // Let the sample leave before the session closes.
        std::thread::sleep(Duration::from_millis(200));
        println!(
            "{key}: {}",
            if args.release { "released" } else { "pressed" }
        );
        zenoh_sent = true;
    }
    if !failed.is_empty() {
        bail!("e-stop not confirmed by: {}", failed.join("; "));
    }
    if ok == 0 && !zenoh_sent {
        bail!(
            "{} (is it running as this user? --socket or --connect reach it directly)",
            none_found(args.robot.as_deref())
        );
    }
    Ok(())
}

pub fn reset(args: ResetArgs) -> Result<()> {
    let list = targets(args.robot.as_deref(), args.socket.as_ref());
    let (ok, failed) = send_all(&list, "reset");
    if !failed.is_empty() {
        bail!("{}", failed.join("; "));
    }
    if ok == 0 {
        bail!("{}", none_found(args.robot.as_deref()));
    }
    Ok(())
}
