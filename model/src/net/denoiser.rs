//! The Inter-M network as the sampler's [`LogitsModel`], and the generation modes built on
//! the sampler: interaction (A from noise, then B from A: "NFE x 2"), reaction (B given A) and
//! general infilling (any tokens clamped).
//!
//! Token sequences are flat `(B, n, j)` row-major (time-major within an example), as
//! [`crate::flow`] expects.

use burn::tensor::{Device, Int, Tensor, TensorData};
use symoflow_motion::rng::Rng;

use crate::backend::f32_values;
use crate::error::ModelError;
use crate::fast::{FastDenoiser, FastInterM};
use crate::flow::{LogitsModel, SamplerOptions, Source, StepLogits, sample, sample_source};
use crate::net::{InterM, InterMInput};

/// A network the generation modes can sample from: burn's [`InterM`] or the fast CPU path
/// [`FastInterM`] built from it.
pub trait TokenNet: std::fmt::Debug + Sync {
    fn codebook_size(&self) -> usize;
    /// The sampler's model for one generation: `z_cond` and `text` `(B, text_dim)` fixed.
    fn denoiser<'a>(
        &'a self,
        grid: TokenGrid,
        z_cond: &[u32],
        text: &Tensor<2>,
    ) -> Result<Box<dyn LogitsModel + 'a>, ModelError>;
}

impl TokenNet for InterM {
    fn codebook_size(&self) -> usize {
        InterM::codebook_size(self)
    }

    fn denoiser<'a>(
        &'a self,
        grid: TokenGrid,
        z_cond: &[u32],
        text: &Tensor<2>,
    ) -> Result<Box<dyn LogitsModel + 'a>, ModelError> {
        let device = text.device();
        Ok(Box::new(InterMDenoiser {
            model: self,
            grid,
            z_cond: tokens_tensor(z_cond, grid, &device)?,
            text: text.clone(),
            device,
        }))
    }
}

impl TokenNet for FastInterM {
    fn codebook_size(&self) -> usize {
        FastInterM::codebook_size(self)
    }

    fn denoiser<'a>(
        &'a self,
        grid: TokenGrid,
        z_cond: &[u32],
        text: &Tensor<2>,
    ) -> Result<Box<dyn LogitsModel + 'a>, ModelError> {
        if z_cond.len() != grid.len() {
            return Err(ModelError::ShapeMismatch {
                what: "token grid",
                expected: grid.len(),
                got: z_cond.len(),
            });
        }
        if text.dims() != [grid.batch, self.text_dim()] {
            return Err(ModelError::TensorShape {
                what: "text embedding",
                expected: format!("{:?}", [grid.batch, self.text_dim()]),
                got: format!("{:?}", text.dims()),
            });
        }
        let text = f32_values(text.clone(), "text embedding data")?;
        Ok(Box::new(FastDenoiser {
            model: self,
            grid,
            z_cond: z_cond.to_vec(),
            text,
        }))
    }
}

/// Batch geometry of a generation: `batch` examples of `steps x latent_joints` tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TokenGrid {
    pub batch: usize,
    pub steps: usize,
    pub latent_joints: usize,
}

impl TokenGrid {
    pub fn len(&self) -> usize {
        self.batch * self.steps * self.latent_joints
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// [`InterM`] with a fixed condition person and text, as a [`LogitsModel`].
#[derive(Debug)]
pub struct InterMDenoiser<'a> {
    pub model: &'a InterM,
    pub grid: TokenGrid,
    /// `(B, n, j)`.
    pub z_cond: Tensor<3, Int>,
    /// `(B, text_dim)`.
    pub text: Tensor<2>,
    pub device: Device,
}

pub(crate) fn tokens_tensor(
    tokens: &[u32],
    grid: TokenGrid,
    device: &Device,
) -> Result<Tensor<3, Int>, ModelError> {
    if tokens.len() != grid.len() {
        return Err(ModelError::ShapeMismatch {
            what: "token grid",
            expected: grid.len(),
            got: tokens.len(),
        });
    }
    let data: Vec<i64> = tokens.iter().map(|&t| i64::from(t)).collect();
    Ok(Tensor::from_data(
        TensorData::new(data, [grid.batch, grid.steps, grid.latent_joints]),
        device,
    ))
}

fn logits_vec(t: Tensor<4>) -> Result<Vec<f32>, ModelError> {
    f32_values(t, "logits data")
}

impl LogitsModel for InterMDenoiser<'_> {
    fn logits(&mut self, x_t: &[u32], t: f32, want_uncond: bool) -> Result<StepLogits, ModelError> {
        let x = tokens_tensor(x_t, self.grid, &self.device)?;
        let b = self.grid.batch;
        let times = Tensor::<1>::from_data(TensorData::new(vec![t; b], [b]), &self.device);
        if want_uncond {
            let g = self
                .model
                .forward_guided(x, self.z_cond.clone(), self.text.clone(), times)?;
            Ok(StepLogits {
                cond: logits_vec(g.cond)?,
                uncond: Some(logits_vec(g.uncond)?),
            })
        } else {
            let out = self.model.forward(InterMInput {
                x_t: x,
                z_cond: self.z_cond.clone(),
                text: self.text.clone(),
                text_keep: Tensor::ones([b, 1], &self.device),
                t: times,
            })?;
            Ok(StepLogits {
                cond: logits_vec(out.logits)?,
                uncond: None,
            })
        }
    }
}

/// Infilling: generate the unclamped positions of `z0` given the condition person `z_cond`.
#[allow(clippy::too_many_arguments)] // the sampler's inputs, each distinct
pub fn infill<N: TokenNet + ?Sized>(
    model: &N,
    grid: TokenGrid,
    z0: Vec<u32>,
    clamp: Option<&[bool]>,
    z_cond: &[u32],
    text: Tensor<2>,
    options: &SamplerOptions,
    rng: &mut Rng,
) -> Result<Vec<u32>, ModelError> {
    let mut denoiser = model.denoiser(grid, z_cond, &text)?;
    sample(
        denoiser.as_mut(),
        z0,
        clamp,
        model.codebook_size(),
        options,
        rng,
    )
}

/// Reaction: B's tokens given A's (`partner`): B's path starts from A's tokens and
/// `z_cond = A` (paper section 3.4).
pub fn generate_reaction<N: TokenNet + ?Sized>(
    model: &N,
    grid: TokenGrid,
    partner: &[u32],
    text: Tensor<2>,
    options: &SamplerOptions,
    rng: &mut Rng,
) -> Result<Vec<u32>, ModelError> {
    infill(
        model,
        grid,
        partner.to_vec(),
        None,
        partner,
        text,
        options,
        rng,
    )
}

/// Interaction: A from uniform noise with a noise condition, then B as A's reaction.
/// Returns `(A, B)`.
pub fn generate_interaction<N: TokenNet + ?Sized>(
    model: &N,
    grid: TokenGrid,
    text: Tensor<2>,
    options: &SamplerOptions,
    rng: &mut Rng,
) -> Result<(Vec<u32>, Vec<u32>), ModelError> {
    let vocab = model.codebook_size();
    let z0 = sample_source(Source::Uniform, grid.len(), vocab, rng)?;
    let noise_cond = sample_source(Source::Uniform, grid.len(), vocab, rng)?;
    let a = infill(
        model,
        grid,
        z0,
        None,
        &noise_cond,
        text.clone(),
        options,
        rng,
    )?;
    let b = generate_reaction(model, grid, &a, text, options, rng)?;
    Ok((a, b))
}
