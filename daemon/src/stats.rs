//! Figures the daemon reports: recent samples with their percentiles.

use serde::{Serialize, Serializer};

/// Samples kept for percentiles.
pub const SAMPLES_KEPT: usize = 4096;

/// The most recent [`SAMPLES_KEPT`] values of a measurement, and how many there were; serialised
/// as `{count, p50, p99, max, mean}`.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    values: Vec<f64>,
    next: usize,
    count: u64,
}

impl Samples {
    pub fn push(&mut self, v: f64) {
        if !v.is_finite() {
            return;
        }
        self.count += 1;
        if self.values.len() < SAMPLES_KEPT {
            self.values.push(v);
        } else {
            self.values[self.next] = v;
            self.next = (self.next + 1) % SAMPLES_KEPT;
        }
    }

    /// Values measured (all of them, not only those kept).
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q` quantile (0..=1) of the kept values (nearest rank).
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.values.is_empty() {
            return None;
        }
        let mut v = self.values.clone();
        v.sort_by(f64::total_cmp);
        let i = ((q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
        Some(v[i])
    }

    pub fn max(&self) -> Option<f64> {
        self.values.iter().copied().reduce(f64::max)
    }

    pub fn mean(&self) -> Option<f64> {
        (!self.values.is_empty())
            .then(|| self.values.iter().sum::<f64>() / self.values.len() as f64)
    }

    /// The summary as serialised.
    pub fn summary(&self) -> Summary {
        Summary {
            count: self.count,
            p50: self.quantile(0.5),
            p99: self.quantile(0.99),
            max: self.max(),
            mean: self.mean(),
        }
    }
}

/// Count and percentiles of a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize, Default)]
pub struct Summary {
    pub count: u64,
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
    pub mean: Option<f64>,
}

impl Serialize for Samples {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.summary().serialize(s)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank_and_bounded_memory() {
        let mut s = Samples::default();
        for i in 1..=100 {
            s.push(f64::from(i));
        }
        s.push(f64::NAN);
        assert_eq!(s.quantile(0.5), Some(50.0));
        assert_eq!(s.quantile(0.99), Some(99.0));
        assert_eq!(s.count(), 100);
        for _ in 0..10_000 {
            s.push(1.0);
        }
        assert_eq!(s.values.len(), SAMPLES_KEPT);
        assert_eq!(s.quantile(0.99), Some(1.0));
    }
}

/// The process's resident and peak resident set, MB (`VmRSS`, `VmHWM` of
/// `/proc/self/status`, read once); None where there is no procfs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Memory {
    pub rss: Option<f64>,
    pub peak_rss: Option<f64>,
}

/// Reads [`Memory`].
pub fn memory_mb() -> Memory {
    let Ok(text) = std::fs::read_to_string("/proc/self/status") else {
        return Memory::default();
    };
    let mb = |key: &str| -> Option<f64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / 1024.0)
    };
    Memory {
        rss: mb("VmRSS:"),
        peak_rss: mb("VmHWM:"),
    }
}
