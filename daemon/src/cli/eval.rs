//! `symoflow eval`: train the InterCLIP-design evaluator (`eval train-evaluator`), and score a
//! trained model with the InterGen protocol (`eval --task interaction|reaction`): a
//! ground-truth row, then the model's row, as JSON and as a Markdown table like the paper's
//! Tables 1-2, and optionally the generated set as an InterGen `.npz`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use symoflow_model::eval::metrics::{Interval, MetricValues, R_PRECISION_BATCH, evaluate_fixed};
use symoflow_model::eval::{
    EVALUATOR_FILE, EvaluatorConfig, EvaluatorStep, EvaluatorTrainOptions, ExportSample,
    GroundTruthQuality, MetricSummary, MotionPair, Protocol, ReplicationInput, score_replication,
    train_evaluator, write_intergen_npz,
};
use symoflow_model::eval::{Evaluator, evaluator::SHIPPED_STEPS};
use symoflow_model::flow::SamplerOptions;
use symoflow_model::online::{OnlineReaction, OnlineReactionConfig};
use symoflow_model::pipeline::{GeneratedPair, MINILM_NAME, SymoflowModel, text_encoder_by_name};
use symoflow_model::text::TextEncoder;
use symoflow_motion::InteractionClip;
use symoflow_motion::features::{Feature262, encode_pair};
use symoflow_motion::interhuman::{InterHumanDir, Split};
use symoflow_motion::rng::Rng;

/// Environment variable naming the default evaluator folder.
pub const EVALUATOR_DIR_ENV: &str = "SYMOFLOW_EVALUATOR_DIR";

/// One generated set reused across replications (`--generate-once`): motion embeddings and,
/// when MultiModality is scored, the groups of generations per text.
type FixedSet = (Vec<Vec<f32>>, Option<Vec<Vec<Vec<f32>>>>);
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// Both persons from the clip's first caption.
    Interaction,
    /// Person 2 given person 1's ground truth (whole clip known in advance).
    Reaction,
    /// Person 2 generated causally, as the daemon does: a sliding window, the partner known
    /// only up to now, the already executed tokens clamped.
    OnlineReaction,
}

impl Task {
    fn name(self) -> &'static str {
        match self {
            Task::Interaction => "interaction",
            Task::Reaction => "reaction",
            Task::OnlineReaction => "online-reaction",
        }
    }
}

/// The online reaction's sliding window and hop, in frames.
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
    /// online-reaction: start each hop's sampler at this time in [0, 1) from the previous
    /// window's estimate of the tokens it shares with this one (0: every hop from scratch).
    /// The hop then costs --nfe forwards over [T, 1).
    #[arg(long, default_value_t = 0.0)]
    pub warm_start: f32,
    /// online-reaction: frames of the sliding window (a multiple of 4, at least the 8-frame
    /// hop, at most the model's limit). A shorter window is a cheaper forward with less context.
    #[arg(long, default_value_t = ONLINE_WINDOW_FRAMES)]
    pub window_frames: usize,
    /// online-reaction: the daemon's anticipation mode (each hop first generates the
    /// partner's unknown future inside the window, then person 2 against it) instead of
    /// holding the partner's last known step.
    #[arg(long)]
    pub anticipation: bool,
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

/// One clip of the split, ready to generate from and to score.
struct Item {
    clip: InteractionClip,
    caption: String,
    /// Frames generated (and of ground truth scored): the clip's feature frames rounded down
    /// to a multiple of 4, at most the model's limit.
    frames: usize,
    gt: [Vec<Feature262>; 2],
}

fn load_items(data: &Path, split: Split, max_frames: usize) -> Result<Vec<Item>> {
    let dir = InterHumanDir::new(data);
    let ids = dir
        .split_ids(split)
        .with_context(|| format!("reading the {} split of {}", split.name(), data.display()))?;
    if ids.is_empty() {
        bail!(
            "{}: the {} split lists no clips",
            data.display(),
            split.name()
        );
    }
    let mut items = Vec::with_capacity(ids.len());
    for id in &ids {
        let clip = dir.read_clip(id)?;
        let caption = clip
            .captions
            .first()
            .cloned()
            .with_context(|| format!("clip '{id}' in {} has no caption", data.display()))?;
        let pf = encode_pair(&clip).with_context(|| format!("encoding clip '{id}'"))?;
        let frames = (pf.person1.len() / 4 * 4).min(max_frames / 4 * 4);
        if frames == 0 {
            bail!(
                "clip '{id}' in {} has {} frames; generating needs at least 5",
                data.display(),
                clip.persons[0].frames().len()
            );
        }
        let mut p1 = pf.person1;
        let mut p2 = pf.person2;
        p1.truncate(frames);
        p2.truncate(frames);
        items.push(Item {
            clip,
            caption,
            frames,
            gt: [p1, p2],
        });
    }
    Ok(items)
}

struct Generator<'a> {
    model: &'a SymoflowModel,
    task: Task,
    options: SamplerOptions,
    /// The online reaction's window, in frames.
    window_frames: usize,
    /// The online reaction generates the partner's future too.
    anticipation: bool,
    /// Per item, the model's text embedding of its caption.
    texts: Vec<Vec<f32>>,
}

impl Generator<'_> {
    fn generate(
        &self,
        item: &Item,
        index: usize,
        samples: usize,
        seed: u64,
    ) -> Result<Vec<[Vec<Feature262>; 2]>> {
        let text = &self.texts[index];
        let r = match self.task {
            Task::Interaction => {
                self.model
                    .generate_interaction(text, item.frames, samples, &self.options, seed)
            }
            Task::Reaction => self.model.generate_reaction(
                &item.clip.persons[0],
                text,
                item.frames,
                samples,
                &self.options,
                seed,
            ),
            Task::OnlineReaction => {
                return (0..samples)
                    .map(|k| {
                        let mut rng = Rng::derive(seed, k as u64);
                        self.online_reaction(item, text, &mut rng)
                    })
                    .collect::<Result<Vec<_>>>()
                    .with_context(|| format!("online reaction to clip '{}'", item.clip.id));
            }
        };
        let pairs: Vec<GeneratedPair> =
            r.with_context(|| format!("generating for clip '{}'", item.clip.id))?;
        Ok(pairs.into_iter().map(|p| p.features).collect())
    }

    /// Person 2 generated hop by hop as the daemon does ([`OnlineReaction`]): at each hop the
    /// partner is known only up to now.
    fn online_reaction(
        &self,
        item: &Item,
        text: &[f32],
        rng: &mut Rng,
    ) -> Result<[Vec<Feature262>; 2]> {
        let m = self.model;
        let partner = &item.clip.persons[0];
        let config = OnlineReactionConfig {
            window_frames: self.window_frames,
            hop_frames: ONLINE_HOP_FRAMES,
        };
        let mut reaction =
            OnlineReaction::new(m, config, Some(item.frames))?.with_anticipation(self.anticipation);
        while !reaction.finished() {
            // The partner's frames up to now, nothing later.
            let now = reaction.next_partner_frames();
            let prefix =
                symoflow_motion::Motion::new(partner.fps(), partner.frames()[..now].to_vec())?;
            reaction.hop(&prefix, text, &self.options, rng)?;
        }
        let own = reaction.committed_tokens().to_vec();
        // Person 1 as the VQ-VAE reconstructs the whole partner, as in the offline reaction.
        let (partner_all, _) = m.partner_tokens(partner, item.frames)?;
        let f1 = m.denormalise(&m.decode_tokens(&partner_all)?);
        let f2 = m.denormalise(&m.decode_tokens(&own)?);
        Ok([f1, f2])
    }
}

fn embed_pairs(evaluator: &Evaluator, pairs: &[[Vec<Feature262>; 2]]) -> Result<Vec<Vec<f32>>> {
    let refs: Vec<MotionPair<'_>> = pairs
        .iter()
        .map(|p| MotionPair {
            person1: &p[0],
            person2: &p[1],
        })
        .collect();
    evaluator
        .embed_motions(&refs)
        .context("embedding motions with the evaluator")
}

#[derive(Debug, Serialize)]
struct Row {
    name: String,
    metrics: MetricSummary,
}

#[derive(Debug, Serialize)]
struct EvalReport {
    task: Task,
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
    /// The online reaction's warm start (`SamplerOptions::t_start`; 0 = off).
    warm_start: f32,
    /// The online reaction's sliding window, in frames.
    window_frames: usize,
    /// The online reaction's anticipation mode.
    anticipation: bool,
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

#[allow(clippy::print_stdout)] // the report on stdout is this command's result
fn score_cmd(a: ScoreArgs) -> Result<()> {
    let started = Instant::now();
    let (Some(task), Some(data), Some(out)) = (a.task, a.data.clone(), a.out.clone()) else {
        bail!("eval needs --task, --data and --out (or the train-evaluator subcommand)");
    };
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
    let device = symoflow_model::backend::device_by_name(&a.backend)?;
    let model = SymoflowModel::load(&model_dir, &device)
        .with_context(|| format!("loading the model in {}", model_dir.display()))?;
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
    let captions: Vec<&str> = items.iter().map(|i| i.caption.as_str()).collect();
    let mut options: SamplerOptions = model.config.flow.sampler_options()?;
    options.nfe = a.nfe.unwrap_or(options.nfe);
    options.cfg_scale = a.cfg.unwrap_or(options.cfg_scale);
    if a.warm_start != 0.0 && task != Task::OnlineReaction {
        bail!("--warm-start applies to --task online-reaction only");
    }
    options.t_start = a.warm_start;
    options.validate()?;
    if a.window_frames != ONLINE_WINDOW_FRAMES && task != Task::OnlineReaction {
        bail!("--window-frames applies to --task online-reaction only");
    }
    if a.anticipation && task != Task::OnlineReaction {
        bail!("--anticipation applies to --task online-reaction only");
    }
    OnlineReactionConfig {
        window_frames: a.window_frames,
        hop_frames: ONLINE_HOP_FRAMES,
    }
    .validate(model.max_frames())
    .with_context(|| format!("--window-frames {}", a.window_frames))?;
    let generator = Generator {
        model: &model,
        task,
        options,
        window_frames: a.window_frames,
        anticipation: a.anticipation,
        texts: model_encoder
            .embed(&captions)
            .context("embedding the captions with the model's text encoder")?,
    };
    let text_emb = evaluator
        .embed_texts(eval_encoder.as_ref(), &captions)
        .context("embedding the captions with the evaluator")?;
    let gt_pairs: Vec<[Vec<Feature262>; 2]> = items.iter().map(|i| i.gt.clone()).collect();
    let gt_emb = embed_pairs(&evaluator, &gt_pairs)?;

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
    let gt_summary = evaluate_fixed(
        &ReplicationInput {
            reference: &gt_emb,
            texts: &text_emb,
            motions: &gt_emb,
            multimodality: None,
        },
        &protocol,
    )
    .with_context(|| format!("scoring the ground-truth row ({hint})"))?;

    let mm_texts = a.mm_texts.min(n);
    let sets = if a.generate_once { 1 } else { a.replications };
    let per_set = n + mm_texts * a.mm_generations;
    let pb = bar(sets * per_set, "generate", a.quiet);
    let mut values: Vec<MetricValues> = Vec::with_capacity(a.replications);
    let mut first_set: Option<Vec<[Vec<Feature262>; 2]>> = None;
    let mut fixed: Option<FixedSet> = None;
    for rep in 0..a.replications {
        if fixed.is_none() || !a.generate_once {
            let mut rng = Rng::derive(a.seed ^ 0x5eed_e7a1, rep as u64);
            let mut set = Vec::with_capacity(n);
            for (i, item) in items.iter().enumerate() {
                let mut g = generator.generate(item, i, 1, rng.next_u64())?;
                set.push(g.pop().context("the model returned no sample")?);
                pb.inc(1);
            }
            let emb = embed_pairs(&evaluator, &set)?;
            let mm = if mm_texts > 0 {
                let order = symoflow_model::eval::metrics::choose_distinct(n, mm_texts, &mut rng);
                let mut groups = Vec::with_capacity(mm_texts);
                for &i in &order {
                    let gen_pairs: Vec<[Vec<Feature262>; 2]> =
                        generator.generate(&items[i], i, a.mm_generations, rng.next_u64())?;
                    groups.push(embed_pairs(&evaluator, &gen_pairs)?);
                    pb.inc(a.mm_generations as u64);
                }
                Some(groups)
            } else {
                None
            };
            if first_set.is_none() {
                first_set = Some(set);
            }
            fixed = Some((emb, mm));
        }
        let (emb, mm) = fixed.as_ref().context("no generated set")?;
        let v = score_replication(
            &ReplicationInput {
                reference: &gt_emb,
                texts: &text_emb,
                motions: emb,
                multimodality: mm.as_deref(),
            },
            &protocol,
            rep,
        )
        .with_context(|| {
            format!(
                "scoring the model's row, replication {rep} ({hint}; --mm-pairs {} at most \
                 --mm-generations {})",
                a.mm_pairs, a.mm_generations
            )
        })?;
        values.push(v);
    }
    pb.finish_and_clear();
    let model_summary = MetricSummary::of(&values).context("summarising the replications")?;

    let export = match (&a.export, first_set) {
        (Some(path), Some(set)) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let samples: Vec<ExportSample> = set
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
        _ => None,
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
    ];
    if task == Task::Reaction {
        notes.push(
            "Reaction: person 2 generated given person 1's whole ground-truth motion (offline); \
             person 1 is scored as the VQ-VAE reconstructs it."
                .to_string(),
        );
    }
    if task == Task::OnlineReaction {
        notes.push(format!(
            "Online reaction: person 2 generated causally in a sliding window of \
             {} frames with a hop of {ONLINE_HOP_FRAMES} frames; at each \
             hop the partner is known only up to now (its tokens encoded from those frames \
             alone) and person 2's already committed tokens are clamped (infill). \
             Simplifications: the partner's unknown future inside the window is {}; the first \
             decision also commits the first hop; clips are capped at the model's limit like \
             the offline tasks.{}",
            a.window_frames,
            if a.anticipation {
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
        warm_start: options.t_start,
        window_frames: a.window_frames,
        anticipation: a.anticipation,
        protocol,
        mm_texts,
        mm_generations: a.mm_generations,
        generate_once: a.generate_once,
        rows: vec![
            Row {
                name: "Ground truth".into(),
                metrics: gt_summary,
            },
            Row {
                name: format!("SyMoFlow ({name})"),
                metrics: model_summary,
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
