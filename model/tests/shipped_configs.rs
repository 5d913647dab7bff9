//! Every model config shipped as JSON in `model/configs/` (passed as `--config FILE`) parses
//! as a whole `ModelConfig` and validates.
#![allow(clippy::unwrap_used)]

use symoflow_model::ModelConfig;

#[test]
fn every_shipped_json_config_parses_and_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("json") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let config: ModelConfig =
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        config
            .validate()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let stem = path.file_stem().unwrap().to_str().unwrap();
        assert_eq!(config.name, stem, "{}: name", path.display());
        seen += 1;
    }
    assert!(seen >= 2, "{seen} configs in {}", dir.display());
}
