//! `symoflow bench pipeline`: the daemon's own path measured piece by piece, on the mock
//! robot, written as JSON.
//!
//! - **Command latency** (model time excluded): one partner frame through the ingest (validate,
//!   place, resample, fit) and then one control tick (newest plan sampled with the crossfade,
//!   streaming retarget, limits, the mock's send and read), timed together per frame.
//! - **Tick jitter**: the control loop's own thread at `rate_hz` on the wall clock for
//!   `jitter_s`, tick start minus its schedule.
//! - **Hop**: the engine's hop exactly as the daemon runs it ([`ModelGenerator`]: partner
//!   window encoded, robot tokens sampled, window decoded, executed steps re-encoded) with the
//!   shipped model and with the `paper` config (random weights, the shipped model's
//!   normalisation, a hashed text embedding), in the model's own thread pool.
//! - **Memory**: the process's peak resident set (`/proc/self/status`) after the daemon's own
//!   work (shipped model, control loop, ingest), and again after the `paper` model too.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use symoflow_drivers::{Clock, ManualClock, SystemClock};
use symoflow_model::pipeline::{SymoflowModel, text_encoder_by_name};
use symoflow_model::{ModelConfig, ModelError, VqVaeConfig};
use symoflow_motion::Motion;
use symoflow_motion::io::{MotionReadOptions, read_motion_file};

use crate::config::{self, DaemonConfig};
use crate::control::{ControlCore, ControlStats};
use crate::engine::{GeneratorSettings, ModelGenerator, ReactionGenerator};
use crate::input::PartnerSource;
use crate::input::replay::{ReplayOptions, ReplaySource};
use crate::plan::{Plan, PlanSlot};
use crate::robot::RobotFiles;
use crate::stats::{Samples, Summary, memory_mb};
use crate::{hardware, partner};

/// Goals of the daemon issue.
pub const GOAL_LATENCY_P99_MS: f64 = 2.0;
pub const GOAL_JITTER_P99_MS: f64 = 0.5;
pub const GOAL_HOP_PAPER_MS: f64 = 267.0;
pub const GOAL_HOP_SHIPPED_MS: f64 = 60.0;
pub const GOAL_RSS_MB: f64 = 400.0;

/// What to measure.
#[derive(Debug, Clone)]
pub struct PipelineBenchOptions {
    /// Daemon config whose robot, partner file and model settings are used (driver: mock).
    pub config: DaemonConfig,
    /// Partner frames timed for the command latency.
    pub latency_frames: usize,
    /// Control rate and duration of the jitter run.
    pub jitter_rate_hz: f64,
    pub jitter_s: f64,
    /// Hops timed per model (after one warm-up hop).
    pub hops: usize,
    /// Also time the hop at the `paper` config.
    pub paper: bool,
}

/// The figures.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineBench {
    pub robot: String,
    pub build: &'static str,
    pub model_threads: usize,
    pub latency_frames: usize,
    /// Partner frame in -> joint command out, model excluded, ms.
    pub command_latency_ms: Summary,
    /// The supervisor's part of each tick (limits, separation from the full partner
    /// skeleton, watchdogs), us.
    pub supervisor_us: Summary,
    /// Intervention episodes per minute of the replay, by kind.
    pub interventions_per_min: BTreeMap<String, f64>,
    pub jitter_rate_hz: f64,
    pub jitter_s: f64,
    pub tick_jitter_ms: Summary,
    pub missed_ticks: u64,
    pub ticks: u64,
    /// The hop at the shipped model.
    pub hop_shipped: HopFigures,
    /// The hop at the `paper` config (random weights).
    pub hop_paper: Option<HopFigures>,
    pub window_frames: usize,
    pub hop_frames: usize,
    pub steps_per_hop: usize,
    /// Peak resident set after everything the daemon itself does (the shipped model loaded
    /// and run, the control loop, the ingest), MB.
    pub peak_rss_mb: Option<f64>,
    /// Peak resident set once the `paper` model was loaded and run as well (the bench holds
    /// both), MB.
    pub peak_rss_with_paper_mb: Option<f64>,
    pub goals: Goals,
}

/// A hop and its parts ([`crate::engine::GeneratedHop`]), ms.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct HopFigures {
    pub whole_ms: Summary,
    pub infill_ms: Summary,
    /// The infill's part that encodes the partner's stretch.
    pub encode_ms: Summary,
    pub decode_ms: Summary,
    pub reencode_ms: Summary,
}

impl HopFigures {
    fn of(samples: &[Samples; 5]) -> Self {
        Self {
            whole_ms: samples[0].summary(),
            infill_ms: samples[1].summary(),
            decode_ms: samples[2].summary(),
            reencode_ms: samples[3].summary(),
            encode_ms: samples[4].summary(),
        }
    }
}

/// Each goal and whether it was met.
#[derive(Debug, Clone, Serialize)]
pub struct Goals {
    pub command_latency_p99_ms: (f64, Option<bool>),
    pub tick_jitter_p99_ms: (f64, Option<bool>),
    pub hop_paper_p50_ms: (f64, Option<bool>),
    pub hop_shipped_p50_ms: (f64, Option<bool>),
    pub peak_rss_mb: (f64, Option<bool>),
}

/// The bench failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("{0}")]
    Start(#[from] crate::daemon::StartError),
    #[error("{0}")]
    Robot(#[from] crate::robot::RobotFilesError),
    #[error("{0}")]
    Model(#[from] ModelError),
    #[error("{0}")]
    Engine(#[from] crate::engine::EngineError),
    #[error("{0}")]
    Other(String),
}

fn partner_motion(config: &DaemonConfig) -> Result<Motion, BenchError> {
    let file = config.partner.file.as_ref().ok_or_else(|| {
        BenchError::Other("the bench needs a replay config (partner.file)".into())
    })?;
    let read = MotionReadOptions::with_joint_map(
        partner::joint_map(config).map_err(crate::daemon::StartError::from)?,
    );
    read_motion_file(&config.resolve(file), &read).map_err(|e| BenchError::Other(e.to_string()))
}

/// A control loop on the mock robot with a plan of `frames` (model frame) starting now.
fn control_on_mock(
    config: &DaemonConfig,
    files: &RobotFiles,
    clock: Arc<dyn Clock>,
    frames: Vec<symoflow_motion::Frame>,
    rate_hz: f64,
    partner: crate::control::PartnerSlot,
) -> Result<(ControlCore, PlanSlot), BenchError> {
    let mut cfg = config.clone();
    cfg.driver = config::DriverSection::Mock {
        stop_action: config::StopActionKey::Hold,
    };
    let retargeter = files.retargeter(cfg.robot.mode)?;
    let group = hardware::open_group(&cfg, files, &retargeter, clock.clone(), &mut Vec::new())
        .map_err(crate::daemon::StartError::from)?;
    let plans = PlanSlot::new();
    plans.publish(Plan::whole(1, clock.now(), frames));
    let limits = crate::safety::limits::resolve(
        retargeter.model(),
        group.joint_names(),
        &files.safety,
        &cfg.safety,
    )
    .map_err(crate::daemon::StartError::from)?;
    let mut control = ControlCore::new(
        group,
        retargeter,
        crate::control::ControlSetup {
            plans: plans.clone(),
            limits: Arc::new(limits),
            latch: crate::safety::SafetyLatch::new(),
            partner,
            rate_hz,
            crossfade: Duration::from_secs_f64(cfg.control.crossfade_ms / 1e3),
            soft_start: Duration::ZERO,
        },
    )
    .map_err(crate::daemon::StartError::from)?;
    control.start().map_err(crate::daemon::StartError::from)?;
    Ok((control, plans))
}

fn command_latency(
    opts: &PipelineBenchOptions,
    files: &RobotFiles,
    motion: &Motion,
    plan: Vec<symoflow_motion::Frame>,
) -> Result<(Samples, Samples, BTreeMap<String, f64>), BenchError> {
    let clock = ManualClock::new();
    let mut source = ReplaySource::from_motion(
        "bench",
        motion.clone(),
        ReplayOptions {
            looped: true,
            ..ReplayOptions::default()
        },
        Arc::new(clock.clone()),
    )
    .map_err(crate::daemon::StartError::from)?;
    let mut ingest = partner::ingest_for(&opts.config)?;
    let slot: crate::control::PartnerSlot = Arc::new(Mutex::new(None));
    let plan_s = plan.len() as f64 / 30.0;
    let (mut control, plans) = control_on_mock(
        &opts.config,
        files,
        Arc::new(clock.clone()),
        plan.clone(),
        opts.config.control.rate_hz,
        slot.clone(),
    )?;
    let (mut plan_id, mut plan_start) = (1, clock.now());
    let mut latency = Samples::default();
    let mut supervisor = Samples::default();
    let mut timed = 0;
    let started = clock.now();
    while timed < opts.latency_frames {
        // The replay paces itself on the manual clock: each call advances it one frame.
        let Some(raw) = source
            .next_frame(Duration::from_secs(1))
            .map_err(crate::daemon::StartError::from)?
        else {
            continue;
        };
        // The plan starts again before it runs out, as the engine's hops keep it going.
        if clock.now().saturating_sub(plan_start).as_secs_f64() > plan_s - 0.5 {
            plan_id += 1;
            plan_start = clock.now();
            plans.publish(Plan::whole(plan_id, plan_start, plan.clone()));
        }
        let t0 = Instant::now();
        let accepted = ingest.push(raw).is_ok();
        let frames = ingest.drain();
        // As the input thread does: the newest frame is the partner the supervisor watches.
        if let Some(f) = frames.last()
            && let Ok(mut s) = slot.lock()
        {
            *s = Some(crate::control::PartnerFrame {
                receive_time: clock.now(),
                positions: f.frame.positions,
            });
        }
        let tick = control.tick(clock.now());
        let took = t0.elapsed();
        tick.map_err(|e| BenchError::Other(format!("mock driver: {e}")))?;
        std::hint::black_box(frames);
        if accepted {
            latency.push(took.as_secs_f64() * 1e3);
            supervisor.push(
                control
                    .supervisor()
                    .map_or(f64::NAN, |s| s.stats().last_cost_us),
            );
            timed += 1;
        }
    }
    // The replay paced the manual clock: its time is the scenario's.
    let minutes = (clock.now().saturating_sub(started).as_secs_f64() / 60.0).max(1e-9);
    let per_min = |episodes: u64| episodes as f64 / minutes;
    let interventions = control
        .snapshot()
        .safety
        .interventions
        .iter()
        .map(|(k, c)| (k.clone(), per_min(c.episodes)))
        .collect();
    Ok((latency, supervisor, interventions))
}

/// The partner's own motion placed in the robot's frame as the ingest places it: the plan the
/// control loop follows in the bench (the model is not what is timed there).
fn placed_frames(
    opts: &PipelineBenchOptions,
    motion: &Motion,
) -> Result<Vec<symoflow_motion::Frame>, BenchError> {
    let mut ingest = partner::ingest_for(&opts.config)?;
    let mut frames = Vec::new();
    for (i, f) in motion.frames().iter().enumerate() {
        let raw = crate::input::RawPartnerFrame {
            seq: i as u64,
            source_time: Duration::from_secs_f64(i as f64 / f64::from(motion.fps())),
            receive_time: Duration::ZERO,
            joints: crate::input::RawJoints::Smpl22 {
                positions: f.positions,
                rotations: None,
            },
        };
        let _ = ingest.push(raw);
        frames.extend(ingest.drain().into_iter().map(|f| f.frame));
    }
    if frames.is_empty() {
        return Err(BenchError::Other("the partner file gave no frames".into()));
    }
    Ok(frames)
}

fn tick_jitter(
    opts: &PipelineBenchOptions,
    files: &RobotFiles,
    plan: Vec<symoflow_motion::Frame>,
) -> Result<ControlStats, BenchError> {
    let clock: Arc<dyn Clock> = Arc::new(SystemClock);
    let (mut control, _plans) = control_on_mock(
        &opts.config,
        files,
        clock.clone(),
        plan,
        opts.jitter_rate_hz,
        Arc::new(Mutex::new(None)),
    )?;
    let stop = Arc::new(AtomicBool::new(false));
    let stats = Mutex::new(ControlStats::default());
    std::thread::scope(|s| {
        let stop2 = stop.clone();
        s.spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(opts.jitter_s));
            stop2.store(true, Ordering::Relaxed);
        });
        control.run(clock.as_ref(), &stop, &stats)
    })
    .map_err(|e| BenchError::Other(format!("mock driver: {e}")))?;
    Ok(stats.into_inner().unwrap_or_else(|p| p.into_inner()))
}

/// Hop times (whole, infill, decode, re-encode, the infill's encode) of `model` over the
/// partner motion.
fn hops(
    model: &SymoflowModel,
    opts: &PipelineBenchOptions,
    motion: &Motion,
) -> Result<[Samples; 5], BenchError> {
    let m = &opts.config.model;
    let settings = GeneratorSettings::from_config(&opts.config);
    let encoder = text_encoder_by_name(&model.text_encoder, &model.device)?;
    let mut g = ModelGenerator::new(model, encoder, &m.prompt, &settings)?;
    let mut out: [Samples; 5] = Default::default();
    // Untimed hops first, until a hop's work stops growing: the window full and the partner's
    // encoded stretch at its length (the encoder's reach before the window). From then on a
    // hop costs what it costs after an hour.
    let d = VqVaeConfig::TIME_DOWNSAMPLE;
    let steady_frames =
        m.window_frames + model.config.vq.encoder_reach_frames().div_ceil(d) * d + m.hop_frames;
    let warm_up = steady_frames.div_ceil(m.hop_frames) + 1;
    let mut done = 0;
    let frames = motion.frames();
    let mut i = 0;
    while done < opts.hops + warm_up {
        g.push_partner(frames[i % frames.len()]);
        i += 1;
        if g.ready() {
            let t0 = Instant::now();
            let h = g.hop()?;
            let took = t0.elapsed().as_secs_f64() * 1e3;
            if done >= warm_up {
                out[0].push(took);
                out[1].push(h.infill_ms);
                out[2].push(h.decode_ms);
                out[3].push(h.reencode_ms);
                out[4].push(h.encode_ms);
            }
            done += 1;
        }
    }
    Ok(out)
}

/// The `paper` config with random weights, the normalisation of `like` and a hashed text
/// embedding of the transformer's width.
fn paper_model(like: &SymoflowModel) -> Result<SymoflowModel, BenchError> {
    let config = ModelConfig::preset("paper")?;
    let device = like.device.clone();
    let vq = config.vq.init(&device)?;
    let net =
        config
            .transformer
            .init(config.vq.codebook_size, config.vq.latent_joints(), &device)?;
    let text_encoder = format!("hash-{}", config.transformer.text_dim);
    Ok(SymoflowModel::from_parts(
        config,
        vq,
        net,
        like.stats.clone(),
        text_encoder,
        &device,
        like.inference(),
    )?)
}

/// `debug` or `release`: which build measured.
pub fn build_profile() -> &'static str {
    if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    }
}

/// Runs every measurement.
pub fn bench_pipeline(opts: &PipelineBenchOptions) -> Result<PipelineBench, BenchError> {
    let cfg = &opts.config;
    let files = RobotFiles::load(&cfg.robots_dir(), &cfg.robot.name)?;
    let motion = partner_motion(cfg)?;
    let plan = placed_frames(opts, &motion)?;
    let (latency, supervisor, interventions) =
        command_latency(opts, &files, &motion, plan.clone())?;
    let jitter = tick_jitter(opts, &files, plan)?;

    let threads = crate::daemon::model_threads(cfg);
    let pool = crate::daemon::model_pool(cfg).map_err(BenchError::Other)?;
    let (shipped, peak, paper) = pool.install(|| -> Result<_, BenchError> {
        let device = symoflow_model::backend::device_by_name(&cfg.model.backend)?;
        let model = SymoflowModel::load(&cfg.model_dir(), &device)?;
        let shipped = hops(&model, opts, &motion)?;
        let peak = memory_mb().peak_rss;
        let paper = if opts.paper {
            let p = paper_model(&model)?;
            Some(hops(&p, opts, &motion)?)
        } else {
            None
        };
        Ok((shipped, peak, paper))
    })?;
    let (lat, jit) = (latency.summary(), jitter.tick_jitter_ms.summary());
    let hop_shipped = HopFigures::of(&shipped);
    let hop_paper = paper.as_ref().map(HopFigures::of);
    let meets = |v: Option<f64>, goal: f64| v.map(|v| v <= goal);
    Ok(PipelineBench {
        robot: cfg.robot.name.clone(),
        build: build_profile(),
        model_threads: threads,
        latency_frames: opts.latency_frames,
        command_latency_ms: lat,
        supervisor_us: supervisor.summary(),
        interventions_per_min: interventions,
        jitter_rate_hz: opts.jitter_rate_hz,
        jitter_s: opts.jitter_s,
        tick_jitter_ms: jit,
        missed_ticks: jitter.missed_ticks,
        ticks: jitter.ticks,
        hop_shipped,
        hop_paper,
        window_frames: cfg.model.window_frames,
        hop_frames: cfg.model.hop_frames,
        steps_per_hop: cfg.model.steps_per_hop,
        peak_rss_mb: peak,
        peak_rss_with_paper_mb: paper.as_ref().and_then(|_| memory_mb().peak_rss),
        goals: Goals {
            command_latency_p99_ms: (GOAL_LATENCY_P99_MS, meets(lat.p99, GOAL_LATENCY_P99_MS)),
            tick_jitter_p99_ms: (GOAL_JITTER_P99_MS, meets(jit.p99, GOAL_JITTER_P99_MS)),
            hop_paper_p50_ms: (
                GOAL_HOP_PAPER_MS,
                meets(hop_paper.and_then(|h| h.whole_ms.p50), GOAL_HOP_PAPER_MS),
            ),
            hop_shipped_p50_ms: (
                GOAL_HOP_SHIPPED_MS,
                meets(hop_shipped.whole_ms.p50, GOAL_HOP_SHIPPED_MS),
            ),
            peak_rss_mb: (GOAL_RSS_MB, meets(peak, GOAL_RSS_MB)),
        },
    })
}
