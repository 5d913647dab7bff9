//! The codebook: squared-L2 nearest neighbour, straight-through estimator, commitment loss, and
//! the EMA update with dead-code reset (as in T2M-GPT / InterMask's `QuantizeEMAReset`).
//!
//! The codebook and its EMA statistics are parameters that take no gradient: the optimiser
//! leaves them alone, and [`Quantizer::ema_update`] replaces them after each training step.
//! They are saved with the module, so training resumes exactly.

use burn::module::{Module, Param};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};
use symoflow_motion::rng::Rng;

use crate::config::VqVaeConfig;

/// Codes whose EMA usage falls below this many latents a batch are dead and get re-seeded
/// from the batch (T2M-GPT / InterMask).
pub const DEAD_CODE_COUNT: f32 = 1.0;
/// ... unless the batch is small: then a code is dead below this fraction of the mean usage
/// `N / |C|`. T2M-GPT's threshold of 1 is 1/8 of its mean usage (256 x 16 latents over 512
/// codes); at our CPU batches (16 x 8 x 5 = 640 latents over 512 codes, mean 1.25) a fixed
/// threshold of 1 calls most live codes dead and re-seeds them every step.
pub const DEAD_CODE_FRACTION: f32 = 0.125;

/// The dead-code threshold for `latents` latents a batch over `codes` codes.
pub fn dead_code_threshold(latents: usize, codes: usize) -> f32 {
    let mean_usage = latents as f32 / codes.max(1) as f32;
    DEAD_CODE_COUNT.min(DEAD_CODE_FRACTION * mean_usage)
}
/// Laplace smoothing of the EMA counts.
const COUNT_EPS: f32 = 1e-5;

#[derive(Module, Debug)]
pub struct Quantizer {
    /// `(|C|, d')`.
    codebook: Param<Tensor<2>>,
    /// EMA of the number of latents assigned to each code, `(|C|)`; all zero until the first
    /// update seeds the codebook from data.
    ema_count: Param<Tensor<1>>,
    /// EMA of the sum of latents assigned to each code, `(|C|, d')`.
    ema_sum: Param<Tensor<2>>,
    decay: f32,
    codebook_size: usize,
    code_dim: usize,
}

/// Result of quantising a latent grid.
#[derive(Debug, Clone)]
pub struct Quantized {
    /// Straight-through output `(B, d', j, n)`: forward value = the codes, gradient = identity
    /// to the encoder.
    pub quantized: Tensor<4>,
    /// Code ids `(B, n, j)`.
    pub tokens: Tensor<3, Int>,
    /// `mean((z - sg(e))^2)`, scalar `(1)`.
    pub commitment_loss: Tensor<1>,
    /// Latents flattened time-major `(B * n * j, d')`, detached: the EMA update's input.
    pub flat_latents: Tensor<2>,
    /// Code ids in the same order, `(B * n * j)`.
    pub flat_tokens: Tensor<1, Int>,
}

fn frozen<const D: usize>(t: Tensor<D>) -> Param<Tensor<D>> {
    Param::from_tensor(t).set_require_grad(false)
}

impl Quantizer {
    pub fn new(config: &VqVaeConfig, device: &Device) -> Self {
        let (k, d) = (config.codebook_size, config.code_dim);
        Self {
            codebook: frozen(Tensor::random(
                [k, d],
                Distribution::Normal(0.0, 1.0),
                device,
            )),
            ema_count: frozen(Tensor::zeros([k], device)),
            ema_sum: frozen(Tensor::zeros([k, d], device)),
            decay: config.ema_decay,
            codebook_size: k,
            code_dim: d,
        }
    }

    pub fn codebook_size(&self) -> usize {
        self.codebook_size
    }

    /// The code vectors `(|C|, d')`.
    pub fn codebook(&self) -> Tensor<2> {
        self.codebook.val()
    }

    /// Nearest code of each row of `(N, d')` by squared L2: `(N)`.
    pub fn nearest(&self, flat: Tensor<2>) -> Tensor<1, Int> {
        let codebook = self.codebook.val().detach();
        let [n, _] = flat.dims();
        let x2 = flat.clone().square().sum_dim(1); // (N, 1)
        let c2 = codebook
            .clone()
            .square()
            .sum_dim(1)
            .reshape([1, self.codebook_size]);
        let cross = flat.matmul(codebook.transpose()); // (N, K)
        let dist = x2 - cross.mul_scalar(2.0) + c2;
        dist.argmin(1).reshape([n])
    }

    /// Quantise latents `(B, d', j, n)`.
    pub fn forward(&self, latents: Tensor<4>) -> Quantized {
        let [b, d, j, n] = latents.dims();
        // (B, d', j, n) -> (B, n, j, d'): time-major token order.
        let grid = latents.permute([0, 3, 2, 1]);
        let flat = grid.clone().reshape([b * n * j, d]);
        let ids = self.nearest(flat.clone().detach());
        let codes = self.codebook.val().detach().select(0, ids.clone());
        let commitment_loss = (flat.clone() - codes.clone()).square().mean();
        let straight = flat.clone() + (codes - flat.clone()).detach();
        let quantized = straight.reshape([b, n, j, d]).permute([0, 3, 2, 1]);
        Quantized {
            quantized,
            tokens: ids.clone().reshape([b, n, j]),
            commitment_loss,
            flat_latents: flat.detach(),
            flat_tokens: ids,
        }
    }

    /// Code vectors of token ids `(B, n, j)` as a latent grid `(B, d', j, n)`.
    pub fn embed(&self, tokens: Tensor<3, Int>) -> Tensor<4> {
        let [b, n, j] = tokens.dims();
        let codes = self.codebook.val().select(0, tokens.reshape([b * n * j]));
        codes
            .reshape([b, n, j, self.code_dim])
            .permute([0, 3, 2, 1])
    }

    /// Expected code vectors under per-token probabilities `(B, n, j, |C|)`: `(B, d', j, n)`.
    /// Differentiable in the probabilities (the motion-consistency loss of paper eq. 6-7).
    pub fn embed_probabilities(&self, probs: Tensor<4>) -> Tensor<4> {
        let [b, n, j, k] = probs.dims();
        let codes = probs
            .reshape([b * n * j, k])
            .matmul(self.codebook.val().detach());
        codes
            .reshape([b, n, j, self.code_dim])
            .permute([0, 3, 2, 1])
    }

    /// One EMA step from a batch's detached latents and their codes; codes used less than
    /// [`DEAD_CODE_COUNT`] times (in EMA) are re-seeded with random latents of the batch. The
    /// first call seeds the whole codebook from the batch. Returns the updated quantizer.
    ///
    /// "Dead" is [`dead_code_threshold`]: 1 latent a batch, or 1/8 of the mean usage when the
    /// batch has fewer than 8 latents a code.
    pub fn ema_update(
        self,
        flat_latents: Tensor<2>,
        flat_tokens: Tensor<1, Int>,
        rng: &mut Rng,
    ) -> Self {
        let [n, d] = flat_latents.dims();
        let k = self.codebook_size;
        if n == 0 {
            return self;
        }
        let device = flat_latents.device();
        let flat = flat_latents.detach();
        let random_rows = {
            let picks: Vec<i64> = (0..k).map(|_| rng.below(n) as i64).collect();
            let idx = Tensor::<1, Int>::from_data(TensorData::new(picks, [k]), &device);
            flat.clone().select(0, idx)
        };
        let old_count = self.ema_count.val().detach();
        let first = old_count.clone().sum().into_scalar::<f32>() <= 0.0;
        let onehot: Tensor<2> = flat_tokens.one_hot::<2>(k).float(); // (N, K)
        let count = onehot.clone().sum_dim(0).reshape([k]);
        let sum = onehot.transpose().matmul(flat); // (K, d')
        let (ema_count, ema_sum, codebook) = if first {
            // Seed: every code starts at a batch latent with unit count.
            let ones = Tensor::ones([k], &device);
            (ones, random_rows.clone(), random_rows)
        } else {
            let mu = self.decay;
            let ema_count = old_count.mul_scalar(mu) + count.mul_scalar(1.0 - mu);
            let ema_sum = self.ema_sum.val().detach().mul_scalar(mu) + sum.mul_scalar(1.0 - mu);
            let total = ema_count.clone().sum(); // (1)
            let smoothed = (ema_count.clone().add_scalar(COUNT_EPS))
                / (total.clone().add_scalar(k as f32 * COUNT_EPS))
                * total;
            let updated = ema_sum.clone() / smoothed.reshape([k, 1]);
            let alive = ema_count
                .clone()
                .greater_equal_elem(dead_code_threshold(n, k))
                .float()
                .reshape([k, 1]);
            let dead = alive.clone().neg().add_scalar(1.0);
            let codebook = updated * alive + random_rows * dead;
            (ema_count, ema_sum, codebook)
        };
        debug_assert_eq!(codebook.dims(), [k, d]);
        Self {
            codebook: Param::initialized(self.codebook.id, codebook.detach()),
            ema_count: Param::initialized(self.ema_count.id, ema_count.detach()),
            ema_sum: Param::initialized(self.ema_sum.id, ema_sum.detach()),
            ..self
        }
    }

    /// Codes alive (EMA usage at or above [`dead_code_threshold`]) at batches of
    /// `latents_per_batch` latents.
    pub fn live_codes(&self, latents_per_batch: usize) -> usize {
        let threshold = dead_code_threshold(latents_per_batch, self.codebook_size);
        let counts = self.ema_count.val().into_data();
        counts
            .try_to_vec::<f32>()
            .map(|v| v.iter().filter(|&&c| c >= threshold).count())
            .unwrap_or(0)
    }
}
