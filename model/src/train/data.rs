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
            let person = &clip.persons[rng.below(2)];
            let start = rng.below(person.len() - window + 1);
            out.push(person[start..start + window].to_vec());
        }
        Ok(out)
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
}
