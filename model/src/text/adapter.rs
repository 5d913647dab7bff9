//! The learned adapter between a frozen sentence encoder and the Inter-M transformer.
//!
//! The encoder (MiniLM) is frozen, so the only text parameters that training can move are
//! here (and in the transformer's own text projection). The trainer owns one `TextAdapter`,
//! trains it with the transformer and saves it in the same checkpoint.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::gelu;
use burn::tensor::{Device, Tensor};

use crate::error::ModelError;

/// Shape of the adapter: `input_dim` (the encoder's, 384 for MiniLM) -> `hidden` ->
/// `output_dim` (the transformer's `text_dim`).
#[derive(Config, Debug, PartialEq)]
pub struct TextAdapterConfig {
    /// The encoder's embedding size.
    pub input_dim: usize,
    /// The transformer's `text_dim`.
    pub output_dim: usize,
    /// Width of the hidden layer.
    pub hidden: usize,
}

impl TextAdapterConfig {
    /// The adapter from MiniLM's 384 numbers to `text_dim`, hidden width `text_dim`.
    pub fn for_minilm(text_dim: usize) -> Self {
        Self::new(super::MINILM_DIM, text_dim, text_dim)
    }

    pub fn init(&self, device: &Device) -> Result<TextAdapter, ModelError> {
        for (field, v) in [
            ("TextAdapterConfig.input_dim", self.input_dim),
            ("TextAdapterConfig.output_dim", self.output_dim),
            ("TextAdapterConfig.hidden", self.hidden),
        ] {
            if v == 0 {
                return Err(ModelError::InvalidConfig {
                    field,
                    reason: "must be at least 1".into(),
                });
            }
        }
        Ok(TextAdapter {
            // The encoder's outputs are unit-length (entries ~ 1/sqrt(384)); the LayerNorm
            // brings them to unit variance so the first Linear starts in its usual regime.
            norm: LayerNormConfig::new(self.input_dim).init(device),
            up: LinearConfig::new(self.input_dim, self.hidden).init(device),
            down: LinearConfig::new(self.hidden, self.output_dim).init(device),
            input_dim: self.input_dim,
            output_dim: self.output_dim,
        })
    }
}

/// `LayerNorm -> Linear -> GELU -> Linear`: `(B, input_dim)` sentence embeddings to
/// `(B, output_dim)` text features for `InterMInput::text`.
#[derive(Module, Debug)]
pub struct TextAdapter {
    norm: LayerNorm,
    up: Linear,
    down: Linear,
    input_dim: usize,
    output_dim: usize,
}

impl TextAdapter {
    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    pub fn output_dim(&self) -> usize {
        self.output_dim
    }

    /// `(B, input_dim)` -> `(B, output_dim)`; any other width is a `TensorShape` error.
    pub fn forward(&self, embeddings: Tensor<2>) -> Result<Tensor<2>, ModelError> {
        let [b, d] = embeddings.dims();
        if d != self.input_dim {
            return Err(ModelError::TensorShape {
                what: "text adapter input",
                expected: format!("[B, {}]", self.input_dim),
                got: format!("{:?}", [b, d]),
            });
        }
        let h = gelu(self.up.forward(self.norm.forward(embeddings)));
        Ok(self.down.forward(h))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use burn::optim::GradientsParams;

    use super::*;
    use crate::text::{HashTextEncoder, TextEncoder};

    #[test]
    fn adapter_maps_encoder_width_to_text_dim_and_rejects_other_widths() {
        let device = crate::backend::default_device().unwrap();
        let adapter = TextAdapterConfig::new(16, 8, 12).init(&device).unwrap();
        let enc = HashTextEncoder::new(16, 0).unwrap();
        let x = enc.embed_tensor(&["a", "b", "c"], &device).unwrap();
        let y = adapter.forward(x).unwrap();
        assert_eq!(y.dims(), [3, 8]);
        let bad = Tensor::<2>::zeros([2, 5], &device);
        assert!(matches!(
            adapter.forward(bad),
            Err(ModelError::TensorShape { .. })
        ));
        assert!(TextAdapterConfig::new(16, 0, 4).init(&device).is_err());
        let minilm = TextAdapterConfig::for_minilm(32).init(&device).unwrap();
        assert_eq!((minilm.input_dim(), minilm.output_dim()), (384, 32));
    }

    #[test]
    fn adapter_is_trainable() {
        let device = crate::backend::training_device(&crate::backend::default_device().unwrap());
        let adapter = TextAdapterConfig::new(16, 4, 8).init(&device).unwrap();
        let enc = HashTextEncoder::new(16, 0).unwrap();
        let x = enc.embed_tensor(&["one person waves"], &device).unwrap();
        let loss = adapter.forward(x).unwrap().square().sum();
        let grads = GradientsParams::from_grads(loss.backward(), &adapter);
        // Every parameter (LayerNorm gamma, beta; both Linears' weight, bias) gets a gradient.
        assert_eq!(grads.len(), 6);
    }
}
