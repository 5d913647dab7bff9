//! `symoflow experiment DATASET`: every clip of a dataset split through the daemon and the
//! MuJoCo sidecar in lock-step ([`symoflow_daemon::experiment`]), a per-clip table and a
//! summary.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use symoflow_daemon::experiment::{Clip, ClipRow, ExperimentSetup, run_clip};
use symoflow_motion::interhuman::{InterHumanDir, Split, write_person};
use symoflow_motion::io::{MotionReadOptions, read_motion_file};

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// The dataset: an InterHuman-layout folder (motions/, annots/, split files) or a folder
    /// of .bvh files (each one partner motion).
    pub dataset: PathBuf,
    /// The split of an InterHuman folder: train, val, test or all.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Which person of an InterHuman clip is the partner (the robot plays the other): 1, 2,
    /// or `actor` (the one who acts first, from a synthetic set's synth_meta.json, which also
    /// gives the cue; person 1 where the folder has none).
    #[arg(long, default_value = "actor", value_parser = ["actor", "1", "2"])]
    pub partner: String,
    /// At most this many clips (the first, in the split's order).
    #[arg(long)]
    pub clips: Option<usize>,
    /// The robot (its Dynamixel bus emulated by the sidecar).
    #[arg(long, default_value = "op3", value_parser = ["op3"])]
    pub robot: String,
    /// Control rate, Hz (a whole number of the sidecar's 2 ms physics steps).
    #[arg(long, default_value_t = 100.0)]
    pub control_hz: f64,
    /// The prompt for every clip [default: the clip's first caption; for BVH files, "Two
    /// people interact."].
    #[arg(long)]
    pub prompt: Option<String>,
    /// Simulated seconds before the partner's first frame and after its last.
    #[arg(long, default_value_t = 1.0)]
    pub lead_s: f64,
    #[arg(long, default_value_t = 1.5)]
    pub tail_s: f64,
    /// Robot body : partner joint pairs allowed to touch, e.g. r_el_link:right_wrist
    /// (repeatable; every other contact counts as disallowed).
    #[arg(long)]
    pub allowed_contact: Vec<String>,
    /// Where the table, the summary and each clip's sidecar report go.
    #[arg(long, default_value = "out/experiment")]
    pub out: PathBuf,
    /// The Python with the sidecar's packages [default: the venv of scripts/setup-python.sh:
    /// $SYMOFLOW_VENV, else .venv, from the source tree].
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The run's summary (summary.json).
#[derive(Debug, Serialize)]
struct Summary {
    dataset: PathBuf,
    split: String,
    robot: String,
    control_hz: f64,
    clips: usize,
    failed: usize,
    failures: Vec<(String, String)>,
    sim_s: f64,
    wall_s: f64,
    /// Simulated seconds per wall second over the whole run (> 1: faster than real time).
    speed: f64,
    /// Over the clips that ran: the onset latency after the partner's cue, s.
    onset_latency_s: Stats,
    /// Clips whose robot never reacted after the cue (or whose cue was not found).
    no_onset: usize,
    min_separation_m: Option<f64>,
    clips_with_disallowed_contact: usize,
    limit_violations: u64,
    self_collision_steps: u64,
    tracking_rms_max_rad: Option<f64>,
    interventions_per_min: f64,
    hop_ms_median: Option<f64>,
    overruns: u64,
}

#[derive(Debug, Default, Serialize)]
struct Stats {
    n: usize,
    median: Option<f64>,
    p90: Option<f64>,
    max: Option<f64>,
}

fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        v.get(((v.len() as f64 - 1.0) * p).round() as usize)
            .copied()
    };
    Stats {
        n: v.len(),
        median: q(0.5),
        p90: q(0.9),
        max: v.last().copied(),
    }
}

/// A synthetic set's `synth_meta.json` by clip id (empty for other folders).
fn synth_meta(
    dataset: &Path,
) -> Result<std::collections::BTreeMap<String, symoflow_motion::synth::ClipMeta>> {
    let path = dataset.join(symoflow_motion::synth::META_FILE);
    if !path.is_file() {
        return Ok(Default::default());
    }
    #[derive(serde::Deserialize)]
    struct File {
        meta: Vec<symoflow_motion::synth::ClipMeta>,
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let f: File = serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    Ok(f.meta.into_iter().map(|m| (m.id.clone(), m)).collect())
}

/// The row of a clip that could not be read.
fn failed(id: &str, class: Option<String>, error: String) -> ClipRow {
    ClipRow {
        id: id.to_string(),
        class,
        error: Some(error),
        ..Default::default()
    }
}

/// The clips of `dataset`: an InterHuman layout or a folder of BVH files; a clip that cannot
/// be read is its failed row.
fn list_clips(a: &ExperimentArgs, work: &Path) -> Result<Vec<Result<Clip, ClipRow>>> {
    // Absolute: the sidecar runs in sim/, and a path typed relative must still find the files.
    let ih = InterHumanDir::new(std::path::absolute(&a.dataset)?);
    let mut clips = Vec::new();
    if ih.looks_valid() {
        let ids = if a.split == "all" {
            ih.all_ids()?
        } else {
            let split: Split = a
                .split
                .parse()
                .map_err(|e: String| anyhow::anyhow!("--split {}: {e}", a.split))?;
            ih.split_ids(split)?
        };
        let meta = synth_meta(&a.dataset)?;
        for id in ids.into_iter().take(a.clips.unwrap_or(usize::MAX)) {
            let m = meta.get(&id);
            let person = match a.partner.as_str() {
                "2" => 2,
                "actor" => m.map_or(1, |m| m.actor + 1),
                _ => 1,
            };
            // The cue is the actor's: known only when the partner is the actor.
            let cue_frame = m.filter(|m| m.actor + 1 == person).map(|m| m.cue_frame);
            let class = m.map(|m| m.class.clone());
            let person_file = ih.person_path(person, &id);
            let motion = match read_motion_file(&person_file, &MotionReadOptions::default()) {
                Ok(m) => m,
                Err(e) => {
                    clips.push(Err(failed(
                        &id,
                        class,
                        format!("{}: {e}", person_file.display()),
                    )));
                    continue;
                }
            };
            let caption = || {
                ih.read_clip(&id)
                    .ok()
                    .and_then(|c| c.captions.into_iter().find(|c| !c.trim().is_empty()))
            };
            let Some(prompt) = a.prompt.clone().or_else(caption) else {
                let e = format!("no caption in {}", ih.annot_path(&id).display());
                clips.push(Err(failed(&id, class, e)));
                continue;
            };
            clips.push(Ok(Clip {
                id,
                motion,
                person_file,
                prompt,
                cue_frame,
                class,
            }));
        }
    } else if a.dataset.is_dir() {
        if a.split != "test" {
            bail!("--split {}: a BVH folder has no splits", a.split);
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(&a.dataset)
            .with_context(|| format!("reading {}", a.dataset.display()))?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")))
            .collect();
        files.sort();
        if files.is_empty() {
            bail!(
                "{}: neither an InterHuman folder (motions/person1, annots/, split files) nor a \
                 folder of .bvh files",
                a.dataset.display()
            );
        }
        for f in files.into_iter().take(a.clips.unwrap_or(usize::MAX)) {
            let id = f
                .file_stem()
                .map_or_else(|| "clip".into(), |s| s.to_string_lossy().into_owned());
            let motion = match read_motion_file(&f, &MotionReadOptions::default()) {
                Ok(m) => m,
                Err(e) => {
                    clips.push(Err(failed(&id, None, format!("{}: {e}", f.display()))));
                    continue;
                }
            };
            // The sidecar plays InterHuman person files: the motion written as one.
            let person_file = work.join("partners").join(format!("{id}.npy"));
            std::fs::create_dir_all(work.join("partners"))?;
            write_person(&person_file, &motion)
                .with_context(|| format!("writing {}", person_file.display()))?;
            clips.push(Ok(Clip {
                id,
                motion,
                person_file,
                prompt: a
                    .prompt
                    .clone()
                    .unwrap_or_else(|| "Two people interact.".into()),
                cue_frame: None,
                class: None,
            }));
        }
    } else {
        bail!("{}: no such dataset folder", a.dataset.display());
    }
    if clips.is_empty() {
        bail!(
            "{}: the split {} has no clips",
            a.dataset.display(),
            a.split
        );
    }
    Ok(clips)
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

fn table(rows: &[ClipRow]) -> String {
    let mut t = String::from(
        "| clip | class | speed | cue s | onset latency s | min separation m | contacts (disallowed samples) | limit violations | self-collision steps | tracking RMS max rad | interventions | hop ms | error |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        t.push_str(&format!(
            "| {} | {} | {:.1}x | {} | {} | {} | {} ({}) | {} | {} | {} | {} | {} | {} |\n",
            r.id,
            r.class.as_deref().unwrap_or("-"),
            r.speed,
            opt(r.cue_s, 2),
            opt(r.onset_latency_s, 3),
            opt(r.min_separation_m, 3),
            r.contact_pairs,
            r.disallowed_contact_samples,
            r.limit_violations,
            r.self_collision_steps,
            opt(r.tracking_rms_max_rad, 3),
            r.intervention_ticks,
            opt(r.hop_ms_median, 1),
            r.error.as_deref().unwrap_or(""),
        ));
    }
    t
}

fn csv(rows: &[ClipRow]) -> String {
    let mut t = String::from(
        "clip,class,sim_s,wall_s,speed,cue_s,onset_s,onset_latency_s,min_separation_m,contact_pairs,\
         contact_samples,disallowed_contact_samples,limit_violations,self_collision_steps,\
         tracking_rms_max_rad,intervention_ticks,hops,overruns,hop_ms_median,error\n",
    );
    let o = |v: Option<f64>| v.map_or_else(String::new, |x| x.to_string());
    for r in rows {
        t.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\"\n",
            r.id,
            r.class.as_deref().unwrap_or(""),
            r.sim_s,
            r.wall_s,
            r.speed,
            o(r.cue_s),
            o(r.onset_s),
            o(r.onset_latency_s),
            o(r.min_separation_m),
            r.contact_pairs,
            r.contact_samples,
            r.disallowed_contact_samples,
            r.limit_violations,
            r.self_collision_steps,
            o(r.tracking_rms_max_rad),
            r.intervention_ticks,
            r.hops,
            r.overruns,
            o(r.hop_ms_median),
            r.error.as_deref().unwrap_or("").replace('"', "'"),
        ));
    }
    t
}

#[allow(clippy::print_stdout)] // the table and the summary are this command's output
pub fn run(a: &ExperimentArgs) -> Result<()> {
    if !(a.lead_s.is_finite() && a.lead_s >= 0.0 && a.tail_s.is_finite() && a.tail_s >= 0.0) {
        bail!("--lead-s and --tail-s must be finite and >= 0");
    }
    symoflow_daemon::experiment::steps_per_sync(a.control_hz).map_err(|e| anyhow::anyhow!(e))?;
    let python = super::sidecar_python(a.python.as_ref())?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let out = std::path::absolute(&a.out)?;
    let clips = list_clips(a, &out)?;
    let setup = ExperimentSetup {
        robot: a.robot.clone(),
        control_hz: a.control_hz,
        partner_start_s: a.lead_s,
        tail_s: a.tail_s,
        position_m: [1.2, 0.0, 0.0],
        yaw_rad: std::f64::consts::PI,
        python,
        sim_dir: symoflow_daemon::paths::sim_dir(),
        model_toml: String::new(),
        allowed_contacts: a.allowed_contact.clone(),
    };
    // The model once, on the daemon's pool; a fresh engine (and text encoder) per clip.
    let base = symoflow_daemon::config::DaemonConfig::from_toml_str(
        &format!(
            "[robot]\nname = \"{}\"\n[partner]\nsource = \"replay\"\nfile = \"x.npy\"\n\
             [driver]\nkind = \"mock\"\n",
            a.robot
        ),
        Path::new("."),
    )
    .map_err(|e| anyhow::anyhow!("the base config: {e}"))?;
    let pool = symoflow_daemon::daemon::model_pool(&base).map_err(|e| anyhow::anyhow!(e))?;
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(clips.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("experiment [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let rows: Vec<ClipRow> = pool.install(|| -> Result<Vec<ClipRow>> {
        let model = symoflow_daemon::daemon::load_model(&base).map_err(|e| anyhow::anyhow!(e))?;
        let mut rows = Vec::new();
        for entry in &clips {
            let row = match entry {
                Err(row) => row.clone(),
                Ok(clip) => {
                    bar.set_message(clip.id.clone());
                    match symoflow_daemon::daemon::text_encoder(&base, &model) {
                        Ok(encoder) => run_clip(
                            &setup,
                            &model,
                            encoder,
                            clip,
                            &out.join("clips").join(&clip.id),
                        ),
                        Err(e) => failed(&clip.id, clip.class.clone(), e),
                    }
                }
            };
            if let Some(e) = &row.error {
                bar.println(format!("clip {}: FAILED: {e}", row.id));
            }
            rows.push(row);
            bar.inc(1);
        }
        Ok(rows)
    })?;
    bar.finish_and_clear();

    let ran: Vec<&ClipRow> = rows.iter().filter(|r| r.error.is_none()).collect();
    let sim_s: f64 = rows.iter().map(|r| r.sim_s).sum();
    let wall_s: f64 = rows.iter().map(|r| r.wall_s).sum();
    let mins = |f: &dyn Fn(&ClipRow) -> Option<f64>, pick: fn(f64, f64) -> f64| {
        ran.iter().filter_map(|r| f(r)).reduce(pick)
    };
    let intervention_ticks: u64 = ran.iter().map(|r| r.intervention_ticks).sum();
    let ran_sim_s: f64 = ran.iter().map(|r| r.sim_s).sum();
    let mut hops: Vec<f64> = ran.iter().filter_map(|r| r.hop_ms_median).collect();
    hops.sort_by(f64::total_cmp);
    let summary = Summary {
        dataset: a.dataset.clone(),
        split: a.split.clone(),
        robot: a.robot.clone(),
        control_hz: a.control_hz,
        clips: rows.len(),
        failed: rows.len() - ran.len(),
        failures: rows
            .iter()
            .filter_map(|r| r.error.clone().map(|e| (r.id.clone(), e)))
            .collect(),
        sim_s,
        wall_s,
        speed: if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        onset_latency_s: stats(ran.iter().filter_map(|r| r.onset_latency_s).collect()),
        no_onset: ran.iter().filter(|r| r.onset_latency_s.is_none()).count(),
        min_separation_m: mins(&|r| r.min_separation_m, f64::min),
        clips_with_disallowed_contact: ran
            .iter()
            .filter(|r| r.disallowed_contact_samples > 0)
            .count(),
        limit_violations: ran.iter().map(|r| r.limit_violations).sum(),
        self_collision_steps: ran.iter().map(|r| r.self_collision_steps).sum(),
        tracking_rms_max_rad: mins(&|r| r.tracking_rms_max_rad, f64::max),
        interventions_per_min: if ran_sim_s > 0.0 {
            intervention_ticks as f64 / (ran_sim_s / 60.0)
        } else {
            0.0
        },
        hop_ms_median: hops.get(hops.len() / 2).copied(),
        overruns: ran.iter().map(|r| r.overruns).sum(),
    };
    let write = |name: &str, text: &str| -> Result<()> {
        std::fs::write(out.join(name), text).with_context(|| format!("writing {name}"))
    };
    write("clips.json", &serde_json::to_string_pretty(&rows)?)?;
    write("clips.csv", &csv(&rows))?;
    write("clips.md", &table(&rows))?;
    write("summary.json", &serde_json::to_string_pretty(&summary)?)?;
    print!("{}", table(&rows));
    println!(
        "\n{} clips ({} failed), {:.1} s simulated in {:.1} s ({:.1}x real time); onset latency \
         median {} s (max {} s, {} without onset); min separation {} m; {} with disallowed \
         contact; {} limit violations; {} self-collision steps; {:.1} interventions/min",
        summary.clips,
        summary.failed,
        summary.sim_s,
        summary.wall_s,
        summary.speed,
        opt(summary.onset_latency_s.median, 3),
        opt(summary.onset_latency_s.max, 3),
        summary.no_onset,
        opt(summary.min_separation_m, 3),
        summary.clips_with_disallowed_contact,
        summary.limit_violations,
        summary.self_collision_steps,
        summary.interventions_per_min
    );
    println!(
        "table: {} (and clips.csv, clips.json); summary: {}",
        out.join("clips.md").display(),
        out.join("summary.json").display()
    );
    if summary.failed == summary.clips {
        bail!("every clip failed (see above)");
    }
    Ok(())
}
