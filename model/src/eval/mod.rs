//! Evaluation of interaction models with the InterGen protocol.
//!
//! - [`evaluator`]: the project's InterCLIP-design evaluator ([`Evaluator`]): a contrastive
//!   motion encoder over both persons' features and a frozen text encoder with a learned
//!   adapter, trained with the symmetric CLIP loss ([`train_evaluator`]) on a dataset in the
//!   InterHuman layout; [`Evaluator::embed_motions`] / [`Evaluator::embed_texts`] give the
//!   unit embeddings the metrics score, [`Evaluator::ground_truth_quality`] the evaluator's
//!   own retrieval accuracy (ground truth against ground truth).
//! - [`metrics`]: R-precision top-1/2/3 and MM-Dist within batches of 96 (drop last), FID
//!   and Diversity on embeddings scaled by 6 (the module doc says exactly where), InterGen's
//!   MultiModality (not InterMask's 3x), intervals `mean +- 1.96 std / sqrt(n)` over 20
//!   replications, all deterministic per seed.
//! - [`protocol`]: the protocol as one call: a split's clips ([`load_items`]), a task's
//!   generated sets ([`EvalGenerator`]; the online reaction runs the daemon's
//!   `StreamingReaction` with its [`OnlineSettings`]), and the ground-truth and model rows over
//!   the replications ([`run_protocol`]). `symoflow eval` is a shell over it.
//! - [`motion`]: what the robot would execute, in joint positions: jitter (acceleration,
//!   jerk, token-boundary ratio), foot skating, interpenetration of the two bodies, contact on
//!   the captions that ask for touch; the protocol adds a VQ round-trip row.
//! - [`export`]: a generated set in the InterGen contract (`.npz` with `m1`, `m2`
//!   `(N, T, 262)`, `lens`, `texts`), for scoring with the official evaluator elsewhere.
//!
//! The official InterCLIP checkpoint and CLIP cannot be obtained offline, so numbers from
//! this evaluator are comparable between models it scores, not with published tables.
//! Errors are [`EvalError`]: too few samples, NaN/inf, mismatched widths or counts are
//! reported with what was wrong, never a panic.

mod error;
pub mod evaluator;
pub mod export;
pub mod metrics;
pub mod motion;
pub mod protocol;

pub use error::EvalError;
pub use evaluator::{
    EVALUATOR_CHECKPOINT_KIND, EVALUATOR_FILE, EVALUATOR_PRESETS, EvalClip, Evaluator,
    EvaluatorConfig, EvaluatorStep, EvaluatorTrainOptions, EvaluatorTrainSummary,
    GroundTruthQuality, MotionPair, train_evaluator,
};
pub use export::{ExportSample, ExportSummary, write_intergen_npz};
pub use metrics::{
    Interval, MatchingScores, MetricSummary, MetricValues, Protocol, ReplicationInput, Retrieval,
    diversity, fid, matching_scores, multimodality, score_replication,
};
pub use motion::{
    ContactKind, MotionReference, MotionSummary, MotionValues, Reach, contact_kind, motion_values,
    reach,
};
pub use protocol::{
    EvalGenerator, EvalItem, EvalTask, OnlineSettings, ProtocolOptions, ProtocolOutcome,
    load_items, online_reaction_tokens, run_protocol,
};
