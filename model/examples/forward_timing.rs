//! Rough timing of one Inter-M forward at a preset (default `paper`) for a 64-frame
//! two-person window (16 x 5 tokens a person) with the CFG pair batched, on a named backend.
//! Prints one JSON line. Not the benchmark (that one also covers the matmul ceiling and
//! every backend); a quick figure for whoever builds it.
//!
//! `cargo run -p symoflow-model --example forward_timing [-- PRESET BACKEND REPEATS]`

use std::time::Instant;

use burn::tensor::{Distribution, Int, Tensor, TensorData};
use symoflow_model::backend::device_by_name;
use symoflow_model::{ModelConfig, ModelError};

fn main() -> Result<(), ModelError> {
    let args: Vec<String> = std::env::args().collect();
    let preset = args.get(1).map_or("paper", String::as_str);
    let backend = args.get(2).map_or("flex", String::as_str);
    let repeats: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5);
    let cfg = ModelConfig::preset(preset)?;
    let device = device_by_name(backend)?;
    let t = cfg.transformer.clone();
    let net = t.init(cfg.vq.codebook_size, cfg.vq.latent_joints(), &device)?;
    let (b, n, j) = (1, 16, cfg.vq.latent_joints());
    let ids = |seed: i64| {
        let v: Vec<i64> = (0..(b * n * j) as i64)
            .map(|i| (i * 7 + seed) % cfg.vq.codebook_size as i64)
            .collect();
        Tensor::<3, Int>::from_data(TensorData::new(v, [b, n, j]), &device)
    };
    let text = Tensor::<2>::random([b, t.text_dim], Distribution::Normal(0.0, 1.0), &device);
    let times = Tensor::<1>::from_data(TensorData::new(vec![0.5f32; b], [b]), &device);
    let mut ms = Vec::new();
    for _ in 0..repeats + 1 {
        let start = Instant::now();
        let out = net.forward_guided(ids(1), ids(2), text.clone(), times.clone())?;
        // Reading a value back waits for the backend to finish.
        let _ = out.cond.sum().into_scalar::<f32>();
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    ms.remove(0); // warm-up
    ms.sort_by(f64::total_cmp);
    let median = ms[ms.len() / 2];
    let out = serde_json::json!({
        "preset": preset, "backend": backend, "tokens_per_person": n * j,
        "cfg_pair_batched": true, "forward_ms_median": median, "forward_ms_all": ms,
    });
    #[allow(clippy::print_stdout)] // the example's output
    {
        println!("{out}");
    }
    Ok(())
}
