//! `symoflow run --record FILE.mcap`: what the daemon saw and did, as an MCAP file that
//! Foxglove opens (each channel with its schema).
//!
//! | topic | encoding, schema | what |
//! |---|---|---|
//! | `/symoflow/<robot>/partner` | JSON, jsonschema `symoflow.PartnerFrame` | every ingested partner frame (model frame, Y up, robot-centred, m) |
//! | `/symoflow/<robot>/plan` | JSON, `symoflow.Plan` | every plan the engine published (id, start, period, committed frames, the reaction's frames); `replay` says which the control loop took when |
//! | `/<robot>/joint_command` | CDR, ros2msg `sensor_msgs/msg/JointState` | every command sent to the driver group (after the supervisor) |
//! | `/<robot>/joint_states` | CDR, `sensor_msgs/msg/JointState` | the measured state of every tick |
//! | `/symoflow/<robot>/events` | JSON, `symoflow.Event` | the control state and the e-stop latch whenever they change |
//! | `/symoflow/<robot>/status` | JSON (no schema) | the daemon's status, once a second |
//! | `/symoflow/<robot>/replay` | JSON, `symoflow.ReplayInput` | what `symoflow replay` needs to re-run the engine and the control loop: every frame the engine took, each hop, prompt, plan taken, partner frame taken, latch change, limits and gains applied ([`ReplayInput`]) |
//!
//! A metadata record `symoflow` holds the run's config (JSON), its base folder, the group's
//! joints, the model's thread count and the wall-clock time of daemon time zero.
//!
//! Log and publish times are the wall clock (ns since the Unix epoch) of the event. The writer
//! has its own thread behind a bounded queue: the control loop never waits for the disk (a
//! full queue drops the record and counts it). A chunk is closed every [`CHUNK_PERIOD`], so a
//! recording cut short (SIGKILL, power) still opens and yields everything up to its last
//! complete chunk; a normal stop writes the summary and index.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use glam::Vec3;
use serde::Serialize;
use symoflow_drivers::zenoh::{JointStateMessage, Stamp, encode_cdr};
use symoflow_motion::NUM_JOINTS;

use crate::plan::Plan;

/// How often the open chunk is closed and written (what a cut-short recording can lose).
pub const CHUNK_PERIOD: Duration = Duration::from_millis(500);
/// Records waiting for the writer (at 500 Hz control, 2-3 records a tick: over a second).
pub const QUEUE_RECORDS: usize = 4096;
/// The metadata record's name.
pub const METADATA_NAME: &str = "symoflow";

/// `sensor_msgs/msg/JointState` with its dependencies, as ROS 2's ros2msg schema text.
pub const JOINT_STATE_ROS2MSG: &str = "std_msgs/Header header\n\
string[] name\n\
float64[] position\n\
float64[] velocity\n\
float64[] effort\n\
================================================================================\n\
MSG: std_msgs/Header\n\
builtin_interfaces/Time stamp\n\
string frame_id\n\
================================================================================\n\
MSG: builtin_interfaces/Time\n\
int32 sec\n\
uint32 nanosec\n";

const PARTNER_SCHEMA: &str = r#"{"title":"symoflow.PartnerFrame","type":"object","properties":{
"t_s":{"type":"number","description":"daemon time of receipt, s"},
"positions":{"type":"array","description":"SMPL-22 joints, model frame (Y up), m","items":{"type":"array","items":{"type":"number"}}}}}"#;
const PLAN_SCHEMA: &str = r#"{"title":"symoflow.Plan","type":"object","properties":{
"id":{"type":"integer"},"start_s":{"type":"number"},"period_s":{"type":"number"},
"published_s":{"type":"number"},"committed_frames":{"type":"integer"},
"start_ns":{"type":"integer"},"period_ns":{"type":"integer"},
"frames":{"type":"array","description":"the reaction per frame: positions (SMPL-22, model frame, m) and rotations (quaternions x, y, z, w)","items":{"type":"object"}}}}"#;
const REPLAY_SCHEMA: &str = r#"{"title":"symoflow.ReplayInput","type":"object","properties":{
"seq":{"type":"integer","description":"0, 1, 2, ... over the whole recording: a gap is a lost input"},
"input":{"type":"object","description":"kind: start | engine_frame | prompt | hop | plan_taken | partner_taken | latch | limits | gains"}}}"#;
const EVENT_SCHEMA: &str = r#"{"title":"symoflow.Event","type":"object","properties":{
"t_s":{"type":"number"},"kind":{"type":"string"},"value":{}}}"#;

/// A recording failed to start (the file, the MCAP header).
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {message}")]
pub struct RecordError {
    pub path: PathBuf,
    pub message: String,
}

/// One input of the engine or the control loop, as `symoflow replay` feeds it back. Engine
/// inputs are in the engine thread's order; control inputs are stamped with the tick (daemon
/// time) they entered.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReplayInput {
    /// The measured state the control loop started from (before its first tick).
    Start { state: symoflow_drivers::JointState },
    /// A frame the engine took from ingest.
    EngineFrame {
        index: u64,
        receive_ns: u64,
        frame: Box<symoflow_motion::Frame>,
    },
    /// The engine's prompt changed.
    Prompt { text: String },
    /// The engine ran a hop (the plan it published, if any, is on the plan channel).
    Hop { plan_id: Option<u64> },
    /// The control loop took plan `id` at this tick.
    PlanTaken { id: u64 },
    /// The control loop took this partner frame at this tick.
    PartnerTaken {
        receive_ns: u64,
        positions: Box<[Vec3; NUM_JOINTS]>,
    },
    /// The e-stop latch as the tick found it (after the signal flag), when it changed.
    Latch {
        latched: bool,
        generation: u64,
        reasons: Vec<String>,
        present: Vec<String>,
    },
    /// New safety limits applied at this tick (the config's `[safety]`).
    Limits {
        safety: Box<crate::safety::SafetySpec>,
    },
    /// A gain override applied at this tick.
    Gains { kp: Option<f64>, kd: Option<f64> },
}

/// What the metadata record holds.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct RecordingMeta {
    pub version: String,
    pub robot: String,
    /// The group's joints, in command order.
    pub joints: Vec<String>,
    /// The run's config, and the folder its relative paths resolve from.
    pub config: crate::config::DaemonConfig,
    pub base_dir: PathBuf,
    /// Threads of the model's pool.
    pub model_threads: usize,
    /// Wall-clock ns since the Unix epoch of daemon time zero (log time minus this is daemon
    /// time).
    pub epoch_ns: u64,
}

enum Record {
    Replay {
        t: Duration,
        seq: u64,
        input: ReplayInput,
    },
    Partner {
        t: Duration,
        positions: [Vec3; NUM_JOINTS],
    },
    Plan {
        t: Duration,
        plan: Arc<Plan>,
    },
    Command {
        t: Duration,
        positions: Vec<f64>,
        velocities: Vec<f64>,
    },
    Measured {
        t: Duration,
        state: symoflow_drivers::JointState,
    },
    Event {
        t: Duration,
        kind: &'static str,
        value: serde_json::Value,
    },
    Status {
        t: Duration,
        json: Vec<u8>,
    },
}

/// The daemon's handle on a recording: cheap to clone, never blocks.
#[derive(Clone)]
pub struct Recorder {
    tx: SyncSender<Record>,
    dropped: Arc<AtomicU64>,
    replay_seq: Arc<AtomicU64>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("dropped", &self.dropped.load(Ordering::Relaxed))
            .finish()
    }
}

impl Recorder {
    fn send(&self, r: Record) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(r) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records that could not be queued (the writer fell behind or failed).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// An input `symoflow replay` feeds back (numbered, so a lost one is seen).
    pub fn replay(&self, t: Duration, input: ReplayInput) {
        let seq = self.replay_seq.fetch_add(1, Ordering::Relaxed);
        self.send(Record::Replay { t, seq, input });
    }

    pub fn partner(&self, t: Duration, positions: [Vec3; NUM_JOINTS]) {
        self.send(Record::Partner { t, positions });
    }

    pub fn plan(&self, t: Duration, plan: Arc<Plan>) {
        self.send(Record::Plan { t, plan });
    }

    pub fn command(&self, t: Duration, positions: &[f64], velocities: &[f64]) {
        self.send(Record::Command {
            t,
            positions: positions.to_vec(),
            velocities: velocities.to_vec(),
        });
    }

    pub fn measured(&self, t: Duration, state: &symoflow_drivers::JointState) {
        self.send(Record::Measured {
            t,
            state: state.clone(),
        });
    }

    pub fn event(&self, t: Duration, kind: &'static str, value: serde_json::Value) {
        self.send(Record::Event { t, kind, value });
    }

    pub fn status(&self, t: Duration, status: &impl Serialize) {
        if let Ok(json) = serde_json::to_vec(status) {
            self.send(Record::Status { t, json });
        }
    }
}

/// The writer thread; [`RecordingThread::finish`] (or drop) waits for it to write the summary.
#[derive(Debug)]
pub struct RecordingThread {
    thread: Option<std::thread::JoinHandle<Result<RecordingSummary, String>>>,
    path: PathBuf,
}

/// What a finished recording holds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordingSummary {
    pub path: PathBuf,
    pub messages: u64,
    pub bytes: u64,
    pub by_topic: BTreeMap<String, u64>,
}

impl RecordingThread {
    /// Waits for the writer to drain its queue and write the summary (all [`Recorder`]s must
    /// be dropped first, or this waits for them).
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        let path = self.path.clone();
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(Ok(s))) => Ok(s),
            Some(Ok(Err(message))) => Err(RecordError { path, message }),
            Some(Err(_)) => Err(RecordError {
                path,
                message: "the writer thread panicked".into(),
            }),
            None => Err(RecordError {
                path,
                message: "already finished".into(),
            }),
        }
    }
}

struct Channels {
    partner: u16,
    plan: u16,
    command: u16,
    measured: u16,
    event: u16,
    status: u16,
    replay: u16,
}

/// Opens `path` (created or truncated) and starts the writer; `meta` goes into the metadata
/// record (its `epoch_ns` is the wall-clock time of daemon time zero).
pub fn start(
    path: &Path,
    meta: &RecordingMeta,
) -> Result<(Recorder, RecordingThread), RecordError> {
    let robot = meta.robot.as_str();
    let joints = meta.joints.clone();
    let epoch_ns = meta.epoch_ns;
    let err = |message: String| RecordError {
        path: path.to_path_buf(),
        message,
    };
    let file = std::fs::File::create(path).map_err(|e| err(format!("cannot create: {e}")))?;
    let options = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("ros2")
        .library(concat!("symoflow ", env!("CARGO_PKG_VERSION")));
    let mut w = options
        .create(BufWriter::new(file))
        .map_err(|e| err(e.to_string()))?;
    let mcap_err = |e: mcap::McapError| err(e.to_string());
    let none = BTreeMap::new();
    let partner_s = w
        .add_schema(
            "symoflow.PartnerFrame",
            "jsonschema",
            PARTNER_SCHEMA.as_bytes(),
        )
        .map_err(mcap_err)?;
    let plan_s = w
        .add_schema("symoflow.Plan", "jsonschema", PLAN_SCHEMA.as_bytes())
        .map_err(mcap_err)?;
    let joint_s = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            JOINT_STATE_ROS2MSG.as_bytes(),
        )
        .map_err(mcap_err)?;
    let event_s = w
        .add_schema("symoflow.Event", "jsonschema", EVENT_SCHEMA.as_bytes())
        .map_err(mcap_err)?;
    let replay_s = w
        .add_schema(
            "symoflow.ReplayInput",
            "jsonschema",
            REPLAY_SCHEMA.as_bytes(),
        )
        .map_err(mcap_err)?;
    let channels = Channels {
        partner: w
            .add_channel(
                partner_s,
                &format!("/symoflow/{robot}/partner"),
                "json",
                &none,
            )
            .map_err(mcap_err)?,
        plan: w
            .add_channel(plan_s, &format!("/symoflow/{robot}/plan"), "json", &none)
            .map_err(mcap_err)?,
        command: w
            .add_channel(joint_s, &format!("/{robot}/joint_command"), "cdr", &none)
            .map_err(mcap_err)?,
        measured: w
            .add_channel(joint_s, &format!("/{robot}/joint_states"), "cdr", &none)
            .map_err(mcap_err)?,
        event: w
            .add_channel(event_s, &format!("/symoflow/{robot}/events"), "json", &none)
            .map_err(mcap_err)?,
        status: w
            .add_channel(0, &format!("/symoflow/{robot}/status"), "json", &none)
            .map_err(mcap_err)?,
        replay: w
            .add_channel(
                replay_s,
                &format!("/symoflow/{robot}/replay"),
                "json",
                &none,
            )
            .map_err(mcap_err)?,
    };
    let meta_json = serde_json::to_string(meta).map_err(|e| err(e.to_string()))?;
    w.write_metadata(&mcap::records::Metadata {
        name: METADATA_NAME.into(),
        metadata: BTreeMap::from([("meta".to_string(), meta_json)]),
    })
    .map_err(mcap_err)?;
    // The header and schemas reach the disk now: even a recording killed at once opens.
    w.flush().map_err(mcap_err)?;
    let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE_RECORDS);
    let dropped = Arc::new(AtomicU64::new(0));
    let owned = path.to_path_buf();
    let thread = std::thread::Builder::new()
        .name("symoflow-record".into())
        .spawn(move || write_loop(w, &rx, &channels, &joints, epoch_ns, owned))
        .map_err(|e| err(format!("cannot start the writer thread: {e}")))?;
    Ok((
        Recorder {
            tx,
            dropped,
            replay_seq: Arc::new(AtomicU64::new(0)),
        },
        RecordingThread {
            thread: Some(thread),
            path: path.to_path_buf(),
        },
    ))
}

fn write_loop(
    mut w: mcap::Writer<BufWriter<std::fs::File>>,
    rx: &Receiver<Record>,
    ch: &Channels,
    joints: &[String],
    epoch_ns: u64,
    path: PathBuf,
) -> Result<RecordingSummary, String> {
    let mut seq = 0u32;
    let mut summary = RecordingSummary {
        path,
        ..Default::default()
    };
    let topics = [
        (ch.partner, "partner"),
        (ch.plan, "plan"),
        (ch.command, "joint_command"),
        (ch.measured, "joint_states"),
        (ch.event, "events"),
        (ch.status, "status"),
        (ch.replay, "replay"),
    ];
    let mut last_flush = Instant::now();
    let mut failed: Option<String> = None;
    loop {
        let r = match rx.recv_timeout(CHUNK_PERIOD) {
            Ok(r) => Some(r),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        if let (Some(r), None) = (r, &failed) {
            let (channel, t, data) = encode(r, ch, joints, epoch_ns);
            seq = seq.wrapping_add(1);
            let ns = epoch_ns + t.as_nanos() as u64;
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: seq,
                log_time: ns,
                publish_time: ns,
            };
            match w.write_to_known_channel(&header, &data) {
                Ok(()) => {
                    summary.messages += 1;
                    summary.bytes += data.len() as u64;
                    let name = topics
                        .iter()
                        .find(|(c, _)| *c == channel)
                        .map_or("?", |x| x.1);
                    *summary.by_topic.entry(name.to_string()).or_insert(0) += 1;
                }
                Err(e) => {
                    tracing::error!(error = %e, "recording failed: the run goes on unrecorded");
                    failed = Some(e.to_string());
                }
            }
        }
        if failed.is_none() && last_flush.elapsed() >= CHUNK_PERIOD {
            if let Err(e) = w.flush() {
                tracing::error!(error = %e, "recording failed: the run goes on unrecorded");
                failed = Some(e.to_string());
            }
            last_flush = Instant::now();
        }
    }
    if let Some(e) = failed {
        return Err(e);
    }
    w.finish().map_err(|e| e.to_string())?;
    Ok(summary)
}

fn joint_state(
    names: &[String],
    t: Duration,
    epoch_ns: u64,
    p: &[f64],
    v: &[f64],
    e: &[f64],
) -> Vec<u8> {
    let stamp = Stamp::from_duration(Duration::from_nanos(epoch_ns) + t);
    let msg = JointStateMessage {
        stamp,
        frame_id: String::new(),
        names: names.to_vec(),
        positions_rad: p.to_vec(),
        velocities_rad_s: v.to_vec(),
        efforts_nm: e.to_vec(),
    };
    // A message the validator refuses (a NaN, a length mismatch) is still recorded, as JSON
    // in place of CDR would break the channel: record it empty-named instead of losing the tick.
    encode_cdr(&msg).unwrap_or_else(|_| {
        encode_cdr(&JointStateMessage::positions(stamp, Vec::new(), Vec::new())).unwrap_or_default()
    })
}

fn encode(r: Record, ch: &Channels, joints: &[String], epoch_ns: u64) -> (u16, Duration, Vec<u8>) {
    let json = |v: serde_json::Value| serde_json::to_vec(&v).unwrap_or_default();
    match r {
        Record::Partner { t, positions } => (
            ch.partner,
            t,
            json(serde_json::json!({
                "t_s": t.as_secs_f64(),
                "positions": positions,
            })),
        ),
        Record::Plan { t, plan } => (
            ch.plan,
            t,
            json(serde_json::json!({
                "id": plan.id,
                "start_ns": crate::control::duration_ns(plan.start),
                "period_ns": crate::control::duration_ns(plan.period),
                "start_s": plan.start.as_secs_f64(),
                "period_s": plan.period.as_secs_f64(),
                "published_s": plan.published.as_secs_f64(),
                "committed_frames": plan.committed_frames,
                "frames": plan.frames,
            })),
        ),
        Record::Command {
            t,
            positions,
            velocities,
        } => (
            ch.command,
            t,
            joint_state(joints, t, epoch_ns, &positions, &velocities, &[]),
        ),
        Record::Measured { t, state } => (
            ch.measured,
            t,
            joint_state(
                joints,
                t,
                epoch_ns,
                &state.positions_rad,
                &state.velocities_rad_s,
                &state.efforts_nm,
            ),
        ),
        Record::Event { t, kind, value } => (
            ch.event,
            t,
            json(serde_json::json!({"t_s": t.as_secs_f64(), "kind": kind, "value": value})),
        ),
        Record::Status { t, json } => (ch.status, t, json),
        Record::Replay { t, seq, input } => (
            ch.replay,
            t,
            json(serde_json::json!({"seq": seq, "input": input})),
        ),
    }
}
