//! The interaction evaluator: InterGen's InterCLIP design at a size two CPU cores can train.
//!
//! - Motion side: per frame both persons' 262-d features, z-score normalised with the
//!   training split's statistics, their 4 foot-contact columns dropped (InterCLIP's
//!   `[..., :-4]`), concatenated to `2 x 258 = 516` numbers; `frames_per_token` consecutive
//!   frames form one token (1 is InterCLIP's; more makes CPU training affordable); a Linear
//!   to the width, a learned query token in front, fixed sinusoidal positions, a pre-norm
//!   transformer encoder with a padding mask for shorter clips, LayerNorm of the query's
//!   output, a Linear to `embed_dim`, L2 normalisation.
//! - Text side: a frozen [`TextEncoder`] (MiniLM by default; CLIP ViT-L/14 is not
//!   obtainable offline) followed by a learned [`TextAdapter`] to `embed_dim`, L2 normalised.
//! - Loss: the symmetric CLIP loss (cross-entropy of motion -> text and text -> motion
//!   logits, averaged) with logits `scale * cos`, `scale = exp(log_scale)` learned (clamped
//!   at 100) or fixed.
//!
//! Differences from InterCLIP, and why: InterCLIP feeds raw features and multiplies its
//! unit embeddings by its learned `latent_scale` (so its distances carry that factor); here
//! inputs are normalised (small models train much faster on z-scored inputs) and
//! [`Evaluator::embed_motions`] / [`Evaluator::embed_texts`] return unit vectors, so MM-Dist
//! values are in units of the unit sphere (0..2) and only comparable between models scored
//! by the same evaluator. Clips longer than `max_frames` are cropped: at a random start in
//! training, to the first `max_frames` when embedding.
//!
//! Checkpoint ([`crate::checkpoint`], kind [`EVALUATOR_CHECKPOINT_KIND`]): the config, and in
//! `extra` the normalisation statistics, the text encoder's name and the training options.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use burn::module::{Module, Param};
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use symoflow_motion::InteractionClip;
use symoflow_motion::features::{Feature262, encode_pair};
use symoflow_motion::interhuman::{InterHumanDir, Split};
use symoflow_motion::rng::Rng;
use symoflow_motion::stats::NormStats;

use super::error::EvalError;
use super::metrics::{Interval, Retrieval, choose_distinct, matching_scores};
use crate::backend::{device_by_name, training_device};
use crate::checkpoint::{self, Checkpoint};
use crate::error::ModelError;
use crate::text::{MINILM_DIM, TextAdapter, TextAdapterConfig, TextEncoder};

/// Model kind recorded in evaluator checkpoints.
pub const EVALUATOR_CHECKPOINT_KIND: &str = "evaluator";
/// The checkpoint's file name inside an evaluator folder.
pub const EVALUATOR_FILE: &str = "evaluator.ckpt";
/// The training loss log inside an evaluator folder.
pub const EVALUATOR_LOSS_CSV: &str = "loss.csv";
/// Numbers per person per frame: the 262-d feature without its 4 foot contacts.
pub const PERSON_DIM: usize = 258;
/// Numbers per frame of the motion encoder's input.
pub const MOTION_INPUT_DIM: usize = 2 * PERSON_DIM;
/// Preset names of [`EvaluatorConfig::preset`].
pub const EVALUATOR_PRESETS: &[&str] = &["tiny", "default"];
/// Largest logit scale (CLIP's clamp), so the learned temperature cannot run away.
pub const MAX_LOGIT_SCALE: f32 = 100.0;
/// Steps of [`EvaluatorTrainOptions::shipped`].
pub const SHIPPED_STEPS: usize = 300;
/// Clips per forward when embedding.
const EMBED_CHUNK: usize = 64;

/// Shape of the evaluator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluatorConfig {
    /// Preset name, or anything for a custom config.
    pub name: String,
    /// Transformer width.
    pub width: usize,
    pub layers: usize,
    pub heads: usize,
    /// Feed-forward width.
    pub ffn: usize,
    /// Size of the shared embedding space (InterCLIP: 512).
    pub embed_dim: usize,
    /// The frozen text encoder's output size (MiniLM: 384).
    pub text_dim: usize,
    /// Hidden width of the text adapter.
    pub text_hidden: usize,
    /// Frames per motion token (InterCLIP: 1).
    pub frames_per_token: usize,
    /// Longest clip the encoder sees, in feature frames (InterGen: 300).
    pub max_frames: usize,
    pub dropout: f64,
    /// Learn the logit scale; otherwise it stays at `init_logit_scale`.
    pub learn_temperature: bool,
    /// Initial `1 / temperature` (CLIP: 1 / 0.07).
    pub init_logit_scale: f32,
}

impl EvaluatorConfig {
    /// For tests: one small layer.
    pub fn tiny(text_dim: usize) -> Self {
        Self {
            name: "tiny".into(),
            width: 32,
            layers: 1,
            heads: 2,
            ffn: 64,
            embed_dim: 32,
            text_dim,
            text_hidden: 32,
            frames_per_token: 4,
            max_frames: 300,
            dropout: 0.0,
            learn_temperature: true,
            init_logit_scale: 1.0 / 0.07,
        }
    }

    /// The shipped evaluator: small enough to train in about a quarter of an hour on two CPU
    /// cores over the synthetic set.
    pub fn shipped(text_dim: usize) -> Self {
        Self {
            name: "default".into(),
            width: 128,
            layers: 4,
            heads: 4,
            ffn: 256,
            embed_dim: 128,
            text_dim,
            text_hidden: 256,
            frames_per_token: 4,
            max_frames: 300,
            dropout: 0.1,
            learn_temperature: true,
            init_logit_scale: 1.0 / 0.07,
        }
    }

    /// A preset by name ([`EVALUATOR_PRESETS`]) for a text encoder of `text_dim` numbers
    /// (use [`MINILM_DIM`] for MiniLM).
    pub fn preset(name: &str, text_dim: usize) -> Result<Self, EvalError> {
        match name {
            "tiny" => Ok(Self::tiny(text_dim)),
            "default" => Ok(Self::shipped(text_dim)),
            _ => Err(EvalError::InvalidOption {
                field: "evaluator preset",
                reason: format!(
                    "unknown '{name}': expected one of {}",
                    EVALUATOR_PRESETS.join(", ")
                ),
            }),
        }
    }

    /// The shipped preset for MiniLM.
    pub fn minilm() -> Self {
        Self::shipped(MINILM_DIM)
    }

    pub fn validate(&self) -> Result<(), EvalError> {
        let bad = |field, reason: String| Err(EvalError::InvalidOption { field, reason });
        for (field, v) in [
            ("evaluator.width", self.width),
            ("evaluator.layers", self.layers),
            ("evaluator.heads", self.heads),
            ("evaluator.ffn", self.ffn),
            ("evaluator.embed_dim", self.embed_dim),
            ("evaluator.text_dim", self.text_dim),
            ("evaluator.text_hidden", self.text_hidden),
            ("evaluator.frames_per_token", self.frames_per_token),
            ("evaluator.max_frames", self.max_frames),
        ] {
            if v == 0 {
                return bad(field, "must be at least 1".into());
            }
        }
        if !self.width.is_multiple_of(self.heads) {
            return bad(
                "evaluator.heads",
                format!("{} heads do not divide width {}", self.heads, self.width),
            );
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(
                "evaluator.dropout",
                format!("must be in [0, 1), got {}", self.dropout),
            );
        }
        if !(self.init_logit_scale.is_finite()
            && self.init_logit_scale > 0.0
            && self.init_logit_scale <= MAX_LOGIT_SCALE)
        {
            return bad(
                "evaluator.init_logit_scale",
                format!(
                    "must be in (0, {MAX_LOGIT_SCALE}], got {}",
                    self.init_logit_scale
                ),
            );
        }
        Ok(())
    }

    /// Tokens of the longest clip (without the query token).
    pub fn max_tokens(&self) -> usize {
        self.max_frames.div_ceil(self.frames_per_token)
    }

    /// Build the network.
    pub fn init(&self, device: &Device) -> Result<InterClip, EvalError> {
        self.validate()?;
        let w = self.width;
        Ok(InterClip {
            motion_in: LinearConfig::new(self.frames_per_token * MOTION_INPUT_DIM, w).init(device),
            query: Param::from_tensor(Tensor::random(
                [1, w],
                burn::tensor::Distribution::Normal(0.0, 1.0),
                device,
            )),
            encoder: TransformerEncoderConfig::new(w, self.ffn, self.heads, self.layers)
                .with_dropout(self.dropout)
                .with_norm_first(true)
                .init(device),
            motion_norm: LayerNormConfig::new(w).init(device),
            motion_out: LinearConfig::new(w, self.embed_dim).init(device),
            text: TextAdapterConfig::new(self.text_dim, self.embed_dim, self.text_hidden)
                .init(device)?,
            log_scale: Param::from_tensor(Tensor::from_data(
                TensorData::new(vec![self.init_logit_scale.ln()], [1]),
                device,
            )),
            width: w,
            frames_per_token: self.frames_per_token,
        })
    }
}

/// The evaluator network (both encoders and the logit scale).
#[derive(Module, Debug)]
pub struct InterClip {
    motion_in: Linear,
    /// The learned query token whose output is the motion embedding.
    query: Param<Tensor<2>>,
    encoder: TransformerEncoder,
    motion_norm: LayerNorm,
    motion_out: Linear,
    text: TextAdapter,
    /// `ln(1 / temperature)`.
    log_scale: Param<Tensor<1>>,
    width: usize,
    frames_per_token: usize,
}

/// A padded batch of clips for the motion encoder.
#[derive(Debug, Clone)]
pub struct MotionBatch {
    /// `(B, N, frames_per_token * 516)` tokens, zero after each clip's end.
    pub tokens: Tensor<3>,
    /// `(B, 1 + N)`: true at padding (the query token, position 0, is never padding).
    pub padding: Tensor<2, Bool>,
}

fn l2_normalise(x: Tensor<2>) -> Tensor<2> {
    let norm = x.clone().square().sum_dim(1).sqrt().clamp_min(1e-8);
    x / norm
}

/// Sinusoidal position features `(len, width)` (sin on even, cos on odd channels).
fn positions(len: usize, width: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; len * width];
    for p in 0..len {
        for i in 0..width / 2 {
            let freq = (-(10_000f32.ln()) * (2 * i) as f32 / width as f32).exp();
            out[p * width + 2 * i] = (p as f32 * freq).sin();
            out[p * width + 2 * i + 1] = (p as f32 * freq).cos();
        }
    }
    out
}

impl InterClip {
    /// `(B, embed_dim)` unit motion embeddings.
    pub fn encode_motion(&self, batch: MotionBatch) -> Tensor<2> {
        let [b, n, _] = batch.tokens.dims();
        let device = batch.tokens.device();
        let w = self.width;
        let x = self.motion_in.forward(batch.tokens);
        let query = self.query.val().reshape([1, 1, w]).repeat_dim(0, b);
        let pos = Tensor::<2>::from_data(TensorData::new(positions(n + 1, w), [n + 1, w]), &device)
            .reshape([1, n + 1, w]);
        let h = Tensor::cat(vec![query, x], 1) + pos;
        let h = self
            .encoder
            .forward(TransformerEncoderInput::new(h).mask_pad(batch.padding));
        let q = h.narrow(1, 0, 1).reshape([b, w]);
        l2_normalise(self.motion_out.forward(self.motion_norm.forward(q)))
    }

    /// `(B, text_dim)` frozen sentence embeddings to `(B, embed_dim)` unit text embeddings.
    pub fn encode_text(&self, sentences: Tensor<2>) -> Result<Tensor<2>, ModelError> {
        Ok(l2_normalise(self.text.forward(sentences)?))
    }

    /// The logit scale `(1)`, clamped at [`MAX_LOGIT_SCALE`]; detached when not learned.
    pub fn logit_scale(&self, learn: bool) -> Tensor<1> {
        let s = self.log_scale.val();
        let s = if learn { s } else { s.detach() };
        s.exp().clamp_max(MAX_LOGIT_SCALE)
    }

    pub fn frames_per_token(&self) -> usize {
        self.frames_per_token
    }
}

/// The symmetric CLIP loss of `(B, D)` unit motion and text embeddings, row `i` of each a
/// pair: the mean of the two cross-entropies of `scale * motion @ text^T` and its transpose.
pub fn clip_loss(motion: Tensor<2>, text: Tensor<2>, scale: Tensor<1>) -> Tensor<1> {
    let [b, _] = motion.dims();
    let device = motion.device();
    let logits = motion.matmul(text.transpose()) * scale.reshape([1, 1]);
    let targets = Tensor::<1, Int>::arange(0..b as i64, &device).reshape([b, 1]);
    let m2t = log_softmax(logits.clone(), 1)
        .gather(1, targets.clone())
        .mean();
    let t2m = log_softmax(logits.transpose(), 1).gather(1, targets).mean();
    (m2t + t2m).mul_scalar(-0.5)
}

/// One clip's evaluator input: `frames x 516` normalised numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalClip {
    pub id: String,
    pub frames: usize,
    /// Row-major `frames x MOTION_INPUT_DIM`.
    pub features: Vec<f32>,
    pub captions: Vec<String>,
}

/// Both persons of a clip as 262-d features (person 2 in person 1's frame, as
/// [`encode_pair`] gives them), not normalised.
#[derive(Debug, Clone, Copy)]
pub struct MotionPair<'a> {
    pub person1: &'a [Feature262],
    pub person2: &'a [Feature262],
}

/// Normalise, drop contacts, concatenate the persons.
fn eval_features(
    pair: &MotionPair<'_>,
    stats: &NormStats,
    index: usize,
) -> Result<Vec<f32>, EvalError> {
    let (a, b) = (pair.person1, pair.person2);
    if a.is_empty() || a.len() != b.len() {
        return Err(EvalError::CountMismatch {
            what: "frames of person 1 and person 2 (both at least 1)",
            left: a.len(),
            right: b.len(),
        });
    }
    let mut out = Vec::with_capacity(a.len() * MOTION_INPUT_DIM);
    for (fa, fb) in a.iter().zip(b) {
        if fa.iter().chain(fb.iter()).any(|v| !v.is_finite()) {
            return Err(EvalError::NonFinite {
                what: "motion features",
                index,
            });
        }
        out.extend_from_slice(&stats.normalise(fa)[..PERSON_DIM]);
        out.extend_from_slice(&stats.normalise(fb)[..PERSON_DIM]);
    }
    Ok(out)
}

/// Pad clips (each `(start, frames)` of its features) into a [`MotionBatch`].
fn motion_batch(
    clips: &[(&[f32], usize)],
    frames_per_token: usize,
    device: &Device,
) -> MotionBatch {
    let b = clips.len();
    let k = frames_per_token;
    let tokens_of = |frames: usize| frames.div_ceil(k);
    let n = clips
        .iter()
        .map(|c| tokens_of(c.1))
        .max()
        .unwrap_or(1)
        .max(1);
    let per_token = k * MOTION_INPUT_DIM;
    let mut data = vec![0.0f32; b * n * per_token];
    let mut pad = vec![false; b * (n + 1)];
    for (i, (feats, frames)) in clips.iter().enumerate() {
        let len = frames * MOTION_INPUT_DIM;
        data[i * n * per_token..i * n * per_token + len].copy_from_slice(&feats[..len]);
        for t in tokens_of(*frames)..n {
            pad[i * (n + 1) + 1 + t] = true;
        }
    }
    MotionBatch {
        tokens: Tensor::from_data(TensorData::new(data, [b, n, per_token]), device),
        padding: Tensor::from_data(TensorData::new(pad, [b, n + 1]), device),
    }
}

/// Clips of one split in the evaluator's input form, and the statistics used.
pub fn load_split(
    data: &Path,
    split: Split,
    stats: Option<&NormStats>,
) -> Result<(Vec<EvalClip>, NormStats), EvalError> {
    let dir = InterHumanDir::new(data);
    let ids = dir.split_ids(split)?;
    if ids.is_empty() {
        return Err(ModelError::DatasetContent {
            path: data.join(split.file_name()),
            reason: format!("the {} split lists no clips", split.name()),
        }
        .into());
    }
    let mut pairs = Vec::with_capacity(ids.len());
    for id in &ids {
        let clip = dir.read_clip(id)?;
        if clip.captions.is_empty() {
            return Err(ModelError::DatasetContent {
                path: dir.annot_path(id),
                reason: format!("clip '{id}' has no caption"),
            }
            .into());
        }
        let pf = encode_pair(&clip)?;
        pairs.push((clip.id.clone(), pf, clip.captions.clone()));
    }
    let stats = match stats {
        Some(s) => s.clone(),
        None => NormStats::compute(
            pairs
                .iter()
                .flat_map(|(_, pf, _)| [pf.person1.as_slice(), pf.person2.as_slice()]),
        ),
    };
    let mut clips = Vec::with_capacity(pairs.len());
    for (i, (id, pf, captions)) in pairs.into_iter().enumerate() {
        let pair = MotionPair {
            person1: &pf.person1,
            person2: &pf.person2,
        };
        clips.push(EvalClip {
            id,
            frames: pf.person1.len(),
            features: eval_features(&pair, &stats, i)?,
            captions,
        });
    }
    Ok((clips, stats))
}

/// Options of [`train_evaluator`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluatorTrainOptions {
    pub steps: usize,
    /// Clips per batch (distinct clips; capped at the split's size).
    pub batch: usize,
    /// Peak learning rate (AdamW), after a linear warm-up, then cosine decay to 10%.
    pub lr: f64,
    pub warmup_steps: usize,
    pub weight_decay: f32,
    pub seed: u64,
    /// Backend name (`flex`, `ndarray`, `cuda`, `wgpu`).
    pub backend: String,
    /// Write a CSV row of the mean loss every this many steps.
    pub log_every: usize,
    /// Save the checkpoint every this many steps (and at the end).
    pub checkpoint_every: usize,
    /// Replace an evaluator already in the output folder.
    pub overwrite: bool,
}

impl EvaluatorTrainOptions {
    /// Defaults for `steps` steps.
    pub fn with_steps(steps: usize) -> Self {
        Self {
            steps,
            batch: 64,
            lr: 5e-4,
            warmup_steps: (steps / 20).max(1),
            weight_decay: 1e-2,
            seed: 0,
            backend: crate::backend::DEFAULT_BACKEND.into(),
            log_every: 10,
            checkpoint_every: 200,
            overwrite: false,
        }
    }

    /// The shipped evaluator's run: 300 steps of 64 clips at peak lr 1e-3. Measured on the
    /// default synthetic set (1200 clips, seed 0) with MiniLM, two busy CPU cores, a debug
    /// build: 16 minutes in all (2-3 s a step, and about 2 minutes to read the set and embed
    /// the captions); CLIP loss 3.49 -> 1.49; ground-truth R@1/2/3 on the test split (120
    /// clips, batches of 96, 20 replications) 0.203 / 0.394 / 0.566, chance 0.010.
    pub fn shipped() -> Self {
        Self {
            lr: 1e-3,
            ..Self::with_steps(SHIPPED_STEPS)
        }
    }

    pub fn validate(&self) -> Result<(), EvalError> {
        let bad = |field, reason: &str| {
            Err(EvalError::InvalidOption {
                field,
                reason: reason.into(),
            })
        };
        if self.steps == 0 || self.batch < 2 {
            return bad("steps/batch", "need at least 1 step and 2 clips per batch");
        }
        if self.log_every == 0 || self.checkpoint_every == 0 {
            return bad("log_every/checkpoint_every", "must be positive");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr", "must be a positive number");
        }
        Ok(())
    }

    /// Learning rate at `step`.
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = (self.steps - self.warmup_steps).max(1) as f64;
        let p = ((step - self.warmup_steps) as f64 / span).min(1.0);
        self.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
    }
}

/// What the progress callback sees after each step; it returns `false` to stop (the
/// checkpoint is written first).
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluatorStep {
    pub step: usize,
    pub total: usize,
    pub lr: f64,
    pub loss: f32,
    pub logit_scale: f32,
}

/// What a training run reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvaluatorTrainSummary {
    pub checkpoint: PathBuf,
    pub steps_done: usize,
    pub train_clips: usize,
    pub batch: usize,
    /// Mean loss of the first and of the last `log_every` steps.
    pub first_loss: f32,
    pub final_loss: f32,
    pub logit_scale: f32,
    /// Every step's loss, in order.
    pub losses: Vec<f32>,
}

/// A trained evaluator ready to score: the network on an inference device, its config, the
/// statistics its inputs are normalised with, the text encoder it was trained on.
#[derive(Debug, Clone)]
pub struct Evaluator {
    model: InterClip,
    pub config: EvaluatorConfig,
    pub stats: NormStats,
    /// Name of the text encoder whose embeddings the adapter was trained on.
    pub text_encoder: String,
    device: Device,
}

impl Evaluator {
    /// A freshly initialised (untrained) evaluator, e.g. for shape checks.
    pub fn new(
        config: EvaluatorConfig,
        stats: NormStats,
        text_encoder: &str,
        device: &Device,
    ) -> Result<Self, EvalError> {
        Ok(Self {
            model: config.init(device)?,
            config,
            stats,
            text_encoder: text_encoder.into(),
            device: device.clone(),
        })
    }

    pub fn model(&self) -> &InterClip {
        &self.model
    }

    /// Save to `path` (see the module doc for what the checkpoint holds).
    pub fn save(&self, path: &Path) -> Result<(), EvalError> {
        save_checkpoint(
            path,
            &self.config,
            &self.stats,
            &self.text_encoder,
            serde_json::Value::Null,
            self.model.clone(),
        )
    }

    /// Load an evaluator checkpoint onto `device` with the config it carries.
    pub fn load(path: &Path, device: &Device) -> Result<Self, EvalError> {
        let ckpt = Checkpoint::read(path)?;
        ckpt.expect_kind(EVALUATOR_CHECKPOINT_KIND)?;
        let config: EvaluatorConfig = ckpt.config()?;
        let extra = &ckpt.header.extra;
        let format = |reason: String| ModelError::CheckpointFormat {
            path: path.to_path_buf(),
            reason,
        };
        let stats: NormStats =
            serde_json::from_value(extra.get("norm_stats").cloned().unwrap_or_default())
                .map_err(|e| format(format!("norm_stats do not parse: {e}")))?;
        let text_encoder = extra
            .get("text_encoder")
            .and_then(|v| v.as_str())
            .ok_or_else(|| format("no text_encoder recorded".into()))?
            .to_string();
        let model = ckpt.load_into(config.init(device)?)?;
        Ok(Self {
            model,
            config,
            stats,
            text_encoder,
            device: device.clone(),
        })
    }

    /// Load `EVAL_DIR/evaluator.ckpt`.
    pub fn load_dir(dir: &Path, device: &Device) -> Result<Self, EvalError> {
        Self::load(&dir.join(EVALUATOR_FILE), device)
    }

    /// Unit motion embeddings (`embed_dim` each), in input order. Clips longer than
    /// `max_frames` are cropped to their first `max_frames`.
    pub fn embed_motions(&self, motions: &[MotionPair<'_>]) -> Result<Vec<Vec<f32>>, EvalError> {
        let feats = motions
            .iter()
            .enumerate()
            .map(|(i, m)| eval_features(m, &self.stats, i))
            .collect::<Result<Vec<_>, _>>()?;
        let frames: Vec<usize> = feats.iter().map(|f| f.len() / MOTION_INPUT_DIM).collect();
        self.embed_features(&feats, &frames)
    }

    /// [`embed_motions`](Self::embed_motions) of whole clips (encoded with [`encode_pair`]).
    pub fn embed_clips(&self, clips: &[InteractionClip]) -> Result<Vec<Vec<f32>>, EvalError> {
        let pairs = clips
            .iter()
            .map(encode_pair)
            .collect::<Result<Vec<_>, _>>()?;
        let refs: Vec<MotionPair<'_>> = pairs
            .iter()
            .map(|p| MotionPair {
                person1: &p.person1,
                person2: &p.person2,
            })
            .collect();
        self.embed_motions(&refs)
    }

    /// Embeddings of clips already in the evaluator's input form.
    pub fn embed_eval_clips(&self, clips: &[EvalClip]) -> Result<Vec<Vec<f32>>, EvalError> {
        let feats: Vec<Vec<f32>> = clips.iter().map(|c| c.features.clone()).collect();
        let frames: Vec<usize> = clips.iter().map(|c| c.frames).collect();
        self.embed_features(&feats, &frames)
    }

    fn embed_features(
        &self,
        feats: &[Vec<f32>],
        frames: &[usize],
    ) -> Result<Vec<Vec<f32>>, EvalError> {
        let max = self.config.max_frames;
        // Similar lengths share a forward, so little compute goes to padding.
        let mut order: Vec<usize> = (0..feats.len()).collect();
        order.sort_by_key(|&i| frames[i]);
        let mut out = vec![Vec::new(); feats.len()];
        for chunk in order.chunks(EMBED_CHUNK) {
            let clips: Vec<(&[f32], usize)> = chunk
                .iter()
                .map(|&i| (feats[i].as_slice(), frames[i].min(max)))
                .collect();
            let batch = motion_batch(&clips, self.config.frames_per_token, &self.device);
            let emb = tensor_rows(self.model.encode_motion(batch))?;
            for (&i, e) in chunk.iter().zip(emb) {
                out[i] = e;
            }
        }
        Ok(out)
    }

    /// Unit text embeddings of `texts` through the frozen `encoder` and the learned adapter.
    /// `encoder` must be the one the evaluator was trained with (its width is checked; its
    /// name is [`Evaluator::text_encoder`]).
    pub fn embed_texts(
        &self,
        encoder: &dyn TextEncoder,
        texts: &[&str],
    ) -> Result<Vec<Vec<f32>>, EvalError> {
        if encoder.dim() != self.config.text_dim {
            return Err(EvalError::DimMismatch {
                what: "text encoder output (vs the evaluator's text_dim)",
                index: 0,
                expected: self.config.text_dim,
                got: encoder.dim(),
            });
        }
        let mut out = Vec::with_capacity(texts.len());
        for chunk in texts.chunks(EMBED_CHUNK) {
            let sentences = encoder.embed_tensor(chunk, &self.device)?;
            out.extend(tensor_rows(self.model.encode_text(sentences)?)?);
        }
        Ok(out)
    }

    /// Ground truth against ground truth on `split`: per replication one random caption per
    /// clip, the clips shuffled into batches of `batch` (drop last), R-precision and MM-Dist;
    /// the evaluator's own retrieval quality. Replication `r` draws from
    /// `Rng::derive(seed, r)`.
    pub fn ground_truth_quality(
        &self,
        data: &Path,
        split: Split,
        encoder: &dyn TextEncoder,
        batch: usize,
        replications: usize,
        seed: u64,
    ) -> Result<GroundTruthQuality, EvalError> {
        let (clips, _) = load_split(data, split, Some(&self.stats))?;
        let q = self.quality_of(&clips, encoder, batch, replications, seed)?;
        Ok(GroundTruthQuality {
            split: split.name().into(),
            ..q
        })
    }

    /// [`ground_truth_quality`](Self::ground_truth_quality) of clips already loaded.
    pub fn quality_of(
        &self,
        clips: &[EvalClip],
        encoder: &dyn TextEncoder,
        batch: usize,
        replications: usize,
        seed: u64,
    ) -> Result<GroundTruthQuality, EvalError> {
        if replications == 0 {
            return Err(EvalError::InvalidOption {
                field: "replications",
                reason: "must be at least 1".into(),
            });
        }
        if clips.len() < batch {
            return Err(EvalError::TooFewSamples {
                what: "ground-truth clips for one R-precision batch",
                need: batch,
                got: clips.len(),
            });
        }
        let motions = self.embed_eval_clips(clips)?;
        let mut captions: Vec<&str> = Vec::new();
        let mut first = Vec::with_capacity(clips.len());
        for c in clips {
            first.push(captions.len());
            captions.extend(c.captions.iter().map(String::as_str));
        }
        let text_emb = self.embed_texts(encoder, &captions)?;
        let mut r = [Vec::new(), Vec::new(), Vec::new()];
        let mut mm = Vec::new();
        for rep in 0..replications {
            let mut rng = Rng::derive(seed, rep as u64);
            let order = choose_distinct(clips.len(), clips.len(), &mut rng);
            let texts: Vec<Vec<f32>> = order
                .iter()
                .map(|&i| text_emb[first[i] + rng.below(clips[i].captions.len())].clone())
                .collect();
            let ms: Vec<Vec<f32>> = order.iter().map(|&i| motions[i].clone()).collect();
            let s = matching_scores(&texts, &ms, batch, Retrieval::TextToMotion)?;
            for k in 0..3 {
                r[k].push(s.r_precision[k]);
            }
            mm.push(s.mm_dist);
        }
        Ok(GroundTruthQuality {
            split: String::new(),
            clips: clips.len(),
            batch,
            replications,
            r_precision: [
                Interval::of(&r[0])?,
                Interval::of(&r[1])?,
                Interval::of(&r[2])?,
            ],
            mm_dist: Interval::of(&mm)?,
            chance_top1: 1.0 / batch as f64,
        })
    }
}

/// The evaluator's ground-truth retrieval quality on a split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthQuality {
    pub split: String,
    pub clips: usize,
    pub batch: usize,
    pub replications: usize,
    pub r_precision: [Interval; 3],
    pub mm_dist: Interval,
    /// R@1 of a random evaluator, `1 / batch`.
    pub chance_top1: f64,
}

/// `(B, D)` tensor to rows, refusing NaN.
fn tensor_rows(t: Tensor<2>) -> Result<Vec<Vec<f32>>, EvalError> {
    let [b, d] = t.dims();
    let data = t.into_data().convert::<f32>();
    let flat = data
        .as_slice::<f32>()
        .map_err(|e| ModelError::TensorShape {
            what: "evaluator embeddings",
            expected: "f32".into(),
            got: format!("{e:?}"),
        })?;
    let rows: Vec<Vec<f32>> = flat.chunks(d.max(1)).take(b).map(<[f32]>::to_vec).collect();
    if let Some(index) = rows.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
        return Err(EvalError::NonFinite {
            what: "evaluator embeddings",
            index,
        });
    }
    Ok(rows)
}

fn save_checkpoint(
    path: &Path,
    config: &EvaluatorConfig,
    stats: &NormStats,
    text_encoder: &str,
    training: serde_json::Value,
    model: InterClip,
) -> Result<(), EvalError> {
    checkpoint::save(
        path,
        EVALUATOR_CHECKPOINT_KIND,
        config,
        serde_json::json!({
            "norm_stats": stats,
            "text_encoder": text_encoder,
            "training": training,
        }),
        model,
    )?;
    Ok(())
}

/// Train an evaluator on the train split of `data` (InterHuman layout) and write
/// `out/evaluator.ckpt` and `out/loss.csv`. Deterministic per `opts.seed`: step `s` draws its
/// batch (distinct clips, a random crop of at most `max_frames`, a random caption each) from
/// `Rng::derive(seed, s)` and re-seeds the backend (dropout) from it. Returns the trained
/// evaluator (on the inference device) and a summary.
#[allow(clippy::too_many_arguments)] // each input distinct; the CLI maps flags onto them
pub fn train_evaluator(
    data: &Path,
    config: &EvaluatorConfig,
    opts: &EvaluatorTrainOptions,
    encoder: &dyn TextEncoder,
    text_encoder_name: &str,
    out: &Path,
    progress: &mut dyn FnMut(&EvaluatorStep) -> bool,
) -> Result<(Evaluator, EvaluatorTrainSummary), EvalError> {
    config.validate()?;
    opts.validate()?;
    if encoder.dim() != config.text_dim {
        return Err(EvalError::DimMismatch {
            what: "text encoder output (vs evaluator.text_dim)",
            index: 0,
            expected: config.text_dim,
            got: encoder.dim(),
        });
    }
    let ckpt_path = out.join(EVALUATOR_FILE);
    let run_io = |path: PathBuf| move |source: std::io::Error| EvalError::Io { path, source };
    if ckpt_path.exists() && !opts.overwrite {
        return Err(EvalError::InvalidOption {
            field: "out",
            reason: format!(
                "{} already holds an evaluator; choose another folder or overwrite it",
                ckpt_path.display()
            ),
        });
    }
    std::fs::create_dir_all(out).map_err(run_io(out.to_path_buf()))?;

    let (clips, stats) = load_split(data, Split::Train, None)?;
    if clips.len() < 2 {
        return Err(EvalError::TooFewSamples {
            what: "training clips for a contrastive batch",
            need: 2,
            got: clips.len(),
        });
    }
    let batch = opts.batch.min(clips.len());
    // The text encoder is frozen: every caption is embedded once.
    let mut captions: Vec<&str> = Vec::new();
    let mut first = Vec::with_capacity(clips.len());
    for c in &clips {
        first.push(captions.len());
        captions.extend(c.captions.iter().map(String::as_str));
    }
    let caption_emb = encoder.embed(&captions)?;
    if let Some(bad) = caption_emb.iter().position(|e| e.len() != config.text_dim) {
        return Err(EvalError::DimMismatch {
            what: "caption embedding",
            index: bad,
            expected: config.text_dim,
            got: caption_emb[bad].len(),
        });
    }

    let device = device_by_name(&opts.backend)?;
    let ad = training_device(&device);
    ad.seed(opts.seed);
    let mut model = config.init(&ad)?;
    let mut optim = AdamWConfig::new()
        .with_weight_decay(opts.weight_decay)
        .with_grad_clipping(Some(burn::grad_clipping::GradientClippingConfig::Norm(1.0)))
        .init();

    let csv_path = out.join(EVALUATOR_LOSS_CSV);
    let mut csv = std::fs::File::create(&csv_path).map_err(run_io(csv_path.clone()))?;
    writeln!(csv, "step,lr,loss,logit_scale").map_err(run_io(csv_path.clone()))?;
    let training_json = serde_json::to_value(opts).unwrap_or_default();
    let mut losses = Vec::with_capacity(opts.steps);
    let (mut window_sum, mut window_n) = (0.0f64, 0usize);
    let mut first_loss = f32::NAN;
    let mut final_loss = f32::NAN;
    let mut scale_now = config.init_logit_scale;
    let max = config.max_frames;
    let mut steps_done = 0;
    for step in 0..opts.steps {
        let mut rng = Rng::derive(opts.seed, step as u64);
        ad.seed(rng.next_u64());
        let picks = choose_distinct(clips.len(), batch, &mut rng);
        let mut windows: Vec<(&[f32], usize)> = Vec::with_capacity(batch);
        let mut texts = Vec::with_capacity(batch * config.text_dim);
        for &i in &picks {
            let c = &clips[i];
            let len = c.frames.min(max);
            let start = rng.below(c.frames - len + 1);
            windows.push((&c.features[start * MOTION_INPUT_DIM..], len));
            let cap = first[i] + rng.below(c.captions.len());
            texts.extend_from_slice(&caption_emb[cap]);
        }
        let mb = motion_batch(&windows, config.frames_per_token, &ad);
        let text_in = Tensor::<2>::from_data(TensorData::new(texts, [batch, config.text_dim]), &ad);
        let m = model.encode_motion(mb);
        let t = model.encode_text(text_in)?;
        let scale = model.logit_scale(config.learn_temperature);
        scale_now = scale.clone().into_scalar::<f32>();
        let loss = clip_loss(m, t, scale);
        let value = loss.clone().into_scalar::<f32>();
        if !value.is_finite() {
            return Err(ModelError::NonFiniteInput {
                what: "evaluator training loss",
            }
            .into());
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        let lr = opts.lr_at(step);
        model = optim.step(lr, model, grads);
        losses.push(value);
        steps_done = step + 1;
        window_sum += f64::from(value);
        window_n += 1;
        if steps_done % opts.log_every == 0 || steps_done == opts.steps {
            let mean = (window_sum / window_n as f64) as f32;
            if first_loss.is_nan() {
                first_loss = mean;
            }
            final_loss = mean;
            writeln!(csv, "{steps_done},{lr:.3e},{mean},{scale_now}")
                .map_err(run_io(csv_path.clone()))?;
            (window_sum, window_n) = (0.0, 0);
        }
        let keep_going = progress(&EvaluatorStep {
            step: steps_done,
            total: opts.steps,
            lr,
            loss: value,
            logit_scale: scale_now,
        });
        if steps_done % opts.checkpoint_every == 0 || steps_done == opts.steps || !keep_going {
            save_checkpoint(
                &ckpt_path,
                config,
                &stats,
                text_encoder_name,
                training_json.clone(),
                model.clone(),
            )?;
        }
        if !keep_going {
            break;
        }
    }
    if window_n > 0 {
        final_loss = (window_sum / window_n as f64) as f32;
        if first_loss.is_nan() {
            first_loss = final_loss;
        }
    }
    let evaluator = Evaluator {
        model: model.valid().to_device(&device),
        config: config.clone(),
        stats,
        text_encoder: text_encoder_name.into(),
        device,
    };
    let summary = EvaluatorTrainSummary {
        checkpoint: ckpt_path,
        steps_done,
        train_clips: clips.len(),
        batch,
        first_loss,
        final_loss,
        logit_scale: scale_now,
        losses,
    };
    Ok((evaluator, summary))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn padding_marks_only_the_tokens_after_each_clip() {
        let device = crate::backend::default_device().unwrap();
        let a = vec![1.0f32; 5 * MOTION_INPUT_DIM];
        let b = vec![2.0f32; 9 * MOTION_INPUT_DIM];
        let batch = motion_batch(&[(a.as_slice(), 5), (b.as_slice(), 9)], 4, &device);
        assert_eq!(batch.tokens.dims(), [2, 3, 4 * MOTION_INPUT_DIM]);
        let pad = batch.padding.into_data().try_to_vec::<bool>().unwrap();
        // Clip a: 5 frames = 2 tokens; clip b: 9 frames = 3 tokens; position 0 is the query.
        assert_eq!(
            pad,
            vec![false, false, false, true, false, false, false, false]
        );
        let t = batch.tokens.into_data().try_to_vec::<f32>().unwrap();
        let per = 3 * 4 * MOTION_INPUT_DIM;
        assert!(t[..5 * MOTION_INPUT_DIM].iter().all(|&v| v == 1.0));
        assert!(t[5 * MOTION_INPUT_DIM..per].iter().all(|&v| v == 0.0));
        assert!(t[per..].iter().all(|&v| v == 2.0 || v == 0.0));
    }

    #[test]
    fn padding_does_not_change_an_embedding() {
        let device = crate::backend::default_device().unwrap();
        let cfg = EvaluatorConfig::tiny(8);
        let model = cfg.init(&device).unwrap();
        let mut rng = Rng::new(4);
        let a: Vec<f32> = (0..10 * MOTION_INPUT_DIM).map(|_| rng.normal()).collect();
        let b: Vec<f32> = (0..30 * MOTION_INPUT_DIM).map(|_| rng.normal()).collect();
        let alone =
            tensor_rows(model.encode_motion(motion_batch(&[(a.as_slice(), 10)], 4, &device)))
                .unwrap();
        let padded =
            tensor_rows(model.encode_motion(motion_batch(&[(&a, 10), (&b, 30)], 4, &device)))
                .unwrap();
        let diff: f32 = alone[0]
            .iter()
            .zip(&padded[0])
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(diff < 1e-5, "{diff}");
        let norm: f32 = alone[0].iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5, "{norm}");
    }

    #[test]
    fn clip_loss_is_log_b_for_uninformative_logits_and_small_for_aligned_pairs() {
        let device = crate::backend::default_device().unwrap();
        let b = 4;
        let same = Tensor::<2>::from_data(TensorData::new(vec![1.0f32; b * 2], [b, 2]), &device);
        let scale = Tensor::<1>::from_data(TensorData::new(vec![10.0f32], [1]), &device);
        let l = clip_loss(same.clone(), same, scale.clone()).into_scalar::<f32>();
        assert!((l - (b as f32).ln()).abs() < 1e-5, "{l}");
        let eye = Tensor::<2>::eye(b, &device);
        let l = clip_loss(eye.clone(), eye, scale).into_scalar::<f32>();
        // Diagonal logit 10, off-diagonal 0: -ln(e^10 / (e^10 + 3)).
        let want = -(10f32.exp() / (10f32.exp() + 3.0)).ln();
        assert!((l - want).abs() < 1e-5, "{l} vs {want}");
    }

    #[test]
    fn configs_validate() {
        assert!(
            EvaluatorConfig::preset("tiny", 16)
                .unwrap()
                .validate()
                .is_ok()
        );
        assert!(EvaluatorConfig::minilm().validate().is_ok());
        assert!(EvaluatorConfig::preset("huge", 16).is_err());
        let mut c = EvaluatorConfig::tiny(16);
        c.heads = 3;
        assert!(c.validate().is_err());
        let o = EvaluatorTrainOptions::with_steps(100);
        assert!(o.validate().is_ok());
        let shipped = EvaluatorTrainOptions::shipped();
        assert!(shipped.validate().is_ok());
        assert_eq!(shipped.steps, SHIPPED_STEPS);
        assert!(o.lr_at(0) < o.lr_at(o.warmup_steps));
        assert!((o.lr_at(99) - 0.1 * o.lr).abs() < 0.01 * o.lr);
    }
}
