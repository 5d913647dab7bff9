//! VQ-VAE: shapes per module (tiny config), token range, training lowers the loss, checkpoint
//! round trip and mismatch errors.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use burn::optim::AdamConfig;
use burn::tensor::{Device, Distribution, Int, Tensor};
use symoflow_model::backend::{default_device, training_device};
use symoflow_model::vqvae::{
    JointNorm, VqVae, geometric_losses, layouts_to_tensor, motion_to_layout, tensor_to_layouts,
    vq_loss, vq_train_step,
};
use symoflow_model::{ModelConfig, ModelError, VqVaeConfig};
use symoflow_motion::features::{JointFeatures, encode_person};
use symoflow_motion::rng::Rng;
use symoflow_motion::stats::NormStats;
use symoflow_motion::testing::random_motion;

fn tiny() -> VqVaeConfig {
    ModelConfig::tiny().vq
}

fn device() -> Device {
    default_device().unwrap()
}

fn random_batch(b: usize, t: usize, device: &Device) -> Tensor<4> {
    Tensor::random([b, 12, 22, t], Distribution::Normal(0.0, 1.0), device)
}

/// `n` random clips of `frames` feature frames, normalised with their own statistics.
fn clips(n: usize, frames: usize) -> (Vec<Vec<JointFeatures>>, NormStats) {
    let motions: Vec<_> = (0..n)
        .map(|i| random_motion(100 + i as u64, frames + 1))
        .collect();
    let feats: Vec<_> = motions
        .iter()
        .map(|m| encode_person(m).unwrap().0)
        .collect();
    let stats = NormStats::compute(feats.iter().map(|f| f.as_slice()));
    let layouts = motions
        .iter()
        .map(|m| motion_to_layout(m, Some(&stats)).unwrap())
        .collect();
    (layouts, stats)
}

#[test]
fn module_shapes_for_the_tiny_config() {
    let dev = device();
    let cfg = tiny();
    let vq = cfg.init(&dev).unwrap();
    let x = random_batch(2, 16, &dev);
    let z = vq.encoder.forward(x.clone());
    assert_eq!(z.dims(), [2, cfg.code_dim, 5, 4]);
    let q = vq.quantizer.forward(z);
    assert_eq!(q.quantized.dims(), [2, cfg.code_dim, 5, 4]);
    assert_eq!(q.tokens.dims(), [2, 4, 5]);
    assert_eq!(q.flat_latents.dims(), [40, cfg.code_dim]);
    assert_eq!(vq.decoder.forward(q.quantized).dims(), [2, 12, 22, 16]);

    let out = vq.forward(x.clone()).unwrap();
    assert_eq!(out.reconstruction.dims(), [2, 12, 22, 16]);
    assert_eq!(out.commitment_loss.dims(), [1]);

    let tokens = vq.encode(x).unwrap();
    assert_eq!(tokens.dims(), [2, 4, 5]);
    let ids: Vec<i64> = tokens
        .clone()
        .into_data()
        .convert::<i64>()
        .try_to_vec()
        .unwrap();
    assert!(
        ids.iter()
            .all(|&t| (0..cfg.codebook_size as i64).contains(&t))
    );
    assert_eq!(vq.decode_tokens(tokens).unwrap().dims(), [2, 12, 22, 16]);

    let probs = Tensor::<4>::random([2, 4, 5, cfg.codebook_size], Distribution::Default, &dev);
    assert_eq!(vq.decode_probabilities(probs).dims(), [2, 12, 22, 16]);
}

#[test]
fn paper_config_latent_grid_is_t_over_4_by_5() {
    // Only the geometry: the paper's widths are too slow for a debug test, so the width is cut.
    let cfg = VqVaeConfig {
        width: 8,
        code_dim: 8,
        codebook_size: 16,
        ..ModelConfig::paper().vq
    };
    let vq = cfg.init(&device()).unwrap();
    let tokens = vq.encode(random_batch(1, 64, &device())).unwrap();
    assert_eq!(tokens.dims(), [1, 16, 5]);
}

#[test]
fn bad_input_shapes_are_errors() {
    let dev = device();
    let vq = tiny().init(&dev).unwrap();
    assert!(matches!(
        vq.forward(random_batch(1, 18, &dev)),
        Err(ModelError::TensorShape { .. })
    ));
    let wrong_joints = Tensor::<4>::zeros([1, 12, 21, 16], &dev);
    assert!(vq.encode(wrong_joints).is_err());
    let bad_tokens = Tensor::<3, Int>::zeros([1, 4, 6], &dev);
    assert!(vq.decode_tokens(bad_tokens).is_err());
}

#[test]
fn layout_tensor_round_trip() {
    let (layouts, _) = clips(2, 8);
    let refs: Vec<&[JointFeatures]> = layouts.iter().map(|c| c.as_slice()).collect();
    let x = layouts_to_tensor(&refs, &device()).unwrap();
    assert_eq!(x.dims(), [2, 12, 22, 8]);
    assert_eq!(tensor_to_layouts(x).unwrap(), layouts);
    let mut bad = layouts[0].clone();
    bad[3][4][2] = f32::NAN;
    assert!(matches!(
        layouts_to_tensor(&[bad.as_slice()], &device()),
        Err(ModelError::NonFiniteInput { .. })
    ));
}

#[test]
fn geometric_losses_vanish_on_identical_motion_and_grow_with_error() {
    let (layouts, stats) = clips(2, 16);
    let refs: Vec<&[JointFeatures]> = layouts.iter().map(|c| c.as_slice()).collect();
    let x = layouts_to_tensor(&refs, &device()).unwrap();
    let norm = JointNorm::from_stats(&stats).unwrap();
    let (v, fc, bl) = geometric_losses(x.clone(), x.clone(), &norm);
    assert!(v.into_scalar::<f32>().abs() < 1e-6);
    assert!(bl.into_scalar::<f32>().abs() < 1e-5);
    // Foot contact only penalises the prediction's own foot motion: identical motion can
    // still slide a little, but a noisy prediction slides more.
    let fc0 = fc.into_scalar::<f32>();
    let noisy = x.clone() + Tensor::random(x.dims(), Distribution::Normal(0.0, 0.3), &device());
    let (v1, fc1, bl1) = geometric_losses(x, noisy, &norm);
    assert!(v1.into_scalar::<f32>() > 1e-3);
    assert!(bl1.into_scalar::<f32>() > 1e-3);
    assert!(fc1.into_scalar::<f32>() >= fc0);
}

#[test]
fn position_term_is_the_joint_position_l1_in_metres() {
    let (layouts, stats) = clips(2, 16);
    let refs: Vec<&[JointFeatures]> = layouts.iter().map(|c| c.as_slice()).collect();
    let dev = device();
    let x = layouts_to_tensor(&refs, &dev).unwrap();
    let norm = JointNorm::from_stats(&stats).unwrap();
    let zero = Tensor::<1>::zeros([1], &dev);
    let cfg = tiny().with_lambda_pos(Some(2.0));
    let same = vq_loss(&cfg, x.clone(), x.clone(), zero.clone(), &norm).values();
    assert!(same.position.abs() < 1e-6);
    // Every position channel off by 0.1 (z-score units): the term is 0.1 x the mean position
    // std in metres, and the total carries it at lambda_pos.
    let [b, _, j, t] = x.dims();
    let shift = Tensor::<4>::ones([b, 3, j, t], &dev).mul_scalar(0.1);
    let moved = Tensor::cat(
        vec![x.clone().narrow(1, 0, 3) + shift, x.clone().narrow(1, 3, 9)],
        1,
    );
    let off = vq_loss(&cfg, x.clone(), moved.clone(), zero.clone(), &norm).values();
    let mean_std: f32 = norm.std.iter().map(|r| r[0] + r[1] + r[2]).sum::<f32>() / (3.0 * 22.0);
    assert!((off.position - 0.1 * mean_std).abs() < 1e-4 * mean_std.max(1.0));
    let unweighted = vq_loss(&tiny(), x.clone(), moved, zero, &norm).values();
    assert_eq!(unweighted.position, off.position);
    assert!((off.total - unweighted.total - 2.0 * off.position).abs() < 1e-5);
}

#[test]
fn acceleration_term_sees_wobble_that_a_constant_offset_does_not_make() {
    let (layouts, stats) = clips(2, 16);
    let refs: Vec<&[JointFeatures]> = layouts.iter().map(|c| c.as_slice()).collect();
    let dev = device();
    let x = layouts_to_tensor(&refs, &dev).unwrap();
    let norm = JointNorm::from_stats(&stats).unwrap();
    let zero = Tensor::<1>::zeros([1], &dev);
    let cfg = tiny().with_lambda_acc(Some(3.0));
    let same = vq_loss(&cfg, x.clone(), x.clone(), zero.clone(), &norm).values();
    assert!(same.acceleration.abs() < 1e-6);
    let [b, _, j, t] = x.dims();
    let with_positions = |d: Tensor<4>| {
        Tensor::cat(
            vec![x.clone().narrow(1, 0, 3) + d, x.clone().narrow(1, 3, 9)],
            1,
        )
    };
    // A constant offset has no second difference.
    let offset = with_positions(Tensor::<4>::ones([b, 3, j, t], &dev).mul_scalar(0.1));
    let off = vq_loss(&cfg, x.clone(), offset, zero.clone(), &norm).values();
    assert!(off.acceleration.abs() < 1e-5, "{off:?}");
    assert!(off.position > 1e-3);
    // A frame-to-frame wobble of +-0.1 (z-score units) has one of 4 x 0.1 x std.
    let sign: Vec<f32> = (0..t)
        .map(|k| if k % 2 == 0 { 0.1 } else { -0.1 })
        .collect();
    let wobble = Tensor::<1>::from_floats(sign.as_slice(), &dev)
        .reshape([1, 1, 1, t])
        .repeat_dim(0, b)
        .repeat_dim(1, 3)
        .repeat_dim(2, j);
    let noisy = with_positions(wobble);
    let w = vq_loss(&cfg, x.clone(), noisy.clone(), zero.clone(), &norm).values();
    let mean_std: f32 = norm.std.iter().map(|r| r[0] + r[1] + r[2]).sum::<f32>() / (3.0 * 22.0);
    assert!(
        (w.acceleration - 0.4 * mean_std).abs() < 1e-4 * mean_std.max(1.0),
        "{w:?}"
    );
    // Off by default: not computed, not in the total.
    let unweighted = vq_loss(&tiny(), x.clone(), noisy, zero, &norm).values();
    assert_eq!(unweighted.acceleration, 0.0);
    assert!((w.total - unweighted.total - 3.0 * w.acceleration).abs() < 1e-5);
}

#[test]
fn a_checkpoint_loads_under_other_loss_weights_but_not_another_network() {
    let dev = device();
    let cfg = tiny();
    let vq = cfg.init(&dev).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vq.ckpt");
    vq.save_checkpoint(&path, &cfg, None).unwrap();
    // A decoder fine-tuned with other loss weights fits the flow trained over its encoder.
    let reweighted = cfg
        .clone()
        .with_lambda_vel(10.0)
        .with_lambda_acc(Some(20.0))
        .with_commitment_beta(0.0);
    VqVae::load_checkpoint_expecting(&path, &reweighted, &dev).unwrap();
    let wider = VqVaeConfig {
        code_dim: cfg.code_dim * 2,
        ..cfg.clone()
    };
    let err = VqVae::load_checkpoint_expecting(&path, &wider, &dev).unwrap_err();
    assert!(err.to_string().contains("code_dim"), "{err}");
}

#[test]
fn first_ema_update_seeds_the_codebook_from_data() {
    let dev = device();
    let vq = tiny().init(&dev).unwrap();
    assert_eq!(vq.quantizer.live_codes(32), 0);
    let out = vq.forward(random_batch(2, 16, &dev)).unwrap();
    let latents: Vec<f32> = out.flat_latents.clone().into_data().try_to_vec().unwrap();
    let vq = vq.ema_update(&out, &mut Rng::new(1));
    assert_eq!(vq.quantizer.live_codes(32), vq.codebook_size());
    let d = tiny().code_dim;
    let code0: Vec<f32> = vq
        .quantizer
        .codebook()
        .narrow(0, 0, 1)
        .into_data()
        .try_to_vec()
        .unwrap();
    let is_a_latent = latents
        .chunks(d)
        .any(|row| row.iter().zip(&code0).all(|(a, b)| a == b));
    assert!(
        is_a_latent,
        "code 0 should be a copy of one of the batch's latents"
    );
}

#[test]
fn dead_code_threshold_scales_down_for_small_batches() {
    use symoflow_model::vqvae::quantizer::dead_code_threshold;
    // T2M-GPT's scale (256 x 16 latents over 512 codes) keeps its threshold of one latent.
    assert_eq!(dead_code_threshold(4096, 512), 1.0);
    assert_eq!(dead_code_threshold(100_000, 512), 1.0);
    // Our CPU batches (16 windows x 8 steps x 5 joints over 512 codes): 1/8 of the mean use.
    assert!((dead_code_threshold(640, 512) - 0.125 * 640.0 / 512.0).abs() < 1e-6);
    assert!(dead_code_threshold(640, 512) < 1.0);
}

#[test]
fn interx_56_joints_go_to_five_latent_joints_and_back() {
    // Inter-X (paper Table 4: j/J = 5/56): 56 -> 28 -> 14 -> 5 joints, T -> T/4, and back.
    let dev = device();
    let paper = ModelConfig::paper_interx().vq;
    assert_eq!(paper.joint_plan(), vec![56, 28, 14, 5]);
    let cfg = tiny()
        .with_joints(56)
        .with_lambda_vel(0.0)
        .with_lambda_fc(0.0)
        .with_lambda_bl(0.0);
    cfg.validate().unwrap();
    assert_eq!(cfg.latent_joints(), 5);
    let vq = cfg.init(&dev).unwrap();
    let x = Tensor::<4>::random([2, 12, 56, 16], Distribution::Normal(0.0, 1.0), &dev);
    let z = vq.encoder.forward(x.clone());
    assert_eq!(z.dims(), [2, cfg.code_dim, 5, 4]);
    let out = vq.forward(x.clone()).unwrap();
    assert_eq!(out.reconstruction.dims(), [2, 12, 56, 16]);
    assert_eq!(vq.encode(x).unwrap().dims(), [2, 4, 5]);
    // The 22-joint path is unchanged by the extra stage.
    assert_eq!(tiny().joint_plan(), vec![22, 11, 5]);
}

#[test]
fn tiny_vq_training_lowers_the_loss() {
    let (layouts, stats) = clips(4, 16);
    let refs: Vec<&[JointFeatures]> = layouts.iter().map(|c| c.as_slice()).collect();
    let dev = training_device(&device());
    let batch = layouts_to_tensor(&refs, &dev).unwrap();
    let norm = JointNorm::from_stats(&stats).unwrap();
    let cfg = tiny();
    let mut model = cfg.init(&dev).unwrap();
    let mut optim = AdamConfig::new().init();
    let mut rng = Rng::new(7);
    let mut losses = Vec::new();
    for _ in 0..200 {
        let step = vq_train_step(
            model,
            &mut optim,
            &cfg,
            batch.clone(),
            &norm,
            2e-3,
            &mut rng,
        )
        .unwrap();
        model = step.model;
        losses.push(step.loss);
    }
    let mean = |s: &[symoflow_model::vqvae::VqLossValues]| {
        s.iter().map(|l| l.total).sum::<f32>() / s.len() as f32
    };
    let first = mean(&losses[..10]);
    let last = mean(&losses[190..]);
    let recon_first = losses[..10].iter().map(|l| l.recon).sum::<f32>() / 10.0;
    let recon_last = losses[190..].iter().map(|l| l.recon).sum::<f32>() / 10.0;
    eprintln!("vq tiny: total {first} -> {last}, recon {recon_first} -> {recon_last}");
    assert!(last < 0.75 * first, "loss {first} -> {last}");
    assert!(
        recon_last < 0.75 * recon_first,
        "recon {recon_first} -> {recon_last}"
    );
}

#[test]
fn checkpoint_round_trip_gives_identical_outputs() {
    let dev = device();
    let cfg = tiny();
    let (_, stats) = clips(2, 8);
    let vq = cfg.init(&dev).unwrap();
    // Seed the codebook so that the saved state is not the initial one.
    let out = vq.forward(random_batch(2, 16, &dev)).unwrap();
    let vq = vq.ema_update(&out, &mut Rng::new(3));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vq.ckpt");
    vq.save_checkpoint(&path, &cfg, Some(&stats)).unwrap();

    let loaded = VqVae::load_checkpoint(&path, &dev).unwrap();
    assert_eq!(loaded.config, cfg);
    assert_eq!(loaded.stats.as_ref(), Some(&stats));
    let x = random_batch(2, 16, &dev);
    let a = vq.forward(x.clone()).unwrap();
    let b = loaded.model.forward(x).unwrap();
    let bits = |t: Tensor<4>| -> Vec<u32> {
        t.into_data()
            .try_to_vec::<f32>()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect()
    };
    assert_eq!(bits(a.reconstruction), bits(b.reconstruction));
    let ids = |t: Tensor<3, Int>| t.into_data().convert::<i64>().try_to_vec::<i64>().unwrap();
    assert_eq!(ids(a.tokens), ids(b.tokens));
    assert_eq!(
        loaded.model.quantizer.live_codes(32),
        vq.quantizer.live_codes(32)
    );
}

#[test]
fn mismatched_or_damaged_checkpoints_are_clear_errors() {
    let dev = device();
    let cfg = tiny();
    let vq = cfg.init(&dev).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vq.ckpt");
    vq.clone().save_checkpoint(&path, &cfg, None).unwrap();

    let other = VqVaeConfig {
        codebook_size: 128,
        ..cfg.clone()
    };
    let err = VqVae::load_checkpoint_expecting(&path, &other, &dev).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, ModelError::CheckpointConfigMismatch { .. }),
        "{msg}"
    );
    assert!(
        msg.contains("codebook_size") && msg.contains("64") && msg.contains("128"),
        "{msg}"
    );

    // Weights of one shape do not load into a module of another.
    let wrong = symoflow_model::checkpoint::Checkpoint::read(&path).unwrap();
    let err = wrong.load_into(other.init(&dev).unwrap()).unwrap_err();
    assert!(matches!(err, ModelError::CheckpointWeights { .. }), "{err}");

    let junk = dir.path().join("junk.ckpt");
    std::fs::write(&junk, b"not a checkpoint at all").unwrap();
    assert!(matches!(
        VqVae::load_checkpoint(&junk, &dev),
        Err(ModelError::CheckpointFormat { .. })
    ));

    // Another format version.
    let mut bytes = std::fs::read(&path).unwrap();
    // Byte offsets (a lossy UTF-8 copy would shift them past the binary length prefix).
    let needle = b"\"version\":1";
    let at = bytes
        .windows(needle.len())
        .position(|w| w == needle)
        .unwrap();
    bytes[at + "\"version\":".len()] = b'7';
    let v7 = dir.path().join("v7.ckpt");
    std::fs::write(&v7, &bytes).unwrap();
    let err = VqVae::load_checkpoint(&v7, &dev).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::CheckpointVersion {
                found: 7,
                expected: 1,
                ..
            }
        ),
        "{err}"
    );

    // Another kind of model.
    symoflow_model::checkpoint::save(&path, "transformer", &cfg, serde_json::Value::Null, vq)
        .unwrap();
    let err = VqVae::load_checkpoint(&path, &dev).unwrap_err();
    assert!(matches!(err, ModelError::CheckpointKind { .. }), "{err}");
    assert!(matches!(
        VqVae::load_checkpoint(&dir.path().join("missing.ckpt"), &dev),
        Err(ModelError::CheckpointIo { .. })
    ));
}

/// The largest change of the encoder's latents over the latent steps `steps` when frames
/// `frames` of `x` are replaced by large noise.
fn perturbed_difference(
    vq: &VqVae,
    x: &Tensor<4>,
    frames: std::ops::Range<usize>,
    steps: std::ops::Range<usize>,
) -> f32 {
    let [b, c, j, t] = x.dims();
    let noise = Tensor::random(
        [b, c, j, frames.len()],
        Distribution::Normal(0.0, 10.0),
        &x.device(),
    );
    let mut parts = Vec::new();
    if frames.start > 0 {
        parts.push(x.clone().narrow(3, 0, frames.start));
    }
    parts.push(noise);
    if frames.end < t {
        parts.push(x.clone().narrow(3, frames.end, t - frames.end));
    }
    let y = Tensor::cat(parts, 3);
    let a = vq.encode_latents(x.clone()).unwrap();
    let b = vq.encode_latents(y).unwrap();
    let n = steps.len();
    (a.narrow(3, steps.start, n) - b.narrow(3, steps.start, n))
        .abs()
        .max()
        .into_scalar::<f32>()
}

#[test]
fn the_encoder_reads_exactly_its_reach_back_in_time() {
    // Random weights, the paper's structure at a small width (depth 2, dilations 3 and 1),
    // tiny's depth 1, and Inter-X's joint-only third stage: whatever the frames before
    // `4 t - reach` hold, step t's latents (and every later step's) stay the same numbers;
    // noise in the first frames inside the reach changes step t.
    let device = device();
    let paper = ModelConfig::preset("paper").unwrap().vq;
    assert_eq!(paper.encoder_reach_frames(), 31);
    let cases = [
        ("paper", VqVaeConfig::new(16, 8, 64), 22),
        ("tiny", tiny(), 22),
        (
            "paper-interx",
            VqVaeConfig::new(16, 8, 64)
                .with_joints(56)
                .with_lambda_vel(0.0)
                .with_lambda_fc(0.0)
                .with_lambda_bl(0.0),
            56,
        ),
    ];
    for (name, config, joints) in cases {
        let vq: VqVae = config.init(&device).unwrap();
        let reach = config.encoder_reach_frames();
        let step = reach.div_ceil(4) + 4;
        let t = 4 * (step + 16);
        let x = Tensor::random([1, 12, joints, t], Distribution::Normal(0.0, 1.0), &device);
        let edge = 4 * step - reach;
        let before = perturbed_difference(&vq, &x, 0..edge, step..t / 4);
        let inside = perturbed_difference(&vq, &x, edge..edge + 4, step..step + 1);
        eprintln!("{name}: reach {reach}, before it {before:e}, inside it {inside:e}");
        assert!(
            before == 0.0,
            "{name}: frames before the reach moved the latents by {before}"
        );
        assert!(
            inside > 0.0,
            "{name}: frames inside the reach moved them by only {inside}"
        );
    }
}
