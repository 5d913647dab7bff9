//! Quality metrics of a retargeted trajectory, as pure functions over point series: end-effector
//! error statistics and jitter (mean |jerk|).
//!
//! Jitter is defined once, for both sides of the comparison: for every tracked point and every
//! window of four consecutive frames, the third finite difference
//! `(p[t+3] - 3 p[t+2] + 3 p[t+1] - p[t]) * fps^3` (m/s^3), and its Euclidean norm averaged over
//! all windows and points. The input side is the scaled human target a robot frame is asked to
//! follow, the output side the robot frame's forward-kinematics position at the same frames, so
//! the two are in the same units and the same frame.

use glam::DVec3;

/// Mean |third finite difference| * fps^3 of a set of point series (`series[t][k]`: point `k`
/// at frame `t`), m/s^3 for positions in m. `None` with fewer than four frames, no points, or
/// rows of different lengths.
pub fn mean_abs_jerk(series: &[Vec<DVec3>], fps: f64) -> Option<f64> {
    let points = series.first()?.len();
    if series.len() < 4 || points == 0 || series.iter().any(|row| row.len() != points) {
        return None;
    }
    let mut sum = 0.0;
    let mut n = 0usize;
    for w in series.windows(4) {
        for k in 0..points {
            let d = w[3][k] - 3.0 * w[2][k] + 3.0 * w[1][k] - w[0][k];
            sum += d.length();
            n += 1;
        }
    }
    Some(sum / n as f64 * fps.powi(3))
}

/// Mean |third finite difference| * fps^3 of scalar series (`series[t][k]`), e.g. joint angles
/// in rad/s^3. Same conventions as [`mean_abs_jerk`].
pub fn mean_abs_jerk_scalar(series: &[Vec<f64>], fps: f64) -> Option<f64> {
    let points = series.first()?.len();
    if series.len() < 4 || points == 0 || series.iter().any(|row| row.len() != points) {
        return None;
    }
    let mut sum = 0.0;
    let mut n = 0usize;
    for w in series.windows(4) {
        for k in 0..points {
            sum += (w[3][k] - 3.0 * w[2][k] + 3.0 * w[1][k] - w[0][k]).abs();
            n += 1;
        }
    }
    Some(sum / n as f64 * fps.powi(3))
}

/// Mean and maximum of a set of distances (m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorStats {
    /// Mean (m).
    pub mean_m: f64,
    /// Maximum (m).
    pub max_m: f64,
    /// Number of samples.
    pub samples: usize,
}

impl ErrorStats {
    /// Statistics of `errors`; all zero when empty.
    pub fn of(errors: impl IntoIterator<Item = f64>) -> Self {
        let mut s = ErrorStats::default();
        let mut sum = 0.0;
        for e in errors {
            sum += e;
            s.max_m = s.max_m.max(e);
            s.samples += 1;
        }
        if s.samples > 0 {
            s.mean_m = sum / s.samples as f64;
        }
        s
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn jerk_of_a_cubic_is_its_third_derivative() {
        // p(t) = a t^3 along x: jerk 6a everywhere, and the third difference is exact.
        let fps = 30.0;
        let a = 0.5;
        let series: Vec<Vec<DVec3>> = (0..10)
            .map(|i| {
                let t = i as f64 / fps;
                vec![DVec3::new(a * t * t * t, 1.0, 0.0), DVec3::splat(2.0)]
            })
            .collect();
        let j = mean_abs_jerk(&series, fps).unwrap();
        // Two points, one with jerk 6a, one still.
        assert!((j - 3.0 * a).abs() < 1e-9, "{j}");
        let scalar: Vec<Vec<f64>> = series.iter().map(|r| vec![r[0].x]).collect();
        assert!((mean_abs_jerk_scalar(&scalar, fps).unwrap() - 6.0 * a).abs() < 1e-9);
    }

    #[test]
    fn jerk_of_a_parabola_is_zero_and_noise_is_not() {
        let series: Vec<Vec<DVec3>> = (0..8)
            .map(|i| vec![DVec3::new((i * i) as f64, 0.0, 0.0)])
            .collect();
        assert!(mean_abs_jerk(&series, 60.0).unwrap().abs() < 1e-9);
        let noisy: Vec<Vec<DVec3>> = (0..8)
            .map(|i| vec![DVec3::new(if i % 2 == 0 { 0.01 } else { 0.0 }, 0.0, 0.0)])
            .collect();
        // Alternating 0.01 / 0 m: each third difference is 1 + 3 = 4 times 0.01.
        assert!((mean_abs_jerk(&noisy, 1.0).unwrap() - 0.04).abs() < 1e-12);
    }

    #[test]
    fn short_or_ragged_series_have_no_jerk() {
        assert_eq!(mean_abs_jerk(&vec![vec![DVec3::ZERO]; 3], 30.0), None);
        assert_eq!(mean_abs_jerk(&[], 30.0), None);
        let ragged = vec![
            vec![DVec3::ZERO],
            vec![],
            vec![DVec3::ZERO],
            vec![DVec3::ZERO],
        ];
        assert_eq!(mean_abs_jerk(&ragged, 30.0), None);
    }

    #[test]
    fn error_stats() {
        let s = ErrorStats::of([0.1, 0.3, 0.2]);
        assert!((s.mean_m - 0.2).abs() < 1e-12);
        assert_eq!(s.max_m, 0.3);
        assert_eq!(s.samples, 3);
        assert_eq!(ErrorStats::of([]), ErrorStats::default());
    }
}
