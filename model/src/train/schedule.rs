//! Learning-rate schedules of the paper's Table 5: linear warm-up over a fraction of the
//! iterations, then multiplicative decays at fractions of the iterations.

use serde::{Deserialize, Serialize};

use crate::error::ModelError;

/// `lr(step)` for a run of `total` steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LrSchedule {
    /// Peak learning rate (paper: 2e-4 for both stages).
    pub lr: f64,
    /// Fraction of the steps spent in the linear warm-up (VQ: 0.25; transformer: 0).
    pub warmup_frac: f64,
    /// Fractions of the steps at which the rate is multiplied by `gamma`, ascending.
    pub milestones: Vec<f64>,
    /// Decay factor at each milestone (VQ: 0.1; transformer: 1/3).
    pub gamma: f64,
}

impl LrSchedule {
    /// The VQ-VAE's: 2e-4, warm-up over the first 25 %, x0.1 at 70 % and 85 %.
    pub fn vq_paper() -> Self {
        Self {
            lr: 2e-4,
            warmup_frac: 0.25,
            milestones: vec![0.70, 0.85],
            gamma: 0.1,
        }
    }

    /// The transformer's: 2e-4, x1/3 at 50 %, 70 % and 85 %, no warm-up.
    pub fn flow_paper() -> Self {
        Self {
            lr: 2e-4,
            warmup_frac: 0.0,
            milestones: vec![0.50, 0.70, 0.85],
            gamma: 1.0 / 3.0,
        }
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, reason: String| Err(ModelError::InvalidConfig { field, reason });
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("schedule.lr", format!("must be > 0, got {}", self.lr));
        }
        if !(0.0..1.0).contains(&self.warmup_frac) {
            return bad(
                "schedule.warmup_frac",
                format!("must be in [0, 1), got {}", self.warmup_frac),
            );
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0) {
            return bad("schedule.gamma", format!("must be > 0, got {}", self.gamma));
        }
        let mut last = 0.0;
        for &m in &self.milestones {
            if !(m > last && m < 1.0) {
                return bad(
                    "schedule.milestones",
                    format!(
                        "must be ascending fractions in (0, 1), got {:?}",
                        self.milestones
                    ),
                );
            }
            last = m;
        }
        Ok(())
    }

    /// The rate at `step` (0-based) of `total`.
    pub fn lr_at(&self, step: usize, total: usize) -> f64 {
        let total = total.max(1) as f64;
        let s = step as f64;
        let warmup = (self.warmup_frac * total).floor();
        if s < warmup {
            return self.lr * (s + 1.0) / warmup;
        }
        let passed = self
            .milestones
            .iter()
            .filter(|&&m| s >= (m * total).floor())
            .count();
        self.lr * self.gamma.powi(passed as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vq_schedule_warms_up_then_decays_at_the_milestones() {
        let s = LrSchedule::vq_paper();
        s.validate().ok();
        assert!(s.validate().is_ok());
        let total = 1000;
        assert!((s.lr_at(0, total) - 2e-4 / 250.0).abs() < 1e-12);
        assert!((s.lr_at(249, total) - 2e-4).abs() < 1e-12);
        assert!((s.lr_at(250, total) - 2e-4).abs() < 1e-12);
        assert!((s.lr_at(699, total) - 2e-4).abs() < 1e-12);
        assert!((s.lr_at(700, total) - 2e-5).abs() < 1e-12);
        assert!((s.lr_at(850, total) - 2e-6).abs() < 1e-12);
        assert!((s.lr_at(999, total) - 2e-6).abs() < 1e-12);
    }

    #[test]
    fn flow_schedule_has_three_decays_of_a_third() {
        let s = LrSchedule::flow_paper();
        assert!(s.validate().is_ok());
        assert!((s.lr_at(0, 100) - 2e-4).abs() < 1e-12);
        assert!((s.lr_at(50, 100) - 2e-4 / 3.0).abs() < 1e-12);
        assert!((s.lr_at(99, 100) - 2e-4 / 27.0).abs() < 1e-12);
    }

    #[test]
    fn bad_schedules_name_the_field() {
        let mut s = LrSchedule::vq_paper();
        s.milestones = vec![0.8, 0.5];
        let msg = s.validate().map(|_| ()).err().map(|e| e.to_string());
        assert!(msg.is_some_and(|m| m.contains("milestones")));
        let mut s = LrSchedule::vq_paper();
        s.lr = f64::NAN;
        assert!(s.validate().is_err());
    }
}
