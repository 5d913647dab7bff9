//! The VQ-VAE module: encoder -> quantizer -> decoder, with named outputs.

use burn::module::Module;
use burn::tensor::{Device, Int, Tensor};
use symoflow_motion::rng::Rng;

use crate::config::VqVaeConfig;
use crate::error::ModelError;
use crate::vqvae::conv::{Decoder, Encoder};
use crate::vqvae::quantizer::Quantizer;

/// The motion VQ-VAE shared by both persons.
#[derive(Module, Debug)]
pub struct VqVae {
    pub encoder: Encoder,
    pub quantizer: Quantizer,
    pub decoder: Decoder,
    joints: usize,
    joint_features: usize,
    latent_joints: usize,
}

/// Output of [`VqVae::forward`].
#[derive(Debug, Clone)]
pub struct VqOutput {
    /// `(B, d, J, T)`, the decoder's output from the straight-through codes.
    pub reconstruction: Tensor<4>,
    /// `(B, T/4, j)` code ids.
    pub tokens: Tensor<3, Int>,
    /// Scalar `(1)`.
    pub commitment_loss: Tensor<1>,
    /// `(B * T/4 * j, d')` detached latents and `(B * T/4 * j)` ids for [`VqVae::ema_update`].
    pub flat_latents: Tensor<2>,
    pub flat_tokens: Tensor<1, Int>,
}

impl VqVaeConfig {
    /// Build the module (validates the config first).
    pub fn init(&self, device: &Device) -> Result<VqVae, ModelError> {
        self.validate()?;
        Ok(VqVae {
            encoder: Encoder::new(self, device),
            quantizer: Quantizer::new(self, device),
            decoder: Decoder::new(self, device),
            joints: self.joints,
            joint_features: self.joint_features,
            latent_joints: self.latent_joints(),
        })
    }
}

impl VqVae {
    pub fn codebook_size(&self) -> usize {
        self.quantizer.codebook_size()
    }

    pub fn latent_joints(&self) -> usize {
        self.latent_joints
    }

    /// Checks that `x` is `(B, d, J, T)` with `T` a positive multiple of 4.
    pub fn check_input(&self, x: &Tensor<4>) -> Result<(), ModelError> {
        let [b, d, j, t] = x.dims();
        if b == 0 || d != self.joint_features || j != self.joints || t == 0 || !t.is_multiple_of(4)
        {
            return Err(ModelError::TensorShape {
                what: "VQ-VAE input",
                expected: format!(
                    "(B > 0, {}, {}, T a positive multiple of 4)",
                    self.joint_features, self.joints
                ),
                got: format!("{:?}", x.dims()),
            });
        }
        Ok(())
    }

    /// Encoder latents `(B, d, J, T) -> (B, d', j, T/4)`.
    pub fn encode_latents(&self, x: Tensor<4>) -> Result<Tensor<4>, ModelError> {
        self.check_input(&x)?;
        Ok(self.encoder.forward(x))
    }

    /// Motion `(B, d, J, T)` -> tokens `(B, T/4, j)` in `0..|C|`.
    pub fn encode(&self, x: Tensor<4>) -> Result<Tensor<3, Int>, ModelError> {
        let z = self.encode_latents(x)?;
        Ok(self.quantizer.forward(z).tokens)
    }

    /// Tokens `(B, n, j)` -> motion `(B, d, J, 4n)`.
    pub fn decode_tokens(&self, tokens: Tensor<3, Int>) -> Result<Tensor<4>, ModelError> {
        let [b, n, j] = tokens.dims();
        if b == 0 || n == 0 || j != self.latent_joints {
            return Err(ModelError::TensorShape {
                what: "VQ-VAE tokens",
                expected: format!("(B > 0, n > 0, {})", self.latent_joints),
                got: format!("{:?}", tokens.dims()),
            });
        }
        Ok(self.decoder.forward(self.quantizer.embed(tokens)))
    }

    /// Per-token code probabilities `(B, n, j, |C|)` -> motion `(B, d, J, 4n)` through the
    /// expected code vectors; differentiable in the probabilities.
    pub fn decode_probabilities(&self, probs: Tensor<4>) -> Tensor<4> {
        self.decoder
            .forward(self.quantizer.embed_probabilities(probs))
    }

    /// Full pass `(B, d, J, T)`: encode, quantise (straight-through), decode.
    pub fn forward(&self, x: Tensor<4>) -> Result<VqOutput, ModelError> {
        let z = self.encode_latents(x)?;
        let q = self.quantizer.forward(z);
        Ok(VqOutput {
            reconstruction: self.decoder.forward(q.quantized),
            tokens: q.tokens,
            commitment_loss: q.commitment_loss,
            flat_latents: q.flat_latents,
            flat_tokens: q.flat_tokens,
        })
    }

    /// The codebook's EMA step after an optimiser step (see [`Quantizer::ema_update`]).
    pub fn ema_update(self, out: &VqOutput, rng: &mut Rng) -> Self {
        let quantizer =
            self.quantizer
                .ema_update(out.flat_latents.clone(), out.flat_tokens.clone(), rng);
        Self { quantizer, ..self }
    }
}

/// Model kind recorded in VQ-VAE checkpoints.
pub const VQ_CHECKPOINT_KIND: &str = "vqvae";

/// A VQ-VAE read from a checkpoint, with what it was saved with.
#[derive(Debug)]
pub struct LoadedVqVae {
    pub model: VqVae,
    pub config: VqVaeConfig,
    /// The normalisation statistics the model was trained with, when saved.
    pub stats: Option<symoflow_motion::stats::NormStats>,
}

impl VqVae {
    /// Save weights, `config` and optional normalisation statistics to one file.
    pub fn save_checkpoint(
        &self,
        path: &std::path::Path,
        config: &VqVaeConfig,
        stats: Option<&symoflow_motion::stats::NormStats>,
    ) -> Result<(), ModelError> {
        let extra = serde_json::json!({ "norm_stats": stats });
        crate::checkpoint::save(path, VQ_CHECKPOINT_KIND, config, extra, self.clone())
    }

    /// Load a VQ-VAE checkpoint with the config it carries.
    pub fn load_checkpoint(
        path: &std::path::Path,
        device: &Device,
    ) -> Result<LoadedVqVae, ModelError> {
        let ckpt = crate::checkpoint::Checkpoint::read(path)?;
        ckpt.expect_kind(VQ_CHECKPOINT_KIND)?;
        let config: VqVaeConfig = ckpt.config()?;
        let model = ckpt.load_into(config.init(device)?)?;
        let stats = match ckpt.header.extra.get("norm_stats") {
            None | Some(serde_json::Value::Null) => None,
            Some(v) => Some(serde_json::from_value(v.clone()).map_err(|e| {
                ModelError::CheckpointFormat {
                    path: path.to_path_buf(),
                    reason: format!("norm_stats do not parse: {e}"),
                }
            })?),
        };
        Ok(LoadedVqVae {
            model,
            config,
            stats,
        })
    }

    /// Load a checkpoint whose network is `config`'s ([`VqVaeConfig::architecture`]): its loss
    /// weights may differ (a decoder fine-tuned with other weights still fits the flow trained
    /// over its encoder), anything that shapes the weights, tokens or decoding may not.
    pub fn load_checkpoint_expecting(
        path: &std::path::Path,
        config: &VqVaeConfig,
        device: &Device,
    ) -> Result<LoadedVqVae, ModelError> {
        let ckpt = crate::checkpoint::Checkpoint::read(path)?;
        ckpt.expect_kind(VQ_CHECKPOINT_KIND)?;
        let stored: VqVaeConfig = ckpt.config()?;
        ckpt.expect_config_of(&stored.architecture(), &config.architecture())?;
        Self::load_checkpoint(path, device)
    }
}
