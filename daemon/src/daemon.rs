//! The daemon's life cycle: [`Daemon::start`] from a config and an injected clock starts the
//! partner input, the reaction engine (its own thread and thread pool), the control loop
//! (its own thread) and the status publisher; [`DaemonHandle`] stops them, reloads the live
//! keys and reads the status.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::Serialize;
use symoflow_drivers::Clock;
use symoflow_model::pipeline::{SymoflowModel, text_encoder_by_name};

use crate::config::{DaemonConfig, DriverSection};
use crate::control::{
    ControlCore, ControlSetup, ControlState, ControlStats, PartnerFrame, PartnerSlot,
};
use crate::engine::{
    EngineCommand, EngineCore, EngineFrame, EngineStats, GeneratorSettings, ModelGenerator,
    run_engine,
};
use crate::hardware;
use crate::input::ingest::{Ingest, Pulled};
use crate::input::{self, PartnerSource};
use crate::partner;
use crate::paths;
use crate::plan::PlanSlot;
use crate::robot::RobotFiles;
use crate::safety::socket::ControlSocket;
use crate::safety::{ResetRefused, SafetyLatch, SafetyLimits, SafetySpec, limits};

/// Frames queued between ingest and the engine before new ones are dropped.
pub const ENGINE_QUEUE_FRAMES: usize = 1024;

/// The daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotFilesError),
    #[error("partner input: {0}")]
    Input(#[from] input::InputError),
    #[error("driver: {0}")]
    Hardware(#[from] hardware::HardwareError),
    #[error("control loop: {0}")]
    Control(#[from] crate::control::ControlError),
    #[error("thread: {0}")]
    Thread(#[from] std::io::Error),
    #[error("telemetry zenoh session: {0}")]
    Telemetry(String),
    #[error("e-stop socket: {0}")]
    Socket(String),
    #[error("{0}")]
    Record(String),
}

/// Why the daemon ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExitReason {
    /// Stopped on request (duration, signal, handle).
    Stopped,
    /// A driver fault put the robot in its safe state.
    DriverFault,
    /// The engine could not load or run the model.
    EngineFailed,
    /// The partner input failed.
    InputFailed,
}

impl ExitReason {
    /// The process exit code that says why.
    pub fn exit_code(self) -> u8 {
        match self {
            Self::Stopped => 0,
            Self::DriverFault => 3,
            Self::EngineFailed => 4,
            Self::InputFailed => 5,
        }
    }
}

/// The partner input's counters.
#[derive(Debug, Clone, Default, Serialize)]
pub struct InputStats {
    pub source: String,
    pub received: u64,
    pub ingested: u64,
    /// Frames dropped, by reason.
    pub drops: std::collections::BTreeMap<String, u64>,
    /// Frames the engine queue could not take.
    pub engine_queue_full: u64,
    /// Received frames per second over the last second.
    pub rate_hz: f64,
    pub finished: bool,
    pub last_error: Option<String>,
    /// A live motion-capture source's link (NatNet, MXTP): connected, rate, drops by reason,
    /// latency, reconnects.
    pub link: Option<crate::input::SourceLinkStatus>,
}

/// Everything the status topic, `symoflow status` and the run report show.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    pub robot: String,
    pub driver: String,
    pub state: ControlState,
    pub uptime_s: f64,
    pub input: InputStats,
    pub engine: EngineStats,
    pub control: ControlStats,
    pub reloads: u64,
    pub reload_errors: u64,
    /// Resident and peak resident set of the process, MB (None without procfs).
    pub rss_mb: Option<f64>,
    pub peak_rss_mb: Option<f64>,
    /// What zenoh's access control refused (only with `[access]`).
    pub access: Option<AccessStats>,
    pub exit: Option<ExitReason>,
}

/// Messages zenoh's access control refused, over every session of the daemon.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct AccessStats {
    /// Refused `put` / `delete` / query messages in all.
    pub refused: u64,
    /// Per remote peer (certificate common name, else zenoh id).
    pub refused_by_peer: std::collections::BTreeMap<String, u64>,
    /// The last failure to read the counters, if the last read failed.
    pub read_error: Option<String>,
}

#[derive(Debug, Default)]
struct Shared {
    input: Mutex<InputStats>,
    engine: Mutex<EngineStats>,
    control: Mutex<ControlStats>,
    reloads: Mutex<(u64, u64)>,
    access: Mutex<Option<AccessStats>>,
    exit: Mutex<Option<ExitReason>>,
}

impl Shared {
    fn set_exit(&self, r: ExitReason) {
        let mut e = self.exit.lock().unwrap_or_else(|p| p.into_inner());
        if e.is_none() {
            *e = Some(r);
        }
    }
}

/// The running daemon.
#[derive(Debug)]
pub struct DaemonHandle {
    config: Mutex<DaemonConfig>,
    clock: Arc<dyn Clock>,
    started: Duration,
    stop: Arc<AtomicBool>,
    shared: Arc<Shared>,
    safety: SafetyResolver,
    limits: crate::control::LimitsSlot,
    latch: Arc<SafetyLatch>,
    socket: Mutex<Option<ControlSocket>>,
    gains: crate::control::GainSlot,
    commands: Mutex<mpsc::Sender<EngineCommand>>,
    threads: Mutex<Vec<(String, JoinHandle<()>)>>,
    /// `--record`: the daemon's own handle (the status) and the writer, finished at shutdown.
    recorder: Mutex<Option<crate::record::Recorder>>,
    recording: Mutex<Option<crate::record::RecordingThread>>,
}

/// How [`Daemon::start_with`] runs beyond its config.
#[derive(Debug, Clone, Default)]
pub struct StartOptions {
    /// Record the run to this MCAP file ([`crate::record`]).
    pub record: Option<std::path::PathBuf>,
}

/// What a reload needs to resolve new safety limits: the model, the group's joints and the
/// robot file's values.
#[derive(Debug)]
struct SafetyResolver {
    model: symoflow_retarget::RobotModel,
    joints: Vec<String>,
    robot: SafetySpec,
}

impl SafetyResolver {
    fn resolve(
        &self,
        config: &SafetySpec,
    ) -> Result<Arc<SafetyLimits>, crate::config::ConfigError> {
        limits::resolve(&self.model, &self.joints, &self.robot, config).map(Arc::new)
    }
}

/// Starts daemons.
#[derive(Debug)]
pub struct Daemon;

impl Daemon {
    /// Starts everything the config names. Returns once the threads run (the model loads on
    /// its own thread; until its first plan the robot holds its measured pose).
    pub fn start(config: DaemonConfig, clock: Arc<dyn Clock>) -> Result<DaemonHandle, StartError> {
        Self::start_with(config, clock, &StartOptions::default())
    }

    /// [`Self::start`] with options (a recording).
    pub fn start_with(
        config: DaemonConfig,
        clock: Arc<dyn Clock>,
        options: &StartOptions,
    ) -> Result<DaemonHandle, StartError> {
        config.validate()?;
        let files = RobotFiles::load(&config.robots_dir(), &config.robot.name)?;
        let retargeter = files.retargeter(config.robot.mode)?;
        let mut sessions = Vec::new();
        // The telemetry session also carries the partner stream when `partner.zenoh` names
        // no endpoints of its own.
        let telemetry_session = if config.telemetry.zenoh.is_set() {
            let session = config
                .zenoh_session(&config.telemetry.zenoh)?
                .open()
                .map_err(|e| StartError::Telemetry(e.to_string()))?;
            sessions.push(session.clone());
            Some(session)
        } else {
            None
        };
        let group =
            hardware::open_group(&config, &files, &retargeter, clock.clone(), &mut sessions)?;
        let source = partner::open_source(
            &config,
            clock.clone(),
            &mut sessions,
            telemetry_session.as_ref(),
        )?;
        for e in config.open_endpoints() {
            tracing::warn!(
                endpoint = %e,
                "zenoh listens beyond loopback with no [access] section: anyone who reaches \
                 it may publish partner frames, prompts and e-stops"
            );
        }
        let ingest = partner::ingest_for(&config)?;

        let safety = SafetyResolver {
            model: retargeter.model().clone(),
            joints: group.joint_names().to_vec(),
            robot: files.safety.clone(),
        };
        let limits = safety.resolve(&config.safety)?;
        let latch = SafetyLatch::new();
        let socket = ControlSocket::start(
            &crate::safety::socket::runtime_dir(),
            &config.robot.name,
            latch.clone(),
        )
        .map_err(|e| StartError::Socket(e.to_string()))?;

        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Shared::default());
        let plans = PlanSlot::new();
        let partner_slot: PartnerSlot = Arc::new(Mutex::new(None));
        let limit_updates: crate::control::LimitsSlot = Arc::new(Mutex::new(None));
        let gains: crate::control::GainSlot = Arc::new(Mutex::new(None));
        let (frame_tx, frame_rx) = mpsc::sync_channel::<EngineFrame>(ENGINE_QUEUE_FRAMES);
        let (cmd_tx, cmd_rx) = mpsc::channel::<EngineCommand>();
        let mut threads = Vec::new();

        // Control loop.
        let mut control = ControlCore::new(
            group,
            retargeter,
            ControlSetup::from_config(
                &config.control,
                plans.clone(),
                limits,
                latch.clone(),
                partner_slot.clone(),
            ),
        )?
        .with_gain_updates(gains.clone())
        .with_limit_updates(limit_updates.clone());
        let (recorder, recording) = match &options.record {
            Some(path) => {
                let epoch = std::time::SystemTime::now()
                    .checked_sub(clock.now())
                    .unwrap_or(std::time::UNIX_EPOCH);
                let meta = crate::record::RecordingMeta {
                    version: env!("CARGO_PKG_VERSION").to_string(),
                    robot: config.robot.name.clone(),
                    joints: safety.joints.clone(),
                    config: config.clone(),
                    base_dir: config.base_dir.clone(),
                    model_threads: model_threads(&config),
                    epoch_ns: epoch
                        .duration_since(std::time::UNIX_EPOCH)
                        .map_or(0, crate::control::duration_ns),
                };
                let (r, t) = crate::record::start(path, &meta)
                    .map_err(|e| StartError::Record(e.to_string()))?;
                tracing::info!(path = %path.display(), "recording");
                (Some(r), Some(t))
            }
            None => (None, None),
        };
        if let Some(r) = &recorder {
            control = control.with_recorder(r.clone());
        }
        control.start()?;
        {
            let (clock, stop, shared) = (clock.clone(), stop.clone(), shared.clone());
            let realtime = config.control.realtime_priority;
            threads.push((
                "control".to_string(),
                std::thread::Builder::new()
                    .name("symoflow-control".into())
                    .spawn(move || {
                        if let Some(p) = realtime {
                            control.set_realtime(p);
                        }
                        if let Err(e) = control.run(clock.as_ref(), &stop, &shared.control) {
                            tracing::error!(error = %e, "control loop ended on a driver fault");
                            shared.set_exit(ExitReason::DriverFault);
                            stop.store(true, Ordering::Relaxed);
                        }
                    })?,
            ));
        }

        // Engine.
        {
            let (clock, stop, shared) = (clock.clone(), stop.clone(), shared.clone());
            let cfg = config.clone();
            let engine_recorder = recorder.clone();
            threads.push((
                "engine".to_string(),
                std::thread::Builder::new()
                    .name("symoflow-engine".into())
                    .spawn(move || {
                        let io = EngineIo {
                            frames: frame_rx,
                            commands: cmd_rx,
                            plans: &plans,
                            recorder: engine_recorder,
                        };
                        if let Err(e) = engine_thread(&cfg, clock, io, &shared, &stop) {
                            tracing::error!(error = %e, "engine failed");
                            if let Ok(mut s) = shared.engine.lock() {
                                s.last_error = Some(e.clone());
                            }
                            shared.set_exit(ExitReason::EngineFailed);
                            stop.store(true, Ordering::Relaxed);
                        }
                    })?,
            ));
        }

        // Partner input.
        {
            let (clock, stop, shared) = (clock.clone(), stop.clone(), shared.clone());
            let input_recorder = recorder.clone();
            threads.push((
                "input".to_string(),
                std::thread::Builder::new()
                    .name("symoflow-input".into())
                    .spawn(move || {
                        let sinks = InputSinks {
                            frames: &frame_tx,
                            partner: &partner_slot,
                            recorder: input_recorder.as_ref(),
                        };
                        input_thread(source, ingest, &sinks, clock, &shared, &stop);
                    })?,
            ));
        }

        // Status topic and prompt topic.
        if let Some(session) = telemetry_session {
            let (clock, stop, shared) = (clock.clone(), stop.clone(), shared.clone());
            let keys = TelemetryKeys {
                status: config.key_for(&config.telemetry.status_key),
                prompt: config.key_for(&config.model.prompt_key),
                estop: config.key_for(crate::safety::socket::ESTOP_KEY),
            };
            let telemetry_latch = latch.clone();
            let period = Duration::from_secs_f64(1.0 / config.telemetry.status_rate_hz);
            let (robot, driver) = (config.robot.name.clone(), config.driver.kind());
            let prompts = cmd_tx.clone();
            let t0 = clock.now();
            threads.push((
                "telemetry".to_string(),
                std::thread::Builder::new()
                    .name("symoflow-telemetry".into())
                    .spawn(move || {
                        let status = || {
                            build_status(&shared, &robot, driver, clock.now().saturating_sub(t0))
                        };
                        if let Err(e) = telemetry_thread(
                            session,
                            &keys,
                            telemetry_latch,
                            period,
                            status,
                            &prompts,
                            &stop,
                        ) {
                            tracing::error!(error = %e, "status topic failed");
                        }
                    })?,
            ));
        }

        // What the access control refuses, read back from every session.
        if config.access.is_some() && !sessions.is_empty() {
            let (stop, shared) = (stop.clone(), shared.clone());
            *shared.access.lock().unwrap_or_else(|p| p.into_inner()) = Some(AccessStats::default());
            threads.push((
                "access".to_string(),
                std::thread::Builder::new()
                    .name("symoflow-access".into())
                    .spawn(move || access_thread(&sessions, &shared, &stop))?,
            ));
        }

        tracing::info!(
            robot = %config.robot.name,
            driver = config.driver.kind(),
            rate_hz = config.control.rate_hz,
            "daemon started"
        );
        Ok(DaemonHandle {
            started: clock.now(),
            clock,
            config: Mutex::new(config),
            stop,
            shared,
            safety,
            limits: limit_updates,
            latch,
            socket: Mutex::new(Some(socket)),
            gains,
            commands: Mutex::new(cmd_tx),
            threads: Mutex::new(threads),
            recorder: Mutex::new(recorder),
            recording: Mutex::new(recording),
        })
    }
}

/// The engine thread's queues and outputs.
struct EngineIo<'a> {
    frames: mpsc::Receiver<EngineFrame>,
    commands: mpsc::Receiver<EngineCommand>,
    plans: &'a PlanSlot,
    recorder: Option<crate::record::Recorder>,
}

/// Threads of the model's pool: the config's, else the default.
pub fn model_threads(cfg: &DaemonConfig) -> usize {
    cfg.model
        .threads
        .unwrap_or_else(paths::default_model_threads)
}

/// The model the config names (its weights; [`text_encoder`] makes the encoder an engine
/// owns).
pub fn load_model(cfg: &DaemonConfig) -> Result<SymoflowModel, String> {
    let dir = cfg.model_dir();
    let device = symoflow_model::backend::device_by_name(&cfg.model.backend)
        .map_err(|e| format!("model.backend: {e}"))?;
    let t0 = std::time::Instant::now();
    let mut model = SymoflowModel::load_with(&dir, &device, cfg.model.inference.into())
        .map_err(|e| format!("model {}: {e}", dir.display()))?;
    model
        .set_position_fusion(cfg.model.position_fusion)
        .map_err(|e| format!("model.position_fusion: {e}"))?;
    tracing::info!(
        model = %dir.display(),
        inference = %model.inference(),
        position_fusion = model.position_fusion(),
        load_s = t0.elapsed().as_secs_f64(),
        "model loaded"
    );
    Ok(model)
}

/// A fresh text encoder for `model` (each engine owns one).
pub fn text_encoder(
    cfg: &DaemonConfig,
    model: &SymoflowModel,
) -> Result<Box<dyn symoflow_model::text::TextEncoder>, String> {
    let device = symoflow_model::backend::device_by_name(&cfg.model.backend)
        .map_err(|e| format!("model.backend: {e}"))?;
    text_encoder_by_name(&model.text_encoder, &device)
        .map_err(|e| format!("text encoder {}: {e}", model.text_encoder))
}

/// The model's thread pool at the config's size.
pub fn model_pool(cfg: &DaemonConfig) -> Result<rayon::ThreadPool, String> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(model_threads(cfg))
        .thread_name(|i| format!("symoflow-model-{i}"))
        .build()
        .map_err(|e| format!("model thread pool: {e}"))
}

fn engine_thread(
    cfg: &DaemonConfig,
    clock: Arc<dyn Clock>,
    io: EngineIo<'_>,
    shared: &Shared,
    stop: &AtomicBool,
) -> Result<(), String> {
    let pool = model_pool(cfg)?;
    pool.install(move || {
        let model = load_model(cfg)?;
        let encoder = text_encoder(cfg, &model)?;
        let settings = GeneratorSettings::from_config(cfg);
        let generator = ModelGenerator::new(&model, encoder, &cfg.model.prompt, &settings)
            .map_err(|e| e.to_string())?;
        let mut core = EngineCore::new(generator, clock, cfg.model.deadline_factor);
        if let Some(r) = io.recorder {
            core = core.with_recorder(r);
        }
        core.stats.prompt = cfg.model.prompt.clone();
        core.stats.threads = model_threads(cfg);
        run_engine(
            &mut core,
            &io.frames,
            &io.commands,
            io.plans,
            &shared.engine,
            stop,
        );
        Ok(())
    })
}

/// Where the input thread puts each ingested frame.
struct InputSinks<'a> {
    /// The engine's queue.
    frames: &'a SyncSender<EngineFrame>,
    /// The newest frame, for the control loop's supervisor.
    partner: &'a PartnerSlot,
    /// `--record`.
    recorder: Option<&'a crate::record::Recorder>,
}

fn input_thread(
    mut source: Box<dyn PartnerSource>,
    mut ingest: Ingest,
    sinks: &InputSinks<'_>,
    clock: Arc<dyn Clock>,
    shared: &Shared,
    stop: &AtomicBool,
) {
    let mut stats = InputStats {
        source: source.name().to_string(),
        ..Default::default()
    };
    while !stop.load(Ordering::Relaxed) {
        match ingest.pull(source.as_mut(), Duration::from_millis(20)) {
            Ok(Pulled::Dropped(reason)) => tracing::debug!(%reason, "partner frame dropped"),
            Ok(Pulled::Nothing) => {
                if source.finished() && !stats.finished {
                    stats.finished = true;
                    tracing::info!("partner replay finished: the robot holds its last plan");
                }
            }
            Ok(Pulled::Frames(_)) => {}
            Err(e) => {
                tracing::error!(error = %e, "partner input failed");
                stats.last_error = Some(e.to_string());
                shared.set_exit(ExitReason::InputFailed);
                stop.store(true, Ordering::Relaxed);
            }
        }
        for f in ingest.drain() {
            stats.ingested += 1;
            if let Some(r) = sinks.recorder {
                r.partner(f.receive_time, f.frame.positions);
            }
            if let Ok(mut slot) = sinks.partner.lock() {
                *slot = Some(PartnerFrame {
                    receive_time: f.receive_time,
                    positions: f.frame.positions,
                });
            }
            let ef = EngineFrame {
                index: f.index,
                receive_time: f.receive_time,
                frame: f.frame,
            };
            if let Err(TrySendError::Full(_)) = sinks.frames.try_send(ef) {
                stats.engine_queue_full += 1;
            }
        }
        let counters = ingest.ingest_counters();
        stats.received = counters.received;
        stats.drops = counters.drops.by_reason();
        stats.rate_hz = ingest.input_stats(clock.now()).rate_hz;
        stats.link = source.link_status();
        if let Ok(mut s) = shared.input.try_lock() {
            *s = stats.clone();
        }
    }
    if let Ok(mut s) = shared.input.lock() {
        *s = stats;
    }
}

fn build_status(shared: &Shared, robot: &str, driver: &str, uptime: Duration) -> Status {
    let control = shared.control.lock().map(|c| c.clone()).unwrap_or_default();
    let (reloads, reload_errors) = *shared.reloads.lock().unwrap_or_else(|p| p.into_inner());
    let memory = crate::stats::memory_mb();
    Status {
        robot: robot.to_string(),
        driver: driver.to_string(),
        state: control.state,
        uptime_s: uptime.as_secs_f64(),
        input: shared.input.lock().map(|c| c.clone()).unwrap_or_default(),
        engine: shared.engine.lock().map(|c| c.clone()).unwrap_or_default(),
        control,
        reloads,
        reload_errors,
        rss_mb: memory.rss,
        peak_rss_mb: memory.peak_rss,
        access: shared
            .access
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone(),
        exit: *shared.exit.lock().unwrap_or_else(|p| p.into_inner()),
    }
}

/// Reads the access control's refusal counters of every session once a second; a peer whose
/// count grew is logged (once per 10 s per peer at most).
fn access_thread(
    sessions: &[symoflow_drivers::zenoh::Session],
    shared: &Shared,
    stop: &AtomicBool,
) {
    use std::collections::BTreeMap;
    let period = Duration::from_secs(1);
    let mut logged: BTreeMap<String, (std::time::Instant, u64)> = BTreeMap::new();
    // Sessions of one daemon can be the same zenoh session only if cloned: read each once.
    let mut seen = std::collections::BTreeSet::new();
    let unique: Vec<_> = sessions
        .iter()
        .filter(|s| seen.insert(s.zid().to_string()))
        .collect();
    while !stop.load(Ordering::Relaxed) {
        let mut stats = AccessStats::default();
        for session in &unique {
            match symoflow_drivers::zenoh::access_refusals(session, Duration::from_millis(500)) {
                Ok(r) => {
                    stats.refused += r.total;
                    for (peer, n) in r.by_peer {
                        *stats.refused_by_peer.entry(peer).or_insert(0) += n;
                    }
                }
                Err(e) => stats.read_error = Some(e.to_string()),
            }
        }
        let now = std::time::Instant::now();
        for (peer, &n) in &stats.refused_by_peer {
            let entry = logged.entry(peer.clone()).or_insert((now, 0));
            let first = entry.1 == 0;
            if n > entry.1 && (first || now.duration_since(entry.0) >= Duration::from_secs(10)) {
                tracing::warn!(
                    peer = %peer,
                    refused = n,
                    "zenoh access control refused messages from a peer [access] does not allow"
                );
                *entry = (now, n);
            }
        }
        *shared.access.lock().unwrap_or_else(|p| p.into_inner()) = Some(stats);
        let until = std::time::Instant::now() + period;
        while !stop.load(Ordering::Relaxed) && std::time::Instant::now() < until {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Publishes the status on zenoh and forwards prompts from the prompt topic.
/// The keys the telemetry thread publishes and subscribes.
struct TelemetryKeys {
    status: String,
    prompt: String,
    estop: String,
}

fn telemetry_thread(
    session: symoflow_drivers::zenoh::Session,
    keys: &TelemetryKeys,
    latch: Arc<SafetyLatch>,
    period: Duration,
    status: impl Fn() -> Status,
    prompts: &mpsc::Sender<EngineCommand>,
    stop: &AtomicBool,
) -> Result<(), symoflow_drivers::zenoh::ZenohError> {
    use symoflow_drivers::zenoh::{ZenohCallbackSubscriber, ZenohPublisher, ZenohSubscriber};
    let publisher = ZenohPublisher::declare(&session, &keys.status)?;
    let prompt_sub = ZenohSubscriber::declare(&session, &keys.prompt, 8)?;
    // The e-stop latches on zenoh's receive thread the moment it arrives: the control loop's
    // next tick stops the robot (polled here, it waited for the status period).
    let _estop_sub = ZenohCallbackSubscriber::declare(&session, &keys.estop, move |p| {
        crate::safety::socket::apply_estop_message(&latch, &p.payload);
    })?;
    let mut next = std::time::Instant::now();
    loop {
        let s = status();
        if let Ok(text) = serde_json::to_vec(&s)
            && let Err(e) = publisher.put(&text)
        {
            tracing::warn!(error = %e, "status publish failed");
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        next += period;
        let wait = next.saturating_duration_since(std::time::Instant::now());
        if let Some(p) = prompt_sub.recv_timeout(wait.max(Duration::from_millis(1)))? {
            match String::from_utf8(p.payload) {
                Ok(text) if !text.trim().is_empty() => {
                    let _ = prompts.send(EngineCommand::Prompt(text.trim().to_string()));
                }
                _ => tracing::warn!(key = %keys.prompt, "prompt is not UTF-8 text: ignored"),
            }
            let now = std::time::Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
        }
    }
    Ok(())
}

/// What a reload did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReloadOutcome {
    /// Live keys applied.
    pub applied: Vec<&'static str>,
    /// Keys that changed but need a restart (not applied).
    pub need_restart: Vec<&'static str>,
}

impl DaemonHandle {
    /// Asks every thread to stop (the control loop performs the driver's stop action).
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Whether the daemon is stopping (on request or on a fault).
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// The running config.
    pub fn config(&self) -> DaemonConfig {
        self.config
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// The status now.
    pub fn status(&self) -> Status {
        let cfg = self.config();
        build_status(
            &self.shared,
            &cfg.robot.name,
            cfg.driver.kind(),
            self.clock.now().saturating_sub(self.started),
        )
    }

    /// Counts a reload that never reached [`Self::reload`]: the file did not read or parse (the
    /// running config stays). `symoflow run` calls it, so the status's `reload_errors` counts
    /// every refused reload, not only those that failed validation.
    pub fn reload_unreadable(&self, error: &dyn std::fmt::Display) {
        self.shared
            .reloads
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .1 += 1;
        tracing::error!(error = %error, "reload refused: the running config stays");
    }

    /// Applies a new config's live keys (prompt, safety limits, the CAN motors' `driver.kp` /
    /// `driver.kd`, which the control loop applies before its next command); reports the keys
    /// that need a restart. A config that fails validation changes nothing.
    pub fn reload(&self, new: DaemonConfig) -> Result<ReloadOutcome, crate::config::ConfigError> {
        let mut counts = self
            .shared
            .reloads
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        if let Err(e) = new.validate() {
            counts.1 += 1;
            tracing::error!(error = %e, "reload refused: the running config stays");
            return Err(e);
        }
        counts.0 += 1;
        let mut cfg = self.config.lock().unwrap_or_else(|p| p.into_inner());
        let need_restart = cfg.restart_keys(&new);
        let mut applied = Vec::new();
        if new.model.prompt != cfg.model.prompt {
            self.send_prompt(&new.model.prompt);
            cfg.model.prompt = new.model.prompt.clone();
            applied.push("model.prompt");
        }
        if new.safety != cfg.safety {
            match self.safety.resolve(&new.safety) {
                Ok(l) => {
                    *self.limits.lock().unwrap_or_else(|p| p.into_inner()) =
                        Some((l, new.safety.clone()));
                    cfg.safety = new.safety.clone();
                    applied.push("safety");
                }
                Err(e) => {
                    counts.0 -= 1;
                    counts.1 += 1;
                    tracing::error!(error = %e, "reload refused: the running config stays");
                    return Err(e);
                }
            }
        }
        if let (
            DriverSection::Can { kp, kd, .. },
            DriverSection::Can {
                kp: new_kp,
                kd: new_kd,
                ..
            },
        ) = (&mut cfg.driver, &new.driver)
            && (kp != new_kp || kd != new_kd)
        {
            *self.gains.lock().unwrap_or_else(|p| p.into_inner()) = Some((*new_kp, *new_kd));
            (*kp, *kd) = (*new_kp, *new_kd);
            applied.push("driver.kp / driver.kd");
        }
        for k in &need_restart {
            tracing::warn!(key = k, "changed in the file, needs a restart: not applied");
        }
        if !applied.is_empty() {
            tracing::info!(?applied, "config reloaded");
        }
        Ok(ReloadOutcome {
            applied,
            need_restart,
        })
    }

    /// Sends a new prompt to the engine (as the prompt topic does).
    pub fn set_prompt(&self, prompt: &str) {
        self.send_prompt(prompt);
        self.config
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .model
            .prompt = prompt.to_string();
    }

    fn send_prompt(&self, prompt: &str) {
        if let Ok(tx) = self.commands.lock() {
            // A stopped engine has dropped its receiver: nothing left to tell.
            let _ = tx.send(EngineCommand::Prompt(prompt.to_string()));
        }
    }

    /// Latches the e-stop (as `symoflow estop` does).
    pub fn estop(&self, reason: &str) {
        self.latch.trip(reason);
    }

    /// Releases the e-stop unless a cause is still present (as `symoflow reset` does).
    pub fn reset(&self) -> Result<(), ResetRefused> {
        self.latch.reset()
    }

    /// The e-stop latch (a signal handler sets its flag).
    pub fn latch(&self) -> Arc<SafetyLatch> {
        self.latch.clone()
    }

    /// Where the local e-stop / reset socket listens.
    pub fn socket_path(&self) -> Option<std::path::PathBuf> {
        self.socket
            .lock()
            .ok()
            .and_then(|s| s.as_ref().map(|s| s.path().to_path_buf()))
    }

    /// Stops and joins every thread; the final status.
    pub fn shutdown(self) -> Status {
        self.request_stop();
        let threads = std::mem::take(&mut *self.threads.lock().unwrap_or_else(|p| p.into_inner()));
        for (name, t) in threads {
            if t.join().is_err() {
                tracing::error!(thread = name, "thread panicked");
            }
        }
        self.shared.set_exit(ExitReason::Stopped);
        if let Ok(mut s) = self.socket.lock() {
            s.take();
        }
        let status = self.status();
        // Every thread's recorder is gone with its thread; the last status, then the summary.
        if let Some(r) = self
            .recorder
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
        {
            r.status(self.clock.now(), &status);
            if r.dropped() > 0 {
                tracing::warn!(
                    dropped = r.dropped(),
                    "the recording lost records (the disk was slow)"
                );
            }
        }
        if let Some(t) = self
            .recording
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
        {
            match t.finish() {
                Ok(s) => {
                    tracing::info!(path = %s.path.display(), messages = s.messages, "recording finished")
                }
                Err(e) => tracing::error!(error = %e, "recording failed"),
            }
        }
        status
    }

    /// Records the status (`symoflow run --record` calls it once a second).
    pub fn record_status(&self) {
        if let Some(r) = self
            .recorder
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .as_ref()
        {
            r.status(self.clock.now(), &self.status());
        }
    }
}

/// Where the report goes.
pub fn write_report(path: &Path, status: &Status) -> std::io::Result<()> {
    if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d)?;
    }
    let text = serde_json::to_string_pretty(status).map_err(std::io::Error::other)?;
    std::fs::write(path, text)
}
