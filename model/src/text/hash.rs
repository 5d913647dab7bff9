//! A hashed bag-of-words encoder, **for tests only**: cheap, deterministic on every platform,
//! and needs no files. It captures which words a caption shares with another, nothing about
//! meaning; never train a model you mean to use with it.

use crate::error::ModelError;

use super::TextEncoder;

/// Hashed bag of words (and word bigrams) into `dim` buckets with a hashed sign, then L2
/// normalised. Words are the lowercase alphanumeric runs of the sentence; a sentence without
/// any word embeds like the single empty word, so every embedding has unit length.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HashTextEncoder {
    dim: usize,
    seed: u64,
}

impl HashTextEncoder {
    /// `dim` buckets (at least 1); `seed` changes every bucket assignment.
    pub fn new(dim: usize, seed: u64) -> Result<Self, ModelError> {
        if dim == 0 {
            return Err(ModelError::InvalidConfig {
                field: "HashTextEncoder.dim",
                reason: "must be at least 1".into(),
            });
        }
        Ok(Self { dim, seed })
    }

    /// One sentence's embedding.
    pub fn embed_one(&self, sentence: &str) -> Vec<f32> {
        let lower = sentence.to_lowercase();
        let mut words: Vec<&str> = lower
            .split(|c: char| !c.is_alphanumeric())
            .filter(|w| !w.is_empty())
            .collect();
        if words.is_empty() {
            words.push("");
        }
        let mut out = vec![0.0f32; self.dim];
        let mut add = |h: u64, weight: f32| {
            let bucket = (h % self.dim as u64) as usize;
            // The sign bit comes from the other end of the hash, so it is independent of the
            // bucket when dim is a power of two.
            let sign = if h >> 63 == 0 { 1.0 } else { -1.0 };
            out[bucket] += sign * weight;
        };
        for w in &words {
            add(fnv1a(self.seed, &[w.as_bytes()]), 1.0);
        }
        for pair in words.windows(2) {
            add(
                fnv1a(self.seed, &[pair[0].as_bytes(), b" ", pair[1].as_bytes()]),
                0.5,
            );
        }
        let norm = out.iter().map(|x| x * x).sum::<f32>().sqrt();
        if norm > 0.0 {
            out.iter_mut().for_each(|x| *x /= norm);
        } else {
            // Only when hashed signs cancel exactly: fall back to a fixed unit vector.
            out[0] = 1.0;
        }
        out
    }
}

impl TextEncoder for HashTextEncoder {
    fn dim(&self) -> usize {
        self.dim
    }

    fn embed(&self, sentences: &[&str]) -> Result<Vec<Vec<f32>>, ModelError> {
        Ok(sentences.iter().map(|s| self.embed_one(s)).collect())
    }
}

/// FNV-1a 64 over the concatenated parts, with the seed mixed into the offset basis.
fn fnv1a(seed: u64, parts: &[&[u8]]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64 ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    for part in parts {
        for &b in *part {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    // Final avalanche so that the low bits (the bucket) depend on every byte.
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    h
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::text::cosine;

    #[test]
    fn embeddings_are_unit_length_and_deterministic() {
        let enc = HashTextEncoder::new(64, 7).unwrap();
        let rows = enc
            .embed(&["Two people shake hands.", "", "!!!", "one person waves"])
            .unwrap();
        assert_eq!(rows.len(), 4);
        for r in &rows {
            assert_eq!(r.len(), 64);
            let n: f32 = r.iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!((n - 1.0).abs() < 1e-5, "norm {n}");
        }
        assert_eq!(rows[0], enc.embed_one("Two people shake hands."));
        // Case and punctuation do not matter; words do.
        assert_eq!(rows[0], enc.embed_one("two PEOPLE shake, hands"));
        // No words at all: both embed as the empty word.
        assert_eq!(rows[1], rows[2]);
    }

    #[test]
    fn shared_words_make_captions_closer() {
        let enc = HashTextEncoder::new(256, 0).unwrap();
        let a = enc.embed_one("one person waves at the other");
        let b = enc.embed_one("one person waves back at the other");
        let c = enc.embed_one("two dancers spin quickly");
        assert!(cosine(&a, &b) > 0.7, "{}", cosine(&a, &b));
        assert!(cosine(&a, &c) < 0.4, "{}", cosine(&a, &c));
    }

    #[test]
    fn seed_changes_the_embedding_and_zero_dim_is_an_error() {
        let a = HashTextEncoder::new(32, 1)
            .unwrap()
            .embed_one("hello there");
        let b = HashTextEncoder::new(32, 2)
            .unwrap()
            .embed_one("hello there");
        assert_ne!(a, b);
        assert!(HashTextEncoder::new(0, 0).is_err());
    }

    #[test]
    fn tensor_variant_has_the_batch_shape() {
        let enc = HashTextEncoder::new(16, 3).unwrap();
        let device = crate::backend::default_device().unwrap();
        let t = enc.embed_tensor(&["a b", "c"], &device).unwrap();
        assert_eq!(t.dims(), [2, 16]);
        let v = t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
        assert_eq!(&v[16..], enc.embed_one("c").as_slice());
        assert!(enc.embed_tensor(&[], &device).is_err());
    }
}
