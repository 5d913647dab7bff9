//! The mixture probability path `p_t(z | z1) = (1 - k_t) p(z) + k_t delta_{z1}(z)`, per token,
//! and the interaction-symmetric choice of sources and conditions used in training (paper
//! section 3.3, eq. 5).
//!
//! The source `p(z)` is either uniform noise over the codebook (the leading agent) or the other
//! agent's tokens (the following agent: its path starts from the leader's motion).

use symoflow_motion::rng::Rng;

use crate::error::ModelError;
use crate::flow::scheduler::PolynomialScheduler;

/// Where a path starts at `t = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Source<'a> {
    /// Uniform over `0..vocab`.
    Uniform,
    /// A given token sequence of the same length as the target (the other agent's tokens).
    Tokens(&'a [u32]),
}

/// Draw `z0` from `source` for a sequence of `len` tokens.
pub fn sample_source(
    source: Source<'_>,
    len: usize,
    vocab: usize,
    rng: &mut Rng,
) -> Result<Vec<u32>, ModelError> {
    check_vocab(vocab)?;
    match source {
        Source::Uniform => Ok((0..len).map(|_| rng.below(vocab) as u32).collect()),
        Source::Tokens(z0) => {
            if z0.len() != len {
                return Err(ModelError::ShapeMismatch {
                    what: "path source tokens",
                    expected: len,
                    got: z0.len(),
                });
            }
            check_tokens("path source tokens", z0, vocab)?;
            Ok(z0.to_vec())
        }
    }
}

/// Sample `z_t ~ p_t(. | z1)`: each token independently equals `z1[i]` with probability `k_t`,
/// else the source's token. Returns `z_t`.
pub fn sample_path(
    z1: &[u32],
    source: Source<'_>,
    t: f32,
    scheduler: &PolynomialScheduler,
    vocab: usize,
    rng: &mut Rng,
) -> Result<Vec<u32>, ModelError> {
    check_tokens("path target tokens", z1, vocab)?;
    let z0 = sample_source(source, z1.len(), vocab, rng)?;
    let kappa = scheduler.kappa(t);
    Ok(z1
        .iter()
        .zip(&z0)
        .map(|(&target, &src)| if rng.f32() < kappa { target } else { src })
        .collect())
}

/// Which agent leads in one training example.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Generated from noise, with a noise condition (agent A of the paper).
    Leader,
    /// Generated from the leader's tokens, conditioned on them (agent B of the paper).
    Follower,
}

/// Options of the interaction-symmetric training path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymmetricPathOptions {
    /// Probability that a follower's `z_cond` is replaced by noise (paper: half).
    pub cond_noise_prob: f32,
    /// Probability that the example is a follower example (the other agent's tokens as source).
    pub follower_prob: f32,
    /// The naive decomposition (the paper's Table 3 baseline) instead of the symmetric path:
    /// the first person always leads and the second always follows.
    pub roles_by_person: bool,
}

impl Default for SymmetricPathOptions {
    fn default() -> Self {
        Self {
            cond_noise_prob: 0.5,
            follower_prob: 0.5,
            roles_by_person: false,
        }
    }
}

/// One training example of the interaction-symmetric path for the agent being generated.
#[derive(Debug, Clone, PartialEq)]
pub struct SymmetricExample {
    pub role: Role,
    /// True when the generated agent is the first person of the clip (so either may lead).
    pub generated_is_first: bool,
    /// The noised input `z_t`.
    pub z_t: Vec<u32>,
    /// The auxiliary motion condition `z_cond`: the other agent's tokens or noise.
    pub z_cond: Vec<u32>,
    /// The prediction target `z1` (the generated agent's true tokens).
    pub target: Vec<u32>,
    pub t: f32,
}

/// Draw one example from the interaction-symmetric path of a clip's two token sequences.
///
/// The generated agent is drawn at random (either person may lead); as a leader its path starts
/// from uniform noise and its `z_cond` is noise; as a follower its path starts from the other
/// agent's tokens and `z_cond` is the other agent's tokens, replaced by noise with probability
/// `cond_noise_prob` (paper: "half of the sequences replaced with noise").
pub fn symmetric_example(
    first: &[u32],
    second: &[u32],
    scheduler: &PolynomialScheduler,
    vocab: usize,
    options: SymmetricPathOptions,
    rng: &mut Rng,
) -> Result<SymmetricExample, ModelError> {
    if first.len() != second.len() {
        return Err(ModelError::ShapeMismatch {
            what: "second person's tokens",
            expected: first.len(),
            got: second.len(),
        });
    }
    check_tokens("first person's tokens", first, vocab)?;
    check_tokens("second person's tokens", second, vocab)?;
    let generated_is_first = rng.bool(0.5);
    let (target, other) = if generated_is_first {
        (first, second)
    } else {
        (second, first)
    };
    let t = rng.f32();
    let role = if options.roles_by_person {
        if generated_is_first {
            Role::Leader
        } else {
            Role::Follower
        }
    } else if rng.bool(options.follower_prob) {
        Role::Follower
    } else {
        Role::Leader
    };
    let (z_t, z_cond) = match role {
        Role::Leader => {
            let z_t = sample_path(target, Source::Uniform, t, scheduler, vocab, rng)?;
            (
                z_t,
                sample_source(Source::Uniform, target.len(), vocab, rng)?,
            )
        }
        Role::Follower => {
            let z_t = sample_path(target, Source::Tokens(other), t, scheduler, vocab, rng)?;
            let z_cond = if rng.bool(options.cond_noise_prob) {
                sample_source(Source::Uniform, target.len(), vocab, rng)?
            } else {
                other.to_vec()
            };
            (z_t, z_cond)
        }
    };
    Ok(SymmetricExample {
        role,
        generated_is_first,
        z_t,
        z_cond,
        target: target.to_vec(),
        t,
    })
}

pub(crate) fn check_vocab(vocab: usize) -> Result<(), ModelError> {
    if vocab == 0 || vocab > u32::MAX as usize {
        return Err(ModelError::InvalidConfig {
            field: "vocab",
            reason: format!("codebook size must be in 1..=u32::MAX, got {vocab}"),
        });
    }
    Ok(())
}

pub(crate) fn check_tokens(
    what: &'static str,
    tokens: &[u32],
    vocab: usize,
) -> Result<(), ModelError> {
    check_vocab(vocab)?;
    if let Some((index, &token)) = tokens
        .iter()
        .enumerate()
        .find(|(_, t)| **t as usize >= vocab)
    {
        return Err(ModelError::TokenOutOfRange {
            what,
            index,
            token,
            vocab,
        });
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Binomial tolerance: `sigmas` standard deviations of a proportion over `n` trials.
    fn tol(p: f64, n: usize, sigmas: f64) -> f64 {
        sigmas * (p * (1.0 - p) / n as f64).sqrt() + 1e-9
    }

    #[test]
    fn marginals_match_kappa_for_token_and_uniform_sources() {
        let vocab = 8;
        let len = 4000;
        let z1: Vec<u32> = (0..len).map(|i| (i % vocab) as u32).collect();
        // A source that never equals the target: the fraction equal to z1 is exactly k_t.
        let z0: Vec<u32> = z1.iter().map(|&z| (z + 1) % vocab as u32).collect();
        let sched = PolynomialScheduler::new(2.0).unwrap();
        let mut rng = Rng::new(11);
        for &t in &[0.0f32, 0.3, 0.7, 1.0] {
            let k = f64::from(sched.kappa(t));
            let zt = sample_path(&z1, Source::Tokens(&z0), t, &sched, vocab, &mut rng).unwrap();
            let hit = zt.iter().zip(&z1).filter(|(a, b)| a == b).count() as f64 / len as f64;
            assert!((hit - k).abs() <= tol(k, len, 5.0), "t={t}: {hit} vs {k}");
            // Tokens that are not the target are the source's.
            assert!(
                zt.iter()
                    .zip(&z1)
                    .zip(&z0)
                    .all(|((z, a), b)| z == a || z == b)
            );

            // Uniform source: P(z_t = z1) = k + (1 - k) / V.
            let zt = sample_path(&z1, Source::Uniform, t, &sched, vocab, &mut rng).unwrap();
            let p = k + (1.0 - k) / vocab as f64;
            let hit = zt.iter().zip(&z1).filter(|(a, b)| a == b).count() as f64 / len as f64;
            assert!(
                (hit - p).abs() <= tol(p, len, 5.0),
                "uniform t={t}: {hit} vs {p}"
            );
        }
    }

    #[test]
    fn path_rejects_bad_tokens_and_lengths() {
        let mut rng = Rng::new(1);
        let s = PolynomialScheduler::LINEAR;
        assert!(matches!(
            sample_path(&[0, 9], Source::Uniform, 0.5, &s, 8, &mut rng),
            Err(ModelError::TokenOutOfRange {
                index: 1,
                token: 9,
                ..
            })
        ));
        assert!(matches!(
            sample_path(&[0, 1], Source::Tokens(&[0]), 0.5, &s, 8, &mut rng),
            Err(ModelError::ShapeMismatch { .. })
        ));
    }

    #[test]
    fn symmetric_examples_follow_the_roles() {
        let vocab = 16;
        let a: Vec<u32> = (0..40).map(|i| (i % 7) as u32).collect();
        let b: Vec<u32> = (0..40).map(|i| 8 + (i % 5) as u32).collect();
        let mut rng = Rng::new(3);
        let (mut leaders, mut firsts, mut cond_copies, mut followers) = (0, 0, 0, 0);
        let n = 2000;
        for _ in 0..n {
            let ex = symmetric_example(
                &a,
                &b,
                &PolynomialScheduler::LINEAR,
                vocab,
                SymmetricPathOptions::default(),
                &mut rng,
            )
            .unwrap();
            let (target, other) = if ex.generated_is_first {
                (&a, &b)
            } else {
                (&b, &a)
            };
            assert_eq!(&ex.target, target);
            firsts += usize::from(ex.generated_is_first);
            match ex.role {
                Role::Leader => leaders += 1,
                Role::Follower => {
                    followers += 1;
                    // A follower's path mixes only its target and the other agent's tokens.
                    assert!(
                        ex.z_t
                            .iter()
                            .zip(target)
                            .zip(other)
                            .all(|((z, x), y)| z == x || z == y)
                    );
                    cond_copies += usize::from(&ex.z_cond == other);
                }
            }
        }
        let frac = |k: usize, m: usize| k as f64 / m as f64;
        assert!((frac(leaders, n) - 0.5).abs() < tol(0.5, n, 5.0));
        assert!((frac(firsts, n) - 0.5).abs() < tol(0.5, n, 5.0));
        assert!((frac(cond_copies, followers) - 0.5).abs() < tol(0.5, followers, 5.0));
    }
}
