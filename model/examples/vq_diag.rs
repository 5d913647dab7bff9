//! A VQ-VAE's reconstruction error and where it sits: MPJPE, root (pelvis) position error, root-relative
//! MPJPE, and MPJPE per clip, on a dataset split:
//! `cargo run -p symoflow-model --example vq_diag -- VQ.ckpt DATA_DIR [train|val|test]`.
#![allow(clippy::print_stdout)]

use symoflow_model::train::{Augment, MotionDataset};
use symoflow_model::vqvae::{JointNorm, VqVae, layouts_to_tensor, tensor_to_layouts};
use symoflow_motion::interhuman::Split;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, data, rest @ ..] = args.as_slice() else {
        return Err("usage: vq_diag VQ.ckpt DATA_DIR [train|val|test]".into());
    };
    let split = match rest.first().map(String::as_str).unwrap_or("test") {
        "train" => Split::Train,
        "val" => Split::Val,
        _ => Split::Test,
    };
    let device = symoflow_model::backend::default_device()?;
    let vq = VqVae::load_checkpoint(std::path::Path::new(ckpt), &device)?;
    let stats = vq.stats.as_ref().ok_or("no stats")?;
    let set = MotionDataset::load(
        std::path::Path::new(data),
        split,
        Some(stats),
        Augment::NONE,
        4,
    )?;
    let norm = JointNorm::from_stats(&set.stats)?;
    let (mut root_sum, mut rel_sum, mut all_sum, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for clip in &set.clips {
        let t = clip.frames() / 4 * 4;
        let (mut c_all, mut c_root, mut c_n) = (0.0f64, 0.0f64, 0usize);
        for (pi, person) in clip.persons.iter().enumerate() {
            let x = layouts_to_tensor(&[&person[..t]], &device)?;
            let recon = tensor_to_layouts(vq.model.decode_tokens(vq.model.encode(x)?)?)?;
            for (truth, pred) in person[..t].iter().zip(&recon[0]) {
                let pos = |f: &symoflow_motion::features::JointFeatures, j: usize| -> [f32; 3] {
                    std::array::from_fn(|k| f[j][k] * norm.std[j][k] + norm.mean[j][k])
                };
                let (tr, pr) = (pos(truth, 0), pos(pred, 0));
                let d = |a: [f32; 3], b: [f32; 3]| {
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                };
                let root_e = d(tr, pr) as f64;
                if std::env::var("VQ_DIAG_CLIP").ok().as_deref() == Some(clip.id.as_str())
                    || (std::env::var("VQ_DIAG_P2").is_ok() && pi == 1 && c_n % 16 == 0)
                {
                    println!("  root truth {tr:?} pred {pr:?} err {root_e:.3}");
                }
                root_sum += root_e;
                c_root += root_e;
                for j in 0..truth.len() {
                    let (a, b) = (pos(truth, j), pos(pred, j));
                    let rel_a = [a[0] - tr[0], a[1] - tr[1], a[2] - tr[2]];
                    let rel_b = [b[0] - pr[0], b[1] - pr[1], b[2] - pr[2]];
                    rel_sum += d(rel_a, rel_b) as f64 / truth.len() as f64;
                    let e = d(a, b) as f64 / truth.len() as f64;
                    all_sum += e;
                    c_all += e;
                }
                n += 1;
                c_n += 1;
            }
        }
        println!(
            "{:>24} frames {t:>4} mpjpe {:.3} root {:.3}",
            clip.id,
            c_all / c_n as f64,
            c_root / c_n as f64
        );
    }
    let n = n as f64;
    println!(
        "mpjpe {:.4} m, root {:.4} m, root-relative {:.4} m",
        all_sum / n,
        root_sum / n,
        rel_sum / n
    );
    Ok(())
}
