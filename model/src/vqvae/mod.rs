//! The motion VQ-VAE (paper section 3.2.1, appendix A): 2D-conv encoder over `(joints, time)`,
//! EMA codebook with dead-code reset and straight-through estimator, mirrored decoder, and the
//! training loss with the geometric terms of eq. 11-12.

pub mod conv;
pub mod data;
pub mod loss;
pub mod model;
pub mod quantizer;
pub mod train;

pub use data::{layouts_to_tensor, motion_to_layout, tensor_to_layouts};
pub use loss::{JointNorm, VqLoss, VqLossValues, acceleration_loss, geometric_losses, vq_loss};
pub use model::{LoadedVqVae, VQ_CHECKPOINT_KIND, VqOutput, VqVae};
pub use quantizer::{Quantized, Quantizer};
pub use train::{TOKEN_NOISE_NEIGHBOURS, TokenNoise, VqTrainStep, vq_decoder_step, vq_train_step};
