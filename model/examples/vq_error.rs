//! Reconstruction error of a VQ-VAE checkpoint on a dataset split:
//! `cargo run -p symoflow-model --example vq_error -- VQ.ckpt DATA_DIR [train|val|test]`.
#![allow(clippy::print_stdout)]

use symoflow_model::train::{Augment, MotionDataset, vq_reconstruction_error};
use symoflow_model::vqvae::VqVae;
use symoflow_motion::interhuman::Split;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, data, rest @ ..] = args.as_slice() else {
        return Err("usage: vq_error VQ.ckpt DATA_DIR [train|val|test]".into());
    };
    let split = match rest.first().map(String::as_str).unwrap_or("test") {
        "train" => Split::Train,
        "val" => Split::Val,
        "test" => Split::Test,
        other => return Err(format!("unknown split '{other}'").into()),
    };
    let device = symoflow_model::backend::default_device()?;
    let vq = VqVae::load_checkpoint(std::path::Path::new(ckpt), &device)?;
    let stats = vq.stats.as_ref().ok_or("checkpoint holds no statistics")?;
    let set = MotionDataset::load(
        std::path::Path::new(data),
        split,
        Some(stats),
        Augment::NONE,
        4,
    )?;
    let err = vq_reconstruction_error(&vq.model, &set)?;
    println!("{}", serde_json::to_string(&err)?);
    Ok(())
}
