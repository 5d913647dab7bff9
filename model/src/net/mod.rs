//! The Inter-M transformer (paper section 3.2.3 and appendix C; InterMask's block design) that
//! predicts per-token logits of `z1` for the generated person.
//!
//! Sequence per example: `[condition person (n x j) | SEP | generated person (n x j)]`, the
//! condition person being `z_cond` (the other agent's tokens or noise) and the generated
//! person being `z_t`. Each token: code embedding (`|C| + 2` entries: the codes, SEP, one
//! reserved) -> Linear to the width, plus a fixed 2D sinusoidal encoding of its (time step,
//! spatial index) and a learned role embedding (condition / generated).
//!
//! Block (all sub-layers pre-norm with AdaLN, `x * (1 + scale) + shift`, and a gate on the
//! residual, all regressed by `SiLU -> Linear` from text + time and zero-initialised):
//! 1. global self-attention over all tokens, then an FFN;
//! 2. per person (shared weights), spatial attention over the `j` tokens of each time step
//!    plus temporal attention over the `n` steps of each spatial row, from the same input;
//! 3. cross-attention for the generated person: queries from it, keys/values from the
//!    condition person;
//! 4. an FFN.
//!
//! Head on the generated person's tokens: Linear -> GELU -> LN -> AdaLN -> Linear to `|C|`.
//! LayerNorms have no affine parameters (eps 1e-6).

use burn::module::{Module, Param};
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{
    Dropout, DropoutConfig, Embedding, EmbeddingConfig, Initializer, Linear, LinearConfig,
};
use burn::tensor::activation::{gelu, silu};
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::config::TransformerConfig;
use crate::error::ModelError;

pub mod denoiser;
pub mod train;
pub use denoiser::{
    InterMDenoiser, TokenGrid, TokenNet, generate_interaction, generate_reaction, infill,
};
pub use train::{
    ConsistencyTarget, FlowBatch, FlowLossValues, TokenPair, flow_loss, flow_train_step,
    make_flow_batch,
};

/// LayerNorm epsilon (InterMask: 1e-6).
pub const LN_EPS: f64 = 1e-6;
/// Sub-layers modulated by AdaLN in one block.
pub(crate) const BLOCK_MODULATIONS: usize = 5;

/// LayerNorm over the last dimension without affine parameters.
pub fn layer_norm<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    let mean = x.clone().mean_dim(D - 1);
    let centred = x - mean;
    let var = centred.clone().square().mean_dim(D - 1);
    centred / var.add_scalar(LN_EPS).sqrt()
}

/// `x * (1 + scale) + shift` with `(B, W)` modulations on `(B, L, W)` tokens.
fn modulate(x: Tensor<3>, shift: Tensor<2>, scale: Tensor<2>) -> Tensor<3> {
    let [b, w] = shift.dims();
    x * scale.reshape([b, 1, w]).add_scalar(1.0) + shift.reshape([b, 1, w])
}

fn zero_linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    LinearConfig::new(d_in, d_out)
        .with_initializer(Initializer::Zeros)
        .init(device)
}

fn attention(config: &TransformerConfig, device: &Device) -> MultiHeadAttention {
    MultiHeadAttentionConfig::new(config.width, config.heads)
        .with_dropout(config.dropout)
        .init(device)
}

/// `Linear -> GELU -> Dropout -> Linear -> Dropout`.
#[derive(Module, Debug)]
pub struct FeedForward {
    pub(crate) up: Linear,
    pub(crate) down: Linear,
    pub(crate) dropout: Dropout,
}

impl FeedForward {
    fn new(config: &TransformerConfig, device: &Device) -> Self {
        Self {
            up: LinearConfig::new(config.width, config.ffn).init(device),
            down: LinearConfig::new(config.ffn, config.width).init(device),
            dropout: DropoutConfig::new(config.dropout).init(),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.dropout.forward(gelu(self.up.forward(x)));
        self.dropout.forward(self.down.forward(h))
    }
}

/// One Inter-M block.
#[derive(Module, Debug)]
pub struct InterMBlock {
    /// `SiLU(c) -> (shift, scale, gate) x 5`, zero-initialised.
    pub(crate) modulation: Linear,
    pub(crate) global_attn: MultiHeadAttention,
    pub(crate) ffn_global: FeedForward,
    pub(crate) spatial_attn: MultiHeadAttention,
    pub(crate) temporal_attn: MultiHeadAttention,
    pub(crate) cross_attn: MultiHeadAttention,
    pub(crate) ffn_out: FeedForward,
    pub(crate) width: usize,
}

impl InterMBlock {
    fn new(config: &TransformerConfig, device: &Device) -> Self {
        Self {
            modulation: zero_linear(config.width, 3 * BLOCK_MODULATIONS * config.width, device),
            global_attn: attention(config, device),
            ffn_global: FeedForward::new(config, device),
            spatial_attn: attention(config, device),
            temporal_attn: attention(config, device),
            cross_attn: attention(config, device),
            ffn_out: FeedForward::new(config, device),
            width: config.width,
        }
    }

    /// `h`: `(B, 2 n j + 1, W)`; `c`: `(B, W)` text + time; `(n, j)` the grid per person.
    pub fn forward(&self, h: Tensor<3>, c: Tensor<2>, n: usize, j: usize) -> Tensor<3> {
        let [b, len, w] = h.dims();
        let per = n * j;
        debug_assert_eq!(len, 2 * per + 1);
        let mods = self
            .modulation
            .forward(silu(c))
            .reshape([b, 3 * BLOCK_MODULATIONS, w]);
        let m = |k: usize| mods.clone().narrow(1, k, 1).reshape([b, w]);
        let sub = |s: usize| (m(3 * s), m(3 * s + 1), m(3 * s + 2));
        let gated = |g: Tensor<2>, x: Tensor<3>| x * g.reshape([b, 1, w]);

        // 1. Global self-attention + FFN over all tokens.
        let (sh, sc, g) = sub(0);
        let x = modulate(layer_norm(h.clone()), sh, sc);
        let h = h + gated(g, self.global_attn.forward(MhaInput::self_attn(x)).context);
        let (sh, sc, g) = sub(1);
        let x = modulate(layer_norm(h.clone()), sh, sc);
        let h = h + gated(g, self.ffn_global.forward(x));

        // 2. Intra-person spatial + temporal attention, both persons batched (shared weights).
        let cond = h.clone().narrow(1, 0, per);
        let sep = h.clone().narrow(1, per, 1);
        let generated = h.narrow(1, per + 1, per);
        let persons = Tensor::cat(vec![cond, generated], 0); // (2B, n j, W)
        let (sh, sc, g) = sub(2);
        let x = modulate(
            layer_norm(persons.clone()),
            Tensor::cat(vec![sh.clone(), sh], 0),
            Tensor::cat(vec![sc.clone(), sc], 0),
        );
        let spatial_in = x.clone().reshape([2 * b * n, j, w]);
        let spatial = self
            .spatial_attn
            .forward(MhaInput::self_attn(spatial_in))
            .context
            .reshape([2 * b, per, w]);
        let temporal_in = x
            .reshape([2 * b, n, j, w])
            .swap_dims(1, 2)
            .reshape([2 * b * j, n, w]);
        let temporal = self
            .temporal_attn
            .forward(MhaInput::self_attn(temporal_in))
            .context
            .reshape([2 * b, j, n, w])
            .swap_dims(1, 2)
            .reshape([2 * b, per, w]);
        let g2 = Tensor::cat(vec![g.clone(), g], 0).reshape([2 * b, 1, w]);
        let persons = persons + (spatial + temporal) * g2;
        let cond = persons.clone().narrow(0, 0, b);
        let generated = persons.narrow(0, b, b);

        // 3. Cross-attention: the generated person queries the condition person.
        let (sh, sc, g) = sub(3);
        let q = modulate(layer_norm(generated.clone()), sh, sc);
        let kv = layer_norm(cond.clone());
        let cross = self
            .cross_attn
            .forward(MhaInput::new(q, kv.clone(), kv))
            .context;
        let generated = generated + gated(g, cross);

        // 4. FFN over all tokens.
        let h = Tensor::cat(vec![cond, sep, generated], 1);
        let (sh, sc, g) = sub(4);
        let x = modulate(layer_norm(h.clone()), sh, sc);
        h + gated(g, self.ffn_out.forward(x))
    }

    pub fn width(&self) -> usize {
        self.width
    }
}

/// The Inter-M network.
#[derive(Module, Debug)]
pub struct InterM {
    pub(crate) code_embedding: Embedding,
    pub(crate) code_proj: Linear,
    /// Learned embedding of the two roles (0: condition person, 1: generated person).
    pub(crate) role_embedding: Param<Tensor<2>>,
    pub(crate) text_proj: Linear,
    /// The text embedding used when text is dropped (CFG's unconditional branch).
    pub(crate) null_text: Param<Tensor<1>>,
    pub(crate) time_in: Linear,
    pub(crate) time_out: Linear,
    pub(crate) blocks: Vec<InterMBlock>,
    pub(crate) head_in: Linear,
    pub(crate) head_modulation: Linear,
    pub(crate) head_out: Linear,
    pub(crate) codebook_size: usize,
    pub(crate) latent_joints: usize,
    pub(crate) width: usize,
    pub(crate) text_dim: usize,
    pub(crate) max_latent_steps: usize,
}

/// One forward's input. All persons' grids are `(B, n, j)` code ids.
#[derive(Debug, Clone)]
pub struct InterMInput {
    /// The generated person's current tokens `z_t`.
    pub x_t: Tensor<3, Int>,
    /// The auxiliary condition `z_cond` (the other agent's tokens, or noise).
    pub z_cond: Tensor<3, Int>,
    /// Sentence embeddings `(B, text_dim)`.
    pub text: Tensor<2>,
    /// `(B, 1)`: 1 keeps the text, 0 replaces it with the learned null text (dropout, CFG).
    pub text_keep: Tensor<2>,
    /// DFM time per example `(B)`, in [0, 1].
    pub t: Tensor<1>,
}

/// One forward's output.
#[derive(Debug, Clone)]
pub struct InterMOutput {
    /// Logits of `z1` for the generated person, `(B, n, j, |C|)`.
    pub logits: Tensor<4>,
}

/// Conditional and unconditional logits from one batched forward.
#[derive(Debug, Clone)]
pub struct GuidedLogits {
    pub cond: Tensor<4>,
    pub uncond: Tensor<4>,
}

/// Sinusoidal features of positions `(P)` into `(P, dim)` (sin on even, cos on odd channels).
fn sinusoid(positions: &[f32], dim: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; positions.len() * dim];
    for (p, &pos) in positions.iter().enumerate() {
        for i in 0..dim / 2 {
            let freq = (-(10_000f32.ln()) * (2 * i) as f32 / dim as f32).exp();
            out[p * dim + 2 * i] = (pos * freq).sin();
            out[p * dim + 2 * i + 1] = (pos * freq).cos();
        }
    }
    out
}

/// 2D encoding of the `(n, j)` grid, `(n j, W)` time-major: the first half of the channels
/// encodes the time step, the second half the spatial index.
pub(crate) fn grid_encoding(n: usize, j: usize, width: usize) -> Vec<f32> {
    let half = width / 2;
    let time = sinusoid(&(0..n).map(|v| v as f32).collect::<Vec<_>>(), half);
    let space = sinusoid(&(0..j).map(|v| v as f32).collect::<Vec<_>>(), width - half);
    let mut out = Vec::with_capacity(n * j * width);
    for s in 0..n {
        for p in 0..j {
            out.extend_from_slice(&time[s * half..(s + 1) * half]);
            out.extend_from_slice(&space[p * (width - half)..(p + 1) * (width - half)]);
        }
    }
    out
}

impl TransformerConfig {
    /// Multiply-add FLOPs (2 per multiply-accumulate) of one [`InterM::forward`] over `batch`
    /// examples of `steps x latent_joints` tokens a person: every linear layer and both
    /// attention products; normalisation, activations and softmax are left out (they are a few
    /// percent). This is the figure `symoflow bench model` divides by the measured time.
    pub fn forward_flops(
        &self,
        codebook_size: usize,
        latent_joints: usize,
        steps: usize,
        batch: usize,
    ) -> f64 {
        let (w, f) = (self.width as f64, self.ffn as f64);
        let (n, j) = (steps as f64, latent_joints as f64);
        let per = n * j;
        let len = 2.0 * per + 1.0;
        // q, k, v, out projections of `tokens` queries over `keys` keys; QK^T and AV products.
        let attn = |tokens: f64, keys: f64, group: f64| {
            2.0 * w * w * (2.0 * tokens + 2.0 * keys) + 4.0 * tokens * group * w
        };
        let ffn = |tokens: f64| 4.0 * tokens * w * f;
        let block = 2.0 * w * 3.0 * BLOCK_MODULATIONS as f64 * w
            + attn(len, len, len)
            + ffn(len)
            + attn(2.0 * per, 2.0 * per, j)
            + attn(2.0 * per, 2.0 * per, n)
            + attn(per, per, per)
            + ffn(len);
        let embed = 2.0 * len * self.code_embed_dim as f64 * w;
        let cond = 2.0 * self.text_dim as f64 * w + 4.0 * w * w;
        let head = 2.0 * per * w * w + 2.0 * w * 2.0 * w + 2.0 * per * w * codebook_size as f64;
        batch as f64 * (self.blocks as f64 * block + embed + cond + head)
    }

    /// Build the network for a codebook of `codebook_size` codes and `latent_joints` spatial
    /// tokens per time step.
    pub fn init(
        &self,
        codebook_size: usize,
        latent_joints: usize,
        device: &Device,
    ) -> Result<InterM, ModelError> {
        self.validate()?;
        if codebook_size < 2 || latent_joints == 0 {
            return Err(ModelError::InvalidConfig {
                field: "transformer codebook/latent joints",
                reason: format!(
                    "need >= 2 codes and >= 1 latent joint, got {codebook_size} and {latent_joints}"
                ),
            });
        }
        let w = self.width;
        Ok(InterM {
            code_embedding: EmbeddingConfig::new(codebook_size + 2, self.code_embed_dim)
                .init(device),
            code_proj: LinearConfig::new(self.code_embed_dim, w).init(device),
            role_embedding: Param::from_tensor(Tensor::random(
                [2, w],
                burn::tensor::Distribution::Normal(0.0, 0.02),
                device,
            )),
            text_proj: LinearConfig::new(self.text_dim, w).init(device),
            null_text: Param::from_tensor(Tensor::zeros([self.text_dim], device)),
            time_in: LinearConfig::new(w, w).init(device),
            time_out: LinearConfig::new(w, w).init(device),
            blocks: (0..self.blocks)
                .map(|_| InterMBlock::new(self, device))
                .collect(),
            head_in: LinearConfig::new(w, w).init(device),
            head_modulation: zero_linear(w, 2 * w, device),
            head_out: LinearConfig::new(w, codebook_size).init(device),
            codebook_size,
            latent_joints,
            width: w,
            text_dim: self.text_dim,
            max_latent_steps: self.max_latent_steps,
        })
    }
}

impl InterM {
    pub fn codebook_size(&self) -> usize {
        self.codebook_size
    }

    /// The SEP token id (`|C|`).
    pub fn sep_token(&self) -> usize {
        self.codebook_size
    }

    fn check(&self, input: &InterMInput) -> Result<(usize, usize, usize), ModelError> {
        let [b, n, j] = input.x_t.dims();
        let shape_err = |what, expected: String, got: String| ModelError::TensorShape {
            what,
            expected,
            got,
        };
        if b == 0 || n == 0 || n > self.max_latent_steps || j != self.latent_joints {
            return Err(shape_err(
                "Inter-M x_t",
                format!(
                    "(B > 0, 1..={}, {})",
                    self.max_latent_steps, self.latent_joints
                ),
                format!("{:?}", [b, n, j]),
            ));
        }
        if input.z_cond.dims() != [b, n, j] {
            return Err(shape_err(
                "Inter-M z_cond",
                format!("{:?}", [b, n, j]),
                format!("{:?}", input.z_cond.dims()),
            ));
        }
        if input.text.dims() != [b, self.text_dim] {
            return Err(shape_err(
                "Inter-M text",
                format!("{:?}", [b, self.text_dim]),
                format!("{:?}", input.text.dims()),
            ));
        }
        if input.text_keep.dims() != [b, 1] || input.t.dims() != [b] {
            return Err(shape_err(
                "Inter-M text_keep / t",
                format!("({b}, 1) and ({b})"),
                format!("{:?} and {:?}", input.text_keep.dims(), input.t.dims()),
            ));
        }
        Ok((b, n, j))
    }

    /// Text + time conditioning `(B, W)`.
    fn conditioning(&self, text: Tensor<2>, keep: Tensor<2>, t: Tensor<1>) -> Tensor<2> {
        let [b, _] = text.dims();
        let device = text.device();
        let null = self.null_text.val().reshape([1, self.text_dim]);
        let text = text * keep.clone() + null * keep.neg().add_scalar(1.0);
        // Sinusoidal time features of 1000 t, as diffusion transformers do.
        let half = self.width / 2;
        let freqs: Vec<f32> = (0..half)
            .map(|i| (-(10_000f32.ln()) * i as f32 / half as f32).exp())
            .collect();
        let freqs = Tensor::<2>::from_data(TensorData::new(freqs, [1, half]), &device);
        let arg = t.reshape([b, 1]).mul_scalar(1000.0) * freqs;
        let mut parts = vec![arg.clone().sin(), arg.cos()];
        if !self.width.is_multiple_of(2) {
            parts.push(Tensor::zeros([b, 1], &device));
        }
        let temb = Tensor::cat(parts, 1);
        let temb = self.time_out.forward(silu(self.time_in.forward(temb)));
        self.text_proj.forward(text) + temb
    }

    /// Logits of `z1` for the generated person.
    pub fn forward(&self, input: InterMInput) -> Result<InterMOutput, ModelError> {
        let (b, n, j) = self.check(&input)?;
        let device = input.x_t.device();
        let per = n * j;
        let w = self.width;
        let sep = Tensor::<2, Int>::full([b, 1], self.sep_token() as i64, &device);
        let ids = Tensor::cat(
            vec![
                input.z_cond.reshape([b, per]),
                sep,
                input.x_t.reshape([b, per]),
            ],
            1,
        );
        let tokens = self.code_proj.forward(self.code_embedding.forward(ids)); // (B, L, W)
        let grid =
            Tensor::<2>::from_data(TensorData::new(grid_encoding(n, j, w), [per, w]), &device);
        let roles = self.role_embedding.val();
        let cond_pos = grid.clone() + roles.clone().narrow(0, 0, 1);
        let gen_pos = grid + roles.narrow(0, 1, 1);
        let pos = Tensor::cat(vec![cond_pos, Tensor::zeros([1, w], &device), gen_pos], 0)
            .reshape([1, 2 * per + 1, w]);
        let mut h = tokens + pos;
        let c = self.conditioning(input.text, input.text_keep, input.t);
        for block in &self.blocks {
            h = block.forward(h, c.clone(), n, j);
        }
        let generated = h.narrow(1, per + 1, per);
        let x = layer_norm(gelu(self.head_in.forward(generated)));
        let mods = self.head_modulation.forward(silu(c)).reshape([b, 2, w]);
        let shift = mods.clone().narrow(1, 0, 1).reshape([b, w]);
        let scale = mods.narrow(1, 1, 1).reshape([b, w]);
        let logits = self.head_out.forward(modulate(x, shift, scale));
        Ok(InterMOutput {
            logits: logits.reshape([b, n, j, self.codebook_size]),
        })
    }

    /// Conditional and unconditional (text dropped) logits for CFG, batched in one forward.
    pub fn forward_guided(
        &self,
        x_t: Tensor<3, Int>,
        z_cond: Tensor<3, Int>,
        text: Tensor<2>,
        t: Tensor<1>,
    ) -> Result<GuidedLogits, ModelError> {
        let [b, _, _] = x_t.dims();
        let device = x_t.device();
        let keep = Tensor::cat(
            vec![
                Tensor::ones([b, 1], &device),
                Tensor::zeros([b, 1], &device),
            ],
            0,
        );
        let out = self.forward(InterMInput {
            x_t: Tensor::cat(vec![x_t.clone(), x_t], 0),
            z_cond: Tensor::cat(vec![z_cond.clone(), z_cond], 0),
            text: Tensor::cat(vec![text.clone(), text], 0),
            text_keep: keep,
            t: Tensor::cat(vec![t.clone(), t], 0),
        })?;
        Ok(GuidedLogits {
            cond: out.logits.clone().narrow(0, 0, b),
            uncond: out.logits.narrow(0, b, b),
        })
    }
}

/// Model kind recorded in transformer checkpoints.
pub const TRANSFORMER_CHECKPOINT_KIND: &str = "transformer";

impl InterM {
    /// Save weights with the whole model config (it fixes the codebook and latent grid too).
    pub fn save_checkpoint(
        &self,
        path: &std::path::Path,
        config: &crate::config::ModelConfig,
    ) -> Result<(), ModelError> {
        crate::checkpoint::save(
            path,
            TRANSFORMER_CHECKPOINT_KIND,
            config,
            serde_json::Value::Null,
            self.clone(),
        )
    }

    /// Save weights, config and the name of the text encoder whose embeddings it was trained
    /// on (a model must be run with the same encoder).
    pub fn save_checkpoint_with_text(
        &self,
        path: &std::path::Path,
        config: &crate::config::ModelConfig,
        text_encoder: &str,
    ) -> Result<(), ModelError> {
        crate::checkpoint::save(
            path,
            TRANSFORMER_CHECKPOINT_KIND,
            config,
            serde_json::json!({ "text_encoder": text_encoder }),
            self.clone(),
        )
    }

    /// The text encoder a transformer checkpoint was trained with, when it records one.
    pub fn checkpoint_text_encoder(path: &std::path::Path) -> Result<Option<String>, ModelError> {
        let ckpt = crate::checkpoint::Checkpoint::read(path)?;
        ckpt.expect_kind(TRANSFORMER_CHECKPOINT_KIND)?;
        Ok(ckpt
            .header
            .extra
            .get("text_encoder")
            .and_then(|v| v.as_str())
            .map(str::to_string))
    }

    /// Load a transformer checkpoint with the config it carries.
    pub fn load_checkpoint(
        path: &std::path::Path,
        device: &Device,
    ) -> Result<(InterM, crate::config::ModelConfig), ModelError> {
        let ckpt = crate::checkpoint::Checkpoint::read(path)?;
        ckpt.expect_kind(TRANSFORMER_CHECKPOINT_KIND)?;
        let config: crate::config::ModelConfig = ckpt.config()?;
        let fresh =
            config
                .transformer
                .init(config.vq.codebook_size, config.vq.latent_joints(), device)?;
        Ok((ckpt.load_into(fresh)?, config))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn paper_forward_flops_for_the_benchmark_window() {
        // 64 frames = 16 x 5 tokens a person, the CFG pair batched: counted by hand from Table 4
        // (W 384, FFN 1024, 6 blocks, 1024 codes, code embedding 512): 15.03 GFLOP, the same
        // scale as the 16.5 GFLOP of InterMask's 43 M-parameter PyTorch stack.
        let cfg = crate::config::ModelConfig::paper();
        let flops = cfg.transformer.forward_flops(1024, 5, 16, 2);
        assert!((flops / 15.032_272_896e9 - 1.0).abs() < 1e-9, "{flops}");
        let one = cfg.transformer.forward_flops(1024, 5, 16, 1);
        assert!((flops - 2.0 * one).abs() < 1.0);
    }

    #[test]
    fn zero_initialised_gates_make_a_block_the_identity() {
        let cfg = crate::config::ModelConfig::tiny().transformer;
        let dev = crate::backend::default_device().unwrap();
        let block = InterMBlock::new(&cfg, &dev);
        let h = Tensor::<3>::random(
            [2, 2 * 3 * 5 + 1, cfg.width],
            Distribution::Normal(0.0, 1.0),
            &dev,
        );
        let c = Tensor::<2>::random([2, cfg.width], Distribution::Normal(0.0, 1.0), &dev);
        let out = block.forward(h.clone(), c, 3, 5);
        let diff = (out - h).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-6, "{diff}");
    }

    #[test]
    fn grid_encoding_separates_every_position() {
        let (n, j, w) = (6, 5, 16);
        let enc = grid_encoding(n, j, w);
        assert_eq!(enc.len(), n * j * w);
        for a in 0..n * j {
            for b in a + 1..n * j {
                let d: f32 = (0..w)
                    .map(|k| (enc[a * w + k] - enc[b * w + k]).abs())
                    .sum();
                assert!(d > 1e-3, "positions {a} and {b} coincide");
            }
        }
    }

    #[test]
    fn layer_norm_has_zero_mean_unit_variance() {
        let dev = crate::backend::default_device().unwrap();
        let x = Tensor::<2>::random([3, 64], Distribution::Normal(2.0, 3.0), &dev);
        let y = layer_norm(x);
        let mean = y.clone().mean_dim(1).abs().max().into_scalar::<f32>();
        let var = y
            .square()
            .mean_dim(1)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!(mean < 1e-5);
        assert!(var.iter().all(|v| (v - 1.0).abs() < 1e-3));
    }
}
