//! The reaction engine: the model on its own compute thread, turning the partner's ingested
//! frames into time-stamped plans hop by hop (the streaming online reaction of
//! `symoflow_model::online`), never blocking the control loop.
//!
//! # The plan follows the robot (the rule)
//! A fixed-base robot (`robot.mode = "upper_body"`) cannot walk where a generated reaction
//! walks. So in that mode every decoded frame is translated horizontally so that the
//! reaction's pelvis stays on the robot's base (the model frame's origin, where the robot
//! stands), and the steps each hop commits are **re-encoded from those pinned frames** and
//! replace the generated tokens in the window's executed past: the next hop conditions on the
//! reaction the robot really performs, standing where it stands, and the partner's placement
//! relative to it is the measured one (ingest puts the partner in the robot's frame). In
//! `full_body` mode the base follows the plan, and the plan is performed as generated.
//!
//! # The partner's clock
//! A plan's frame k is performed at `epoch + k / 30 s`, `epoch` being the daemon time of the
//! partner's frame 0 (frame indices follow the source's own timeline). A source whose clock
//! runs slower or faster than the daemon's (a simulator below real time, a mocap server's
//! clock) would carry the plans away from now without bound; so the engine keeps the earliest
//! arrival offset (`receive time - index / 30 s`) of the last [`RESYNC_WINDOW`] frames (late
//! frames only ever raise it) and re-anchors `epoch` when it is more than [`RESYNC_AFTER`] away
//! (counted in `resyncs`).
//!
//! # Deadlines
//! A hop whose compute time exceeds `deadline_factor x hop duration` is counted as an
//! overrun; the control loop keeps playing the previous plan to its end and then holds its
//! last frame. With catch-up on, the next hop decides from the newest partner frames.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use symoflow_drivers::Clock;
use symoflow_model::VqVaeConfig;
use symoflow_model::flow::SamplerOptions;
use symoflow_model::online::{OnlineEngine, OnlineReactionConfig, RootPin, StreamingReaction};
use symoflow_model::pipeline::{MODEL_FPS, SymoflowModel};
use symoflow_model::text::TextEncoder;
use symoflow_motion::Frame;
use symoflow_motion::rng::Rng;

use crate::plan::{Plan, PlanSlot};
use crate::stats::Samples;

/// The engine failed.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("model: {0}")]
    Model(#[from] symoflow_model::ModelError),
    #[error("motion: {0}")]
    Motion(#[from] symoflow_motion::MotionError),
    #[error("{0}")]
    Other(String),
}

/// Frames whose earliest arrival offset anchors the partner's timeline (short: a slow source's
/// plans lag now by about this many frames' drift).
pub const RESYNC_WINDOW: usize = 8;
/// How far that offset may wander from the anchor before the engine re-anchors.
pub const RESYNC_AFTER: Duration = Duration::from_millis(100);

/// One frame of the partner as ingest hands it to the engine.
#[derive(Debug, Clone, Copy)]
pub struct EngineFrame {
    /// 30 fps frame number since the stream began.
    pub index: u64,
    /// Daemon time the frame (or the source frame that completed it) arrived.
    pub receive_time: Duration,
    /// SMPL-22, model frame, robot-centred.
    pub frame: Frame,
}

/// What one hop produced: frames from absolute frame `first_frame` on.
#[derive(Debug, Clone)]
pub struct GeneratedHop {
    pub first_frame: usize,
    pub frames: Vec<Frame>,
    /// How many of `frames` are committed (the rest are estimates).
    pub committed_frames: usize,
    /// Wall-clock ms of the hop's parts: the infill (the partner's window encoded + the
    /// robot's tokens sampled), decoding the window to frames, and re-encoding the executed
    /// steps (fixed base only). `encode_ms` is the infill's partner encoding.
    pub infill_ms: f64,
    pub encode_ms: f64,
    pub decode_ms: f64,
    pub reencode_ms: f64,
}

/// What the engine needs from a reaction model: the model-backed one, or a scripted one in
/// tests.
pub trait ReactionGenerator {
    /// Appends the partner's next frame (30 fps, no gaps).
    fn push_partner(&mut self, frame: Frame);
    /// Whether the next hop can run.
    fn ready(&self) -> bool;
    /// One hop.
    fn hop(&mut self) -> Result<GeneratedHop, EngineError>;
    /// A new prompt (re-embedded).
    fn set_prompt(&mut self, prompt: &str) -> Result<(), EngineError>;
    /// Frames a hop commits.
    fn hop_frames(&self) -> usize;
}

/// Counters and figures of the engine (status and report).
#[derive(Debug, Clone, Default, Serialize)]
pub struct EngineStats {
    pub partner_frames: u64,
    pub hops: u64,
    pub overruns: u64,
    pub plans_published: u64,
    /// Times the partner's timeline was re-anchored (its clock and the daemon's drifted
    /// apart by more than [`RESYNC_AFTER`]).
    pub resyncs: u64,
    pub errors: u64,
    pub last_error: Option<String>,
    pub prompt: String,
    /// Whole hop (infill + decode + re-encode) on the daemon's clock, ms.
    pub hop_ms: Samples,
    /// The hop's parts (see [`GeneratedHop`]), ms.
    pub infill_ms: Samples,
    /// The infill's part that encodes the partner's stretch.
    pub encode_ms: Samples,
    pub decode_ms: Samples,
    pub reencode_ms: Samples,
    /// Threads of the model's pool.
    pub threads: usize,
}

/// The engine's logic without the thread: feed frames, run hops, get plans.
#[derive(Debug)]
pub struct EngineCore<G> {
    generator: G,
    clock: Arc<dyn Clock>,
    period: Duration,
    deadline: Duration,
    /// Daemon time of partner frame 0.
    epoch: Option<Duration>,
    /// Arrival offsets (receive time - index period) of the last frames, signed ns.
    offsets: std::collections::VecDeque<i128>,
    next_index: Option<u64>,
    next_plan_id: u64,
    /// `symoflow run --record`: every frame taken, hop, prompt and plan.
    recorder: Option<crate::record::Recorder>,
    pub stats: EngineStats,
}

impl<G: ReactionGenerator> EngineCore<G> {
    pub fn new(generator: G, clock: Arc<dyn Clock>, deadline_factor: f64) -> Self {
        let period = Duration::from_secs_f64(1.0 / f64::from(MODEL_FPS));
        let deadline = period.mul_f64(generator.hop_frames() as f64 * deadline_factor);
        Self {
            generator,
            clock,
            period,
            deadline,
            epoch: None,
            offsets: std::collections::VecDeque::with_capacity(RESYNC_WINDOW),
            next_index: None,
            next_plan_id: 1,
            recorder: None,
            stats: EngineStats::default(),
        }
    }

    /// Records what `symoflow replay` needs to re-run this engine.
    pub fn with_recorder(mut self, recorder: crate::record::Recorder) -> Self {
        self.recorder = Some(recorder);
        self
    }

    pub fn generator_mut(&mut self) -> &mut G {
        &mut self.generator
    }

    /// Takes one ingested frame. Frames must come in order; a gap (a dropped frame) is
    /// filled by repeating the last frame so the model's 30 fps timeline stays whole.
    pub fn push(&mut self, f: &EngineFrame) {
        if let Some(r) = &self.recorder {
            r.replay(
                self.clock.now(),
                crate::record::ReplayInput::EngineFrame {
                    index: f.index,
                    receive_ns: crate::control::duration_ns(f.receive_time),
                    frame: Box::new(f.frame),
                },
            );
        }
        self.track_epoch(f);
        let expected = *self.next_index.get_or_insert(f.index);
        if f.index < expected {
            return;
        }
        for _ in expected..f.index {
            self.generator.push_partner(f.frame);
            self.stats.partner_frames += 1;
        }
        self.generator.push_partner(f.frame);
        self.stats.partner_frames += 1;
        self.next_index = Some(f.index + 1);
    }

    /// The partner's timeline anchored on the first frame, re-anchored when its clock drifts
    /// (see the module doc).
    fn track_epoch(&mut self, f: &EngineFrame) {
        let offset = f.receive_time.as_nanos() as i128
            - self.period.mul_f64(f.index as f64).as_nanos() as i128;
        if self.offsets.len() == RESYNC_WINDOW {
            self.offsets.pop_front();
        }
        self.offsets.push_back(offset);
        let from_ns = |ns: i128| Duration::from_nanos(u64::try_from(ns.max(0)).unwrap_or(0));
        let Some(epoch) = self.epoch else {
            self.epoch = Some(from_ns(offset));
            return;
        };
        if self.offsets.len() < RESYNC_WINDOW {
            return;
        }
        let earliest = self.offsets.iter().copied().min().unwrap_or(offset);
        let drift = earliest - epoch.as_nanos() as i128;
        if drift.unsigned_abs() > RESYNC_AFTER.as_nanos() {
            self.stats.resyncs += 1;
            tracing::warn!(
                drift_ms = drift as f64 / 1e6,
                "the partner's clock drifted from the daemon's: its timeline re-anchored"
            );
            self.epoch = Some(from_ns(earliest));
        }
    }

    /// Runs a hop if one is due; returns its plan.
    pub fn step(&mut self) -> Option<Plan> {
        if !self.generator.ready() {
            return None;
        }
        let t0 = self.clock.now();
        let result = self.generator.hop();
        let t1 = self.clock.now();
        let plan = self.plan_from(result, t0, t1);
        if let Some(r) = &self.recorder {
            let plan_id = plan.as_ref().map(|p| p.id);
            r.replay(t1, crate::record::ReplayInput::Hop { plan_id });
            if let Some(p) = &plan {
                r.plan(t1, Arc::new(p.clone()));
            }
        }
        plan
    }

    fn plan_from(
        &mut self,
        result: Result<GeneratedHop, EngineError>,
        t0: Duration,
        t1: Duration,
    ) -> Option<Plan> {
        let took = t1.saturating_sub(t0);
        self.stats.hops += 1;
        self.stats.hop_ms.push(took.as_secs_f64() * 1e3);
        if took > self.deadline {
            self.stats.overruns += 1;
            tracing::warn!(
                hop_ms = took.as_secs_f64() * 1e3,
                deadline_ms = self.deadline.as_secs_f64() * 1e3,
                "hop overran its deadline: the previous plan continues"
            );
        }
        match result {
            Ok(h) => {
                self.stats.infill_ms.push(h.infill_ms);
                self.stats.encode_ms.push(h.encode_ms);
                self.stats.decode_ms.push(h.decode_ms);
                self.stats.reencode_ms.push(h.reencode_ms);
                let epoch = self.epoch.unwrap_or(t0);
                let plan = Plan {
                    id: self.next_plan_id,
                    start: epoch + self.period.mul_f64(h.first_frame as f64),
                    period: self.period,
                    frames: h.frames,
                    published: t1,
                    committed_frames: h.committed_frames,
                };
                self.next_plan_id += 1;
                self.stats.plans_published += 1;
                Some(plan)
            }
            Err(e) => {
                self.stats.errors += 1;
                tracing::error!(error = %e, "hop failed: the previous plan continues");
                self.stats.last_error = Some(e.to_string());
                None
            }
        }
    }

    /// A new prompt.
    pub fn set_prompt(&mut self, prompt: &str) {
        if let Some(r) = &self.recorder {
            r.replay(
                self.clock.now(),
                crate::record::ReplayInput::Prompt {
                    text: prompt.to_string(),
                },
            );
        }
        match self.generator.set_prompt(prompt) {
            Ok(()) => {
                tracing::info!(prompt, "prompt changed");
                self.stats.prompt = prompt.to_string();
            }
            Err(e) => {
                self.stats.errors += 1;
                tracing::error!(error = %e, prompt, "prompt refused: the old one stays");
                self.stats.last_error = Some(e.to_string());
            }
        }
    }
}

/// Sampling settings of the model-backed generator.
#[derive(Debug, Clone)]
pub struct GeneratorSettings {
    pub window_frames: usize,
    pub hop_frames: usize,
    pub horizon_frames: usize,
    pub options: SamplerOptions,
    pub seed: u64,
    /// Pin the reaction's root to the robot and re-encode the executed past (fixed base).
    pub pin_root: bool,
    /// Generate the partner's next steps too ([`StreamingReaction::with_anticipation`]).
    pub anticipation: bool,
    /// Infills a hop on prompts asking for touch
    /// ([`StreamingReaction::with_contact_guidance`]; 1 = off).
    pub contact_candidates: usize,
}

impl GeneratorSettings {
    /// The settings the config's `[model]` and `robot.mode` name.
    pub fn from_config(cfg: &crate::config::DaemonConfig) -> Self {
        let m = &cfg.model;
        Self {
            window_frames: m.window_frames,
            hop_frames: m.hop_frames,
            horizon_frames: m.horizon_frames,
            options: SamplerOptions {
                nfe: m.steps_per_hop,
                cfg_scale: m.guidance,
                temperature: m.temperature,
                ..SamplerOptions::default()
            },
            seed: m.seed,
            pin_root: cfg.robot.mode == crate::config::RobotMode::UpperBody,
            anticipation: m.mode == crate::config::EngineMode::Anticipation,
            contact_candidates: m.contact_candidates,
        }
    }
}

/// The generator that runs SyMoFlow: the model library's [`OnlineEngine`] (the same code
/// `symoflow eval --task online-reaction` scores), fed by the engine thread.
#[derive(Debug)]
pub struct ModelGenerator<'m> {
    online: OnlineEngine<'m>,
    encoder: Box<dyn TextEncoder>,
    text: Vec<f32>,
    options: SamplerOptions,
    rng: Rng,
    hop_frames: usize,
    contact_candidates: usize,
}

impl<'m> ModelGenerator<'m> {
    pub fn new(
        model: &'m SymoflowModel,
        encoder: Box<dyn TextEncoder>,
        prompt: &str,
        s: &GeneratorSettings,
    ) -> Result<Self, EngineError> {
        let config = OnlineReactionConfig {
            window_frames: s.window_frames,
            hop_frames: s.hop_frames,
        };
        s.options.validate()?;
        let stream = StreamingReaction::new(model, config, s.horizon_frames, None)?
            .with_catch_up(true)
            .with_anticipation(s.anticipation);
        // The robot stands at the origin of its frame, where the partner is placed from.
        let pin = if s.pin_root {
            RootPin::At { x: 0.0, z: 0.0 }
        } else {
            RootPin::Free
        };
        let mut g = Self {
            online: OnlineEngine::new(stream, pin),
            encoder,
            text: Vec::new(),
            options: s.options,
            rng: Rng::new(s.seed),
            hop_frames: s.hop_frames,
            contact_candidates: s.contact_candidates,
        };
        g.set_prompt(prompt)?;
        Ok(g)
    }
}

impl<'m> ModelGenerator<'m> {
    /// The streaming reaction underneath.
    pub fn stream(&self) -> &StreamingReaction<'m> {
        self.online.stream()
    }
}

impl ReactionGenerator for ModelGenerator<'_> {
    fn push_partner(&mut self, frame: Frame) {
        self.online.push_partner(frame);
    }

    fn ready(&self) -> bool {
        self.online.ready()
    }

    fn hop_frames(&self) -> usize {
        self.hop_frames
    }

    fn set_prompt(&mut self, prompt: &str) -> Result<(), EngineError> {
        let mut e = self.encoder.embed(&[prompt])?;
        self.text = e
            .pop()
            .ok_or_else(|| EngineError::Other("the text encoder returned nothing".into()))?;
        // The touch the new prompt asks for (if any) guides the next hops.
        self.online
            .set_contact_guidance(prompt, self.contact_candidates);
        let k = self.online.stream().contact_candidates();
        if k > 1 {
            tracing::info!(
                candidates = k,
                "contact guidance: the prompt asks for touch, {k} infills a hop"
            );
        }
        Ok(())
    }

    fn hop(&mut self) -> Result<GeneratedHop, EngineError> {
        let d = VqVaeConfig::TIME_DOWNSAMPLE;
        let h = self.online.hop(&self.text, &self.options, &mut self.rng)?;
        let r = &h.result;
        let w0 = h.first_frame;
        let mut frames = h.frames;
        let c1 = r.committed.end * d;
        let now_f = (r.now * d).max(w0);
        let plan_frames = frames.split_off((now_f - w0).min(frames.len()));
        Ok(GeneratedHop {
            first_frame: now_f,
            frames: plan_frames,
            committed_frames: c1.saturating_sub(now_f),
            infill_ms: h.infill_ms,
            encode_ms: r.encode_ms,
            decode_ms: h.decode_ms,
            reencode_ms: h.reencode_ms,
        })
    }
}

/// Commands to the engine thread.
#[derive(Debug, Clone)]
pub enum EngineCommand {
    Prompt(String),
}

/// The engine thread's loop: frames in, plans out, until `stop`.
pub fn run_engine<G: ReactionGenerator>(
    core: &mut EngineCore<G>,
    frames: &Receiver<EngineFrame>,
    commands: &Receiver<EngineCommand>,
    plans: &PlanSlot,
    stats: &Mutex<EngineStats>,
    stop: &AtomicBool,
) {
    let mut published = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        match frames.recv_timeout(Duration::from_millis(5)) {
            Ok(f) => {
                core.push(&f);
                while let Ok(f) = frames.try_recv() {
                    core.push(&f);
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        let mut prompted = false;
        while let Ok(c) = commands.try_recv() {
            match c {
                EngineCommand::Prompt(p) => core.set_prompt(&p),
            }
            prompted = true;
        }
        // The stats hold thousands of samples: copied out when a hop or a prompt changed them.
        let mut changed = prompted;
        if let Some(plan) = core.step() {
            plans.publish(plan);
            changed = true;
        }
        if (changed || published.elapsed() >= crate::control::STATS_PUBLISH_PERIOD)
            && let Ok(mut s) = stats.lock()
        {
            *s = core.stats.clone();
            published = Instant::now();
        }
    }
    if let Ok(mut s) = stats.lock() {
        *s = core.stats.clone();
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use glam::{Quat, Vec3};
    use symoflow_drivers::ManualClock;
    use symoflow_model::online::pin_root;
    use symoflow_motion::NUM_JOINTS;

    /// Commits `hop` frames per hop once `hop * (hops + 1) + 1` frames arrived, "taking"
    /// `cost` on the manual clock; frames carry the partner's x so causality is checkable.
    #[derive(Debug)]
    struct Scripted {
        clock: ManualClock,
        cost: Duration,
        hop: usize,
        seen: Vec<f32>,
        hops: usize,
    }

    impl ReactionGenerator for Scripted {
        fn push_partner(&mut self, frame: Frame) {
            self.seen.push(frame.positions[0].x);
        }
        fn ready(&self) -> bool {
            self.seen.len() > self.hop * (self.hops + 1)
        }
        fn hop(&mut self) -> Result<GeneratedHop, EngineError> {
            self.clock.advance(self.cost);
            self.hops += 1;
            let now = self.hop * self.hops;
            // The reaction mirrors the newest partner frame the hop may see.
            let x = self.seen[now];
            let f = Frame {
                positions: [Vec3::new(-x, 1.0, 0.0); NUM_JOINTS],
                rotations: [Quat::IDENTITY; NUM_JOINTS],
            };
            Ok(GeneratedHop {
                first_frame: now,
                frames: vec![f; 2 * self.hop],
                committed_frames: self.hop,
                infill_ms: 0.0,
                encode_ms: 0.0,
                decode_ms: 0.0,
                reencode_ms: 0.0,
            })
        }
        fn set_prompt(&mut self, _: &str) -> Result<(), EngineError> {
            Ok(())
        }
        fn hop_frames(&self) -> usize {
            self.hop
        }
    }

    fn frame(i: u64, clock: &ManualClock) -> EngineFrame {
        EngineFrame {
            index: i,
            receive_time: clock.now(),
            frame: Frame {
                positions: [Vec3::new(i as f32, 1.0, 0.0); NUM_JOINTS],
                rotations: [Quat::IDENTITY; NUM_JOINTS],
            },
        }
    }

    fn core(cost_ms: u64) -> (EngineCore<Scripted>, ManualClock) {
        let clock = ManualClock::new();
        let g = Scripted {
            clock: clock.clone(),
            cost: Duration::from_millis(cost_ms),
            hop: 8,
            seen: Vec::new(),
            hops: 0,
        };
        (EngineCore::new(g, Arc::new(clock.clone()), 1.0), clock)
    }

    #[test]
    fn hops_come_every_hop_of_partner_frames_and_plans_are_time_stamped() {
        let (mut core, clock) = core(20);
        let mut plans = Vec::new();
        for i in 0..60u64 {
            // Frames on time (the hops' cost does not delay them: another thread ingests).
            let mut f = frame(i, &clock);
            f.receive_time = Duration::from_secs_f64(i as f64 / 30.0);
            core.push(&f);
            if let Some(p) = core.step() {
                plans.push((i, p));
            }
            clock.advance(Duration::from_secs_f64(1.0 / 30.0));
        }
        let at: Vec<u64> = plans.iter().map(|(i, _)| *i).collect();
        assert_eq!(at, vec![8, 16, 24, 32, 40, 48, 56]);
        for (i, p) in &plans {
            // Frame k of the plan is performed when partner frame k was due: the plan starts
            // at the partner's newest frame.
            let expect = Duration::from_secs_f64(*i as f64 / 30.0);
            assert!(
                p.start.abs_diff(expect) < Duration::from_micros(50),
                "{p:?}"
            );
        }
        assert_eq!(core.stats.overruns, 0);
        assert_eq!(core.stats.hops, 7);
    }

    #[test]
    fn the_causal_engine_never_sees_a_frame_from_the_future() {
        let (mut core, clock) = core(5);
        for i in 0..40u64 {
            core.push(&frame(i, &clock));
            let before = core.generator.seen.len();
            if let Some(p) = core.step() {
                // The reaction only depends on frames pushed before the hop ran.
                let x = -p.frames[0].positions[0].x;
                assert!(
                    (x as usize) < before,
                    "hop used frame {x} with {before} known"
                );
            }
        }
    }

    #[test]
    fn a_slow_hop_is_an_overrun_and_publishes_late() {
        let (mut core, clock) = core(400);
        for i in 0..9u64 {
            core.push(&frame(i, &clock));
            core.step();
        }
        assert_eq!(core.stats.overruns, 1);
        assert_eq!(core.stats.plans_published, 1);
    }

    #[test]
    fn a_partner_clock_slower_than_the_daemons_is_re_anchored_and_jitter_is_not() {
        // Frames stamped 30 fps on the source's timeline arriving at 0.6x that rate (a
        // simulator below real time): the plans must start near now, not ever further back.
        let (mut core, clock) = core(5);
        let mut last = None;
        for i in 0..300u64 {
            core.push(&frame(i, &clock));
            if let Some(p) = core.step() {
                last = Some((clock.now(), p));
            }
            clock.advance(Duration::from_secs_f64(1.0 / 18.0));
        }
        let (now, p) = last.unwrap();
        // The plan's first frame is the partner's newest: performed about now, within the
        // window's drift (8 frames x 22 ms) and the re-anchoring threshold.
        let drift_per_frame = 1.0 / 18.0 - 1.0 / 30.0;
        let bound = Duration::from_secs_f64(RESYNC_WINDOW as f64 * drift_per_frame)
            + RESYNC_AFTER
            + Duration::from_millis(20);
        assert!(
            p.start.abs_diff(now) < bound,
            "plan starts {:?}, now {now:?}",
            p.start
        );
        assert!(core.stats.resyncs >= 10, "{}", core.stats.resyncs);

        // On time but jittery (every third frame 80 ms late): never re-anchored.
        let (mut steady, clock) = self::core(5);
        for i in 0..300u64 {
            let mut f = frame(i, &clock);
            f.receive_time = Duration::from_secs_f64(i as f64 / 30.0);
            if i % 3 == 0 {
                f.receive_time += Duration::from_millis(80);
            }
            steady.push(&f);
            steady.step();
            clock.advance(Duration::from_secs_f64(1.0 / 30.0));
        }
        assert_eq!(steady.stats.resyncs, 0);
    }

    #[test]
    fn gaps_are_filled_so_the_timeline_stays_whole() {
        let (mut core, clock) = core(5);
        core.push(&frame(0, &clock));
        core.push(&frame(3, &clock));
        assert_eq!(core.generator.seen, vec![0.0, 3.0, 3.0, 3.0]);
        core.push(&frame(2, &clock));
        assert_eq!(core.stats.partner_frames, 4);
    }

    #[test]
    fn pinning_keeps_the_pose_and_moves_the_pelvis_to_the_axis() {
        let mut f = Frame {
            positions: [Vec3::new(0.5, 1.0, -0.2); NUM_JOINTS],
            rotations: [Quat::IDENTITY; NUM_JOINTS],
        };
        f.positions[20] = Vec3::new(0.8, 1.2, 0.1);
        // The daemon's rule: the robot stands at the origin of its frame.
        let p = pin_root(&f, 0.0, 0.0);
        assert_eq!(p.positions[0], Vec3::new(0.0, 1.0, 0.0));
        assert!((p.positions[20] - Vec3::new(0.3, 1.2, 0.3)).length() < 1e-6);
    }
}
