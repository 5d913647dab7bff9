//! Minimal `.npy` (NumPy format 1.0-3.0) reading and writing for 2-D float arrays.
//!
//! Only what motion files need: C-order `<f4` / `<f8` arrays of rank 1 or 2. Everything else is
//! a [`ReadErrorKind`] that says what was found.

use std::io::Write;
use std::path::Path;

use crate::error::{ReadError, ReadErrorKind, WriteError, read_io};

/// A 2-D f32 array read from a `.npy` file, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Array2 {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

impl Array2 {
    pub fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.cols..(r + 1) * self.cols]
    }
}

const MAGIC: &[u8] = b"\x93NUMPY";

/// Read a 2-D float array (rank-1 arrays read as one row).
pub fn read_npy(path: &Path) -> Result<Array2, ReadError> {
    let bytes = read_io(path, std::fs::read(path))?;
    parse_npy(&bytes).map_err(|k| ReadError::new(path, k))
}

/// Parse the bytes of a `.npy` file.
pub fn parse_npy(bytes: &[u8]) -> Result<Array2, ReadErrorKind> {
    let bad = |s: &str| ReadErrorKind::BadNpyHeader(s.to_string());
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(bad("missing \\x93NUMPY magic"));
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad("header truncated"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => {
            return Err(ReadErrorKind::BadNpyHeader(format!(
                "unsupported format version {v}"
            )));
        }
    };
    let header_bytes = bytes
        .get(start..start + header_len)
        .ok_or_else(|| bad("header truncated"))?;
    let header = std::str::from_utf8(header_bytes).map_err(|_| bad("header is not text"))?;
    let descr = dict_value(header, "descr").ok_or_else(|| bad("no 'descr' in header"))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"').to_string();
    let fortran =
        dict_value(header, "fortran_order").ok_or_else(|| bad("no 'fortran_order' in header"))?;
    if fortran.trim() != "False" {
        return Err(bad(
            "Fortran-order arrays are not supported; save with np.ascontiguousarray",
        ));
    }
    let shape_txt = dict_value(header, "shape").ok_or_else(|| bad("no 'shape' in header"))?;
    let shape: Vec<usize> = shape_txt
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| bad("shape is not a tuple of integers"))
        })
        .collect::<Result<_, _>>()?;
    let (rows, cols) = match shape.as_slice() {
        [n] => (1, *n),
        [r, c] => (*r, *c),
        _ => {
            return Err(ReadErrorKind::WrongShape {
                expected: "a 2-D array".into(),
                found: shape,
            });
        }
    };
    let width = match descr.as_str() {
        "<f4" | "|f4" => 4,
        "<f8" | "|f8" => 8,
        _ => return Err(ReadErrorKind::WrongDtype { found: descr }),
    };
    let count = rows
        .checked_mul(cols)
        .ok_or_else(|| bad("shape overflows"))?;
    let expected = count
        .checked_mul(width)
        .ok_or_else(|| bad("shape overflows"))?;
    let body = &bytes[start + header_len..];
    if body.len() < expected {
        return Err(ReadErrorKind::Truncated {
            expected,
            found: body.len(),
        });
    }
    let mut data = Vec::with_capacity(count);
    if width == 4 {
        data.extend(
            body[..expected]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
        );
    } else {
        data.extend(
            body[..expected].chunks_exact(8).map(|c| {
                f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
            }),
        );
    }
    Ok(Array2 { rows, cols, data })
}

/// The text after `'key':` in a Python dict literal, up to the next top-level comma.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat = format!("'{key}':");
    let i = header.find(&pat)? + pat.len();
    let rest = &header[i..];
    let mut depth = 0i32;
    for (k, ch) in rest.char_indices() {
        match ch {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' | '}' if depth == 0 => return Some(rest[..k].trim()),
            _ => {}
        }
    }
    None
}

/// Serialise a row-major f32 array as `.npy` (format 1.0, `<f4`).
pub fn npy_bytes(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Pad so that the data starts on a 64-byte boundary, header ends with '\n'.
    let total = MAGIC.len() + 4 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Write a row-major f32 array as `.npy`, atomically (temp file + rename) so a crash never
/// leaves a half-written clip behind.
pub fn write_npy(path: &Path, rows: usize, cols: usize, data: &[f32]) -> Result<(), WriteError> {
    write_atomic(path, &npy_bytes(rows, cols, data))
}

/// Write a file through a temporary sibling and a rename, so a reader never sees a
/// half-written file. No fsync: datasets are thousands of small files, and a clip lost to a
/// power cut is regenerated, not precious (recordings, which are, sync on their own).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let tmp = path.with_extension("partial");
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    res.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        WriteError::new(path, e)
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn round_trip(rows in 0usize..20, cols in 1usize..50, seed in 0u32..1000) {
            let data: Vec<f32> = (0..rows * cols).map(|i| (i as f32 * 0.37 + seed as f32).sin()).collect();
            let a = parse_npy(&npy_bytes(rows, cols, &data)).unwrap();
            prop_assert_eq!(a, Array2 { rows, cols, data });
        }
    }

    #[test]
    fn header_is_aligned() {
        let b = npy_bytes(3, 492, &[0.0; 3 * 492]);
        assert_eq!((b.len() - 3 * 492 * 4) % 64, 0);
    }

    fn with_header(h: &str, body: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(b"\x93NUMPY\x01\x00");
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        b.extend_from_slice(body);
        b
    }

    #[test]
    fn reads_numpy_written_header_variants() {
        // As numpy writes a 1-D f8 array: trailing comma in the 1-tuple, padding spaces.
        let body: Vec<u8> = [1.0f64, 2.0, 3.0, 4.5]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let a = parse_npy(&with_header(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (4,), }   \n",
            &body,
        ))
        .unwrap();
        assert_eq!((a.rows, a.cols, a.data), (1, 4, vec![1.0, 2.0, 3.0, 4.5]));
    }

    #[test]
    fn bad_files_are_typed_errors() {
        let good = npy_bytes(2, 3, &[0.0; 6]);
        assert!(matches!(
            parse_npy(&good[..good.len() - 1]),
            Err(ReadErrorKind::Truncated {
                expected: 24,
                found: 23
            })
        ));
        assert!(matches!(
            parse_npy(b"hello world"),
            Err(ReadErrorKind::BadNpyHeader(_))
        ));
        let body = [0u8; 24];
        let int = with_header(
            "{'descr': '<i4', 'fortran_order': False, 'shape': (2, 3), }\n",
            &body,
        );
        assert!(
            matches!(parse_npy(&int), Err(ReadErrorKind::WrongDtype { found }) if found == "<i4")
        );
        let rank3 = with_header(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 2, 3), }\n",
            &body,
        );
        assert!(matches!(
            parse_npy(&rank3),
            Err(ReadErrorKind::WrongShape { .. })
        ));
        let fortran = with_header(
            "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }\n",
            &body,
        );
        assert!(matches!(
            parse_npy(&fortran),
            Err(ReadErrorKind::BadNpyHeader(_))
        ));
    }
}
