//! The VQ-VAE training loss (paper eq. 11-12):
//! `L = l_recon * recon + beta * commit + l_vel * vel + l_fc * fc + l_bl * bl`.
//!
//! Our reading of eq. 12 (written down in model/README.md):
//! - `recon`: smooth-L1 (Huber, delta 1) between normalised input and reconstruction over all
//!   12 numbers of every joint, as T2M-GPT/InterMask's reconstruction loss;
//! - `vel`: L1 between frame-to-frame position differences of ground truth and reconstruction,
//!   on denormalised joint positions (m), averaged over batch, frames, joints and axes;
//! - `fc`: L1 of the reconstruction's position differences at the four foot joints (ankles,
//!   feet) on frames where the ground truth is in contact (InterGen's rule: squared
//!   displacement < 0.001 m^2 and height below 0.12 m ankle / 0.05 m foot), averaged over all
//!   foot-joint entries;
//! - `bl`: L1 between ground-truth and reconstructed lengths of the 21 SMPL-22 bones, averaged.
//!
//! Two terms not in the paper, off unless their weight is set: `position` (mean L1 of the joint
//! positions, m; [`VqVaeConfig::lambda_pos`]) and `acceleration` (L1 between second frame
//! differences of the joint positions, m/frame^2; [`VqVaeConfig::lambda_acc`], issue 18), and
//! `hand` (mean L1 of the two wrists' positions, m; [`VqVaeConfig::lambda_hand`]).
//!
//! The geometric terms use only the position columns, after undoing the z-score with the
//! per-joint statistics in [`JointNorm`].

use burn::tensor::{Device, Int, Tensor, TensorData};
use symoflow_motion::features::{
    CONTACT_HEIGHT_M, CONTACT_VELOCITY_SQ, Feature262, JOINT_FEATURE_DIM, to_joint_layout,
};
use symoflow_motion::skeleton::{LEFT_FOOT_JOINTS, NUM_JOINTS, PARENTS, RIGHT_FOOT_JOINTS};
use symoflow_motion::stats::NormStats;

use crate::config::VqVaeConfig;
use crate::error::ModelError;

/// The left and right wrist of SMPL-22 ([`VqVaeConfig::lambda_hand`]'s joints).
const WRISTS: [usize; 2] = [20, 21];

/// Per-joint z-score statistics in the 12-per-joint layout.
#[derive(Debug, Clone, PartialEq)]
pub struct JointNorm {
    pub mean: [[f32; JOINT_FEATURE_DIM]; NUM_JOINTS],
    pub std: [[f32; JOINT_FEATURE_DIM]; NUM_JOINTS],
}

impl JointNorm {
    /// No normalisation (the data are raw features).
    pub fn identity() -> Self {
        Self {
            mean: [[0.0; JOINT_FEATURE_DIM]; NUM_JOINTS],
            std: [[1.0; JOINT_FEATURE_DIM]; NUM_JOINTS],
        }
    }

    /// The 262-d statistics mapped onto the joint layout (contacts dropped).
    pub fn from_stats(stats: &NormStats) -> Result<Self, ModelError> {
        let to_frame = |v: &[f32], what| -> Result<Feature262, ModelError> {
            v.try_into().map_err(|_| ModelError::ShapeMismatch {
                what,
                expected: symoflow_motion::features::FEATURE_DIM,
                got: v.len(),
            })
        };
        let mean = to_frame(&stats.mean, "normalisation mean")?;
        let std = to_frame(&stats.std, "normalisation std")?;
        let mean = to_joint_layout(&[mean])[0];
        let mut std = to_joint_layout(&[std])[0];
        // The root's rotation row is zero in the layout; keep its scale neutral.
        std[0][6..12].fill(1.0);
        Ok(Self { mean, std })
    }

    /// Position mean and std as `(1, 3, J, 1)` tensors.
    fn position_tensors(&self, device: &Device) -> (Tensor<4>, Tensor<4>) {
        let pick = |table: &[[f32; JOINT_FEATURE_DIM]; NUM_JOINTS]| {
            let mut v = Vec::with_capacity(3 * NUM_JOINTS);
            for axis in 0..3 {
                for row in table {
                    v.push(row[axis]);
                }
            }
            Tensor::<4>::from_data(TensorData::new(v, [1, 3, NUM_JOINTS, 1]), device)
        };
        (pick(&self.mean), pick(&self.std))
    }
}

/// The loss and its parts (each a scalar `(1)` tensor, unweighted except `total`).
#[derive(Debug, Clone)]
pub struct VqLoss {
    pub total: Tensor<1>,
    pub recon: Tensor<1>,
    pub commitment: Tensor<1>,
    pub velocity: Tensor<1>,
    pub foot_contact: Tensor<1>,
    pub bone_length: Tensor<1>,
    /// Mean L1 of the joint positions in metres ([`VqVaeConfig::lambda_pos`]).
    pub position: Tensor<1>,
    /// Mean L1 of the joint accelerations, m/frame^2 ([`VqVaeConfig::lambda_acc`]; zero, not
    /// computed, when its weight is 0).
    pub acceleration: Tensor<1>,
    /// Mean L1 of the wrists' positions in metres ([`VqVaeConfig::lambda_hand`]; zero, not
    /// computed, when its weight is 0).
    pub hand: Tensor<1>,
}

/// Plain numbers of a [`VqLoss`], for logs and curves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VqLossValues {
    pub total: f32,
    pub recon: f32,
    pub commitment: f32,
    pub velocity: f32,
    pub foot_contact: f32,
    pub bone_length: f32,
    pub position: f32,
    pub acceleration: f32,
    pub hand: f32,
}

impl VqLoss {
    pub fn values(&self) -> VqLossValues {
        let v = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        VqLossValues {
            total: v(&self.total),
            recon: v(&self.recon),
            commitment: v(&self.commitment),
            velocity: v(&self.velocity),
            foot_contact: v(&self.foot_contact),
            bone_length: v(&self.bone_length),
            position: v(&self.position),
            acceleration: v(&self.acceleration),
            hand: v(&self.hand),
        }
    }
}

/// Smooth L1 (delta 1) averaged over all elements.
pub fn smooth_l1<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> Tensor<1> {
    let d = (a - b).abs();
    let small = d.clone().clamp_max(1.0);
    (small.clone().square().mul_scalar(0.5) + (d - small)).mean()
}

/// The geometric terms of eq. 12 between ground-truth and predicted motion, both `(B, 12, 22,
/// T)` normalised. Returns `(velocity, foot_contact, bone_length)`.
pub fn geometric_losses(
    truth: Tensor<4>,
    pred: Tensor<4>,
    norm: &JointNorm,
) -> (Tensor<1>, Tensor<1>, Tensor<1>) {
    let device = truth.device();
    let (mean, std) = norm.position_tensors(&device);
    let positions = |x: Tensor<4>| x.narrow(1, 0, 3) * std.clone() + mean.clone();
    let p_true = positions(truth);
    let p_pred = positions(pred);
    let [_, _, _, t] = p_true.dims();

    let diff = |p: Tensor<4>| p.clone().narrow(3, 1, t - 1) - p.narrow(3, 0, t - 1);
    let (d_true, d_pred) = (diff(p_true.clone()), diff(p_pred.clone()));
    let velocity = (d_true.clone() - d_pred.clone()).abs().mean();

    let feet = [
        LEFT_FOOT_JOINTS[0],
        LEFT_FOOT_JOINTS[1],
        RIGHT_FOOT_JOINTS[0],
        RIGHT_FOOT_JOINTS[1],
    ];
    let heights = [
        CONTACT_HEIGHT_M[0],
        CONTACT_HEIGHT_M[1],
        CONTACT_HEIGHT_M[0],
        CONTACT_HEIGHT_M[1],
    ];
    let feet_idx = Tensor::<1, Int>::from_data(
        TensorData::new(feet.iter().map(|&j| j as i64).collect::<Vec<_>>(), [4]),
        &device,
    );
    let d_true_feet = d_true.select(2, feet_idx.clone()); // (B, 3, 4, T-1)
    let moving_slowly = d_true_feet
        .square()
        .sum_dim(1)
        .lower_elem(CONTACT_VELOCITY_SQ)
        .float();
    let height = p_true
        .clone()
        .narrow(1, 1, 1)
        .narrow(3, 0, t - 1)
        .select(2, feet_idx.clone());
    let limit = Tensor::<4>::from_data(TensorData::new(heights.to_vec(), [1, 1, 4, 1]), &device);
    let low = (height - limit).lower_elem(0.0).float();
    let contact = moving_slowly * low; // (B, 1, 4, T-1)
    let foot_contact = (d_pred.select(2, feet_idx) * contact).abs().mean();

    let (children, parents): (Vec<i64>, Vec<i64>) = PARENTS
        .iter()
        .enumerate()
        .filter_map(|(j, p)| p.map(|p| (j as i64, p as i64)))
        .unzip();
    let bones = children.len();
    let child_idx = Tensor::<1, Int>::from_data(TensorData::new(children, [bones]), &device);
    let parent_idx = Tensor::<1, Int>::from_data(TensorData::new(parents, [bones]), &device);
    let lengths = |p: Tensor<4>| {
        let v = p.clone().select(2, child_idx.clone()) - p.select(2, parent_idx.clone());
        // The epsilon keeps the gradient of the square root finite for a zero-length bone.
        v.square().sum_dim(1).add_scalar(1e-8).sqrt()
    };
    let bone_length = (lengths(p_true) - lengths(p_pred)).abs().mean();
    (velocity, foot_contact, bone_length)
}

/// Mean L1 between the second frame differences (accelerations, m/frame^2) of the ground-truth
/// and predicted joint positions, both `(B, 12, 22, T)` normalised; zero for fewer than 3
/// frames.
pub fn acceleration_loss(truth: Tensor<4>, pred: Tensor<4>, norm: &JointNorm) -> Tensor<1> {
    let device = truth.device();
    let [_, _, _, t] = truth.dims();
    if t < 3 {
        return Tensor::<1>::zeros([1], &device);
    }
    let (mean, std) = norm.position_tensors(&device);
    let positions = |x: Tensor<4>| x.narrow(1, 0, 3) * std.clone() + mean.clone();
    let accel = |p: Tensor<4>| {
        p.clone().narrow(3, 2, t - 2) - p.clone().narrow(3, 1, t - 2).mul_scalar(2.0)
            + p.narrow(3, 0, t - 2)
    };
    (accel(positions(truth)) - accel(positions(pred)))
        .abs()
        .mean()
}

/// The weighted VQ-VAE loss.
pub fn vq_loss(
    config: &VqVaeConfig,
    truth: Tensor<4>,
    reconstruction: Tensor<4>,
    commitment: Tensor<1>,
    norm: &JointNorm,
) -> VqLoss {
    let recon = smooth_l1(truth.clone(), reconstruction.clone());
    let device = truth.device();
    let position = if config.joints == NUM_JOINTS {
        let (mean, std) = norm.position_tensors(&device);
        let metres = |x: Tensor<4>| x.narrow(1, 0, 3) * std.clone() + mean.clone();
        (metres(truth.clone()) - metres(reconstruction.clone()))
            .abs()
            .mean()
    } else {
        Tensor::<1>::zeros([1], &device)
    };
    let acceleration = if config.joints == NUM_JOINTS && config.lambda_acc() > 0.0 {
        acceleration_loss(truth.clone(), reconstruction.clone(), norm)
    } else {
        Tensor::<1>::zeros([1], &device)
    };
    let hand = if config.joints == NUM_JOINTS && config.lambda_hand() > 0.0 {
        let (mean, std) = norm.position_tensors(&device);
        let metres = |x: Tensor<4>| x.narrow(1, 0, 3) * std.clone() + mean.clone();
        let wrists = Tensor::<1, Int>::from_data(
            TensorData::new(WRISTS.iter().map(|&j| j as i64).collect::<Vec<_>>(), [2]),
            &device,
        );
        (metres(truth.clone()).select(2, wrists.clone())
            - metres(reconstruction.clone()).select(2, wrists))
        .abs()
        .mean()
    } else {
        Tensor::<1>::zeros([1], &device)
    };
    let (velocity, foot_contact, bone_length) = if config.joints == NUM_JOINTS {
        geometric_losses(truth, reconstruction, norm)
    } else {
        let zero = || Tensor::<1>::zeros([1], &device);
        (zero(), zero(), zero())
    };
    let total = recon.clone().mul_scalar(config.lambda_recon)
        + commitment.clone().mul_scalar(config.commitment_beta)
        + velocity.clone().mul_scalar(config.lambda_vel)
        + foot_contact.clone().mul_scalar(config.lambda_fc)
        + bone_length.clone().mul_scalar(config.lambda_bl)
        + position.clone().mul_scalar(config.lambda_pos())
        + acceleration.clone().mul_scalar(config.lambda_acc())
        + hand.clone().mul_scalar(config.lambda_hand());
    VqLoss {
        total,
        recon,
        commitment,
        velocity,
        foot_contact,
        bone_length,
        position,
        acceleration,
        hand,
    }
}
