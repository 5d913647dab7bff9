//! Writing a [`JointTrajectory`] for other tools: CSV (one row per frame) and NPZ (numpy's zip
//! of `.npy` arrays).
//!
//! Columns follow the model's qpos: a free joint `J` gives `J_x J_y J_z` (m, world) and
//! `J_qw J_qx J_qy J_qz` (base orientation), a ball joint `J_qw..J_qz`, hinges and slides
//! their own name (rad or m). The CSV starts with `time_s`. The NPZ holds `qpos` (T, nq) `<f4`,
//! `qpos_names` (nq,) and `joint_names` (hinges and slides, in qpos order) as `<U` strings, and
//! `fps` (1, 1) `<f4`; `np.load(path)` reads it.

use std::io::Write as _;

use crate::model::{JointKind, RobotModel};
use crate::retarget::JointTrajectory;

/// Writing a trajectory failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The trajectory's rows do not match the model's qpos size.
    #[error("frame {frame} has {got} qpos values, the model has {expected}")]
    Shape {
        /// Frame index.
        frame: usize,
        /// Values in that frame.
        got: usize,
        /// The model's nq.
        expected: usize,
    },
    /// The zip writer failed.
    #[error("npz: {0}")]
    Zip(#[from] zip::result::ZipError),
    /// Writing into the in-memory archive failed.
    #[error("npz: {0}")]
    Io(#[from] std::io::Error),
}

/// One name per qpos entry (see the module doc).
pub fn qpos_names(model: &RobotModel) -> Vec<String> {
    let mut names = vec![String::new(); model.nq()];
    for j in model.joints() {
        let parts: &[&str] = match j.kind {
            JointKind::Free => &["x", "y", "z", "qw", "qx", "qy", "qz"],
            JointKind::Ball => &["qw", "qx", "qy", "qz"],
            JointKind::Hinge | JointKind::Slide => &[""],
        };
        for (k, part) in parts.iter().enumerate() {
            if let Some(slot) = names.get_mut(j.qpos_adr + k) {
                *slot = if part.is_empty() {
                    j.name.clone()
                } else {
                    format!("{}_{part}", j.name)
                };
            }
        }
    }
    names
}

fn check_shape(model: &RobotModel, traj: &JointTrajectory) -> Result<(), ExportError> {
    match traj.qpos.iter().position(|q| q.len() != model.nq()) {
        Some(frame) => Err(ExportError::Shape {
            frame,
            got: traj.qpos[frame].len(),
            expected: model.nq(),
        }),
        None => Ok(()),
    }
}

/// The trajectory as CSV text: header `time_s,<qpos names>`, one row per frame.
pub fn trajectory_csv(model: &RobotModel, traj: &JointTrajectory) -> Result<String, ExportError> {
    check_shape(model, traj)?;
    let mut out = String::from("time_s");
    for n in qpos_names(model) {
        out.push(',');
        out.push_str(&n);
    }
    out.push('\n');
    let dt = 1.0 / f64::from(traj.fps);
    for (i, q) in traj.qpos.iter().enumerate() {
        out.push_str(&format!("{:.6}", i as f64 * dt));
        for v in q {
            // Nine decimals: below the kinematics' own precision, far below any actuator's.
            out.push_str(&format!(",{v:.9}"));
        }
        out.push('\n');
    }
    Ok(out)
}

/// `.npy` bytes of a 1-D little-endian unicode array (`<U{n}`, UTF-32 code units).
fn npy_unicode(values: &[String]) -> Vec<u8> {
    let width = values
        .iter()
        .map(|v| v.chars().count())
        .max()
        .unwrap_or(0)
        .max(1);
    let mut header = format!(
        "{{'descr': '<U{width}', 'fortran_order': False, 'shape': ({},), }}",
        values.len()
    );
    let total = 6 + 4 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + values.len() * width * 4);
    out.extend_from_slice(b"\x93NUMPY");
    out.extend_from_slice(&[1, 0]);
    // The header is a few hundred bytes at most: names are short.
    out.extend_from_slice(
        &u16::try_from(header.len())
            .unwrap_or(u16::MAX)
            .to_le_bytes(),
    );
    out.extend_from_slice(header.as_bytes());
    for v in values {
        let mut n = 0;
        for c in v.chars() {
            out.extend_from_slice(&u32::from(c).to_le_bytes());
            n += 1;
        }
        for _ in n..width {
            out.extend_from_slice(&0u32.to_le_bytes());
        }
    }
    out
}

/// The trajectory as NPZ bytes (see the module doc), deflate-compressed.
pub fn trajectory_npz(model: &RobotModel, traj: &JointTrajectory) -> Result<Vec<u8>, ExportError> {
    check_shape(model, traj)?;
    let nq = model.nq();
    #[allow(clippy::cast_possible_truncation)] // f32 keeps 1e-7 rad: plenty for joint targets.
    let data: Vec<f32> = traj.qpos.iter().flatten().map(|&v| v as f32).collect();
    let entries: [(&str, Vec<u8>); 4] = [
        (
            "qpos.npy",
            symoflow_motion::npy::npy_bytes(traj.qpos.len(), nq, &data),
        ),
        ("qpos_names.npy", npy_unicode(&qpos_names(model))),
        ("joint_names.npy", npy_unicode(&traj.joint_names)),
        (
            "fps.npy",
            symoflow_motion::npy::npy_bytes(1, 1, &[traj.fps]),
        ),
    ];
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options =
        zip::write::FileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in entries {
        zip.start_file(name, options)?;
        zip.write_all(&bytes)?;
    }
    Ok(zip.finish()?.into_inner())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use std::io::Read as _;

    use super::*;

    const XML: &str = r#"<mujoco><worldbody><body name="base"><freejoint name="root"/>
        <body name="a"><joint name="j1" axis="0 0 1" range="-1 1"/>
        <body name="b"><joint name="j2" axis="0 1 0" range="-1 1"/></body></body></body>
        </worldbody></mujoco>"#;

    fn fixture() -> (RobotModel, JointTrajectory) {
        let model = RobotModel::from_xml_str(XML, "test.xml").unwrap();
        let traj = JointTrajectory {
            targets: Vec::new(),
            fps: 10.0,
            joint_names: vec!["j1".into(), "j2".into()],
            joint_qpos: vec![7, 8],
            qpos: vec![
                vec![0.0, 0.0, 0.7, 1.0, 0.0, 0.0, 0.0, 0.1, -0.2],
                vec![0.1, 0.0, 0.7, 1.0, 0.0, 0.0, 0.0, 0.3, -0.4],
            ],
        };
        (model, traj)
    }

    #[test]
    fn csv_has_named_columns_and_times() {
        let (model, traj) = fixture();
        let csv = trajectory_csv(&model, &traj).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "time_s,root_x,root_y,root_z,root_qw,root_qx,root_qy,root_qz,j1,j2"
        );
        assert_eq!(lines.len(), 3);
        let row: Vec<f64> = lines[2].split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!(row.len(), 10);
        assert!((row[0] - 0.1).abs() < 1e-9);
        assert!((row[8] - 0.3).abs() < 1e-9 && (row[9] + 0.4).abs() < 1e-9);
    }

    #[test]
    fn npz_holds_the_arrays() {
        let (model, traj) = fixture();
        let bytes = trajectory_npz(&model, &traj).unwrap();
        let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
        let mut names: Vec<String> = zip.file_names().map(str::to_string).collect();
        names.sort();
        assert_eq!(
            names,
            ["fps.npy", "joint_names.npy", "qpos.npy", "qpos_names.npy"]
        );
        let mut raw = Vec::new();
        zip.by_name("qpos.npy")
            .unwrap()
            .read_to_end(&mut raw)
            .unwrap();
        let a = symoflow_motion::npy::parse_npy(&raw).unwrap();
        assert_eq!(a.row(1).len(), 9);
        assert!((a.row(1)[7] - 0.3).abs() < 1e-7);
        let mut raw = Vec::new();
        zip.by_name("joint_names.npy")
            .unwrap()
            .read_to_end(&mut raw)
            .unwrap();
        let text = String::from_utf8_lossy(&raw);
        assert!(text.contains("'descr': '<U2'") && text.contains("'shape': (2,)"));
        // "j1" in UTF-32LE after the 64-byte aligned header.
        let body = &raw[raw.len() - 16..];
        assert_eq!(&body[..8], &[b'j', 0, 0, 0, b'1', 0, 0, 0]);
    }

    #[test]
    fn wrong_row_length_is_an_error() {
        let (model, mut traj) = fixture();
        traj.qpos[1].pop();
        let e = trajectory_csv(&model, &traj).unwrap_err();
        assert!(e.to_string().contains("frame 1 has 8"), "{e}");
        assert!(trajectory_npz(&model, &traj).is_err());
    }
}
