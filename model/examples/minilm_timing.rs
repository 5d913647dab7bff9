//! Time of the MiniLM text encoder: one caption, and a batch of 32 captions, on a named
//! backend (default `flex`). Prints one JSON line; the profile tells a dev from a release
//! build. Needs the model files (`scripts/setup-python.sh`).
//!
//! `cargo run -p symoflow-model --example minilm_timing [--release] [-- BACKEND REPEATS]`

use std::time::Instant;

use symoflow_model::ModelError;
use symoflow_model::backend::device_by_name;
use symoflow_model::text::{MiniLm, TextEncoder};

const CAPTIONS: [&str; 8] = [
    "one person waves at the other, who waves back.",
    "two people shake hands and then hug.",
    "the first person pushes the second one, who stumbles backwards.",
    "they dance together, holding hands and spinning.",
    "a person bows and the other bows back politely.",
    "one person throws a punch and the other dodges to the left.",
    "the two walk towards each other and high-five.",
    "someone points at the ground and the other looks down.",
];

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_ms(enc: &MiniLm, batch: &[&str], repeats: usize) -> Result<f64, ModelError> {
    let mut ms = Vec::with_capacity(repeats);
    enc.embed(batch)?; // warm-up
    for _ in 0..repeats {
        let start = Instant::now();
        // `embed` reads the values back, so the backend has finished when it returns.
        enc.embed(batch)?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    Ok(median(ms))
}

#[allow(clippy::print_stdout)] // the example's output
fn main() -> Result<(), ModelError> {
    let args: Vec<String> = std::env::args().collect();
    let backend = args.get(1).map_or("flex", String::as_str);
    let repeats: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10);
    let device = device_by_name(backend)?;
    let start = Instant::now();
    let enc = MiniLm::load(&MiniLm::locate()?, &device)?;
    let load_ms = start.elapsed().as_secs_f64() * 1e3;
    let batch: Vec<&str> = CAPTIONS.iter().cycle().take(32).copied().collect();
    let one = time_ms(&enc, &batch[..1], repeats)?;
    let b32 = time_ms(&enc, &batch, repeats.div_ceil(2).max(1))?;
    let profile = if cfg!(debug_assertions) {
        "dev"
    } else {
        "release"
    };
    println!(
        "{{\"backend\": \"{backend}\", \"profile\": \"{profile}\", \"load_ms\": {load_ms:.1}, \
         \"one_caption_ms\": {one:.2}, \"batch32_ms\": {b32:.2}, \"batch32_per_caption_ms\": {:.2}}}",
        b32 / 32.0
    );

    Ok(())
}
