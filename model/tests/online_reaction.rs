//! The online reaction (`symoflow_model::online`) with the shipped default model on a
//! synthetic partner: hop by hop it commits contiguous steps, never revises what it committed,
//! needs exactly the partner frames it asks for, and stops at the clip's end.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use symoflow_model::flow::SamplerOptions;
use symoflow_model::online::{OnlineReaction, OnlineReactionConfig};
use symoflow_model::pipeline::SymoflowModel;
use symoflow_motion::Motion;
use symoflow_motion::rng::Rng;
use symoflow_motion::synth::generate_clip;

fn model() -> SymoflowModel {
    let device = symoflow_model::backend::default_device().unwrap();
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("default");
    SymoflowModel::load(&dir, &device).unwrap()
}

fn prefix(m: &Motion, frames: usize) -> Motion {
    Motion::new(m.fps(), m.frames()[..frames].to_vec()).unwrap()
}

/// A neutral text, the model's sampler options at `nfe` steps, and a 32-frame window with
/// 8-frame hops.
fn setup(model: &SymoflowModel, nfe: usize) -> (Vec<f32>, SamplerOptions, OnlineReactionConfig) {
    let text = vec![0.05f32; model.config.transformer.text_dim];
    let mut opts = model.config.flow.sampler_options().unwrap();
    opts.nfe = nfe;
    let config = OnlineReactionConfig {
        window_frames: 32,
        hop_frames: 8,
    };
    (text, opts, config)
}

#[test]
fn hops_commit_contiguous_steps_and_never_revise_them() {
    let model = model();
    let partner = generate_clip(3, 0).clip.persons[0].clone();
    assert!(partner.frames().len() > 60);
    let frames = 60;
    let j = model.latent_joints();
    let (text, opts, config) = setup(&model, 2);
    let mut reaction = OnlineReaction::new(&model, config, Some(frames)).unwrap();
    let mut rng = Rng::new(4);
    // The first decision waits for one hop of partner motion (+1 frame for the velocities).
    assert_eq!(reaction.next_partner_frames(), 9);
    // Too many or too few partner frames: an error naming the frames the hop needs.
    let err = reaction
        .hop(&prefix(&partner, 12), &text, &opts, &mut rng)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("first 9 frames") && err.contains("got 12"),
        "{err}"
    );
    let mut committed: Vec<u32> = Vec::new();
    let mut hops = 0;
    while !reaction.finished() {
        let need = reaction.next_partner_frames();
        let before = reaction.committed_steps();
        let range = reaction
            .hop(&prefix(&partner, need), &text, &opts, &mut rng)
            .unwrap();
        assert_eq!(range.start, before);
        assert!(range.end > range.start, "a hop commits something");
        let now = reaction.committed_tokens();
        assert_eq!(now.len(), range.end * j);
        // What earlier hops committed is clamped: unchanged.
        assert_eq!(&now[..committed.len()], committed.as_slice());
        committed = now.to_vec();
        hops += 1;
    }
    // 15 latent steps: the first decision commits 2 hops (4 steps), then 2 a hop, the last 1.
    assert_eq!(reaction.committed_steps(), frames / 4);
    assert_eq!(hops, 7);
    let vocab = model.config.vq.codebook_size as u32;
    assert!(committed.iter().all(|&t| t < vocab));
    let err = reaction
        .hop(&prefix(&partner, 9), &text, &opts, &mut rng)
        .unwrap_err()
        .to_string();
    assert!(err.contains("committed all"), "{err}");
}

#[test]
fn window_and_hop_are_validated() {
    let model = model();
    for (window_frames, hop_frames, field) in [
        (30, 8, "window_frames"),
        (4, 8, "window_frames"),
        (1 << 20, 8, "window_frames"),
        (32, 0, "hop_frames"),
        (32, 6, "hop_frames"),
    ] {
        let config = OnlineReactionConfig {
            window_frames,
            hop_frames,
        };
        let err = OnlineReaction::new(&model, config, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{window_frames}/{hop_frames}: {err}");
    }
    let open = OnlineReaction::new(&model, OnlineReactionConfig::default(), None).unwrap();
    assert!(!open.finished());
    assert_eq!(open.committed_steps(), 0);
}

#[test]
fn an_open_ended_reaction_runs_past_the_models_window_limit() {
    // Each hop re-encodes at most `max_frames` of the partner's history, so a run goes on
    // past it (at bounded cost) and keeps committing contiguous steps.
    let model = model();
    let limit = model.max_frames();
    let partner = symoflow_motion::testing::random_motion(11, limit + 41);
    let (text, opts, config) = setup(&model, 1);
    let mut reaction = OnlineReaction::new(&model, config, None).unwrap();
    let mut rng = Rng::new(2);
    let mut committed: Vec<u32> = Vec::new();
    while reaction.next_partner_frames() <= partner.frames().len() {
        let need = reaction.next_partner_frames();
        let range = reaction
            .hop(&prefix(&partner, need), &text, &opts, &mut rng)
            .unwrap();
        assert_eq!(range.start * model.latent_joints(), committed.len());
        assert!(
            reaction.committed_tokens().starts_with(&committed),
            "committed tokens never change"
        );
        committed = reaction.committed_tokens().to_vec();
        assert!(!reaction.finished(), "an open-ended run never finishes");
    }
    assert!(reaction.committed_steps() * 4 > limit + 32);
}

#[test]
fn a_window_encoded_from_a_shorter_history_has_the_same_tokens() {
    // What the bounded encoding of each hop relies on: a stretch that begins the encoder's
    // reach before the window gives the window the tokens of the whole history.
    use symoflow_motion::features::Canonicalisation;
    let model = model();
    let frames = model.max_frames();
    let partner = symoflow_motion::testing::random_motion(5, frames + 1);
    let frame = Canonicalisation::of_person(&partner);
    let j = model.latent_joints();
    let full = model.tokens_in_frame(&partner, &frame).unwrap();
    let window = 8; // the daemon's 32-frame window, in latent steps
    let steps = frames / 4;
    let context = model.config.vq.encoder_reach_frames().div_ceil(4);
    assert!(context > 0 && context < 16, "{context}");
    let from = steps - window - context;
    let part = model
        .tokens_in_frame(&partner.slice(from * 4, frames + 1).unwrap(), &frame)
        .unwrap();
    assert_eq!(
        &part[context * j..],
        &full[(steps - window) * j..],
        "the window's tokens with {context} steps of history before it"
    );
}

#[test]
fn anticipation_generates_the_partners_future_and_keeps_its_past() {
    use symoflow_model::online::StreamingReaction;
    let model = model();
    let partner = generate_clip(3, 0).clip.persons[0].clone();
    let j = model.latent_joints();
    let (text, opts, config) = setup(&model, 2);
    let run = |anticipate: bool| {
        let mut s = StreamingReaction::new(&model, config, 8, None)
            .unwrap()
            .with_anticipation(anticipate);
        for f in &partner.frames()[..41] {
            s.push_partner(*f);
        }
        let mut rng = Rng::new(9);
        let mut last = None;
        while s.ready() {
            last = Some(s.hop(&text, &opts, &mut rng).unwrap());
        }
        last.unwrap()
    };
    let causal = run(false);
    let ahead = run(true);
    assert_eq!(causal.window, ahead.window);
    assert_eq!(causal.now, ahead.now);
    let known = (causal.now - causal.window.start) * j;
    // The partner's known steps are the same tokens in both modes.
    assert_eq!(
        causal.partner_tokens[..known],
        ahead.partner_tokens[..known]
    );
    // Causal holds the last known step; anticipation generates the steps after it.
    let held = &causal.partner_tokens[known - j..known];
    for row in causal.partner_tokens[known..].chunks(j) {
        assert_eq!(row, held);
    }
    let generated = ahead.partner_tokens[known..]
        .chunks(j)
        .filter(|row| *row != held)
        .count();
    assert!(
        generated > 0,
        "anticipation held the partner like causal mode"
    );
    // Every generated token is a codebook entry.
    let vocab = model.vq.codebook_size() as u32;
    assert!(ahead.partner_tokens.iter().all(|&t| t < vocab));
}

/// The partner's pose at frame `k` in the reaction's frame, held over `n` frames, as the
/// contact guidance compares it.
fn held_partner(
    partner: &Motion,
    k: usize,
    frame: &symoflow_motion::features::Canonicalisation,
    n: usize,
) -> Vec<symoflow_motion::features::Feature262> {
    let upto = prefix(partner, k + 1);
    let f = symoflow_motion::features::encode_in_frame(&upto, frame).unwrap();
    vec![*f.last().unwrap(); n]
}

#[test]
fn contact_guidance_keeps_the_infill_that_reaches_the_partner() {
    use symoflow_model::eval::motion::reach;
    use symoflow_model::online::StreamingReaction;
    let model = model();
    let partner = generate_clip(3, 0).clip.persons[0].clone();
    let (text, opts, config) = setup(&model, 2);
    let handshake = "Two people shake hands.";
    let run = |caption: &str, candidates: usize| {
        let mut s = StreamingReaction::new(&model, config, 0, Some(40))
            .unwrap()
            .with_contact_guidance(caption, candidates);
        let mut rng = Rng::new(5);
        let mut hops = Vec::new();
        for f in &partner.frames()[..41] {
            s.push_partner(*f);
            while s.ready() {
                hops.push(s.hop(&text, &opts, &mut rng).unwrap());
            }
        }
        (s.contact_candidates(), s.canonical_frame().unwrap(), hops)
    };
    // No touch asked for: one infill a hop, whatever K, the same draws as without guidance.
    let (k, _, plain) = run("One person waves, and the other waves back.", 4);
    assert_eq!(k, 1);
    let (_, _, unguided) = run(handshake, 1);
    assert!(plain.iter().all(|h| h.candidates == 1 && h.reach.is_none()));
    assert!(
        unguided
            .iter()
            .all(|h| h.candidates == 1 && h.reach.is_none())
    );
    // A handshake: 4 infills a hop; the kept one's reach is what its committed steps measure
    // against the partner's newest pose, and never worse than the unguided first draw (the
    // same random state draws it).
    let (k, frame, guided) = run(handshake, 4);
    assert_eq!(k, 4);
    assert_eq!(guided.len(), unguided.len());
    let measure = |h: &symoflow_model::online::HopResult| {
        let d = 4;
        let (f0, f1) = (
            (h.committed.start.max(h.window.start) - h.window.start) * d,
            (h.committed.end - h.window.start) * d,
        );
        let feats = model.decode_features(&h.tokens).unwrap();
        let held = held_partner(&partner, h.now * d, &frame, f1 - f0);
        reach(
            symoflow_model::eval::motion::ContactKind::Hands,
            handshake,
            &held,
            &feats[f0..f1],
        )
        .unwrap()
    };
    for h in &guided {
        assert_eq!(h.candidates, 4);
        let kept = h.reach.expect("a reach per guided hop");
        let again = measure(h);
        assert!(
            (kept.closest_m - again.closest_m).abs() < 1e-4,
            "{kept:?} vs {again:?}"
        );
    }
    let first = measure(&unguided[0]);
    let kept = guided[0].reach.unwrap();
    assert!(kept.cost() <= first.cost() + 1e-6, "{kept:?} vs {first:?}");
    assert_eq!(guided[0].committed, unguided[0].committed);
}
