//! The control loop: a dedicated thread at a steady rate that always has a command to send.
//!
//! Each tick: take the newest plan (never waiting for the engine) -> sample it at now, with
//! the crossfade -> retarget (the stateful streaming retargeter) -> limits (joint range inside
//! the margin, largest step per tick; a non-finite target holds the last command) -> the
//! driver group -> read the measured state. Before the first plan the robot holds its
//! measured pose; the first plan is reached by a cosine ramp over `soft_start_s`; past a
//! plan's end the robot holds its last frame until the next plan comes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;
use symoflow_drivers::{Clock, DriverError, JointGroup, JointTargets, SoftStart};
use symoflow_retarget::Retargeter;

use crate::config::SafetySection;
use crate::plan::{PlanFollower, PlanSlot};
use crate::stats::Samples;

/// How often the loop copies its stats out for the status.
pub const STATS_PUBLISH_PERIOD: Duration = Duration::from_millis(50);

/// The loop could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error("driver joint `{joint}` is not a joint of the robot model")]
    UnknownJoint { joint: String },
    #[error("driver: {0}")]
    Driver(#[from] DriverError),
}

/// Where the loop is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlState {
    /// Not started.
    #[default]
    Starting,
    /// Holding the measured pose, no plan yet.
    Holding,
    /// Ramping from the held pose to the first plan.
    SoftStart,
    /// Following plans.
    Following,
    /// Past the plan's end: holding its last frame.
    Starved,
    /// A driver fault: the group is in its stop action.
    Faulted,
    /// Stopped on request.
    Stopped,
}

/// Counters and figures of the loop.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ControlStats {
    pub state: ControlState,
    pub rate_hz: f64,
    pub ticks: u64,
    pub missed_ticks: u64,
    /// Tick start minus its scheduled time, ms.
    pub tick_jitter_ms: Samples,
    /// Tick start to the command handed to the driver (plan sample + retarget + limits +
    /// send), ms.
    pub command_latency_ms: Samples,
    pub plans_taken: u64,
    pub starved_ticks: u64,
    /// Targets clamped into the range (joint-ticks).
    pub range_clamps: u64,
    /// Targets limited by the largest step per tick (joint-ticks).
    pub step_limits: u64,
    /// Ticks whose target was not finite (the last command was held).
    pub non_finite_targets: u64,
    pub retarget_errors: u64,
    pub driver_errors: u64,
    /// Gain overrides (a reload's `driver.kp` / `driver.kd`) applied and refused.
    pub gain_updates: u64,
    pub gain_updates_refused: u64,
    pub last_error: Option<String>,
    /// Joint names in command order.
    pub joints: Vec<String>,
    /// Last commanded and measured positions, rad.
    pub commanded_rad: Vec<f64>,
    pub measured_rad: Vec<f64>,
    /// Per joint: lowest and highest command, and the path length (sum of |step|), rad.
    pub min_rad: Vec<f64>,
    pub max_rad: Vec<f64>,
    pub travel_rad: Vec<f64>,
}

/// A gain override (`driver.kp`, `driver.kd`; `None`: the robot file's) handed to the control
/// loop by a reload; the loop applies it before its next command.
pub type GainSlot = Arc<Mutex<Option<(Option<f64>, Option<f64>)>>>;

/// The loop's logic: one call per tick, testable under a fake clock.
pub struct ControlCore {
    group: Box<dyn JointGroup>,
    retargeter: Retargeter,
    follower: PlanFollower,
    plans: PlanSlot,
    safety: Arc<Mutex<SafetySection>>,
    /// qpos index of every group joint, and its MJCF range.
    qpos_index: Vec<usize>,
    range: Vec<(f64, f64)>,
    period: Duration,
    soft_start: Duration,
    last: Vec<f64>,
    ramp_from: Option<(Vec<f64>, Duration)>,
    last_retarget: Option<Duration>,
    gain_updates: Option<GainSlot>,
    pub stats: ControlStats,
}

impl std::fmt::Debug for ControlCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlCore")
            .field("joints", &self.group.joint_names())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl ControlCore {
    /// Maps the group's joints onto the model; nothing is sent yet.
    pub fn new(
        group: Box<dyn JointGroup>,
        retargeter: Retargeter,
        plans: PlanSlot,
        safety: Arc<Mutex<SafetySection>>,
        rate_hz: f64,
        crossfade: Duration,
        soft_start: Duration,
    ) -> Result<Self, ControlError> {
        let model = retargeter.model();
        let mut qpos_index = Vec::new();
        let mut range = Vec::new();
        for name in group.joint_names() {
            let id = model
                .joint_id(name)
                .ok_or_else(|| ControlError::UnknownJoint {
                    joint: name.clone(),
                })?;
            let j = &model.joints()[id];
            qpos_index.push(j.qpos_adr);
            range.push(
                j.range
                    .unwrap_or((-std::f64::consts::PI, std::f64::consts::PI)),
            );
        }
        let n = qpos_index.len();
        let stats = ControlStats {
            rate_hz,
            joints: group.joint_names().to_vec(),
            min_rad: vec![f64::INFINITY; n],
            max_rad: vec![f64::NEG_INFINITY; n],
            travel_rad: vec![0.0; n],
            ..Default::default()
        };
        Ok(Self {
            group,
            retargeter,
            follower: PlanFollower::new(crossfade),
            plans,
            safety,
            qpos_index,
            range,
            period: Duration::from_secs_f64(1.0 / rate_hz),
            soft_start,
            last: Vec::new(),
            ramp_from: None,
            last_retarget: None,
            gain_updates: None,
            stats,
        })
    }

    /// Takes gain overrides from `slot` (the daemon's reload puts them there).
    pub fn with_gain_updates(mut self, slot: GainSlot) -> Self {
        self.gain_updates = Some(slot);
        self
    }

    /// A pending gain override, applied to the group (never blocks the tick: a slot being
    /// written is looked at again next tick).
    fn apply_gain_update(&mut self) {
        let Some(slot) = &self.gain_updates else {
            return;
        };
        let Some((kp, kd)) = slot.try_lock().ok().and_then(|mut g| g.take()) else {
            return;
        };
        match self.group.set_gain_override(kp, kd) {
            Ok(()) => {
                self.stats.gain_updates += 1;
                tracing::info!(?kp, ?kd, "gains applied from the next command on");
            }
            Err(e) => {
                self.stats.gain_updates_refused += 1;
                self.stats.last_error = Some(format!("gains: {e}"));
                tracing::error!(error = %e, "gain override refused: the running gains stay");
            }
        }
    }

    /// Tick period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Connects, reads the measured pose and holds it with torque on.
    pub fn start(&mut self) -> Result<(), ControlError> {
        self.group.connect()?;
        let measured = self.group.read_state()?.positions_rad;
        self.group.enable(
            &JointTargets::positions(measured.clone()),
            &SoftStart::IMMEDIATE,
        )?;
        self.last = measured.clone();
        self.stats.measured_rad = measured.clone();
        self.stats.commanded_rad = measured;
        self.stats.state = ControlState::Holding;
        tracing::info!(
            joints = self.last.len(),
            "driver enabled: holding the measured pose"
        );
        Ok(())
    }

    /// The target from the plan at `now`, in group order (None: no plan yet).
    fn plan_target(&mut self, now: Duration) -> Option<Vec<f64>> {
        if let Some(p) = self.plans.try_latest() {
            self.follower.offer(&p, now);
        }
        self.stats.plans_taken = self.follower.plans_taken;
        let frame = self.follower.sample(now)?;
        if self.follower.starved(now) {
            self.stats.starved_ticks += 1;
        }
        let dt = self
            .last_retarget
            .map_or(self.period, |t| now.saturating_sub(t))
            .max(Duration::from_micros(100));
        self.last_retarget = Some(now);
        match self.retargeter.step(&frame, dt.as_secs_f64()) {
            Ok(q) => Some(self.qpos_index.iter().map(|&i| q[i]).collect()),
            Err(e) => {
                self.stats.retarget_errors += 1;
                self.stats.last_error = Some(format!("retarget: {e}"));
                None
            }
        }
    }

    /// One tick at `now`.
    pub fn tick(&mut self, now: Duration) -> Result<(), DriverError> {
        self.apply_gain_update();
        let target = self.plan_target(now);
        let mut target = match target {
            Some(t) => {
                let (from, since) = self
                    .ramp_from
                    .get_or_insert_with(|| (self.last.clone(), now));
                let e = now.saturating_sub(*since);
                if !self.soft_start.is_zero() && e < self.soft_start {
                    self.stats.state = ControlState::SoftStart;
                    let s = e.as_secs_f64() / self.soft_start.as_secs_f64();
                    let w = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
                    from.iter().zip(&t).map(|(a, b)| a + (b - a) * w).collect()
                } else {
                    self.stats.state = if self.follower.starved(now) {
                        ControlState::Starved
                    } else {
                        ControlState::Following
                    };
                    t
                }
            }
            None => self.last.clone(),
        };
        let safety = self
            .safety
            .lock()
            .map(|s| s.clone())
            .unwrap_or_else(|p| p.into_inner().clone());
        if target.iter().any(|v| !v.is_finite()) || target.len() != self.last.len() {
            self.stats.non_finite_targets += 1;
            target = self.last.clone();
        }
        for (i, v) in target.iter_mut().enumerate() {
            let (lo, hi) = self.range[i];
            let m = safety.range_margin_rad.min((hi - lo) / 2.0);
            let c = v.clamp(lo + m, hi - m);
            if c != *v {
                self.stats.range_clamps += 1;
                *v = c;
            }
            let prev = self.last[i];
            let step = *v - prev;
            if step.abs() > safety.max_step_rad {
                self.stats.step_limits += 1;
                *v = prev + step.clamp(-safety.max_step_rad, safety.max_step_rad);
            }
        }
        let sent = self
            .group
            .send_targets(&JointTargets::positions(target.clone()));
        if let Err(e) = sent {
            self.fault(&e);
            return Err(e);
        }
        for (i, v) in target.iter().enumerate() {
            self.stats.travel_rad[i] += (v - self.last[i]).abs();
            self.stats.min_rad[i] = self.stats.min_rad[i].min(*v);
            self.stats.max_rad[i] = self.stats.max_rad[i].max(*v);
        }
        self.last = target.clone();
        self.stats.commanded_rad = target;
        match self.group.read_state() {
            Ok(s) => self.stats.measured_rad = s.positions_rad,
            Err(e) => {
                self.fault(&e);
                return Err(e);
            }
        }
        self.stats.ticks += 1;
        Ok(())
    }

    fn fault(&mut self, e: &DriverError) {
        self.stats.driver_errors += 1;
        self.stats.last_error = Some(e.to_string());
        self.stats.state = ControlState::Faulted;
        tracing::error!(error = %e, "driver fault: the group is in its stop action");
        if let Err(e2) = self.group.stop() {
            tracing::error!(error = %e2, "stop after the fault failed too");
        }
    }

    /// Performs the stop action.
    pub fn stop(&mut self) {
        if self.stats.state == ControlState::Faulted {
            return;
        }
        if let Err(e) = self.group.stop() {
            self.stats.driver_errors += 1;
            self.stats.last_error = Some(e.to_string());
            tracing::error!(error = %e, "stopping the driver failed");
        }
        self.stats.state = ControlState::Stopped;
    }

    /// The loop at a fixed rate until `stop` or a driver fault; publishes its stats.
    pub fn run(
        &mut self,
        clock: &dyn Clock,
        stop: &AtomicBool,
        stats: &Mutex<ControlStats>,
    ) -> Result<(), DriverError> {
        let mut next = clock.now();
        let mut published = Duration::ZERO;
        let result = loop {
            if stop.load(Ordering::Relaxed) {
                break Ok(());
            }
            let start = clock.now();
            self.stats
                .tick_jitter_ms
                .push(start.saturating_sub(next).as_secs_f64() * 1e3);
            let r = self.tick(start);
            let done = clock.now();
            self.stats
                .command_latency_ms
                .push(done.saturating_sub(start).as_secs_f64() * 1e3);
            // The stats hold thousands of samples: copy them out a few times a second,
            // not on every tick.
            if start.saturating_sub(published) >= STATS_PUBLISH_PERIOD
                && let Ok(mut s) = stats.try_lock()
            {
                *s = self.stats.clone();
                published = start;
            }
            if let Err(e) = r {
                break Err(e);
            }
            next += self.period;
            let now = clock.now();
            if now > next + self.period {
                let behind = (now - next).as_secs_f64() / self.period.as_secs_f64();
                self.stats.missed_ticks += behind.floor() as u64;
                next += self.period.mul_f64(behind.floor());
            }
            if next > now {
                clock.sleep(next - now);
            }
        };
        if result.is_ok() {
            self.stop();
        }
        if let Ok(mut s) = stats.lock() {
            *s = self.stats.clone();
        }
        result
    }
}
