//! The polynomial scheduler of discrete flow matching: `k_t = t^n`, `dk_t = n t^(n-1)`.
//!
//! `k_t` is the probability that a token of the mixture path already equals its target; the
//! sampler's jump rate is `dk_t / (1 - k_t)`.

use serde::{Deserialize, Serialize};

use crate::error::ModelError;

/// `k_t = t^n` with `n > 0` (`n = 1`: the linear path of the paper and of Gat et al.).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolynomialScheduler {
    exponent: f32,
}

impl PolynomialScheduler {
    /// The linear path, `k_t = t`.
    pub const LINEAR: Self = Self { exponent: 1.0 };

    /// A scheduler with exponent `n`; `n` must be finite and at least 1, because for `n < 1`
    /// `dk_t` is infinite at `t = 0` and the first Euler step would be undefined.
    pub fn new(exponent: f32) -> Result<Self, ModelError> {
        if !exponent.is_finite() || exponent < 1.0 {
            return Err(ModelError::InvalidConfig {
                field: "flow.scheduler_exponent",
                reason: format!("must be a finite number >= 1, got {exponent}"),
            });
        }
        Ok(Self { exponent })
    }

    pub fn exponent(&self) -> f32 {
        self.exponent
    }

    /// `k_t = t^n`, with `t` clamped to [0, 1].
    pub fn kappa(&self, t: f32) -> f32 {
        t.clamp(0.0, 1.0).powf(self.exponent)
    }

    /// `dk_t/dt = n t^(n-1)`, with `t` clamped to [0, 1].
    pub fn d_kappa(&self, t: f32) -> f32 {
        let t = t.clamp(0.0, 1.0);
        if self.exponent == 1.0 {
            1.0
        } else {
            self.exponent * t.powf(self.exponent - 1.0)
        }
    }

    /// The CTMC's jump rate towards the sampled target, `dk_t / (1 - k_t)`; infinite at `t = 1`.
    pub fn jump_rate(&self, t: f32) -> f32 {
        let one_minus = 1.0 - self.kappa(t);
        if one_minus <= 0.0 {
            f32::INFINITY
        } else {
            self.d_kappa(t) / one_minus
        }
    }
}

impl Default for PolynomialScheduler {
    fn default() -> Self {
        Self::LINEAR
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn polynomial_values_and_derivative() {
        let s = PolynomialScheduler::new(2.0).unwrap();
        assert_eq!(s.kappa(0.0), 0.0);
        assert_eq!(s.kappa(1.0), 1.0);
        assert!((s.kappa(0.5) - 0.25).abs() < 1e-7);
        assert!((s.d_kappa(0.5) - 1.0).abs() < 1e-7);
        // Central difference agrees with the closed form.
        for &t in &[0.1f32, 0.4, 0.8] {
            let h = 1e-3;
            let fd = (s.kappa(t + h) - s.kappa(t - h)) / (2.0 * h);
            assert!(
                (fd - s.d_kappa(t)).abs() < 1e-3,
                "t={t}: {fd} vs {}",
                s.d_kappa(t)
            );
        }
        assert!((PolynomialScheduler::LINEAR.jump_rate(0.5) - 2.0).abs() < 1e-6);
        assert!(PolynomialScheduler::LINEAR.jump_rate(1.0).is_infinite());
    }

    #[test]
    fn rejects_exponents_below_one_and_nan() {
        assert!(PolynomialScheduler::new(0.5).is_err());
        assert!(PolynomialScheduler::new(f32::NAN).is_err());
        assert!(PolynomialScheduler::new(3.0).is_ok());
    }
}
