//! `symoflow bench ...`: speed measurements written as JSON. `bench retarget` times the
//! retargeter (one thread: it never spawns any) on a fixed set of clips, for every shipped robot
//! and both modes, and reports the median frames/s over several repetitions. `bench model`
//! times the Inter-M transformer and the reaction sampler on each CPU backend compiled in.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use serde::Serialize;
use symoflow_model::ModelConfig;
use symoflow_model::backend::available_backends;
use symoflow_model::bench::{BackendBench, ModelBenchOptions, bench_backend};
use symoflow_motion::{Motion, deepmimic, synth};
use symoflow_retarget::{RetargetMode, Retargeter};

use super::retarget::preset_path;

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
        /// DeepMimic clip folder [default: $SYMOFLOW_DEEPMIMIC_DIR, else
        /// ${SYMOFLOW_CACHE:-~/.cache/symoflow}/deepmimic]; skipped when absent.
        #[arg(long)]
        deepmimic_dir: Option<PathBuf>,
        /// Also a human motion file (any `symoflow retarget --input`, e.g. a real BVH capture
        /// from scripts/fetch-bvh.sh); repeat for several.
        #[arg(long, value_name = "FILE")]
        input: Vec<PathBuf>,
        /// Robots folder [default: as for `symoflow retarget`].
        #[arg(long)]
        robots_dir: Option<PathBuf>,
    },
    /// The daemon's own path on the mock robot: partner frame in -> joint command out latency
    /// (model excluded), control tick jitter, the engine's hop at the shipped model and at
    /// `paper`, resident memory; each against the daemon issue's goal.
    Pipeline {
        /// Also write the JSON report here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Daemon config (robot, partner file, model settings) [default: the shipped
        /// daemon/configs/g1-mock.toml].
        #[arg(long)]
        config: Option<PathBuf>,
        /// Partner frames timed for the latency.
        #[arg(long, default_value_t = 2000)]
        latency_frames: usize,
        /// Control rate of the jitter run, Hz.
        #[arg(long, default_value_t = 500.0)]
        jitter_rate_hz: f64,
        /// Length of the jitter run, s.
        #[arg(long, default_value_t = 10.0)]
        jitter_s: f64,
        /// Hops timed per model.
        #[arg(long, default_value_t = 20)]
        hops: usize,
        /// Skip the `paper` config's hop.
        #[arg(long)]
        no_paper: bool,
        /// Threads of the model's pool [default: the config's model.threads, else all cores
        /// but one].
        #[arg(long)]
        model_threads: Option<usize>,
    },
    /// The model's speed on this CPU: the Inter-M forward of one two-person window with the CFG
    /// pair batched (ms, GFLOP/s), a whole reaction generation, one sliding-window hop, and the
    /// backend's f32 matmul ceiling, for every backend compiled in (build with `--features
    /// symoflow-model/ndarray` or `symoflow-model/openblas` to add those).
    Model {
        /// Also write the JSON report here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Model config preset: paper (the figures), small or tiny.
        #[arg(long, default_value = "paper")]
        config: String,
        /// Frames of the window (a multiple of 4).
        #[arg(long, default_value_t = 64)]
        frames: usize,
        /// Sampler steps of the reaction generation.
        #[arg(long, default_value_t = 20)]
        nfe: usize,
        /// Frames of the sliding window a hop is generated in (its last 8 are the new ones).
        #[arg(long, default_value_t = 32)]
        hop_frames: usize,
        /// Sampler steps of a sliding-window hop.
        #[arg(long, default_value_t = 2)]
        hop_nfe: usize,
        /// Where the hop's sampler starts, in [0, 1) (above 0: warm-started from the previous
        /// window's estimate).
        #[arg(long, default_value_t = 0.0)]
        hop_t_start: f32,
        /// Timed forwards (the median is reported).
        #[arg(long, default_value_t = 10)]
        repetitions: usize,
        /// Timed reaction generations.
        #[arg(long, default_value_t = 3)]
        reaction_repetitions: usize,
        /// Backends to measure [default: every one compiled in].
        #[arg(long, value_delimiter = ',')]
        backends: Option<Vec<String>>,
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
            input,
            robots_dir,
        } => bench_retarget(
            out.as_deref(),
            repetitions.max(1),
            synth_clips,
            deepmimic_dir,
            &input,
            robots_dir,
        ),
        BenchCommand::Model {
            out,
            config,
            frames,
            nfe,
            hop_frames,
            hop_nfe,
            hop_t_start,
            repetitions,
            reaction_repetitions,
            backends,
        } => {
            let opts = ModelBenchOptions {
                frames,
                forward_repetitions: repetitions,
                reaction_repetitions,
                nfe,
                hop_frames,
                hop_nfe,
                hop_t_start,
                ..ModelBenchOptions::default()
            };
            bench_model(out.as_deref(), &config, backends, &opts)
        }
        BenchCommand::Pipeline {
            out,
            config,
            latency_frames,
            jitter_rate_hz,
            jitter_s,
            hops,
            no_paper,
            model_threads,
        } => {
            let path = config
                .unwrap_or_else(|| symoflow_daemon::paths::configs_dir().join("g1-mock.toml"));
            let mut config = symoflow_daemon::DaemonConfig::from_file(&path)?;
            if model_threads.is_some() {
                config.model.threads = model_threads;
                config.validate()?;
            }
            if !(symoflow_daemon::config::CONTROL_RATE_RANGE_HZ.0
                ..=symoflow_daemon::config::CONTROL_RATE_RANGE_HZ.1)
                .contains(&jitter_rate_hz)
            {
                anyhow::bail!("--jitter-rate-hz {jitter_rate_hz}: must be in 50..=500");
            }
            if !(jitter_s.is_finite() && jitter_s > 0.0) || latency_frames == 0 || hops == 0 {
                anyhow::bail!("--jitter-s, --latency-frames and --hops must be positive");
            }
            let opts = symoflow_daemon::bench::PipelineBenchOptions {
                config,
                latency_frames,
                jitter_rate_hz,
                jitter_s,
                hops,
                paper: !no_paper,
            };
            let report = symoflow_daemon::bench::bench_pipeline(&opts)
                .with_context(|| format!("bench pipeline with {}", path.display()))?;
            write_report(out.as_deref(), &report)
        }
    }
}

use symoflow_daemon::bench::build_profile;

fn write_report(out: Option<&Path>, report: &impl Serialize) -> Result<()> {
    let json = serde_json::to_string_pretty(report)?;
    #[allow(clippy::print_stdout)] // printing the report is this command's job
    {
        println!("{json}");
    }
    if let Some(path) = out {
        std::fs::write(path, format!("{json}\n"))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct ModelBenchReport {
    build: &'static str,
    cpu_threads: usize,
    cpu: symoflow_model::bench::CpuInfo,
    /// The goals for this machine at the paper config.
    goal_forward_ms: f64,
    goal_hop_ms: f64,
    results: Vec<BackendBench>,
}

fn bench_model(
    out: Option<&Path>,
    config: &str,
    backends: Option<Vec<String>>,
    opts: &ModelBenchOptions,
) -> Result<()> {
    let config = ModelConfig::preset(config)?;
    let backends = backends.unwrap_or_else(|| {
        available_backends()
            .into_iter()
            .filter(|b| matches!(*b, "flex" | "ndarray"))
            .map(str::to_string)
            .collect()
    });
    let mut results = Vec::new();
    for b in &backends {
        eprintln!("bench model: {} on {b} ...", config.name);
        results.push(bench_backend(&config, b, opts).with_context(|| format!("backend {b}"))?);
    }
    let report = ModelBenchReport {
        build: build_profile(),
        cpu_threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu: symoflow_model::bench::cpu_info(),
        goal_forward_ms: 56.0,
        // 8 frames at 30 fps.
        goal_hop_ms: 8.0 / 30.0 * 1e3,
        results,
    };
    write_report(out, &report)
}

fn clip_set(
    synth_clips: usize,
    deepmimic_dir: Option<PathBuf>,
    inputs: &[PathBuf],
) -> Result<Vec<(String, Motion)>> {
    let mut clips = Vec::new();
    for i in 0..synth_clips {
        let c = synth::generate_clip(0, i).clip;
        for (p, m) in c.persons.into_iter().enumerate() {
            clips.push((format!("synth/{}/person{}", c.id, p + 1), m));
        }
    }
    let dir = deepmimic_dir.unwrap_or_else(deepmimic::default_clip_dir);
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
    for f in inputs {
        clips.push((
            f.display().to_string(),
            super::retarget::read_motion(f, None)?,
        ));
    }
    if clips.is_empty() {
        bail!("no clips: --synth-clips 0, no DeepMimic folder and no --input");
    }
    Ok(clips)
}

fn bench_retarget(
    out: Option<&Path>,
    repetitions: usize,
    synth_clips: usize,
    deepmimic_dir: Option<PathBuf>,
    inputs: &[PathBuf],
    robots_dir: Option<PathBuf>,
) -> Result<()> {
    let robots_dir = robots_dir.unwrap_or_else(symoflow_daemon::paths::robots_dir);
    let clips = clip_set(synth_clips, deepmimic_dir, inputs)?;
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
        build: build_profile(),
        threads: 1,
        clips: clips.into_iter().map(|(n, _)| n).collect(),
        results,
    };
    write_report(out, &report)
}
