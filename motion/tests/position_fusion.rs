//! `fuse_position_channels`: positions read together with the velocity channels — known
//! answers on a clip whose velocities are exact and whose positions carry a wobble.
#![allow(clippy::unwrap_used)]

use symoflow_motion::MotionError;
use symoflow_motion::features::{
    Feature262, canonical_positions, encode_pair, fuse_position_channels,
};
use symoflow_motion::synth::generate_clip;

fn mean_accel(features: &[Feature262]) -> f32 {
    let p = canonical_positions(features).unwrap();
    let mut sum = 0.0;
    let mut n = 0;
    for t in 1..p.len() - 1 {
        for j in 0..22 {
            sum += (p[t + 1][j] - p[t][j] * 2.0 + p[t - 1][j]).length();
            n += 1;
        }
    }
    sum / n as f32
}

fn clip() -> Vec<Feature262> {
    encode_pair(&generate_clip(0, 0).clip).unwrap().person2
}

#[test]
fn consistent_channels_stay_and_a_wobble_in_the_positions_goes() {
    let truth = clip();
    // Positions and velocities that agree are a fixed point (to rounding), at any weight.
    for w in [1.0, 16.0, 200.0] {
        let fused = fuse_position_channels(&truth, w).unwrap();
        for (a, b) in fused.iter().zip(&truth) {
            for col in 0..132 {
                assert!(
                    (a[col] - b[col]).abs() < 2e-4,
                    "w {w}, column {col}: {} vs {}",
                    a[col],
                    b[col]
                );
            }
            assert_eq!(a[132..], b[132..], "rotations and contacts are kept");
        }
    }
    // Weight 0: unchanged.
    assert_eq!(fuse_position_channels(&truth, 0.0).unwrap(), truth);

    // A 1 cm alternating wobble on the positions only, exact velocities: the fusion removes
    // most of it, more at a higher weight, and stays near the true positions.
    let mut noisy = truth.clone();
    for (t, f) in noisy.iter_mut().enumerate() {
        let d = if t % 2 == 0 { 0.01 } else { -0.01 };
        for v in &mut f[..66] {
            *v += d;
        }
    }
    let (a_true, a_noisy) = (mean_accel(&truth), mean_accel(&noisy));
    assert!(a_noisy > 20.0 * a_true, "{a_noisy} vs {a_true}");
    let mut last = a_noisy;
    for w in [1.0, 16.0, 64.0] {
        let fused = fuse_position_channels(&noisy, w).unwrap();
        let a = mean_accel(&fused);
        assert!(a < last, "w {w}: {a} not below {last}");
        last = a;
        let err: f32 = fused
            .iter()
            .zip(&truth)
            .map(|(x, y)| (0..66).map(|c| (x[c] - y[c]).abs()).sum::<f32>() / 66.0)
            .sum::<f32>()
            / truth.len() as f32;
        assert!(err < 0.01, "w {w}: mean position error {err} m");
    }
    assert!(last < 2.0 * a_true, "w 64 leaves {last} vs truth {a_true}");
}

#[test]
fn bad_weight_or_features_are_errors() {
    let f = clip();
    for w in [-1.0, f32::NAN, f32::INFINITY] {
        let e = fuse_position_channels(&f, w).unwrap_err();
        assert!(matches!(e, MotionError::BadParameter { .. }), "{e}");
        assert!(e.to_string().contains("position fusion weight"), "{e}");
    }
    let mut bad = f.clone();
    bad[3][70] = f32::NAN;
    let e = fuse_position_channels(&bad, 16.0).unwrap_err();
    assert!(
        e.to_string().contains("frame 3") && e.to_string().contains("column 70"),
        "{e}"
    );
    assert!(fuse_position_channels(&[], 16.0).is_err());
}
