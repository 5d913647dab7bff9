//! symoflow-model: the SyMoFlow text-conditioned two-person motion model (VQ-VAE motion tokens +
//! discrete flow matching + the Inter-M transformer) in burn 0.22.
//!
//! # Pieces
//! - [`config`]: [`ModelConfig`] with [`VqVaeConfig`], [`TransformerConfig`], [`FlowConfig`];
//!   presets by name, [`ModelConfig::preset`]`("tiny" | "small" | "paper")` (`paper` is exactly
//!   the paper's Tables 4-6).
//! - [`flow`]: discrete flow matching as pure functions over plain values: the polynomial
//!   scheduler `k_t = t^n`, the mixture path and the interaction-symmetric training example,
//!   and the Euler CTMC sampler with CFG on logits, temperature and clamped (infilled)
//!   positions. The network plugs in through [`flow::LogitsModel`].
//! - [`vqvae`]: the motion VQ-VAE ([`vqvae::VqVae`]): encoder, EMA codebook with dead-code
//!   reset and straight-through estimator, decoder, and the training loss of paper eq. 11-12.
//! - [`fast`]: the trained Inter-M run outside burn for CPU inference (fused layers, strided
//!   attention, AVX2 kernels; the generation modes' default, [`pipeline::Inference`]).
//! - [`checkpoint`]: one-file checkpoints that carry their kind, format version and config.
//! - [`backend`]: the device by name at run time ([`backend::device_by_name`]).
//!
//! # Units and shapes
//! Motion enters as the 12-numbers-per-joint layout of [`symoflow_motion::features`]
//! (position 3 in m, velocity 3 in m/frame, local 6D rotation 6; root rotation row zero),
//! z-score normalised with the 262-d [`symoflow_motion::stats::NormStats`]. Tensors use the
//! conv layout `(B, 12, J, T)` with `J = 22` joints and `T` frames a multiple of 4. Tokens are
//! `(B, T/4, 5)` ids in `0..|C|`, flattened time-major (`index = step * 5 + spatial`) where a
//! flat sequence is needed. Geometric losses are computed on denormalised positions (metres).
//!
//! # Backends
//! One build holds every backend its cargo features enable (`flex` by default; `ndarray`,
//! `openblas`, `cuda`, `wgpu`); the caller picks one at run time by name. Training runs on
//! `device.autodiff()`; inference on the plain device.
//!
//! # Not here yet
//! The Inter-M transformer, text encoder, training CLI and generation modes: see
//! `model/README.md`.

pub mod backend;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod error;
pub mod eval;
pub mod fast;
pub mod flow;
pub mod net;
pub mod online;
pub mod pipeline;
pub mod text;
pub mod train;
pub mod vqvae;

pub use config::{FlowConfig, ModelConfig, PRESET_NAMES, TransformerConfig, VqVaeConfig};
pub use error::ModelError;
