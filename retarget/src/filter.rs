//! Output filters of the retargeter, per scalar signal:
//! - the one-euro filter (Casiez et al. 2012): a low-pass whose cut-off rises with speed, so slow
//!   motion loses its jitter while fast motion keeps little lag;
//! - a tracking filter: a critically damped alpha-beta (g-h) tracker, which estimates position
//!   and velocity and follows any motion of constant velocity without lag in steady state (a
//!   low-pass lags it by about `1 / (2 pi cutoff)`); its lag grows with acceleration only.

use serde::Deserialize;

/// Zero-phase low-pass of a whole series (for whole-clip retargeting, where the future frames are
/// known): a second-order Butterworth run forwards, then backwards, so the phase shifts cancel
/// (no lag) and the magnitude response is the Butterworth's squared (-3 dB at about 0.8 x
/// `cutoff_hz`, -80 dB per decade above). The ends are padded with the series' odd reflection,
/// which keeps a slope going through them. Series shorter than 3 samples, or a cut-off at or
/// above the Nyquist frequency, come back unchanged.
pub fn zero_phase_lowpass(series: &[f64], cutoff_hz: f64, fps: f64) -> Vec<f64> {
    let n = series.len();
    if n < 3 || !(cutoff_hz > 0.0 && cutoff_hz < 0.5 * fps) {
        return series.to_vec();
    }
    let k = (std::f64::consts::PI * cutoff_hz / fps).tan();
    let sqrt2 = std::f64::consts::SQRT_2;
    let norm = 1.0 / (1.0 + sqrt2 * k + k * k);
    let b0 = k * k * norm;
    let (b1, b2) = (2.0 * b0, b0);
    let a1 = 2.0 * (k * k - 1.0) * norm;
    let a2 = (1.0 - sqrt2 * k + k * k) * norm;
    // About two periods of the cut-off, as far as the series reaches.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let pad = ((2.0 * fps / cutoff_hz).ceil() as usize).clamp(1, n - 1);
    let (first, last) = (series[0], series[n - 1]);
    let mut x: Vec<f64> = Vec::with_capacity(n + 2 * pad);
    x.extend((1..=pad).rev().map(|i| 2.0 * first - series[i]));
    x.extend_from_slice(series);
    x.extend((1..=pad).map(|i| 2.0 * last - series[n - 1 - i]));
    let run = |x: &mut Vec<f64>| {
        // Started at rest on the first sample: no start-up transient.
        let (mut x1, mut x2, mut y1, mut y2) = (x[0], x[0], x[0], x[0]);
        for v in x.iter_mut() {
            let y = b0 * *v + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
            (x2, x1) = (x1, *v);
            (y2, y1) = (y1, y);
            *v = y;
        }
    };
    run(&mut x);
    x.reverse();
    run(&mut x);
    x.reverse();
    x[pad..pad + n].to_vec()
}

/// Which output filter a preset uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterKind {
    /// [`OneEuroFilter`].
    #[default]
    OneEuro,
    /// [`TrackingFilter`].
    Tracking,
}

/// Critically damped alpha-beta tracker of one scalar signal (see the module doc). With the
/// double pole `theta = exp(-2 pi bandwidth_hz dt)`, the gains are `alpha = 1 - theta^2` and
/// `beta = (1 - theta)^2`, so the same `bandwidth_hz` behaves alike at any frame rate.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingFilter {
    bandwidth_hz: f64,
    /// Position and velocity estimates.
    state: Option<(f64, f64)>,
}

impl TrackingFilter {
    /// A tracker with the given bandwidth (Hz, > 0).
    pub fn new(bandwidth_hz: f64) -> Self {
        TrackingFilter {
            bandwidth_hz,
            state: None,
        }
    }

    /// Filters the next sample `x`, taken `dt_s` after the previous one. The first sample passes
    /// unchanged (velocity 0); a non-positive or non-finite `dt_s` returns the previous output.
    pub fn filter(&mut self, x: f64, dt_s: f64) -> f64 {
        let Some((prev, v)) = self.state else {
            self.state = Some((x, 0.0));
            return x;
        };
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return prev;
        }
        let theta = (-2.0 * std::f64::consts::PI * self.bandwidth_hz * dt_s).exp();
        let (alpha, beta) = (1.0 - theta * theta, (1.0 - theta) * (1.0 - theta));
        let predicted = prev + v * dt_s;
        let residual = x - predicted;
        let y = predicted + alpha * residual;
        self.state = Some((y, v + beta * residual / dt_s));
        y
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.state = None;
    }
}

/// One of the output filters, as the preset chose.
#[derive(Debug, Clone, PartialEq)]
pub enum OutputFilter {
    /// See [`OneEuroFilter`].
    OneEuro(OneEuroFilter),
    /// See [`TrackingFilter`].
    Tracking(TrackingFilter),
}

impl OutputFilter {
    /// Filters the next sample (see the filters' own `filter`).
    pub fn filter(&mut self, x: f64, dt_s: f64) -> f64 {
        match self {
            OutputFilter::OneEuro(f) => f.filter(x, dt_s),
            OutputFilter::Tracking(f) => f.filter(x, dt_s),
        }
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        match self {
            OutputFilter::OneEuro(f) => f.reset(),
            OutputFilter::Tracking(f) => f.reset(),
        }
    }
}

/// One-euro filter of one scalar signal.
#[derive(Debug, Clone, PartialEq)]
pub struct OneEuroFilter {
    min_cutoff_hz: f64,
    beta: f64,
    d_cutoff_hz: f64,
    state: Option<(f64, f64)>,
}

fn alpha(cutoff_hz: f64, dt_s: f64) -> f64 {
    let tau = 1.0 / (2.0 * std::f64::consts::PI * cutoff_hz);
    1.0 / (1.0 + tau / dt_s)
}

impl OneEuroFilter {
    /// A filter with the given cut-off at rest, speed coefficient and derivative cut-off.
    pub fn new(min_cutoff_hz: f64, beta: f64, d_cutoff_hz: f64) -> Self {
        OneEuroFilter {
            min_cutoff_hz,
            beta,
            d_cutoff_hz,
            state: None,
        }
    }

    /// Filters the next sample `x`, taken `dt_s` after the previous one. The first sample passes
    /// unchanged; a non-positive or non-finite `dt_s` returns the previous output.
    pub fn filter(&mut self, x: f64, dt_s: f64) -> f64 {
        let Some((prev, dprev)) = self.state else {
            self.state = Some((x, 0.0));
            return x;
        };
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return prev;
        }
        let dx = (x - prev) / dt_s;
        let d = dprev + alpha(self.d_cutoff_hz, dt_s) * (dx - dprev);
        let cutoff = self.min_cutoff_hz + self.beta * d.abs();
        let y = prev + alpha(cutoff, dt_s) * (x - prev);
        self.state = Some((y, d));
        y
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.state = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use symoflow_motion::rng::Rng;

    #[test]
    fn reduces_jitter_and_follows_a_step() {
        let mut rng = Rng::new(7);
        let mut f = OneEuroFilter::new(1.0, 0.0, 1.0);
        let (mut raw_var, mut out_var) = (0.0, 0.0);
        for i in 0..600 {
            let noise = f64::from(rng.normal()) * 0.01;
            let y = f.filter(noise, 0.01);
            if i > 100 {
                raw_var += noise * noise;
                out_var += y * y;
            }
        }
        assert!(
            out_var < raw_var * 0.2,
            "filtered variance {out_var} vs raw {raw_var}"
        );
        let mut f = OneEuroFilter::new(1.0, 0.5, 1.0);
        let mut y = 0.0;
        for _ in 0..300 {
            y = f.filter(1.0, 0.01);
        }
        assert!((y - 1.0).abs() < 1e-3, "after 3 s of a step: {y}");
    }

    #[test]
    fn tracking_filter_follows_a_ramp_without_lag_and_damps_noise() {
        let mut f = TrackingFilter::new(2.0);
        let dt = 1.0 / 30.0;
        let mut y = 0.0;
        for i in 0..300 {
            y = f.filter(0.5 * f64::from(i) * dt, dt);
        }
        let want = 0.5 * 299.0 * dt;
        assert!(
            (y - want).abs() < 1e-6,
            "after 10 s of a ramp: {y} vs {want}"
        );
        // A first-order low-pass at the same cut-off lags the ramp by 1 / (2 pi f) s.
        let mut lp = OneEuroFilter::new(2.0, 0.0, 1.0);
        let mut z = 0.0;
        for i in 0..300 {
            z = lp.filter(0.5 * f64::from(i) * dt, dt);
        }
        assert!(want - z > 0.03, "the low-pass lags: {z} vs {want}");
        let mut rng = Rng::new(3);
        let mut f = TrackingFilter::new(2.0);
        let (mut raw, mut out) = (0.0, 0.0);
        for i in 0..900 {
            let noise = f64::from(rng.normal()) * 0.01;
            let y = f.filter(noise, dt);
            if i > 60 {
                raw += noise * noise;
                out += y * y;
            }
        }
        assert!(out < raw * 0.8, "filtered variance {out} vs raw {raw}");
        assert_eq!(
            f.filter(5.0, 0.0),
            f.filter(5.0, f64::NAN),
            "bad dt keeps the output"
        );
    }

    #[test]
    fn zero_phase_lowpass_has_no_lag_keeps_ramps_and_removes_noise() {
        let fps = 30.0;
        // A 0.5 Hz sine well below the 3 Hz cut-off comes back in phase and nearly whole.
        let sine: Vec<f64> = (0..300)
            .map(|i| (2.0 * std::f64::consts::PI * 0.5 * f64::from(i) / fps).sin())
            .collect();
        let out = zero_phase_lowpass(&sine, 3.0, fps);
        let worst = sine
            .iter()
            .zip(&out)
            .skip(30)
            .take(240)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "in-band sine changed by {worst}");
        // A ramp is kept to its ends (odd reflection).
        let ramp: Vec<f64> = (0..100).map(|i| 0.01 * f64::from(i)).collect();
        let out = zero_phase_lowpass(&ramp, 3.0, fps);
        for (a, b) in ramp.iter().zip(&out) {
            assert!((a - b).abs() < 1e-5, "ramp {a} -> {b}");
        }
        // Frame-to-frame noise (near Nyquist) is mostly removed.
        let alternating: Vec<f64> = (0..200)
            .map(|i| if i % 2 == 0 { 0.01 } else { -0.01 })
            .collect();
        let out = zero_phase_lowpass(&alternating, 3.0, fps);
        let peak = out
            .iter()
            .skip(20)
            .take(160)
            .map(|v| v.abs())
            .fold(0.0, f64::max);
        assert!(peak < 1e-4, "Nyquist noise left: {peak}");
        // Degenerate input comes back unchanged.
        assert_eq!(zero_phase_lowpass(&[1.0, 2.0], 3.0, fps), vec![1.0, 2.0]);
        assert_eq!(zero_phase_lowpass(&sine, 20.0, fps), sine);
    }
}
