//! The VQ-VAE stage: random single-person windows of the training split (both persons, swap
//! and mirror augmentation), AdamW, the Table 5 schedule, periodic checkpoints, resume; and the
//! reconstruction error of a trained VQ-VAE on a split.

use std::path::Path;

use burn::module::Module;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};
use symoflow_motion::features::JointFeatures;
use symoflow_motion::interhuman::Split;
use symoflow_motion::rng::Rng;

use crate::backend::{device_by_name, training_device};
use crate::config::ModelConfig;
use crate::error::ModelError;
use crate::train::data::{Augment, MotionDataset, PositionBalance};
use crate::train::{
    LoopOptions, LossMeter, RunDir, StepReport, TrainState, VQ_CKPT, VQ_OPTIM, finish_step,
    step_seed,
};
use crate::vqvae::{
    JointNorm, TokenNoise, VqVae, layouts_to_tensor, tensor_to_layouts, vq_decoder_step,
    vq_train_step,
};

/// Options of a VQ-VAE run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VqTrainOptions {
    #[serde(flatten)]
    pub run: LoopOptions,
    /// Swap and mirror augmentation of the training clips.
    pub augment: bool,
    /// The share of each batch's windows whose motions are drawn by [`PositionBalance`] (rare
    /// root placements more often), the rest uniformly; `None`: all uniform.
    #[serde(default)]
    pub balance_positions: Option<f32>,
    /// Fine-tune only the decoder of this trained VQ-VAE checkpoint (same config): its encoder,
    /// codebook and normalisation statistics stay fixed, so every motion keeps its tokens and a
    /// flow model trained over the checkpoint stays valid. `None`: train a VQ-VAE from scratch.
    #[serde(default)]
    pub finetune_decoder: Option<std::path::PathBuf>,
    /// Decoder fine-tuning only: the share of tokens replaced each step by one of their
    /// nearest codes, the target staying the true motion ([`crate::vqvae::TokenNoise`]).
    /// `None`: the true tokens only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token_noise: Option<f32>,
}

impl VqTrainOptions {
    pub fn validate(&self) -> Result<(), ModelError> {
        self.run.validate()?;
        match self.balance_positions {
            Some(share) if !(share > 0.0 && share <= 1.0) => Err(ModelError::InvalidConfig {
                field: "balance_positions",
                reason: format!("the balanced share must be in (0, 1], got {share}"),
            }),
            _ => Ok(()),
        }?;
        match self.token_noise {
            Some(share) if !(share > 0.0 && share < 1.0) => Err(ModelError::InvalidConfig {
                field: "token_noise",
                reason: format!("the replaced share must be in (0, 1), got {share}"),
            }),
            Some(_) if self.finetune_decoder.is_none() => Err(ModelError::InvalidConfig {
                field: "token_noise",
                reason: "applies to a decoder fine-tuning only (--finetune-decoder)".into(),
            }),
            _ => Ok(()),
        }
    }

    /// Defaults for `config`: the paper's schedule, 64-frame windows.
    pub fn defaults(config: &ModelConfig, steps: usize) -> Self {
        let batch = if config.name == "paper" { 512 } else { 32 };
        Self {
            run: LoopOptions {
                steps,
                batch,
                window: 64,
                seed: 0,
                schedule: super::LrSchedule::vq_paper(),
                checkpoint_every: 500,
                log_every: 10,
                backend: crate::backend::DEFAULT_BACKEND.into(),
            },
            augment: true,
            balance_positions: None,
            finetune_decoder: None,
            token_noise: None,
        }
    }
}

/// What a finished (or interrupted-and-finished) VQ run reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VqRunSummary {
    pub steps: usize,
    pub resumed_from: usize,
    /// The step the progress callback stopped the run at, if it did.
    pub stopped_at: Option<usize>,
    pub train_clips: usize,
    pub final_loss: f32,
    /// Mean per-joint position error of the reconstruction on the validation split (m), when
    /// the data has one.
    pub val_mpjpe_m: Option<f32>,
}

/// Reconstruction error over whole clips of a dataset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReconError {
    /// Mean per-joint position error (m) in the canonical frame.
    pub mpjpe_m: f32,
    /// The worst clip's mean error (m).
    pub worst_clip_m: f32,
    pub clips: usize,
}

pub(crate) fn vq_optimizer() -> ModuleOptimizer {
    // InterMask/T2M-GPT train the VQ with AdamW, betas (0.9, 0.99), no weight decay.
    AdamWConfig::new()
        .with_beta_2(0.99)
        .with_weight_decay(0.0)
        .init()
}

fn optim_err(path: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::CheckpointWeights {
        path: path.to_path_buf(),
        reason: format!("optimiser state: {e}"),
    }
}

/// Train (or resume) a VQ-VAE on `data`'s train split into `run`.
pub fn train_vq(
    data: &Path,
    config: &ModelConfig,
    opts: &VqTrainOptions,
    run: &RunDir,
    resume: bool,
    progress: &mut dyn FnMut(&StepReport) -> bool,
) -> Result<VqRunSummary, ModelError> {
    config.validate()?;
    opts.validate()?;
    let o = &opts.run;
    let options_json = serde_json::to_value(opts).map_err(|e| ModelError::RunState {
        path: run.root.clone(),
        reason: e.to_string(),
    })?;
    let device = device_by_name(&o.backend)?;
    let ad = training_device(&device);
    let augment = if opts.augment {
        Augment::ALL
    } else {
        Augment::NONE
    };

    let (mut model, mut optim, stats, start) = if resume {
        let state = run.read_state()?;
        run.check_resume(&state, "vq", config, &options_json)?;
        let loaded = VqVae::load_checkpoint_expecting(&run.path(VQ_CKPT), &config.vq, &ad)?;
        let stats = loaded.stats.ok_or_else(|| ModelError::RunState {
            path: run.path(VQ_CKPT),
            reason: "holds no normalisation statistics".into(),
        })?;
        let optim_path = run.path(VQ_OPTIM);
        let bytes = std::fs::read(&optim_path).map_err(|source| ModelError::RunIo {
            path: optim_path.clone(),
            source,
        })?;
        let optim = vq_optimizer()
            .from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| optim_err(&optim_path, e))?;
        (loaded.model, optim, Some(stats), state.next_step)
    } else if let Some(from) = &opts.finetune_decoder {
        let loaded = VqVae::load_checkpoint_expecting(from, &config.vq, &ad)?;
        let stats = loaded.stats.ok_or_else(|| ModelError::RunState {
            path: from.clone(),
            reason: "holds no normalisation statistics, so it cannot be fine-tuned".into(),
        })?;
        run.create_fresh()?;
        ad.seed(o.seed);
        (loaded.model, vq_optimizer(), Some(stats), 0)
    } else {
        run.create_fresh()?;
        ad.seed(o.seed);
        (config.vq.init(&ad)?, vq_optimizer(), None, 0)
    };
    let dataset = MotionDataset::load(data, Split::Train, stats.as_ref(), augment, o.window)?;
    let norm = JointNorm::from_stats(&dataset.stats)?;
    let balance = match opts.balance_positions {
        Some(share) => Some((PositionBalance::new(&dataset, &norm, o.window)?, share)),
        None => None,
    };
    let noise = match opts.token_noise {
        Some(share) => Some(TokenNoise::new(&model, share)?),
        None => None,
    };
    let header = "step,lr,total,recon,commitment,velocity,foot_contact,bone_length,position,acceleration,hand";
    run.prepare_csv(header, start)?;
    let mut state = TrainState {
        stage: "vq".into(),
        config: config.clone(),
        options: options_json,
        next_step: start,
        train_clips: dataset.clips.len(),
        crate_version: env!("CARGO_PKG_VERSION").into(),
        pending: if resume {
            run.read_state()?.pending
        } else {
            LossMeter::default()
        },
    };
    let mut last_loss = f32::NAN;
    let mut stopped_at = None;
    for step in start..o.steps {
        let mut rng = Rng::derive(o.seed, step as u64);
        ad.seed(step_seed(o.seed, step));
        let windows = match &balance {
            Some((b, share)) => {
                dataset.vq_windows_balanced(o.batch, o.window, b, *share, &mut rng)?
            }
            None => dataset.vq_windows(o.batch, o.window, &mut rng)?,
        };
        let refs: Vec<&[JointFeatures]> = windows.iter().map(|w| w.as_slice()).collect();
        let batch = layouts_to_tensor(&refs, &ad)?;
        let lr = o.schedule.lr_at(step, o.steps);
        let out = if opts.finetune_decoder.is_some() {
            vq_decoder_step(
                model,
                &mut optim,
                &config.vq,
                batch,
                &norm,
                lr,
                noise.as_ref(),
                &mut rng,
            )?
        } else {
            vq_train_step(model, &mut optim, &config.vq, batch, &norm, lr, &mut rng)?
        };
        model = out.model;
        let l = out.loss;
        last_loss = l.total;
        let done = step + 1;
        let keep_going = finish_step(
            run,
            &mut state,
            o,
            done,
            lr,
            &[
                l.total,
                l.recon,
                l.commitment,
                l.velocity,
                l.foot_contact,
                l.bone_length,
                l.position,
                l.acceleration,
                l.hand,
            ],
            progress,
            "vq-vae",
            || {
                model.save_checkpoint(&run.path(VQ_CKPT), &config.vq, Some(&dataset.stats))?;
                let bytes = optim
                    .into_bytes()
                    .map_err(|e| optim_err(&run.path(VQ_OPTIM), e))?;
                run.write_atomic(VQ_OPTIM, &bytes)
            },
        )?;
        if !keep_going {
            stopped_at = Some(done);
            break;
        }
    }
    let val = if stopped_at.is_some() {
        Err(ModelError::DatasetContent {
            path: data.to_path_buf(),
            reason: "stopped early".into(),
        })
    } else {
        MotionDataset::load(
            data,
            Split::Val,
            Some(&dataset.stats),
            Augment::NONE,
            crate::config::VqVaeConfig::TIME_DOWNSAMPLE,
        )
    };
    let val_mpjpe_m = match val {
        Ok(val) => Some(vq_reconstruction_error(&model.valid(), &val)?.mpjpe_m),
        Err(ModelError::DatasetContent { .. }) => None,
        Err(e) => return Err(e),
    };
    Ok(VqRunSummary {
        steps: o.steps,
        resumed_from: start,
        stopped_at,
        train_clips: dataset.clips.len(),
        final_loss: last_loss,
        val_mpjpe_m,
    })
}

/// Encode and decode every person of every clip whole (cropped to a multiple of 4 frames) and
/// measure the joint position error after undoing the normalisation.
pub fn vq_reconstruction_error(
    vq: &VqVae,
    dataset: &MotionDataset,
) -> Result<ReconError, ModelError> {
    let norm = JointNorm::from_stats(&dataset.stats)?;
    let device = vq.devices().first().cloned().unwrap_or_default();
    let d = crate::config::VqVaeConfig::TIME_DOWNSAMPLE;
    let (mut sum, mut n, mut worst, mut clips) = (0.0f64, 0usize, 0.0f32, 0usize);
    for clip in &dataset.clips {
        let t = clip.frames() / d * d;
        if t == 0 {
            continue;
        }
        let (mut clip_sum, mut clip_n) = (0.0f64, 0usize);
        for person in &clip.persons {
            let x = layouts_to_tensor(&[&person[..t]], &device)?;
            let tokens = vq.encode(x)?;
            let recon = tensor_to_layouts(vq.decode_tokens(tokens)?)?;
            for (truth, pred) in person[..t].iter().zip(&recon[0]) {
                for j in 0..truth.len() {
                    let mut e2 = 0.0f32;
                    for k in 0..3 {
                        let s = norm.std[j][k];
                        let diff = (truth[j][k] - pred[j][k]) * s;
                        e2 += diff * diff;
                    }
                    clip_sum += f64::from(e2.sqrt());
                    clip_n += 1;
                }
            }
        }
        sum += clip_sum;
        n += clip_n;
        worst = worst.max((clip_sum / clip_n.max(1) as f64) as f32);
        clips += 1;
    }
    if n == 0 {
        return Err(ModelError::InvalidConfig {
            field: "dataset",
            reason: "no clip long enough to reconstruct".into(),
        });
    }
    Ok(ReconError {
        mpjpe_m: (sum / n as f64) as f32,
        worst_clip_m: worst,
        clips,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn the_balanced_share_is_validated() {
        let mut o = VqTrainOptions::defaults(&ModelConfig::tiny(), 10);
        assert!(o.validate().is_ok());
        for share in [0.0, -0.5, 1.5, f32::NAN] {
            o.balance_positions = Some(share);
            let err = o.validate().unwrap_err().to_string();
            assert!(err.contains("balance_positions"), "{share}: {err}");
        }
        o.balance_positions = Some(1.0);
        assert!(o.validate().is_ok());
    }
}
