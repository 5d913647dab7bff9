//! The InterCLIP-design evaluator at tiny size on a small synthetic set: shapes, the CLIP loss
//! falls, the checkpoint round trip, determinism per seed, and ground-truth retrieval above
//! chance after training. Uses the hashed test text encoder, so it needs no model files.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::OnceLock;

use symoflow_model::backend::default_device;
use symoflow_model::eval::evaluator::load_split;
use symoflow_model::eval::{
    EVALUATOR_FILE, EvalError, Evaluator, EvaluatorConfig, EvaluatorTrainOptions,
    EvaluatorTrainSummary, MotionPair, train_evaluator,
};
use symoflow_model::text::HashTextEncoder;
use symoflow_motion::features::encode_pair;
use symoflow_motion::interhuman::{InterHumanDir, Split};
use symoflow_motion::synth::{SynthOptions, write_dataset};

const TEXT_DIM: usize = 64;

fn encoder() -> HashTextEncoder {
    HashTextEncoder::new(TEXT_DIM, 0).unwrap()
}

fn options(steps: usize, seed: u64) -> EvaluatorTrainOptions {
    EvaluatorTrainOptions {
        batch: 16,
        lr: 2e-3,
        seed,
        log_every: 10,
        checkpoint_every: 1000,
        ..EvaluatorTrainOptions::with_steps(steps)
    }
}

struct Trained {
    _dir: tempfile::TempDir,
    data: std::path::PathBuf,
    out: std::path::PathBuf,
    evaluator: Evaluator,
    summary: EvaluatorTrainSummary,
}

/// One synthetic set and one 100-step run shared by the tests (training is the slow part).
fn trained() -> &'static Trained {
    static CELL: OnceLock<Trained> = OnceLock::new();
    CELL.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        write_dataset(&data, &SynthOptions { clips: 24, seed: 5 }).unwrap();
        let out = dir.path().join("eval");
        let (evaluator, summary) = train_evaluator(
            &data,
            &EvaluatorConfig::tiny(TEXT_DIM),
            &options(100, 7),
            &encoder(),
            "hash-64",
            &out,
            &mut |_| true,
        )
        .unwrap();
        Trained {
            _dir: dir,
            data,
            out,
            evaluator,
            summary,
        }
    })
}

#[test]
fn embeddings_have_the_configured_shape_and_unit_length() {
    let t = trained();
    let dir = InterHumanDir::new(&t.data);
    let ids = dir.split_ids(Split::Train).unwrap();
    let clips: Vec<_> = ids[..3]
        .iter()
        .map(|id| dir.read_clip(id).unwrap())
        .collect();
    let m = t.evaluator.embed_clips(&clips).unwrap();
    let d = t.evaluator.config.embed_dim;
    assert_eq!(m.len(), 3);
    let texts = t
        .evaluator
        .embed_texts(&encoder(), &["two people shake hands", "a hug", ""])
        .unwrap();
    assert_eq!(texts.len(), 3);
    for e in m.iter().chain(&texts) {
        assert_eq!(e.len(), d);
        let n = e.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "norm {n}");
    }
    // Order is kept whatever the length sort inside does.
    let one = t.evaluator.embed_clips(&clips[1..2]).unwrap();
    let diff = one[0]
        .iter()
        .zip(&m[1])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(diff < 1e-5, "{diff}");
    // Wrong text width, mismatched persons and NaN are errors.
    let wrong = HashTextEncoder::new(TEXT_DIM + 1, 0).unwrap();
    assert!(matches!(
        t.evaluator.embed_texts(&wrong, &["a"]),
        Err(EvalError::DimMismatch { .. })
    ));
    let pf = encode_pair(&clips[0]).unwrap();
    let short = MotionPair {
        person1: &pf.person1,
        person2: &pf.person2[1..],
    };
    assert!(t.evaluator.embed_motions(&[short]).is_err());
    let mut bad = pf.person1.clone();
    bad[2][5] = f32::NAN;
    let nan = MotionPair {
        person1: &bad,
        person2: &pf.person2,
    };
    assert!(matches!(
        t.evaluator.embed_motions(&[nan]),
        Err(EvalError::NonFinite { .. })
    ));
}

#[test]
fn the_clip_loss_falls_over_training() {
    let s = &trained().summary;
    eprintln!(
        "tiny evaluator, 100 steps: loss {} -> {}, logit scale {}",
        s.first_loss, s.final_loss, s.logit_scale
    );
    assert_eq!(s.steps_done, 100);
    assert_eq!(s.losses.len(), 100);
    // Batch 16: an untrained model starts near ln 16 = 2.77.
    assert!(s.first_loss > 1.8, "first {}", s.first_loss);
    assert!(
        s.final_loss < 0.6 * s.first_loss,
        "first {} final {}",
        s.first_loss,
        s.final_loss
    );
    let csv = std::fs::read_to_string(trained().out.join("loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 10);
}

#[test]
fn checkpoint_round_trip_gives_identical_embeddings() {
    let t = trained();
    let device = default_device().unwrap();
    let loaded = Evaluator::load(&t.out.join(EVALUATOR_FILE), &device).unwrap();
    assert_eq!(loaded.config, t.evaluator.config);
    assert_eq!(loaded.stats, t.evaluator.stats);
    assert_eq!(loaded.text_encoder, "hash-64");
    let (clips, _) = load_split(&t.data, Split::Train, Some(&t.evaluator.stats)).unwrap();
    assert_eq!(
        loaded.embed_eval_clips(&clips[..6]).unwrap(),
        t.evaluator.embed_eval_clips(&clips[..6]).unwrap()
    );
    let texts = ["one person waves", "they hug"];
    assert_eq!(
        loaded.embed_texts(&encoder(), &texts).unwrap(),
        t.evaluator.embed_texts(&encoder(), &texts).unwrap()
    );
    // Save from the loaded one, load again: still identical.
    let again = t.out.join("again.ckpt");
    loaded.save(&again).unwrap();
    let reloaded = Evaluator::load(&again, &device).unwrap();
    assert_eq!(
        reloaded.embed_eval_clips(&clips[..6]).unwrap(),
        loaded.embed_eval_clips(&clips[..6]).unwrap()
    );
    // Not an evaluator: a clear error.
    std::fs::write(t.out.join("junk.ckpt"), b"not a checkpoint").unwrap();
    assert!(Evaluator::load(&t.out.join("junk.ckpt"), &device).is_err());
    // An existing evaluator is not overwritten by accident.
    let err = train_evaluator(
        &t.data,
        &EvaluatorConfig::tiny(TEXT_DIM),
        &options(1, 7),
        &encoder(),
        "hash-64",
        &t.out,
        &mut |_| true,
    )
    .unwrap_err();
    assert!(err.to_string().contains("already holds"), "{err}");
}

#[test]
fn training_is_deterministic_per_seed() {
    let t = trained();
    let tmp = tempfile::tempdir().unwrap();
    let run = |seed: u64, name: &str| {
        train_evaluator(
            &t.data,
            &EvaluatorConfig::tiny(TEXT_DIM),
            &options(3, seed),
            &encoder(),
            "hash-64",
            &tmp.path().join(name),
            &mut |_| true,
        )
        .unwrap()
        .1
        .losses
    };
    let a = run(1, "a");
    assert_eq!(a, run(1, "b"));
    assert_ne!(a, run(2, "c"));
}

#[test]
fn ground_truth_retrieval_is_above_chance_after_training() {
    let t = trained();
    let q = t
        .evaluator
        .ground_truth_quality(&t.data, Split::Train, &encoder(), 16, 20, 0)
        .unwrap();
    assert_eq!(q.split, "train");
    assert!((q.chance_top1 - 1.0 / 16.0).abs() < 1e-12);
    let r1 = q.r_precision[0].mean;
    eprintln!(
        "GT quality (train split, batch 16): R@1/2/3 {:.3}/{:.3}/{:.3}, MM-Dist {:.3}",
        r1, q.r_precision[1].mean, q.r_precision[2].mean, q.mm_dist.mean
    );
    assert!(
        r1 > 3.0 * q.chance_top1,
        "GT R@1 {r1} vs chance {}",
        q.chance_top1
    );
    assert!(q.r_precision[2].mean >= r1);
    assert!(q.mm_dist.mean > 0.0 && q.mm_dist.mean < 2.0);
    // More clips per batch than the split holds: a typed error.
    assert!(matches!(
        t.evaluator
            .ground_truth_quality(&t.data, Split::Train, &encoder(), 96, 20, 0),
        Err(EvalError::TooFewSamples { need: 96, .. })
    ));
}
