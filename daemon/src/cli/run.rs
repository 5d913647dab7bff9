//! `symoflow run`: the daemon itself. Also `symoflow check-config`, `symoflow config schema`
//! and `symoflow status`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use symoflow_daemon::config::{DaemonConfig, LogFormat};
use symoflow_daemon::daemon::write_report;
use symoflow_daemon::{Daemon, ExitReason, Status, paths};
use symoflow_drivers::SystemClock;

/// The config `symoflow run` uses without `--config`: the OP3 on mock hardware reacting to
/// the bundled partner motion.
pub const DEFAULT_CONFIG: &str = "op3-mock.toml";

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Daemon config (TOML) [default: the shipped daemon/configs/op3-mock.toml: mock
    /// hardware, a bundled partner motion].
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Stop by itself after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the run's counters and figures as JSON here when it ends.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Override the config's prompt.
    #[arg(long)]
    pub prompt: Option<String>,
    /// Log format (overrides telemetry.log_format).
    #[arg(long, value_parser = ["text", "json"])]
    pub log_format: Option<String>,
    /// No live status line on the terminal.
    #[arg(long)]
    pub quiet: bool,
    /// Record the run to this MCAP file (partner frames, plans, commands and measured joint
    /// states in ROS 2 CDR, supervisor events, the status once a second; Foxglove opens it).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct CheckConfigArgs {
    /// The config file to check.
    pub file: PathBuf,
    /// Also print the safety limits in force: the robot's safety.toml under the file's
    /// [safety], per joint, and the separation, workspace and watchdog settings.
    #[arg(long)]
    pub limits: bool,
    /// Also print the zenoh access control the [access] section generates, as the
    /// `access_control` block of a zenoh config (a router in front of the daemon needs it).
    #[arg(long)]
    pub access: bool,
}

#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print the JSON Schema of the daemon config.
    Schema,
}

#[derive(Debug, Args)]
pub struct StatusArgs {
    /// zenoh endpoint of the daemon's telemetry session, e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub connect: String,
    /// Status key [default: symoflow/<robot>/status].
    #[arg(long)]
    pub key: Option<String>,
    /// Robot name in the default key.
    #[arg(long, default_value = "op3")]
    pub robot: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
    /// Print the whole status as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub login: super::ZenohLogin,
}

fn default_config() -> PathBuf {
    paths::configs_dir().join(DEFAULT_CONFIG)
}

fn load(path: &Path) -> Result<DaemonConfig> {
    Ok(DaemonConfig::from_file(path)?)
}

#[allow(clippy::print_stdout)]
pub fn check_config(args: CheckConfigArgs) -> Result<()> {
    let c = load(&args.file)?;
    let files = symoflow_daemon::robot::RobotFiles::load(&c.robots_dir(), &c.robot.name)
        .with_context(|| format!("{}: robot.name = {:?}", args.file.display(), c.robot.name))?;
    let limits = files
        .safety_limits(&files.joint_names(), &c.safety)
        .with_context(|| format!("{}: [safety]", args.file.display()))?;
    println!(
        "{}: ok (robot {} with {} joints, partner {:?}, driver {}, {} Hz)",
        args.file.display(),
        c.robot.name,
        files.joint_names().len(),
        c.partner.source,
        c.driver.kind(),
        c.control.rate_hz
    );
    for e in c.open_endpoints() {
        println!(
            "warning: zenoh listens on {e} beyond loopback and no [access] section says who \
             may publish partner frames, prompts and e-stops"
        );
    }
    if args.limits {
        print!("{}", limits_table(&limits));
    }
    if args.access {
        match &c.access {
            Some(a) => println!("{}", a.rules(&c)?.to_json5()),
            None => println!("no [access] section: every peer may publish on every key"),
        }
    }
    Ok(())
}

/// The limits in force, for an operator.
fn limits_table(l: &symoflow_daemon::safety::SafetyLimits) -> String {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v}"));
    let mut out = format!(
        "{:<28} {:>16} {:>8} {:>9} {:>9} {:>7} {:>9} {:>8}\n",
        "joint", "range rad", "vel r/s", "acc r/s2", "jerk r/s3", "eff Nm", "dev rad", "step rad"
    );
    for (name, j) in l.joints.iter().zip(&l.per_joint) {
        out.push_str(&format!(
            "{:<28} {:>16} {:>8} {:>9} {:>9} {:>7} {:>9} {:>8}\n",
            name,
            format!("[{:+.3}, {:+.3}]", j.lo_rad, j.hi_rad),
            j.velocity_rad_s,
            j.acceleration_rad_s2,
            opt(j.jerk_rad_s3),
            opt(j.effort_nm),
            j.max_deviation_rad,
            j.max_step_rad
        ));
    }
    if l.separation_enabled {
        out.push_str(&format!(
            "separation: stop at {} m, full speed beyond {} m, {} allowed contact(s)\n",
            l.min_separation_m,
            l.slow_separation_m,
            l.allowed_contacts.len()
        ));
    } else {
        out.push_str("separation: off\n");
    }
    match &l.workspace {
        Some(w) => out.push_str(&format!(
            "workspace: {} within {:?} .. {:?} m\n",
            w.frames.join(", "),
            w.min_m,
            w.max_m
        )),
        None => out.push_str("workspace: none\n"),
    }
    match l.self_collision_min_m {
        Some(m) => out.push_str(&format!(
            "self collision: the robot's own collision geoms kept {m} m apart\n"
        )),
        None => out.push_str("self collision: off\n"),
    }
    out.push_str(&format!(
        "watchdog: hold after {} ms, {:?} after {} ms; overrun hold after {} ms; e-stop {:?}\n",
        l.hold_after_ms,
        l.stale_action,
        l.disable_after_ms,
        l.overrun_hold_after_ms,
        l.estop_action
    ));
    out
}

#[allow(clippy::print_stdout)]
pub fn config(cmd: ConfigCommand) -> Result<()> {
    match cmd {
        ConfigCommand::Schema => {
            println!(
                "{}",
                serde_json::to_string_pretty(&DaemonConfig::json_schema())?
            );
        }
    }
    Ok(())
}

fn init_logs(format: LogFormat, level: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => b.try_init(),
        LogFormat::Json => b.json().try_init(),
    };
}

fn mtime(p: &Path) -> Option<SystemTime> {
    std::fs::metadata(p).and_then(|m| m.modified()).ok()
}

fn status_line(s: &Status) -> String {
    let hop = s.engine.hop_ms.summary();
    format!(
        "{:?} | t {:.1}s | partner {:.0} Hz, {} in, {} dropped | hops {} (p50 {:.0} ms), overruns {} | ticks {}, missed {} | plans {}",
        s.state,
        s.uptime_s,
        s.input.rate_hz,
        s.input.ingested,
        s.input.drops.values().sum::<u64>(),
        s.engine.hops,
        hop.p50.unwrap_or(0.0),
        s.engine.overruns,
        s.control.ticks,
        s.control.missed_ticks,
        s.control.plans_taken,
    )
}

/// What the robot did, for a person.
pub fn summary(s: &Status) -> String {
    let mut out = String::new();
    let c = &s.control;
    let hop = s.engine.hop_ms.summary();
    let lat = c.command_latency_ms.summary();
    let jit = c.tick_jitter_ms.summary();
    out.push_str(&format!(
        "robot {} on {}: {:.1} s, {} control ticks at {} Hz ({} missed), final state {:?}, peak memory {:.0} MB\n",
        s.robot,
        s.driver,
        s.uptime_s,
        c.ticks,
        c.rate_hz,
        c.missed_ticks,
        c.state,
        s.peak_rss_mb.unwrap_or(f64::NAN)
    ));
    let drops: Vec<String> = s
        .input
        .drops
        .iter()
        .filter(|(_, n)| **n > 0)
        .map(|(k, n)| format!("{n} {k}"))
        .collect();
    out.push_str(&format!(
        "partner: {} frames received, {} ingested at 30 fps, dropped: {}\n",
        s.input.received,
        s.input.ingested,
        if drops.is_empty() {
            "none".to_string()
        } else {
            drops.join(", ")
        }
    ));
    if let Some(line) = serde_json::to_value(&s.input.link)
        .ok()
        .and_then(|v| link_line(&v))
    {
        out.push_str(&format!("partner link: {line}\n"));
    }
    let hop_times = match (hop.p50, hop.p99) {
        (Some(p50), Some(p99)) => format!("hop p50 {p50:.1} ms / p99 {p99:.1} ms"),
        _ => "no hop timed".to_string(),
    };
    out.push_str(&format!(
        "engine: {} hops, {} plans, {} overruns, {hop_times}; prompt {:?}\n",
        s.engine.hops, s.engine.plans_published, s.engine.overruns, s.engine.prompt
    ));
    out.push_str(&format!(
        "control: command latency p50 {:.3} / p99 {:.3} ms, tick jitter p99 {:.3} ms, {} range clamps, {} step limits, {} ticks past a plan's end\n",
        lat.p50.unwrap_or(f64::NAN),
        lat.p99.unwrap_or(f64::NAN),
        jit.p99.unwrap_or(f64::NAN),
        c.range_clamps,
        c.step_limits,
        c.starved_ticks
    ));
    let sep = |v: Option<f64>| {
        v.map_or("never within the slow-down distance".to_string(), |d| {
            format!("{d:.2} m")
        })
    };
    let interventions: Vec<String> = c
        .safety
        .interventions
        .iter()
        .filter(|(_, n)| n.ticks > 0)
        .map(|(k, n)| format!("{k} {} ({} ticks)", n.episodes, n.ticks))
        .collect();
    out.push_str(&format!(
        "safety: closest to the partner {}, {}; e-stop {}\n",
        sep(c.safety.min_separation_m),
        if interventions.is_empty() {
            "no interventions".to_string()
        } else {
            format!("interventions (episodes): {}", interventions.join(", "))
        },
        if c.latch.latched {
            format!("LATCHED ({})", c.latch.reasons.join(", "))
        } else {
            format!(
                "released ({} trips, {} resets)",
                c.latch.trips, c.latch.resets
            )
        }
    ));
    if let Some(a) = &s.access {
        let peers: Vec<String> = a
            .refused_by_peer
            .iter()
            .map(|(p, n)| format!("{p} {n}"))
            .collect();
        out.push_str(&format!(
            "access: {} messages refused{}{}\n",
            a.refused,
            if peers.is_empty() {
                String::new()
            } else {
                format!(" (by peer: {})", peers.join(", "))
            },
            a.read_error
                .as_ref()
                .map_or(String::new(), |e| format!("; counters unreadable: {e}"))
        ));
    }
    let mut moved: Vec<(f64, usize)> = c
        .travel_rad
        .iter()
        .enumerate()
        .map(|(i, t)| (*t, i))
        .collect();
    moved.sort_by(|a, b| b.0.total_cmp(&a.0));
    out.push_str("joints that moved most (travel, range of commands):\n");
    for (t, i) in moved.iter().take(6) {
        out.push_str(&format!(
            "  {:<28} {:>6.2} rad  [{:+.2}, {:+.2}]\n",
            c.joints.get(*i).map_or("?", String::as_str),
            t,
            c.min_rad.get(*i).copied().unwrap_or(f64::NAN),
            c.max_rad.get(*i).copied().unwrap_or(f64::NAN)
        ));
    }
    if let Some(e) = c.last_error.as_ref().or(s.engine.last_error.as_ref()) {
        out.push_str(&format!("last error: {e}\n"));
    }
    out
}

#[allow(clippy::print_stdout, clippy::print_stderr)]
pub fn run(args: RunArgs) -> Result<u8> {
    let path = args.config.clone().unwrap_or_else(default_config);
    let mut config = load(&path)?;
    if let Some(p) = &args.prompt {
        config.model.prompt = p.clone();
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    let format = match args.log_format.as_deref() {
        Some("json") => LogFormat::Json,
        Some(_) => LogFormat::Text,
        None => config.telemetry.log_format,
    };
    init_logs(format, &config.telemetry.log_level);
    if args.config.is_none() {
        tracing::info!(config = %path.display(), "no --config: the shipped mock-hardware demo");
    }
    let stop = Arc::new(AtomicBool::new(false));
    let hup = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).context("signal handler")?;
    }
    signal_hook::flag::register(signal_hook::consts::SIGHUP, Arc::clone(&hup))
        .context("signal handler")?;
    let options = symoflow_daemon::daemon::StartOptions {
        record: args.record.clone(),
    };
    let handle = Daemon::start_with(config, Arc::new(SystemClock), &options)
        .with_context(|| format!("starting the daemon from {}", path.display()))?;
    // SIGUSR1 latches the e-stop at the next control tick (the handler only sets a flag).
    signal_hook::flag::register(signal_hook::consts::SIGUSR1, handle.latch().signal_flag())
        .context("signal handler")?;
    let started = Instant::now();
    let live = !args.quiet && std::io::stderr().is_terminal();
    let mut seen = mtime(&path);
    let mut last_line = Instant::now();
    let mut last_record = Instant::now();
    while !stop.load(Ordering::Relaxed) && !handle.stopping() {
        std::thread::sleep(Duration::from_millis(50));
        if args.record.is_some() && last_record.elapsed() >= Duration::from_secs(1) {
            last_record = Instant::now();
            handle.record_status();
        }
        if args
            .duration
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        let changed = mtime(&path);
        if hup.swap(false, Ordering::Relaxed) || changed != seen {
            seen = changed;
            match DaemonConfig::from_file(&path) {
                // A refusal is counted and logged by reload itself.
                Ok(new) => {
                    if let Ok(o) = handle.reload(new) {
                        tracing::info!(applied = ?o.applied, need_restart = ?o.need_restart, "reload");
                    }
                }
                Err(e) => handle.reload_unreadable(&e),
            }
        }
        if live && last_line.elapsed() > Duration::from_millis(500) {
            last_line = Instant::now();
            eprint!("\r\x1b[2K{}", status_line(&handle.status()));
        }
    }
    if live {
        eprintln!();
    }
    let status = handle.shutdown();
    print!("{}", summary(&status));
    if let Some(r) = &args.report {
        write_report(r, &status).with_context(|| format!("writing {}", r.display()))?;
        println!("report: {}", r.display());
    }
    if let Some(r) = &args.record {
        println!("recording: {} (MCAP; Foxglove opens it)", r.display());
    }
    let exit = status.exit.unwrap_or(ExitReason::Stopped);
    if exit != ExitReason::Stopped {
        eprintln!("error: the daemon ended: {exit:?}");
    }
    Ok(exit.exit_code())
}

#[allow(clippy::print_stdout)]
pub fn status(args: StatusArgs) -> Result<()> {
    use symoflow_drivers::zenoh::ZenohSubscriber;
    let session = args.login.open(
        &args.connect,
        Duration::from_secs_f64(args.timeout.clamp(0.1, 60.0)),
    )?;
    let key = args
        .key
        .clone()
        .unwrap_or_else(|| format!("symoflow/{}/status", args.robot));
    let sub = ZenohSubscriber::declare(&session, &key, 4)?;
    let Some(p) = sub.recv_timeout(Duration::from_secs_f64(args.timeout.max(0.1)))? else {
        bail!(
            "no status on `{key}` within {} s (is the daemon running with telemetry.zenoh set?)",
            args.timeout
        );
    };
    let v: serde_json::Value = serde_json::from_slice(&p.payload)
        .with_context(|| format!("status on `{key}` is not JSON"))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let refused = v["access"]["refused"].as_u64();
        let link = link_line(&v["input"]["link"]);
        let s: StatusView = serde_json::from_value(v)?;
        println!(
            "{} on {}: {} for {:.1} s; partner {:.0} Hz ({} dropped); {} hops, {} overruns; {} ticks, {} missed",
            s.robot,
            s.driver,
            s.state,
            s.uptime_s,
            s.input.rate_hz,
            s.input.drops.values().sum::<u64>(),
            s.engine.hops,
            s.engine.overruns,
            s.control.ticks,
            s.control.missed_ticks
        );
        if let Some(line) = link {
            println!("partner link: {line}");
        }
        if let Some(n) = refused {
            println!("access control: {n} messages refused");
        }
    }
    Ok(())
}

/// A motion-capture source's link (`input.link` of the status JSON) on one line; `None` for
/// sources without one.
fn link_line(link: &serde_json::Value) -> Option<String> {
    let l = link.as_object()?;
    let text = |k: &str| l.get(k).and_then(|v| v.as_str()).unwrap_or("?").to_string();
    let num = |k: &str| l.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    let mut out = format!(
        "{} {} {}",
        text("protocol"),
        text("endpoint"),
        if l.get("connected").and_then(serde_json::Value::as_bool) == Some(true) {
            "connected"
        } else {
            "NOT connected"
        }
    );
    if let Some(v) = l.get("server_version").and_then(|v| v.as_str()) {
        out.push_str(&format!(" (server {v})"));
    }
    out.push_str(&format!(
        ", {:.0} Hz, {} frames, {} reconnects, {} restarts",
        l.get("frame_rate_hz")
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0),
        num("frames"),
        num("reconnects"),
        num("restarts")
    ));
    if let Some(lat) = l.get("latency_ms").and_then(|v| v.as_object()) {
        let f = |k: &str| {
            lat.get(k)
                .and_then(serde_json::Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        out.push_str(&format!(
            ", latency p50 {:.1} / p99 {:.1} ms",
            f("p50_ms"),
            f("p99_ms")
        ));
    }
    if let Some(drops) = l.get("drops").and_then(|v| v.as_object())
        && !drops.is_empty()
    {
        let d: Vec<String> = drops
            .iter()
            .map(|(k, n)| format!("{} {k}", n.as_u64().unwrap_or(0)))
            .collect();
        out.push_str(&format!(", dropped: {}", d.join(", ")));
    }
    Some(out)
}

#[derive(Debug, serde::Deserialize)]
struct StatusView {
    robot: String,
    driver: String,
    state: String,
    uptime_s: f64,
    input: InputView,
    engine: EngineView,
    control: ControlView,
}
#[derive(Debug, serde::Deserialize)]
struct InputView {
    rate_hz: f64,
    drops: std::collections::BTreeMap<String, u64>,
}
#[derive(Debug, serde::Deserialize)]
struct EngineView {
    hops: u64,
    overruns: u64,
}
#[derive(Debug, serde::Deserialize)]
struct ControlView {
    ticks: u64,
    missed_ticks: u64,
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod link_line_tests {
    use super::link_line;

    #[test]
    fn a_link_reads_as_one_line_and_a_missing_one_as_none() {
        let v = serde_json::json!({
            "protocol": "natnet", "endpoint": "192.168.1.10:1510", "connected": true,
            "server_version": "4.1.0.0", "datagrams": 900, "frames": 880,
            "frame_rate_hz": 119.6, "drops": {"not_tracked": 3}, "reconnects": 1,
            "restarts": 0, "latency_ms": {"p50_ms": 0.4, "p99_ms": 2.25, "max_ms": 3.0, "samples": 600},
            "server_latency_ms": 4.1, "since_last_s": 0.01
        });
        assert_eq!(
            link_line(&v).unwrap(),
            "natnet 192.168.1.10:1510 connected (server 4.1.0.0), 120 Hz, 880 frames, 1 reconnects, \
             0 restarts, latency p50 0.4 / p99 2.2 ms, dropped: 3 not_tracked"
        );
        assert_eq!(link_line(&serde_json::Value::Null), None);
    }
}
