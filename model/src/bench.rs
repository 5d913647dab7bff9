//! Speed measurements behind `symoflow bench model`: the transformer forward of one sliding
//! window with the CFG pair batched, a whole reaction generation, and the backend's own f32
//! matmul ceiling, each the median of several timed repetitions after warm-up runs. Weights are
//! random (speed does not depend on them); the figures are returned, never asserted.

use std::time::Instant;

use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};
use serde::Serialize;
use symoflow_motion::rng::Rng;

use crate::backend::{device_by_name, f32_values};
use crate::config::ModelConfig;
use crate::error::ModelError;
use crate::fast::FastInterM;
use crate::net::denoiser::{TokenGrid, TokenNet, generate_reaction, infill};
use crate::online::HOP_FRAMES;

/// What to measure.
#[derive(Debug, Clone)]
pub struct ModelBenchOptions {
    /// Frames of the two-person window (a multiple of 4): 64 in the figures.
    pub frames: usize,
    /// Timed forwards (the median is reported); two more run first as warm-up.
    pub forward_repetitions: usize,
    /// Timed reaction generations.
    pub reaction_repetitions: usize,
    /// Sampler steps of the reaction (the paper: 20).
    pub nfe: usize,
    /// Frames of the sliding window a hop is generated in (a multiple of 4, at least 12): the
    /// hop's 8 new frames are unknown, the rest executed. 32 by default: at 2 steps a hop the
    /// shorter window scores like the 64-frame one at half the forward (model/README.md).
    pub hop_frames: usize,
    /// Sampler steps of one sliding-window hop.
    pub hop_nfe: usize,
    /// Where the hop's sampler starts (`SamplerOptions::t_start`; 0 = from scratch).
    pub hop_t_start: f32,
    /// Side of the square f32 matmul for the ceiling.
    pub matmul_size: usize,
    pub seed: u64,
}

impl Default for ModelBenchOptions {
    fn default() -> Self {
        Self {
            frames: 64,
            forward_repetitions: 10,
            reaction_repetitions: 3,
            nfe: 20,
            hop_frames: 32,
            hop_nfe: 2,
            hop_t_start: 0.0,
            matmul_size: 1024,
            seed: 0,
        }
    }
}

/// Median, minimum and maximum of timed repetitions, in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Timing {
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
    pub repetitions: usize,
}

impl Timing {
    fn of(mut ms: Vec<f64>) -> Self {
        ms.sort_by(f64::total_cmp);
        let n = ms.len();
        let median = if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            ms[n / 2]
        } else {
            0.5 * (ms[n / 2 - 1] + ms[n / 2])
        };
        Self {
            median_ms: median,
            min_ms: ms.first().copied().unwrap_or(f64::NAN),
            max_ms: ms.last().copied().unwrap_or(f64::NAN),
            repetitions: n,
        }
    }
}

/// One backend's figures.
#[derive(Debug, Clone, Serialize)]
pub struct BackendBench {
    pub backend: String,
    /// `ndarray` built with the system OpenBLAS (cargo feature `openblas`).
    pub blas: bool,
    pub config: String,
    /// Tokens a person: latent steps x latent joints.
    pub tokens_per_person: [usize; 2],
    /// The batch of one guided forward (the conditional and unconditional halves).
    pub forward_batch: usize,
    pub forward_gflop: f64,
    pub forward: Timing,
    pub forward_gflop_per_s: f64,
    pub reaction_nfe: usize,
    /// A whole reaction (B given A) of one window: `nfe` guided forwards plus sampling.
    pub reaction: Timing,
    /// One hop of the sliding window (`hop_frames` long): the robot's executed tokens clamped,
    /// the hop's 8 new frames infilled over `[hop_t_start, 1)` in `hop_nfe` guided forwards.
    /// A hop of 8 frames at 30 fps lasts 267 ms: faster than that keeps up with the partner.
    pub hop_frames: usize,
    pub hop_nfe: usize,
    pub hop_t_start: f32,
    pub hop: Timing,
    pub matmul_size: usize,
    pub matmul: Timing,
    pub matmul_gflop_per_s: f64,
    /// The same work on the fast inference path ([`crate::fast`], on the CPU whatever the
    /// backend), measured right after burn's.
    pub fast: FastBench,
}

/// The fast path's figures beside burn's forward ([`BackendBench`]).
#[derive(Debug, Clone, Serialize)]
pub struct FastBench {
    /// The element-wise kernels' instruction set: `avx2+fma` or `baseline`.
    pub kernels: &'static str,
    pub forward: Timing,
    pub forward_gflop_per_s: f64,
    pub reaction: Timing,
    pub hop: Timing,
    /// burn's median over the fast path's.
    pub forward_speedup: f64,
    pub reaction_speedup: f64,
    pub hop_speedup: f64,
    /// Largest |fast - burn| logit over the largest |burn| logit, on the forward's input.
    pub logits_relative_gap: f64,
}

/// The CPU a benchmark ran on: its name and the flags that decide the kernels.
#[derive(Debug, Clone, Serialize)]
pub struct CpuInfo {
    pub model_name: String,
    pub threads: usize,
    /// Of `avx2 fma avx512f avx512_bf16 amx_bf16 amx_tile`, those `/proc/cpuinfo` lists.
    pub flags: Vec<String>,
}

/// This machine's [`CpuInfo`] (`unknown` name and no flags where `/proc/cpuinfo` is absent).
pub fn cpu_info() -> CpuInfo {
    let text = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |key: &str| {
        text.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let have: Vec<String> = field("flags")
        .unwrap_or_default()
        .split_whitespace()
        .map(str::to_string)
        .collect();
    CpuInfo {
        model_name: field("model name").unwrap_or_else(|| "unknown".into()),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        flags: [
            "avx2",
            "fma",
            "avx512f",
            "avx512_bf16",
            "amx_bf16",
            "amx_tile",
        ]
        .iter()
        .filter(|f| have.iter().any(|h| h == *f))
        .map(|f| f.to_string())
        .collect(),
    }
}

fn time_ms(f: &mut dyn FnMut() -> Result<(), ModelError>) -> Result<f64, ModelError> {
    let start = Instant::now();
    f()?;
    Ok(start.elapsed().as_secs_f64() * 1e3)
}

fn repeat(
    warmup: usize,
    runs: usize,
    f: &mut dyn FnMut() -> Result<(), ModelError>,
) -> Result<Timing, ModelError> {
    for _ in 0..warmup {
        f()?;
    }
    let mut ms = Vec::with_capacity(runs);
    for _ in 0..runs {
        ms.push(time_ms(f)?);
    }
    Ok(Timing::of(ms))
}

fn sync<const D: usize>(t: Tensor<D>) -> Result<(), ModelError> {
    // Reading the values back waits for the backend (lazy or asynchronous ones included).
    f32_values(t, "benchmark output").map(|_| ())
}

fn random_tokens(rng: &mut Rng, len: usize, vocab: usize) -> Vec<u32> {
    (0..len).map(|_| rng.below(vocab) as u32).collect()
}

/// Measure `config` on the named backend.
pub fn bench_backend(
    config: &ModelConfig,
    backend: &str,
    opts: &ModelBenchOptions,
) -> Result<BackendBench, ModelError> {
    config.validate()?;
    let d = crate::config::VqVaeConfig::TIME_DOWNSAMPLE;
    if opts.frames == 0 || !opts.frames.is_multiple_of(d) {
        return Err(ModelError::InvalidConfig {
            field: "frames",
            reason: format!("must be a positive multiple of {d}, got {}", opts.frames),
        });
    }
    if opts.hop_frames < HOP_FRAMES + d || !opts.hop_frames.is_multiple_of(d) {
        return Err(ModelError::InvalidConfig {
            field: "hop_frames",
            reason: format!(
                "must be a multiple of {d} of at least {}, got {}",
                HOP_FRAMES + d,
                opts.hop_frames
            ),
        });
    }
    let device: Device = device_by_name(backend)?;
    device.seed(opts.seed);
    let codebook = config.vq.codebook_size;
    let joints = config.vq.latent_joints();
    let steps = opts.frames / d;
    let net = config.transformer.init(codebook, joints, &device)?;
    let grid = TokenGrid {
        batch: 1,
        steps,
        latent_joints: joints,
    };
    let mut rng = Rng::new(opts.seed);
    let text_dim = config.transformer.text_dim;
    let text = || Tensor::<2>::random([1, text_dim], Distribution::Normal(0.0, 1.0), &device);
    // The forward's tokens, kept for the fast path too.
    let (fx, fz) = (
        random_tokens(&mut rng, grid.len(), codebook),
        random_tokens(&mut rng, grid.len(), codebook),
    );
    let ids = |v: &[u32]| -> Tensor<3, Int> {
        let v: Vec<i64> = v.iter().map(|&t| i64::from(t)).collect();
        Tensor::from_data(TensorData::new(v, [1, steps, joints]), &device)
    };
    let (x_t, z_cond) = (ids(&fx), ids(&fz));
    let t = Tensor::<1>::from_data(TensorData::new(vec![0.5f32], [1]), &device);
    let forward = repeat(2, opts.forward_repetitions.max(1), &mut || {
        let g = net.forward_guided(x_t.clone(), z_cond.clone(), text(), t.clone())?;
        sync(g.cond)?;
        sync(g.uncond)
    })?;

    let mut sampler = config.flow.sampler_options()?;
    sampler.nfe = opts.nfe.max(1);
    let partner = random_tokens(&mut rng, grid.len(), codebook);
    let reaction_of = |net: &dyn TokenNet| {
        repeat(1, opts.reaction_repetitions.max(1), &mut || {
            let mut r = Rng::new(opts.seed);
            generate_reaction(net, grid, &partner, text(), &sampler, &mut r).map(|_| ())
        })
    };
    let reaction = reaction_of(&net)?;

    let mut hop_sampler = sampler;
    hop_sampler.nfe = opts.hop_nfe.max(1);
    hop_sampler.t_start = opts.hop_t_start;
    hop_sampler.validate()?;
    // The hop's window: everything before its 8 new frames is executed.
    let hop_grid = TokenGrid {
        steps: opts.hop_frames / d,
        ..grid
    };
    let executed = (opts.hop_frames - HOP_FRAMES) / d * joints;
    let clamp: Vec<bool> = (0..hop_grid.len()).map(|i| i < executed).collect();
    let hop_partner = random_tokens(&mut rng, hop_grid.len(), codebook);
    let hop_of = |net: &dyn TokenNet| {
        repeat(1, opts.reaction_repetitions.max(1), &mut || {
            let mut r = Rng::new(opts.seed);
            infill(
                net,
                hop_grid,
                hop_partner.clone(),
                Some(&clamp),
                &hop_partner,
                text(),
                &hop_sampler,
                &mut r,
            )
            .map(|_| ())
        })
    };
    let hop = hop_of(&net)?;

    let n = opts.matmul_size.max(1);
    let a = Tensor::<2>::random([n, n], Distribution::Normal(0.0, 1.0), &device);
    let b = Tensor::<2>::random([n, n], Distribution::Normal(0.0, 1.0), &device);
    let matmul = repeat(2, opts.forward_repetitions.max(1), &mut || {
        sync(a.clone().matmul(b.clone()))
    })?;

    let flops = config.transformer.forward_flops(codebook, joints, steps, 2);
    let per_s = |flop: f64, t: &Timing| flop / (t.median_ms * 1e-3) / 1e9;

    // The fast path on the same work, and its logits against burn's on one input.
    let fast_net = FastInterM::from_burn(&net)?;
    let one_text = text();
    let text_v = f32_values(one_text.clone(), "benchmark input")?;
    let fast_forward = repeat(2, opts.forward_repetitions.max(1), &mut || {
        fast_net
            .forward_guided(&fx, &fz, &text_v, &[0.5], grid)
            .map(|_| ())
    })?;
    let burn_logits = net.forward_guided(x_t.clone(), z_cond.clone(), one_text, t.clone())?;
    let (fc, fu) = fast_net.forward_guided(&fx, &fz, &text_v, &[0.5], grid)?;
    let ours = [fc, fu].concat();
    let theirs = [
        f32_values(burn_logits.cond, "benchmark logits")?,
        f32_values(burn_logits.uncond, "benchmark logits")?,
    ]
    .concat();
    let fast_reaction = reaction_of(&fast_net)?;
    let fast_hop = hop_of(&fast_net)?;
    let fast = FastBench {
        kernels: if crate::fast::kernels::avx2() {
            "avx2+fma"
        } else {
            "baseline"
        },
        forward_gflop_per_s: per_s(flops, &fast_forward),
        forward_speedup: forward.median_ms / fast_forward.median_ms,
        reaction_speedup: reaction.median_ms / fast_reaction.median_ms,
        hop_speedup: hop.median_ms / fast_hop.median_ms,
        forward: fast_forward,
        reaction: fast_reaction,
        hop: fast_hop,
        logits_relative_gap: f64::from(crate::fast::relative_gap(&ours, &theirs)),
    };
    Ok(BackendBench {
        backend: backend.to_string(),
        blas: cfg!(feature = "openblas") && backend == "ndarray",
        config: config.name.clone(),
        tokens_per_person: [steps, joints],
        forward_batch: 2,
        forward_gflop: flops / 1e9,
        forward_gflop_per_s: per_s(flops, &forward),
        forward,
        reaction_nfe: sampler.nfe,
        reaction,
        hop_frames: opts.hop_frames,
        hop_nfe: hop_sampler.nfe,
        hop_t_start: hop_sampler.t_start,
        hop,
        matmul_size: n,
        matmul_gflop_per_s: per_s(2.0 * (n as f64).powi(3), &matmul),
        matmul,
        fast,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn medians_of_odd_and_even_runs() {
        let t = Timing::of(vec![3.0, 1.0, 2.0]);
        assert_eq!(
            (t.median_ms, t.min_ms, t.max_ms, t.repetitions),
            (2.0, 1.0, 3.0, 3)
        );
        assert_eq!(Timing::of(vec![4.0, 1.0, 2.0, 3.0]).median_ms, 2.5);
    }

    #[test]
    #[cfg(feature = "flex")]
    fn tiny_bench_reports_consistent_figures() {
        let opts = ModelBenchOptions {
            frames: 16,
            forward_repetitions: 2,
            reaction_repetitions: 1,
            nfe: 2,
            hop_frames: 12,
            hop_nfe: 1,
            hop_t_start: 0.5,
            matmul_size: 32,
            seed: 1,
        };
        let b = bench_backend(&ModelConfig::tiny(), "flex", &opts).unwrap();
        assert_eq!(b.tokens_per_person, [4, 5]);
        assert_eq!(b.reaction_nfe, 2);
        assert_eq!((b.hop_nfe, b.hop_t_start), (1, 0.5));
        assert!(b.hop.median_ms > 0.0);
        assert!(b.fast.forward.median_ms > 0.0 && b.fast.hop.median_ms > 0.0);
        assert!(b.fast.forward_speedup.is_finite() && b.fast.forward_speedup > 0.0);
        // Zero-initialised gates make the random network's logits the head's alone; still
        // the two paths must agree on them.
        assert!(
            b.fast.logits_relative_gap < 1e-5,
            "{}",
            b.fast.logits_relative_gap
        );
        assert!(b.forward.median_ms > 0.0 && b.forward_gflop_per_s.is_finite());
        let expected = ModelConfig::tiny().transformer.forward_flops(64, 5, 4, 2) / 1e9;
        assert_eq!(b.forward_gflop, expected);
        assert_eq!(b.hop_frames, 12);
        let bad = ModelBenchOptions { frames: 10, ..opts };
        assert!(bench_backend(&ModelConfig::tiny(), "flex", &bad).is_err());
        for hop_frames in [8, 14] {
            let bad = ModelBenchOptions {
                hop_frames,
                ..opts.clone()
            };
            let err = bench_backend(&ModelConfig::tiny(), "flex", &bad).unwrap_err();
            assert!(err.to_string().contains("hop_frames"), "{err}");
        }
        assert!(bench_backend(&ModelConfig::tiny(), "tpu", &ModelBenchOptions::default()).is_err());
    }
}
