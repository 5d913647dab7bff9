//! Export of a generated set in the InterGen contract, for scoring with the official evaluator
//! elsewhere: one `.npz` (a zip of `.npy` members, stored uncompressed as `np.savez` does)
//! holding
//! - `m1`, `m2`: `float32 (N, T, 262)`, each person's 262-d InterHuman features
//!   ([`symoflow_motion::features`], not normalised: the official evaluator's loaders hand it
//!   denormalised features), zero-padded after each clip's length to the longest clip `T`;
//! - `lens`: `int64 (N,)`, the feature frames of each clip;
//! - `texts`: `<U{max_chars} (N,)`, the caption each clip was generated from (NumPy unicode,
//!   UTF-32 little endian, NUL-padded).
//!
//! Person 2 is in person 1's canonical frame ([`encode_pair`]), as InterGen's dataset gives it.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use symoflow_motion::InteractionClip;
use symoflow_motion::features::{FEATURE_DIM, Feature262, encode_pair};

use super::error::EvalError;

/// Names of the members of the `.npz`.
pub const NPZ_MEMBERS: [&str; 4] = ["m1", "m2", "lens", "texts"];

/// One generated clip and the text it was generated from.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSample {
    pub person1: Vec<Feature262>,
    pub person2: Vec<Feature262>,
    pub text: String,
}

impl ExportSample {
    /// Encode a two-person clip with the relative canonicalisation (`T - 1` feature frames).
    pub fn from_clip(clip: &InteractionClip, text: impl Into<String>) -> Result<Self, EvalError> {
        let pf = encode_pair(clip)?;
        Ok(Self {
            person1: pf.person1,
            person2: pf.person2,
            text: text.into(),
        })
    }

    pub fn frames(&self) -> usize {
        self.person1.len()
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportSummary {
    pub path: PathBuf,
    pub samples: usize,
    /// The padded length `T`.
    pub frames: usize,
    /// `U` of the texts' `<U{U}` dtype.
    pub max_chars: usize,
}

/// The bytes of a `.npy` header (format 1.0) for a C-order array, padded to 64 bytes.
fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    // magic (6) + version (2) + length (2) + dict + '\n', a multiple of 64.
    let total = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - total % 64) % 64));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

fn check(samples: &[ExportSample], path: &Path) -> Result<(usize, usize), EvalError> {
    let bad = |reason: String| EvalError::Export {
        path: path.to_path_buf(),
        reason,
    };
    if samples.is_empty() {
        return Err(EvalError::TooFewSamples {
            what: "InterGen export",
            need: 1,
            got: 0,
        });
    }
    let mut frames = 0;
    let mut chars = 1;
    for (i, s) in samples.iter().enumerate() {
        if s.person1.is_empty() || s.person1.len() != s.person2.len() {
            return Err(bad(format!(
                "sample {i}: the persons have {} and {} frames; both need the same, at least 1",
                s.person1.len(),
                s.person2.len()
            )));
        }
        for (p, person) in [&s.person1, &s.person2].into_iter().enumerate() {
            if let Some(f) = person.iter().position(|f| f.iter().any(|v| !v.is_finite())) {
                return Err(bad(format!(
                    "sample {i}: person {} frame {f} contains NaN or infinity",
                    p + 1
                )));
            }
        }
        if s.text.contains('\0') {
            return Err(bad(format!(
                "sample {i}: the text contains a NUL character, which NumPy strings cannot hold"
            )));
        }
        frames = frames.max(s.frames());
        chars = chars.max(s.text.chars().count());
    }
    Ok((frames, chars))
}

/// Write `samples` to `path` as an InterGen `.npz` (atomically: a temporary file, then a
/// rename). Refuses an empty set, persons of different lengths, NaN/inf features.
pub fn write_intergen_npz(
    path: &Path,
    samples: &[ExportSample],
) -> Result<ExportSummary, EvalError> {
    let (frames, max_chars) = check(samples, path)?;
    let mut tmp_name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let written = write_members(&tmp, samples, frames, max_chars);
    if let Err(e) = written {
        // Best effort: a partial temporary file is of no use to anyone.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(ExportSummary {
        path: path.to_path_buf(),
        samples: samples.len(),
        frames,
        max_chars,
    })
}

fn write_members(
    tmp: &Path,
    samples: &[ExportSample],
    frames: usize,
    max_chars: usize,
) -> Result<(), EvalError> {
    let io = |source| EvalError::Io {
        path: tmp.to_path_buf(),
        source,
    };
    let zip_err = |e: zip::result::ZipError| EvalError::Export {
        path: tmp.to_path_buf(),
        reason: format!("zip: {e}"),
    };
    let file = std::fs::File::create(tmp).map_err(io)?;
    let mut zip = zip::ZipWriter::new(BufWriter::new(file));
    // Arrays of long sets pass 4 GiB only with ZIP64; `large_file` turns it on per member.
    let options = zip::write::FileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(true);
    let n = samples.len();
    let zero_row = [0u8; FEATURE_DIM * 4];
    for (name, pick) in [("m1.npy", 0usize), ("m2.npy", 1)] {
        zip.start_file(name, options).map_err(zip_err)?;
        zip.write_all(&npy_header("<f4", &[n, frames, FEATURE_DIM]))
            .map_err(io)?;
        let mut row = [0u8; FEATURE_DIM * 4];
        for s in samples {
            let person = if pick == 0 { &s.person1 } else { &s.person2 };
            for f in person {
                for (k, v) in f.iter().enumerate() {
                    row[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
                }
                zip.write_all(&row).map_err(io)?;
            }
            for _ in person.len()..frames {
                zip.write_all(&zero_row).map_err(io)?;
            }
        }
    }
    zip.start_file("lens.npy", options).map_err(zip_err)?;
    zip.write_all(&npy_header("<i8", &[n])).map_err(io)?;
    for s in samples {
        zip.write_all(&(s.frames() as i64).to_le_bytes())
            .map_err(io)?;
    }
    zip.start_file("texts.npy", options).map_err(zip_err)?;
    zip.write_all(&npy_header(&format!("<U{max_chars}"), &[n]))
        .map_err(io)?;
    for s in samples {
        let mut count = 0;
        for c in s.text.chars() {
            zip.write_all(&u32::from(c).to_le_bytes()).map_err(io)?;
            count += 1;
        }
        for _ in count..max_chars {
            zip.write_all(&[0u8; 4]).map_err(io)?;
        }
    }
    let mut inner = zip.finish().map_err(zip_err)?;
    inner.flush().map_err(io)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn sample(frames: usize, text: &str, base: f32) -> ExportSample {
        let mk = |off: f32| {
            (0..frames)
                .map(|t| {
                    let mut f = [0.0f32; FEATURE_DIM];
                    for (k, v) in f.iter_mut().enumerate() {
                        *v = base + off + t as f32 + k as f32 * 1e-3;
                    }
                    f
                })
                .collect()
        };
        ExportSample {
            person1: mk(0.0),
            person2: mk(0.5),
            text: text.into(),
        }
    }

    #[test]
    fn headers_are_64_byte_aligned_and_name_the_shape() {
        for (descr, shape) in [
            ("<f4", vec![3, 7, 262]),
            ("<i8", vec![3]),
            ("<U12", vec![3]),
        ] {
            let h = npy_header(descr, &shape);
            assert_eq!(h.len() % 64, 0);
            assert_eq!(*h.last().unwrap(), b'\n');
            let text = String::from_utf8_lossy(&h[10..]).to_string();
            assert!(text.contains(descr), "{text}");
        }
        let h = String::from_utf8_lossy(&npy_header("<i8", &[5])).to_string();
        assert!(h.contains("(5,)"), "{h}");
    }

    #[test]
    fn bad_sets_are_errors() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("x.npz");
        assert!(matches!(
            write_intergen_npz(&p, &[]),
            Err(EvalError::TooFewSamples { .. })
        ));
        let mut s = sample(3, "a", 0.0);
        s.person2.pop();
        assert!(write_intergen_npz(&p, &[s]).is_err());
        let mut s = sample(3, "a", 0.0);
        s.person1[1][7] = f32::NAN;
        let err = write_intergen_npz(&p, &[s]).unwrap_err().to_string();
        assert!(err.contains("frame 1"), "{err}");
        assert!(!p.exists());
        let ok = write_intergen_npz(&p, &[sample(2, "ab", 0.0), sample(4, "héllo", 1.0)]).unwrap();
        assert_eq!((ok.samples, ok.frames, ok.max_chars), (2, 4, 5));
        assert!(p.exists());
    }
}
