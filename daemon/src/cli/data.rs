//! `symoflow data ...`: the synthetic dataset and `inspect`, the first thing a user runs on
//! their own data.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use serde::Serialize;
use symoflow_motion::io::{
    MOTION_FILE_EXTENSIONS, MotionFormat, MotionReadOptions, read_motion_file,
};
use symoflow_motion::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS};
use symoflow_motion::{InterHumanDir, Motion, Split, synth};

#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Generate the synthetic two-person interaction dataset (the project's training and
    /// benchmark data) in the InterHuman layout, with train/val/test splits and
    /// `synth_meta.json` (class, actor, cue and reaction onset of every clip).
    Synth {
        /// Output folder (created; existing clips with the same ids are overwritten).
        #[arg(long)]
        out: PathBuf,
        /// Number of clips.
        #[arg(long, default_value_t = 1200)]
        clips: usize,
        /// Seed: the same seed and clip count give byte-identical files.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also measure every clip's validity (bone lengths, floor, interpenetration, onset
        /// delay) and fail if any clip is invalid.
        #[arg(long)]
        check: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print a summary of a motion file (.npy person file, .bvh, DeepMimic .txt, Xsens .mvnx) or of a
    /// dataset folder in the InterHuman layout: persons, frames, fps, joints, bone lengths,
    /// captions, and every file that fails to read.
    Inspect {
        /// File or folder to inspect.
        path: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// For a dataset folder: how many clips to describe one by one.
        #[arg(long, default_value_t = 3)]
        show: usize,
        /// For a BVH file: SMPL-22 joint = source joint, comma separated
        /// (e.g. `pelvis=Hips,left_wrist=LeftHand`); wins over the preset.
        #[arg(long, value_name = "SMPL=SOURCE,...", value_parser = super::retarget::parse_joint_map_arg)]
        joint_map: Option<BTreeMap<symoflow_motion::skeleton::Joint, String>>,
    },
}

pub fn run(cmd: DataCommand) -> Result<()> {
    match cmd {
        DataCommand::Synth {
            out,
            clips,
            seed,
            check,
            json,
        } => synth(&out, clips, seed, check, json),
        DataCommand::Inspect {
            path,
            json,
            show,
            joint_map,
        } => {
            let options = joint_map
                .map(MotionReadOptions::with_joint_map)
                .unwrap_or_default();
            inspect(&path, json, show, &options)
        }
    }
}

/// What `inspect` knows about one person's motion.
#[derive(Debug, Serialize)]
struct PersonSummary {
    frames: usize,
    fps: f32,
    duration_s: f32,
    joints: usize,
    /// Height of the head joint above the floor at frame 0 (m).
    head_height_m: f32,
    /// Lowest joint over the clip (m, world y).
    floor_y_m: f32,
    /// Mean length of each bone (m), in skeleton order, named by the child joint.
    bone_lengths: Vec<BoneLength>,
    /// Largest change of any bone length over the clip (m): 0 for rigid skeletons.
    max_bone_length_deviation_m: f32,
}

#[derive(Debug, Serialize)]
struct BoneLength {
    joint: &'static str,
    parent: &'static str,
    length_m: f32,
}

fn summarise(m: &Motion) -> PersonSummary {
    let stats = m.bone_length_stats();
    let floor = m.floor_height();
    PersonSummary {
        frames: m.len(),
        fps: m.fps(),
        duration_s: m.duration_s(),
        joints: NUM_JOINTS,
        head_height_m: m.frames()[0].positions[symoflow_motion::Joint::Head.index()].y - floor,
        floor_y_m: floor,
        bone_lengths: (1..NUM_JOINTS)
            .map(|j| BoneLength {
                joint: JOINT_NAMES[j],
                parent: JOINT_NAMES[PARENTS[j].unwrap_or(0)],
                length_m: stats.mean_m[j],
            })
            .collect(),
        max_bone_length_deviation_m: stats.max_deviation_m,
    }
}

#[derive(Debug, Serialize)]
struct FileSummary {
    path: PathBuf,
    format: &'static str,
    persons: Vec<PersonSummary>,
    captions: Vec<String>,
    /// Source-format details (e.g. the BVH joints and which SMPL joint each maps to).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    source: Vec<SourceFact>,
}

#[derive(Debug, Serialize)]
struct SourceFact {
    name: &'static str,
    value: String,
}

#[derive(Debug, Serialize)]
struct ClipFailure {
    id: String,
    error: String,
}

#[derive(Debug, Serialize)]
struct DatasetSummary {
    root: PathBuf,
    clips: usize,
    clips_read: usize,
    splits: BTreeMap<&'static str, usize>,
    frames_min: usize,
    frames_median: usize,
    frames_max: usize,
    fps: Vec<f32>,
    captions_per_clip_mean: f32,
    /// Largest bone-length change within any clip (m).
    max_bone_length_deviation_m: f32,
    examples: Vec<FileSummary>,
    failures: Vec<ClipFailure>,
}

#[derive(Debug, Serialize)]
struct SynthSummary {
    #[serde(flatten)]
    report: synth::SynthReport,
    elapsed_s: f64,
    clips_per_s: f64,
    /// With --check: clips that failed validation, with the reasons.
    #[serde(skip_serializing_if = "Option::is_none")]
    invalid: Option<Vec<ClipFailure>>,
}

fn synth(out: &Path, clips: usize, seed: u64, check: bool, json: bool) -> Result<()> {
    let start = std::time::Instant::now();
    let report = synth::write_dataset(out, &synth::SynthOptions { clips, seed })
        .with_context(|| format!("writing the synthetic dataset to {}", out.display()))?;
    let invalid = check.then(|| {
        (0..clips)
            .filter_map(|i| {
                let c = synth::generate_clip(seed, i);
                let problems = synth::check_clip(&c).problems();
                (!problems.is_empty()).then(|| ClipFailure {
                    id: c.meta.id,
                    error: problems.join("; "),
                })
            })
            .collect::<Vec<_>>()
    });
    let elapsed_s = start.elapsed().as_secs_f64();
    let s = SynthSummary {
        clips_per_s: clips as f64 / elapsed_s.max(1e-9),
        elapsed_s,
        report,
        invalid,
    };
    print_out(json, &s, || synth_text(&s))?;
    if let Some(bad) = &s.invalid
        && !bad.is_empty()
    {
        bail!("{} of {clips} clips failed validation", bad.len());
    }
    Ok(())
}

fn synth_text(s: &SynthSummary) -> String {
    let r = &s.report;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: {} clips, {} frames ({:.1} min at 30 fps), seed {}",
        r.root.display(),
        r.clips,
        r.frames,
        r.frames as f64 / 1800.0,
        r.seed
    );
    let per_split: Vec<String> = r
        .per_split
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let _ = writeln!(out, "  splits: {}", per_split.join(", "));
    let per_class: Vec<String> = r
        .per_class
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let _ = writeln!(out, "  classes: {}", per_class.join(", "));
    let _ = writeln!(out, "  actor is person 2 in {} clips", r.actor_is_person2);
    let _ = writeln!(
        out,
        "  written in {:.2} s ({:.1} clips/s)",
        s.elapsed_s, s.clips_per_s
    );
    if let Some(bad) = &s.invalid {
        if bad.is_empty() {
            let _ = writeln!(out, "  every clip passed validation");
        } else {
            for b in bad {
                let _ = writeln!(out, "  INVALID {}: {}", b.id, b.error);
            }
        }
    }
    out
}

fn inspect(path: &Path, json: bool, show: usize, options: &MotionReadOptions) -> Result<()> {
    if path.is_dir() {
        let ds = InterHumanDir::new(path);
        if !ds.looks_valid() {
            bail!(
                "{}: not a dataset folder (expected motions_processed/person1/ inside, the InterHuman layout)",
                path.display()
            );
        }
        let s = inspect_dataset(&ds, show)?;
        print_out(json, &s, || dataset_text(&s))
    } else if path.is_file() {
        let s = inspect_file(path, options)?;
        print_out(json, &s, || file_text(&s))
    } else {
        bail!("{}: no such file or folder", path.display())
    }
}

#[allow(clippy::print_stdout)] // printing is this command's job
fn print_out<T: Serialize>(json: bool, value: &T, text: impl FnOnce() -> String) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(value)?);
    } else {
        print!("{}", text());
    }
    Ok(())
}

fn inspect_file(path: &Path, options: &MotionReadOptions) -> Result<FileSummary> {
    let Some(format) = MotionFormat::from_path(path) else {
        bail!(
            "{}: unknown motion format (expected {MOTION_FILE_EXTENSIONS})",
            path.display()
        );
    };
    // The motion comes from the one reader every command uses; a BVH file also shows how it
    // was mapped.
    let m = read_motion_file(path, options)?;
    let source = if format == MotionFormat::Bvh {
        let raw = symoflow_motion::bvh::read_bvh_raw(path)?;
        let mapping = raw
            .mapping(&options.bvh)
            .map_err(|k| symoflow_motion::ReadError::new(path, k))?;
        let names: Vec<&str> = raw.joints().iter().map(|j| j.name.as_str()).collect();
        let scores: Vec<String> = raw
            .preset_scores()
            .iter()
            .map(|(p, n)| format!("{p} {n}"))
            .collect();
        let unit = match options.bvh.unit {
            Some(u) => format!("{u:?} (given)"),
            None => format!("{:?} (detected)", raw.detect_unit()),
        };
        vec![
            SourceFact {
                name: "source joints",
                value: format!("{} ({})", names.len(), names.join(", ")),
            },
            SourceFact {
                name: "source frames",
                value: format!("{} at {:.3} fps", raw.num_frames(), raw.fps()),
            },
            SourceFact {
                name: "unit",
                value: unit,
            },
            SourceFact {
                name: "preset scores (joints mapped)",
                value: scores.join(", "),
            },
            SourceFact {
                name: "mapping onto SMPL-22",
                value: format!("\n{mapping}"),
            },
        ]
    } else {
        vec![]
    };
    Ok(FileSummary {
        path: path.into(),
        format: format.description(),
        persons: vec![summarise(&m)],
        captions: vec![],
        source,
    })
}

fn inspect_dataset(ds: &InterHumanDir, show: usize) -> Result<DatasetSummary> {
    let ids = ds
        .all_ids()
        .with_context(|| format!("listing clips in {}", ds.root().display()))?;
    let mut splits = BTreeMap::new();
    for split in Split::ALL {
        // A dataset without split files is still worth inspecting.
        if let Ok(v) = ds.split_ids(split) {
            splits.insert(split.name(), v.len());
        }
    }
    let mut frames = Vec::new();
    let mut fps = Vec::<f32>::new();
    let mut captions = 0usize;
    let mut max_dev = 0.0f32;
    let mut examples = Vec::new();
    let mut failures = Vec::new();
    for id in &ids {
        match ds.read_clip(id) {
            Ok(clip) => {
                frames.push(clip.len());
                if !fps.iter().any(|f| (f - clip.fps()).abs() < 1e-3) {
                    fps.push(clip.fps());
                }
                captions += clip.captions.len();
                let persons: Vec<PersonSummary> = clip.persons.iter().map(summarise).collect();
                max_dev = persons
                    .iter()
                    .map(|p| p.max_bone_length_deviation_m)
                    .fold(max_dev, f32::max);
                if examples.len() < show {
                    examples.push(FileSummary {
                        path: ds.person_path(1, id),
                        format: "InterHuman clip",
                        persons,
                        captions: clip.captions.clone(),
                        source: vec![SourceFact {
                            name: "id",
                            value: id.clone(),
                        }],
                    });
                }
            }
            Err(e) => failures.push(ClipFailure {
                id: id.clone(),
                error: e.to_string(),
            }),
        }
    }
    frames.sort_unstable();
    let n = frames.len();
    Ok(DatasetSummary {
        root: ds.root().to_path_buf(),
        clips: ids.len(),
        clips_read: n,
        splits,
        frames_min: frames.first().copied().unwrap_or(0),
        frames_median: if n == 0 { 0 } else { frames[n / 2] },
        frames_max: frames.last().copied().unwrap_or(0),
        fps,
        captions_per_clip_mean: if n == 0 {
            0.0
        } else {
            captions as f32 / n as f32
        },
        max_bone_length_deviation_m: max_dev,
        examples,
        failures,
    })
}

fn person_text(out: &mut String, i: usize, p: &PersonSummary) {
    let _ = writeln!(
        out,
        "  person {}: {} frames at {} fps ({:.2} s), {} joints, head {:.3} m above floor, floor y {:.3} m",
        i + 1,
        p.frames,
        p.fps,
        p.duration_s,
        p.joints,
        p.head_height_m,
        p.floor_y_m
    );
    let _ = writeln!(
        out,
        "    bone lengths (m), max change over the clip {:.2e} m:",
        p.max_bone_length_deviation_m
    );
    let items: Vec<String> = p
        .bone_lengths
        .iter()
        .map(|b| format!("{} {:.4}", b.joint, b.length_m))
        .collect();
    for chunk in items.chunks(4) {
        let _ = writeln!(out, "      {}", chunk.join(", "));
    }
}

fn file_text(s: &FileSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "{} ({})", s.path.display(), s.format);
    for f in &s.source {
        let _ = writeln!(
            out,
            "  {}: {}",
            f.name,
            f.value.trim_end().replace('\n', "\n    ")
        );
    }
    let _ = writeln!(out, "  persons: {}", s.persons.len());
    for (i, p) in s.persons.iter().enumerate() {
        person_text(&mut out, i, p);
    }
    if !s.captions.is_empty() {
        let _ = writeln!(out, "  captions:");
        for c in &s.captions {
            let _ = writeln!(out, "    - {c}");
        }
    }
    out
}

fn dataset_text(s: &DatasetSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: InterHuman layout, {} clips ({} read)",
        s.root.display(),
        s.clips,
        s.clips_read
    );
    let splits: Vec<String> = s.splits.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let _ = writeln!(
        out,
        "  splits: {}",
        if splits.is_empty() {
            "none".to_string()
        } else {
            splits.join(", ")
        }
    );
    let _ = writeln!(
        out,
        "  frames per clip: min {}, median {}, max {}; fps {:?}",
        s.frames_min, s.frames_median, s.frames_max, s.fps
    );
    let _ = writeln!(
        out,
        "  captions per clip: {:.1}; max bone-length change within a clip: {:.2e} m",
        s.captions_per_clip_mean, s.max_bone_length_deviation_m
    );
    for e in &s.examples {
        out.push_str(&file_text(e));
    }
    if s.failures.is_empty() {
        let _ = writeln!(out, "  all clips read");
    } else {
        let _ = writeln!(out, "  {} clips failed to read:", s.failures.len());
        for f in &s.failures {
            let _ = writeln!(out, "    {}: {}", f.id, f.error);
        }
    }
    out
}
