//! `symoflow bench ...`: speed measurements written as JSON. `bench retarget` times the
//! retargeter (one thread: it never spawns any) on a fixed set of clips, for every shipped robot
//! and both modes, and reports the median frames/s over several repetitions.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Subcommand;
use serde::Serialize;
use symoflow_motion::{Motion, deepmimic, synth};
use symoflow_retarget::{RetargetMode, Retargeter};

use super::retarget::{default_robots_dir, preset_path};

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Retargeting speed (frames/s, one core) for op3 and g1, full and upper body, on synthetic
    /// clips and, when present, the DeepMimic clips of scripts/fetch-mocap.sh.
    Retarget {
        /// Also write the JSON report here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Timed repetitions per robot and mode (the median is reported).
        #[arg(long, default_value_t = 5)]
        repetitions: usize,
        /// Synthetic clips (seed 0, both persons of each).
        #[arg(long, default_value_t = 4)]
        synth_clips: usize,
        /// DeepMimic clip folder [default: ~/.cache/symoflow/deepmimic]; skipped when absent.
        #[arg(long)]
        deepmimic_dir: Option<PathBuf>,
        /// Robots folder [default: as for `symoflow retarget`].
        #[arg(long)]
        robots_dir: Option<PathBuf>,
    },
}

#[derive(Debug, Serialize)]
struct RetargetBench {
    robot: String,
    mode: &'static str,
    dofs: usize,
    frames_per_repetition: usize,
    repetitions: usize,
    median_frames_per_s: f64,
    min_frames_per_s: f64,
    max_frames_per_s: f64,
}

#[derive(Debug, Serialize)]
struct RetargetBenchReport {
    build: &'static str,
    threads: usize,
    clips: Vec<String>,
    results: Vec<RetargetBench>,
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Retarget {
            out,
            repetitions,
            synth_clips,
            deepmimic_dir,
            robots_dir,
        } => bench_retarget(
            out.as_deref(),
            repetitions.max(1),
            synth_clips,
            deepmimic_dir,
            robots_dir,
        ),
    }
}

fn clip_set(synth_clips: usize, deepmimic_dir: Option<PathBuf>) -> Result<Vec<(String, Motion)>> {
    let mut clips = Vec::new();
    for i in 0..synth_clips {
        let c = synth::generate_clip(0, i).clip;
        for (p, m) in c.persons.into_iter().enumerate() {
            clips.push((format!("synth/{}/person{}", c.id, p + 1), m));
        }
    }
    let dir = deepmimic_dir.unwrap_or_else(|| {
        Path::new(&std::env::var_os("HOME").unwrap_or_default()).join(".cache/symoflow/deepmimic")
    });
    if let Ok(rd) = std::fs::read_dir(&dir) {
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "txt"))
            .collect();
        files.sort();
        for f in files {
            let m = deepmimic::read_deepmimic_file(&f)?;
            clips.push((format!("deepmimic/{}", f.display()), m));
        }
    }
    Ok(clips)
}

#[allow(clippy::print_stdout)] // printing the report is this command's job
fn bench_retarget(
    out: Option<&Path>,
    repetitions: usize,
    synth_clips: usize,
    deepmimic_dir: Option<PathBuf>,
    robots_dir: Option<PathBuf>,
) -> Result<()> {
    let robots_dir = robots_dir.unwrap_or_else(default_robots_dir);
    let clips = clip_set(synth_clips, deepmimic_dir)?;
    let frames: usize = clips.iter().map(|(_, m)| m.len()).sum();
    let mut results = Vec::new();
    for robot in ["op3", "g1"] {
        let preset = preset_path(&robots_dir, robot)?;
        for (mode, mode_name) in [
            (RetargetMode::FullBody, "full_body"),
            (RetargetMode::UpperBody, "upper_body"),
        ] {
            let mut r = Retargeter::from_preset_file(&preset, mode)
                .with_context(|| format!("robot {robot}"))?;
            let dofs = r.model().scalar_joints().count();
            let mut rates = Vec::with_capacity(repetitions);
            for _ in 0..repetitions {
                let start = Instant::now();
                for (name, m) in &clips {
                    let traj = r.retarget(m).with_context(|| format!("clip {name}"))?;
                    std::hint::black_box(&traj);
                }
                rates.push(frames as f64 / start.elapsed().as_secs_f64().max(1e-9));
            }
            rates.sort_by(f64::total_cmp);
            results.push(RetargetBench {
                robot: robot.to_string(),
                mode: mode_name,
                dofs,
                frames_per_repetition: frames,
                repetitions,
                median_frames_per_s: rates[rates.len() / 2],
                min_frames_per_s: rates[0],
                max_frames_per_s: rates[rates.len() - 1],
            });
        }
    }
    let report = RetargetBenchReport {
        build: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
        threads: 1,
        clips: clips.into_iter().map(|(n, _)| n).collect(),
        results,
    };
    let json = serde_json::to_string_pretty(&report)?;
    println!("{json}");
    if let Some(path) = out {
        std::fs::write(path, format!("{json}\n"))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
