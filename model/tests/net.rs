//! Inter-M transformer: shapes, the batched CFG pair, zero-initialised gates, generation modes
//! on a tiny untrained network, checkpoint round trip.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};
use symoflow_model::backend::default_device;
use symoflow_model::flow::SamplerOptions;
use symoflow_model::net::{
    InterM, InterMInput, TokenGrid, generate_interaction, generate_reaction, infill,
};
use symoflow_model::{ModelConfig, ModelError};
use symoflow_motion::rng::Rng;

fn device() -> Device {
    default_device().unwrap()
}

fn tiny_net() -> (InterM, ModelConfig) {
    let cfg = ModelConfig::tiny();
    let net = cfg
        .transformer
        .init(cfg.vq.codebook_size, cfg.vq.latent_joints(), &device())
        .unwrap();
    (net, cfg)
}

fn random_tokens(b: usize, n: usize, j: usize, vocab: usize, seed: u64) -> Tensor<3, Int> {
    let mut rng = Rng::new(seed);
    let v: Vec<i64> = (0..b * n * j).map(|_| rng.below(vocab) as i64).collect();
    Tensor::from_data(TensorData::new(v, [b, n, j]), &device())
}

fn input(b: usize, n: usize, cfg: &ModelConfig, keep: f32) -> InterMInput {
    let k = cfg.vq.codebook_size;
    InterMInput {
        x_t: random_tokens(b, n, 5, k, 1),
        z_cond: random_tokens(b, n, 5, k, 2),
        text: Tensor::random(
            [b, cfg.transformer.text_dim],
            Distribution::Normal(0.0, 1.0),
            &device(),
        ),
        text_keep: Tensor::full([b, 1], keep, &device()),
        t: Tensor::from_data(TensorData::new(vec![0.3f32; b], [b]), &device()),
    }
}

/// Adds small noise to every float parameter.
struct Jitter;

impl ModuleMapper for Jitter {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|t| {
            let noise = Tensor::random(t.dims(), Distribution::Normal(0.0, 0.05), &t.device());
            t + noise
        })
    }
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn logits_have_shape_b_n_j_codebook() {
    let (net, cfg) = tiny_net();
    let out = net.forward(input(2, 4, &cfg, 1.0)).unwrap();
    assert_eq!(out.logits.dims(), [2, 4, 5, cfg.vq.codebook_size]);
    assert!(values(out.logits).iter().all(|v| v.is_finite()));
}

#[test]
fn paper_config_forward_shape_on_a_16_step_window() {
    // The paper's transformer at a reduced depth keeps the test fast; widths are the paper's.
    let cfg = ModelConfig::paper();
    let t = symoflow_model::TransformerConfig {
        blocks: 1,
        dropout: 0.0,
        ..cfg.transformer.clone()
    };
    let net = t.init(cfg.vq.codebook_size, 5, &device()).unwrap();
    let out = net.forward(input(1, 16, &cfg, 1.0)).unwrap();
    assert_eq!(out.logits.dims(), [1, 16, 5, 1024]);
}

#[test]
fn batched_cfg_pair_equals_separate_forwards() {
    let (net, cfg) = tiny_net();
    // Perturb every weight (the AdaLN layers start at zero) so that text changes the logits.
    let net = net.map(&mut Jitter);
    let cond_in = input(2, 3, &cfg, 1.0);
    let uncond_in = InterMInput {
        text_keep: Tensor::zeros([2, 1], &device()),
        ..cond_in.clone()
    };
    let cond = values(net.forward(cond_in.clone()).unwrap().logits);
    let uncond = values(net.forward(uncond_in).unwrap().logits);
    let g = net
        .forward_guided(cond_in.x_t, cond_in.z_cond, cond_in.text, cond_in.t)
        .unwrap();
    let close = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4);
    assert!(close(&values(g.cond), &cond));
    assert!(close(&values(g.uncond), &uncond));
    // Dropping the text matters once the AdaLN weights are non-zero.
    assert!(!close(&cond, &uncond));
}

#[test]
fn bad_shapes_are_errors() {
    let (net, cfg) = tiny_net();
    let mut bad = input(1, 4, &cfg, 1.0);
    bad.x_t = random_tokens(1, 4, 6, 8, 3);
    assert!(matches!(
        net.forward(bad),
        Err(ModelError::TensorShape { .. })
    ));
    let too_long = input(1, cfg.transformer.max_latent_steps + 1, &cfg, 1.0);
    assert!(net.forward(too_long).is_err());
    let mut bad_text = input(1, 4, &cfg, 1.0);
    bad_text.text = Tensor::zeros([1, 3], &device());
    assert!(net.forward(bad_text).is_err());
}

#[test]
fn generation_modes_respect_shapes_and_clamps() {
    let (net, cfg) = tiny_net();
    let grid = TokenGrid {
        batch: 2,
        steps: 3,
        latent_joints: 5,
    };
    let text = Tensor::random(
        [2, cfg.transformer.text_dim],
        Distribution::Normal(0.0, 1.0),
        &device(),
    );
    let opts = SamplerOptions {
        nfe: 3,
        ..SamplerOptions::default()
    };
    let vocab = cfg.vq.codebook_size as u32;
    let mut rng = Rng::new(5);
    let (a, b) = generate_interaction(&net, grid, text.clone(), &opts, &mut rng).unwrap();
    assert_eq!((a.len(), b.len()), (30, 30));
    assert!(a.iter().chain(&b).all(|&t| t < vocab));
    let r = generate_reaction(&net, grid, &a, text.clone(), &opts, &mut rng).unwrap();
    assert_eq!(r.len(), 30);

    let z0: Vec<u32> = (0..30).map(|i| i % vocab).collect();
    let clamp: Vec<bool> = (0..30).map(|i| i % 5 < 2).collect();
    let out = infill(
        &net,
        grid,
        z0.clone(),
        Some(&clamp),
        &a,
        text,
        &opts,
        &mut rng,
    )
    .unwrap();
    for i in 0..30 {
        if clamp[i] {
            assert_eq!(out[i], z0[i]);
        }
    }
    assert!(
        generate_reaction(
            &net,
            grid,
            &a[..10],
            Tensor::zeros([2, 32], &device()),
            &opts,
            &mut rng
        )
        .is_err()
    );
}

#[test]
fn checkpoint_round_trip_gives_identical_logits() {
    let (net, cfg) = tiny_net();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.ckpt");
    net.save_checkpoint(&path, &cfg).unwrap();
    let (loaded, loaded_cfg) = InterM::load_checkpoint(&path, &device()).unwrap();
    assert_eq!(loaded_cfg, cfg);
    let x = input(2, 4, &cfg, 1.0);
    let a: Vec<u32> = values(net.forward(x.clone()).unwrap().logits)
        .iter()
        .map(|v| v.to_bits())
        .collect();
    let b: Vec<u32> = values(loaded.forward(x).unwrap().logits)
        .iter()
        .map(|v| v.to_bits())
        .collect();
    assert_eq!(a, b);
    // A VQ checkpoint is not a transformer checkpoint.
    let vq = cfg.vq.init(&device()).unwrap();
    let vq_path = dir.path().join("vq.ckpt");
    vq.save_checkpoint(&vq_path, &cfg.vq, None).unwrap();
    assert!(matches!(
        InterM::load_checkpoint(&vq_path, &device()),
        Err(ModelError::CheckpointKind { .. })
    ));
}

#[test]
fn tiny_flow_training_lowers_the_cross_entropy() {
    use burn::optim::AdamConfig;
    use symoflow_model::backend::training_device;
    use symoflow_model::net::{TokenPair, flow_train_step, make_flow_batch};

    let cfg = ModelConfig::tiny();
    let dev = training_device(&device());
    let vocab = cfg.vq.codebook_size;
    let grid = TokenGrid {
        batch: 6,
        steps: 4,
        latent_joints: 5,
    };
    let mut rng = Rng::new(3);
    // The second person copies the first shifted by one code: a reaction the net can learn.
    let clips: Vec<TokenPair> = (0..grid.batch)
        .map(|_| {
            let first: Vec<u32> = (0..20).map(|_| rng.below(vocab) as u32).collect();
            let second = first.iter().map(|&t| (t + 1) % vocab as u32).collect();
            let text = (0..cfg.transformer.text_dim)
                .map(|_| rng.normal())
                .collect();
            TokenPair {
                first,
                second,
                text,
            }
        })
        .collect();
    let mut net = cfg.transformer.init(vocab, 5, &dev).unwrap();
    let mut optim = AdamConfig::new().init();
    let mut ce = Vec::new();
    for _ in 0..150 {
        let batch = make_flow_batch(&clips, grid, vocab, &cfg.flow, &mut rng, &dev).unwrap();
        let (next, values) =
            flow_train_step(net, &mut optim, batch, &cfg.flow, None, 3e-3).unwrap();
        net = next;
        ce.push(values.cross_entropy);
    }
    let first = ce[..10].iter().sum::<f32>() / 10.0;
    let last = ce[140..].iter().sum::<f32>() / 10.0;
    eprintln!(
        "flow tiny: CE {first} -> {last} (ln |C| = {})",
        (vocab as f32).ln()
    );
    assert!(last < 0.7 * first, "CE {first} -> {last}");
}

#[test]
fn consistency_loss_flows_through_the_frozen_decoder() {
    use symoflow_model::backend::training_device;
    use symoflow_model::net::{ConsistencyTarget, TokenPair, flow_loss, make_flow_batch};
    use symoflow_model::vqvae::JointNorm;

    let cfg = ModelConfig::tiny();
    let dev = training_device(&device());
    let vocab = cfg.vq.codebook_size;
    let grid = TokenGrid {
        batch: 2,
        steps: 2,
        latent_joints: 5,
    };
    let mut rng = Rng::new(9);
    let clips: Vec<TokenPair> = (0..2)
        .map(|_| TokenPair {
            first: (0..10).map(|_| rng.below(vocab) as u32).collect(),
            second: (0..10).map(|_| rng.below(vocab) as u32).collect(),
            text: vec![0.5; cfg.transformer.text_dim],
        })
        .collect();
    let net = cfg.transformer.init(vocab, 5, &dev).unwrap();
    let vq = cfg.vq.init(&dev).unwrap();
    let batch = make_flow_batch(&clips, grid, vocab, &cfg.flow, &mut rng, &dev).unwrap();
    let motion = Tensor::random([2, 12, 22, 8], Distribution::Normal(0.0, 1.0), &dev);
    let norm = JointNorm::identity();
    let target = ConsistencyTarget {
        vq: &vq,
        motion,
        norm: &norm,
    };
    let (loss, values) = flow_loss(&net, batch, &cfg.flow, Some(target)).unwrap();
    assert!(values.velocity > 0.0 && values.bone_length > 0.0);
    assert!(values.total > values.cross_entropy);
    let grads = loss.backward();
    let g = burn::optim::GradientsParams::from_grads(grads, &net);
    assert!(
        !g.is_empty(),
        "the transformer gets gradients through the decoder"
    );
}

#[test]
fn generation_is_deterministic_per_seed() {
    let (net, cfg) = tiny_net();
    let grid = TokenGrid {
        batch: 1,
        steps: 4,
        latent_joints: 5,
    };
    let text = Tensor::random(
        [1, cfg.transformer.text_dim],
        Distribution::Normal(0.0, 1.0),
        &device(),
    );
    let opts = SamplerOptions {
        nfe: 4,
        ..SamplerOptions::default()
    };
    let run =
        |seed| generate_interaction(&net, grid, text.clone(), &opts, &mut Rng::new(seed)).unwrap();
    assert_eq!(run(11), run(11));
    assert_ne!(run(11), run(12));
}
