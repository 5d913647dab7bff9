//! The flow-transformer stage: the training clips tokenised once by a frozen VQ-VAE, random
//! aligned two-person windows of tokens, the interaction-symmetric path, cross-entropy plus the
//! motion-consistency loss through the frozen decoder, AdamW, the Table 5 schedule,
//! checkpoints and resume. The finished run folder holds the VQ-VAE too (a complete model).

use std::collections::HashMap;
use std::path::Path;

use burn::module::Module;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};
use symoflow_motion::features::JointFeatures;
use symoflow_motion::interhuman::Split;
use symoflow_motion::rng::Rng;

use crate::backend::{device_by_name, training_device};
use crate::config::{ModelConfig, VqVaeConfig};
use crate::error::ModelError;
use crate::net::{
    ConsistencyTarget, InterM, TokenGrid, TokenPair, flow_train_step, make_flow_batch,
};
use crate::train::data::{Augment, MotionDataset};
use crate::train::{
    FLOW_CKPT, FLOW_OPTIM, LoopOptions, LossMeter, RunDir, StepReport, TrainState, VQ_CKPT,
    copy_into, finish_step, step_seed,
};
use crate::vqvae::{JointNorm, VqVae, layouts_to_tensor};

/// Options of a flow run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowTrainOptions {
    #[serde(flatten)]
    pub run: LoopOptions,
    pub augment: bool,
    /// Name of the text encoder the embeddings come from (recorded, checked at load time).
    pub text_encoder: String,
}

impl FlowTrainOptions {
    pub fn defaults(config: &ModelConfig, steps: usize, text_encoder: &str) -> Self {
        let batch = if config.name == "paper" { 36 } else { 16 };
        Self {
            run: LoopOptions {
                steps,
                batch,
                window: 64,
                seed: 0,
                schedule: super::LrSchedule::flow_paper(),
                checkpoint_every: 500,
                log_every: 10,
                backend: crate::backend::DEFAULT_BACKEND.into(),
            },
            augment: true,
            text_encoder: text_encoder.into(),
        }
    }
}

/// Sentence embeddings of captions (the text encoder, frozen).
pub type EmbedFn<'a> = dyn Fn(&[&str]) -> Result<Vec<Vec<f32>>, ModelError> + 'a;

/// What a flow run reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlowRunSummary {
    pub steps: usize,
    pub resumed_from: usize,
    /// The step the progress callback stopped the run at, if it did.
    pub stopped_at: Option<usize>,
    pub train_clips: usize,
    pub final_loss: f32,
    pub final_cross_entropy: f32,
}

/// A clip tokenised whole: per person `n x j` ids, time-major, plus its captions' indices.
struct TokenClip {
    tokens: [Vec<u32>; 2],
    steps: usize,
    captions: Vec<usize>,
    clip: usize,
}

pub(crate) fn flow_optimizer() -> ModuleOptimizer {
    // InterMask trains the transformer with AdamW, betas (0.9, 0.99), weight decay 1e-5.
    AdamWConfig::new()
        .with_beta_2(0.99)
        .with_weight_decay(1e-5)
        .init()
}

/// Tokens of every person of every clip, from the frozen VQ-VAE.
fn tokenise(
    vq: &VqVae,
    dataset: &MotionDataset,
    min_steps: usize,
) -> Result<Vec<Vec<u32>>, ModelError> {
    let device = vq.devices().first().cloned().unwrap_or_default();
    let d = VqVaeConfig::TIME_DOWNSAMPLE;
    let mut out = Vec::with_capacity(dataset.clips.len() * 2);
    for clip in &dataset.clips {
        let t = clip.frames() / d * d;
        if t / d < min_steps {
            out.push(Vec::new());
            out.push(Vec::new());
            continue;
        }
        for person in &clip.persons {
            let x = layouts_to_tensor(&[&person[..t]], &device)?;
            let ids = vq.encode(x)?.into_data().convert::<i64>();
            let ids = ids.as_slice::<i64>().map_err(|e| ModelError::TensorShape {
                what: "token ids",
                expected: "i64".into(),
                got: format!("{e:?}"),
            })?;
            out.push(ids.iter().map(|&v| v as u32).collect());
        }
    }
    Ok(out)
}

/// Train (or resume) the transformer on `data`'s train split with the frozen VQ-VAE at `vq_path`.
#[allow(clippy::too_many_arguments)] // the stage's inputs, each distinct
pub fn train_flow(
    data: &Path,
    vq_path: &Path,
    config: &ModelConfig,
    opts: &FlowTrainOptions,
    embed: &EmbedFn<'_>,
    run: &RunDir,
    resume: bool,
    progress: &mut dyn FnMut(&StepReport) -> bool,
) -> Result<FlowRunSummary, ModelError> {
    config.validate()?;
    opts.run.validate()?;
    let o = &opts.run;
    let options_json = serde_json::to_value(opts).map_err(|e| ModelError::RunState {
        path: run.root.clone(),
        reason: e.to_string(),
    })?;
    let device = device_by_name(&o.backend)?;
    let ad = training_device(&device);

    let (mut net, mut optim, start, vq_source) = if resume {
        let state = run.read_state()?;
        run.check_resume(&state, "flow", config, &options_json)?;
        let (net, stored) = InterM::load_checkpoint(&run.path(FLOW_CKPT), &ad)?;
        if &stored != config {
            return Err(ModelError::CheckpointConfigMismatch {
                path: run.path(FLOW_CKPT),
                diff: "the checkpoint's model config is not the run's".into(),
            });
        }
        let optim_path = run.path(FLOW_OPTIM);
        let bytes = std::fs::read(&optim_path).map_err(|source| ModelError::RunIo {
            path: optim_path.clone(),
            source,
        })?;
        let optim = flow_optimizer()
            .from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| ModelError::CheckpointWeights {
                path: optim_path.clone(),
                reason: format!("optimiser state: {e}"),
            })?;
        // The run's own copy of the VQ-VAE is the one it trained with.
        (net, optim, state.next_step, run.path(VQ_CKPT))
    } else {
        run.create_fresh()?;
        ad.seed(o.seed);
        let net =
            config
                .transformer
                .init(config.vq.codebook_size, config.vq.latent_joints(), &ad)?;
        (net, flow_optimizer(), 0, vq_path.to_path_buf())
    };
    let vq = VqVae::load_checkpoint_expecting(&vq_source, &config.vq, &device)?;
    let stats = vq.stats.clone().ok_or_else(|| ModelError::RunState {
        path: vq_source.clone(),
        reason: "the VQ-VAE checkpoint holds no normalisation statistics".into(),
    })?;
    if !resume {
        copy_into(run, &vq_source, VQ_CKPT)?;
    }
    let vq_ad = vq.model.clone().to_device(&ad).no_grad();
    let norm = JointNorm::from_stats(&stats)?;
    let augment = if opts.augment {
        Augment::ALL
    } else {
        Augment::NONE
    };
    let dataset = MotionDataset::load(data, Split::Train, Some(&stats), augment, o.window)?;
    let d = VqVaeConfig::TIME_DOWNSAMPLE;
    let steps_per_window = o.window / d;
    if steps_per_window > config.transformer.max_latent_steps {
        return Err(ModelError::InvalidConfig {
            field: "window",
            reason: format!(
                "{} frames = {steps_per_window} latent steps, more than the transformer's \
                 max_latent_steps {}",
                o.window, config.transformer.max_latent_steps
            ),
        });
    }
    let tokens = tokenise(&vq.model, &dataset, steps_per_window)?;

    // Every distinct caption embedded once.
    let mut caption_index: HashMap<String, usize> = HashMap::new();
    let mut captions: Vec<String> = Vec::new();
    let mut clips = Vec::new();
    for (ci, clip) in dataset.clips.iter().enumerate() {
        let steps = tokens[2 * ci].len() / config.vq.latent_joints();
        if steps < steps_per_window {
            continue;
        }
        let idx = clip
            .captions
            .iter()
            .map(|c| {
                *caption_index.entry(c.clone()).or_insert_with(|| {
                    captions.push(c.clone());
                    captions.len() - 1
                })
            })
            .collect();
        clips.push(TokenClip {
            tokens: [tokens[2 * ci].clone(), tokens[2 * ci + 1].clone()],
            steps,
            captions: idx,
            clip: ci,
        });
    }
    let caption_refs: Vec<&str> = captions.iter().map(|s| s.as_str()).collect();
    let embeddings = embed(&caption_refs)?;
    if let Some(bad) = embeddings
        .iter()
        .position(|e| e.len() != config.transformer.text_dim)
    {
        return Err(ModelError::ShapeMismatch {
            what: "text embedding (text encoder output vs transformer.text_dim)",
            expected: config.transformer.text_dim,
            got: embeddings[bad].len(),
        });
    }

    let j = config.vq.latent_joints();
    let grid = TokenGrid {
        batch: o.batch,
        steps: steps_per_window,
        latent_joints: j,
    };
    let flow_cfg = config.flow.clone();
    // With all three weights 0 (the ablation without it) the consistency loss is not computed.
    let consistency_on =
        flow_cfg.lambda_vel > 0.0 || flow_cfg.lambda_fc > 0.0 || flow_cfg.lambda_bl > 0.0;
    run.prepare_csv(
        "step,lr,total,cross_entropy,velocity,foot_contact,bone_length",
        start,
    )?;
    let mut state = TrainState {
        stage: "flow".into(),
        config: config.clone(),
        options: options_json,
        next_step: start,
        train_clips: clips.len(),
        crate_version: env!("CARGO_PKG_VERSION").into(),
        pending: if resume {
            run.read_state()?.pending
        } else {
            LossMeter::default()
        },
    };
    let (mut last, mut last_ce) = (f32::NAN, f32::NAN);
    let mut stopped_at = None;
    for step in start..o.steps {
        let mut rng = Rng::derive(o.seed, step as u64);
        ad.seed(step_seed(o.seed, step));
        let mut pairs = Vec::with_capacity(o.batch);
        let mut spans = Vec::with_capacity(o.batch);
        for _ in 0..o.batch {
            let c = &clips[rng.below(clips.len())];
            let s = rng.below(c.steps - steps_per_window + 1);
            let cap = c.captions[rng.below(c.captions.len())];
            let cut = |t: &[u32]| t[s * j..(s + steps_per_window) * j].to_vec();
            pairs.push(TokenPair {
                first: cut(&c.tokens[0]),
                second: cut(&c.tokens[1]),
                text: embeddings[cap].clone(),
            });
            spans.push((c.clip, s * d));
        }
        let batch = make_flow_batch(
            &pairs,
            grid,
            config.vq.codebook_size,
            &flow_cfg,
            &mut rng,
            &ad,
        )?;
        let consistency = if consistency_on {
            let motions: Vec<&[JointFeatures]> = spans
                .iter()
                .zip(&batch.generated_is_first)
                .map(|(&(ci, f0), &first)| {
                    let p = &dataset.clips[ci].persons[usize::from(!first)];
                    &p[f0..f0 + o.window]
                })
                .collect();
            Some(ConsistencyTarget {
                vq: &vq_ad,
                motion: layouts_to_tensor(&motions, &ad)?,
                norm: &norm,
            })
        } else {
            None
        };
        let lr = o.schedule.lr_at(step, o.steps);
        let (next, l) = flow_train_step(net, &mut optim, batch, &flow_cfg, consistency, lr)?;
        net = next;
        (last, last_ce) = (l.total, l.cross_entropy);
        let done = step + 1;
        let keep_going = finish_step(
            run,
            &mut state,
            o,
            done,
            lr,
            &[
                l.total,
                l.cross_entropy,
                l.velocity,
                l.foot_contact,
                l.bone_length,
            ],
            progress,
            "flow",
            || {
                net.save_checkpoint_with_text(&run.path(FLOW_CKPT), config, &opts.text_encoder)?;
                let bytes = optim
                    .into_bytes()
                    .map_err(|e| ModelError::CheckpointWeights {
                        path: run.path(FLOW_OPTIM),
                        reason: format!("optimiser state: {e}"),
                    })?;
                run.write_atomic(FLOW_OPTIM, &bytes)
            },
        )?;
        if !keep_going {
            stopped_at = Some(done);
            break;
        }
    }
    Ok(FlowRunSummary {
        steps: o.steps,
        resumed_from: start,
        stopped_at,
        train_clips: clips.len(),
        final_loss: last,
        final_cross_entropy: last_ce,
    })
}
