//! The evaluation protocol (`eval::protocol`) end to end at tiny size: a tiny model (4 VQ and
//! 4 flow steps) and a tiny evaluator on a small synthetic set with the hashed text encoder.
//! The model's numbers are meaningless; checked are the ground-truth row (retrieval above
//! chance, FID 0 against itself), the model row's shape and progress, that the online task's
//! streaming loop commits exactly what `OnlineReaction` commits, and errors naming the clip.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::sync::OnceLock;

use symoflow_model::ModelConfig;
use symoflow_model::error::ModelError;
use symoflow_model::eval::{
    EvalGenerator, EvalTask, Evaluator, EvaluatorConfig, EvaluatorTrainOptions, OnlineSettings,
    Protocol, ProtocolOptions, load_items, online_reaction_tokens, run_protocol, train_evaluator,
};
use symoflow_model::online::OnlineReaction;
use symoflow_model::pipeline::SymoflowModel;
use symoflow_model::text::{HashTextEncoder, TextEncoder};
use symoflow_model::train::{FlowTrainOptions, RunDir, VqTrainOptions, train_flow, train_vq};
use symoflow_motion::Motion;
use symoflow_motion::interhuman::Split;
use symoflow_motion::rng::Rng;
use symoflow_motion::synth::{SynthOptions, write_dataset};

const TEXT_ENCODER: &str = "hash-32";

struct Fixture {
    _dir: tempfile::TempDir,
    data: PathBuf,
    model: SymoflowModel,
    evaluator: Evaluator,
    /// `hash-32`, the encoder the model and the evaluator were trained with.
    encoder: HashTextEncoder,
}

/// One data set, model and evaluator shared by the tests (training is the slow part).
fn fixture() -> &'static Fixture {
    static CELL: OnceLock<Fixture> = OnceLock::new();
    CELL.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        write_dataset(&data, &SynthOptions { clips: 24, seed: 5 }).unwrap();
        let device = symoflow_model::backend::default_device().unwrap();
        let config = ModelConfig::tiny();
        let mut vo = VqTrainOptions::defaults(&config, 4);
        vo.run.batch = 4;
        vo.run.window = 16;
        vo.run.log_every = 2;
        vo.run.checkpoint_every = 1000;
        let vq = RunDir::new(dir.path().join("vq"));
        train_vq(&data, &config, &vo, &vq, false, &mut |_| true).unwrap();
        let encoder = HashTextEncoder::new(32, 0).unwrap();
        let embed = |s: &[&str]| encoder.embed(s);
        let mut fo = FlowTrainOptions::defaults(&config, 4, TEXT_ENCODER);
        fo.run.batch = 4;
        fo.run.window = 16;
        fo.run.log_every = 2;
        fo.run.checkpoint_every = 1000;
        let flow = RunDir::new(dir.path().join("model"));
        train_flow(
            &data,
            &vq.path(symoflow_model::train::VQ_CKPT),
            &config,
            &fo,
            &embed,
            &flow,
            false,
            &mut |_| true,
        )
        .unwrap();
        let model = SymoflowModel::load(&flow.root, &device).unwrap();
        let (evaluator, _) = train_evaluator(
            &data,
            &EvaluatorConfig::tiny(encoder.dim()),
            &EvaluatorTrainOptions {
                batch: 16,
                lr: 2e-3,
                seed: 7,
                log_every: 10,
                checkpoint_every: 1000,
                ..EvaluatorTrainOptions::with_steps(100)
            },
            &encoder,
            TEXT_ENCODER,
            &dir.path().join("evaluator"),
            &mut |_| true,
        )
        .unwrap();
        Fixture {
            _dir: dir,
            data,
            model,
            evaluator,
            encoder,
        }
    })
}

#[test]
fn the_protocol_scores_ground_truth_above_chance_and_the_models_online_reaction() {
    let f = fixture();
    let items = load_items(&f.data, Split::Train, f.model.max_frames()).unwrap();
    let n = items.len();
    assert!(n >= 8, "{n} train clips");
    let mut options = f.model.config.flow.sampler_options().unwrap();
    options.nfe = 1;
    let online = OnlineSettings {
        window_frames: 32,
        horizon_frames: 8,
        ..OnlineSettings::default()
    };
    let generator = EvalGenerator::new(
        &f.model,
        &items,
        EvalTask::OnlineReaction,
        options,
        online,
        &f.encoder,
    )
    .unwrap();
    // One batch of the whole split: ground truth is scored against exactly itself.
    let run = ProtocolOptions {
        protocol: Protocol {
            batch: n,
            diversity_pairs: 6,
            multimodality_pairs: 2,
            replications: 3,
            seed: 1,
            ..Protocol::default()
        },
        mm_texts: 2,
        mm_generations: 2,
        generate_once: false,
    };
    let mut seen = Vec::new();
    let out = run_protocol(&generator, &f.evaluator, &f.encoder, &run, &mut |done| {
        seen.push(done)
    })
    .unwrap();
    let gt = &out.ground_truth;
    let chance = 1.0 / n as f64;
    eprintln!(
        "GT R@1 {:.3} (chance {chance:.3}), FID {:.4}; model R@1 {:.3}, FID {:.3}",
        gt.r_precision[0].mean, gt.fid.mean, out.model.r_precision[0].mean, out.model.fid.mean
    );
    assert!(
        gt.r_precision[0].mean > 3.0 * chance,
        "GT R@1 {} vs chance {chance}",
        gt.r_precision[0].mean
    );
    assert!(gt.fid.mean.abs() < 1e-3, "{:?}", gt.fid);
    assert!(gt.multimodality.is_none());
    let m = &out.model;
    assert_eq!(m.replications, 3);
    assert!(m.fid.mean.is_finite() && m.fid.mean > gt.fid.mean, "{m:?}");
    assert!(m.multimodality.is_some_and(|i| i.mean.is_finite()), "{m:?}");
    // Progress counts every generated motion, up to the announced total.
    assert_eq!(seen.last().copied(), Some(run.generations(n)));
    assert_eq!(run.generations(n), 3 * (n + 2 * 2));
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    // The first set: one pair per clip at the clip's scored length.
    assert_eq!(out.first_set.len(), n);
    for (pair, item) in out.first_set.iter().zip(&items) {
        assert_eq!(pair[0].len(), item.frames);
        assert_eq!(pair[1].len(), item.frames);
    }
    assert_eq!(out.mm_texts, 2);

    // The motion rows: ground truth's ratios to itself are 1, and every replication was
    // measured (the tiny, barely trained model's fused output barely moves: no claim on its
    // size).
    assert_eq!(out.ground_truth_motion.acceleration_ratio, [1.0, 1.0]);
    assert_eq!(out.model_motion.acceleration[1].n, 3);
    for s in [&out.round_trip_motion, &out.model_motion] {
        for p in 0..2 {
            assert!(s.acceleration_ratio[p].is_finite() && s.acceleration_ratio[p] > 0.0);
            assert!(s.jerk_ratio[p].is_finite() && s.jerk_ratio[p] > 0.0);
        }
        assert!(s.penetration_m.mean.is_finite() && s.penetration_m.mean >= 0.0);
    }
    assert_eq!(
        out.model_motion.contact_clips,
        out.ground_truth_motion.contact_clips
    );
    // The round trip is scored like a set: an untrained VQ-VAE is far from the data.
    assert!(
        out.round_trip.fid.mean > gt.fid.mean,
        "{:?}",
        out.round_trip
    );
    assert_eq!(out.round_trip.replications, 3);
}

fn committed_by_online_reaction(
    model: &SymoflowModel,
    settings: &OnlineSettings,
    partner: &Motion,
    frames: usize,
    text: &[f32],
    seed: u64,
) -> Vec<u32> {
    let opts = {
        let mut o = model.config.flow.sampler_options().unwrap();
        o.nfe = 2;
        o
    };
    let mut r = OnlineReaction::new(model, settings.config(), Some(frames))
        .unwrap()
        .with_anticipation(settings.anticipation);
    let mut rng = Rng::new(seed);
    while !r.finished() {
        let now = r.next_partner_frames();
        let prefix = Motion::new(partner.fps(), partner.frames()[..now].to_vec()).unwrap();
        r.hop(&prefix, text, &opts, &mut rng).unwrap();
    }
    r.committed_tokens().to_vec()
}

#[test]
fn the_streaming_loop_without_horizon_commits_what_online_reaction_commits() {
    let f = fixture();
    let m = &f.model;
    let items = load_items(&f.data, Split::Test, m.max_frames()).unwrap();
    let item = &items[0];
    let frames = item.frames.min(48);
    let partner = &item.clip.persons[0];
    let text = f.encoder.embed(&[item.caption.as_str()]).unwrap().remove(0);
    let mut opts = m.config.flow.sampler_options().unwrap();
    opts.nfe = 2;
    let j = m.latent_joints();
    for anticipation in [false, true] {
        let settings = OnlineSettings {
            window_frames: 32,
            anticipation,
            ..OnlineSettings::default()
        };
        let streamed = online_reaction_tokens(
            m,
            &settings,
            partner,
            frames,
            &text,
            &item.caption,
            &opts,
            &mut Rng::new(9),
        )
        .unwrap();
        assert_eq!(streamed.len(), frames / 4 * j);
        let reference = committed_by_online_reaction(m, &settings, partner, frames, &text, 9);
        assert_eq!(streamed, reference, "anticipation {anticipation}");
    }
    // A horizon of estimates still commits every step once.
    let settings = OnlineSettings {
        window_frames: 32,
        horizon_frames: 8,
        ..OnlineSettings::default()
    };
    let run = |seed| {
        online_reaction_tokens(
            m,
            &settings,
            partner,
            frames,
            &text,
            &item.caption,
            &opts,
            &mut Rng::new(seed),
        )
        .unwrap()
    };
    let a = run(9);
    assert_eq!(a.len(), frames / 4 * j);
    assert_eq!(a, run(9), "deterministic per seed");
    // Settings the stream refuses name their field; too short a partner is an error.
    let bad = OnlineSettings {
        window_frames: 32,
        horizon_frames: 6,
        ..OnlineSettings::default()
    };
    assert!(matches!(
        bad.validate(m),
        Err(ModelError::InvalidConfig {
            field: "horizon_frames",
            ..
        })
    ));
    // The last hop commits up to the end from the partner's frames up to one hop before it;
    // 12 frames feed the first decision (9) but not the second (17).
    let short = Motion::new(partner.fps(), partner.frames()[..12].to_vec()).unwrap();
    let err = online_reaction_tokens(
        m,
        &settings,
        &short,
        frames,
        &text,
        &item.caption,
        &opts,
        &mut Rng::new(1),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("partner frames"), "{err}");
}

#[test]
fn a_clip_without_a_caption_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, &SynthOptions { clips: 6, seed: 1 }).unwrap();
    let dirs = symoflow_motion::interhuman::InterHumanDir::new(&data);
    let id = dirs.split_ids(Split::Train).unwrap().remove(0);
    std::fs::write(dirs.annot_path(&id), "").unwrap();
    let err = load_items(&data, Split::Train, 300)
        .unwrap_err()
        .to_string();
    assert!(err.contains(&format!("clip '{id}'")), "{err}");
}
