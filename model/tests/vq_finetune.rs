//! `train vq --finetune-decoder`: only the decoder learns, so every motion keeps its tokens (a
//! flow trained over the checkpoint stays valid) while the reconstruction improves; a
//! checkpoint of another config is refused naming the file.
#![allow(clippy::unwrap_used)]

use burn::tensor::Int;
use burn::tensor::Tensor;
use symoflow_model::ModelConfig;
use symoflow_model::train::{
    Augment, LOSS_CSV, MotionDataset, RunDir, VQ_CKPT, VqTrainOptions, train_vq,
    vq_reconstruction_error,
};
use symoflow_model::vqvae::{TOKEN_NOISE_NEIGHBOURS, TokenNoise, VqVae, layouts_to_tensor};
use symoflow_motion::interhuman::Split;
use symoflow_motion::rng::Rng;
use symoflow_motion::synth::{SynthOptions, write_dataset};

fn opts(steps: usize, lr: f64) -> VqTrainOptions {
    let mut o = VqTrainOptions::defaults(&ModelConfig::tiny(), steps);
    o.run.batch = 8;
    o.run.window = 32;
    o.run.checkpoint_every = 1000;
    o.run.log_every = 5;
    o.run.seed = 3;
    o.run.schedule.lr = lr;
    o.run.schedule.warmup_frac = 0.05;
    o.run.schedule.milestones = vec![];
    o
}

fn tokens_of(vq: &VqVae, set: &MotionDataset) -> Vec<Vec<i64>> {
    let device = symoflow_model::backend::default_device().unwrap();
    set.clips
        .iter()
        .flat_map(|c| c.persons.iter().map(move |p| (c, p)))
        .map(|(c, p)| {
            let t = c.frames() / 4 * 4;
            let x = layouts_to_tensor(&[&p[..t]], &device).unwrap();
            let tok: Tensor<3, Int> = vq.encode(x).unwrap();
            tok.into_data()
                .convert::<i64>()
                .try_to_vec::<i64>()
                .unwrap()
        })
        .collect()
}

#[test]
fn decoder_finetuning_keeps_tokens_and_lowers_the_error() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    write_dataset(&data, &SynthOptions { clips: 24, seed: 9 }).unwrap();
    let config = ModelConfig::tiny();
    let base = RunDir::new(tmp.path().join("base"));
    train_vq(&data, &config, &opts(80, 3e-3), &base, false, &mut |_| true).unwrap();

    let mut fo = opts(80, 2e-3);
    fo.finetune_decoder = Some(base.path(VQ_CKPT));
    let tuned = RunDir::new(tmp.path().join("tuned"));
    let s = train_vq(&data, &config, &fo, &tuned, false, &mut |_| true).unwrap();
    assert_eq!((s.steps, s.resumed_from, s.stopped_at), (80, 0, None));
    assert!(tuned.path(LOSS_CSV).is_file());

    let device = symoflow_model::backend::default_device().unwrap();
    let before = VqVae::load_checkpoint(&base.path(VQ_CKPT), &device).unwrap();
    let after = VqVae::load_checkpoint(&tuned.path(VQ_CKPT), &device).unwrap();
    assert_eq!(
        before.stats, after.stats,
        "the statistics come with the checkpoint"
    );
    let stats = before.stats.as_ref();
    for split in [Split::Train, Split::Test] {
        let set = MotionDataset::load(&data, split, stats, Augment::NONE, 4).unwrap();
        assert_eq!(
            tokens_of(&before.model, &set),
            tokens_of(&after.model, &set),
            "{split:?}: fine-tuning the decoder must not move any token"
        );
    }
    let train = MotionDataset::load(&data, Split::Train, stats, Augment::NONE, 4).unwrap();
    let e0 = vq_reconstruction_error(&before.model, &train).unwrap();
    let e1 = vq_reconstruction_error(&after.model, &train).unwrap();
    assert!(
        e1.mpjpe_m < e0.mpjpe_m,
        "the decoder fine-tuning must lower the train error: {e0:?} -> {e1:?}"
    );

    // Token noise and other loss weights (acceleration, hands): the network is the same, so
    // the checkpoint is accepted and the tokens still do not move.
    let mut smooth = config.clone();
    smooth.vq = smooth
        .vq
        .clone()
        .with_lambda_acc(Some(50.0))
        .with_lambda_hand(Some(2.0));
    let mut no = opts(20, 2e-3);
    no.finetune_decoder = Some(base.path(VQ_CKPT));
    no.token_noise = Some(0.3);
    let noisy = RunDir::new(tmp.path().join("noisy"));
    train_vq(&data, &smooth, &no, &noisy, false, &mut |_| true).unwrap();
    let csv = std::fs::read_to_string(noisy.path(LOSS_CSV)).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert!(header.ends_with(&["acceleration", "hand"]), "{header:?}");
    let last: Vec<f32> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        last[last.len() - 2] > 0.0 && last[last.len() - 1] > 0.0,
        "{csv}"
    );
    let noised = VqVae::load_checkpoint(&noisy.path(VQ_CKPT), &device).unwrap();
    let set = MotionDataset::load(&data, Split::Test, stats, Augment::NONE, 4).unwrap();
    assert_eq!(
        tokens_of(&before.model, &set),
        tokens_of(&noised.model, &set)
    );
    // Token noise outside a decoder fine-tuning, or a share outside (0, 1), is refused.
    let mut bad = opts(10, 1e-3);
    bad.token_noise = Some(0.2);
    let err = train_vq(
        &data,
        &config,
        &bad,
        &RunDir::new(tmp.path().join("bad")),
        false,
        &mut |_| true,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("token_noise"), "{err}");
    bad.finetune_decoder = Some(base.path(VQ_CKPT));
    bad.token_noise = Some(1.0);
    let err = train_vq(
        &data,
        &config,
        &bad,
        &RunDir::new(tmp.path().join("bad2")),
        false,
        &mut |_| true,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("token_noise") && err.contains("(0, 1)"),
        "{err}"
    );

    // A checkpoint of another config is refused, naming the file.
    let mut wrong = opts(10, 1e-3);
    wrong.finetune_decoder = Some(base.path(VQ_CKPT));
    let err = train_vq(
        &data,
        &ModelConfig::small(),
        &wrong,
        &RunDir::new(tmp.path().join("wrong")),
        false,
        &mut |_| true,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("vq.ckpt"), "{err}");
}

#[test]
fn token_noise_swaps_a_share_of_tokens_for_near_codes() {
    let device = symoflow_model::backend::default_device().unwrap();
    let vq = ModelConfig::tiny().vq.init(&device).unwrap();
    let noise = TokenNoise::new(&vq, 0.25).unwrap();
    let k = vq.codebook_size();
    assert_eq!(noise.neighbours.len(), k);
    let book: Vec<f32> = vq.quantizer.codebook().into_data().try_to_vec().unwrap();
    let d = book.len() / k;
    let dist = |a: usize, b: usize| -> f32 {
        (0..d)
            .map(|i| (book[a * d + i] - book[b * d + i]).powi(2))
            .sum()
    };
    for (a, n) in noise.neighbours.iter().enumerate() {
        assert_eq!(n.len(), TOKEN_NOISE_NEIGHBOURS.min(k - 1));
        assert!(!n.contains(&(a as u32)), "a code is not its own neighbour");
        // Closest first, and no code outside the list is closer than its last.
        let far = dist(a, *n.last().unwrap() as usize);
        assert!(
            n.windows(2)
                .all(|w| dist(a, w[0] as usize) <= dist(a, w[1] as usize))
        );
        assert!(
            (0..k)
                .filter(|b| *b != a && !n.contains(&(*b as u32)))
                .all(|b| dist(a, b) >= far)
        );
    }
    let original: Vec<i64> = (0..4000).map(|i| (i % k) as i64).collect();
    let mut tokens = original.clone();
    noise.apply(&mut tokens, &mut Rng::new(1));
    let changed: Vec<usize> = (0..tokens.len())
        .filter(|&i| tokens[i] != original[i])
        .collect();
    let share = changed.len() as f64 / tokens.len() as f64;
    assert!((share - 0.25).abs() < 0.03, "{share}");
    for i in changed {
        assert!(noise.neighbours[original[i] as usize].contains(&(tokens[i] as u32)));
    }
    assert!(TokenNoise::new(&vq, 0.0).is_err() && TokenNoise::new(&vq, f32::NAN).is_err());
}
