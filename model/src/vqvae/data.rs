//! Motion <-> tensors: a person's [`Motion`] to the normalised 12-per-joint layout, and
//! batches of layouts to the conv layout `(B, 12, 22, T)` and back.

use burn::tensor::{Device, Tensor, TensorData};
use symoflow_motion::Motion;
use symoflow_motion::features::{JOINT_FEATURE_DIM, JointFeatures, encode_person, to_joint_layout};
use symoflow_motion::skeleton::NUM_JOINTS;
use symoflow_motion::stats::NormStats;

use crate::error::ModelError;

/// A person's motion -> normalised joint layout `(T - 1 frames)[22][12]` (the 262-d feature
/// has one frame fewer than the motion because velocities look one frame ahead). Without
/// `stats` the features stay raw.
pub fn motion_to_layout(
    motion: &Motion,
    stats: Option<&NormStats>,
) -> Result<Vec<JointFeatures>, ModelError> {
    let (mut features, _canon) = encode_person(motion)?;
    if let Some(stats) = stats {
        if stats.mean.len() != features.first().map_or(0, |f| f.len())
            || stats.std.len() != stats.mean.len()
        {
            return Err(ModelError::ShapeMismatch {
                what: "normalisation statistics",
                expected: symoflow_motion::features::FEATURE_DIM,
                got: stats.mean.len(),
            });
        }
        for f in features.iter_mut() {
            *f = stats.normalise(f);
        }
    }
    Ok(to_joint_layout(&features))
}

/// Clips of equal length -> `(B, 12, 22, T)`.
pub fn layouts_to_tensor(
    clips: &[&[JointFeatures]],
    device: &Device,
) -> Result<Tensor<4>, ModelError> {
    let b = clips.len();
    let t = clips.first().map_or(0, |c| c.len());
    if b == 0 || t == 0 {
        return Err(ModelError::TensorShape {
            what: "motion batch",
            expected: "at least one clip of at least one frame".into(),
            got: format!("{b} clips of {t} frames"),
        });
    }
    let mut data = vec![0.0f32; b * JOINT_FEATURE_DIM * NUM_JOINTS * t];
    for (bi, clip) in clips.iter().enumerate() {
        if clip.len() != t {
            return Err(ModelError::ShapeMismatch {
                what: "clip length in a batch",
                expected: t,
                got: clip.len(),
            });
        }
        for (ti, frame) in clip.iter().enumerate() {
            for (j, row) in frame.iter().enumerate() {
                for (f, &v) in row.iter().enumerate() {
                    if !v.is_finite() {
                        return Err(ModelError::NonFiniteInput {
                            what: "motion features",
                        });
                    }
                    data[((bi * JOINT_FEATURE_DIM + f) * NUM_JOINTS + j) * t + ti] = v;
                }
            }
        }
    }
    Ok(Tensor::from_data(
        TensorData::new(data, [b, JOINT_FEATURE_DIM, NUM_JOINTS, t]),
        device,
    ))
}

/// `(B, 12, 22, T)` -> per clip `(T)[22][12]`.
pub fn tensor_to_layouts(x: Tensor<4>) -> Result<Vec<Vec<JointFeatures>>, ModelError> {
    let [b, d, j, t] = x.dims();
    if d != JOINT_FEATURE_DIM || j != NUM_JOINTS {
        return Err(ModelError::TensorShape {
            what: "motion tensor",
            expected: format!("(B, {JOINT_FEATURE_DIM}, {NUM_JOINTS}, T)"),
            got: format!("{:?}", [b, d, j, t]),
        });
    }
    let data = x.into_data().convert::<f32>();
    let values = data
        .as_slice::<f32>()
        .map_err(|e| ModelError::TensorShape {
            what: "motion tensor data",
            expected: "f32 values".into(),
            got: format!("{e:?}"),
        })?;
    let mut out = vec![vec![[[0.0f32; JOINT_FEATURE_DIM]; NUM_JOINTS]; t]; b];
    for (bi, clip) in out.iter_mut().enumerate() {
        for (ti, frame) in clip.iter_mut().enumerate() {
            for (ji, row) in frame.iter_mut().enumerate() {
                for (f, v) in row.iter_mut().enumerate() {
                    *v = values[((bi * JOINT_FEATURE_DIM + f) * NUM_JOINTS + ji) * t + ti];
                }
            }
        }
    }
    Ok(out)
}
