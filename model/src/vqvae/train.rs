//! One VQ-VAE training step: forward, loss, backward, optimiser step, codebook EMA; and the
//! decoder-only step of a fine-tuning (encoder and codebook frozen).

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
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

/// One decoder-only step on a batch `(B, 12, 22, T)`: the encoder and codebook stay as they are
/// (no gradient reaches them, no codebook EMA), so every motion keeps its tokens and a flow model
/// trained on those tokens stays valid; only the decoder learns to reconstruct them better.
pub fn vq_decoder_step(
    model: VqVae,
    optim: &mut ModuleOptimizer,
    config: &VqVaeConfig,
    batch: Tensor<4>,
    norm: &JointNorm,
    lr: f64,
) -> Result<VqTrainStep, ModelError> {
    // Encode off the autodiff graph: a graph that never reaches the loss is never freed by the
    // backward pass (detaching alone leaked the encoder's graph, ~10 MB a step).
    let device = batch.device();
    let frozen = model.valid();
    let tokens = frozen.encode(batch.clone().without_autodiff())?;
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
