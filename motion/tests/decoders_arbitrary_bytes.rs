//! Hardened inputs, the motion files: `parse_npy`, `parse_bvh` (and the mapping, unit detection
//! and kinematics that follow it), `parse_deepmimic`, `parse_mvnx`, `parse_joint_map` and the
//! file readers behind `read_motion_file`, fed arbitrary bytes and edited valid files (the
//! fixtures in `tests/data`, freshly written BVH, npy and MVNX): truncated, bits flipped, length fields set to
//! 4 GiB, numbers and braces inserted. Each returns `Ok` or a typed error, never panics, and
//! allocates in proportion to its input (`tests/support/alloc_probe.rs`). The long randomised
//! run is `daemon/examples/fuzz_decoders.rs`.

#![allow(clippy::unwrap_used)]

#[path = "../../tests/support/alloc_probe.rs"]
mod alloc_probe;
#[path = "../../tests/support/mutate.rs"]
mod mutate;

use std::path::Path;
use std::sync::OnceLock;

use proptest::collection::vec;
use proptest::prelude::*;
use symoflow_motion::bvh::{BvhReadOptions, bvh_string, parse_bvh};
use symoflow_motion::deepmimic::parse_deepmimic;
use symoflow_motion::interhuman::{PROCESSED_COLUMNS, person_to_processed};
use symoflow_motion::io::{MotionReadOptions, parse_joint_map, read_motion_file};
use symoflow_motion::mvnx::parse_mvnx;
use symoflow_motion::npy::{npy_bytes, parse_npy};
use symoflow_motion::testing::{mvnx_string, random_motion};
use symoflow_motion::{Motion, ReadErrorKind};

use alloc_probe::{ALLOWED_FLOOR_BYTES, largest_allocation, within_allowance};
use mutate::{TEXT_TOKENS, hex, mutate};

#[global_allocator]
static PROBE: alloc_probe::Probe = alloc_probe::Probe;

/// A motion holds 616 bytes a frame (22 positions and rotations), and a BVH frame row can be
/// two bytes (`0\n`, one channel): what follows a parse may allocate a frame per input byte.
const MOTION_BYTES_PER_INPUT_BYTE: usize = 1024;

fn probed<R>(
    what: &str,
    input: &[u8],
    per_byte: Option<usize>,
    f: impl FnOnce() -> R,
) -> Result<R, TestCaseError> {
    let (r, largest) = largest_allocation(f);
    let ok = match per_byte {
        None => within_allowance(largest, input.len()),
        Some(k) => largest <= k * input.len() + ALLOWED_FLOOR_BYTES,
    };
    prop_assert!(
        ok,
        "{what} allocated {largest} bytes at once for a {}-byte input {}",
        input.len(),
        if input.len() <= 512 {
            hex(input)
        } else {
            String::new()
        }
    );
    Ok(r)
}

fn fixtures(folder: &str, keep: fn(&str) -> bool) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(folder);
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| keep(&p.file_name().unwrap().to_string_lossy()))
        .collect();
    paths.sort();
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// The BVH fixtures and two written clips.
fn valid_bvh() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        let mut v = fixtures("bvh", |_| true);
        v.push(bvh_string(&random_motion(1, 3)).into_bytes());
        v.push(bvh_string(&random_motion(2, 1)).into_bytes());
        v
    })
}

/// The DeepMimic fixtures that read (the `bad_*` ones are errors already).
fn valid_deepmimic() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| fixtures("deepmimic", |n| !n.starts_with("bad_")))
}

/// A small float array and an InterHuman person file.
fn valid_npy() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        let person = person_to_processed(&random_motion(3, 2));
        vec![
            npy_bytes(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            npy_bytes(2, PROCESSED_COLUMNS, &person),
        ]
    })
}

/// Two written MVNX recordings (3 frames and 1 frame, calibration frames included).
fn valid_mvnx() -> &'static [Vec<u8>] {
    static FILES: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    FILES.get_or_init(|| {
        vec![
            mvnx_string(&random_motion(1, 3)).into_bytes(),
            mvnx_string(&random_motion(2, 1)).into_bytes(),
        ]
    })
}

/// The text tokens and XML's own: tags of the MVNX elements, calibration types, entities and a
/// DTD (refused: no entity expansion).
fn xml_tokens() -> &'static [&'static [u8]] {
    static TOKENS: OnceLock<Vec<&'static [u8]>> = OnceLock::new();
    TOKENS.get_or_init(|| {
        let mut t = TEXT_TOKENS.to_vec();
        t.extend_from_slice(&[
            b"<",
            b">",
            b"/>",
            b"</frame>",
            b"<frame time=\"1e9\" type=\"normal\">",
            b"<position>0 0 0</position>",
            b"type=\"tpose\"",
            b"type=\"odd\"",
            b"time=\"-1\"",
            b"frameRate=\"0\"",
            b"label=\"Prop1\"",
            b"id=\"99\"",
            b"&amp;",
            b"&#0;",
            b"<![CDATA[",
            b"<!DOCTYPE mvnx [<!ENTITY a \"aaaaaaaa\">]>",
        ]);
        t
    })
}

fn edits() -> impl Strategy<Value = Vec<(u8, usize, u8)>> {
    vec(any::<(u8, usize, u8)>(), 1..6)
}

fn check_motion(m: &Motion) -> Result<(), TestCaseError> {
    prop_assert!(!m.is_empty() && m.fps().is_finite() && m.fps() > 0.0);
    for f in m.frames() {
        prop_assert!(f.positions.iter().all(|p| p.is_finite()));
        prop_assert!(f.rotations.iter().all(|q| q.is_finite()));
    }
    Ok(())
}

fn check_npy(b: &[u8]) -> Result<(), TestCaseError> {
    if let Ok(a) = probed("parse_npy", b, None, || parse_npy(b))? {
        prop_assert_eq!(a.data.len(), a.rows * a.cols);
        prop_assert!(
            a.data.len() * 4 <= b.len(),
            "{} values from {} bytes",
            a.data.len(),
            b.len()
        );
    }
    Ok(())
}

fn check_bvh(b: &[u8]) -> Result<(), TestCaseError> {
    let text = String::from_utf8_lossy(b);
    let Ok(file) = probed("parse_bvh", b, None, || parse_bvh(&text))? else {
        return Ok(());
    };
    prop_assert!(file.num_frames() >= 1 && file.num_channels() >= 1);
    prop_assert!(
        file.frame(file.num_frames() - 1)
            .is_some_and(|v| v.iter().all(|x| x.is_finite()))
    );
    let _ = file.rest_pose();
    let _ = file.detect_unit();
    let _ = file.preset_scores();
    let opts = BvhReadOptions::default();
    let _ = file.mapping(&opts);
    let per_byte = Some(MOTION_BYTES_PER_INPUT_BYTE);
    if let Ok((m, _)) = probed("BvhFile::to_motion", b, per_byte, || file.to_motion(&opts))? {
        check_motion(&m)?;
    }
    Ok(())
}

fn check_deepmimic(b: &[u8]) -> Result<(), TestCaseError> {
    let text = String::from_utf8_lossy(b);
    let per_byte = Some(MOTION_BYTES_PER_INPUT_BYTE);
    if let Ok(m) = probed("parse_deepmimic", b, per_byte, || parse_deepmimic(&text))? {
        check_motion(&m)?;
    }
    Ok(())
}

fn check_mvnx(b: &[u8]) -> Result<(), TestCaseError> {
    let text = String::from_utf8_lossy(b);
    let per_byte = Some(MOTION_BYTES_PER_INPUT_BYTE);
    if let Ok(m) = probed("parse_mvnx", b, per_byte, || parse_mvnx(&text))? {
        check_motion(&m)?;
    }
    Ok(())
}

/// The file readers: what the CLI and the daemon's replay open, by extension.
fn check_file(extension: &str, b: &[u8]) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("input.{extension}"));
    std::fs::write(&path, b).unwrap();
    let opts = MotionReadOptions::default();
    let per_byte = Some(MOTION_BYTES_PER_INPUT_BYTE);
    match probed("read_motion_file", b, per_byte, || {
        read_motion_file(&path, &opts)
    })? {
        Ok(m) => check_motion(&m)?,
        // Every error names the file it is about.
        Err(e) => {
            prop_assert_eq!(&e.path, &path);
            prop_assert!(
                !matches!(e.kind, ReadErrorKind::Io(_)) || extension == "txt",
                "{e}"
            );
        }
    }
    Ok(())
}

/// `default` cases, or `PROPTEST_CASES` when set (an explicit count would ignore it).
fn cases_or(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

proptest! {
    // proptest's default: 256 cases, or PROPTEST_CASES.

    #[test]
    fn npy_on_noise(b in vec(any::<u8>(), 0..300), magic in any::<bool>()) {
        // Half the cases carry the magic and a version so the header parser is reached.
        let b = if magic { [&b"\x93NUMPY\x01\x00"[..], &b].concat() } else { b };
        check_npy(&b)?;
    }

    #[test]
    fn npy_edited_from_valid_files(which in any::<prop::sample::Index>(), e in edits()) {
        check_npy(&mutate(which.get::<Vec<u8>>(valid_npy()), &e, TEXT_TOKENS))?;
    }

    #[test]
    fn bvh_on_noise(b in vec(any::<u8>(), 0..300)) {
        check_bvh(&b)?;
        check_deepmimic(&b)?;
        check_mvnx(&b)?;
        let text = String::from_utf8_lossy(&b);
        let _ = probed("parse_joint_map", &b, None, || parse_joint_map(&text))?;
    }

    #[test]
    fn bvh_edited_from_valid_files(which in any::<prop::sample::Index>(), e in edits()) {
        check_bvh(&mutate(which.get::<Vec<u8>>(valid_bvh()), &e, TEXT_TOKENS))?;
    }

    #[test]
    fn deepmimic_edited_from_valid_files(which in any::<prop::sample::Index>(), e in edits()) {
        check_deepmimic(&mutate(which.get::<Vec<u8>>(valid_deepmimic()), &e, TEXT_TOKENS))?;
    }

    #[test]
    fn mvnx_on_noise(b in vec(any::<u8>(), 0..300), header in any::<bool>()) {
        // Half the cases start as an MVNX file does, so the tree is walked.
        let b = if header { [&b"<mvnx><subject frameRate=\"60\"><segments>"[..], &b].concat() } else { b };
        check_mvnx(&b)?;
    }

    #[test]
    fn mvnx_edited_from_valid_files(which in any::<prop::sample::Index>(), e in edits()) {
        check_mvnx(&mutate(which.get::<Vec<u8>>(valid_mvnx()), &e, xml_tokens()))?;
    }

    #[test]
    fn joint_map_flag_on_edited_text(e in edits()) {
        let b = mutate(b"pelvis=Hips, left_wrist = LeftHand,head=Head", &e, TEXT_TOKENS);
        let text = String::from_utf8_lossy(&b);
        let _ = probed("parse_joint_map", &b, None, || parse_joint_map(&text))?;
    }
}

proptest! {
    // Each case writes a file.
    #![proptest_config(ProptestConfig::with_cases(cases_or(48)))]

    #[test]
    fn file_readers_on_edited_files(
        kind in 0usize..4,
        which in any::<prop::sample::Index>(),
        e in edits(),
    ) {
        let (extension, valid) = match kind {
            0 => ("bvh", valid_bvh()),
            1 => ("npy", valid_npy()),
            2 => ("mvnx", valid_mvnx()),
            _ => ("txt", valid_deepmimic()),
        };
        let tokens = if extension == "mvnx" { xml_tokens() } else { TEXT_TOKENS };
        check_file(extension, &mutate(which.get::<Vec<u8>>(valid), &e, tokens))?;
    }
}
