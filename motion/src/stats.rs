//! Normalisation statistics: a per-column mean and std of the 262-d feature, computed on a
//! training split, saved as JSON beside a model and loaded back with checks.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{ReadError, ReadErrorKind, WriteError, read_io};
use crate::features::{FEATURE_DIM, Feature262, encode_pair};
use crate::interhuman::{InterHumanDir, Split};
use crate::npy::write_atomic;

/// Smallest std used when normalising: constant columns (e.g. contacts never set) would
/// otherwise divide by zero.
pub const MIN_STD: f32 = 1e-5;
const FORMAT: &str = "symoflow-norm-stats/1";

/// Per-column z-score statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormStats {
    format: String,
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    /// Number of feature frames the statistics were computed on.
    pub frames: u64,
}

/// Streaming accumulator (Welford, in f64) for [`NormStats`].
#[derive(Debug, Clone)]
pub struct NormStatsBuilder {
    n: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl Default for NormStatsBuilder {
    fn default() -> Self {
        Self {
            n: 0,
            mean: vec![0.0; FEATURE_DIM],
            m2: vec![0.0; FEATURE_DIM],
        }
    }
}

impl NormStatsBuilder {
    pub fn add(&mut self, frames: &[Feature262]) {
        for f in frames {
            self.n += 1;
            let n = self.n as f64;
            for (k, &v) in f.iter().enumerate() {
                let v = f64::from(v);
                let d = v - self.mean[k];
                self.mean[k] += d / n;
                self.m2[k] += d * (v - self.mean[k]);
            }
        }
    }

    /// Population std (as numpy's default), floored at [`MIN_STD`].
    pub fn finish(&self) -> NormStats {
        let n = self.n.max(1) as f64;
        NormStats {
            format: FORMAT.into(),
            mean: self.mean.iter().map(|&m| m as f32).collect(),
            std: self
                .m2
                .iter()
                .map(|&m2| ((m2 / n).sqrt() as f32).max(MIN_STD))
                .collect(),
            frames: self.n,
        }
    }
}

impl NormStats {
    /// Statistics over a set of clips' features.
    pub fn compute<'a>(clips: impl IntoIterator<Item = &'a [Feature262]>) -> Self {
        let mut b = NormStatsBuilder::default();
        for c in clips {
            b.add(c);
        }
        b.finish()
    }

    /// Statistics of a dataset split: both persons of every clip, encoded with the two-person
    /// relative canonicalisation ([`crate::features::encode_pair`]), as the model sees them.
    /// Clips shorter than two frames cannot be encoded and are an error naming the clip.
    pub fn compute_on_split(dir: &InterHumanDir, split: Split) -> Result<Self, ReadError> {
        let mut b = NormStatsBuilder::default();
        for id in dir.split_ids(split)? {
            let clip = dir.read_clip(&id)?;
            let pf = encode_pair(&clip).map_err(|e| ReadError::new(dir.person_path(1, &id), e))?;
            b.add(&pf.person1);
            b.add(&pf.person2);
        }
        if b.n == 0 {
            return Err(ReadError::new(
                dir.root().join(split.file_name()),
                ReadErrorKind::ZeroLength,
            ));
        }
        Ok(b.finish())
    }

    pub fn normalise(&self, f: &Feature262) -> Feature262 {
        std::array::from_fn(|k| (f[k] - self.mean[k]) / self.std[k])
    }

    pub fn denormalise(&self, f: &Feature262) -> Feature262 {
        std::array::from_fn(|k| f[k] * self.std[k] + self.mean[k])
    }

    pub fn save(&self, path: &Path) -> Result<(), WriteError> {
        let json = serde_json::to_vec_pretty(self)
            .map_err(|e| WriteError::new(path, std::io::Error::other(e)))?;
        write_atomic(path, &json)
    }

    pub fn load(path: &Path) -> Result<Self, ReadError> {
        let text = read_io(path, std::fs::read_to_string(path))?;
        let s: NormStats = serde_json::from_str(&text).map_err(|e| {
            ReadError::new(
                path,
                ReadErrorKind::Parse {
                    line: e.line(),
                    message: e.to_string(),
                },
            )
        })?;
        let invalid = |m: String| ReadError::new(path, ReadErrorKind::Invalid(m));
        if s.format != FORMAT {
            return Err(invalid(format!(
                "format {:?}, expected {FORMAT:?}",
                s.format
            )));
        }
        if s.mean.len() != FEATURE_DIM || s.std.len() != FEATURE_DIM {
            return Err(invalid(format!(
                "mean has {} and std {} columns, expected {FEATURE_DIM}",
                s.mean.len(),
                s.std.len()
            )));
        }
        if let Some(k) = s.mean.iter().chain(&s.std).position(|v| !v.is_finite()) {
            return Err(invalid(format!(
                "non-finite value in column {}",
                k % FEATURE_DIM
            )));
        }
        if let Some(k) = s.std.iter().position(|&v| v <= 0.0) {
            return Err(invalid(format!("std of column {k} is not positive")));
        }
        Ok(s)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn matches_direct_mean_and_std_and_round_trips() {
        let frames: Vec<Feature262> = (0..50)
            .map(|i| std::array::from_fn(|k| ((i * 7 + k) % 13) as f32 * 0.1))
            .collect();
        let s = NormStats::compute([&frames[..20], &frames[20..]]);
        for k in [0, 5, 261] {
            let m = frames.iter().map(|f| f64::from(f[k])).sum::<f64>() / 50.0;
            let v = frames
                .iter()
                .map(|f| (f64::from(f[k]) - m).powi(2))
                .sum::<f64>()
                / 50.0;
            assert!((f64::from(s.mean[k]) - m).abs() < 1e-5);
            assert!((f64::from(s.std[k]) - v.sqrt()).abs() < 1e-5);
        }
        let n = s.normalise(&frames[3]);
        let back = s.denormalise(&n);
        assert!(
            back.iter()
                .zip(&frames[3])
                .all(|(a, b)| (a - b).abs() < 1e-5)
        );

        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("stats.json");
        s.save(&p).unwrap();
        assert_eq!(NormStats::load(&p).unwrap(), s);
    }

    #[test]
    fn split_statistics_cover_both_persons_of_the_split_only() {
        use crate::InteractionClip;
        use crate::testing::random_motion;
        let dir = tempfile::tempdir().unwrap();
        let ds = InterHumanDir::new(dir.path());
        let mut ids = Vec::new();
        for i in 0..3u64 {
            let len = 5 + i as usize;
            let clip = InteractionClip::new(
                format!("{i}"),
                [random_motion(i, len), random_motion(i + 9, len)],
                vec!["c".into()],
            )
            .unwrap();
            ds.write_clip(&clip).unwrap();
            ids.push(format!("{i}"));
        }
        ds.write_splits(&ids[..2], &ids[2..], &[]).unwrap();
        let s = NormStats::compute_on_split(&ds, Split::Train).unwrap();
        // Two clips of 5 and 6 frames, two persons each: 2 * (4 + 5) feature frames.
        assert_eq!(s.frames, 18);
        let mut direct = NormStatsBuilder::default();
        for id in &ids[..2] {
            let pf = encode_pair(&ds.read_clip(id).unwrap()).unwrap();
            direct.add(&pf.person1);
            direct.add(&pf.person2);
        }
        assert_eq!(direct.finish(), s);
        assert!(matches!(
            NormStats::compute_on_split(&ds, Split::Test)
                .unwrap_err()
                .kind,
            ReadErrorKind::ZeroLength
        ));
    }

    #[test]
    fn constant_columns_do_not_divide_by_zero_and_bad_files_fail() {
        let s = NormStats::compute([&[[1.0f32; FEATURE_DIM]; 3][..]]);
        assert!(s.std.iter().all(|&v| v == MIN_STD));
        assert!(
            s.normalise(&[1.0; FEATURE_DIM])
                .iter()
                .all(|v| v.is_finite())
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.json");
        std::fs::write(
            &p,
            r#"{"format":"symoflow-norm-stats/1","mean":[0.0],"std":[1.0],"frames":1}"#,
        )
        .unwrap();
        let e = NormStats::load(&p).unwrap_err();
        assert!(e.to_string().contains("262"), "{e}");
        std::fs::write(&p, "{not json").unwrap();
        assert!(matches!(
            NormStats::load(&p).unwrap_err().kind,
            ReadErrorKind::Parse { .. }
        ));
    }
}
