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
use symoflow_model::vqvae::{VqVae, layouts_to_tensor};
use symoflow_motion::interhuman::Split;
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
