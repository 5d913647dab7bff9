//! Replay of a motion file as a partner source, paced by the injected clock.
//!
//! Any file [`read_motion_file`] reads (BVH, InterHuman `.npy`, DeepMimic `.txt`, Xsens
//! `.mvnx`). Frame `i` of the file has source time `i / fps`; a looped replay goes on
//! counting, so `seq` and the source time keep increasing across loops (loop `n`, frame `i`:
//! `seq = n * len + i`, time `seq / fps`). Real time: the frame with source time `s` is due at
//! `start + (s - s_first) / speed` on the injected clock, where `start` is the clock's time at
//! the first [`PartnerSource::next_frame`] call; under a `ManualClock` a sleep advances time at
//! once, so tests replay faster than real time with the same timestamps.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use symoflow_motion::Motion;
use symoflow_motion::io::{MotionReadOptions, read_motion_file};

use super::{Clock, InputError, PartnerSource, RawJoints, RawPartnerFrame};

/// How a file is replayed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayOptions {
    /// Playback speed: 1 = real time, 2 = twice as fast (positive, finite).
    pub speed: f64,
    /// Deliver every frame as soon as it is asked for (no pacing).
    pub as_fast_as_possible: bool,
    /// Start again at the first frame after the last.
    pub looped: bool,
    /// Skip the file's first seconds (less than its duration).
    pub start_offset_s: f64,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            speed: 1.0,
            as_fast_as_possible: false,
            looped: false,
            start_offset_s: 0.0,
        }
    }
}

/// A motion replayed as the partner.
#[derive(Debug)]
pub struct ReplaySource {
    name: String,
    motion: Motion,
    options: ReplayOptions,
    clock: Arc<dyn Clock>,
    /// Sequence number of the next frame (the file frame of the first loop, then counting on).
    next_seq: u64,
    first_seq: u64,
    /// Clock time at the first `next_frame` call.
    started: Option<Duration>,
}

impl ReplaySource {
    /// Reads the file (through [`read_motion_file`]) and prepares its replay.
    pub fn open(
        path: &Path,
        read_options: &MotionReadOptions,
        options: ReplayOptions,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, InputError> {
        let motion = read_motion_file(path, read_options)?;
        let file = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into(),
        );
        Self::from_motion(format!("replay:{file}"), motion, options, clock)
    }

    /// Replays a motion already in memory (a bundled clip, a test motion).
    pub fn from_motion(
        name: impl Into<String>,
        motion: Motion,
        options: ReplayOptions,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, InputError> {
        if !(options.speed.is_finite() && options.speed > 0.0) {
            return Err(InputError::BadOption {
                key: "speed",
                value: options.speed.to_string(),
                allowed: "a positive finite factor (1 = real time)".into(),
            });
        }
        let duration_s = f64::from(motion.duration_s());
        if !(options.start_offset_s.is_finite()
            && options.start_offset_s >= 0.0
            && options.start_offset_s < duration_s)
        {
            return Err(InputError::BadOption {
                key: "start_offset_s",
                value: options.start_offset_s.to_string(),
                allowed: format!("0 <= offset < the motion's {duration_s:.3} s"),
            });
        }
        let first_seq = (options.start_offset_s * f64::from(motion.fps())).ceil() as u64;
        let first_seq = first_seq.min(motion.len() as u64 - 1);
        Ok(Self {
            name: name.into(),
            motion,
            options,
            clock,
            next_seq: first_seq,
            first_seq,
            started: None,
        })
    }

    /// The motion being replayed.
    pub fn motion(&self) -> &Motion {
        &self.motion
    }

    /// Frames delivered so far.
    pub fn delivered(&self) -> u64 {
        self.next_seq - self.first_seq
    }

    fn time_of(&self, seq: u64) -> Duration {
        let ns = (seq as f64 * 1e9 / f64::from(self.motion.fps())).round() as u64;
        Duration::from_nanos(ns)
    }

    fn frame(&self, seq: u64, receive_time: Duration) -> RawPartnerFrame {
        let len = self.motion.len() as u64;
        let f = &self.motion.frames()[(seq % len) as usize];
        RawPartnerFrame {
            seq,
            source_time: self.time_of(seq),
            receive_time,
            joints: RawJoints::Smpl22 {
                positions: f.positions,
                rotations: Some(f.rotations),
            },
        }
    }
}

impl PartnerSource for ReplaySource {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Option<RawPartnerFrame>, InputError> {
        if self.finished() {
            self.clock.sleep(timeout);
            return Ok(None);
        }
        let now = self.clock.now();
        let start = *self.started.get_or_insert(now);
        let seq = self.next_seq;
        if !self.options.as_fast_as_possible {
            let since_first = self.time_of(seq) - self.time_of(self.first_seq);
            let due = start + since_first.div_f64(self.options.speed);
            if due > now {
                let wait = due - now;
                if wait > timeout {
                    self.clock.sleep(timeout);
                    return Ok(None);
                }
                self.clock.sleep(wait);
            }
        }
        self.next_seq += 1;
        Ok(Some(self.frame(seq, self.clock.now())))
    }

    fn finished(&self) -> bool {
        !self.options.looped && self.next_seq >= self.motion.len() as u64
    }
}
