//! Parity of the burn all-MiniLM-L6-v2 ([`MiniLm`]) with an independent numpy reference
//! (`scripts/reference/minilm_embed.py`: its own safetensors reader, its own BERT tokenizer
//! from vocab.txt, its own float64 forward) on the same files: token ids must be equal and the
//! sentence embeddings' cosine above 0.999. Needs the project venv with the model package
//! (`scripts/setup-python.sh`); fails, never skips, without it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use symoflow_model::backend::default_device;
use symoflow_model::text::{MINILM_DIM, MINILM_MAX_TOKENS, MiniLm, TextEncoder, cosine};

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn venv_python() -> PathBuf {
    let py = symoflow_motion::testing::venv_python();
    assert!(
        py.exists(),
        "{} is missing: run scripts/setup-python.sh first",
        py.display()
    );
    py
}

fn sentences() -> Vec<String> {
    let mut s: Vec<String> = [
        "one person waves at the other, who waves back.",
        "Two people shake hands.",
        "A PERSON pushes the other one away, HARD!",
        "The café dancer spins counterclockwise; her partner catches her.",
        "they hug each other tightly (for 3 seconds) and then step back...",
        "Person A bows to person B - B bows back politely.",
        "someone kicks?! the other dodges & jumps",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    // Longer than the 256-token limit: checks truncation on both sides.
    s.push("the first person walks towards the second person and raises both arms, ".repeat(30));
    s
}

#[test]
fn minilm_matches_the_numpy_reference() {
    let py = venv_python();
    let dir = MiniLm::locate().unwrap_or_else(|e| panic!("{e}"));
    let device = default_device().unwrap();
    let enc = MiniLm::load(&dir, &device).unwrap();
    assert_eq!(enc.dim(), MINILM_DIM);

    let sentences = sentences();
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("sentences.json");
    let output = tmp.path().join("reference.json");
    std::fs::write(&input, serde_json::to_string(&sentences).unwrap()).unwrap();
    let status = Command::new(&py)
        .arg(repo_root().join("scripts/reference/minilm_embed.py"))
        .arg(&dir)
        .arg(&input)
        .arg(&output)
        .status()
        .unwrap();
    assert!(status.success(), "reference script failed");
    let reference: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    assert_eq!(reference.len(), sentences.len());

    // One batched call: also exercises padding, the attention mask and the length sort.
    let refs: Vec<&str> = sentences.iter().map(String::as_str).collect();
    let ours = enc.embed(&refs).unwrap();
    let (mut min_cos, mut max_abs) = (f32::INFINITY, 0.0f32);
    for (i, (s, r)) in sentences.iter().zip(&reference).enumerate() {
        let ids: Vec<u32> = r["ids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect();
        assert_eq!(
            enc.token_ids(s).unwrap(),
            ids,
            "token ids of sentence {i}: {s:?}"
        );
        let emb: Vec<f32> = r["embedding"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(ours[i].len(), MINILM_DIM);
        let c = cosine(&ours[i], &emb);
        let d = ours[i]
            .iter()
            .zip(&emb)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        eprintln!(
            "sentence {i}: {} tokens, cosine {c:.7}, max |diff| {d:.2e}",
            ids.len()
        );
        assert!(c > 0.999, "sentence {i} {s:?}: cosine {c}");
        min_cos = min_cos.min(c);
        max_abs = max_abs.max(d);
    }
    eprintln!("min cosine {min_cos:.7}, max abs diff {max_abs:.2e}");
    assert_eq!(
        enc.token_ids(&sentences[7]).unwrap().len(),
        MINILM_MAX_TOKENS
    );

    // A sentence alone embeds like it does inside the padded batch.
    let alone = enc.embed(&[refs[1]]).unwrap();
    let d = alone[0]
        .iter()
        .zip(&ours[1])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(d < 1e-5, "batch vs single: max |diff| {d}");

    // Paraphrases are closer than unrelated captions: the weights are the trained ones.
    let e = enc
        .embed(&[
            "two people shake hands",
            "two persons are shaking hands",
            "the stock market fell",
        ])
        .unwrap();
    assert!(cosine(&e[0], &e[1]) > 0.8 && cosine(&e[0], &e[2]) < 0.3);
}
