//! The InterHuman dataset layout on disk, read and written.
//!
//! ```text
//! <root>/motions_processed/person1/<id>.npy   float32 (T, 492), world Z-up, metres
//! <root>/motions_processed/person2/<id>.npy
//! <root>/annots/<id>.txt                      caption lines
//! <root>/{train,val,test,ignore_list}.txt     one id a line (or under <root>/split/)
//! ```
//! Columns of a processed file: `[0:186]` 62 joint positions (22 body joints first), `[186:492]`
//! 51 local 6D rotations (21 body joints first, root excluded). Only `[0:66]` and `[186:312]`
//! are read. Written files fill the 40 hand/face joint positions with copies of the nearest
//! body joint and the 30 hand rotations with the identity, which no loader uses.
//!
//! Frames here are 30 fps (the dataset's rate); [`Motion`] is Y-up, files Z-up.

use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};

use crate::error::{ReadError, ReadErrorKind, WriteError, read_io};
use crate::frames::{yup_to_zup, zup_to_yup};
use crate::motion::{Frame, InteractionClip, Motion, fit_rotations, mean_bone_lengths};
use crate::npy::{read_npy, write_atomic, write_npy};
use crate::rotation::{ROT6_IDENTITY, Rot6, quat_to_rot6, rot6_to_quat};
use crate::skeleton::{self, NUM_JOINTS};

/// Columns of a processed InterHuman person file.
pub const PROCESSED_COLUMNS: usize = 492;
/// Frame rate of InterHuman's processed motions.
pub const INTERHUMAN_FPS: f32 = 30.0;
const ROT_START: usize = 186;
const EXTRA_JOINTS: usize = 40;
const EXTRA_ROTATIONS: usize = 30;

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];
    /// Lower-case name, as in split files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
    pub fn file_name(self) -> &'static str {
        match self {
            Split::Train => "train.txt",
            Split::Val => "val.txt",
            Split::Test => "test.txt",
        }
    }
}

impl std::str::FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            other => Err(format!(
                "unknown split {other:?} (expected train, val or test)"
            )),
        }
    }
}

/// A folder in the InterHuman layout.
#[derive(Debug, Clone)]
pub struct InterHumanDir {
    root: PathBuf,
}

impl InterHumanDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }
    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn person_path(&self, person: usize, id: &str) -> PathBuf {
        self.root
            .join("motions_processed")
            .join(format!("person{person}"))
            .join(format!("{id}.npy"))
    }
    pub fn annot_path(&self, id: &str) -> PathBuf {
        self.root.join("annots").join(format!("{id}.txt"))
    }

    /// Whether this looks like an InterHuman folder.
    pub fn looks_valid(&self) -> bool {
        self.root.join("motions_processed").join("person1").is_dir()
    }

    /// The split file, at the root or under `split/`.
    fn split_file(&self, name: &str) -> Option<PathBuf> {
        [self.root.join(name), self.root.join("split").join(name)]
            .into_iter()
            .find(|p| p.is_file())
    }

    /// Ids of a split, minus those in `ignore_list.txt`.
    pub fn split_ids(&self, split: Split) -> Result<Vec<String>, ReadError> {
        let path = self.split_file(split.file_name()).ok_or_else(|| {
            ReadError::new(
                self.root.join(split.file_name()),
                ReadErrorKind::Invalid("split file not found at the root or under split/".into()),
            )
        })?;
        let ignore = match self.split_file("ignore_list.txt") {
            Some(p) => read_id_list(&p)?,
            None => Vec::new(),
        };
        Ok(read_id_list(&path)?
            .into_iter()
            .filter(|id| !ignore.contains(id))
            .collect())
    }

    /// Every clip id that has a person-1 file, sorted.
    pub fn all_ids(&self) -> Result<Vec<String>, ReadError> {
        let dir = self.root.join("motions_processed").join("person1");
        let entries = read_io(&dir, std::fs::read_dir(&dir))?;
        let mut ids = Vec::new();
        for e in entries {
            let p = read_io(&dir, e)?.path();
            if p.extension().is_some_and(|x| x == "npy")
                && let Some(s) = p.file_stem().and_then(|s| s.to_str())
            {
                ids.push(s.to_string());
            }
        }
        ids.sort();
        Ok(ids)
    }

    /// Read one clip: both persons and the captions.
    pub fn read_clip(&self, id: &str) -> Result<InteractionClip, ReadError> {
        let p1 = self.person_path(1, id);
        let p2 = self.person_path(2, id);
        let a = read_person(&p1)?;
        let b = read_person(&p2)?;
        if a.len() != b.len() {
            return Err(ReadError::new(
                &p2,
                ReadErrorKind::FrameCountMismatch {
                    person1: a.len(),
                    person2: b.len(),
                },
            ));
        }
        let captions = read_captions(&self.annot_path(id))?;
        InteractionClip::new(id, [a, b], captions).map_err(|e| ReadError::new(&p2, e))
    }

    /// Write one clip (both persons and captions); creates the folders.
    pub fn write_clip(&self, clip: &InteractionClip) -> Result<(), WriteError> {
        for (i, m) in clip.persons.iter().enumerate() {
            let path = self.person_path(i + 1, &clip.id);
            ensure_parent(&path)?;
            write_person(&path, m)?;
        }
        let annot = self.annot_path(&clip.id);
        ensure_parent(&annot)?;
        let mut text = clip.captions.join("\n");
        text.push('\n');
        write_atomic(&annot, text.as_bytes())
    }

    /// Write the three split files at the root.
    pub fn write_splits(
        &self,
        train: &[String],
        val: &[String],
        test: &[String],
    ) -> Result<(), WriteError> {
        std::fs::create_dir_all(&self.root).map_err(|e| WriteError::new(&self.root, e))?;
        for (split, ids) in [
            (Split::Train, train),
            (Split::Val, val),
            (Split::Test, test),
        ] {
            let mut text = ids.join("\n");
            text.push('\n');
            write_atomic(&self.root.join(split.file_name()), text.as_bytes())?;
        }
        Ok(())
    }
}

fn ensure_parent(path: &Path) -> Result<(), WriteError> {
    match path.parent() {
        Some(d) => std::fs::create_dir_all(d).map_err(|e| WriteError::new(d, e)),
        None => Ok(()),
    }
}

fn read_id_list(path: &Path) -> Result<Vec<String>, ReadError> {
    let text = read_io(path, std::fs::read_to_string(path))?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(|l| l.trim_end_matches(".npy").to_string())
        .collect())
}

fn read_captions(path: &Path) -> Result<Vec<String>, ReadError> {
    let text = read_io(path, std::fs::read_to_string(path))?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect())
}

/// Read one processed person file `(T, 492)` into a Y-up [`Motion`] at 30 fps.
pub fn read_person(path: &Path) -> Result<Motion, ReadError> {
    let arr = read_npy(path)?;
    let err = |k: ReadErrorKind| ReadError::new(path, k);
    if arr.cols != PROCESSED_COLUMNS {
        return Err(err(ReadErrorKind::WrongShape {
            expected: format!("(T, {PROCESSED_COLUMNS})"),
            found: vec![arr.rows, arr.cols],
        }));
    }
    if arr.rows == 0 {
        return Err(err(ReadErrorKind::ZeroLength));
    }
    let mut positions = Vec::with_capacity(arr.rows);
    let mut local = Vec::with_capacity(arr.rows);
    for t in 0..arr.rows {
        let row = arr.row(t);
        // Only the columns a loader uses must be finite.
        for c in (0..66).chain(ROT_START..ROT_START + 126) {
            if !row[c].is_finite() {
                return Err(err(ReadErrorKind::NonFinite {
                    frame: t,
                    column: c,
                }));
            }
        }
        let p: [Vec3; NUM_JOINTS] =
            std::array::from_fn(|j| zup_to_yup(Vec3::from_slice(&row[j * 3..j * 3 + 3])));
        let mut rots = [Quat::IDENTITY; NUM_JOINTS];
        for (j, r) in rots.iter_mut().enumerate().skip(1) {
            let s = ROT_START + (j - 1) * 6;
            let mut r6: Rot6 = [0.0; 6];
            r6.copy_from_slice(&row[s..s + 6]);
            *r = rot6_to_quat(&r6).map_err(|e| {
                err(ReadErrorKind::Invalid(format!(
                    "frame {t}: rotation of joint {} (columns {s}..{}): {e}",
                    skeleton::JOINT_NAMES[j],
                    s + 6
                )))
            })?;
        }
        positions.push(p);
        local.push(rots);
    }
    // The root orientation is not stored: fit it from the hips and spine.
    let offsets = skeleton::rest_offsets_with_lengths(&mean_bone_lengths(&positions));
    let frames = positions
        .into_iter()
        .zip(local)
        .map(|(p, mut r)| {
            r[0] = fit_rotations(&p, &offsets)[0];
            Frame {
                positions: p,
                rotations: r,
            }
        })
        .collect();
    Motion::new(INTERHUMAN_FPS, frames).map_err(|e| err(e.into()))
}

/// One person as a `(T, 492)` row-major array in InterHuman's processed layout.
pub fn person_to_processed(m: &Motion) -> Vec<f32> {
    let mut data = Vec::with_capacity(m.len() * PROCESSED_COLUMNS);
    for f in m.frames() {
        let zup: [Vec3; NUM_JOINTS] = f.positions.map(yup_to_zup);
        for p in &zup {
            data.extend_from_slice(&p.to_array());
        }
        // 40 hand/face joints: the first 30 are fingers (15 a hand), the rest face points.
        for k in 0..EXTRA_JOINTS {
            let near = match k {
                0..15 => skeleton::Joint::LeftWrist,
                15..30 => skeleton::Joint::RightWrist,
                _ => skeleton::Joint::Head,
            };
            data.extend_from_slice(&zup[near.index()].to_array());
        }
        for j in 1..NUM_JOINTS {
            data.extend_from_slice(&quat_to_rot6(f.rotations[j]));
        }
        for _ in 0..EXTRA_ROTATIONS {
            data.extend_from_slice(&ROT6_IDENTITY);
        }
    }
    data
}

/// Write one person as a processed `(T, 492)` float32 file.
pub fn write_person(path: &Path, m: &Motion) -> Result<(), WriteError> {
    write_npy(path, m.len(), PROCESSED_COLUMNS, &person_to_processed(m))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::testing::random_motion;
    use proptest::prelude::*;

    fn clip(seed: u64, len: usize) -> InteractionClip {
        let a = random_motion(seed, len);
        let b = random_motion(seed + 1, len);
        InteractionClip::new(
            format!("{seed}"),
            [a, b],
            vec!["Two people wave.".into(), "They greet.".into()],
        )
        .unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn write_read_round_trip(seed in 0u64..10_000, len in 1usize..30) {
            let dir = tempfile::tempdir().unwrap();
            let ds = InterHumanDir::new(dir.path());
            let c = clip(seed, len);
            ds.write_clip(&c).unwrap();
            let back = ds.read_clip(&c.id).unwrap();
            prop_assert_eq!(&back.captions, &c.captions);
            for (pa, pb) in c.persons.iter().zip(&back.persons) {
                prop_assert_eq!(pa.len(), pb.len());
                for (fa, fb) in pa.frames().iter().zip(pb.frames()) {
                    for j in 0..NUM_JOINTS {
                        prop_assert!((fa.positions[j] - fb.positions[j]).length() < 1e-6);
                        if j > 0 {
                            prop_assert!(fa.rotations[j].dot(fb.rotations[j]).abs() > 1.0 - 1e-5);
                        }
                    }
                    // The root orientation is re-fitted from positions: close to the original.
                    prop_assert!(fa.rotations[0].dot(fb.rotations[0]).abs() > 0.95);
                }
            }
        }
    }

    #[test]
    fn splits_at_root_or_under_split_minus_ignore_list() {
        let dir = tempfile::tempdir().unwrap();
        let ds = InterHumanDir::new(dir.path());
        let ids = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        ds.write_splits(&ids(&["1", "2", "3"]), &ids(&["4"]), &ids(&["5"]))
            .unwrap();
        std::fs::write(dir.path().join("ignore_list.txt"), "2\n").unwrap();
        assert_eq!(ds.split_ids(Split::Train).unwrap(), ids(&["1", "3"]));
        let dir2 = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir2.path().join("split")).unwrap();
        std::fs::write(dir2.path().join("split/test.txt"), "7.npy\n8\n\n").unwrap();
        assert_eq!(
            InterHumanDir::new(dir2.path())
                .split_ids(Split::Test)
                .unwrap(),
            ids(&["7", "8"])
        );
    }

    fn write_raw(path: &Path, rows: usize, cols: usize, data: &[f32]) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        write_npy(path, rows, cols, data).unwrap();
    }

    #[test]
    fn bad_person_files_name_file_and_cause() {
        let dir = tempfile::tempdir().unwrap();
        let ds = InterHumanDir::new(dir.path());
        let c = clip(1, 5);
        ds.write_clip(&c).unwrap();

        // Wrong column count.
        let p = ds.person_path(1, "1");
        write_raw(&p, 5, 300, &[0.0; 1500]);
        let e = ds.read_clip("1").unwrap_err();
        assert_eq!(e.path, p);
        assert!(
            matches!(e.kind, ReadErrorKind::WrongShape { ref found, .. } if found == &vec![5, 300])
        );
        assert!(e.to_string().contains("person1/1.npy"), "{e}");

        // NaN at frame 2, column 7.
        let mut data = person_to_processed(&c.persons[0]);
        data[2 * PROCESSED_COLUMNS + 7] = f32::NAN;
        write_raw(&p, 5, PROCESSED_COLUMNS, &data);
        assert!(matches!(
            ds.read_clip("1").unwrap_err().kind,
            ReadErrorKind::NonFinite {
                frame: 2,
                column: 7
            }
        ));

        // Zero-length clip.
        write_raw(&p, 0, PROCESSED_COLUMNS, &[]);
        assert!(matches!(
            ds.read_clip("1").unwrap_err().kind,
            ReadErrorKind::ZeroLength
        ));

        // Inconsistent frame counts.
        write_person(&p, &c.persons[0].slice(0, 4).unwrap()).unwrap();
        let e = ds.read_clip("1").unwrap_err();
        assert!(matches!(
            e.kind,
            ReadErrorKind::FrameCountMismatch {
                person1: 4,
                person2: 5
            }
        ));

        // Truncated file.
        write_person(&p, &c.persons[0]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
        assert!(matches!(
            ds.read_clip("1").unwrap_err().kind,
            ReadErrorKind::Truncated { .. }
        ));

        // Degenerate rotation names the joint.
        let mut data = person_to_processed(&c.persons[0]);
        for k in 0..6 {
            data[ROT_START + 6 + k] = 0.0;
        }
        write_raw(&p, 5, PROCESSED_COLUMNS, &data);
        let e = ds.read_clip("1").unwrap_err();
        assert!(e.to_string().contains("right_hip"), "{e}");

        // Missing caption file.
        write_person(&p, &c.persons[0]).unwrap();
        std::fs::remove_file(ds.annot_path("1")).unwrap();
        assert!(matches!(
            ds.read_clip("1").unwrap_err().kind,
            ReadErrorKind::Io(_)
        ));
    }
}
