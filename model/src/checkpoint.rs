//! One-file checkpoints: a JSON header (format name, format version, model kind, the model's
//! config, optional extras such as the normalisation statistics) followed by the weights in
//! burn's burnpack format.
//!
//! Layout: `MAGIC (16 bytes) | header length (u64 LE) | header JSON | burnpack bytes`. A file
//! that is not a checkpoint, one of another format version, one of another model kind, or one
//! whose config differs from the one the caller asks for is a clear error, never a panic.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use crate::error::ModelError;

/// The checkpoint format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
const FORMAT_NAME: &str = "symoflow-checkpoint";
const MAGIC: &[u8; 16] = b"SYMOFLOW-CKPT\0\0\x01";

/// What a checkpoint says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    pub format: String,
    pub version: u32,
    /// `"vqvae"`, `"transformer"`, ...
    pub kind: String,
    pub config: serde_json::Value,
    /// Anything else the model needs to run (e.g. normalisation statistics).
    #[serde(default)]
    pub extra: serde_json::Value,
}

/// Write `module` with its header to `path` (atomically: a temporary file, then a rename).
pub fn save<M: Module, C: Serialize>(
    path: &Path,
    kind: &str,
    config: &C,
    extra: serde_json::Value,
    module: M,
) -> Result<(), ModelError> {
    let format_err = |reason: String| ModelError::CheckpointFormat {
        path: path.to_path_buf(),
        reason,
    };
    let header = CheckpointHeader {
        format: FORMAT_NAME.into(),
        version: FORMAT_VERSION,
        kind: kind.into(),
        config: serde_json::to_value(config).map_err(|e| format_err(e.to_string()))?,
        extra,
    };
    let header = serde_json::to_vec(&header).map_err(|e| format_err(e.to_string()))?;
    let weights = module
        .into_record()
        .into_bytes()
        .map_err(|e| format_err(e.to_string()))?;
    let mut out = Vec::with_capacity(MAGIC.len() + 8 + header.len() + weights.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&weights);
    let io = |source| ModelError::CheckpointIo {
        path: path.to_path_buf(),
        source,
    };
    let tmp = tmp_path(path);
    std::fs::write(&tmp, &out).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// A checkpoint read from disk: its header and the raw weights.
#[derive(Debug)]
pub struct Checkpoint {
    pub path: PathBuf,
    pub header: CheckpointHeader,
    weights: Vec<u8>,
}

impl Checkpoint {
    /// Read and check the container and the format version.
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::CheckpointIo {
            path: path.to_path_buf(),
            source,
        })?;
        let format_err = |reason: &str| ModelError::CheckpointFormat {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        };
        if bytes.len() < MAGIC.len() + 8 || &bytes[..MAGIC.len()] != MAGIC {
            return Err(format_err("missing the symoflow checkpoint signature"));
        }
        let mut len = [0u8; 8];
        len.copy_from_slice(&bytes[MAGIC.len()..MAGIC.len() + 8]);
        let len = u64::from_le_bytes(len) as usize;
        let start = MAGIC.len() + 8;
        let end = start
            .checked_add(len)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| format_err("header length runs past the end of the file"))?;
        let header: CheckpointHeader = serde_json::from_slice(&bytes[start..end])
            .map_err(|e| format_err(&format!("header is not valid JSON: {e}")))?;
        if header.format != FORMAT_NAME {
            return Err(format_err(&format!("header format is '{}'", header.format)));
        }
        if header.version != FORMAT_VERSION {
            return Err(ModelError::CheckpointVersion {
                path: path.to_path_buf(),
                found: header.version,
                expected: FORMAT_VERSION,
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            header,
            weights: bytes[end..].to_vec(),
        })
    }

    /// Fail unless the checkpoint holds a model of `kind`.
    pub fn expect_kind(&self, kind: &'static str) -> Result<(), ModelError> {
        if self.header.kind != kind {
            return Err(ModelError::CheckpointKind {
                path: self.path.clone(),
                found: self.header.kind.clone(),
                expected: kind,
            });
        }
        Ok(())
    }

    /// The stored config, parsed.
    pub fn config<C: for<'de> Deserialize<'de> + Serialize>(&self) -> Result<C, ModelError> {
        crate::config::config_from_json(&self.header.config).map_err(|e| {
            ModelError::CheckpointFormat {
                path: self.path.clone(),
                reason: format!("stored config: {e}"),
            }
        })
    }

    /// Fail unless the stored config equals `expected`, naming the first differing key.
    pub fn expect_config<C: Serialize>(&self, expected: &C) -> Result<(), ModelError> {
        let want = serde_json::to_value(expected).map_err(|e| ModelError::CheckpointFormat {
            path: self.path.clone(),
            reason: e.to_string(),
        })?;
        if let Some(diff) = first_difference("", &self.header.config, &want) {
            return Err(ModelError::CheckpointConfigMismatch {
                path: self.path.clone(),
                diff,
            });
        }
        Ok(())
    }

    /// Fail unless `stored` (a view of the stored config, e.g. its architecture) equals
    /// `expected`, naming the first differing key.
    pub fn expect_config_of<C: Serialize>(
        &self,
        stored: &C,
        expected: &C,
    ) -> Result<(), ModelError> {
        let json = |c: &C| {
            serde_json::to_value(c).map_err(|e| ModelError::CheckpointFormat {
                path: self.path.clone(),
                reason: e.to_string(),
            })
        };
        if let Some(diff) = first_difference("", &json(stored)?, &json(expected)?) {
            return Err(ModelError::CheckpointConfigMismatch {
                path: self.path.clone(),
                diff,
            });
        }
        Ok(())
    }

    /// Apply the weights to a freshly built module of the right config.
    pub fn load_into<M: Module>(&self, module: M) -> Result<M, ModelError> {
        let weights_err = |reason: String| ModelError::CheckpointWeights {
            path: self.path.clone(),
            reason,
        };
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(self.weights.clone()))
            .map_err(|e| weights_err(e.to_string()))?;
        module
            .try_load_record(record)
            .map_err(|e| weights_err(e.to_string()))
    }
}

/// The first key path where two JSON values differ, as `key: stored X, requested Y`.
fn first_difference(
    prefix: &str,
    stored: &serde_json::Value,
    want: &serde_json::Value,
) -> Option<String> {
    use serde_json::Value;
    match (stored, want) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let path = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => first_difference(&path, x, y),
                    (x, y) => Some(format!(
                        "{path}: stored {}, requested {}",
                        x.map_or("nothing".into(), |v| v.to_string()),
                        y.map_or("nothing".into(), |v| v.to_string())
                    )),
                }
            })
        }
        (a, b) if a == b => None,
        (a, b) => Some(format!(
            "{}: stored {a}, requested {b}",
            if prefix.is_empty() { "config" } else { prefix }
        )),
    }
}
