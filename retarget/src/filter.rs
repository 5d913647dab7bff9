//! The one-euro filter (Casiez et al. 2012): a low-pass whose cut-off rises with speed, so slow
//! motion loses its jitter while fast motion keeps little lag.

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
}
