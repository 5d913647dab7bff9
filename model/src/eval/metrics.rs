//! The five interaction metrics exactly as InterGen's `tools/eval.py` and `utils/metrics.py`
//! compute them, as pure functions over evaluator embeddings (rows of `f32`, math in `f64`).
//!
//! # Where the factor 6 applies
//! InterGen multiplies motion embeddings by `emb_scale = 6` inside two functions only:
//! - [`fid`]: in `calculate_activation_statistics`, before the mean and the covariance, for
//!   both sets (so FID is 36 times the FID of the raw embeddings);
//! - [`diversity`]: in `calculate_diversity`, which then also halves the difference, so the
//!   diversity is the mean of `|6 a - 6 b| / 2 = 3 |a - b|` over the random pairs.
//!
//! R-precision and MM-Dist ([`matching_scores`]) and MultiModality ([`multimodality`]) use
//! the embeddings as the evaluator returns them, without the factor.
//!
//! # MultiModality scale
//! [`multimodality`] is InterGen's: the plain mean distance `|a - b|` of unscaled embeddings.
//! InterMask's copy of the protocol multiplies it by a further 3 (the diversity's `6 / 2`);
//! its MultiModality numbers are 3 times these and must not be compared with them.
//!
//! # Batches
//! R-precision and MM-Dist are computed within consecutive batches of [`R_PRECISION_BATCH`]
//! (96) pairs, the last incomplete batch dropped, as the paper and `model.md` state. (The
//! released code fixes `batch_size = 96` in `tools/eval.py` but its loaders in
//! `datasets/evaluator.py` batch `batch_size * 3`; the batch is a parameter here so either
//! can be reproduced.) In InterGen the FID and diversity of a set use the same drop-last
//! embeddings; so does [`score_replication`]. InterGen asserts more samples than diversity
//! pairs; [`diversity`] needs at least as many (what drawing without replacement needs).
//!
//! # Determinism
//! Every random choice (the shuffle that forms the batches, the pairs of the diversity and
//! the MultiModality) comes from a [`symoflow_motion::rng::Rng`], so a seed fixes the result.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};
use symoflow_motion::rng::Rng;

use super::error::EvalError;

/// Pairs per R-precision / MM-Dist batch.
pub const R_PRECISION_BATCH: usize = 96;
/// InterGen's `emb_scale`, applied in [`fid`] and [`diversity`] only.
pub const EMBEDDING_SCALE: f64 = 6.0;
/// Random pairs of the diversity.
pub const DIVERSITY_PAIRS: usize = 300;
/// Texts of the MultiModality set.
pub const MULTIMODALITY_TEXTS: usize = 100;
/// Generations per MultiModality text.
pub const MULTIMODALITY_GENERATIONS: usize = 30;
/// Random pairs per MultiModality text.
pub const MULTIMODALITY_PAIRS: usize = 10;
/// Replications of the whole evaluation.
pub const REPLICATIONS: usize = 20;
/// The `z` of the 95% interval `mean +- 1.96 std / sqrt(n)`.
pub const CONFIDENCE_Z: f64 = 1.96;

/// Which side is ranked in R-precision.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Retrieval {
    /// InterGen's: `dist(text_i, motion_j)` sorted along `j`; a hit when motion `i` is among
    /// the `k` motions nearest to text `i`.
    #[default]
    TextToMotion,
    /// The transpose: a hit when text `i` is among the `k` texts nearest to motion `i`.
    MotionToText,
}

/// Check that every row has the same width, at least `need` rows, and only finite numbers;
/// returns the width.
fn check_rows(what: &'static str, rows: &[Vec<f32>], need: usize) -> Result<usize, EvalError> {
    if rows.len() < need.max(1) {
        return Err(EvalError::TooFewSamples {
            what,
            need: need.max(1),
            got: rows.len(),
        });
    }
    let dim = rows[0].len();
    if dim == 0 {
        return Err(EvalError::DimMismatch {
            what,
            index: 0,
            expected: 1,
            got: 0,
        });
    }
    for (index, r) in rows.iter().enumerate() {
        if r.len() != dim {
            return Err(EvalError::DimMismatch {
                what,
                index,
                expected: dim,
                got: r.len(),
            });
        }
        if r.iter().any(|v| !v.is_finite()) {
            return Err(EvalError::NonFinite { what, index });
        }
    }
    Ok(dim)
}

fn distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// R-precision top-1/2/3 and MM-Dist of one set of (text, motion) pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MatchingScores {
    /// Fraction of pairs whose partner ranks in the top 1, 2, 3 of its batch.
    pub r_precision: [f64; 3],
    /// Mean distance between a text's and its motion's embedding.
    pub mm_dist: f64,
    /// Pairs scored (full batches only).
    pub samples: usize,
    pub batches: usize,
}

/// R-precision and MM-Dist over consecutive batches of `batch` pairs (the last incomplete
/// batch dropped). `texts[i]` describes `motions[i]`.
///
/// Ranks follow a stable sort of the distances (as `np.argsort` on distinct values): a
/// candidate at exactly the partner's distance outranks it only when it comes first.
pub fn matching_scores(
    texts: &[Vec<f32>],
    motions: &[Vec<f32>],
    batch: usize,
    retrieval: Retrieval,
) -> Result<MatchingScores, EvalError> {
    if batch == 0 {
        return Err(EvalError::InvalidOption {
            field: "batch",
            reason: "must be at least 1".into(),
        });
    }
    if texts.len() != motions.len() {
        return Err(EvalError::CountMismatch {
            what: "text and motion embeddings",
            left: texts.len(),
            right: motions.len(),
        });
    }
    let dt = check_rows("R-precision text embeddings", texts, batch)?;
    let dm = check_rows("R-precision motion embeddings", motions, batch)?;
    if dt != dm {
        return Err(EvalError::DimMismatch {
            what: "motion embeddings (vs text embeddings)",
            index: 0,
            expected: dt,
            got: dm,
        });
    }
    let batches = texts.len() / batch;
    let mut hits = [0usize; 3];
    let mut mm_sum = 0.0f64;
    let mut dist = vec![0.0f64; batch * batch];
    for b in 0..batches {
        let t = &texts[b * batch..(b + 1) * batch];
        let m = &motions[b * batch..(b + 1) * batch];
        for i in 0..batch {
            for j in 0..batch {
                dist[i * batch + j] = distance(&t[i], &m[j]);
            }
        }
        for i in 0..batch {
            mm_sum += dist[i * batch + i];
            let row = |j: usize| match retrieval {
                Retrieval::TextToMotion => dist[i * batch + j],
                Retrieval::MotionToText => dist[j * batch + i],
            };
            let own = row(i);
            let rank = (0..batch)
                .filter(|&j| j != i && (row(j) < own || (row(j) == own && j < i)))
                .count();
            for (k, h) in hits.iter_mut().enumerate() {
                if rank <= k {
                    *h += 1;
                }
            }
        }
    }
    let n = (batches * batch) as f64;
    Ok(MatchingScores {
        r_precision: hits.map(|h| h as f64 / n),
        mm_dist: mm_sum / n,
        samples: batches * batch,
        batches,
    })
}

/// Mean and covariance of a set of (scaled) embeddings.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    pub mean: DVector<f64>,
    /// Unbiased (`N - 1`) covariance, as `np.cov`.
    pub cov: DMatrix<f64>,
}

impl Gaussian {
    /// Statistics of `rows * scale` (at least 2 rows).
    pub fn fit(what: &'static str, rows: &[Vec<f32>], scale: f64) -> Result<Self, EvalError> {
        let dim = check_rows(what, rows, 2)?;
        let n = rows.len();
        let mut mean = DVector::<f64>::zeros(dim);
        for r in rows {
            for (k, v) in r.iter().enumerate() {
                mean[k] += f64::from(*v) * scale;
            }
        }
        mean /= n as f64;
        let mut centred = DMatrix::<f64>::zeros(n, dim);
        for (i, r) in rows.iter().enumerate() {
            for (k, v) in r.iter().enumerate() {
                centred[(i, k)] = f64::from(*v) * scale - mean[k];
            }
        }
        let cov = centred.transpose() * &centred / (n as f64 - 1.0);
        Ok(Self { mean, cov })
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }
}

/// Eigenvalues of a symmetric matrix (symmetrised first against rounding).
fn symmetric_eigen(
    what: &'static str,
    m: &DMatrix<f64>,
) -> Result<SymmetricEigen<f64, nalgebra::Dyn>, EvalError> {
    let sym = (m + m.transpose()) * 0.5;
    let eig =
        SymmetricEigen::try_new(sym, f64::EPSILON, 0).ok_or(EvalError::LinearAlgebra { what })?;
    if eig.eigenvalues.iter().any(|v| !v.is_finite()) {
        return Err(EvalError::LinearAlgebra { what });
    }
    Ok(eig)
}

/// The square root of a symmetric positive semi-definite matrix; eigenvalues below zero
/// (rounding of a singular covariance) count as zero.
pub fn sqrt_psd(m: &DMatrix<f64>) -> Result<DMatrix<f64>, EvalError> {
    let eig = symmetric_eigen("matrix square root", m)?;
    let roots = eig.eigenvalues.map(|v| v.max(0.0).sqrt());
    Ok(&eig.eigenvectors * DMatrix::from_diagonal(&roots) * eig.eigenvectors.transpose())
}

/// `|mu1 - mu2|^2 + Tr(S1) + Tr(S2) - 2 Tr(sqrt(S1 S2))`.
///
/// `Tr(sqrt(S1 S2))` is taken as `Tr(sqrt(sqrt(S1) S2 sqrt(S1)))`: the same eigenvalues
/// (`S1 S2` is similar to that symmetric PSD matrix), but computed with two symmetric
/// eigen-decompositions where scipy's `sqrtm` takes a general Schur form and may return a
/// complex result on singular covariances. A result below zero (rounding) is returned as 0.
pub fn frechet_distance(a: &Gaussian, b: &Gaussian) -> Result<f64, EvalError> {
    if a.dim() != b.dim() {
        return Err(EvalError::DimMismatch {
            what: "FID second set",
            index: 0,
            expected: a.dim(),
            got: b.dim(),
        });
    }
    let diff = &a.mean - &b.mean;
    let root_a = sqrt_psd(&a.cov)?;
    let inner = &root_a * &b.cov * &root_a;
    let eig = symmetric_eigen("FID covariance product", &inner)?;
    let tr_covmean: f64 = eig.eigenvalues.iter().map(|v| v.max(0.0).sqrt()).sum();
    let d = diff.dot(&diff) + a.cov.trace() + b.cov.trace() - 2.0 * tr_covmean;
    Ok(d.max(0.0))
}

/// InterGen's FID between two embedding sets: both scaled by [`EMBEDDING_SCALE`] first.
pub fn fid(reference: &[Vec<f32>], generated: &[Vec<f32>]) -> Result<f64, EvalError> {
    fid_with_scale(reference, generated, EMBEDDING_SCALE)
}

/// FID of `reference * scale` against `generated * scale`.
pub fn fid_with_scale(
    reference: &[Vec<f32>],
    generated: &[Vec<f32>],
    scale: f64,
) -> Result<f64, EvalError> {
    let a = Gaussian::fit("FID reference embeddings", reference, scale)?;
    let b = Gaussian::fit("FID generated embeddings", generated, scale)?;
    frechet_distance(&a, &b)
}

/// `count` distinct indices in `0..n` (a partial Fisher-Yates shuffle, as
/// `np.random.choice(n, count, replace=False)`).
pub fn choose_distinct(n: usize, count: usize, rng: &mut Rng) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    let count = count.min(n);
    for i in 0..count {
        let j = i + rng.below(n - i);
        idx.swap(i, j);
    }
    idx.truncate(count);
    idx
}

/// InterGen's diversity: two independent draws of `pairs` distinct rows, the mean over the
/// pairs of `|6 a - 6 b| / 2`. Needs at least `pairs` rows.
pub fn diversity(embeddings: &[Vec<f32>], pairs: usize, rng: &mut Rng) -> Result<f64, EvalError> {
    if pairs == 0 {
        return Err(EvalError::InvalidOption {
            field: "diversity pairs",
            reason: "must be at least 1".into(),
        });
    }
    check_rows("diversity embeddings", embeddings, pairs)?;
    let n = embeddings.len();
    let first = choose_distinct(n, pairs, rng);
    let second = choose_distinct(n, pairs, rng);
    let sum: f64 = first
        .iter()
        .zip(&second)
        .map(|(&i, &j)| distance(&embeddings[i], &embeddings[j]) * EMBEDDING_SCALE / 2.0)
        .sum();
    Ok(sum / pairs as f64)
}

/// InterGen's MultiModality over `groups` (one group of generations per text, all groups the
/// same size): one pair of index draws (`pairs` distinct generations each) shared by every
/// group, the mean of `|a - b|` over groups and pairs, unscaled.
pub fn multimodality(
    groups: &[Vec<Vec<f32>>],
    pairs: usize,
    rng: &mut Rng,
) -> Result<f64, EvalError> {
    if pairs == 0 {
        return Err(EvalError::InvalidOption {
            field: "multimodality pairs",
            reason: "must be at least 1".into(),
        });
    }
    if groups.is_empty() {
        return Err(EvalError::TooFewSamples {
            what: "multimodality texts",
            need: 1,
            got: 0,
        });
    }
    let per = groups[0].len();
    let mut dim = None;
    for (g, rows) in groups.iter().enumerate() {
        if rows.len() != per {
            return Err(EvalError::CountMismatch {
                what: "multimodality generations per text (first group vs another)",
                left: per,
                right: rows.len(),
            });
        }
        let d = check_rows("multimodality embeddings", rows, pairs)?;
        if let Some(want) = dim
            && d != want
        {
            return Err(EvalError::DimMismatch {
                what: "multimodality embeddings",
                index: g,
                expected: want,
                got: d,
            });
        }
        dim = Some(d);
    }
    let first = choose_distinct(per, pairs, rng);
    let second = choose_distinct(per, pairs, rng);
    let mut sum = 0.0f64;
    for rows in groups {
        for (&i, &j) in first.iter().zip(&second) {
            sum += distance(&rows[i], &rows[j]);
        }
    }
    Ok(sum / (groups.len() * pairs) as f64)
}

/// `mean +- z std / sqrt(n)` over replications (`std` with `ddof = 0`, as `np.std`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub mean: f64,
    /// Half-width of the 95% interval, `1.96 std / sqrt(n)`.
    pub conf: f64,
    pub std: f64,
    pub n: usize,
}

impl Interval {
    pub fn of(values: &[f64]) -> Result<Self, EvalError> {
        if values.is_empty() {
            return Err(EvalError::TooFewSamples {
                what: "replications",
                need: 1,
                got: 0,
            });
        }
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(EvalError::NonFinite {
                what: "replication values",
                index,
            });
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        Ok(Self {
            mean,
            conf: CONFIDENCE_Z * std / n.sqrt(),
            std,
            n: values.len(),
        })
    }
}

/// The protocol's knobs, [`Protocol::default`] being InterGen's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// R-precision / MM-Dist batch (96).
    pub batch: usize,
    pub retrieval: Retrieval,
    /// Diversity pairs (300).
    pub diversity_pairs: usize,
    /// MultiModality pairs per text (10).
    pub multimodality_pairs: usize,
    /// Replications (20).
    pub replications: usize,
    /// Seeds every random choice: replication `r` draws from `Rng::derive(seed, r)`.
    pub seed: u64,
}

impl Default for Protocol {
    fn default() -> Self {
        Self {
            batch: R_PRECISION_BATCH,
            retrieval: Retrieval::TextToMotion,
            diversity_pairs: DIVERSITY_PAIRS,
            multimodality_pairs: MULTIMODALITY_PAIRS,
            replications: REPLICATIONS,
            seed: 0,
        }
    }
}

/// The embeddings of one replication of one row of the table.
#[derive(Debug, Clone, Copy)]
pub struct ReplicationInput<'a> {
    /// Ground-truth motion embeddings (the FID reference).
    pub reference: &'a [Vec<f32>],
    /// Text embeddings, `texts[i]` the caption `motions[i]` was made from (or, for the
    /// ground-truth row, describes).
    pub texts: &'a [Vec<f32>],
    pub motions: &'a [Vec<f32>],
    /// Per MultiModality text, the embeddings of its generations; `None` skips the metric
    /// (the ground-truth row).
    pub multimodality: Option<&'a [Vec<Vec<f32>>]>,
}

/// One replication's values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricValues {
    pub r_precision: [f64; 3],
    pub fid: f64,
    pub mm_dist: f64,
    pub diversity: f64,
    pub multimodality: Option<f64>,
}

/// Keep only the first `n / batch * batch` rows of `rows` taken in `order` (drop-last).
fn take_full_batches(rows: &[Vec<f32>], order: &[usize], batch: usize) -> Vec<Vec<f32>> {
    let keep = rows.len() / batch * batch;
    order[..keep].iter().map(|&i| rows[i].clone()).collect()
}

fn shuffled(n: usize, rng: &mut Rng) -> Vec<usize> {
    choose_distinct(n, n, rng)
}

/// Score replication `replication` as InterGen's loop body does: shuffle the pairs into
/// batches (drop last), R-precision and MM-Dist on them, FID of those motions against the
/// (shuffled, drop-last) reference, diversity of those motions, MultiModality if asked.
pub fn score_replication(
    input: &ReplicationInput<'_>,
    protocol: &Protocol,
    replication: usize,
) -> Result<MetricValues, EvalError> {
    if protocol.batch == 0 {
        return Err(EvalError::InvalidOption {
            field: "batch",
            reason: "must be at least 1".into(),
        });
    }
    if input.texts.len() != input.motions.len() {
        return Err(EvalError::CountMismatch {
            what: "text and motion embeddings",
            left: input.texts.len(),
            right: input.motions.len(),
        });
    }
    let mut rng = Rng::derive(protocol.seed, replication as u64);
    let order = shuffled(input.motions.len(), &mut rng);
    let texts = take_full_batches(input.texts, &order, protocol.batch);
    let motions = take_full_batches(input.motions, &order, protocol.batch);
    let matching = matching_scores(&texts, &motions, protocol.batch, protocol.retrieval)?;
    let ref_order = shuffled(input.reference.len(), &mut rng);
    let reference = take_full_batches(input.reference, &ref_order, protocol.batch);
    let fid = fid(&reference, &motions)?;
    let diversity = diversity(&motions, protocol.diversity_pairs, &mut rng)?;
    let multimodality = match input.multimodality {
        Some(groups) => Some(multimodality(
            groups,
            protocol.multimodality_pairs,
            &mut rng,
        )?),
        None => None,
    };
    Ok(MetricValues {
        r_precision: matching.r_precision,
        fid,
        mm_dist: matching.mm_dist,
        diversity,
        multimodality,
    })
}

/// Every metric's interval over the replications.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricSummary {
    pub replications: usize,
    pub r_precision: [Interval; 3],
    pub fid: Interval,
    pub mm_dist: Interval,
    pub diversity: Interval,
    pub multimodality: Option<Interval>,
}

impl MetricSummary {
    /// Summarise replications; MultiModality only when every replication has it.
    pub fn of(values: &[MetricValues]) -> Result<Self, EvalError> {
        let col = |f: &dyn Fn(&MetricValues) -> f64| -> Vec<f64> { values.iter().map(f).collect() };
        let mm: Option<Vec<f64>> = values.iter().map(|v| v.multimodality).collect();
        Ok(Self {
            replications: values.len(),
            r_precision: [
                Interval::of(&col(&|v| v.r_precision[0]))?,
                Interval::of(&col(&|v| v.r_precision[1]))?,
                Interval::of(&col(&|v| v.r_precision[2]))?,
            ],
            fid: Interval::of(&col(&|v| v.fid))?,
            mm_dist: Interval::of(&col(&|v| v.mm_dist))?,
            diversity: Interval::of(&col(&|v| v.diversity))?,
            multimodality: match mm {
                Some(m) if !m.is_empty() => Some(Interval::of(&m)?),
                _ => None,
            },
        })
    }
}

/// `protocol.replications` replications of [`score_replication`] over fixed embeddings
/// (for the ground-truth row, or any set that is not regenerated per replication).
pub fn evaluate_fixed(
    input: &ReplicationInput<'_>,
    protocol: &Protocol,
) -> Result<MetricSummary, EvalError> {
    if protocol.replications == 0 {
        return Err(EvalError::InvalidOption {
            field: "replications",
            reason: "must be at least 1".into(),
        });
    }
    let values = (0..protocol.replications)
        .map(|r| score_replication(input, protocol, r))
        .collect::<Result<Vec<_>, _>>()?;
    MetricSummary::of(&values)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn random_rows(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| (0..dim).map(|_| rng.normal()).collect())
            .collect()
    }

    #[test]
    fn choose_distinct_gives_distinct_indices_in_range() {
        let mut rng = Rng::new(3);
        let v = choose_distinct(50, 20, &mut rng);
        assert_eq!(v.len(), 20);
        let mut s = v.clone();
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 20);
        assert!(v.iter().all(|&i| i < 50));
        assert_eq!(choose_distinct(5, 9, &mut rng).len(), 5);
    }

    #[test]
    fn ties_rank_like_a_stable_argsort() {
        // All embeddings equal: every distance ties; row i ranks i (i earlier candidates).
        let rows = vec![vec![1.0f32, 2.0]; 4];
        let s = matching_scores(&rows, &rows, 4, Retrieval::TextToMotion).unwrap();
        assert_eq!(s.r_precision, [0.25, 0.5, 0.75]);
        assert_eq!(s.mm_dist, 0.0);
    }

    #[test]
    fn the_two_retrieval_directions_differ_on_an_asymmetric_case() {
        // Text 1 and text 2 each have another motion nearer than their own; from the motion
        // side only motion 0 has another text nearer (worked out by hand: 1/3 vs 2/3).
        let texts = vec![vec![0.0f32], vec![1.0], vec![2.0]];
        let motions = vec![vec![1.0f32], vec![1.2], vec![2.9]];
        let t2m = matching_scores(&texts, &motions, 3, Retrieval::TextToMotion).unwrap();
        let m2t = matching_scores(&texts, &motions, 3, Retrieval::MotionToText).unwrap();
        assert!((t2m.r_precision[0] - 1.0 / 3.0).abs() < 1e-12);
        assert!((m2t.r_precision[0] - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn sqrt_psd_squares_back() {
        let rows = random_rows(40, 5, 1);
        let g = Gaussian::fit("test", &rows, 1.0).unwrap();
        let r = sqrt_psd(&g.cov).unwrap();
        let back = &r * &r;
        assert!((back - &g.cov).abs().max() < 1e-10);
    }

    #[test]
    fn fid_is_symmetric_and_scales_with_the_square() {
        let a = random_rows(200, 4, 1);
        let b: Vec<Vec<f32>> = random_rows(200, 4, 2)
            .into_iter()
            .map(|r| r.into_iter().map(|v| 0.5 * v + 0.3).collect())
            .collect();
        let ab = fid_with_scale(&a, &b, 1.0).unwrap();
        let ba = fid_with_scale(&b, &a, 1.0).unwrap();
        assert!((ab - ba).abs() < 1e-9 * ab.max(1.0), "{ab} {ba}");
        let scaled = fid(&a, &b).unwrap();
        assert!((scaled - 36.0 * ab).abs() < 1e-8 * scaled, "{scaled} {ab}");
    }

    #[test]
    fn interval_matches_a_hand_computation() {
        let i = Interval::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((i.mean - 2.5).abs() < 1e-12);
        let std = (1.25f64).sqrt();
        assert!((i.std - std).abs() < 1e-12);
        assert!((i.conf - 1.96 * std / 2.0).abs() < 1e-12);
        assert!(Interval::of(&[]).is_err());
        assert!(Interval::of(&[1.0, f64::NAN]).is_err());
    }
}
