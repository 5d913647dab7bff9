//! The fast inference path against burn's forward: logits within tolerance on random weights
//! (two configs, one with widths that are not multiples of the SIMD lanes and an odd width) and
//! on the shipped weights; errors for bad input; the generation modes run on it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};
use symoflow_model::backend::default_device;
use symoflow_model::config::TransformerConfig;
use symoflow_model::fast::{FastInput, FastInterM};
use symoflow_model::flow::SamplerOptions;
use symoflow_model::net::{InterM, InterMInput, TokenGrid, generate_reaction, infill};
use symoflow_model::pipeline::SymoflowModel;
use symoflow_model::{ModelConfig, ModelError};
use symoflow_motion::rng::Rng;

/// The largest |fast - burn| allowed, relative to the largest |logit| of the batch (f32 sums
/// in another order, a polynomial exp / erf; measured 4.6e-7 to 1.1e-6 here).
const TOLERANCE: f32 = 1e-5;

fn device() -> Device {
    default_device().unwrap()
}

/// Replaces every float parameter with N(0, sigma) noise (the zero-initialised gates too, so
/// every sub-layer contributes).
struct Randomise(f32);

impl ModuleMapper for Randomise {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let sigma = self.0 as f64;
        param.map(|t| Tensor::random(t.dims(), Distribution::Normal(0.0, sigma), &t.device()))
    }
}

fn tokens(rng: &mut Rng, len: usize, vocab: usize) -> Vec<u32> {
    (0..len).map(|_| rng.below(vocab) as u32).collect()
}

fn int_tensor(v: &[u32], dims: [usize; 3]) -> Tensor<3, Int> {
    let v: Vec<i64> = v.iter().map(|&t| i64::from(t)).collect();
    Tensor::from_data(TensorData::new(v, dims), &device())
}

fn float_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// Max |a - b| over max |b|, of equally long slices.
fn relative_gap(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    symoflow_model::fast::relative_gap(a, b)
}

/// Burn's and the fast forward on one random input of `b` examples x `n` steps.
fn compare(net: &InterM, fast: &FastInterM, vocab: usize, text_dim: usize, n: usize, seed: u64) {
    let b = 2;
    let j = fast.latent_joints();
    let mut rng = Rng::new(seed);
    let x_t = tokens(&mut rng, b * n * j, vocab);
    let z_cond = tokens(&mut rng, b * n * j, vocab);
    let text: Vec<f32> = (0..b * text_dim)
        .map(|_| rng.below(2001) as f32 / 1000.0 - 1.0)
        .collect();
    let keep = [1.0f32, 0.0];
    let t = [0.15f32, 0.8];
    let burn = net
        .forward(InterMInput {
            x_t: int_tensor(&x_t, [b, n, j]),
            z_cond: int_tensor(&z_cond, [b, n, j]),
            text: Tensor::from_data(TensorData::new(text.clone(), [b, text_dim]), &device()),
            text_keep: Tensor::from_data(TensorData::new(keep.to_vec(), [b, 1]), &device()),
            t: Tensor::from_data(TensorData::new(t.to_vec(), [b]), &device()),
        })
        .unwrap();
    let burn = float_vec(burn.logits);
    let ours = fast
        .forward(FastInput {
            x_t: &x_t,
            z_cond: &z_cond,
            text: &text,
            keep: &keep,
            t: &t,
            batch: b,
            steps: n,
        })
        .unwrap();
    assert_eq!(ours.len(), b * n * j * vocab);
    let gap = relative_gap(&ours, &burn);
    eprintln!("n {n}: relative gap {gap:.2e}");
    assert!(
        gap < TOLERANCE,
        "n {n}: fast vs burn logits differ by {gap:e} of their scale"
    );
    // The two examples differ (keep 1 / 0 and t), so the check is not of one example twice.
    let half = ours.len() / 2;
    assert!(relative_gap(&ours[..half], &ours[half..]) > 1e-3);
}

fn random_net(cfg: &ModelConfig, sigma: f32, seed: u64) -> InterM {
    device().seed(seed);
    cfg.transformer
        .init(cfg.vq.codebook_size, cfg.vq.latent_joints(), &device())
        .unwrap()
        .map(&mut Randomise(sigma))
}

#[test]
fn random_weights_match_burn_on_tiny_and_an_odd_config() {
    let tiny = ModelConfig::tiny();
    let mut odd = ModelConfig::tiny();
    odd.transformer = TransformerConfig {
        width: 33,
        heads: 3,
        blocks: 2,
        ffn: 20,
        dropout: 0.0,
        code_embed_dim: 7,
        text_dim: 11,
        max_latent_steps: 40,
    };
    for (cfg, sigma) in [(&tiny, 0.2), (&odd, 0.3)] {
        let net = random_net(cfg, sigma, 3);
        let fast = FastInterM::from_burn(&net).unwrap();
        let vocab = cfg.vq.codebook_size;
        // 1 step (one temporal token), 3, and one long enough for the gemm attention path.
        for (n, seed) in [(1, 1), (3, 2), (9, 3)] {
            compare(&net, &fast, vocab, cfg.transformer.text_dim, n, seed);
        }
    }
}

#[test]
fn guided_logits_and_generation_run_on_the_fast_path() {
    let cfg = ModelConfig::tiny();
    let net = random_net(&cfg, 0.2, 5);
    let fast = FastInterM::from_burn(&net).unwrap();
    let grid = TokenGrid {
        batch: 1,
        steps: 4,
        latent_joints: 5,
    };
    let vocab = cfg.vq.codebook_size;
    let mut rng = Rng::new(9);
    let x_t = tokens(&mut rng, grid.len(), vocab);
    let z = tokens(&mut rng, grid.len(), vocab);
    let td = cfg.transformer.text_dim;
    let text = Tensor::<2>::random([1, td], Distribution::Normal(0.0, 1.0), &device());
    let t = Tensor::<1>::from_data(TensorData::new(vec![0.4f32], [1]), &device());
    let g = net
        .forward_guided(
            int_tensor(&x_t, [1, 4, 5]),
            int_tensor(&z, [1, 4, 5]),
            text.clone(),
            t,
        )
        .unwrap();
    let (cond, uncond) = fast
        .forward_guided(&x_t, &z, &float_vec(text.clone()), &[0.4], grid)
        .unwrap();
    assert!(relative_gap(&cond, &float_vec(g.cond)) < TOLERANCE);
    assert!(relative_gap(&uncond, &float_vec(g.uncond)) < TOLERANCE);

    let opts = SamplerOptions {
        nfe: 4,
        cfg_scale: 2.0,
        ..SamplerOptions::default()
    };
    let b = generate_reaction(&fast, grid, &z, text.clone(), &opts, &mut Rng::new(1)).unwrap();
    assert_eq!(b.len(), grid.len());
    assert!(b.iter().all(|&t| (t as usize) < vocab));
    // Clamped tokens stay, as with burn's forward.
    let clamp: Vec<bool> = (0..grid.len()).map(|i| i < 10).collect();
    let out = infill(
        &fast,
        grid,
        x_t.clone(),
        Some(&clamp),
        &z,
        text,
        &opts,
        &mut Rng::new(2),
    )
    .unwrap();
    assert_eq!(out[..10], x_t[..10]);
}

#[test]
fn bad_input_is_an_error_that_names_it() {
    let cfg = ModelConfig::tiny();
    let net = random_net(&cfg, 0.2, 7);
    let fast = FastInterM::from_burn(&net).unwrap();
    let vocab = cfg.vq.codebook_size as u32;
    let td = cfg.transformer.text_dim;
    let good_text = vec![0.1f32; td];
    let mut x = vec![1u32; 10];
    let z = vec![2u32; 10];
    let run = |x: &[u32], text: &[f32], t: &[f32], steps: usize| {
        fast.forward(FastInput {
            x_t: x,
            z_cond: &z,
            text,
            keep: &[1.0],
            t,
            batch: 1,
            steps,
        })
    };
    assert!(run(&x, &good_text, &[0.5], 2).is_ok());
    x[7] = vocab;
    let err = run(&x, &good_text, &[0.5], 2).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::TokenOutOfRange {
                what: "fast Inter-M x_t",
                index: 7,
                ..
            }
        ),
        "{err}"
    );
    x[7] = 0;
    let err = run(&x, &good_text[1..], &[0.5], 2).unwrap_err();
    assert!(err.to_string().contains("text"), "{err}");
    let mut nan_text = good_text.clone();
    nan_text[3] = f32::NAN;
    let err = run(&x, &nan_text, &[0.5], 2).unwrap_err();
    assert!(matches!(err, ModelError::NonFiniteInput { .. }), "{err}");
    let err = run(&x, &good_text, &[f32::INFINITY], 2).unwrap_err();
    assert!(err.to_string().contains("time"), "{err}");
    let err = run(&x, &good_text, &[0.5], 3).unwrap_err();
    assert!(err.to_string().contains("x_t"), "{err}");
}

#[test]
fn shipped_weights_match_burn() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("default");
    let model = SymoflowModel::load(&dir, &device()).unwrap();
    let fast = FastInterM::from_burn(&model.net).unwrap();
    // The benchmark's window (64 frames = 16 steps) and a sliding-window hop's (32 frames).
    for (n, seed) in [(16, 11), (8, 12)] {
        compare(
            &model.net,
            &fast,
            model.config.vq.codebook_size,
            model.config.transformer.text_dim,
            n,
            seed,
        );
    }
}
