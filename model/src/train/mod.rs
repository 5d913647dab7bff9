//! Training over a dataset: the VQ-VAE stage ([`train_vq`]) and the flow-transformer stage
//! ([`train_flow`]), each writing a run folder that can be resumed.
//!
//! # Run folder
//! - `train_state.json`: stage, model config, options, the next step, the clip count.
//! - `vq.ckpt` (+ `vq.optim` while a VQ run trains), `flow.ckpt` (+ `flow.optim`): checkpoints
//!   in the [`crate::checkpoint`] format; the optimiser state is burn's burnpack.
//!   A finished flow run holds `vq.ckpt` too, so the folder is a complete model.
//! - `loss.csv`: one row per logged step; `loss.png`: the curves.
//!
//! # Determinism
//! Step `s` draws its batch from `Rng::derive(seed, s)` and re-seeds the backend's random
//! source (dropout) with a value derived from `(seed, s)`, so a resumed run continues exactly
//! as the uninterrupted one would, and two runs with the same seed agree.

pub mod data;
pub mod flow;
pub mod plot;
pub mod schedule;
pub mod vq;

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::ModelConfig;
use crate::error::ModelError;

pub use data::{Augment, MotionDataset, PairClip, PositionBalance};
pub use flow::{FlowTrainOptions, train_flow};
pub use schedule::LrSchedule;
pub use vq::{VqTrainOptions, train_vq, vq_reconstruction_error};

/// File names inside a run folder.
pub const STATE_FILE: &str = "train_state.json";
pub const VQ_CKPT: &str = "vq.ckpt";
pub const VQ_OPTIM: &str = "vq.optim";
pub const FLOW_CKPT: &str = "flow.ckpt";
pub const FLOW_OPTIM: &str = "flow.optim";
pub const LOSS_CSV: &str = "loss.csv";
pub const LOSS_PNG: &str = "loss.png";

/// Options shared by both stages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopOptions {
    pub steps: usize,
    pub batch: usize,
    /// Frames per training window (a multiple of 4).
    pub window: usize,
    pub seed: u64,
    pub schedule: LrSchedule,
    /// Save a checkpoint every this many steps (and at the end).
    pub checkpoint_every: usize,
    /// Write a CSV row every this many steps.
    pub log_every: usize,
    /// Backend name (`flex`, `ndarray`, `cuda`, `wgpu`).
    pub backend: String,
}

impl LoopOptions {
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, reason: String| Err(ModelError::InvalidConfig { field, reason });
        if self.steps == 0 || self.batch == 0 {
            return bad("steps/batch", "must be positive".into());
        }
        if self.checkpoint_every == 0 || self.log_every == 0 {
            return bad("checkpoint_every/log_every", "must be positive".into());
        }
        data::check_window(self.window)?;
        self.schedule.validate()
    }
}

/// What the progress callback sees after each step; the callback returns `false` to stop the
/// run (it checkpoints first, so `--resume` continues from there).
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Steps done so far (1-based count).
    pub step: usize,
    pub total: usize,
    pub lr: f64,
    /// The batch's total loss.
    pub loss: f32,
}

/// Where a run stands, as written to [`STATE_FILE`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// `"vq"` or `"flow"`.
    pub stage: String,
    pub config: ModelConfig,
    pub options: serde_json::Value,
    /// The next step to run (= steps done).
    pub next_step: usize,
    pub train_clips: usize,
    pub crate_version: String,
    /// The loss sums of the steps since the last CSV row, so a resumed run logs the same means.
    #[serde(default)]
    pub pending: LossMeter,
}

/// Averages each loss component over the steps of one log interval: a single batch's loss is
/// too noisy to read a curve from at small batch sizes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LossMeter {
    sums: Vec<f64>,
    count: usize,
}

impl LossMeter {
    pub fn add(&mut self, values: &[f32]) {
        if self.sums.len() != values.len() {
            self.sums = vec![0.0; values.len()];
            self.count = 0;
        }
        for (s, v) in self.sums.iter_mut().zip(values) {
            *s += f64::from(*v);
        }
        self.count += 1;
    }

    /// The means as CSV fields, and a reset; `None` before any step was added.
    pub fn take_csv(&mut self) -> Option<String> {
        if self.count == 0 {
            return None;
        }
        let n = self.count as f64;
        let row = self
            .sums
            .iter()
            .map(|s| format!("{}", (s / n) as f32))
            .collect::<Vec<_>>()
            .join(",");
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        self.count = 0;
        Some(row)
    }
}

/// A run folder.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    fn io(&self, name: &str) -> impl Fn(std::io::Error) -> ModelError + '_ {
        let path = self.path(name);
        move |source| ModelError::RunIo {
            path: path.clone(),
            source,
        }
    }

    /// Create the folder for a fresh run; refuses one that already holds a run (use resume).
    pub fn create_fresh(&self) -> Result<(), ModelError> {
        if self.path(STATE_FILE).exists() {
            return Err(ModelError::RunState {
                path: self.root.clone(),
                reason: "already holds a training run; pass --resume to continue it or choose \
                         another --out"
                    .into(),
            });
        }
        std::fs::create_dir_all(&self.root).map_err(self.io(""))
    }

    pub fn read_state(&self) -> Result<TrainState, ModelError> {
        let path = self.path(STATE_FILE);
        let text = std::fs::read_to_string(&path).map_err(self.io(STATE_FILE))?;
        serde_json::from_str(&text).map_err(|e| ModelError::RunState {
            path,
            reason: format!("does not parse: {e}"),
        })
    }

    pub fn write_state(&self, state: &TrainState) -> Result<(), ModelError> {
        let text = serde_json::to_string_pretty(state).map_err(|e| ModelError::RunState {
            path: self.path(STATE_FILE),
            reason: e.to_string(),
        })?;
        self.write_atomic(STATE_FILE, text.as_bytes())
    }

    pub fn write_atomic(&self, name: &str, bytes: &[u8]) -> Result<(), ModelError> {
        let tmp = self.path(&format!("{name}.tmp"));
        std::fs::write(&tmp, bytes).map_err(self.io(name))?;
        std::fs::rename(&tmp, self.path(name)).map_err(self.io(name))
    }

    /// On resume, check the stored state against what the caller asks for.
    pub fn check_resume(
        &self,
        state: &TrainState,
        stage: &str,
        config: &ModelConfig,
        options: &serde_json::Value,
    ) -> Result<(), ModelError> {
        let mismatch = |what: &str, stored: String, asked: String| ModelError::RunState {
            path: self.path(STATE_FILE),
            reason: format!(
                "cannot resume: the run's {what} differs from this command's\n  run:     \
                 {stored}\n  command: {asked}"
            ),
        };
        if state.stage != stage {
            return Err(mismatch("stage", state.stage.clone(), stage.into()));
        }
        if &state.config != config {
            return Err(mismatch(
                "model config",
                serde_json::to_string(&state.config).unwrap_or_default(),
                serde_json::to_string(config).unwrap_or_default(),
            ));
        }
        if &state.options != options {
            return Err(mismatch(
                "options",
                state.options.to_string(),
                options.to_string(),
            ));
        }
        Ok(())
    }

    /// Keep only the CSV rows of steps before `next_step` (a run that stopped between a log
    /// row and its checkpoint re-runs those steps), or start the file with `header`.
    pub fn prepare_csv(&self, header: &str, next_step: usize) -> Result<(), ModelError> {
        let path = self.path(LOSS_CSV);
        let mut keep = format!("{header}\n");
        if next_step > 0
            && let Ok(text) = std::fs::read_to_string(&path)
        {
            for line in text.lines().skip(1) {
                let step = line.split(',').next().and_then(|s| s.parse::<usize>().ok());
                if step.is_some_and(|s| s <= next_step) {
                    keep.push_str(line);
                    keep.push('\n');
                }
            }
        }
        self.write_atomic(LOSS_CSV, keep.as_bytes())
    }

    pub fn append_csv(&self, row: &str) -> Result<(), ModelError> {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(self.path(LOSS_CSV))
            .map_err(self.io(LOSS_CSV))?;
        writeln!(f, "{row}").map_err(self.io(LOSS_CSV))
    }

    /// Redraw `loss.png` from `loss.csv` (every column after `step,lr`).
    pub fn plot(&self, title: &str) -> Result<(), ModelError> {
        let text = std::fs::read_to_string(self.path(LOSS_CSV)).map_err(self.io(LOSS_CSV))?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        let mut series: Vec<plot::Series> = header
            .iter()
            .skip(2)
            .map(|h| plot::Series {
                name: (*h).to_string(),
                points: Vec::new(),
            })
            .collect();
        for line in lines {
            let cols: Vec<f64> = line
                .split(',')
                .map(|c| c.parse::<f64>().unwrap_or(f64::NAN))
                .collect();
            let Some(&step) = cols.first() else { continue };
            for (s, v) in series.iter_mut().zip(cols.iter().skip(2)) {
                s.points.push((step, *v));
            }
        }
        series.retain(|s| s.points.iter().any(|p| p.1.is_finite() && p.1 > 0.0));
        plot::write_loss_plot(&self.path(LOSS_PNG), title, &series)
    }
}

/// A per-step seed for the backend's random source.
/// The tail of a training step, the same for both stages: the step's losses into the
/// interval meter (a CSV row every `log_every` steps and at the end), the progress callback,
/// and — every `checkpoint_every` steps, at the end, or when the callback stops the run — the
/// checkpoint (`save` writes the weights and the optimiser state), the state file and the plot.
/// Returns whether to keep going.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish_step(
    run: &RunDir,
    state: &mut TrainState,
    o: &LoopOptions,
    done: usize,
    lr: f64,
    losses: &[f32],
    progress: &mut dyn FnMut(&StepReport) -> bool,
    title: &str,
    save: impl FnOnce() -> Result<(), ModelError>,
) -> Result<bool, ModelError> {
    state.pending.add(losses);
    if (done.is_multiple_of(o.log_every) || done == o.steps)
        && let Some(means) = state.pending.take_csv()
    {
        run.append_csv(&format!("{done},{lr:.3e},{means}"))?;
    }
    let report = StepReport {
        step: done,
        total: o.steps,
        lr,
        loss: losses.first().copied().unwrap_or(f32::NAN),
    };
    // The callback may stop the run (Ctrl-C, a test simulating a crash): checkpoint first.
    let keep_going = progress(&report);
    if done.is_multiple_of(o.checkpoint_every) || done == o.steps || !keep_going {
        save()?;
        state.next_step = done;
        run.write_state(state)?;
        run.plot(title)?;
    }
    Ok(keep_going)
}

pub(crate) fn step_seed(seed: u64, step: usize) -> u64 {
    symoflow_motion::rng::Rng::derive(seed, 0x5EED_0000 + step as u64).next_u64()
}

/// Copy a file into the run folder (atomically).
pub(crate) fn copy_into(run: &RunDir, from: &Path, name: &str) -> Result<(), ModelError> {
    let bytes = std::fs::read(from).map_err(|source| ModelError::RunIo {
        path: from.to_path_buf(),
        source,
    })?;
    run.write_atomic(name, &bytes)
}
