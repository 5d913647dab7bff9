//! `symoflow replay FILE.mcap`: re-runs the engine and the control loop from a recording's
//! inputs and checks that they reproduce the recorded plans and commands, value for value.
//!
//! What is fed back (the recording's `replay` channel, [`ReplayInput`]): the engine gets every
//! frame it took, its prompts and a hop wherever the live engine ran one; the control loop
//! gets, at each recorded tick (the `joint_states` messages' times), the measured state the
//! driver returned, the plan and partner frame the live loop took at that tick, the latch as
//! the tick found it, and the limits and gains a reload applied. The model, the robot files
//! and the safety files are read from disk as the recording's config names them; the
//! recording's own config (its metadata) replaces the file on disk.
//!
//! The live run and the replay share the code that computes (the engine's core and the
//! control loop's core); only the clock, the threads and the bus are replaced. A difference is
//! a bug: a hidden input (a wall-clock read, an unrecorded state) or a nondeterministic kernel.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;
use symoflow_drivers::{
    DriverError, GroupState, JointGroup, JointState, JointTargets, ManualClock, SoftStart,
    StopAction,
};
use symoflow_motion::Frame;

use crate::config::DaemonConfig;
use crate::control::{ControlCore, ControlSetup, PartnerFrame, PartnerSlot};
use crate::engine::{EngineCore, EngineFrame, GeneratorSettings, ModelGenerator};
use crate::plan::{Plan, PlanSlot};
use crate::record::{METADATA_NAME, RecordingMeta, ReplayInput};
use crate::robot::RobotFiles;

/// A recording could not be read or replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("{path}: message {index} on {topic}: {message}")]
    Message {
        path: PathBuf,
        topic: String,
        index: usize,
        message: String,
    },
    #[error("{0}")]
    Setup(String),
}

/// A recorded plan as the plan channel holds it.
#[derive(Debug, Clone, serde::Deserialize)]
struct PlanRecord {
    id: u64,
    start_ns: u64,
    period_ns: u64,
    committed_frames: usize,
    frames: Vec<Frame>,
}

#[derive(Debug, Clone, serde::Deserialize)]
struct ReplayRecord {
    seq: u64,
    input: ReplayInput,
}

/// What a recording holds, read back.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub meta: RecordingMeta,
    /// Replay inputs by their number, with their daemon time.
    pub inputs: Vec<(u64, Duration, ReplayInput)>,
    /// Recorded plans by id.
    pub plans: BTreeMap<u64, Plan>,
    /// Commands (positions, velocities) by tick time.
    pub commands: BTreeMap<Duration, (Vec<f64>, Vec<f64>)>,
    /// Measured state of every tick, in order.
    pub ticks: Vec<(Duration, JointState)>,
    /// Where reading stopped early (a recording cut short): the reader's error.
    pub cut_short: Option<String>,
}

impl Recording {
    /// Reads `path`: a finished recording, or one cut short (everything up to its last
    /// complete chunk).
    pub fn read(path: &Path) -> Result<Self, ReplayError> {
        let read_err = |message: String| ReplayError::Read {
            path: path.to_path_buf(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| read_err(format!("cannot read: {e}")))?;
        let reader = mcap::read::ChunkFlattener::new_with_options(
            &bytes,
            enumset::enum_set!(mcap::read::Options::IgnoreEndMagic),
        )
        .map_err(|e| read_err(format!("not an MCAP file: {e}")))?;
        let mut topics: BTreeMap<u16, String> = BTreeMap::new();
        let mut meta: Option<RecordingMeta> = None;
        let mut raw: Vec<(String, u64, Vec<u8>)> = Vec::new();
        let mut cut_short = None;
        for r in reader {
            match r {
                Ok(mcap::records::Record::Channel(c)) => {
                    topics.insert(c.id, c.topic);
                }
                Ok(mcap::records::Record::Metadata(m)) if m.name == METADATA_NAME => {
                    let text = m
                        .metadata
                        .get("meta")
                        .ok_or_else(|| read_err("the symoflow metadata has no `meta`".into()))?;
                    meta = Some(serde_json::from_str(text).map_err(|e| {
                        read_err(format!("the symoflow metadata does not parse: {e}"))
                    })?);
                }
                Ok(mcap::records::Record::Message { header, data }) => {
                    let topic = topics.get(&header.channel_id).cloned().unwrap_or_default();
                    raw.push((topic, header.log_time, data.into_owned()));
                }
                Ok(_) => {}
                Err(e) => {
                    cut_short = Some(e.to_string());
                    break;
                }
            }
        }
        let meta = meta.ok_or_else(|| {
            read_err(
                "no symoflow metadata: not a `symoflow run --record` file, or one from before \
                 replay existed"
                    .into(),
            )
        })?;
        let robot = &meta.robot;
        let t_of = |log_ns: u64| Duration::from_nanos(log_ns.saturating_sub(meta.epoch_ns));
        let mut rec = Self {
            path: path.to_path_buf(),
            inputs: Vec::new(),
            plans: BTreeMap::new(),
            commands: BTreeMap::new(),
            ticks: Vec::new(),
            cut_short,
            meta: meta.clone(),
        };
        let (replay_t, plan_t) = (
            format!("/symoflow/{robot}/replay"),
            format!("/symoflow/{robot}/plan"),
        );
        let (command_t, state_t) = (
            format!("/{robot}/joint_command"),
            format!("/{robot}/joint_states"),
        );
        for (index, (topic, log_ns, data)) in raw.iter().enumerate() {
            let msg_err = |message: String| ReplayError::Message {
                path: path.to_path_buf(),
                topic: topic.clone(),
                index,
                message,
            };
            let t = t_of(*log_ns);
            if *topic == replay_t {
                let r: ReplayRecord =
                    serde_json::from_slice(data).map_err(|e| msg_err(e.to_string()))?;
                rec.inputs.push((r.seq, t, r.input));
            } else if *topic == plan_t {
                let p: PlanRecord =
                    serde_json::from_slice(data).map_err(|e| msg_err(e.to_string()))?;
                rec.plans.insert(
                    p.id,
                    Plan {
                        id: p.id,
                        start: Duration::from_nanos(p.start_ns),
                        period: Duration::from_nanos(p.period_ns),
                        frames: p.frames,
                        published: t,
                        committed_frames: p.committed_frames,
                    },
                );
            } else if *topic == command_t || *topic == state_t {
                let m = symoflow_drivers::zenoh::decode_cdr(data)
                    .map_err(|e| msg_err(e.to_string()))?;
                if *topic == command_t {
                    rec.commands
                        .insert(t, (m.positions_rad, m.velocities_rad_s));
                } else {
                    rec.ticks.push((
                        t,
                        JointState {
                            positions_rad: m.positions_rad,
                            velocities_rad_s: m.velocities_rad_s,
                            efforts_nm: m.efforts_nm,
                        },
                    ));
                }
            }
        }
        rec.inputs.sort_by_key(|(seq, _, _)| *seq);
        Ok(rec)
    }

    /// Numbers missing from the replay inputs (records the live writer dropped, or lost
    /// past a cut): the replay is exact only up to the first.
    pub fn lost_inputs(&self) -> Vec<u64> {
        let mut lost = Vec::new();
        let mut next = 0;
        for (seq, _, _) in &self.inputs {
            while next < *seq {
                lost.push(next);
                next += 1;
            }
            next = seq + 1;
        }
        lost
    }

    /// The config the recording ran with, its model pool at the thread count the run had.
    pub fn config(&self) -> DaemonConfig {
        let mut c = self.meta.config.clone();
        c.base_dir = self.meta.base_dir.clone();
        c.model.threads = Some(self.meta.model_threads.max(1));
        c
    }
}

/// What the engine's re-run found.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EngineReplay {
    pub frames: u64,
    pub hops: u64,
    pub plans: u64,
    /// Plans equal to the recorded ones (id, start, period, committed frames, every frame).
    pub plans_equal: u64,
    /// Recorded plans missing from the recording (past a cut): compared against nothing.
    pub plans_unrecorded: u64,
    pub max_abs_diff_m: f64,
    pub first_difference: Option<String>,
}

/// What the control loop's re-run found.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ControlReplay {
    pub ticks: u64,
    pub commands_recorded: u64,
    pub commands_replayed: u64,
    pub commands_equal: u64,
    pub max_abs_diff_rad: f64,
    pub first_difference: Option<String>,
}

/// The replay's report.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    pub recording: PathBuf,
    pub robot: String,
    pub duration_s: f64,
    /// The reader's error where a recording cut short ends.
    pub cut_short: Option<String>,
    /// Replay inputs the recording lacks (by number).
    pub lost_inputs: usize,
    /// `rerun`: the engine re-ran and the control loop followed its plans; `recorded`: the
    /// control loop followed the recorded plans.
    pub plans: &'static str,
    pub engine: Option<EngineReplay>,
    pub control: ControlReplay,
    /// Everything compared was equal.
    pub reproduced: bool,
}

/// Where the plans the control loop follows come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanSource {
    /// Re-run the engine from its recorded inputs (the model is loaded).
    Rerun,
    /// The plans the recording holds (no model needed).
    Recorded,
}

/// Replays `rec`.
pub fn replay(rec: &Recording, source: PlanSource) -> Result<ReplayReport, ReplayError> {
    let config = rec.config();
    let (engine, plans) = match source {
        PlanSource::Rerun => {
            let (e, p) = rerun_engine(rec, &config)?;
            (Some(e), p)
        }
        PlanSource::Recorded => (None, rec.plans.clone()),
    };
    let control = rerun_control(rec, &config, &plans)?;
    let reproduced = engine.as_ref().is_none_or(|e| e.first_difference.is_none())
        && control.first_difference.is_none();
    Ok(ReplayReport {
        recording: rec.path.clone(),
        robot: rec.meta.robot.clone(),
        duration_s: rec.ticks.last().map_or(0.0, |(t, _)| t.as_secs_f64())
            - rec.ticks.first().map_or(0.0, |(t, _)| t.as_secs_f64()),
        cut_short: rec.cut_short.clone(),
        lost_inputs: rec.lost_inputs().len(),
        plans: match source {
            PlanSource::Rerun => "rerun",
            PlanSource::Recorded => "recorded",
        },
        engine,
        control,
        reproduced,
    })
}

fn frame_diff(a: &Frame, b: &Frame) -> f64 {
    let mut d = 0.0f64;
    for (p, q) in a.positions.iter().zip(&b.positions) {
        d = d.max(f64::from((*p - *q).abs().max_element()));
    }
    for (p, q) in a.rotations.iter().zip(&b.rotations) {
        d = d.max(f64::from(
            (glam::Vec4::from(*p) - glam::Vec4::from(*q))
                .abs()
                .max_element(),
        ));
    }
    d
}

/// The engine from its recorded inputs, on a manual clock; the plans it makes, by id.
fn rerun_engine(
    rec: &Recording,
    config: &DaemonConfig,
) -> Result<(EngineReplay, BTreeMap<u64, Plan>), ReplayError> {
    let pool = crate::daemon::model_pool(config).map_err(ReplayError::Setup)?;
    pool.install(|| {
        let model = crate::daemon::load_model(config).map_err(ReplayError::Setup)?;
        let encoder = crate::daemon::text_encoder(config, &model).map_err(ReplayError::Setup)?;
        let settings = GeneratorSettings::from_config(config);
        let generator = ModelGenerator::new(&model, encoder, &config.model.prompt, &settings)
            .map_err(|e| ReplayError::Setup(e.to_string()))?;
        let mut core = EngineCore::new(
            generator,
            Arc::new(ManualClock::new()),
            config.model.deadline_factor,
        );
        let mut out = EngineReplay::default();
        let mut plans = BTreeMap::new();
        for (_, t, input) in &rec.inputs {
            match input {
                ReplayInput::EngineFrame {
                    index,
                    receive_ns,
                    frame,
                } => {
                    out.frames += 1;
                    core.push(&EngineFrame {
                        index: *index,
                        receive_time: Duration::from_nanos(*receive_ns),
                        frame: **frame,
                    });
                }
                ReplayInput::Prompt { text } => core.set_prompt(text),
                ReplayInput::Hop { plan_id } => {
                    out.hops += 1;
                    let plan = core.step();
                    let note = |out: &mut EngineReplay, what: String| {
                        if out.first_difference.is_none() {
                            out.first_difference = Some(format!(
                                "hop {} (t = {:.3} s): {what}",
                                out.hops,
                                t.as_secs_f64()
                            ));
                        }
                    };
                    match (plan, plan_id) {
                        (None, None) => {}
                        (None, Some(id)) => note(&mut out, format!("plan {id} was not made")),
                        (Some(p), None) => {
                            note(
                                &mut out,
                                format!("made plan {} the live engine did not", p.id),
                            );
                        }
                        (Some(p), Some(id)) => {
                            out.plans += 1;
                            compare_plan(&mut out, &p, *id, rec.plans.get(id), &note);
                            plans.insert(p.id, p);
                        }
                    }
                }
                _ => {}
            }
        }
        Ok((out, plans))
    })
}

fn compare_plan(
    out: &mut EngineReplay,
    p: &Plan,
    id: u64,
    recorded: Option<&Plan>,
    note: &dyn Fn(&mut EngineReplay, String),
) {
    let Some(r) = recorded else {
        out.plans_unrecorded += 1;
        return;
    };
    if p.id != id {
        note(out, format!("made plan {} where plan {id} was", p.id));
        return;
    }
    if p.start != r.start || p.period != r.period || p.committed_frames != r.committed_frames {
        note(
            out,
            format!(
                "plan {id}: start {:?} / {:?}, period {:?} / {:?}, committed {} / {} (replayed / recorded)",
                p.start, r.start, p.period, r.period, p.committed_frames, r.committed_frames
            ),
        );
        return;
    }
    if p.frames.len() != r.frames.len() {
        note(
            out,
            format!(
                "plan {id}: {} frames / {} recorded",
                p.frames.len(),
                r.frames.len()
            ),
        );
        return;
    }
    let d = p
        .frames
        .iter()
        .zip(&r.frames)
        .map(|(a, b)| frame_diff(a, b))
        .fold(0.0, f64::max);
    out.max_abs_diff_m = out.max_abs_diff_m.max(d);
    if p.frames == r.frames {
        out.plans_equal += 1;
    } else {
        note(out, format!("plan {id}: frames differ by up to {d:e}"));
    }
}

/// The driver stand-in: returns the recorded measured states (what the control loop sends
/// is read from the loop itself, as the recording took it).
struct ReplayGroup {
    joints: Vec<String>,
    state: GroupState,
    measured: Arc<Mutex<VecDeque<JointState>>>,
}

impl JointGroup for ReplayGroup {
    fn joint_names(&self) -> &[String] {
        &self.joints
    }
    fn state(&self) -> GroupState {
        self.state
    }
    fn stop_action(&self) -> StopAction {
        StopAction::Hold
    }
    fn connect(&mut self) -> Result<(), DriverError> {
        self.state = GroupState::Connected;
        Ok(())
    }
    fn enable(&mut self, _: &JointTargets, _: &SoftStart) -> Result<(), DriverError> {
        self.state = GroupState::Enabled;
        Ok(())
    }
    fn send_targets(&mut self, _: &JointTargets) -> Result<(), DriverError> {
        Ok(())
    }
    fn read_state(&mut self) -> Result<JointState, DriverError> {
        self.measured
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .pop_front()
            .ok_or_else(|| DriverError::Config {
                key: "replay".into(),
                message: "the recording has no measured state for this read".into(),
            })
    }
    fn hold(&mut self) -> Result<(), DriverError> {
        self.state = GroupState::Holding;
        Ok(())
    }
    fn damp(&mut self) -> Result<(), DriverError> {
        self.state = GroupState::Damping;
        Ok(())
    }
    fn disable(&mut self) -> Result<(), DriverError> {
        self.state = GroupState::Connected;
        Ok(())
    }
    fn set_gain_override(&mut self, _: Option<f64>, _: Option<f64>) -> Result<(), DriverError> {
        Ok(())
    }
}

/// Puts the replay's latch where the live one was when the tick found it.
fn apply_latch(
    latch: &crate::safety::SafetyLatch,
    latched: bool,
    generation: u64,
    reasons: &[String],
    present: &[String],
) {
    let now = latch.state();
    for c in &now.present {
        if !present.contains(c) {
            latch.set_cause(c, false);
        }
    }
    for c in present {
        if !now.present.contains(c) {
            latch.set_cause(c, true);
        }
    }
    let reason = reasons.last().map_or("e-stop (recorded)", String::as_str);
    while latch.generation() < generation {
        // A trip and its reset between two ticks: the loop saw only the reset.
        if !latch.is_latched() {
            latch.trip(reason);
        }
        let before = latch.generation();
        if latch.reset().is_err() || latch.generation() == before {
            break;
        }
    }
    if latched && !latch.is_latched() {
        latch.trip(reason);
    }
}

/// The control loop at the recorded ticks, fed the recorded inputs.
fn rerun_control(
    rec: &Recording,
    config: &DaemonConfig,
    plans: &BTreeMap<u64, Plan>,
) -> Result<ControlReplay, ReplayError> {
    let setup_err = |e: &dyn std::fmt::Display| ReplayError::Setup(e.to_string());
    let files =
        RobotFiles::load(&config.robots_dir(), &config.robot.name).map_err(|e| setup_err(&e))?;
    let retargeter = files
        .retargeter(config.robot.mode)
        .map_err(|e| setup_err(&e))?;
    let joints = rec.meta.joints.clone();
    let resolve = |spec: &crate::safety::SafetySpec| {
        files
            .safety_limits(&joints, spec)
            .map(Arc::new)
            .map_err(|e| setup_err(&format!("safety limits: {e}")))
    };
    let limits = resolve(&config.safety)?;
    let start = rec
        .inputs
        .iter()
        .find_map(|(_, _, i)| match i {
            ReplayInput::Start { state } => Some(state.clone()),
            _ => None,
        })
        .ok_or_else(|| ReplayError::Setup("the recording has no start state".into()))?;
    let measured = Arc::new(Mutex::new(VecDeque::from([start])));
    let group = ReplayGroup {
        joints: joints.clone(),
        state: GroupState::Disconnected,
        measured: measured.clone(),
    };
    let plan_slot = PlanSlot::new();
    let partner: PartnerSlot = Arc::new(Mutex::new(None));
    let latch = crate::safety::SafetyLatch::new();
    let limit_slot: crate::control::LimitsSlot = Arc::new(Mutex::new(None));
    let gain_slot: crate::control::GainSlot = Arc::new(Mutex::new(None));
    let mut core = ControlCore::new(
        Box::new(group),
        retargeter,
        ControlSetup::from_config(
            &config.control,
            plan_slot.clone(),
            limits,
            latch.clone(),
            partner.clone(),
        ),
    )
    .map_err(|e| setup_err(&e))?
    .with_gain_updates(gain_slot.clone())
    .with_limit_updates(limit_slot.clone());
    core.start().map_err(|e| setup_err(&e))?;

    // The control inputs by tick.
    let mut by_tick: BTreeMap<Duration, Vec<&ReplayInput>> = BTreeMap::new();
    for (_, t, i) in &rec.inputs {
        if matches!(
            i,
            ReplayInput::PlanTaken { .. }
                | ReplayInput::PartnerTaken { .. }
                | ReplayInput::Latch { .. }
                | ReplayInput::Limits { .. }
                | ReplayInput::Gains { .. }
        ) {
            by_tick.entry(*t).or_default().push(i);
        }
    }
    let mut out = ControlReplay {
        commands_recorded: rec.commands.len() as u64,
        ..Default::default()
    };
    let note = |out: &mut ControlReplay, t: Duration, what: String| {
        if out.first_difference.is_none() {
            out.first_difference = Some(format!("tick at t = {:.4} s: {what}", t.as_secs_f64()));
        }
    };
    for (t, state) in &rec.ticks {
        measured
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push_back(state.clone());
        for input in by_tick.get(t).into_iter().flatten() {
            match input {
                ReplayInput::PlanTaken { id } => match plans.get(id) {
                    Some(p) => plan_slot.publish(p.clone()),
                    None => note(&mut out, *t, format!("plan {id} was taken but never made")),
                },
                ReplayInput::PartnerTaken {
                    receive_ns,
                    positions,
                } => {
                    *partner.lock().unwrap_or_else(|p| p.into_inner()) = Some(PartnerFrame {
                        receive_time: Duration::from_nanos(*receive_ns),
                        positions: **positions,
                    });
                }
                ReplayInput::Latch {
                    latched,
                    generation,
                    reasons,
                    present,
                } => apply_latch(&latch, *latched, *generation, reasons, present),
                ReplayInput::Limits { safety } => {
                    let l = resolve(safety)?;
                    *limit_slot.lock().unwrap_or_else(|p| p.into_inner()) =
                        Some((l, (**safety).clone()));
                }
                ReplayInput::Gains { kp, kd } => {
                    *gain_slot.lock().unwrap_or_else(|p| p.into_inner()) = Some((*kp, *kd));
                }
                _ => {}
            }
        }
        if let Err(e) = core.tick(*t) {
            note(&mut out, *t, format!("the replayed tick failed: {e}"));
            break;
        }
        out.ticks += 1;
        let replayed = core.sent_last_tick();
        if replayed.is_some() {
            out.commands_replayed += 1;
        }
        match (replayed, rec.commands.get(t)) {
            (None, None) => {}
            (Some(_), None) => note(&mut out, *t, "sent a command the live loop did not".into()),
            (None, Some(_)) => note(&mut out, *t, "sent nothing where the live loop did".into()),
            (Some((p, v)), Some((rp, rv))) => {
                let d = p
                    .iter()
                    .zip(rp)
                    .chain(v.iter().zip(rv))
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                out.max_abs_diff_rad = out.max_abs_diff_rad.max(d);
                if p == *rp && v == *rv {
                    out.commands_equal += 1;
                } else {
                    let j = p
                        .iter()
                        .zip(rp)
                        .position(|(a, b)| a != b)
                        .map_or_else(|| "velocity".to_string(), |k| joints[k].clone());
                    note(
                        &mut out,
                        *t,
                        format!("command differs (joint {j}, by up to {d:e})"),
                    );
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn a_latch_is_brought_where_the_live_one_was() {
        let l = crate::safety::SafetyLatch::new();
        apply_latch(&l, true, 0, &["zenoh e-stop".into()], &[]);
        assert!(l.is_latched());
        assert_eq!(l.state().reasons, vec!["zenoh e-stop".to_string()]);
        // Released by a reset: the generation moves.
        apply_latch(&l, false, 1, &[], &[]);
        assert!(!l.is_latched());
        assert_eq!(l.generation(), 1);
        // A trip and its reset between two ticks: the replay sees the reset too.
        apply_latch(&l, false, 2, &[], &[]);
        assert_eq!(l.generation(), 2);
        assert!(!l.is_latched());
        // A cause present latches; gone, it clears (the latch stays until a reset).
        apply_latch(&l, true, 2, &["button".into()], &["button".into()]);
        assert!(l.is_latched());
        assert_eq!(l.state().present, vec!["button".to_string()]);
        apply_latch(&l, true, 2, &["button".into()], &[]);
        assert!(l.state().present.is_empty());
        assert!(l.is_latched());
    }

    #[test]
    fn a_file_that_is_not_a_recording_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.mcap");
        std::fs::write(&p, b"not an mcap").unwrap();
        let e = Recording::read(&p).unwrap_err().to_string();
        assert!(e.contains("x.mcap"), "{e}");
        let e = Recording::read(&dir.path().join("missing.mcap"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("missing.mcap") && e.contains("cannot read"),
            "{e}"
        );
    }
}
