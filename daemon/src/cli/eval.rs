//! `symoflow eval`: train the InterCLIP-design evaluator (`eval train-evaluator`), and score a
//! trained model with the InterGen protocol (`eval --task interaction|reaction|online-reaction`):
//! a ground-truth row, then the model's row, as JSON and as a Markdown table like the paper's
//! Tables 1-2, and optionally the generated set as an InterGen `.npz`. The protocol itself is
//! `symoflow_model::eval::protocol`; this file parses and checks the flags and writes the report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use symoflow_daemon::config::DaemonConfig;
use symoflow_daemon::engine::GeneratorSettings;
use symoflow_model::error::ModelError;
use symoflow_model::eval::metrics::{Interval, R_PRECISION_BATCH};
use symoflow_model::eval::motion::{CONTACT_TOLERANCE_S, MotionSummary, SKATE_SPEED_M_S, TOUCH_M};
use symoflow_model::eval::{
    EVALUATOR_FILE, EvalError, EvalGenerator, EvalTask, EvaluatorConfig, EvaluatorStep,
    EvaluatorTrainOptions, ExportSample, GroundTruthQuality, MetricSummary, OnlineSettings,
    Protocol, ProtocolOptions, load_items, run_protocol, train_evaluator, write_intergen_npz,
};
use symoflow_model::eval::{Evaluator, evaluator::SHIPPED_STEPS};
use symoflow_model::flow::SamplerOptions;
use symoflow_model::pipeline::{MINILM_NAME, text_encoder_by_name};
use symoflow_model::text::TextEncoder;
use symoflow_motion::interhuman::{InterHumanDir, Split};

/// Environment variable naming the default evaluator folder.
pub const EVALUATOR_DIR_ENV: &str = "SYMOFLOW_EVALUATOR_DIR";

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvalArgs {
    #[command(subcommand)]
    pub command: Option<EvalCommand>,
    #[command(flatten)]
    pub score: ScoreArgs,
}

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Train the evaluator (contrastive motion + text encoder) on a dataset's train split and
    /// report its ground-truth retrieval accuracy on the test split.
    TrainEvaluator(TrainEvaluatorArgs),
}

#[derive(Debug, Args)]
pub struct TrainEvaluatorArgs {
    /// Dataset folder in the InterHuman layout.
    #[arg(long)]
    pub data: PathBuf,
    /// Evaluator folder (evaluator.ckpt, loss.csv).
    #[arg(long)]
    pub out: PathBuf,
    /// Evaluator preset: tiny or default.
    #[arg(long, default_value = "default")]
    pub config: String,
    #[arg(long, default_value_t = SHIPPED_STEPS)]
    pub steps: usize,
    /// Clips per contrastive batch (capped at the train split's size).
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Text encoder: minilm-l6-v2 (default) or hash-N (tests only).
    #[arg(long, default_value = MINILM_NAME)]
    pub text_encoder: String,
    /// Replications of the ground-truth quality measurement.
    #[arg(long, default_value_t = 20)]
    pub replications: usize,
    /// Replace an evaluator already in --out.
    #[arg(long)]
    pub overwrite: bool,
    #[arg(long, default_value = symoflow_model::backend::DEFAULT_BACKEND)]
    pub backend: String,
    /// No progress bar (log lines every 10 % instead).
    #[arg(long)]
    pub quiet: bool,
}

/// The `--task` flag: [`EvalTask`] with its help text.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Task {
    /// Both persons from the clip's first caption.
    Interaction,
    /// Person 2 given person 1's ground truth (whole clip known in advance).
    Reaction,
    /// Person 2 generated causally, as the daemon does: a sliding window, the partner known
    /// only up to now, the already executed tokens clamped.
    OnlineReaction,
}

impl From<Task> for EvalTask {
    fn from(t: Task) -> Self {
        match t {
            Task::Interaction => EvalTask::Interaction,
            Task::Reaction => EvalTask::Reaction,
            Task::OnlineReaction => EvalTask::OnlineReaction,
        }
    }
}

/// The online reaction's default sliding window and hop, in frames.
pub const ONLINE_WINDOW_FRAMES: usize = symoflow_model::online::WINDOW_FRAMES;
pub const ONLINE_HOP_FRAMES: usize = symoflow_model::online::HOP_FRAMES;

#[derive(Debug, Args)]
pub struct ScoreArgs {
    #[arg(long, value_enum, required = true)]
    pub task: Option<Task>,
    /// Model folder (vq.ckpt + flow.ckpt) [default: $SYMOFLOW_MODEL_DIR, else the shipped
    /// model/default, as for `symoflow generate`].
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Dataset folder in the InterHuman layout.
    #[arg(long, required = true)]
    pub data: Option<PathBuf>,
    /// Report basename: writes BASENAME.json and BASENAME.md.
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Evaluator folder [default: $SYMOFLOW_EVALUATOR_DIR, else MODEL/../evaluator].
    #[arg(long)]
    pub evaluator: Option<PathBuf>,
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Euler steps per agent [default: the model's config].
    #[arg(long)]
    pub nfe: Option<usize>,
    /// Classifier-free guidance scale [default: the model's config].
    #[arg(long)]
    pub cfg: Option<f32>,
    /// How decoded positions are read: the weight of the decoder's velocity channels against
    /// its position channels in a least-squares fusion (0: positions as decoded) [default: 32].
    #[arg(long, allow_negative_numbers = true)]
    pub position_fusion: Option<f32>,
    /// reaction, online-reaction: on clips whose caption asks for touch (handshake, high five,
    /// clapping, hug), sample this many reactions (online: infills per hop) and keep the one
    /// whose hands come within 6 cm of the partner's (online: its newest pose) with the least
    /// body overlap (best-of-N contact guidance; 1 = off).
    #[arg(long, default_value_t = 1)]
    pub contact_candidates: usize,
    /// Sampling temperature of the token draws (>= 0; below 1 sharpens them) [default: the
    /// model's config].
    #[arg(long)]
    pub temperature: Option<f32>,
    /// online-reaction: start each hop's sampler at this time in [0, 1) from the previous
    /// window's estimate of the tokens it shares with this one (0: every hop from scratch).
    /// The hop then costs --nfe forwards over [T, 1).
    #[arg(long, default_value_t = 0.0)]
    pub warm_start: f32,
    /// online-reaction: frames of the sliding window (a multiple of 4, at least the 8-frame
    /// hop, at most the model's limit). A shorter window is a cheaper forward with less context.
    #[arg(long, default_value_t = ONLINE_WINDOW_FRAMES)]
    pub window_frames: usize,
    /// online-reaction: frames of estimates each hop generates past its committed ones, as the
    /// daemon's `model.horizon_frames` (a multiple of 4; hop + horizon within the window). The
    /// committed steps are what is scored; the next window starts from the estimates.
    #[arg(long, default_value_t = 0)]
    pub horizon_frames: usize,
    /// online-reaction: the daemon's anticipation mode (each hop first generates the
    /// partner's unknown future inside the window, then person 2 against it) instead of
    /// holding the partner's last known step.
    #[arg(long)]
    pub anticipation: bool,
    /// online-reaction: score the engine settings of this daemon config: `[model]`
    /// window_frames, hop_frames, horizon_frames, steps_per_hop (as --nfe), guidance (as
    /// --cfg), temperature (as --temperature) and mode (anticipation or causal), no warm start; and
    /// `robot.mode`: `upper_body` (a fixed base) pins the reaction's root where it starts and
    /// re-encodes each hop's committed steps from the pinned motion, as the engine does.
    /// Its `model.position_fusion` and `model.contact_candidates` too. Conflicts with --nfe,
    /// --cfg, --temperature, --position-fusion, --contact-candidates, --warm-start,
    /// --window-frames, --horizon-frames and --anticipation.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with_all = ["nfe", "cfg", "temperature", "position_fusion", "contact_candidates", "warm_start", "window_frames", "horizon_frames", "anticipation"]
    )]
    pub daemon_config: Option<PathBuf>,
    /// Replications (each regenerates the set unless --generate-once).
    #[arg(long, default_value_t = 20)]
    pub replications: usize,
    /// Generate the set once and re-score it in every replication (only the shuffles and
    /// pairs change): faster, but the interval then omits the generation's randomness.
    #[arg(long)]
    pub generate_once: bool,
    /// R-precision / MM-Dist batch (InterGen: 96; at most the split's clips).
    #[arg(long, default_value_t = R_PRECISION_BATCH)]
    pub batch: usize,
    /// Diversity pairs (InterGen: 300; at most the clips scored).
    #[arg(long, default_value_t = 300)]
    pub diversity_pairs: usize,
    /// MultiModality texts (InterGen: 100; capped at the split's clips; 0 skips it).
    #[arg(long, default_value_t = 100)]
    pub mm_texts: usize,
    /// Generations per MultiModality text (InterGen: 30).
    #[arg(long, default_value_t = 30)]
    pub mm_generations: usize,
    /// MultiModality pairs per text (InterGen: 10; at most --mm-generations).
    #[arg(long, default_value_t = 10)]
    pub mm_pairs: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write the (first replication's) generated set as an InterGen .npz.
    #[arg(long)]
    pub export: Option<PathBuf>,
    #[arg(long, default_value = symoflow_model::backend::DEFAULT_BACKEND)]
    pub backend: String,
    /// The transformer's forward: fast (the fused CPU path) or burn (burn's own, on
    /// --backend) [default: fast on the CPU backends, burn on a GPU one].
    #[arg(long, value_parser = super::generate::parse_inference)]
    pub inference: Option<symoflow_model::pipeline::Inference>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The evaluator folder `eval` uses without `--evaluator`: `$SYMOFLOW_EVALUATOR_DIR`, else
/// the folder `evaluator` beside the model folder (as `model/evaluator` beside
/// `model/default`).
pub fn default_evaluator_dir(model: &Path) -> PathBuf {
    if let Some(d) = std::env::var_os(EVALUATOR_DIR_ENV) {
        return PathBuf::from(d);
    }
    model
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .join("evaluator")
}

fn bar(len: usize, prefix: &str, quiet: bool) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(len as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix(prefix.to_string());
    bar
}

#[derive(Debug, Serialize)]
struct TrainEvaluatorReport {
    checkpoint: PathBuf,
    config: EvaluatorConfig,
    text_encoder: String,
    steps_done: usize,
    train_clips: usize,
    train_batch: usize,
    first_loss: f32,
    final_loss: f32,
    logit_scale: f32,
    /// Ground truth against ground truth on the test split.
    ground_truth_quality: GroundTruthQuality,
    /// The R-precision batch used for `ground_truth_quality`.
    ground_truth_batch: usize,
    notes: Vec<String>,
    seconds: f64,
}

#[allow(clippy::print_stdout)] // the summary on stdout is this command's result
fn train_evaluator_cmd(a: TrainEvaluatorArgs) -> Result<()> {
    let started = Instant::now();
    let device = symoflow_model::backend::device_by_name(&a.backend)?;
    let encoder = text_encoder_by_name(&a.text_encoder, &device)
        .with_context(|| format!("loading the text encoder '{}'", a.text_encoder))?;
    let config = EvaluatorConfig::preset(&a.config, encoder.dim())
        .with_context(|| format!("--config {}", a.config))?;
    let mut opts = EvaluatorTrainOptions::with_steps(a.steps);
    opts.batch = a.batch;
    opts.lr = a.lr;
    opts.seed = a.seed;
    opts.backend = a.backend.clone();
    opts.overwrite = a.overwrite;
    opts.log_every = opts.log_every.min(a.steps.max(1));
    // A test split too small for InterGen's batch of 96 is scored in one batch of all of it.
    let test_clips = InterHumanDir::new(&a.data)
        .split_ids(Split::Test)
        .with_context(|| format!("reading the test split of {}", a.data.display()))?
        .len();
    if test_clips < 2 {
        bail!(
            "{}: the test split lists {test_clips} clip(s); the evaluator's quality needs at least 2",
            a.data.display()
        );
    }
    let gt_batch = R_PRECISION_BATCH.min(test_clips);
    let mut notes = Vec::new();
    if gt_batch < R_PRECISION_BATCH {
        notes.push(format!(
            "the test split has {test_clips} clips, fewer than InterGen's R-precision batch of \
             {R_PRECISION_BATCH}: ground-truth quality is measured in batches of {gt_batch} \
             (chance R@1 = 1/{gt_batch})"
        ));
    }

    let pb = bar(a.steps, "evaluator", a.quiet);
    let quiet = a.quiet;
    let mut progress = |s: &EvaluatorStep| {
        pb.set_position(s.step as u64);
        pb.set_message(format!("loss {:.4} lr {:.1e}", s.loss, s.lr));
        let tenth = (s.total / 10).max(1);
        if quiet && (s.step.is_multiple_of(tenth) || s.step == s.total) {
            eprintln!(
                "evaluator: step {}/{} loss {:.4} lr {:.1e}",
                s.step, s.total, s.loss, s.lr
            );
        }
        true
    };
    let (evaluator, summary) = train_evaluator(
        &a.data,
        &config,
        &opts,
        encoder.as_ref(),
        &a.text_encoder,
        &a.out,
        &mut progress,
    )
    .with_context(|| format!("training the evaluator into {}", a.out.display()))?;
    pb.finish_and_clear();
    let quality = evaluator
        .ground_truth_quality(
            &a.data,
            Split::Test,
            encoder.as_ref(),
            gt_batch,
            a.replications,
            a.seed,
        )
        .context("measuring the evaluator's ground-truth quality on the test split")?;
    let report = TrainEvaluatorReport {
        checkpoint: summary.checkpoint,
        config,
        text_encoder: a.text_encoder,
        steps_done: summary.steps_done,
        train_clips: summary.train_clips,
        train_batch: summary.batch,
        first_loss: summary.first_loss,
        final_loss: summary.final_loss,
        logit_scale: summary.logit_scale,
        ground_truth_quality: quality,
        ground_truth_batch: gt_batch,
        notes,
        seconds: started.elapsed().as_secs_f64(),
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

#[derive(Debug, Serialize)]
struct Row {
    name: String,
    metrics: MetricSummary,
    /// Motion-space metrics (jitter, foot skating, interpenetration, contact).
    motion: MotionSummary,
}

#[derive(Debug, Serialize)]
struct EvalReport {
    task: EvalTask,
    model: PathBuf,
    data: PathBuf,
    split: String,
    evaluator: PathBuf,
    evaluator_text_encoder: String,
    model_text_encoder: String,
    clips: usize,
    frames_min: usize,
    frames_max: usize,
    nfe: usize,
    cfg_scale: f32,
    temperature: f32,
    /// The online reaction's warm start (`SamplerOptions::t_start`; 0 = off).
    warm_start: f32,
    /// The online reaction's sliding window, in frames.
    window_frames: usize,
    /// The online reaction's hop, in frames.
    hop_frames: usize,
    /// The online reaction's estimates past each hop, in frames.
    horizon_frames: usize,
    /// The online reaction's anticipation mode.
    anticipation: bool,
    /// Reaction candidates on contact captions (best-of-N contact guidance; 1 = off).
    contact_candidates: usize,
    /// The weight of the decoded velocities in reading positions (0: positions as decoded).
    position_fusion: f32,
    /// The daemon config the online reaction's settings came from (`--daemon-config`).
    daemon_config: Option<PathBuf>,
    protocol: Protocol,
    mm_texts: usize,
    mm_generations: usize,
    generate_once: bool,
    rows: Vec<Row>,
    export: Option<PathBuf>,
    notes: Vec<String>,
    seconds: f64,
}

fn fmt_interval(i: &Interval) -> String {
    format!("{:.3} ± {:.3}", i.mean, i.conf)
}

fn markdown(r: &EvalReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "# SyMoFlow evaluation: {} ({} split, {} clips)\n\n",
        r.task.name(),
        r.split,
        r.clips
    ));
    s.push_str(
        "| Method | R@1 ↑ | R@2 ↑ | R@3 ↑ | FID ↓ | MM-Dist ↓ | Diversity → | MModality ↑ |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        let m = &row.metrics;
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            row.name,
            fmt_interval(&m.r_precision[0]),
            fmt_interval(&m.r_precision[1]),
            fmt_interval(&m.r_precision[2]),
            fmt_interval(&m.fid),
            fmt_interval(&m.mm_dist),
            fmt_interval(&m.diversity),
            m.multimodality
                .as_ref()
                .map_or_else(|| "-".to_string(), fmt_interval),
        ));
    }
    s.push_str(
        "\n| Method | Accel. m/s² (P1 / P2) | × GT | Jerk m/s³ (P1 / P2) | × GT | Token-boundary accel. × inside (P2) | Foot skating m/s (P2) | Skating frames (P2) | Penetration cm | Frames > 2 cm | Closest hands cm | − GT cm | Touch rate |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        let m = &row.motion;
        let opt = |i: &Option<Interval>, scale: f64| {
            i.as_ref().map_or_else(
                || "-".to_string(),
                |i| format!("{:.2} ± {:.2}", i.mean * scale, i.conf * scale),
            )
        };
        s.push_str(&format!(
            "| {} | {:.3} / {:.3} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} | {:.3} | {:.3} | {:.2} | {:.3} | {} | {} | {} |\n",
            row.name,
            m.acceleration[0].mean,
            m.acceleration[1].mean,
            m.acceleration_ratio[0],
            m.acceleration_ratio[1],
            m.jerk[0].mean,
            m.jerk[1].mean,
            m.jerk_ratio[0],
            m.jerk_ratio[1],
            m.boundary_ratio[1].mean,
            m.foot_skating[1].mean,
            m.skating_frames[1].mean,
            m.penetration_m.mean * 100.0,
            m.penetration_frames.mean,
            opt(&m.closest_m, 100.0),
            opt(&m.closest_excess_m, 100.0),
            opt(&m.touch_rate, 1.0),
        ));
    }
    s.push_str(&format!(
        "\nMotion metrics on joint positions (person 1's canonical frame, the clips' frame rate), \
         mean over clips: acceleration and jerk over all joints and frames, × GT their ratio to \
         the ground truth's; token-boundary acceleration over inside-token acceleration; foot \
         skating as the horizontal speed of grounded ankles and feet, skating frames those \
         faster than {SKATE_SPEED_M_S} m/s; penetration the deepest overlap of the two capsule \
         bodies outside allowed contacts, per frame; on the {} clips whose caption asks for \
         touch, the closest distance of person 2's hands to the partner's hands (hug: torso), \
         its excess over the ground truth's, and the share touching (< {} cm) within the \
         ground truth's contact window ± {CONTACT_TOLERANCE_S} s.{}\n",
        r.rows.first().map_or(0, |row| row.motion.contact_clips),
        TOUCH_M * 100.0,
        if r.task == EvalTask::Interaction {
            ""
        } else {
            " Contact and penetration are measured against the real partner (ground-truth \
             person 1), as the robot meets it."
        }
    ));
    s.push_str(&format!(
        "\nModel `{}`, NFE {}, CFG {}, warm start {}; evaluator `{}` ({}); R-precision batch {}, diversity \
         pairs {}, MultiModality {} texts x {} generations x {} pairs; {} replications, mean ± \
         1.96 std / sqrt(n).\n\n",
        r.model.display(),
        r.nfe,
        r.cfg_scale,
        r.warm_start,
        r.evaluator.display(),
        r.evaluator_text_encoder,
        r.protocol.batch,
        r.protocol.diversity_pairs,
        r.mm_texts,
        r.mm_generations,
        r.protocol.multimodality_pairs,
        r.protocol.replications,
    ));
    for n in &r.notes {
        s.push_str(&format!("- {n}\n"));
    }
    s
}

/// The flags that apply to some tasks only (`--task online-reaction`'s, the reaction tasks'
/// `--contact-candidates`), refused for the other tasks.
fn check_task_flags(a: &ScoreArgs, task: EvalTask) -> Result<()> {
    if a.contact_candidates == 0 {
        bail!("--contact-candidates must be at least 1 (1: no contact guidance)");
    }
    if a.contact_candidates > 1 && task == EvalTask::Interaction {
        bail!("--contact-candidates applies to --task reaction and online-reaction only");
    }
    if task == EvalTask::OnlineReaction {
        return Ok(());
    }
    let given = [
        ("--warm-start", a.warm_start != 0.0),
        ("--window-frames", a.window_frames != ONLINE_WINDOW_FRAMES),
        ("--horizon-frames", a.horizon_frames != 0),
        ("--anticipation", a.anticipation),
        ("--daemon-config", a.daemon_config.is_some()),
    ];
    if let Some((flag, _)) = given.iter().find(|(_, on)| *on) {
        bail!("{flag} applies to --task online-reaction only");
    }
    Ok(())
}

/// The online reaction's settings and, with `--daemon-config`, the daemon's sampler options
/// (the engine's own mapping of its `[model]` section, `GeneratorSettings::from_config`).
fn online_settings(a: &ScoreArgs) -> Result<(OnlineSettings, Option<SamplerOptions>)> {
    let Some(path) = &a.daemon_config else {
        let online = OnlineSettings {
            window_frames: a.window_frames,
            hop_frames: ONLINE_HOP_FRAMES,
            horizon_frames: a.horizon_frames,
            anticipation: a.anticipation,
            pin_root: false,
            contact_candidates: a.contact_candidates,
        };
        return Ok((online, None));
    };
    let cfg = DaemonConfig::from_file(path).context("--daemon-config")?;
    let g = GeneratorSettings::from_config(&cfg);
    let online = OnlineSettings {
        window_frames: g.window_frames,
        hop_frames: g.hop_frames,
        horizon_frames: g.horizon_frames,
        anticipation: g.anticipation,
        pin_root: g.pin_root,
        contact_candidates: g.contact_candidates,
    };
    Ok((online, Some(g.options)))
}

/// `e` from [`OnlineSettings::validate`] with the flag (or file) its value came from.
fn online_settings_error(a: &ScoreArgs, e: ModelError) -> anyhow::Error {
    let flag = match (&a.daemon_config, &e) {
        (Some(p), _) => format!("--daemon-config {} ([model] section)", p.display()),
        (None, ModelError::InvalidConfig { field, .. }) if *field == "horizon_frames" => {
            format!("--horizon-frames {}", a.horizon_frames)
        }
        (None, _) => format!("--window-frames {}", a.window_frames),
    };
    anyhow::Error::new(e).context(flag)
}

#[allow(clippy::print_stdout)] // the report on stdout is this command's result
fn score_cmd(a: ScoreArgs) -> Result<()> {
    let started = Instant::now();
    let (Some(task), Some(data), Some(out)) = (a.task, a.data.clone(), a.out.clone()) else {
        bail!("eval needs --task, --data and --out (or the train-evaluator subcommand)");
    };
    let task = EvalTask::from(task);
    check_task_flags(&a, task)?;
    let (online, daemon_options) = online_settings(&a)?;
    let model_dir = a
        .model
        .clone()
        .unwrap_or_else(symoflow_daemon::paths::model_dir);
    let split: Split = a
        .split
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--split {}: {e}", a.split))?;
    if a.replications == 0 {
        bail!("--replications must be at least 1");
    }
    let eval_dir = a
        .evaluator
        .clone()
        .unwrap_or_else(|| default_evaluator_dir(&model_dir));
    let eval_ckpt = eval_dir.join(EVALUATOR_FILE);
    if !eval_ckpt.is_file() {
        bail!(
            "no evaluator at {}: train one with `symoflow eval train-evaluator --data DIR --out {}` \
             (or pass --evaluator EVAL_DIR, or set ${EVALUATOR_DIR_ENV})",
            eval_ckpt.display(),
            eval_dir.display()
        );
    }
    let mut model = super::generate::load_model(&model_dir, &a.backend, a.inference)?;
    if let Some(path) = &a.daemon_config {
        // The engine decodes with the config's fusion (checked by online_settings above).
        let cfg = DaemonConfig::from_file(path).context("--daemon-config")?;
        model
            .set_position_fusion(cfg.model.position_fusion)
            .context("--daemon-config: model.position_fusion")?;
    }
    if let Some(w) = a.position_fusion {
        model.set_position_fusion(w).context("--position-fusion")?;
    }
    let device = model.device.clone();
    let options = match daemon_options {
        Some(o) => o,
        None => {
            let mut o: SamplerOptions = model.config.flow.sampler_options()?;
            o.nfe = a.nfe.unwrap_or(o.nfe);
            o.cfg_scale = a.cfg.unwrap_or(o.cfg_scale);
            o.temperature = a.temperature.unwrap_or(o.temperature);
            o.t_start = a.warm_start;
            o
        }
    };
    options.validate()?;
    if task == EvalTask::OnlineReaction {
        online
            .validate(&model)
            .map_err(|e| online_settings_error(&a, e))?;
    }
    let evaluator = Evaluator::load(&eval_ckpt, &device)
        .with_context(|| format!("loading the evaluator {}", eval_ckpt.display()))?;
    let model_encoder = text_encoder_by_name(&model.text_encoder, &device).with_context(|| {
        format!(
            "the text encoder '{}' the model was trained with",
            model.text_encoder
        )
    })?;
    let eval_encoder: Box<dyn TextEncoder> = if evaluator.text_encoder == model.text_encoder {
        // Loading MiniLM twice costs seconds and memory for nothing.
        text_encoder_by_name(&model.text_encoder, &device)?
    } else {
        text_encoder_by_name(&evaluator.text_encoder, &device).with_context(|| {
            format!(
                "the text encoder '{}' the evaluator was trained with",
                evaluator.text_encoder
            )
        })?
    };

    let items = load_items(&data, split, model.max_frames())?;
    let n = items.len();
    let protocol = Protocol {
        batch: a.batch,
        diversity_pairs: a.diversity_pairs,
        multimodality_pairs: a.mm_pairs,
        replications: a.replications,
        seed: a.seed,
        ..Protocol::default()
    };
    let hint = format!(
        "the {} split has {n} clips: lower --batch (now {}) and --diversity-pairs (now {}) to \
         at most that",
        split.name(),
        a.batch,
        a.diversity_pairs
    );
    // The library would see an empty set after dropping the incomplete batch; say why here.
    let scored = n.checked_div(a.batch).map_or(0, |k| k * a.batch);
    if a.batch == 0 || scored == 0 {
        bail!("--batch {}: {hint}", a.batch);
    }
    if a.diversity_pairs > scored {
        bail!(
            "--diversity-pairs {}: only {scored} clips are scored (full batches of {}); {hint}",
            a.diversity_pairs,
            a.batch
        );
    }
    let run = ProtocolOptions {
        protocol,
        mm_texts: a.mm_texts,
        mm_generations: a.mm_generations,
        generate_once: a.generate_once,
    };
    // The flag's, or the daemon config's where one is scored (they conflict).
    let contact_candidates = online.contact_candidates;
    let generator = EvalGenerator::new(
        &model,
        &items,
        task,
        options,
        online,
        model_encoder.as_ref(),
    )?
    .with_contact_candidates(contact_candidates)
    .map_err(|e| anyhow::anyhow!("--contact-candidates: {e}"))?;
    let pb = bar(run.generations(n), "generate", a.quiet);
    let outcome = run_protocol(
        &generator,
        &evaluator,
        eval_encoder.as_ref(),
        &run,
        &mut |done| pb.set_position(done as u64),
    )
    .map_err(|e| match e {
        EvalError::Scoring { replication, .. } => {
            let hint = match replication {
                None => hint.clone(),
                Some(_) => format!(
                    "{hint}; --mm-pairs {} at most --mm-generations {}",
                    a.mm_pairs, a.mm_generations
                ),
            };
            anyhow::Error::new(e).context(hint)
        }
        e => e.into(),
    })?;
    pb.finish_and_clear();
    let mm_texts = outcome.mm_texts;

    let export = match &a.export {
        Some(path) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let samples: Vec<ExportSample> = outcome
                .first_set
                .into_iter()
                .zip(&items)
                .map(|([p1, p2], item)| ExportSample {
                    person1: p1,
                    person2: p2,
                    text: item.caption.clone(),
                })
                .collect();
            write_intergen_npz(path, &samples)
                .with_context(|| format!("exporting the generated set to {}", path.display()))?;
            Some(path.clone())
        }
        None => None,
    };

    let mut notes = vec![
        "Numbers come from this project's evaluator (InterCLIP design, trained here), not the \
         official InterCLIP: comparable between models it scores, not with published tables."
            .to_string(),
        "MultiModality uses InterGen's scale (plain mean distance of unscaled embeddings), not \
         InterMask's 3x."
            .to_string(),
        "Each clip is generated from its first caption at its length rounded down to a \
         multiple of 4 (at most the model's limit); ground truth is scored at the same length."
            .to_string(),
        "The ground-truth row scores ground truth against itself; its MModality is not defined."
            .to_string(),
        "The VQ round-trip row is the ground truth encoded to tokens and decoded (both persons): \
         what the VQ-VAE alone does to real motion."
            .to_string(),
    ];
    if contact_candidates > 1 {
        notes.push(format!(
            "Contact guidance: on clips whose caption asks for touch, {} {} sampled and \
             the one kept whose hands come within 6 cm of the partner's contact points{} with the \
             least body overlap (shortfall beyond 6 cm + mean overlap depth; ties keep the first).",
            contact_candidates,
            if task == EvalTask::OnlineReaction {
                "infills a hop"
            } else {
                "reactions"
            },
            if task == EvalTask::OnlineReaction {
                " (the partner's newest known pose, over the steps the hop commits)"
            } else {
                ""
            }
        ));
    }
    if task == EvalTask::Reaction {
        notes.push(
            "Reaction: person 2 generated given person 1's whole ground-truth motion (offline); \
             person 1 is scored as the VQ-VAE reconstructs it."
                .to_string(),
        );
    }
    if task == EvalTask::OnlineReaction {
        notes.push(format!(
            "Online reaction: person 2 generated causally by the daemon's engine code \
             (StreamingReaction: the partner's frames pushed as they become known, a hop \
             whenever enough have arrived) in a sliding window of {} frames with a hop of {} \
             frames and {} frames of estimates past each hop; at each hop the partner is known \
             only up to now (its tokens encoded from those frames alone) and person 2's already \
             committed tokens are clamped (infill). Person 2 is scored as the robot executes \
             it: each hop's committed steps, decoded at the end. Simplifications: the \
             partner's unknown future inside the window is {}; the first decision also commits \
             the first hop; clips are capped at the model's limit like the offline tasks.{}",
            online.window_frames,
            online.hop_frames,
            online.horizon_frames,
            if online.anticipation {
                "generated first (anticipation: the roles swapped, its known past clamped)"
            } else {
                "filled by repeating its last known token step"
            },
            if options.t_start > 0.0 {
                format!(
                    " Warm start: each hop's sampler starts at t = {} from the mixture path \
                     around the previous window's estimate of the shared tokens ({} steps over \
                     [t, 1)); the tokens new to the window start from the partner's.",
                    options.t_start, options.nfe
                )
            } else {
                String::new()
            }
        ));
    }
    if let Some(path) = &a.daemon_config {
        notes.push(format!(
            "Engine settings from the daemon config {} ([model]: window_frames, hop_frames, \
             horizon_frames, steps_per_hop as NFE, guidance as CFG, temperature, mode; the \
             daemon's linear scheduler) and robot.mode: {}",
            path.display(),
            if online.pin_root {
                "a fixed base (upper_body): the reaction's root pinned where it starts, each \
                 hop's committed steps re-encoded from the pinned motion as the engine does; \
                 the pinned reaction is scored"
            } else {
                "a free root (full_body): the reaction is scored as generated"
            }
        ));
    }
    if a.generate_once {
        notes.push(
            "--generate-once: one generated set re-scored in every replication; the interval \
             omits the generation's randomness."
                .to_string(),
        );
    }
    if a.batch != R_PRECISION_BATCH || a.diversity_pairs != 300 || mm_texts != 100 {
        notes.push(format!(
            "Protocol scaled down from InterGen's (batch 96, 300 diversity pairs, 100 \
             MultiModality texts) to batch {}, {} pairs, {mm_texts} texts for this set of {n} \
             clips.",
            a.batch, a.diversity_pairs
        ));
    }
    let frames: Vec<usize> = items.iter().map(|i| i.frames).collect();
    let name = model_dir
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    let report = EvalReport {
        task,
        model: model_dir,
        data,
        split: split.name().to_string(),
        evaluator: eval_dir,
        evaluator_text_encoder: evaluator.text_encoder.clone(),
        model_text_encoder: model.text_encoder.clone(),
        clips: n,
        frames_min: frames.iter().copied().min().unwrap_or(0),
        frames_max: frames.iter().copied().max().unwrap_or(0),
        nfe: options.nfe,
        cfg_scale: options.cfg_scale,
        temperature: options.temperature,
        warm_start: options.t_start,
        window_frames: online.window_frames,
        hop_frames: online.hop_frames,
        horizon_frames: online.horizon_frames,
        anticipation: online.anticipation,
        contact_candidates,
        position_fusion: model.position_fusion(),
        daemon_config: a.daemon_config.clone(),
        protocol: run.protocol,
        mm_texts,
        mm_generations: a.mm_generations,
        generate_once: a.generate_once,
        rows: vec![
            Row {
                name: "Ground truth".into(),
                metrics: outcome.ground_truth,
                motion: outcome.ground_truth_motion,
            },
            Row {
                name: "VQ round trip (ground truth encoded and decoded)".into(),
                metrics: outcome.round_trip,
                motion: outcome.round_trip_motion,
            },
            Row {
                name: format!("SyMoFlow ({name})"),
                metrics: outcome.model,
                motion: outcome.model_motion,
            },
        ],
        export,
        notes,
        seconds: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&report)?;
    let with_ext = |ext: &str| {
        let mut s = out.as_os_str().to_os_string();
        s.push(ext);
        PathBuf::from(s)
    };
    let json_path = with_ext(".json");
    let md_path = with_ext(".md");
    if let Some(dir) = json_path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(&json_path, &json)
        .with_context(|| format!("writing {}", json_path.display()))?;
    std::fs::write(&md_path, markdown(&report))
        .with_context(|| format!("writing {}", md_path.display()))?;
    println!("{json}");
    Ok(())
}

pub fn run(args: EvalArgs) -> Result<()> {
    match args.command {
        Some(EvalCommand::TrainEvaluator(a)) => train_evaluator_cmd(a),
        None => score_cmd(args.score),
    }
}
