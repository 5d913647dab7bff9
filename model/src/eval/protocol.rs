//! The evaluation protocol as one library call: a split's clips ([`load_items`]), the set a
//! task generates from them ([`EvalGenerator`]), and the table's two rows scored over the
//! replications ([`run_protocol`]): ground truth against itself, then the model's generated
//! sets. `symoflow eval` only parses flags and writes the report.
//!
//! The online-reaction task runs the daemon's engine code: an
//! [`OnlineEngine`](crate::online::OnlineEngine) fed the partner's frames one at a time as
//! they become known, a hop whenever it is ready, with the daemon's window, hop, horizon, mode
//! and fixed-base rule ([`OnlineSettings`]). Person 2 is scored as the robot executes it: each
//! hop's committed steps as the engine holds them (re-encoded from the pinned motion on a
//! fixed base), decoded at the end.

use std::path::Path;

use serde::Serialize;
use symoflow_motion::features::{Feature262, encode_pair};
use symoflow_motion::interhuman::{InterHumanDir, Split};
use symoflow_motion::rng::Rng;
use symoflow_motion::{InteractionClip, Motion};

use super::error::EvalError;
use super::evaluator::{Evaluator, MotionPair};
use super::metrics::{
    MetricSummary, MetricValues, Protocol, ReplicationInput, choose_distinct, evaluate_fixed,
    score_replication,
};
use super::motion::{MotionReference, MotionSummary, MotionValues, motion_values};
use crate::config::VqVaeConfig;
use crate::error::ModelError;
use crate::flow::SamplerOptions;
use crate::online::{
    HOP_FRAMES, OnlineEngine, OnlineReactionConfig, RootPin, StreamingReaction, WINDOW_FRAMES,
};
use crate::pipeline::{GeneratedPair, SymoflowModel};
use crate::text::TextEncoder;

/// What the model generates for each clip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EvalTask {
    /// Both persons from the clip's first caption.
    Interaction,
    /// Person 2 given person 1's whole ground truth (known in advance).
    Reaction,
    /// Person 2 generated causally as the daemon does: a sliding window, the partner known
    /// only up to now, the already committed tokens clamped.
    OnlineReaction,
}

impl EvalTask {
    pub fn name(self) -> &'static str {
        match self {
            EvalTask::Interaction => "interaction",
            EvalTask::Reaction => "reaction",
            EvalTask::OnlineReaction => "online-reaction",
        }
    }
}

/// One clip of the split, ready to generate from and to score.
#[derive(Debug, Clone)]
pub struct EvalItem {
    pub clip: InteractionClip,
    /// The caption generated from (the clip's first).
    pub caption: String,
    /// Frames generated (and of ground truth scored): the clip's feature frames rounded down
    /// to a multiple of 4, at most the model's limit.
    pub frames: usize,
    /// Both persons' ground-truth features, `frames` each.
    pub ground_truth: [Vec<Feature262>; 2],
}

/// The clips of `split` in the InterHuman folder `data`, each cut to at most `max_frames`
/// (the model's limit).
pub fn load_items(
    data: &Path,
    split: Split,
    max_frames: usize,
) -> Result<Vec<EvalItem>, EvalError> {
    let dir = InterHumanDir::new(data);
    let ids = dir.split_ids(split).map_err(|e| EvalError::Stage {
        what: format!("reading the {} split of {}", split.name(), data.display()),
        source: Box::new(e.into()),
    })?;
    if ids.is_empty() {
        return Err(ModelError::DatasetContent {
            path: data.join(split.file_name()),
            reason: format!("the {} split lists no clips", split.name()),
        }
        .into());
    }
    let d = VqVaeConfig::TIME_DOWNSAMPLE;
    let mut items = Vec::with_capacity(ids.len());
    for id in &ids {
        let in_clip = |action: &'static str| {
            move |e: EvalError| EvalError::Clip {
                action,
                clip: id.clone(),
                source: Box::new(e),
            }
        };
        let clip = dir
            .read_clip(id)
            .map_err(|e| in_clip("reading")(e.into()))?;
        let Some(caption) = clip.captions.first().cloned() else {
            return Err(ModelError::DatasetContent {
                path: dir.annot_path(id),
                reason: format!("clip '{id}' has no caption"),
            }
            .into());
        };
        let pf = encode_pair(&clip).map_err(|e| in_clip("encoding")(e.into()))?;
        let frames = (pf.person1.len() / d * d).min(max_frames / d * d);
        if frames == 0 {
            return Err(ModelError::DatasetContent {
                path: data.to_path_buf(),
                reason: format!(
                    "clip '{id}' has {} frames; generating needs at least {}",
                    clip.persons[0].frames().len(),
                    d + 1
                ),
            }
            .into());
        }
        let mut p1 = pf.person1;
        let mut p2 = pf.person2;
        p1.truncate(frames);
        p2.truncate(frames);
        items.push(EvalItem {
            clip,
            caption,
            frames,
            ground_truth: [p1, p2],
        });
    }
    Ok(items)
}

/// The online reaction's settings, as the daemon's `[model]` section names them: sliding
/// window, hop and horizon of estimates in frames (multiples of 4), and the mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct OnlineSettings {
    pub window_frames: usize,
    pub hop_frames: usize,
    /// Estimated frames past each hop's committed ones (0: none; scores do not see them, but
    /// the next window starts from them).
    pub horizon_frames: usize,
    /// Generate the partner's unknown future inside the window too, instead of holding its
    /// last known step.
    pub anticipation: bool,
    /// A fixed-base robot's rule (the daemon's `robot.mode = "upper_body"`): the reaction's
    /// root pinned where it starts, the executed past re-encoded from the pinned frames
    /// ([`crate::online::OnlineEngine`]); scored is the pinned reaction.
    pub pin_root: bool,
    /// Infills per hop on captions asking for touch, the one reaching the partner's newest
    /// pose kept ([`StreamingReaction::with_contact_guidance`]; 1 = off).
    pub contact_candidates: usize,
}

impl Default for OnlineSettings {
    /// The protocol's defaults (the model README's table): window 64, hop 8, no horizon,
    /// causal.
    fn default() -> Self {
        Self {
            window_frames: WINDOW_FRAMES,
            hop_frames: HOP_FRAMES,
            horizon_frames: 0,
            anticipation: false,
            pin_root: false,
            contact_candidates: 1,
        }
    }
}

impl OnlineSettings {
    pub fn config(&self) -> OnlineReactionConfig {
        OnlineReactionConfig {
            window_frames: self.window_frames,
            hop_frames: self.hop_frames,
        }
    }

    /// The streaming reaction the daemon's engine builds from these settings, stopping at
    /// `limit_frames` (a clip of known length). Catch-up is on as in the daemon; fed one
    /// frame at a time with a hop whenever ready, no hop here is ever behind, so it never
    /// changes a decision.
    pub fn stream<'m>(
        &self,
        model: &'m SymoflowModel,
        limit_frames: Option<usize>,
    ) -> Result<StreamingReaction<'m>, ModelError> {
        Ok(
            StreamingReaction::new(model, self.config(), self.horizon_frames, limit_frames)?
                .with_catch_up(true)
                .with_anticipation(self.anticipation),
        )
    }

    /// Whether `model` can run these settings: the checks of [`StreamingReaction::new`]
    /// (`InvalidConfig` naming `window_frames`, `hop_frames` or `horizon_frames`).
    pub fn validate(&self, model: &SymoflowModel) -> Result<(), ModelError> {
        self.stream(model, None).map(|_| ())
    }
}

/// The robot's committed tokens (`frames / 4 x latent_joints`) of an online reaction to
/// `partner`, run by the daemon's engine code ([`OnlineEngine`]): the partner's frames pushed
/// one at a time, a hop whenever enough have arrived, each hop decoded, and its committed
/// steps taken as the engine holds them (re-encoded from the pinned motion under
/// `pin_root`). `caption` (the text `text` embeds) decides the contact guidance. `partner`
/// needs at least `frames + 1` frames.
#[allow(clippy::too_many_arguments)]
pub fn online_reaction_tokens(
    model: &SymoflowModel,
    settings: &OnlineSettings,
    partner: &Motion,
    frames: usize,
    text: &[f32],
    caption: &str,
    options: &SamplerOptions,
    rng: &mut Rng,
) -> Result<Vec<u32>, ModelError> {
    let pin = if settings.pin_root {
        RootPin::AtFirst
    } else {
        RootPin::Free
    };
    let stream = settings
        .stream(model, Some(frames))?
        .with_contact_guidance(caption, settings.contact_candidates);
    let mut engine = OnlineEngine::new(stream, pin);
    let j = model.latent_joints();
    let mut own = Vec::with_capacity(frames / VqVaeConfig::TIME_DOWNSAMPLE * j);
    for f in partner.frames() {
        if engine.finished() {
            break;
        }
        engine.push_partner(*f);
        while engine.ready() {
            let hop = engine.hop(text, options, rng)?;
            own.extend_from_slice(&hop.committed_tokens);
        }
    }
    if !engine.finished() {
        return Err(ModelError::ShapeMismatch {
            what: "partner frames of an online reaction",
            expected: engine.stream().next_partner_frames(),
            got: partner.frames().len(),
        });
    }
    Ok(own)
}

/// Generates a task's motions for the items of a split.
#[derive(Debug)]
pub struct EvalGenerator<'a> {
    model: &'a SymoflowModel,
    items: &'a [EvalItem],
    task: EvalTask,
    options: SamplerOptions,
    online: OnlineSettings,
    /// Reaction candidates per clip on captions asking for touch (best-of-N contact guidance,
    /// [`SymoflowModel::generate_reaction_reaching`]; 1 = off).
    contact_candidates: usize,
    /// Per item, the model's text embedding of its caption.
    texts: Vec<Vec<f32>>,
}

impl<'a> EvalGenerator<'a> {
    /// Checks the sampler options (and, for the online task, `online` against the model) and
    /// embeds the items' captions with `encoder` (the one the model was trained with).
    pub fn new(
        model: &'a SymoflowModel,
        items: &'a [EvalItem],
        task: EvalTask,
        options: SamplerOptions,
        online: OnlineSettings,
        encoder: &dyn TextEncoder,
    ) -> Result<Self, EvalError> {
        options.validate()?;
        if task == EvalTask::OnlineReaction {
            online.validate(model)?;
        }
        let captions: Vec<&str> = items.iter().map(|i| i.caption.as_str()).collect();
        let texts = encoder.embed(&captions).map_err(|e| EvalError::Stage {
            what: "embedding the captions with the model's text encoder".into(),
            source: Box::new(e.into()),
        })?;
        if texts.len() != items.len() {
            return Err(EvalError::CountMismatch {
                what: "captions and the model's text embeddings",
                left: items.len(),
                right: texts.len(),
            });
        }
        Ok(Self {
            model,
            items,
            task,
            options,
            online,
            contact_candidates: 1,
            texts,
        })
    }

    /// Samples `candidates` reactions on clips whose caption asks for touch and keeps the one
    /// reaching the partner closest (the reaction task), or as many infills per hop, keeping
    /// the one reaching the partner's newest pose (the online reaction); 1 = off.
    /// `InvalidOption` for 0 or the interaction task.
    pub fn with_contact_candidates(mut self, candidates: usize) -> Result<Self, EvalError> {
        if candidates == 0 || (candidates > 1 && self.task == EvalTask::Interaction) {
            return Err(EvalError::InvalidOption {
                field: "contact_candidates",
                reason: format!(
                    "{candidates} for the {} task: at least 1, and above 1 only for the reaction tasks",
                    self.task.name()
                ),
            });
        }
        self.contact_candidates = candidates;
        self.online.contact_candidates = candidates;
        Ok(self)
    }

    pub fn items(&self) -> &'a [EvalItem] {
        self.items
    }

    pub fn task(&self) -> EvalTask {
        self.task
    }

    pub fn options(&self) -> &SamplerOptions {
        &self.options
    }

    pub fn online(&self) -> &OnlineSettings {
        &self.online
    }

    /// `samples` generations for item `index` (both persons' features, its `frames` each),
    /// deterministic per `seed`.
    pub fn generate(
        &self,
        index: usize,
        samples: usize,
        seed: u64,
    ) -> Result<Vec<[Vec<Feature262>; 2]>, EvalError> {
        let (Some(item), Some(text)) = (self.items.get(index), self.texts.get(index)) else {
            return Err(EvalError::InvalidOption {
                field: "index",
                reason: format!("item {index} of {}", self.items.len()),
            });
        };
        let in_clip = |action: &'static str| {
            move |e: ModelError| EvalError::Clip {
                action,
                clip: item.clip.id.clone(),
                source: Box::new(e.into()),
            }
        };
        let m = self.model;
        let pairs: Vec<[Vec<Feature262>; 2]> = match self.task {
            EvalTask::Reaction if self.contact_candidates > 1 => (0..samples)
                .map(|k| {
                    let seed = if samples == 1 {
                        seed
                    } else {
                        Rng::derive(seed, k as u64).next_u64()
                    };
                    m.generate_reaction_reaching(
                        &item.clip.persons[0],
                        text,
                        &item.caption,
                        item.frames,
                        self.contact_candidates,
                        &self.options,
                        seed,
                    )
                    .map(|(p, _)| p.features)
                })
                .collect::<Result<_, _>>()
                .map_err(in_clip("generating for"))?,
            EvalTask::Interaction | EvalTask::Reaction => {
                let r = if self.task == EvalTask::Interaction {
                    m.generate_interaction(text, item.frames, samples, &self.options, seed)
                } else {
                    m.generate_reaction(
                        &item.clip.persons[0],
                        text,
                        item.frames,
                        samples,
                        &self.options,
                        seed,
                    )
                };
                let pairs: Vec<GeneratedPair> = r.map_err(in_clip("generating for"))?;
                pairs.into_iter().map(|p| p.features).collect()
            }
            EvalTask::OnlineReaction => (0..samples)
                .map(|k| {
                    let mut rng = Rng::derive(seed, k as u64);
                    self.online_reaction(item, text, &mut rng)
                })
                .collect::<Result<_, _>>()
                .map_err(in_clip("online reaction to"))?,
        };
        if pairs.len() != samples {
            return Err(EvalError::CountMismatch {
                what: "samples asked of the model and returned",
                left: samples,
                right: pairs.len(),
            });
        }
        Ok(pairs)
    }

    /// Item `index`'s ground truth through the VQ-VAE and back (each person's features
    /// encoded to tokens and decoded): what the decoder alone does to real motion.
    pub fn round_trip(&self, index: usize) -> Result<[Vec<Feature262>; 2], EvalError> {
        let Some(item) = self.items.get(index) else {
            return Err(EvalError::InvalidOption {
                field: "index",
                reason: format!("item {index} of {}", self.items.len()),
            });
        };
        let m = self.model;
        let one = |f: &[Feature262]| -> Result<Vec<Feature262>, ModelError> {
            let tokens = m.encode_tokens(&m.normalise(f))?;
            m.decode_features(&tokens)
        };
        let pair =
            (|| Ok::<_, ModelError>([one(&item.ground_truth[0])?, one(&item.ground_truth[1])?]))()
                .map_err(|e| EvalError::Clip {
                    action: "VQ round trip of",
                    clip: item.clip.id.clone(),
                    source: Box::new(e.into()),
                })?;
        Ok(pair)
    }

    /// Whether person 1 of this task's pairs stands for a given partner (the reaction tasks),
    /// so that contact and interpenetration are measured against the real partner.
    pub fn partner_is_given(&self) -> bool {
        self.task != EvalTask::Interaction
    }

    fn online_reaction(
        &self,
        item: &EvalItem,
        text: &[f32],
        rng: &mut Rng,
    ) -> Result<[Vec<Feature262>; 2], ModelError> {
        let m = self.model;
        let partner = &item.clip.persons[0];
        let own = online_reaction_tokens(
            m,
            &self.online,
            partner,
            item.frames,
            text,
            &item.caption,
            &self.options,
            rng,
        )?;
        // Person 1 as the VQ-VAE reconstructs the whole partner, as in the offline reaction.
        let (partner_all, _) = m.partner_tokens(partner, item.frames)?;
        let f1 = m.decode_features(&partner_all)?;
        let f2 = m.decode_features(&own)?;
        Ok([f1, f2])
    }
}

/// The protocol's sizes: the scoring [`Protocol`] and how the generated sets are made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProtocolOptions {
    pub protocol: Protocol,
    /// MultiModality texts (capped at the clips; 0 skips the metric).
    pub mm_texts: usize,
    /// Generations per MultiModality text.
    pub mm_generations: usize,
    /// Generate one set and re-score it in every replication (the interval then omits the
    /// generation's randomness).
    pub generate_once: bool,
}

impl ProtocolOptions {
    /// MultiModality texts scored for `clips` clips.
    pub fn mm_texts_for(&self, clips: usize) -> usize {
        self.mm_texts.min(clips)
    }

    /// Motions [`run_protocol`] generates for `clips` clips (the progress callback's total).
    pub fn generations(&self, clips: usize) -> usize {
        let sets = if self.generate_once {
            1
        } else {
            self.protocol.replications
        };
        sets * (clips + self.mm_texts_for(clips) * self.mm_generations)
    }
}

/// The table's rows and the first generated set.
#[derive(Debug, Clone)]
pub struct ProtocolOutcome {
    /// Ground truth scored against itself (no MultiModality).
    pub ground_truth: MetricSummary,
    pub ground_truth_motion: MotionSummary,
    /// Ground truth through the VQ-VAE and back, scored like a generated set.
    pub round_trip: MetricSummary,
    pub round_trip_motion: MotionSummary,
    /// The model's generated sets.
    pub model: MetricSummary,
    pub model_motion: MotionSummary,
    /// The first replication's generated set, in item order (for an export).
    pub first_set: Vec<[Vec<Feature262>; 2]>,
    /// MultiModality texts scored (`mm_texts` capped at the clips).
    pub mm_texts: usize,
}

fn embed_pairs(
    evaluator: &Evaluator,
    pairs: &[[Vec<Feature262>; 2]],
) -> Result<Vec<Vec<f32>>, EvalError> {
    let refs: Vec<MotionPair<'_>> = pairs
        .iter()
        .map(|p| MotionPair {
            person1: &p[0],
            person2: &p[1],
        })
        .collect();
    evaluator
        .embed_motions(&refs)
        .map_err(|e| EvalError::Stage {
            what: "embedding motions with the evaluator".into(),
            source: Box::new(e),
        })
}

/// One generated set reused across replications under `generate_once`: its motion
/// embeddings and, when MultiModality is scored, the groups of generations per text.
type ScoredSet = (Vec<Vec<f32>>, Option<Vec<Vec<Vec<f32>>>>);

/// Scores the ground-truth row, then the model's row over `options.protocol.replications`
/// replications, each generating a fresh set (one set under `generate_once`) with
/// `generator`, embedding it with `evaluator` (captions embedded with `eval_encoder`, the
/// evaluator's text encoder) and scoring it with [`score_replication`]. `progress` is called
/// with the motions generated so far (of [`ProtocolOptions::generations`]).
pub fn run_protocol(
    generator: &EvalGenerator<'_>,
    evaluator: &Evaluator,
    eval_encoder: &dyn TextEncoder,
    options: &ProtocolOptions,
    progress: &mut dyn FnMut(usize),
) -> Result<ProtocolOutcome, EvalError> {
    let protocol = &options.protocol;
    let items = generator.items();
    let n = items.len();
    let captions: Vec<&str> = items.iter().map(|i| i.caption.as_str()).collect();
    let texts = evaluator
        .embed_texts(eval_encoder, &captions)
        .map_err(|e| EvalError::Stage {
            what: "embedding the captions with the evaluator".into(),
            source: Box::new(e),
        })?;
    let gt_pairs: Vec<[Vec<Feature262>; 2]> =
        items.iter().map(|i| i.ground_truth.clone()).collect();
    let reference_emb = embed_pairs(evaluator, &gt_pairs)?;
    let ground_truth = evaluate_fixed(
        &ReplicationInput {
            reference: &reference_emb,
            texts: &texts,
            motions: &reference_emb,
            multimodality: None,
        },
        protocol,
    )
    .map_err(|e| EvalError::Scoring {
        row: "ground-truth",
        replication: None,
        source: Box::new(e),
    })?;

    let truth = |e: EvalError| EvalError::Stage {
        what: "measuring the ground truth's motion".into(),
        source: Box::new(e),
    };
    let reference = MotionReference::new(
        &items
            .iter()
            .map(|i| {
                (
                    i.caption.clone(),
                    i.clip.fps(),
                    [i.ground_truth[0].as_slice(), i.ground_truth[1].as_slice()],
                )
            })
            .collect::<Vec<_>>(),
    )
    .map_err(truth)?;
    let gt_motion = motion_values(&gt_pairs, None, &reference).map_err(truth)?;
    let partners: Vec<&[Feature262]> = items.iter().map(|i| i.ground_truth[0].as_slice()).collect();
    let partners = generator.partner_is_given().then_some(partners.as_slice());
    let measure = |set: &[[Vec<Feature262>; 2]], row: &str| -> Result<MotionValues, EvalError> {
        motion_values(set, partners, &reference).map_err(|e| EvalError::Stage {
            what: format!("measuring the motion of the {row} row"),
            source: Box::new(e),
        })
    };

    let round_trip_set: Vec<[Vec<Feature262>; 2]> = (0..n)
        .map(|i| generator.round_trip(i))
        .collect::<Result<_, _>>()?;
    let round_trip_emb = embed_pairs(evaluator, &round_trip_set)?;
    let round_trip = evaluate_fixed(
        &ReplicationInput {
            reference: &reference_emb,
            texts: &texts,
            motions: &round_trip_emb,
            multimodality: None,
        },
        protocol,
    )
    .map_err(|e| EvalError::Scoring {
        row: "VQ round trip",
        replication: None,
        source: Box::new(e),
    })?;
    let round_trip_motion = measure(&round_trip_set, "VQ round trip")?;

    let mm_texts = options.mm_texts_for(n);
    let mut motion: Vec<MotionValues> = Vec::with_capacity(protocol.replications);
    let mut done = 0;
    let mut values: Vec<MetricValues> = Vec::with_capacity(protocol.replications);
    let mut first_set: Option<Vec<[Vec<Feature262>; 2]>> = None;
    let mut fixed: Option<ScoredSet> = None;
    for rep in 0..protocol.replications {
        let scored = match fixed.take() {
            Some(s) if options.generate_once => s,
            _ => {
                let mut rng = Rng::derive(protocol.seed ^ 0x5eed_e7a1, rep as u64);
                let mut set = Vec::with_capacity(n);
                for i in 0..n {
                    let mut g = generator.generate(i, 1, rng.next_u64())?;
                    set.extend(g.pop());
                    done += 1;
                    progress(done);
                }
                let emb = embed_pairs(evaluator, &set)?;
                motion.push(measure(&set, "model's")?);
                let mm = if mm_texts > 0 {
                    let order = choose_distinct(n, mm_texts, &mut rng);
                    let mut groups = Vec::with_capacity(mm_texts);
                    for &i in &order {
                        let gen_pairs =
                            generator.generate(i, options.mm_generations, rng.next_u64())?;
                        groups.push(embed_pairs(evaluator, &gen_pairs)?);
                        done += options.mm_generations;
                        progress(done);
                    }
                    Some(groups)
                } else {
                    None
                };
                if first_set.is_none() {
                    first_set = Some(set);
                }
                (emb, mm)
            }
        };
        if motion.len() < values.len() + 1
            && let Some(last) = motion.last().copied()
        {
            // A re-scored set (--generate-once) measures the same.
            motion.push(last);
        }
        let v = score_replication(
            &ReplicationInput {
                reference: &reference_emb,
                texts: &texts,
                motions: &scored.0,
                multimodality: scored.1.as_deref(),
            },
            protocol,
            rep,
        )
        .map_err(|e| EvalError::Scoring {
            row: "model's",
            replication: Some(rep),
            source: Box::new(e),
        })?;
        values.push(v);
        fixed = Some(scored);
    }
    let model = MetricSummary::of(&values).map_err(|e| EvalError::Stage {
        what: "summarising the replications".into(),
        source: Box::new(e),
    })?;
    let summarise = |values: &[MotionValues], row: &str| {
        MotionSummary::of(values, &gt_motion).map_err(|e| EvalError::Stage {
            what: format!("summarising the motion of the {row} row"),
            source: Box::new(e),
        })
    };
    Ok(ProtocolOutcome {
        ground_truth,
        ground_truth_motion: summarise(&[gt_motion], "ground-truth")?,
        round_trip,
        round_trip_motion: summarise(&[round_trip_motion], "VQ round trip")?,
        model_motion: summarise(&motion, "model's")?,
        model,
        first_set: first_set.unwrap_or_default(),
        mm_texts,
    })
}
