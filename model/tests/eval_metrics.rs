//! Known answers of the InterGen metrics ([`symoflow_model::eval::metrics`]) and the InterGen
//! `.npz` export read back by NumPy.
//!
//! The export test needs the project venv (`scripts/setup-python.sh`); it fails, never skips,
//! without it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use symoflow_model::eval::metrics::{
    EMBEDDING_SCALE, Gaussian, R_PRECISION_BATCH, fid_with_scale, frechet_distance,
};
use symoflow_model::eval::{
    EvalError, ExportSample, MetricSummary, Protocol, ReplicationInput, Retrieval, diversity, fid,
    matching_scores, multimodality, score_replication, write_intergen_npz,
};
use symoflow_motion::features::FEATURE_DIM;
use symoflow_motion::rng::Rng;

fn gaussian_rows(n: usize, means: &[f32], stds: &[f32], seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            means
                .iter()
                .zip(stds)
                .map(|(m, s)| m + s * rng.normal())
                .collect()
        })
        .collect()
}

fn unit_rows(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
    gaussian_rows(n, &vec![0.0; dim], &vec![1.0; dim], seed)
        .into_iter()
        .map(|r| {
            let norm = r.iter().map(|v| v * v).sum::<f32>().sqrt();
            r.into_iter().map(|v| v / norm).collect()
        })
        .collect()
}

#[test]
fn fid_of_a_set_with_itself_is_zero() {
    let a = gaussian_rows(
        500,
        &[0.3, -1.0, 2.0, 0.0, 0.5],
        &[1.0, 0.5, 2.0, 0.1, 1.5],
        1,
    );
    let f = fid(&a, &a).unwrap();
    assert!(f.abs() < 1e-4, "{f}");
    // Singular covariance (fewer samples than dimensions) too.
    let b = unit_rows(10, 32, 2);
    let f = fid(&b, &b).unwrap();
    assert!(f.abs() < 1e-4, "{f}");
}

#[test]
fn fid_of_two_gaussians_matches_the_closed_form() {
    // Diagonal covariances: FID = sum (m1 - m2)^2 + sum (s1 + s2 - 2 sqrt(s1 s2)), s the
    // variances. Large samples, so the estimate is close to the population value.
    let m1 = [0.0f32, 1.0, -0.5, 2.0];
    let m2 = [0.5f32, 0.0, -0.5, 1.0];
    let sd1 = [1.0f32, 0.5, 2.0, 1.0];
    let sd2 = [2.0f32, 0.5, 1.0, 0.25];
    let a = gaussian_rows(40_000, &m1, &sd1, 11);
    let b = gaussian_rows(40_000, &m2, &sd2, 12);
    let closed: f64 = (0..4)
        .map(|k| {
            let (s1, s2) = (f64::from(sd1[k]).powi(2), f64::from(sd2[k]).powi(2));
            f64::from(m1[k] - m2[k]).powi(2) + s1 + s2 - 2.0 * (s1 * s2).sqrt()
        })
        .sum();
    let est = fid_with_scale(&a, &b, 1.0).unwrap();
    assert!(
        (est - closed).abs() < 0.05 * closed,
        "estimate {est}, closed form {closed}"
    );
    // InterGen's FID scales the embeddings by 6 first: 36 times the raw one.
    let scaled = fid(&a, &b).unwrap();
    assert!((scaled - EMBEDDING_SCALE.powi(2) * est).abs() < 1e-6 * scaled);

    // The population statistics themselves give the closed form to rounding.
    let ga = Gaussian {
        mean: nalgebra_vec(&m1),
        cov: diag(&sd1),
    };
    let gb = Gaussian {
        mean: nalgebra_vec(&m2),
        cov: diag(&sd2),
    };
    let exact = frechet_distance(&ga, &gb).unwrap();
    assert!((exact - closed).abs() < 1e-9, "{exact} vs {closed}");
}

fn nalgebra_vec(v: &[f32]) -> nalgebra::DVector<f64> {
    nalgebra::DVector::from_iterator(v.len(), v.iter().map(|x| f64::from(*x)))
}

fn diag(sd: &[f32]) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        sd.len(),
        sd.iter().map(|s| f64::from(*s).powi(2)),
    ))
}

#[test]
fn fid_with_full_covariances_matches_the_two_by_two_formula() {
    // For 2x2 SPD A, B: Tr sqrt(A B) = sqrt(tr(AB) + 2 sqrt(det(AB))).
    let a = nalgebra::DMatrix::<f64>::from_row_slice(2, 2, &[2.0, 0.6, 0.6, 1.0]);
    let b = nalgebra::DMatrix::<f64>::from_row_slice(2, 2, &[1.0, -0.3, -0.3, 0.5]);
    let ab = &a * &b;
    let tr_sqrt = (ab.trace() + 2.0 * ab.determinant().sqrt()).sqrt();
    let want = a.trace() + b.trace() - 2.0 * tr_sqrt;
    let ga = Gaussian {
        mean: nalgebra::DVector::zeros(2),
        cov: a,
    };
    let gb = Gaussian {
        mean: nalgebra::DVector::zeros(2),
        cov: b,
    };
    let got = frechet_distance(&ga, &gb).unwrap();
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
}

#[test]
fn r_precision_of_perfectly_aligned_embeddings_is_one_and_mm_dist_zero() {
    let e = unit_rows(2 * R_PRECISION_BATCH + 17, 16, 3);
    for dir in [Retrieval::TextToMotion, Retrieval::MotionToText] {
        let s = matching_scores(&e, &e, R_PRECISION_BATCH, dir).unwrap();
        assert_eq!(s.r_precision, [1.0, 1.0, 1.0]);
        assert_eq!(s.mm_dist, 0.0);
        // Drop last: 17 pairs left out.
        assert_eq!((s.batches, s.samples), (2, 2 * R_PRECISION_BATCH));
    }
}

#[test]
fn random_embeddings_score_chance() {
    // 200 batches of 96 independent random pairs: R@k near k/96.
    let n = 200 * R_PRECISION_BATCH;
    let t = unit_rows(n, 8, 4);
    let m = unit_rows(n, 8, 5);
    let s = matching_scores(&t, &m, R_PRECISION_BATCH, Retrieval::TextToMotion).unwrap();
    for k in 0..3 {
        let chance = (k + 1) as f64 / R_PRECISION_BATCH as f64;
        assert!(
            (s.r_precision[k] - chance).abs() < 0.4 * chance,
            "R@{} = {} vs chance {chance}",
            k + 1,
            s.r_precision[k]
        );
    }
    assert!(s.r_precision[0] <= s.r_precision[1] && s.r_precision[1] <= s.r_precision[2]);
    // Two independent unit vectors in 8-d are about sqrt(2) apart.
    assert!((s.mm_dist - 2f64.sqrt()).abs() < 0.05, "{}", s.mm_dist);
}

#[test]
fn diversity_of_a_constant_set_is_zero_and_scales_like_intergen() {
    let mut rng = Rng::new(1);
    let constant = vec![vec![0.2f32, -0.4, 0.9]; 400];
    assert_eq!(diversity(&constant, 300, &mut rng).unwrap(), 0.0);
    // Two points 1 apart, half the set each: pairs differ with probability 1/2, each
    // contributing |6 (a - b)| / 2 = 3.
    let mut two = vec![vec![0.0f32, 0.0]; 2000];
    for r in two.iter_mut().skip(1000) {
        r[0] = 1.0;
    }
    let d = diversity(&two, 300, &mut rng).unwrap();
    assert!((d - 1.5).abs() < 0.3, "{d}");
    assert!(matches!(
        diversity(&constant[..299], 300, &mut rng),
        Err(EvalError::TooFewSamples {
            need: 300,
            got: 299,
            ..
        })
    ));
}

#[test]
fn multimodality_is_unscaled_and_zero_for_identical_generations() {
    let mut rng = Rng::new(2);
    let same: Vec<Vec<Vec<f32>>> = (0..5).map(|g| vec![vec![g as f32, 1.0]; 30]).collect();
    assert_eq!(multimodality(&same, 10, &mut rng).unwrap(), 0.0);
    // Generations at 0 or 1 at random: a pair differs with probability 1/2 (a little less:
    // the two draws can pick the same generation) and then contributes |a - b| = 1, with no
    // factor 6 or 3.
    let mut coin = Rng::new(9);
    let mixed: Vec<Vec<Vec<f32>>> = (0..200)
        .map(|_| {
            (0..30)
                .map(|_| vec![f32::from(u8::from(coin.bool(0.5)))])
                .collect()
        })
        .collect();
    let mm = multimodality(&mixed, 10, &mut rng).unwrap();
    assert!((mm - 0.5).abs() < 0.06, "{mm}");
    let unequal = vec![vec![vec![0.0f32]; 30], vec![vec![0.0f32]; 29]];
    assert!(matches!(
        multimodality(&unequal, 10, &mut rng),
        Err(EvalError::CountMismatch { .. })
    ));
    assert!(multimodality(&same, 31, &mut rng).is_err());
}

#[test]
fn bad_embeddings_are_typed_errors() {
    let good = unit_rows(96, 4, 6);
    let mut nan = good.clone();
    nan[7][2] = f32::NAN;
    assert!(matches!(
        matching_scores(&good, &nan, 96, Retrieval::TextToMotion),
        Err(EvalError::NonFinite { index: 7, .. })
    ));
    let mut inf = good.clone();
    inf[3][0] = f32::INFINITY;
    assert!(matches!(
        fid(&good, &inf),
        Err(EvalError::NonFinite { index: 3, .. })
    ));
    let narrow = unit_rows(96, 3, 7);
    assert!(matches!(
        fid(&good, &narrow),
        Err(EvalError::DimMismatch { .. })
    ));
    assert!(matches!(
        matching_scores(&good, &narrow, 96, Retrieval::TextToMotion),
        Err(EvalError::DimMismatch { .. })
    ));
    let mut ragged = good.clone();
    ragged[5].push(0.0);
    assert!(matches!(
        diversity(&ragged, 10, &mut Rng::new(0)),
        Err(EvalError::DimMismatch { index: 5, .. })
    ));
    assert!(matches!(
        matching_scores(&good[..95], &good[..95], 96, Retrieval::TextToMotion),
        Err(EvalError::TooFewSamples {
            need: 96,
            got: 95,
            ..
        })
    ));
    assert!(matches!(
        matching_scores(&good, &good[..95], 96, Retrieval::TextToMotion),
        Err(EvalError::CountMismatch { .. })
    ));
    assert!(matches!(
        fid(&good[..1], &good),
        Err(EvalError::TooFewSamples { .. })
    ));
}

#[test]
fn replications_are_deterministic_and_summarised() {
    // Four full batches: 384 drop-last embeddings, enough for 300 diversity pairs.
    let n = 4 * R_PRECISION_BATCH + 10;
    let reference = unit_rows(n, 8, 8);
    let texts = unit_rows(n, 8, 9);
    // Motions near their texts: far above chance.
    let motions: Vec<Vec<f32>> = texts
        .iter()
        .zip(unit_rows(n, 8, 10))
        .map(|(t, noise)| t.iter().zip(&noise).map(|(a, b)| a + 0.7 * b).collect())
        .collect();
    let groups: Vec<Vec<Vec<f32>>> = (0..20).map(|g| unit_rows(30, 8, 100 + g)).collect();
    let input = ReplicationInput {
        reference: &reference,
        texts: &texts,
        motions: &motions,
        multimodality: Some(&groups),
    };
    let protocol = Protocol {
        seed: 3,
        ..Protocol::default()
    };
    let a = score_replication(&input, &protocol, 0).unwrap();
    assert_eq!(a, score_replication(&input, &protocol, 0).unwrap());
    let b = score_replication(&input, &protocol, 1).unwrap();
    assert_ne!(a, b, "replications draw different batches");
    assert!(a.r_precision[0] > 0.5, "{:?}", a.r_precision);
    // Three full batches keep only 288 embeddings: too few for the diversity's 300 pairs.
    let few = ReplicationInput {
        texts: &texts[..3 * R_PRECISION_BATCH + 10],
        motions: &motions[..3 * R_PRECISION_BATCH + 10],
        ..input
    };
    assert!(matches!(
        score_replication(&few, &protocol, 0),
        Err(EvalError::TooFewSamples {
            need: 300,
            got: 288,
            ..
        })
    ));
    let values: Vec<_> = (0..protocol.replications)
        .map(|r| score_replication(&input, &protocol, r).unwrap())
        .collect();
    let s = MetricSummary::of(&values).unwrap();
    assert_eq!(s.replications, 20);
    let r1 = s.r_precision[0];
    assert!(r1.conf > 0.0 && r1.conf < 0.1, "{r1:?}");
    assert!(s.multimodality.is_some());
    let std = s.fid.std;
    assert!((s.fid.conf - 1.96 * std / 20f64.sqrt()).abs() < 1e-12);
}

fn venv_python() -> PathBuf {
    let py = symoflow_motion::testing::venv_python();
    assert!(
        py.exists(),
        "{} is missing: run scripts/setup-python.sh first (it creates the venv with numpy)",
        py.display()
    );
    py
}

#[test]
fn intergen_npz_reads_back_in_numpy() {
    let py = venv_python();
    let value =
        |s: usize, p: usize, t: usize, k: usize| (s * 1000 + p * 100 + t) as f32 + k as f32 * 1e-3;
    let lens = [3usize, 5, 1];
    let texts = [
        "two people shake hands",
        "one waves, the other waves back — café",
        "x",
    ];
    let samples: Vec<ExportSample> = lens
        .iter()
        .enumerate()
        .map(|(s, &len)| {
            let person = |p: usize| {
                (0..len)
                    .map(|t| {
                        let mut f = [0.0f32; FEATURE_DIM];
                        for (k, v) in f.iter_mut().enumerate() {
                            *v = value(s, p, t, k);
                        }
                        f
                    })
                    .collect()
            };
            ExportSample {
                person1: person(1),
                person2: person(2),
                text: texts[s].into(),
            }
        })
        .collect();
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("generated.npz");
    let summary = write_intergen_npz(&path, &samples).unwrap();
    assert_eq!((summary.samples, summary.frames), (3, 5));
    let script = r#"
import json, sys
import numpy as np
d = np.load(sys.argv[1])
out = {k: [str(d[k].dtype), list(d[k].shape)] for k in d.files}
m1, m2 = d["m1"], d["m2"]
out["lens_values"] = d["lens"].tolist()
out["texts_values"] = d["texts"].tolist()
out["m1_2_0_7"] = float(m1[2, 0, 7])
out["m2_1_4_261"] = float(m2[1, 4, 261])
out["m1_0_2_100"] = float(m1[0, 2, 100])
out["pad_zero"] = bool((m1[0, 3:] == 0).all() and (m2[2, 1:] == 0).all())
print(json.dumps(out))
"#;
    let output = Command::new(&py)
        .arg("-c")
        .arg(script)
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "numpy could not read the export: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(got["m1"], serde_json::json!(["float32", [3, 5, 262]]));
    assert_eq!(got["m2"], serde_json::json!(["float32", [3, 5, 262]]));
    assert_eq!(got["lens"], serde_json::json!(["int64", [3]]));
    let max_chars = texts.iter().map(|t| t.chars().count()).max().unwrap();
    assert_eq!(
        got["texts"],
        serde_json::json!([format!("<U{max_chars}"), [3]])
    );
    assert_eq!(got["lens_values"], serde_json::json!([3, 5, 1]));
    assert_eq!(got["texts_values"], serde_json::json!(texts));
    let close = |key: &str, want: f32| {
        let v = got[key].as_f64().unwrap() as f32;
        assert!((v - want).abs() < 1e-3, "{key}: {v} vs {want}");
    };
    close("m1_2_0_7", value(2, 1, 0, 7));
    close("m2_1_4_261", value(1, 2, 4, 261));
    close("m1_0_2_100", value(0, 1, 2, 100));
    assert_eq!(got["pad_zero"], serde_json::json!(true));
}
