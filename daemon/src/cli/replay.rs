//! `symoflow replay FILE.mcap` (re-run a recording, check it reproduces) and `symoflow render
//! FILE.mcap` (a video of a recording, through the MuJoCo sidecar's renderer).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use symoflow_daemon::replay::{PlanSource, Recording, replay};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PlansArg {
    /// Re-run the engine (the model the recording's config names) from its recorded inputs.
    Rerun,
    /// Follow the plans the recording holds (no model needed; checks the control loop alone).
    Recorded,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A recording made by `symoflow run --record` (a file cut short is replayed up to its
    /// last complete chunk).
    pub file: PathBuf,
    /// Where the control loop's plans come from.
    #[arg(long, value_enum, default_value_t = PlansArg::Rerun)]
    pub plans: PlansArg,
    /// Write the replay's report (JSON) here.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Exit status when the replay differs from the recording.
pub const EXIT_DIFFERS: u8 = 3;

#[allow(clippy::print_stdout)] // the verdict is this command's output
pub fn run(args: &ReplayArgs) -> Result<u8> {
    let rec = Recording::read(&args.file)?;
    let source = match args.plans {
        PlansArg::Rerun => PlanSource::Rerun,
        PlansArg::Recorded => PlanSource::Recorded,
    };
    println!(
        "replaying {} ({}, {} ticks, {} plans, {} inputs{})",
        args.file.display(),
        rec.meta.robot,
        rec.ticks.len(),
        rec.plans.len(),
        rec.inputs.len(),
        if rec.cut_short.is_some() {
            ", cut short: up to its last complete chunk"
        } else {
            ""
        }
    );
    let report = replay(&rec, source)?;
    let text = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &args.report {
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(e) = &report.engine {
        println!(
            "engine: {} frames, {} hops, {}/{} plans equal to the recorded ones (largest difference {:e} m)",
            e.frames, e.hops, e.plans_equal, e.plans, e.max_abs_diff_m
        );
    }
    let c = &report.control;
    println!(
        "control: {} ticks, {}/{} commands equal to the recorded ones (largest difference {:e} rad)",
        c.ticks, c.commands_equal, c.commands_recorded, c.max_abs_diff_rad
    );
    if report.lost_inputs > 0 {
        println!(
            "warning: the recording lacks {} replay inputs (the writer fell behind): exact only up to the first",
            report.lost_inputs
        );
    }
    if report.reproduced {
        println!("reproduced: every plan and command is the recorded one");
        return Ok(0);
    }
    let first = report
        .engine
        .as_ref()
        .and_then(|e| e.first_difference.clone())
        .or_else(|| c.first_difference.clone())
        .unwrap_or_default();
    eprintln!("error: the replay differs from the recording: {first}");
    Ok(EXIT_DIFFERS)
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A recording made by `symoflow run --record`.
    pub file: PathBuf,
    /// The video to write (.mp4 or .gif) [default: FILE with .mp4].
    #[arg(long, short)]
    pub out: Option<PathBuf>,
    /// Frames per second of the video.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=240))]
    pub fps: u32,
    /// A second panel with the robot alone, from its front.
    #[arg(long)]
    pub close_up: bool,
    /// The Python with the sidecar's packages [default: the venv scripts/setup-python.sh
    /// makes: $SYMOFLOW_VENV, else .venv, from the source tree].
    #[arg(long)]
    pub python: Option<PathBuf>,
}

#[allow(clippy::print_stdout)] // where the video went
pub fn render(args: &RenderArgs) -> Result<()> {
    if !args.file.is_file() {
        bail!("{}: no such recording", args.file.display());
    }
    let sim = symoflow_daemon::paths::sim_dir();
    let python = super::sidecar_python(args.python.as_ref())?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.file.with_extension("mp4"));
    // The renderer runs in sim/: paths as the user typed them, made absolute.
    let file = std::path::absolute(&args.file)?;
    let out = std::path::absolute(&out)?;
    let mut cmd = std::process::Command::new(&python);
    cmd.current_dir(&sim)
        .args(["-m", "symoflow_sim.render", "--mcap"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .arg("--fps")
        .arg(args.fps.to_string());
    if args.close_up {
        cmd.arg("--close-up");
    }
    let status = cmd
        .status()
        .with_context(|| format!("starting {}", python.display()))?;
    if !status.success() {
        bail!("rendering {} failed ({status})", args.file.display());
    }
    println!("video: {}", out.display());
    Ok(())
}
