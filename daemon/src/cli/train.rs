//! `symoflow train vq|flow`: train the VQ-VAE, then the flow transformer, on a dataset in the
//! InterHuman layout, with a progress bar, checkpoints, loss curves (CSV + PNG) and `--resume`.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use symoflow_model::ModelConfig;
use symoflow_model::pipeline::{MINILM_NAME, text_encoder_by_name};
use symoflow_model::train::{
    FlowTrainOptions, LoopOptions, LrSchedule, RunDir, StepReport, VqTrainOptions, train_flow,
    train_vq,
};

#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Stage 1: the motion VQ-VAE.
    Vq(VqArgs),
    /// Stage 2: the Inter-M flow transformer over a trained VQ-VAE's tokens.
    Flow(FlowArgs),
}

#[derive(Debug, Args)]
pub struct Common {
    /// Dataset folder in the InterHuman layout (e.g. from `symoflow data synth`).
    #[arg(long)]
    pub data: PathBuf,
    /// Model config: a preset (tiny, small, paper, paper-interx) or a JSON file with a whole
    /// model config.
    #[arg(long, default_value = "small")]
    pub config: String,
    /// Run folder (checkpoints, train_state.json, loss.csv, loss.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the run in --out from its last checkpoint (same options required).
    #[arg(long)]
    pub resume: bool,
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Batch size [default: the paper's for `paper` (512 VQ / 36 flow), else 32 / 16].
    #[arg(long)]
    pub batch: Option<usize>,
    /// Frames per training window (a multiple of 4).
    #[arg(long, default_value_t = 64)]
    pub window: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Peak learning rate [default: 2e-4, the paper's].
    #[arg(long)]
    pub lr: Option<f64>,
    /// Warm-up fraction of the steps [default: VQ 0.25, flow 0].
    #[arg(long)]
    pub warmup: Option<f64>,
    /// Decay milestones as fractions of the steps, comma separated [default: VQ 0.7,0.85;
    /// flow 0.5,0.7,0.85].
    #[arg(long, value_delimiter = ',')]
    pub milestones: Option<Vec<f64>>,
    /// Decay factor at each milestone [default: VQ 0.1, flow 1/3].
    #[arg(long)]
    pub gamma: Option<f64>,
    #[arg(long, default_value_t = 250)]
    pub checkpoint_every: usize,
    #[arg(long, default_value_t = 10)]
    pub log_every: usize,
    /// Backend: flex (default), ndarray, cuda, wgpu (as compiled in).
    #[arg(long, default_value = symoflow_model::backend::DEFAULT_BACKEND)]
    pub backend: String,
    /// No swap / mirror augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// No progress bar (log lines every 10 % instead).
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct VqArgs {
    #[command(flatten)]
    pub common: Common,
    /// Draw this share (0 to 1] of each batch's windows so rare root placements (a partner
    /// standing off to the side) come as often as common ones (at most 10x a motion's uniform
    /// share); the rest uniformly.
    #[arg(long)]
    pub balance_positions: Option<f32>,
    /// Fine-tune only the decoder of this trained VQ-VAE (RUN/vq.ckpt, the same --config): the
    /// encoder and codebook stay fixed, so motions keep their tokens and a flow trained over that
    /// checkpoint still fits the fine-tuned one.
    #[arg(long, value_name = "VQ_CKPT")]
    pub finetune_decoder: Option<PathBuf>,
    /// With --finetune-decoder: each step replace this share of the tokens (in (0, 1)) by one
    /// of their 8 nearest codes, the target staying the true motion, so the decoder learns to
    /// render a sampler's near-miss tokens smoothly.
    #[arg(long, value_name = "SHARE", requires = "finetune_decoder")]
    pub token_noise: Option<f32>,
}

#[derive(Debug, Args)]
pub struct FlowArgs {
    #[command(flatten)]
    pub common: Common,
    /// The trained VQ-VAE checkpoint (RUN/vq.ckpt of `train vq`).
    #[arg(long)]
    pub vq: PathBuf,
    /// Text encoder: minilm-l6-v2 (default) or hash-N (tests only).
    #[arg(long, default_value = MINILM_NAME)]
    pub text_encoder: String,
    /// Ablation: cross-entropy only, without the motion-consistency loss.
    #[arg(long)]
    pub no_consistency: bool,
    /// Ablation: the naive decomposition (person 1 always leads) instead of the symmetric path.
    #[arg(long)]
    pub naive: bool,
}

/// A preset by name, or a JSON file holding a whole `ModelConfig` (as in a run's
/// train_state.json `config`).
fn model_config(name: &str) -> Result<ModelConfig> {
    if name.ends_with(".json") {
        let text =
            std::fs::read_to_string(name).with_context(|| format!("reading --config {name}"))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing --config {name}"))?;
        let config: ModelConfig = symoflow_model::config::config_from_json(&value)
            .with_context(|| format!("--config {name}"))?;
        config
            .validate()
            .with_context(|| format!("--config {name}"))?;
        return Ok(config);
    }
    Ok(ModelConfig::preset(name)?)
}

fn schedule(c: &Common, base: LrSchedule) -> LrSchedule {
    LrSchedule {
        lr: c.lr.unwrap_or(base.lr),
        warmup_frac: c.warmup.unwrap_or(base.warmup_frac),
        milestones: c.milestones.clone().unwrap_or(base.milestones),
        gamma: c.gamma.unwrap_or(base.gamma),
    }
}

/// Set by SIGINT / SIGTERM: the loop checkpoints at the end of the current step and stops, so
/// `--resume` continues exactly where it was.
fn interrupt_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&flag))
            .context("installing the Ctrl-C handler")?;
    }
    Ok(flag)
}

fn progress_bar(c: &Common, what: &str) -> Result<impl FnMut(&StepReport) -> bool + use<>> {
    let stop = interrupt_flag()?;
    let quiet = c.quiet;
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(c.steps as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} ({per_sec}, eta {eta}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix(what.to_string());
    let what = what.to_string();
    Ok(move |r: &StepReport| {
        bar.set_position(r.step as u64);
        bar.set_message(format!("loss {:.4} lr {:.1e}", r.loss, r.lr));
        let tenth = (r.total / 10).max(1);
        if quiet && (r.step.is_multiple_of(tenth) || r.step == r.total) {
            eprintln!(
                "{what}: step {}/{} loss {:.4} lr {:.1e}",
                r.step, r.total, r.loss, r.lr
            );
        }
        if r.step == r.total {
            bar.finish();
        }
        if stop.load(Ordering::Relaxed) {
            bar.abandon_with_message(format!("interrupted at step {}: checkpointed", r.step));
            eprintln!(
                "{what}: interrupted at step {}; checkpoint written, continue with --resume",
                r.step
            );
            return false;
        }
        true
    })
}

/// The loop options every stage takes from the command line.
fn apply_common(c: &Common, run: &mut LoopOptions, base: LrSchedule) {
    run.batch = c.batch.unwrap_or(run.batch);
    run.window = c.window;
    run.seed = c.seed;
    run.schedule = schedule(c, base);
    run.checkpoint_every = c.checkpoint_every;
    run.log_every = c.log_every;
    run.backend = c.backend.clone();
}

/// Print the run summary; an interrupted run exits 130 (128 + SIGINT, as a shell reports an
/// interrupted command) after its checkpoint.
#[allow(clippy::print_stdout)] // the run summary on stdout is this command's result
fn finish(summary: &impl serde::Serialize, stopped_at: Option<usize>) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(summary)?);
    if stopped_at.is_some() {
        std::process::exit(130);
    }
    Ok(())
}

pub fn run(cmd: TrainCommand) -> Result<()> {
    match cmd {
        TrainCommand::Vq(a) => {
            let c = &a.common;
            let config = model_config(&c.config)?;
            let mut opts = VqTrainOptions::defaults(&config, c.steps);
            apply_common(c, &mut opts.run, LrSchedule::vq_paper());
            opts.augment = !c.no_augment;
            opts.balance_positions = a.balance_positions;
            opts.finetune_decoder = a.finetune_decoder;
            opts.token_noise = a.token_noise;
            let run = RunDir::new(&c.out);
            let mut progress = progress_bar(c, "vq")?;
            let summary = train_vq(&c.data, &config, &opts, &run, c.resume, &mut progress)
                .with_context(|| format!("training the VQ-VAE into {}", c.out.display()))?;
            finish(&summary, summary.stopped_at)?;
        }
        TrainCommand::Flow(a) => {
            let c = &a.common;
            let mut config = model_config(&c.config)?;
            if a.no_consistency {
                config.flow.lambda_vel = 0.0;
                config.flow.lambda_fc = 0.0;
                config.flow.lambda_bl = 0.0;
            }
            config.flow.symmetric = !a.naive;
            let device = symoflow_model::backend::device_by_name(&c.backend)?;
            let encoder = text_encoder_by_name(&a.text_encoder, &device)?;
            if encoder.dim() != config.transformer.text_dim {
                config.transformer.text_dim = encoder.dim();
            }
            let mut opts = FlowTrainOptions::defaults(&config, c.steps, &a.text_encoder);
            apply_common(c, &mut opts.run, LrSchedule::flow_paper());
            opts.augment = !c.no_augment;
            let run = RunDir::new(&c.out);
            let mut progress = progress_bar(c, "flow")?;
            let embed = |s: &[&str]| encoder.embed(s);
            let summary = train_flow(
                &c.data,
                &a.vq,
                &config,
                &opts,
                &embed,
                &run,
                c.resume,
                &mut progress,
            )
            .with_context(|| format!("training the flow transformer into {}", c.out.display()))?;
            finish(&summary, summary.stopped_at)?;
        }
    }
    Ok(())
}
