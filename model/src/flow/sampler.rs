//! The Euler CTMC sampler of discrete flow matching (paper appendix B.2) with classifier-free
//! guidance on logits, temperature and clamped (infilled) positions.
//!
//! Per token, one step of size `h` at time `t`:
//! 1. logits `l = uncond + (cond - uncond) * s` (CFG), divided by the temperature, then
//!    `p = softmax(l)` in f32;
//! 2. `x1 ~ Categorical(p)`;
//! 3. on the last step `x_t = x1`;
//! 4. else `u = dk/(1-k) onehot(x1)` with `u[x_t] = 0`, `lambda = sum(u)`;
//! 5. jump with probability `1 - exp(-h lambda)` to a draw from `u / lambda` (which is `x1`).
//!
//! Clamped positions never change: that is how B is conditioned on A's tokens and how the
//! daemon's sliding window keeps the part of the robot's motion that was already executed.
//! Tokens of a batch are independent given the logits, so a batch is a flat sequence of
//! `batch * tokens` positions and the logits are `(positions, vocab)` row-major.

use symoflow_motion::rng::Rng;

use crate::error::ModelError;
use crate::flow::path::check_tokens;
use crate::flow::scheduler::PolynomialScheduler;

/// Default number of function evaluations per agent (paper Table 6: 20 x 2).
pub const DEFAULT_NFE: usize = 20;
/// Default CFG scale (paper Table 6).
pub const DEFAULT_CFG_SCALE: f32 = 2.0;
/// Default temperature (paper Table 6).
pub const DEFAULT_TEMPERATURE: f32 = 1.0;

/// Sampler settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplerOptions {
    /// Euler steps (function evaluations) over `t in [0, 1)`; the step size is `1 / nfe`.
    pub nfe: usize,
    /// Classifier-free guidance scale `s`; `1` uses the conditional logits alone and never asks
    /// the model for the unconditional ones.
    pub cfg_scale: f32,
    /// Logits are divided by it before the softmax; `0` means greedy (argmax).
    pub temperature: f32,
    pub scheduler: PolynomialScheduler,
    /// Where the Euler steps start, in `[0, 1)`: `0` integrates the whole path from the
    /// source; `t0 > 0` is a warm start (the sliding window's hop: the caller gives `z0` drawn
    /// from the path at `t0` around an estimate, [`warm_start`]) and the `nfe` steps cover
    /// `[t0, 1)`.
    pub t_start: f32,
}

impl Default for SamplerOptions {
    fn default() -> Self {
        Self {
            nfe: DEFAULT_NFE,
            cfg_scale: DEFAULT_CFG_SCALE,
            temperature: DEFAULT_TEMPERATURE,
            scheduler: PolynomialScheduler::LINEAR,
            t_start: 0.0,
        }
    }
}

impl SamplerOptions {
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.nfe == 0 {
            return Err(ModelError::InvalidConfig {
                field: "sampler.nfe",
                reason: "must be at least 1".into(),
            });
        }
        if !self.cfg_scale.is_finite() {
            return Err(ModelError::InvalidConfig {
                field: "sampler.cfg_scale",
                reason: format!("must be finite, got {}", self.cfg_scale),
            });
        }
        if !self.temperature.is_finite() || self.temperature < 0.0 {
            return Err(ModelError::InvalidConfig {
                field: "sampler.temperature",
                reason: format!("must be finite and >= 0, got {}", self.temperature),
            });
        }
        if !(0.0..1.0).contains(&self.t_start) {
            return Err(ModelError::InvalidConfig {
                field: "sampler.t_start",
                reason: format!("must be in [0, 1), got {}", self.t_start),
            });
        }
        Ok(())
    }

    /// Whether the model must also produce unconditional logits.
    pub fn needs_uncond(&self) -> bool {
        self.cfg_scale != 1.0
    }
}

/// The model's output for one step: `(positions, vocab)` row-major logits.
#[derive(Debug, Clone, PartialEq)]
pub struct StepLogits {
    pub cond: Vec<f32>,
    /// Present when the sampler asked for it (`want_uncond`).
    pub uncond: Option<Vec<f32>>,
}

/// A denoiser: logits of `x1` for every position of `x_t` at time `t`.
///
/// `want_uncond` asks for the unconditional logits too (text dropped); a network batches the
/// two in one forward. Any `FnMut(&[u32], f32, bool) -> Result<StepLogits, ModelError>` is one.
pub trait LogitsModel {
    fn logits(&mut self, x_t: &[u32], t: f32, want_uncond: bool) -> Result<StepLogits, ModelError>;
}

impl<F> LogitsModel for F
where
    F: FnMut(&[u32], f32, bool) -> Result<StepLogits, ModelError>,
{
    fn logits(&mut self, x_t: &[u32], t: f32, want_uncond: bool) -> Result<StepLogits, ModelError> {
        self(x_t, t, want_uncond)
    }
}

/// Classifier-free guidance on logits: `uncond + (cond - uncond) * scale`.
pub fn guide_logits(cond: &[f32], uncond: &[f32], scale: f32) -> Result<Vec<f32>, ModelError> {
    if cond.len() != uncond.len() {
        return Err(ModelError::ShapeMismatch {
            what: "unconditional logits",
            expected: cond.len(),
            got: uncond.len(),
        });
    }
    Ok(cond
        .iter()
        .zip(uncond)
        .map(|(&c, &u)| u + (c - u) * scale)
        .collect())
}

/// Softmax of `logits / temperature` into `out` (f32, max-subtracted). Fails on a row with NaN
/// or without any finite logit. With temperature 0 the distribution is one-hot on the argmax.
pub fn softmax_into(logits: &[f32], temperature: f32, out: &mut [f32]) -> Result<(), ModelError> {
    if out.len() != logits.len() {
        return Err(ModelError::ShapeMismatch {
            what: "softmax output",
            expected: logits.len(),
            got: out.len(),
        });
    }
    let mut max = f32::NEG_INFINITY;
    let mut arg = 0;
    for (i, &l) in logits.iter().enumerate() {
        if l.is_nan() || l == f32::INFINITY {
            return Err(ModelError::NonFiniteLogits { index: i });
        }
        if l > max {
            max = l;
            arg = i;
        }
    }
    if !max.is_finite() {
        return Err(ModelError::NonFiniteLogits { index: 0 });
    }
    if temperature == 0.0 {
        out.fill(0.0);
        out[arg] = 1.0;
        return Ok(());
    }
    let inv_t = 1.0 / temperature;
    let mut sum = 0.0f32;
    for (o, &l) in out.iter_mut().zip(logits) {
        *o = ((l - max) * inv_t).exp();
        sum += *o;
    }
    for o in out.iter_mut() {
        *o /= sum;
    }
    Ok(())
}

/// Inverse-CDF draw from a normalised distribution.
pub fn sample_categorical(probs: &[f32], rng: &mut Rng) -> u32 {
    let r = rng.f32();
    let mut acc = 0.0f32;
    let mut last_nonzero = 0;
    for (i, &p) in probs.iter().enumerate() {
        if p > 0.0 {
            last_nonzero = i;
        }
        acc += p;
        if r < acc {
            return i as u32;
        }
    }
    // Rounding left the cumulative sum just under r: take the last reachable class.
    last_nonzero as u32
}

/// What one Euler step did.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    /// The sampled `x1` per position (clamped positions: their clamped value).
    pub x1: Vec<u32>,
    /// Positions that changed in this step.
    pub jumps: usize,
}

/// Time grid and step: `t_k = t0 + k h` with `h = (1 - t0) / nfe` (`t0` = `t_start`, 0 by
/// default), last step at `k = nfe - 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTime {
    pub t: f32,
    pub h: f32,
    pub last: bool,
}

/// One Euler CTMC step in place on `x_t` given the (already guided) logits.
pub fn euler_step(
    x_t: &mut [u32],
    logits: &[f32],
    vocab: usize,
    time: StepTime,
    clamp: Option<&[bool]>,
    options: &SamplerOptions,
    rng: &mut Rng,
) -> Result<StepOutcome, ModelError> {
    check_tokens("x_t", x_t, vocab)?;
    if logits.len() != x_t.len() * vocab {
        return Err(ModelError::ShapeMismatch {
            what: "logits (positions x vocab)",
            expected: x_t.len() * vocab,
            got: logits.len(),
        });
    }
    if let Some(c) = clamp
        && c.len() != x_t.len()
    {
        return Err(ModelError::ShapeMismatch {
            what: "clamp mask",
            expected: x_t.len(),
            got: c.len(),
        });
    }
    let rate = options.scheduler.jump_rate(time.t);
    let p_jump = 1.0 - (-time.h * rate).exp();
    let mut probs = vec![0.0f32; vocab];
    let mut x1_all = Vec::with_capacity(x_t.len());
    let mut jumps = 0;
    for (i, x) in x_t.iter_mut().enumerate() {
        if clamp.is_some_and(|c| c[i]) {
            x1_all.push(*x);
            continue;
        }
        let row = &logits[i * vocab..(i + 1) * vocab];
        softmax_into(row, options.temperature, &mut probs).map_err(|e| match e {
            ModelError::NonFiniteLogits { index } => ModelError::NonFiniteLogits {
                index: i * vocab + index,
            },
            other => other,
        })?;
        let x1 = sample_categorical(&probs, rng);
        x1_all.push(x1);
        if time.last {
            jumps += usize::from(*x != x1);
            *x = x1;
            continue;
        }
        // u = rate * onehot(x1) with u[x_t] = 0: lambda is `rate` when x1 differs from x_t and
        // 0 otherwise, and the normalised u is the point mass on x1. The uniform is drawn either
        // way so that the random stream does not depend on the model's draws.
        let r = rng.f32();
        if x1 != *x && r < p_jump {
            *x = x1;
            jumps += 1;
        }
    }
    Ok(StepOutcome { x1: x1_all, jumps })
}

/// Run the sampler from `z0` over `options.nfe` steps and return the final tokens.
///
/// `clamp[i] = true` keeps `z0[i]` fixed throughout (infilling); the model still sees it.
pub fn sample(
    model: &mut dyn LogitsModel,
    z0: Vec<u32>,
    clamp: Option<&[bool]>,
    vocab: usize,
    options: &SamplerOptions,
    rng: &mut Rng,
) -> Result<Vec<u32>, ModelError> {
    options.validate()?;
    check_tokens("z0", &z0, vocab)?;
    let mut x_t = z0;
    let h = (1.0 - options.t_start) / options.nfe as f32;
    let want_uncond = options.needs_uncond();
    for k in 0..options.nfe {
        let time = StepTime {
            t: options.t_start + k as f32 * h,
            h,
            last: k + 1 == options.nfe,
        };
        let out = model.logits(&x_t, time.t, want_uncond)?;
        let logits = match (want_uncond, out.uncond) {
            (false, _) => out.cond,
            (true, Some(uncond)) => guide_logits(&out.cond, &uncond, options.cfg_scale)?,
            (true, None) => return Err(ModelError::MissingUnconditionalLogits),
        };
        euler_step(&mut x_t, &logits, vocab, time, clamp, options, rng)?;
    }
    Ok(x_t)
}

/// A warm start's `z0`: each position not clamped and holding an estimate equals that
/// estimate with probability `kappa(t0)` and the source token otherwise (the mixture path at
/// `t0` around the estimate); positions without an estimate keep the source token (the path's
/// "not yet jumped" state); clamped positions keep `clamped`. With `t0 = 0` this is the cold
/// start (every free position at its source token).
pub fn warm_start(
    source: &[u32],
    estimate: &[Option<u32>],
    clamped: &[Option<u32>],
    t0: f32,
    scheduler: &PolynomialScheduler,
    rng: &mut Rng,
) -> Result<Vec<u32>, ModelError> {
    if estimate.len() != source.len() || clamped.len() != source.len() {
        return Err(ModelError::ShapeMismatch {
            what: "warm start (source, estimate, clamped)",
            expected: source.len(),
            got: estimate.len().min(clamped.len()),
        });
    }
    let kappa = scheduler.kappa(t0);
    Ok(source
        .iter()
        .zip(estimate)
        .zip(clamped)
        .map(|((&src, est), fixed)| match (fixed, est) {
            (Some(c), _) => *c,
            (None, Some(e)) => {
                if rng.f32() < kappa {
                    *e
                } else {
                    src
                }
            }
            (None, None) => src,
        })
        .collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Logits that prefer `target[i]` by `margin` at every position.
    fn peaked(target: &[u32], vocab: usize, margin: f32) -> Vec<f32> {
        let mut l = vec![0.0; target.len() * vocab];
        for (i, &z) in target.iter().enumerate() {
            l[i * vocab + z as usize] = margin;
        }
        l
    }

    fn random_logits(len: usize, vocab: usize, rng: &mut Rng) -> Vec<f32> {
        (0..len * vocab).map(|_| 2.0 * rng.normal()).collect()
    }

    #[test]
    fn final_step_equals_sampled_x1() {
        let vocab = 6;
        let mut rng = Rng::new(5);
        let mut x = vec![0u32; 300];
        let logits = random_logits(x.len(), vocab, &mut rng);
        let opts = SamplerOptions::default();
        let time = StepTime {
            t: 0.95,
            h: 0.05,
            last: true,
        };
        let out = euler_step(&mut x, &logits, vocab, time, None, &opts, &mut rng).unwrap();
        assert_eq!(x, out.x1);
        // A sampled x1 differs from the start somewhere, so the test could fail.
        assert!(out.jumps > 0);
    }

    #[test]
    fn clamped_tokens_never_change() {
        let vocab = 5;
        let len = 200;
        let mut rng = Rng::new(9);
        let z0: Vec<u32> = (0..len).map(|i| (i % vocab) as u32).collect();
        let clamp: Vec<bool> = (0..len).map(|i| i % 3 == 0).collect();
        // The model pushes every position hard towards another token.
        let mut model = |x: &[u32], _t: f32, want: bool| -> Result<StepLogits, ModelError> {
            let target: Vec<u32> = x.iter().map(|&z| (z + 1) % vocab as u32).collect();
            let cond = peaked(&target, vocab, 20.0);
            Ok(StepLogits {
                uncond: want.then(|| cond.clone()),
                cond,
            })
        };
        let opts = SamplerOptions {
            nfe: 8,
            ..SamplerOptions::default()
        };
        let z = sample(&mut model, z0.clone(), Some(&clamp), vocab, &opts, &mut rng).unwrap();
        for i in 0..len {
            if clamp[i] {
                assert_eq!(z[i], z0[i], "clamped position {i} changed");
            }
        }
        assert!((0..len).any(|i| !clamp[i] && z[i] != z0[i]));
    }

    #[test]
    fn cfg_scale_one_equals_conditional_model() {
        let vocab = 7;
        let len = 120;
        let mut rng = Rng::new(21);
        let cond_table = random_logits(len, vocab, &mut rng);
        let uncond_table = random_logits(len, vocab, &mut rng);
        let z0: Vec<u32> = (0..len).map(|_| rng.below(vocab) as u32).collect();
        let opts = SamplerOptions {
            cfg_scale: 1.0,
            nfe: 10,
            ..SamplerOptions::default()
        };

        let mut asked_uncond = false;
        let mut guided = |_x: &[u32], _t: f32, want: bool| -> Result<StepLogits, ModelError> {
            asked_uncond |= want;
            Ok(StepLogits {
                cond: cond_table.clone(),
                uncond: want.then(|| uncond_table.clone()),
            })
        };
        let a = sample(
            &mut guided,
            z0.clone(),
            None,
            vocab,
            &opts,
            &mut Rng::new(4),
        )
        .unwrap();
        assert!(
            !asked_uncond,
            "scale 1 must not need an unconditional forward"
        );
        let mut cond_only = |_x: &[u32], _t: f32, _want: bool| -> Result<StepLogits, ModelError> {
            Ok(StepLogits {
                cond: cond_table.clone(),
                uncond: None,
            })
        };
        let b = sample(&mut cond_only, z0, None, vocab, &opts, &mut Rng::new(4)).unwrap();
        assert_eq!(a, b);
        // And the guidance formula itself reduces to the conditional logits at scale 1.
        let g = guide_logits(&cond_table, &uncond_table, 1.0).unwrap();
        assert!(g.iter().zip(&cond_table).all(|(x, y)| (x - y).abs() < 1e-5));
        let g2 = guide_logits(&[3.0], &[1.0], 2.0).unwrap();
        assert_eq!(g2, vec![5.0]);
    }

    #[test]
    fn jump_probability_matches_one_minus_exp() {
        let vocab = 4;
        let n = 20_000;
        // A fixed model whose x1 is certain and always differs from x_t: every position jumps
        // with probability exactly 1 - exp(-h * dk/(1-k)).
        let target = vec![3u32; n];
        let logits = peaked(&target, vocab, 60.0);
        let sched = PolynomialScheduler::new(2.0).unwrap();
        let opts = SamplerOptions {
            scheduler: sched,
            ..SamplerOptions::default()
        };
        let mut rng = Rng::new(77);
        for &(t, h) in &[(0.5f32, 0.1f32), (0.2, 0.05), (0.8, 0.1)] {
            let mut x = vec![0u32; n];
            let time = StepTime { t, h, last: false };
            let out = euler_step(&mut x, &logits, vocab, time, None, &opts, &mut rng).unwrap();
            let lambda = sched.d_kappa(t) / (1.0 - sched.kappa(t));
            let p = 1.0 - (-(h * lambda)).exp();
            let emp = out.jumps as f32 / n as f32;
            let sd = (p * (1.0 - p) / n as f32).sqrt();
            assert!(
                (emp - p).abs() < 5.0 * sd,
                "t={t}: empirical {emp}, expected {p}"
            );
            assert!(x.iter().all(|&z| z == 0 || z == 3));
        }
    }

    #[test]
    fn temperature_zero_is_greedy_and_softmax_rejects_nan() {
        let mut out = [0.0f32; 3];
        softmax_into(&[0.1, 2.0, -1.0], 0.0, &mut out).unwrap();
        assert_eq!(out, [0.0, 1.0, 0.0]);
        softmax_into(&[0.0, 0.0f32.ln(), 0.0], 1.0, &mut out).unwrap();
        assert!((out[0] - 0.5).abs() < 1e-6 && out[1] == 0.0);
        assert!(softmax_into(&[0.0, f32::NAN, 1.0], 1.0, &mut out).is_err());
    }

    #[test]
    fn sampler_reaches_a_certain_target_and_reports_bad_models() {
        let vocab = 9;
        let target: Vec<u32> = (0..50).map(|i| (i * 7 % 9) as u32).collect();
        let mut model = |x: &[u32], _t: f32, want: bool| -> Result<StepLogits, ModelError> {
            let cond = peaked(&target[..x.len()], vocab, 50.0);
            Ok(StepLogits {
                uncond: want.then(|| cond.clone()),
                cond,
            })
        };
        let z0 = vec![0u32; target.len()];
        let z = sample(
            &mut model,
            z0.clone(),
            None,
            vocab,
            &SamplerOptions::default(),
            &mut Rng::new(1),
        )
        .unwrap();
        assert_eq!(z, target);

        let mut forgetful = |x: &[u32], _t: f32, _want: bool| -> Result<StepLogits, ModelError> {
            Ok(StepLogits {
                cond: vec![0.0; x.len() * vocab],
                uncond: None,
            })
        };
        assert!(matches!(
            sample(
                &mut forgetful,
                z0,
                None,
                vocab,
                &SamplerOptions::default(),
                &mut Rng::new(1)
            ),
            Err(ModelError::MissingUnconditionalLogits)
        ));
    }

    #[test]
    fn warm_start_mixes_estimate_and_source_at_kappa() {
        let n = 20_000;
        let source: Vec<u32> = vec![1; n];
        let estimate: Vec<Option<u32>> = (0..n).map(|i| (i % 4 != 0).then_some(2)).collect();
        let clamped: Vec<Option<u32>> = (0..n).map(|i| (i % 10 == 0).then_some(3)).collect();
        let sched = PolynomialScheduler::LINEAR;
        let mut rng = Rng::new(4);
        // t0 = 0: the cold start, every free position at its source token.
        let cold = warm_start(&source, &estimate, &clamped, 0.0, &sched, &mut rng).unwrap();
        for i in 0..n {
            assert_eq!(cold[i], if i % 10 == 0 { 3 } else { 1 });
        }
        let t0 = 0.7;
        let warm = warm_start(&source, &estimate, &clamped, t0, &sched, &mut rng).unwrap();
        let (mut hits, mut free) = (0usize, 0usize);
        for i in 0..n {
            match (clamped[i], estimate[i]) {
                (Some(c), _) => assert_eq!(warm[i], c),
                (None, None) => assert_eq!(warm[i], 1, "no estimate: the source token"),
                (None, Some(_)) => {
                    free += 1;
                    hits += usize::from(warm[i] == 2);
                }
            }
        }
        let frac = hits as f32 / free as f32;
        assert!((frac - sched.kappa(t0)).abs() < 0.02, "{frac}");
        assert!(warm_start(&source, &estimate[1..], &clamped, t0, &sched, &mut rng).is_err());
    }

    #[test]
    fn warm_started_sampler_covers_t_start_to_one() {
        let vocab = 4;
        let mut seen = Vec::new();
        let mut model = |x: &[u32], t: f32, _w: bool| -> Result<StepLogits, ModelError> {
            seen.push(t);
            Ok(StepLogits {
                cond: vec![0.0; x.len() * vocab],
                uncond: None,
            })
        };
        let opts = SamplerOptions {
            nfe: 4,
            cfg_scale: 1.0,
            t_start: 0.6,
            ..SamplerOptions::default()
        };
        let mut rng = Rng::new(1);
        sample(&mut model, vec![0; 8], None, vocab, &opts, &mut rng).unwrap();
        let want = [0.6, 0.7, 0.8, 0.9];
        assert_eq!(seen.len(), 4);
        for (t, w) in seen.iter().zip(want) {
            assert!((t - w).abs() < 1e-6, "{seen:?}");
        }
        for bad in [1.0, -0.1, f32::NAN] {
            let o = SamplerOptions {
                t_start: bad,
                ..SamplerOptions::default()
            };
            assert!(matches!(
                o.validate(),
                Err(ModelError::InvalidConfig {
                    field: "sampler.t_start",
                    ..
                })
            ));
        }
    }
}
