//! Training data: an InterHuman-layout folder read into normalised two-person clips (the
//! relative canonicalisation of [`symoflow_motion::features::encode_pair`]: person 1 in its
//! own frame, person 2 in person 1's), with the swap and mirror augmentations, and random
//! fixed-length windows for the VQ-VAE and the flow transformer.

use std::path::Path;

use symoflow_motion::InteractionClip;
use symoflow_motion::features::{JointFeatures, encode_pair, to_joint_layout};
use symoflow_motion::interhuman::{InterHumanDir, Split};
use symoflow_motion::rng::Rng;
use symoflow_motion::stats::NormStats;

use crate::config::VqVaeConfig;
use crate::error::ModelError;

/// One clip as the model sees it: both persons in the normalised 12-per-joint layout
/// (`T - 1` frames, equal for both) and its captions.
#[derive(Debug, Clone, PartialEq)]
pub struct PairClip {
    /// Clip id, with `+swap` / `+mirror` for augmented copies.
    pub id: String,
    pub persons: [Vec<JointFeatures>; 2],
    pub captions: Vec<String>,
}

impl PairClip {
    pub fn frames(&self) -> usize {
        self.persons[0].len()
    }
}

/// Which augmented copies of every clip to add.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Augment {
    /// Persons swapped, so either person is the canonical one.
    pub swap: bool,
    /// Left/right mirrored motion and caption.
    pub mirror: bool,
}

impl Augment {
    pub const NONE: Self = Self {
        swap: false,
        mirror: false,
    };
    pub const ALL: Self = Self {
        swap: true,
        mirror: true,
    };
}

/// Normalised clips of one split.
#[derive(Debug, Clone)]
pub struct MotionDataset {
    pub clips: Vec<PairClip>,
    pub stats: NormStats,
}

/// Encode `clip` to the normalised layout.
pub fn pair_clip(clip: &InteractionClip, stats: &NormStats) -> Result<PairClip, ModelError> {
    let pf = encode_pair(clip)?;
    let norm = |feats: Vec<symoflow_motion::features::Feature262>| {
        let normed: Vec<_> = feats.iter().map(|f| stats.normalise(f)).collect();
        to_joint_layout(&normed)
    };
    Ok(PairClip {
        id: clip.id.clone(),
        persons: [norm(pf.person1), norm(pf.person2)],
        captions: clip.captions.clone(),
    })
}

impl MotionDataset {
    /// Read `split` of `dir`. Statistics: the given ones (a model's), else computed on this
    /// split's original (not augmented) clips. Every clip must have at least `min_frames`
    /// feature frames; shorter ones are an error naming the clip.
    pub fn load(
        dir: &Path,
        split: Split,
        stats: Option<&NormStats>,
        augment: Augment,
        min_frames: usize,
    ) -> Result<Self, ModelError> {
        let data = InterHumanDir::new(dir);
        let ids = data.split_ids(split)?;
        if ids.is_empty() {
            return Err(ModelError::DatasetContent {
                path: dir.join(split.file_name()),
                reason: format!("the {} split lists no clips", split.name()),
            });
        }
        let mut raw = Vec::with_capacity(ids.len());
        for id in &ids {
            let clip = data.read_clip(id)?;
            let t = clip.persons[0].frames().len();
            if t < min_frames + 1 {
                return Err(ModelError::DatasetContent {
                    path: data.person_path(1, id),
                    reason: format!(
                        "clip '{id}' has {t} frames; training windows need at least {}",
                        min_frames + 1
                    ),
                });
            }
            if clip.captions.is_empty() {
                return Err(ModelError::DatasetContent {
                    path: data.annot_path(id),
                    reason: format!("clip '{id}' has no caption"),
                });
            }
            raw.push(clip);
        }
        let stats = match stats {
            Some(s) => s.clone(),
            None => {
                let mut all = Vec::new();
                for clip in &raw {
                    let pf = encode_pair(clip)?;
                    all.push(pf.person1);
                    all.push(pf.person2);
                }
                NormStats::compute(all.iter().map(|v| v.as_slice()))
            }
        };
        let mut clips = Vec::new();
        for clip in &raw {
            let mut variants = vec![clip.clone()];
            if augment.swap {
                let mut s = clip.swapped();
                s.id = format!("{}+swap", clip.id);
                variants.push(s);
            }
            if augment.mirror {
                for v in variants.clone() {
                    let mut m = v.mirrored();
                    m.id = format!("{}+mirror", v.id);
                    variants.push(m);
                }
            }
            for v in &variants {
                clips.push(pair_clip(v, &stats)?);
            }
        }
        Ok(Self { clips, stats })
    }

    /// Total feature frames over clips and persons.
    pub fn frames(&self) -> usize {
        self.clips.iter().map(|c| 2 * c.frames()).sum()
    }

    /// `batch` random single-person windows of `window` frames (for the VQ-VAE).
    pub fn vq_windows(
        &self,
        batch: usize,
        window: usize,
        rng: &mut Rng,
    ) -> Result<Vec<Vec<JointFeatures>>, ModelError> {
        check_window(window)?;
        let usable: Vec<&PairClip> = self.clips.iter().filter(|c| c.frames() >= window).collect();
        if usable.is_empty() {
            return Err(ModelError::InvalidConfig {
                field: "window",
                reason: format!("no clip has {window} frames"),
            });
        }
        let mut out = Vec::with_capacity(batch);
        for _ in 0..batch {
            let clip = usable[rng.below(usable.len())];
            out.push(random_window(&clip.persons[rng.below(2)], window, rng));
        }
        Ok(out)
    }

    /// As [`Self::vq_windows`], but the (clip, person) of each window drawn by `balance`
    /// with probability `share`, else uniformly.
    pub fn vq_windows_balanced(
        &self,
        batch: usize,
        window: usize,
        balance: &PositionBalance,
        share: f32,
        rng: &mut Rng,
    ) -> Result<Vec<Vec<JointFeatures>>, ModelError> {
        check_window(window)?;
        let mut out = Vec::with_capacity(batch);
        for _ in 0..batch {
            let (c, p) = if rng.bool(share) {
                balance.draw(rng)
            } else {
                balance.draw_uniform(rng)
            };
            let person = &self.clips[c].persons[p];
            if person.len() < window {
                return Err(ModelError::InvalidConfig {
                    field: "window",
                    reason: format!("clip '{}' has fewer than {window} frames", self.clips[c].id),
                });
            }
            out.push(random_window(person, window, rng));
        }
        Ok(out)
    }
}

/// A `window`-frame slice of `person` at a random start (`person` has at least `window`).
fn random_window(person: &[JointFeatures], window: usize, rng: &mut Rng) -> Vec<JointFeatures> {
    let start = rng.below(person.len() - window + 1);
    person[start..start + window].to_vec()
}

/// Sampling weights of a dataset's (clip, person) motions that even out where the root stands:
/// each motion weighs the mean over its frames of 1 / (share of all the set's frames whose root
/// falls in the same [`Self::CELL_M`] square of the floor), capped at [`Self::MAX_RATIO`] times
/// the mean weight.
/// In the canonical frame most partners stand straight ahead; the rare sideways placements
/// (approach clips) are what a VQ-VAE fed uniformly learns last.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionBalance {
    /// (clip, person) and the cumulative weight up to and including it.
    cumulative: Vec<(usize, usize, f64)>,
}

impl PositionBalance {
    pub const CELL_M: f32 = 0.25;
    pub const MAX_RATIO: f64 = 10.0;

    /// Weights over the clips of `set` with at least `window` frames.
    pub fn new(
        set: &MotionDataset,
        norm: &crate::vqvae::JointNorm,
        window: usize,
    ) -> Result<Self, ModelError> {
        let cell = |f: &JointFeatures| -> (i64, i64) {
            let m = |k: usize| f[0][k] * norm.std[0][k] + norm.mean[0][k];
            let q = |v: f32| (v / Self::CELL_M).floor() as i64;
            (q(m(0)), q(m(2)))
        };
        let motions: Vec<(usize, usize)> = set
            .clips
            .iter()
            .enumerate()
            .filter(|(_, c)| c.frames() >= window)
            .flat_map(|(i, _)| [(i, 0), (i, 1)])
            .collect();
        if motions.is_empty() {
            return Err(ModelError::InvalidConfig {
                field: "window",
                reason: format!("no clip has {window} frames"),
            });
        }
        let cells: Vec<Vec<(i64, i64)>> = motions
            .iter()
            .map(|&(c, p)| set.clips[c].persons[p].iter().map(cell).collect())
            .collect();
        let mut counts = std::collections::HashMap::<(i64, i64), usize>::new();
        for &k in cells.iter().flatten() {
            *counts.entry(k).or_default() += 1;
        }
        let total = cells.iter().map(Vec::len).sum::<usize>() as f64;
        let raw: Vec<f64> = cells
            .iter()
            .map(|m| m.iter().map(|k| total / counts[k] as f64).sum::<f64>() / m.len() as f64)
            .collect();
        let mean = raw.iter().sum::<f64>() / raw.len() as f64;
        let mut acc = 0.0;
        let cumulative = motions
            .iter()
            .zip(&raw)
            .map(|(&(c, p), w)| {
                acc += w.min(Self::MAX_RATIO * mean);
                (c, p, acc)
            })
            .collect();
        Ok(Self { cumulative })
    }

    /// The weight of each (clip, person), as a share of the whole (sums to 1).
    pub fn shares(&self) -> Vec<(usize, usize, f64)> {
        let total = self.total();
        let mut prev = 0.0;
        self.cumulative
            .iter()
            .map(|&(c, p, acc)| {
                let w = (acc - prev) / total;
                prev = acc;
                (c, p, w)
            })
            .collect()
    }

    fn total(&self) -> f64 {
        self.cumulative.last().map_or(0.0, |l| l.2)
    }

    fn draw_uniform(&self, rng: &mut Rng) -> (usize, usize) {
        let (c, p, _) = self.cumulative[rng.below(self.cumulative.len())];
        (c, p)
    }

    fn draw(&self, rng: &mut Rng) -> (usize, usize) {
        let u = f64::from(rng.f32()) * self.total();
        let i = self.cumulative.partition_point(|l| l.2 <= u);
        let (c, p, _) = self.cumulative[i.min(self.cumulative.len() - 1)];
        (c, p)
    }
}

/// Windows are whole latent steps.
pub fn check_window(window: usize) -> Result<(), ModelError> {
    let d = VqVaeConfig::TIME_DOWNSAMPLE;
    if window == 0 || !window.is_multiple_of(d) {
        return Err(ModelError::InvalidConfig {
            field: "window",
            reason: format!("must be a positive multiple of {d} frames, got {window}"),
        });
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use symoflow_motion::synth::{SynthOptions, write_dataset};

    #[test]
    fn loads_augments_and_windows_a_synthetic_set() {
        let tmp = tempfile::tempdir().unwrap();
        write_dataset(tmp.path(), &SynthOptions { clips: 24, seed: 3 }).unwrap();
        let plain = MotionDataset::load(tmp.path(), Split::Train, None, Augment::NONE, 64).unwrap();
        let aug = MotionDataset::load(tmp.path(), Split::Train, None, Augment::ALL, 64).unwrap();
        assert_eq!(aug.clips.len(), 4 * plain.clips.len());
        assert_eq!(aug.stats, plain.stats);
        assert!(aug.clips.iter().any(|c| c.id.ends_with("+swap+mirror")));
        // Normalised: position columns of the original clips have about zero mean.
        let mut sum = 0.0f64;
        let mut n = 0usize;
        for c in &plain.clips {
            for f in &c.persons[0] {
                sum += f64::from(f[5][1]);
                n += 1;
            }
        }
        assert!((sum / n as f64).abs() < 0.5, "{}", sum / n as f64);
        let mut rng = Rng::new(1);
        let w = aug.vq_windows(5, 64, &mut rng).unwrap();
        assert_eq!(w.len(), 5);
        assert!(w.iter().all(|x| x.len() == 64));
        assert!(aug.vq_windows(1, 62, &mut rng).is_err());
        assert!(aug.vq_windows(1, 1 << 20, &mut rng).is_err());
    }

    #[test]
    fn missing_and_short_data_are_errors_naming_the_file() {
        let tmp = tempfile::tempdir().unwrap();
        let err = MotionDataset::load(tmp.path(), Split::Train, None, Augment::NONE, 64)
            .unwrap_err()
            .to_string();
        assert!(err.contains("train.txt"), "{err}");
        write_dataset(tmp.path(), &SynthOptions { clips: 12, seed: 3 }).unwrap();
        let err = MotionDataset::load(tmp.path(), Split::Train, None, Augment::NONE, 100_000)
            .unwrap_err()
            .to_string();
        assert!(err.contains("frames"), "{err}");
    }

    #[test]
    fn position_balance_favours_rare_root_placements() {
        let tmp = tempfile::tempdir().unwrap();
        write_dataset(tmp.path(), &SynthOptions { clips: 40, seed: 5 }).unwrap();
        let set = MotionDataset::load(tmp.path(), Split::Train, None, Augment::NONE, 32).unwrap();
        let norm = crate::vqvae::JointNorm::from_stats(&set.stats).unwrap();
        let balance = PositionBalance::new(&set, &norm, 32).unwrap();
        let shares = balance.shares();
        assert_eq!(shares.len(), 2 * set.clips.len());
        let total: f64 = shares.iter().map(|s| s.2).sum();
        assert!((total - 1.0).abs() < 1e-9, "{total}");
        // Person 1 stands at the canonical origin; the partner stands anywhere else, so a
        // partner's cells are rarer and weigh more on average.
        let mean = |p: usize| {
            let w: Vec<f64> = shares.iter().filter(|s| s.1 == p).map(|s| s.2).collect();
            w.iter().sum::<f64>() / w.len() as f64
        };
        assert!(mean(1) > mean(0), "{} vs {}", mean(1), mean(0));
        // The cap: no motion above MAX_RATIO x the uniform share (a little slack for the
        // renormalisation after capping).
        let uniform = 1.0 / shares.len() as f64;
        let max = shares.iter().map(|s| s.2).fold(0.0, f64::max);
        assert!(
            max <= PositionBalance::MAX_RATIO * uniform * 1.5,
            "{max} vs {uniform}"
        );
        // Draws follow the shares and are deterministic per seed.
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let wa = set
            .vq_windows_balanced(64, 32, &balance, 0.5, &mut a)
            .unwrap();
        let wb = set
            .vq_windows_balanced(64, 32, &balance, 0.5, &mut b)
            .unwrap();
        assert_eq!(wa, wb);
        assert!(wa.iter().all(|w| w.len() == 32));
        assert!(
            set.vq_windows_balanced(1, 30, &balance, 1.0, &mut a)
                .is_err()
        );
    }
}
