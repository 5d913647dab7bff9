//! Ingest: raw partner frames -> validated, placed, resampled SMPL-22 frames on the
//! calibrated skeleton, at the model's 30 fps.
//!
//! Per pushed frame, in order (the first failure drops the frame and counts its reason):
//! 1. **map** named joints onto SMPL-22: the config's `joint_map` entry for a joint, else the
//!    joint's own SMPL name (exact, else a unique case-insensitive match) -> [`DropReason::Unmapped`];
//! 2. **finite** positions (and rotations, when given) -> [`DropReason::NonFinite`];
//! 3. **time** strictly after the last accepted frame's source time -> [`DropReason::TimeNotIncreasing`];
//! 4. **place**: source axes -> Y up ([`symoflow_motion::frames::zup_to_yup`] for a Z-up
//!    source), -> robot frame (yaw about z, then the partner's origin), -> model frame
//!    ([`symoflow_motion::frames::robot_to_model`]);
//! 5. **jump**: no joint farther than `max_jump_m` from the last accepted frame ->
//!    [`DropReason::Jump`]. A person who really moved (a tracker that lost and re-found them,
//!    a looped replay's wrap) is accepted again after [`JUMP_RESET_FRAMES`] consecutive frames
//!    that agree with each other; the output holds the old pose until the new one's time;
//! 6. **bones**: every bone within `bone_tolerance` (relative, at least
//!    [`BONE_TOLERANCE_FLOOR_M`]) of its calibrated length -> [`DropReason::BoneLength`]. The
//!    first `calibration_frames` frames that pass 1-5 set the lengths (per-bone median, so one
//!    bad frame cannot skew them), are then checked themselves, and start the stream.
//!    `calibration_frames` consecutive frames that all fail and agree on another skeleton (a
//!    new partner) recalibrate.
//!
//! **Resampling** is linear in position on the source timeline. Output frame `k` has stream
//! time `t0 + k / 30` (`t0`: the first accepted frame) and is emitted only once a source frame
//! at or after that time has arrived: causal, never extrapolated, every index in order. Each
//! output frame's rotations are fitted ([`fit_rotations`]) with the calibrated bone lengths
//! and its positions rebuilt from them ([`forward_kinematics`]), so every frame has the
//! calibrated skeleton.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};
use symoflow_motion::Frame;
use symoflow_motion::bvh::UpAxis;
use symoflow_motion::frames::{model_to_robot, robot_to_model, zup_to_yup};
use symoflow_motion::motion::{fit_rotations, forward_kinematics};
use symoflow_motion::skeleton::{self, JOINTS, Joint, NUM_JOINTS, PARENTS};

use super::{InputError, PartnerSource, RawJoints, RawPartnerFrame};

/// The model's frame rate: every ingested stream comes out at it.
pub const MODEL_FPS: f64 = symoflow_model::pipeline::MODEL_FPS as f64;
/// Default longest plausible move of any joint between two consecutive frames, m.
pub const DEFAULT_MAX_JUMP_M: f32 = 0.5;
/// Default allowed relative deviation of a bone length from its calibrated length.
pub const DEFAULT_BONE_TOLERANCE: f32 = 0.25;
/// Default number of valid frames whose median bone lengths calibrate the skeleton.
pub const DEFAULT_CALIBRATION_FRAMES: usize = 5;
/// The bone check never allows less than this, m: `bone_tolerance` of a 6 cm bone (spine3)
/// would be below a marker tracker's noise.
pub const BONE_TOLERANCE_FLOOR_M: f32 = 0.02;
/// Consecutive jumped frames, each within `max_jump_m` of the one before, after which the
/// new place is accepted.
pub const JUMP_RESET_FRAMES: usize = 3;
/// Output frames kept for [`Ingest::drain`]; when nobody drains, the oldest are dropped and
/// counted ([`DropCounters::overflow`]).
pub const MAX_PENDING_FRAMES: usize = 300;
/// The window of receive times that [`Ingest::input_stats`] measures.
pub const INPUT_RATE_WINDOW: Duration = Duration::from_secs(1);
/// Receive times kept for the statistics (a 1 kHz source fills one window).
const MAX_RECEIVE_TIMES: usize = 1024;

/// Where the partner stands: the partner's source frame placed in the robot frame.
///
/// `p_robot = Rz(yaw_rad) * p + position_m`, where `p` is the source position in robot axes
/// (Z up, x forward): a Y-up source's forward (+z) becomes the robot's forward (+x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PartnerToRobot {
    /// The partner frame's origin in the robot frame, m.
    pub position_m: Vec3,
    /// Rotation of the partner frame about the robot's z axis, rad.
    pub yaw_rad: f32,
}

impl PartnerToRobot {
    /// A source position in Y-up axes -> the robot frame.
    pub fn to_robot(&self, p_yup: Vec3) -> Vec3 {
        Quat::from_rotation_z(self.yaw_rad) * model_to_robot(p_yup) + self.position_m
    }
}

/// How the [`Ingest`] maps, places and validates a stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IngestConfig {
    /// SMPL-22 joint -> the source's joint name, for [`RawJoints::Named`] frames; joints not
    /// listed are looked up by their SMPL name.
    pub joint_map: BTreeMap<Joint, String>,
    /// Up axis of the raw positions. The replay and zenoh sources deliver Y up (a zenoh
    /// message states its own axes and the source turns Z-up ones), so keep `y` for them.
    pub up_axis: UpAxis,
    /// Where the partner's frame is in the robot's.
    pub partner_to_robot: PartnerToRobot,
    /// Re-anchor the stream on its first accepted frame: that frame's pelvis becomes the
    /// partner frame's origin and its facing the partner frame's forward, so
    /// `partner_to_robot` places the partner itself (e.g. 1.2 m ahead, yaw pi: facing the
    /// robot) whatever the recording's own origin and heading. Off: the source's coordinates
    /// are used as they are (a mocap room calibrated to the robot).
    pub face_robot: bool,
    /// Longest plausible move of any joint between consecutive frames, m.
    pub max_jump_m: f32,
    /// Allowed relative deviation of a bone length from the calibration (0.25 = 25%).
    pub bone_tolerance: f32,
    /// Valid frames that calibrate the bone lengths (at least 1).
    pub calibration_frames: usize,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self {
            joint_map: BTreeMap::new(),
            up_axis: UpAxis::Y,
            partner_to_robot: PartnerToRobot::default(),
            face_robot: false,
            max_jump_m: DEFAULT_MAX_JUMP_M,
            bone_tolerance: DEFAULT_BONE_TOLERANCE,
            calibration_frames: DEFAULT_CALIBRATION_FRAMES,
        }
    }
}

/// An [`IngestConfig`] value outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("ingest `{key}` = {value}: {allowed}")]
pub struct IngestConfigError {
    /// The offending key.
    pub key: String,
    /// Its value as written.
    pub value: String,
    /// What it may be.
    pub allowed: &'static str,
}

impl IngestConfig {
    /// Checks every value, naming the first bad key.
    pub fn validate(&self) -> Result<(), IngestConfigError> {
        let err = |key: &str, value: String, allowed| IngestConfigError {
            key: key.to_string(),
            value,
            allowed,
        };
        if !(self.max_jump_m.is_finite() && self.max_jump_m > 0.0) {
            return Err(err(
                "max_jump_m",
                self.max_jump_m.to_string(),
                "a positive distance in metres",
            ));
        }
        if !(self.bone_tolerance.is_finite() && self.bone_tolerance > 0.0) {
            return Err(err(
                "bone_tolerance",
                self.bone_tolerance.to_string(),
                "a positive fraction of the calibrated length (0.25 = 25%)",
            ));
        }
        if self.calibration_frames == 0 {
            return Err(err("calibration_frames", "0".into(), "at least 1"));
        }
        let p = &self.partner_to_robot;
        if !p.position_m.is_finite() {
            return Err(err(
                "partner_to_robot.position_m",
                format!("{:?}", p.position_m.to_array()),
                "finite metres",
            ));
        }
        if !p.yaw_rad.is_finite() {
            return Err(err(
                "partner_to_robot.yaw_rad",
                p.yaw_rad.to_string(),
                "finite radians",
            ));
        }
        for (joint, name) in &self.joint_map {
            if name.trim().is_empty() {
                return Err(err(
                    &format!("joint_map.{}", joint.name()),
                    format!("{name:?}"),
                    "a source joint name",
                ));
            }
        }
        Ok(())
    }
}

/// Why a frame was dropped instead of passed on.
#[derive(Debug, Clone, PartialEq, Serialize, thiserror::Error)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum DropReason {
    /// A position or rotation was NaN or infinite.
    #[error("non-finite value at joint {}", joint.name())]
    NonFinite { joint: Joint },
    /// No source joint maps onto this SMPL joint.
    #[error("no source joint for SMPL joint {}", joint.name())]
    Unmapped { joint: Joint },
    /// The source time did not increase past the last accepted frame's.
    #[error("source time {found_s} s is not after the last accepted {previous_s} s")]
    TimeNotIncreasing { previous_s: f64, found_s: f64 },
    /// A bone is too far from its calibrated length.
    #[error("bone to {} is {length_m} m, calibrated {calibrated_m} m", bone.name())]
    BoneLength {
        bone: Joint,
        length_m: f32,
        calibrated_m: f32,
    },
    /// A joint moved implausibly far since the last accepted frame.
    #[error("joint {} jumped {distance_m} m", joint.name())]
    Jump { joint: Joint, distance_m: f32 },
    /// The source could not decode a payload.
    #[error("payload did not decode: {error}")]
    Decode { error: String },
    /// The source numbered frames it never delivered (a full queue, a lossy link).
    #[error("{frames} frames missed by the source")]
    Missed { frames: u64 },
}

/// Dropped frames by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DropCounters {
    /// [`DropReason::NonFinite`].
    pub non_finite: u64,
    /// [`DropReason::Unmapped`].
    pub unmapped: u64,
    /// [`DropReason::TimeNotIncreasing`].
    pub time_not_increasing: u64,
    /// [`DropReason::BoneLength`].
    pub bone_length: u64,
    /// [`DropReason::Jump`].
    pub jump: u64,
    /// [`DropReason::Decode`]: payloads a source could not decode.
    pub decode: u64,
    /// Frames a source numbered but never delivered.
    pub missed: u64,
    /// Output frames dropped because nobody drained them ([`MAX_PENDING_FRAMES`]).
    pub overflow: u64,
}

impl DropCounters {
    /// Every dropped frame, whatever the reason.
    pub fn total(&self) -> u64 {
        self.non_finite
            + self.unmapped
            + self.time_not_increasing
            + self.bone_length
            + self.jump
            + self.decode
            + self.missed
            + self.overflow
    }

    /// Every reason with its count, keyed by the reason's snake_case name (`non_finite`,
    /// `unmapped`, `time_not_increasing`, `bone_length`, `jump`, `decode`, `missed`,
    /// `overflow`), for status messages and reports.
    pub fn by_reason(&self) -> BTreeMap<String, u64> {
        [
            ("non_finite", self.non_finite),
            ("unmapped", self.unmapped),
            ("time_not_increasing", self.time_not_increasing),
            ("bone_length", self.bone_length),
            ("jump", self.jump),
            ("decode", self.decode),
            ("missed", self.missed),
            ("overflow", self.overflow),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    fn count(&mut self, reason: &DropReason) {
        match reason {
            DropReason::NonFinite { .. } => self.non_finite += 1,
            DropReason::Unmapped { .. } => self.unmapped += 1,
            DropReason::TimeNotIncreasing { .. } => self.time_not_increasing += 1,
            DropReason::BoneLength { .. } => self.bone_length += 1,
            DropReason::Jump { .. } => self.jump += 1,
            DropReason::Decode { .. } => self.decode += 1,
            DropReason::Missed { frames } => self.missed += frames,
        }
    }
}

/// What the ingest has done so far.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct IngestCounters {
    /// Raw frames pushed.
    pub received: u64,
    /// Raw frames that passed every check (calibration frames included).
    pub accepted: u64,
    /// 30 fps frames produced.
    pub emitted: u64,
    /// Whether the bone lengths are calibrated (the stream has started).
    pub calibrated: bool,
    /// Times a new skeleton replaced the calibration.
    pub recalibrations: u64,
    /// Times a jump was accepted as the partner's new place.
    pub jump_resets: u64,
    /// Dropped frames by reason.
    pub drops: DropCounters,
}

/// Receive-time statistics of the raw input over the last [`INPUT_RATE_WINDOW`].
///
/// Source and receive clocks differ, so `receive_time - source_time` says nothing; the spacing
/// of receive times shows a stalling or bursting link instead.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct InputStats {
    /// Raw frames received in the window, per second.
    pub rate_hz: f64,
    /// Mean gap between consecutive receive times in the window, s (0 with fewer than 2).
    pub spacing_mean_s: f64,
    /// Largest gap, s.
    pub spacing_max_s: f64,
    /// Standard deviation of the gaps, s.
    pub spacing_std_s: f64,
    /// Time since the last frame arrived, s (`None` before the first).
    pub since_last_s: Option<f64>,
}

/// One partner frame at the model's rate, in the model frame, on the calibrated skeleton.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IngestedFrame {
    /// 30 fps frame number since the stream began (consecutive, from 0).
    pub index: u64,
    /// `t0 + index / 30` on the source timeline.
    pub stream_time: Duration,
    /// Receive time of the source frame that completed this one.
    pub receive_time: Duration,
    /// Positions (model frame, Y up, m) and fitted rotations.
    pub frame: Frame,
}

/// What one [`Ingest::pull`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Pulled {
    /// The source had nothing within the timeout.
    Nothing,
    /// A frame was accepted; this many 30 fps frames became ready.
    Frames(usize),
    /// A frame was dropped.
    Dropped(DropReason),
}

#[derive(Debug, Clone, Copy)]
struct Accepted {
    source_time: Duration,
    receive_time: Duration,
    positions: [Vec3; NUM_JOINTS],
    /// Accepted across a jump: the output steps to it instead of sweeping.
    step: bool,
}

/// Linear resampling onto `t0 + k / fps`, emitting `k` only once a frame at or after it came.
#[derive(Debug, Default)]
struct Resampler {
    t0: Option<Duration>,
    next_index: u64,
    prev: Option<(Duration, [Vec3; NUM_JOINTS])>,
}

impl Resampler {
    fn time_of(&self, t0: Duration, k: u64) -> Duration {
        let ns = (k as f64 * 1e9 / MODEL_FPS).round() as u64;
        t0 + Duration::from_nanos(ns)
    }

    /// The output frames this source frame completes: `(index, stream time, positions)`.
    fn push(&mut self, a: &Accepted, out: &mut Vec<(u64, Duration, [Vec3; NUM_JOINTS])>) {
        let t0 = *self.t0.get_or_insert(a.source_time);
        let (prev_t, prev_p) = self.prev.unwrap_or((a.source_time, a.positions));
        loop {
            let t = self.time_of(t0, self.next_index);
            if t > a.source_time {
                break;
            }
            let p = if t == a.source_time || a.source_time <= prev_t {
                a.positions
            } else if a.step {
                prev_p
            } else {
                let w = (t - prev_t).as_secs_f64() / (a.source_time - prev_t).as_secs_f64();
                std::array::from_fn(|j| prev_p[j].lerp(a.positions[j], w as f32))
            };
            out.push((self.next_index, t, p));
            self.next_index += 1;
        }
        self.prev = Some((a.source_time, a.positions));
    }
}

/// Named-joint lookup, cached for the last list of names a source sent.
#[derive(Debug, Default)]
struct NameCache {
    names: Vec<String>,
    resolved: Option<Result<[usize; NUM_JOINTS], Joint>>,
}

/// Validates, places, resamples and refits a partner stream; see the module documentation.
#[derive(Debug)]
pub struct Ingest {
    config: IngestConfig,
    names: NameCache,
    /// Accepted frames waiting for the calibration.
    calibrating: Vec<Accepted>,
    bone_lengths_m: Option<[f32; NUM_JOINTS]>,
    offsets: [Vec3; NUM_JOINTS],
    /// The last accepted frame (time and jump reference).
    last: Option<Accepted>,
    /// Consecutive jumped frames that agree with each other.
    jump_run: Vec<[Vec3; NUM_JOINTS]>,
    /// `face_robot`: the first accepted frame's anchor (rotation about Y, then translation),
    /// applied to every frame in Y-up source axes.
    anchor: Option<(Quat, Vec3)>,
    /// Bone lengths of consecutive frames that failed the bone check.
    bone_failures: Vec<[f32; NUM_JOINTS]>,
    resampler: Resampler,
    pending: VecDeque<IngestedFrame>,
    receive_times: VecDeque<Duration>,
    counters: IngestCounters,
}

/// The anchor that puts `frame`'s pelvis on the vertical axis and turns its facing (forward
/// from the hips, Y up) to +z.
fn facing_anchor(frame: &[Vec3; NUM_JOINTS]) -> (Quat, Vec3) {
    let across = frame[skeleton::FACING_HIPS[0]] - frame[skeleton::FACING_HIPS[1]];
    let forward = Vec3::Y.cross(across);
    let heading = forward.x.atan2(forward.z);
    let turn = if heading.is_finite() {
        Quat::from_rotation_y(-heading)
    } else {
        Quat::IDENTITY
    };
    let pelvis = turn * frame[0];
    (turn, Vec3::new(-pelvis.x, 0.0, -pelvis.z))
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poison| poison.into_inner())
}

fn bone_lengths(p: &[Vec3; NUM_JOINTS]) -> [f32; NUM_JOINTS] {
    std::array::from_fn(|j| PARENTS[j].map_or(0.0, |parent| (p[j] - p[parent]).length()))
}

/// The largest move of any joint between two poses: (joint, distance).
fn largest_move(a: &[Vec3; NUM_JOINTS], b: &[Vec3; NUM_JOINTS]) -> (Joint, f32) {
    (0..NUM_JOINTS)
        .map(|j| (JOINTS[j], (a[j] - b[j]).length()))
        .fold((Joint::Pelvis, 0.0), |m, x| if x.1 > m.1 { x } else { m })
}

/// Source index of every SMPL joint among `names` (the joint map's name, else the SMPL name;
/// exact, else a unique case-insensitive match), or the first joint without one.
fn resolve_names(
    names: &[String],
    joint_map: &BTreeMap<Joint, String>,
) -> Result<[usize; NUM_JOINTS], Joint> {
    let mut out = [0usize; NUM_JOINTS];
    for joint in JOINTS {
        let want = joint_map.get(&joint).map_or(joint.name(), String::as_str);
        let found = names.iter().position(|n| n == want).or_else(|| {
            let mut it = names
                .iter()
                .enumerate()
                .filter(|(_, n)| n.eq_ignore_ascii_case(want));
            match (it.next(), it.next()) {
                (Some((i, _)), None) => Some(i),
                _ => None,
            }
        });
        out[joint.index()] = found.ok_or(joint)?;
    }
    Ok(out)
}

fn median_lengths(samples: &[[f32; NUM_JOINTS]]) -> [f32; NUM_JOINTS] {
    std::array::from_fn(|j| {
        let mut v: Vec<f32> = samples.iter().map(|s| s[j]).collect();
        v.sort_by(f32::total_cmp);
        match v.len() {
            0 => 0.0,
            n if n % 2 == 1 => v[n / 2],
            n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
        }
    })
}

impl Ingest {
    /// An ingest with a validated config; nothing is calibrated yet.
    pub fn new(config: IngestConfig) -> Result<Self, IngestConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            names: NameCache::default(),
            calibrating: Vec::new(),
            bone_lengths_m: None,
            offsets: skeleton::rest_offsets(),
            last: None,
            jump_run: Vec::new(),
            anchor: None,
            bone_failures: Vec::new(),
            resampler: Resampler::default(),
            pending: VecDeque::new(),
            receive_times: VecDeque::new(),
            counters: IngestCounters::default(),
        })
    }

    /// The config in use.
    pub fn config(&self) -> &IngestConfig {
        &self.config
    }

    /// Validates and takes one raw frame. `Ok(n)`: accepted, `n` more 30 fps frames are ready
    /// for [`Ingest::drain`] (0 while calibrating or between output times). `Err`: dropped
    /// and counted. Calibration frames that then fail the bone check are counted as
    /// [`DropReason::BoneLength`] when the calibration completes.
    pub fn push(&mut self, raw: RawPartnerFrame) -> Result<usize, DropReason> {
        self.counters.received += 1;
        self.note_receive(raw.receive_time);
        let result = self.check(&raw);
        match result {
            Ok(accepted) => Ok(self.accept(accepted)),
            Err(reason) => {
                self.counters.drops.count(&reason);
                Err(reason)
            }
        }
    }

    /// Counts drops a source reported ([`PartnerSource::take_drops`]).
    pub fn count_source_drops(&mut self, drops: impl IntoIterator<Item = DropReason>) {
        for d in drops {
            self.counters.drops.count(&d);
        }
    }

    /// One step of an input loop: waits up to `timeout` for the source's next frame, counts
    /// the source's own drops and pushes the frame. `Err` only when the source failed.
    pub fn pull(
        &mut self,
        source: &mut dyn PartnerSource,
        timeout: Duration,
    ) -> Result<Pulled, InputError> {
        let frame = source.next_frame(timeout);
        self.count_source_drops(source.take_drops());
        Ok(match frame? {
            None => Pulled::Nothing,
            Some(raw) => match self.push(raw) {
                Ok(n) => Pulled::Frames(n),
                Err(reason) => Pulled::Dropped(reason),
            },
        })
    }

    /// The 30 fps frames ready so far, oldest first.
    pub fn drain(&mut self) -> Vec<IngestedFrame> {
        self.pending.drain(..).collect()
    }

    /// Moves the ready frames into a shared history; returns how many.
    pub fn drain_into(&mut self, history: &PartnerHistory) -> usize {
        let n = self.pending.len();
        history.extend(self.pending.drain(..));
        n
    }

    /// Frames ready for [`Ingest::drain`].
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Dropped frames by reason.
    pub fn counters(&self) -> DropCounters {
        self.counters.drops
    }

    /// Everything counted so far.
    pub fn ingest_counters(&self) -> IngestCounters {
        self.counters
    }

    /// The calibrated bone lengths (joint to parent, m; 0 for the pelvis), once calibrated.
    pub fn bone_lengths_m(&self) -> Option<[f32; NUM_JOINTS]> {
        self.bone_lengths_m
    }

    /// Receive-time statistics over the [`INPUT_RATE_WINDOW`] before `now` (the injected
    /// clock's time).
    pub fn input_stats(&self, now: Duration) -> InputStats {
        let start = now.saturating_sub(INPUT_RATE_WINDOW);
        let times: Vec<f64> = self
            .receive_times
            .iter()
            .filter(|t| **t > start && **t <= now)
            .map(Duration::as_secs_f64)
            .collect();
        let gaps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        let n = gaps.len() as f64;
        let mean = if gaps.is_empty() {
            0.0
        } else {
            gaps.iter().sum::<f64>() / n
        };
        let var = if gaps.is_empty() {
            0.0
        } else {
            gaps.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / n
        };
        InputStats {
            rate_hz: times.len() as f64 / INPUT_RATE_WINDOW.as_secs_f64(),
            spacing_mean_s: mean,
            spacing_max_s: gaps.iter().copied().fold(0.0, f64::max),
            spacing_std_s: var.sqrt(),
            since_last_s: self
                .receive_times
                .back()
                .map(|t| now.saturating_sub(*t).as_secs_f64()),
        }
    }

    fn note_receive(&mut self, t: Duration) {
        if self.receive_times.len() >= MAX_RECEIVE_TIMES {
            self.receive_times.pop_front();
        }
        self.receive_times.push_back(t);
    }

    /// SMPL-22 positions of a raw frame in the source's axes.
    fn map(&mut self, joints: &RawJoints) -> Result<[Vec3; NUM_JOINTS], DropReason> {
        match joints {
            RawJoints::Smpl22 {
                positions,
                rotations,
            } => {
                if let Some(r) = rotations
                    && let Some(j) = r.iter().position(|q| !q.is_finite())
                {
                    return Err(DropReason::NonFinite { joint: JOINTS[j] });
                }
                Ok(*positions)
            }
            RawJoints::Named(named) => {
                let cache = &mut self.names;
                let same = cache.names.len() == named.len()
                    && cache.names.iter().zip(named).all(|(a, (b, _))| a == b);
                if !same {
                    cache.names = named.iter().map(|(n, _)| n.clone()).collect();
                    cache.resolved = None;
                }
                let map = &self.config.joint_map;
                let resolved = *cache
                    .resolved
                    .get_or_insert_with(|| resolve_names(&cache.names, map));
                match resolved {
                    Ok(index) => Ok(index.map(|i| named[i].1)),
                    Err(joint) => Err(DropReason::Unmapped { joint }),
                }
            }
        }
    }

    /// Steps 1-5 and the bone check of a calibrated stream; the frame placed in the model frame.
    fn check(&mut self, raw: &RawPartnerFrame) -> Result<Accepted, DropReason> {
        let source = self.map(&raw.joints)?;
        if let Some(j) = source.iter().position(|p| !p.is_finite()) {
            return Err(DropReason::NonFinite { joint: JOINTS[j] });
        }
        if let Some(last) = &self.last
            && raw.source_time <= last.source_time
        {
            return Err(DropReason::TimeNotIncreasing {
                previous_s: last.source_time.as_secs_f64(),
                found_s: raw.source_time.as_secs_f64(),
            });
        }
        let up = self.config.up_axis;
        let yup = source.map(|p| match up {
            UpAxis::Y => p,
            UpAxis::Z => zup_to_yup(p),
        });
        let (turn, shift) = if self.config.face_robot {
            *self.anchor.get_or_insert_with(|| facing_anchor(&yup))
        } else {
            (Quat::IDENTITY, Vec3::ZERO)
        };
        let place = self.config.partner_to_robot;
        let positions = yup.map(|p| robot_to_model(place.to_robot(turn * p + shift)));
        let mut step = false;
        if let Some(last) = &self.last {
            let (joint, distance_m) = largest_move(&last.positions, &positions);
            if distance_m > self.config.max_jump_m {
                let agrees = self
                    .jump_run
                    .last()
                    .is_some_and(|prev| largest_move(prev, &positions).1 <= self.config.max_jump_m);
                if !agrees {
                    self.jump_run.clear();
                }
                self.jump_run.push(positions);
                if self.jump_run.len() < JUMP_RESET_FRAMES {
                    return Err(DropReason::Jump { joint, distance_m });
                }
                step = true;
            }
        }
        self.jump_run.clear();
        if let Some(calibrated) = self.bone_lengths_m {
            let lengths = bone_lengths(&positions);
            if let Some(bad) = self.bone_failure(&lengths, &calibrated) {
                self.bone_failures.push(lengths);
                if self.bone_failures.len() < self.config.calibration_frames {
                    return Err(bad);
                }
                // A steady other skeleton: a new partner, not a glitch.
                let lengths = median_lengths(&self.bone_failures);
                let agree = self
                    .bone_failures
                    .iter()
                    .all(|l| self.bone_failure(l, &lengths).is_none());
                if !agree {
                    self.bone_failures.remove(0);
                    return Err(bad);
                }
                self.set_calibration(lengths);
                self.counters.recalibrations += 1;
            }
            self.bone_failures.clear();
        }
        if step {
            self.counters.jump_resets += 1;
        }
        Ok(Accepted {
            source_time: raw.source_time,
            receive_time: raw.receive_time,
            positions,
            step,
        })
    }

    fn bone_failure(
        &self,
        lengths: &[f32; NUM_JOINTS],
        calibrated: &[f32; NUM_JOINTS],
    ) -> Option<DropReason> {
        (1..NUM_JOINTS).find_map(|j| {
            let allowed = (self.config.bone_tolerance * calibrated[j]).max(BONE_TOLERANCE_FLOOR_M);
            ((lengths[j] - calibrated[j]).abs() > allowed).then_some(DropReason::BoneLength {
                bone: JOINTS[j],
                length_m: lengths[j],
                calibrated_m: calibrated[j],
            })
        })
    }

    fn set_calibration(&mut self, lengths: [f32; NUM_JOINTS]) {
        self.bone_lengths_m = Some(lengths);
        self.offsets = skeleton::rest_offsets_with_lengths(&lengths);
        self.counters.calibrated = true;
    }

    /// Takes an accepted frame: into the calibration, or through the resampler.
    fn accept(&mut self, a: Accepted) -> usize {
        self.counters.accepted += 1;
        self.last = Some(a);
        if self.bone_lengths_m.is_some() {
            return self.resample(&a);
        }
        self.calibrating.push(a);
        if self.calibrating.len() < self.config.calibration_frames {
            return 0;
        }
        let frames = std::mem::take(&mut self.calibrating);
        let samples: Vec<[f32; NUM_JOINTS]> =
            frames.iter().map(|f| bone_lengths(&f.positions)).collect();
        let lengths = median_lengths(&samples);
        self.set_calibration(lengths);
        let mut emitted = 0;
        for (f, l) in frames.iter().zip(&samples) {
            match self.bone_failure(l, &lengths) {
                Some(reason) => {
                    self.counters.accepted -= 1;
                    self.counters.drops.count(&reason);
                }
                None => emitted += self.resample(f),
            }
        }
        emitted
    }

    fn resample(&mut self, a: &Accepted) -> usize {
        let mut out = Vec::new();
        self.resampler.push(a, &mut out);
        let n = out.len();
        for (index, stream_time, p) in out {
            let rotations = fit_rotations(&p, &self.offsets);
            let positions = forward_kinematics(p[0], &rotations, &self.offsets);
            if self.pending.len() >= MAX_PENDING_FRAMES {
                self.pending.pop_front();
                self.counters.drops.overflow += 1;
            }
            self.pending.push_back(IngestedFrame {
                index,
                stream_time,
                receive_time: a.receive_time,
                frame: Frame {
                    positions,
                    rotations,
                },
            });
        }
        self.counters.emitted += n as u64;
        n
    }
}

#[derive(Debug)]
struct HistoryRing {
    frames: VecDeque<IngestedFrame>,
    capacity: usize,
    evicted: u64,
}

/// A bounded ring of the latest ingested frames, shared between the input loop (writer) and
/// the engine (reader): clones share one ring. When full, the oldest frame goes.
#[derive(Debug, Clone)]
pub struct PartnerHistory {
    inner: Arc<Mutex<HistoryRing>>,
}

impl PartnerHistory {
    /// An empty history holding at most `capacity_frames` frames (at least 1).
    pub fn new(capacity_frames: usize) -> Self {
        Self {
            inner: Arc::new(Mutex::new(HistoryRing {
                frames: VecDeque::with_capacity(capacity_frames.max(1)),
                capacity: capacity_frames.max(1),
                evicted: 0,
            })),
        }
    }

    /// Appends one frame, evicting the oldest when full.
    pub fn push(&self, frame: IngestedFrame) {
        self.extend(std::iter::once(frame));
    }

    /// Appends frames in order, evicting the oldest when full.
    pub fn extend(&self, frames: impl IntoIterator<Item = IngestedFrame>) {
        let mut ring = lock(&self.inner);
        for f in frames {
            if ring.frames.len() >= ring.capacity {
                ring.frames.pop_front();
                ring.evicted += 1;
            }
            ring.frames.push_back(f);
        }
    }

    /// The newest frame.
    pub fn latest(&self) -> Option<IngestedFrame> {
        lock(&self.inner).frames.back().copied()
    }

    /// Every held frame whose index is `index` or later, oldest first.
    pub fn since(&self, index: u64) -> Vec<IngestedFrame> {
        let ring = lock(&self.inner);
        let start = ring.frames.partition_point(|f| f.index < index);
        ring.frames.range(start..).copied().collect()
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        lock(&self.inner).frames.len()
    }

    /// True when no frame is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The most frames it holds.
    pub fn capacity(&self) -> usize {
        lock(&self.inner).capacity
    }

    /// Index of the oldest frame held.
    pub fn oldest_index(&self) -> Option<u64> {
        lock(&self.inner).frames.front().map(|f| f.index)
    }

    /// Frames evicted to make room so far.
    pub fn evicted(&self) -> u64 {
        lock(&self.inner).evicted
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn frame(index: u64) -> IngestedFrame {
        IngestedFrame {
            index,
            stream_time: Duration::from_millis(index * 33),
            receive_time: Duration::ZERO,
            frame: Frame {
                positions: [Vec3::ZERO; NUM_JOINTS],
                rotations: [Quat::IDENTITY; NUM_JOINTS],
            },
        }
    }

    #[test]
    fn history_is_a_bounded_ring() {
        let h = PartnerHistory::new(3);
        let reader = h.clone();
        assert!(reader.is_empty() && reader.latest().is_none());
        h.extend((0..5).map(frame));
        assert_eq!(reader.len(), 3);
        assert_eq!(reader.evicted(), 2);
        assert_eq!(reader.oldest_index(), Some(2));
        assert_eq!(reader.latest().unwrap().index, 4);
        let idx: Vec<u64> = reader.since(3).iter().map(|f| f.index).collect();
        assert_eq!(idx, [3, 4]);
        assert_eq!(reader.since(0).len(), 3);
        assert!(reader.since(9).is_empty());
    }

    #[test]
    fn median_ignores_one_outlier() {
        let mut s = vec![[1.0f32; NUM_JOINTS]; 4];
        s[2][5] = 9.0;
        assert_eq!(median_lengths(&s)[5], 1.0);
        s.push([2.0; NUM_JOINTS]);
        assert_eq!(median_lengths(&s)[3], 1.0);
    }

    #[test]
    fn resampler_times_are_exact_nanoseconds() {
        let r = Resampler::default();
        let t0 = Duration::from_millis(250);
        assert_eq!(r.time_of(t0, 0), t0);
        assert_eq!(r.time_of(t0, 30), t0 + Duration::from_secs(1));
        assert_eq!(r.time_of(t0, 1), t0 + Duration::from_nanos(33_333_333));
    }

    #[test]
    fn config_validation_names_the_key() {
        let bad = IngestConfig {
            max_jump_m: 0.0,
            ..IngestConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "max_jump_m");
        let bad = IngestConfig {
            calibration_frames: 0,
            ..IngestConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "calibration_frames");
        let mut bad = IngestConfig::default();
        bad.joint_map.insert(Joint::Head, " ".into());
        assert_eq!(bad.validate().unwrap_err().key, "joint_map.head");
        let bad = IngestConfig {
            partner_to_robot: PartnerToRobot {
                yaw_rad: f32::NAN,
                ..PartnerToRobot::default()
            },
            ..IngestConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "partner_to_robot.yaw_rad");
        IngestConfig::default().validate().unwrap();
    }
}
