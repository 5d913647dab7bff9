//! `symoflow retarget`: a human motion file onto a robot's joint trajectory (CSV or NPZ), with a
//! quality report (end-effector error after scaling, joint-limit violations, jitter in and out,
//! retargeting speed).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;
use symoflow_daemon::paths;
use symoflow_daemon::robot::{PRESET_FILE, RobotFiles};
use symoflow_motion::Motion;
use symoflow_motion::io::{MotionReadOptions, parse_joint_map, read_motion_file};
use symoflow_motion::skeleton::Joint;
use symoflow_retarget::{
    QualityReport, RetargetMode, Retargeter, SmoothingReport, assess, assess_smoothing,
    trajectory_csv, trajectory_npz,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Base and every joint follow the human.
    FullBody,
    /// Only the preset's upper-body joints move; legs hold their posture, the base stays.
    UpperBody,
}

impl From<ModeArg> for RetargetMode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::FullBody => RetargetMode::FullBody,
            ModeArg::UpperBody => RetargetMode::UpperBody,
        }
    }
}

#[derive(Debug, Args)]
pub struct RetargetArgs {
    /// Robot name: a folder of the robots directory holding `retarget.toml` (op3, g1).
    #[arg(long)]
    pub robot: String,
    /// Human motion: .bvh, .npy (InterHuman person file), .txt (DeepMimic) or .mvnx (Xsens MVN).
    #[arg(long)]
    pub input: PathBuf,
    /// Output joint trajectory: .csv or .npz.
    #[arg(long)]
    pub out: PathBuf,
    /// BVH joint names no preset knows: SMPL-22 joint = source joint, comma separated
    /// (e.g. `pelvis=Hips,left_wrist=LeftHand`); wins over the preset.
    #[arg(long, value_name = "SMPL=SOURCE,...", value_parser = parse_joint_map_arg)]
    pub joint_map: Option<BTreeMap<Joint, String>>,
    /// Which part of the robot follows the human: full_body (base and all joints) or
    /// upper_body (waist and arms; legs hold their posture, the base stays).
    #[arg(long, default_value = "full_body", value_parser = parse_mode)]
    pub mode: ModeArg,
    /// Robots folder [default: $SYMOFLOW_ROBOTS_DIR, else the source tree's robots/].
    #[arg(long)]
    pub robots_dir: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Leave out the smoothing report (the lag and error the output smoothing costs, measured
    /// by solving the clip twice more: unsmoothed and streamed).
    #[arg(long)]
    pub no_smoothing_report: bool,
}

/// Accepts `full_body` as well as clap's `full-body`.
fn parse_mode(s: &str) -> Result<ModeArg, String> {
    ModeArg::from_str(&s.replace('_', "-"), true)
        .map_err(|_| format!("unknown mode {s:?} (full_body or upper_body)"))
}

/// `--joint-map pelvis=Hips,left_wrist=LeftHand`: SMPL-22 joint -> the file's joint name.
pub fn parse_joint_map_arg(s: &str) -> Result<BTreeMap<Joint, String>, String> {
    parse_joint_map(s).map_err(|e| e.to_string())
}

/// Reads any supported human motion file ([`read_motion_file`]: chosen by extension), with
/// the `--joint-map` overrides for a BVH file.
pub fn read_motion(path: &Path, joint_map: Option<&BTreeMap<Joint, String>>) -> Result<Motion> {
    let options = joint_map
        .map(|m| MotionReadOptions::with_joint_map(m.clone()))
        .unwrap_or_default();
    Ok(read_motion_file(path, &options)?)
}

/// The preset file of a robot, with a clear error when it is not there.
pub fn preset_path(robots_dir: &Path, robot: &str) -> Result<PathBuf> {
    Ok(RobotFiles::robot_dir(robots_dir, robot)?.join(PRESET_FILE))
}

#[derive(Debug, Serialize)]
struct Report<'a> {
    robot: &'a str,
    mode: &'a str,
    input: String,
    output: String,
    fps: f32,
    joints: usize,
    retarget_frames_per_s: f64,
    #[serde(flatten)]
    quality: QualityReport,
    /// `None` with `--no-smoothing-report`.
    smoothing: Option<SmoothingReport>,
}

#[allow(clippy::print_stdout)] // printing the report is this command's job
pub fn run(args: RetargetArgs) -> Result<()> {
    let robots_dir = args.robots_dir.clone().unwrap_or_else(paths::robots_dir);
    let preset = preset_path(&robots_dir, &args.robot)?;
    let ext = args
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("csv" | "npz")) {
        bail!(
            "output {}: unknown format (expected .csv or .npz)",
            args.out.display()
        );
    }
    let motion = read_motion(&args.input, args.joint_map.as_ref())?;
    let mode = RetargetMode::from(args.mode);
    let mut retargeter = Retargeter::from_preset_file(&preset, mode)
        .with_context(|| format!("robot {}", args.robot))?;
    let start = Instant::now();
    let traj = retargeter
        .retarget(&motion)
        .with_context(|| format!("retargeting {}", args.input.display()))?;
    let elapsed_s = start.elapsed().as_secs_f64();
    let quality = assess(&retargeter, &motion, &traj)?;
    let smoothing = if args.no_smoothing_report {
        None
    } else {
        Some(assess_smoothing(&retargeter, &motion)?)
    };
    let bytes = if ext.as_deref() == Some("csv") {
        trajectory_csv(retargeter.model(), &traj)?.into_bytes()
    } else {
        trajectory_npz(retargeter.model(), &traj)?
    };
    symoflow_motion::npy::write_atomic(&args.out, &bytes)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let report = Report {
        robot: &args.robot,
        mode: match mode {
            RetargetMode::FullBody => "full_body",
            RetargetMode::UpperBody => "upper_body",
        },
        input: args.input.display().to_string(),
        output: args.out.display().to_string(),
        fps: motion.fps(),
        joints: traj.joint_names.len(),
        retarget_frames_per_s: motion.len() as f64 / elapsed_s.max(1e-9),
        quality,
        smoothing,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", text_report(&report));
    }
    if report.quality.range_violations + report.quality.velocity_violations > 0 {
        // The library enforces the limits by construction: a violation is a bug, not bad input.
        bail!(
            "{} range and {} velocity violations in the output",
            report.quality.range_violations,
            report.quality.velocity_violations
        );
    }
    Ok(())
}

fn text_report(r: &Report<'_>) -> String {
    let q = &r.quality;
    let mut s = format!(
        "{} -> {} ({}, {}): {} frames at {} fps, {} joints\n",
        r.input, r.output, r.robot, r.mode, r.quality.frames, r.fps, r.joints
    );
    s += &format!(
        "end-effector error (m, after scaling): mean {:.4}, max {:.4}\n",
        q.end_effector_error.mean_m, q.end_effector_error.max_m
    );
    for p in &q.per_target {
        s += &format!(
            "  {:<15} mean {:.4}  max {:.4}\n",
            p.human, p.error.mean_m, p.error.max_m
        );
    }
    s += &format!(
        "hand/foot error (m): mean {:.4}, max {:.4}\n",
        q.hand_foot_error.mean_m, q.hand_foot_error.max_m
    );
    match &q.planted_foot_drift {
        Some(d) => {
            s += &format!(
                "planted feet: {} contacts over {} foot-frames; robot foot drift while planted (cm): mean {:.2}, max {:.2}\n",
                d.episodes,
                d.planted_frames,
                d.mean_m * 100.0,
                d.max_m * 100.0
            );
        }
        None => s += "planted feet: none (upper-body mode, or no foot stands still)\n",
    }
    s += &format!(
        "joint-limit violations: {} range, {} velocity\n",
        q.range_violations, q.velocity_violations
    );
    s += &format!(
        "self-collision: {} frames with an overlapping pair, closest pair {:.4} m\n",
        q.self_penetration_frames, q.min_self_distance_m
    );
    s += &format!(
        "jitter (mean |jerk| of end effectors, m/s^3): human targets {:.2}, robot {:.2}; joints {:.2} rad/s^3\n",
        q.jitter_in_m_s3, q.jitter_out_m_s3, q.joint_jitter_rad_s3
    );
    if let Some(m) = &r.smoothing {
        s += &format!(
            "smoothing against the unsmoothed solve (hand/foot {:.4} m, joints {:.1} rad/s^3):\n",
            m.unsmoothed_hand_foot_error_m, m.unsmoothed_joint_jitter_rad_s3
        );
        for (name, c) in [
            ("whole clip (this output)", &m.whole_clip),
            ("streaming (the daemon)", &m.streaming),
        ] {
            s += &format!(
                "  {name:<25} lag {:>6.1} ms, adds {:.4} m hand/foot error, joints {:.1} rad/s^3\n",
                c.lag_ms, c.added_error_m, c.joint_jitter_rad_s3
            );
        }
    }
    s += &format!(
        "retargeting speed: {:.0} frames/s\n",
        r.retarget_frames_per_s
    );
    s
}
