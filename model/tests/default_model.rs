//! The shipped default model (`model/default/`): it loads, its VQ-VAE reconstructs the
//! synthetic test split it was trained beside (`symoflow data synth --clips 1200 --seed 0`,
//! regenerated here) below the 4 cm and within the error recorded in
//! model/default/README.md, and it generates a finite interaction and a reaction from a
//! MiniLM caption.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use symoflow_model::pipeline::{SymoflowModel, text_encoder_by_name};
use symoflow_model::train::{Augment, MotionDataset, vq_reconstruction_error};
use symoflow_model::vqvae::VqVae;
use symoflow_motion::interhuman::Split;
use symoflow_motion::synth::{SynthOptions, write_dataset};

/// Test-split MPJPE of the shipped VQ-VAE as measured when it was trained
/// (model/default/README.md); the check allows 1 % for backend rounding.
const SHIPPED_TEST_MPJPE_M: f32 = 0.0397;

/// The goal for the shipped VQ-VAE's test-split MPJPE.
const GOAL_TEST_MPJPE_M: f32 = 0.04;

/// Ground-truth R@1 of the shipped evaluator on that test split (batch 96, 20 replications) as
/// measured when it was trained (model/README.md, "Evaluation"), less 20 % for the fewer
/// replications and backend rounding here.
const SHIPPED_EVALUATOR_GT_TOP1: f64 = 0.203;

fn default_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("default")
}

fn synth_1200(dir: &std::path::Path) -> PathBuf {
    let data = dir.join("synth");
    write_dataset(
        &data,
        &SynthOptions {
            clips: 1200,
            seed: 0,
        },
    )
    .unwrap();
    data
}

#[test]
fn shipped_evaluator_retrieves_the_synthetic_test_split() {
    use symoflow_model::eval::Evaluator;
    let tmp = tempfile::tempdir().unwrap();
    let data = synth_1200(tmp.path());
    let device = symoflow_model::backend::default_device().unwrap();
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("evaluator");
    let evaluator = Evaluator::load_dir(&dir, &device).unwrap();
    assert_eq!(
        evaluator.text_encoder,
        symoflow_model::pipeline::MINILM_NAME
    );
    let encoder = text_encoder_by_name(&evaluator.text_encoder, &device).unwrap();
    let q = evaluator
        .ground_truth_quality(&data, Split::Test, encoder.as_ref(), 96, 5, 0)
        .unwrap();
    eprintln!("shipped evaluator, ground truth vs ground truth: {q:?}");
    assert_eq!(q.clips, 120);
    let top1 = q.r_precision[0].mean;
    assert!(top1 > 3.0 * q.chance_top1, "R@1 {top1}");
    assert!(
        top1 > SHIPPED_EVALUATOR_GT_TOP1 * 0.8,
        "R@1 {top1}, recorded {SHIPPED_EVALUATOR_GT_TOP1}"
    );
}

#[test]
fn shipped_vq_reconstructs_the_synthetic_test_split() {
    let tmp = tempfile::tempdir().unwrap();
    let data = synth_1200(tmp.path());
    let device = symoflow_model::backend::default_device().unwrap();
    let vq = VqVae::load_checkpoint(&default_dir().join("vq.ckpt"), &device).unwrap();
    let test = MotionDataset::load(
        &data,
        Split::Test,
        vq.stats.as_ref(),
        Augment::NONE,
        symoflow_model::VqVaeConfig::TIME_DOWNSAMPLE,
    )
    .unwrap();
    let err = vq_reconstruction_error(&vq.model, &test).unwrap();
    eprintln!("shipped VQ on the synthetic test split: {err:?}");
    assert_eq!(err.clips, 120);
    assert!(
        err.mpjpe_m < GOAL_TEST_MPJPE_M,
        "test MPJPE {} m, the goal is below {GOAL_TEST_MPJPE_M} m",
        err.mpjpe_m
    );
    assert!(
        err.mpjpe_m < SHIPPED_TEST_MPJPE_M * 1.01,
        "test MPJPE {} m, recorded {SHIPPED_TEST_MPJPE_M} m",
        err.mpjpe_m
    );
}

#[test]
fn shipped_model_generates_from_a_minilm_caption() {
    let device = symoflow_model::backend::default_device().unwrap();
    let model = SymoflowModel::load(&default_dir(), &device).unwrap();
    assert_eq!(model.text_encoder, symoflow_model::pipeline::MINILM_NAME);
    let encoder = text_encoder_by_name(&model.text_encoder, &device).unwrap();
    let text = encoder
        .embed(&["Two people greet each other with a handshake."])
        .unwrap()
        .remove(0);
    let mut opts = model.config.flow.sampler_options().unwrap();
    opts.nfe = 4;
    let pair = model
        .generate_interaction(&text, 32, 1, &opts, 0)
        .unwrap()
        .remove(0);
    for p in &pair.persons {
        assert_eq!(p.frames().len(), 33);
        assert!(
            p.frames()
                .iter()
                .all(|f| f.positions.iter().all(|v| v.is_finite()))
        );
    }
    let reaction = model
        .generate_reaction(&pair.persons[0], &text, 32, 1, &opts, 1)
        .unwrap()
        .remove(0);
    assert_eq!(reaction.persons[1].frames().len(), 33);
}
