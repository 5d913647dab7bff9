//! One VQ-VAE training step: forward, loss, backward, optimiser step, codebook EMA; and the
//! decoder-only step of a fine-tuning (encoder and codebook frozen).

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Int, Tensor, TensorData};
use symoflow_motion::rng::Rng;

use crate::config::VqVaeConfig;
use crate::error::ModelError;
use crate::vqvae::loss::{JointNorm, VqLoss, VqLossValues, vq_loss};
use crate::vqvae::model::VqVae;

/// The module after the step and the losses of the batch before it.
#[derive(Debug)]
pub struct VqTrainStep {
    pub model: VqVae,
    pub loss: VqLossValues,
}

/// The batch's loss values, or an error naming `what` when the total is not finite.
fn finite_values(loss: &VqLoss, what: &'static str) -> Result<VqLossValues, ModelError> {
    let values = loss.values();
    if values.total.is_finite() {
        Ok(values)
    } else {
        Err(ModelError::NonFiniteInput { what })
    }
}

/// One step on a batch `(B, 12, 22, T)`; `model` and `batch` live on an autodiff device.
/// `rng` drives the dead-code reset.
pub fn vq_train_step(
    model: VqVae,
    optim: &mut ModuleOptimizer,
    config: &VqVaeConfig,
    batch: Tensor<4>,
    norm: &JointNorm,
    lr: f64,
    rng: &mut Rng,
) -> Result<VqTrainStep, ModelError> {
    let out = model.forward(batch.clone())?;
    let loss = vq_loss(
        config,
        batch,
        out.reconstruction.clone(),
        out.commitment_loss.clone(),
        norm,
    );
    let values = finite_values(&loss, "VQ-VAE training loss")?;
    let grads = GradientsParams::from_grads(loss.total.backward(), &model);
    let model = optim.step(lr, model, grads);
    let model = model.ema_update(&out, rng);
    Ok(VqTrainStep {
        model,
        loss: values,
    })
}

/// Token noise of a decoder fine-tuning: each step a `share` of the tokens is replaced by one
/// of its nearest codes (the reconstruction target stays the true motion), so the decoder
/// learns to render the near-miss tokens a sampler draws as smoothly as the true ones.
#[derive(Debug, Clone, PartialEq)]
pub struct TokenNoise {
    /// Per code, its nearest other codes by L2 in the code space, closest first.
    pub neighbours: Vec<Vec<u32>>,
    pub share: f32,
}

/// Nearest codes considered by [`TokenNoise`].
pub const TOKEN_NOISE_NEIGHBOURS: usize = 8;

impl TokenNoise {
    /// From the (frozen) codebook of `model`; `share` in `(0, 1)`.
    pub fn new(model: &VqVae, share: f32) -> Result<Self, ModelError> {
        if !(share > 0.0 && share < 1.0) {
            return Err(ModelError::InvalidConfig {
                field: "token_noise",
                reason: format!("the replaced share must be in (0, 1), got {share}"),
            });
        }
        let book = model.quantizer.codebook();
        let [k, d] = book.dims();
        let v = crate::backend::f32_values(book, "VQ-VAE codebook")?;
        let keep = TOKEN_NOISE_NEIGHBOURS.min(k.saturating_sub(1));
        let neighbours = (0..k)
            .map(|a| {
                let row = &v[a * d..(a + 1) * d];
                let mut others: Vec<(f32, u32)> = (0..k)
                    .filter(|&b| b != a)
                    .map(|b| {
                        let o = &v[b * d..(b + 1) * d];
                        let dist: f32 = row.iter().zip(o).map(|(x, y)| (x - y) * (x - y)).sum();
                        (dist, b as u32)
                    })
                    .collect();
                others.sort_by(|x, y| x.0.total_cmp(&y.0));
                others.into_iter().take(keep).map(|(_, b)| b).collect()
            })
            .collect();
        Ok(Self { neighbours, share })
    }

    /// `tokens` with a `share` of them swapped for a random one of their neighbours.
    pub fn apply(&self, tokens: &mut [i64], rng: &mut Rng) {
        for t in tokens.iter_mut() {
            let Some(n) = usize::try_from(*t)
                .ok()
                .and_then(|i| self.neighbours.get(i))
            else {
                continue;
            };
            if n.is_empty() || !rng.bool(self.share) {
                continue;
            }
            *t = i64::from(n[rng.below(n.len())]);
        }
    }
}

/// One decoder-only step on a batch `(B, 12, 22, T)`: the encoder and codebook stay as they are
/// (no gradient reaches them, no codebook EMA), so every motion keeps its tokens and a flow model
/// trained on those tokens stays valid; only the decoder learns to reconstruct them better.
#[allow(clippy::too_many_arguments)]
pub fn vq_decoder_step(
    model: VqVae,
    optim: &mut ModuleOptimizer,
    config: &VqVaeConfig,
    batch: Tensor<4>,
    norm: &JointNorm,
    lr: f64,
    noise: Option<&TokenNoise>,
    rng: &mut Rng,
) -> Result<VqTrainStep, ModelError> {
    // Encode off the autodiff graph: a graph that never reaches the loss is never freed by the
    // backward pass (detaching alone leaked the encoder's graph, ~10 MB a step).
    let device = batch.device();
    let frozen = model.valid();
    let mut tokens = frozen.encode(batch.clone().without_autodiff())?;
    if let Some(noise) = noise {
        let dims = tokens.dims();
        let plain_device = tokens.device();
        let mut ids: Vec<i64> = tokens
            .into_data()
            .convert::<i64>()
            .try_to_vec()
            .map_err(|e| ModelError::InvalidConfig {
                field: "tokens",
                reason: format!("{e:?}"),
            })?;
        noise.apply(&mut ids, rng);
        tokens = Tensor::<3, Int>::from_data(TensorData::new(ids, dims), &plain_device);
    }
    let codes = frozen.quantizer.embed(tokens);
    let codes = Tensor::from_data(codes.into_data(), &device);
    let reconstruction = model.decoder.forward(codes);
    let loss = vq_loss(
        config,
        batch,
        reconstruction,
        Tensor::zeros([1], &device),
        norm,
    );
    let values = finite_values(&loss, "VQ-VAE decoder fine-tuning loss")?;
    let grads = GradientsParams::from_grads(loss.total.backward(), &model.decoder);
    let mut model = model;
    model.decoder = optim.step(lr, model.decoder, grads);
    Ok(VqTrainStep {
        model,
        loss: values,
    })
}
