//! Flow-model training: batches from the interaction-symmetric path, the cross-entropy of
//! eq. 5 and the motion-consistency loss of eq. 6-7, and one optimiser step.

use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};
use symoflow_motion::rng::Rng;

use crate::config::FlowConfig;
use crate::error::ModelError;
use crate::flow::{PolynomialScheduler, SymmetricPathOptions, symmetric_example};
use crate::net::{InterM, InterMInput, TokenGrid};
use crate::vqvae::{JointNorm, VqVae, geometric_losses};

/// One clip for flow training: both persons' tokens (`n x j`, time-major) and the text.
#[derive(Debug, Clone, PartialEq)]
pub struct TokenPair {
    pub first: Vec<u32>,
    pub second: Vec<u32>,
    /// Sentence embedding, `text_dim` numbers.
    pub text: Vec<f32>,
}

/// A training batch on one device.
#[derive(Debug, Clone)]
pub struct FlowBatch {
    pub input: InterMInput,
    /// `(B, n, j)` the generated person's true tokens.
    pub target: Tensor<3, Int>,
    /// For each example, whether the generated person is the clip's first person (to pick
    /// the matching ground-truth motion for the consistency loss).
    pub generated_is_first: Vec<bool>,
}

/// Draw a batch: per clip one interaction-symmetric example, and text dropped with
/// `flow.text_drop_prob`.
pub fn make_flow_batch(
    clips: &[TokenPair],
    grid: TokenGrid,
    vocab: usize,
    flow: &FlowConfig,
    rng: &mut Rng,
    device: &Device,
) -> Result<FlowBatch, ModelError> {
    if clips.len() != grid.batch {
        return Err(ModelError::ShapeMismatch {
            what: "clips in a flow batch",
            expected: grid.batch,
            got: clips.len(),
        });
    }
    let per = grid.steps * grid.latent_joints;
    let text_dim = clips.first().map_or(0, |c| c.text.len());
    let scheduler = PolynomialScheduler::new(flow.scheduler_exponent)?;
    let options = SymmetricPathOptions {
        cond_noise_prob: flow.cond_noise_prob,
        roles_by_person: !flow.symmetric,
        ..SymmetricPathOptions::default()
    };
    let (mut x_t, mut z_cond, mut target) = (Vec::new(), Vec::new(), Vec::new());
    let (mut text, mut keep, mut times, mut firsts) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for clip in clips {
        if clip.first.len() != per || clip.text.len() != text_dim {
            return Err(ModelError::ShapeMismatch {
                what: "clip tokens (n x j) or text length",
                expected: per,
                got: clip.first.len(),
            });
        }
        let ex = symmetric_example(&clip.first, &clip.second, &scheduler, vocab, options, rng)?;
        x_t.extend(ex.z_t.iter().map(|&v| i64::from(v)));
        z_cond.extend(ex.z_cond.iter().map(|&v| i64::from(v)));
        target.extend(ex.target.iter().map(|&v| i64::from(v)));
        text.extend_from_slice(&clip.text);
        keep.push(if rng.bool(flow.text_drop_prob) {
            0.0f32
        } else {
            1.0
        });
        times.push(ex.t);
        firsts.push(ex.generated_is_first);
    }
    let b = grid.batch;
    let shape = [b, grid.steps, grid.latent_joints];
    let ints = |v: Vec<i64>| Tensor::<3, Int>::from_data(TensorData::new(v, shape), device);
    Ok(FlowBatch {
        input: InterMInput {
            x_t: ints(x_t),
            z_cond: ints(z_cond),
            text: Tensor::from_data(TensorData::new(text, [b, text_dim]), device),
            text_keep: Tensor::from_data(TensorData::new(keep, [b, 1]), device),
            t: Tensor::from_data(TensorData::new(times, [b]), device),
        },
        target: ints(target),
        generated_is_first: firsts,
    })
}

/// Ground truth for the motion-consistency loss: the frozen VQ-VAE decoder and the generated
/// person's normalised motion `(B, 12, 22, 4n)`.
#[derive(Debug, Clone)]
pub struct ConsistencyTarget<'a> {
    pub vq: &'a VqVae,
    pub motion: Tensor<4>,
    pub norm: &'a JointNorm,
}

/// Loss values of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowLossValues {
    pub total: f32,
    pub cross_entropy: f32,
    pub velocity: f32,
    pub foot_contact: f32,
    pub bone_length: f32,
}

/// `CE + lambda_vel vel + lambda_fc fc + lambda_bl bl` (eq. 8); the geometric terms only with a
/// consistency target.
pub fn flow_loss(
    net: &InterM,
    batch: FlowBatch,
    flow: &FlowConfig,
    consistency: Option<ConsistencyTarget<'_>>,
) -> Result<(Tensor<1>, FlowLossValues), ModelError> {
    let logits = net.forward(batch.input)?.logits; // (B, n, j, K)
    let [b, n, j, k] = logits.dims();
    let flat = logits.clone().reshape([b * n * j, k]);
    let targets = batch.target.reshape([b * n * j, 1]);
    let ce = log_softmax(flat, 1).gather(1, targets).mean().neg();
    let mut total = ce.clone();
    let mut values = FlowLossValues {
        total: 0.0,
        cross_entropy: ce.clone().into_scalar::<f32>(),
        velocity: 0.0,
        foot_contact: 0.0,
        bone_length: 0.0,
    };
    if let Some(c) = consistency {
        let probs = softmax(logits, 3);
        let motion = c.vq.decode_probabilities(probs);
        if motion.dims() != c.motion.dims() {
            return Err(ModelError::TensorShape {
                what: "consistency ground truth",
                expected: format!("{:?}", motion.dims()),
                got: format!("{:?}", c.motion.dims()),
            });
        }
        let (vel, fc, bl) = geometric_losses(c.motion, motion, c.norm);
        values.velocity = vel.clone().into_scalar::<f32>();
        values.foot_contact = fc.clone().into_scalar::<f32>();
        values.bone_length = bl.clone().into_scalar::<f32>();
        total = total
            + vel.mul_scalar(flow.lambda_vel)
            + fc.mul_scalar(flow.lambda_fc)
            + bl.mul_scalar(flow.lambda_bl);
    }
    values.total = total.clone().into_scalar::<f32>();
    if !values.total.is_finite() {
        return Err(ModelError::NonFiniteInput {
            what: "flow training loss",
        });
    }
    Ok((total, values))
}

/// One optimiser step of the transformer (the VQ-VAE, if given, stays frozen).
pub fn flow_train_step(
    net: InterM,
    optim: &mut ModuleOptimizer,
    batch: FlowBatch,
    flow: &FlowConfig,
    consistency: Option<ConsistencyTarget<'_>>,
    lr: f64,
) -> Result<(InterM, FlowLossValues), ModelError> {
    let (loss, values) = flow_loss(&net, batch, flow, consistency)?;
    let grads = GradientsParams::from_grads(loss.backward(), &net);
    Ok((optim.step(lr, net, grads), values))
}
