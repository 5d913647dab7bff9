//! The control loop: a dedicated thread at a steady rate that always has a command to send.
//!
//! Each tick: take the newest plan (never waiting for the engine) -> sample it at now, with
//! the crossfade -> retarget (the stateful streaming retargeter) -> the supervised group (the
//! supervisor's limits, separation from the partner, watchdogs and e-stop; see
//! [`crate::safety`]) -> read the measured state. Before the first plan the robot holds its
//! measured pose; the first plan is reached by a cosine ramp over `soft_start_s`; past a
//! plan's end the robot holds its last frame until the next plan comes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;
use symoflow_drivers::{Clock, DriverError, JointGroup};
use symoflow_retarget::Retargeter;

use crate::plan::{PlanFollower, PlanSlot};
use crate::safety::{
    Intervention, LatchState, PartnerSnapshot, SafetyLatch, SafetyLimits, SafetyState,
    SupervisedError, SupervisedGroup, SupervisorError, SupervisorStats,
};
use crate::stats::Samples;

/// `d` in whole nanoseconds (saturating; 584 years).
pub fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// How often the loop copies its stats out for the status.
pub const STATS_PUBLISH_PERIOD: Duration = Duration::from_millis(50);

/// The loop could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error("driver joint `{joint}` is not a joint of the robot model")]
    UnknownJoint { joint: String },
    #[error("driver: {0}")]
    Driver(#[from] DriverError),
    #[error("supervisor: {0}")]
    Supervisor(#[from] SupervisorError),
}

impl From<SupervisedError> for ControlError {
    fn from(e: SupervisedError) -> Self {
        match e {
            SupervisedError::Driver(d) => Self::Driver(d),
            SupervisedError::Supervisor(s) => Self::Supervisor(s),
        }
    }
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
    /// The partner's stream is stale: holding the last command.
    PartnerHold,
    /// The plan has been starved too long (hops overrunning): holding the last command.
    OverrunHold,
    /// E-stop or partner lost: the stop action, until `symoflow reset`.
    Latched,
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
    /// The control thread's SCHED_FIFO priority in force (None: normal scheduling), and why
    /// a requested one was refused.
    pub realtime_priority: Option<u8>,
    pub realtime_error: Option<String>,
    pub ticks: u64,
    pub missed_ticks: u64,
    /// Tick start minus its scheduled time, ms.
    pub tick_jitter_ms: Samples,
    /// Tick start to the command handed to the driver (plan sample + retarget + limits +
    /// send), ms.
    pub command_latency_ms: Samples,
    pub plans_taken: u64,
    pub starved_ticks: u64,
    /// Ticks with a target clamped into its range.
    pub range_clamps: u64,
    /// Ticks with a target limited by the largest step per tick or the speed limit.
    pub step_limits: u64,
    /// Ticks whose target was not finite (the last command was held).
    pub non_finite_targets: u64,
    pub retarget_errors: u64,
    pub driver_errors: u64,
    /// Gain overrides (a reload's `driver.kp` / `driver.kd`) applied and refused.
    pub gain_updates: u64,
    pub gain_updates_refused: u64,
    pub last_error: Option<String>,
    /// The supervisor's interventions and figures, and the e-stop latch: filled in by
    /// [`ControlCore::snapshot`] (what the loop publishes), not on every tick.
    pub safety: SupervisorStats,
    pub latch: LatchState,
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

/// New safety limits handed to the control loop by a reload, with the config's `[safety]`
/// they were resolved from (what a recording keeps).
pub type LimitsSlot = Arc<Mutex<Option<(Arc<SafetyLimits>, crate::safety::SafetySpec)>>>;

/// The newest partner frame: positions (SMPL-22, model frame, m) and when its source frame
/// arrived. The input thread writes it, the control loop reads it every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartnerFrame {
    pub receive_time: Duration,
    pub positions: [glam::Vec3; symoflow_motion::NUM_JOINTS],
}

/// The slot the input thread puts [`PartnerFrame`]s in.
pub type PartnerSlot = Arc<Mutex<Option<PartnerFrame>>>;

/// What the control loop is given besides its group and retargeter.
#[derive(Debug, Clone)]
pub struct ControlSetup {
    pub plans: PlanSlot,
    pub limits: Arc<SafetyLimits>,
    pub latch: Arc<SafetyLatch>,
    pub partner: PartnerSlot,
    pub rate_hz: f64,
    pub crossfade: Duration,
    pub soft_start: Duration,
}

impl ControlSetup {
    /// The setup the config's `[control]` names, around these slots.
    pub fn from_config(
        control: &crate::config::ControlSection,
        plans: PlanSlot,
        limits: Arc<SafetyLimits>,
        latch: Arc<SafetyLatch>,
        partner: PartnerSlot,
    ) -> Self {
        Self {
            plans,
            limits,
            latch,
            partner,
            rate_hz: control.rate_hz,
            crossfade: Duration::from_secs_f64(control.crossfade_ms / 1e3),
            soft_start: Duration::from_secs_f64(control.soft_start_s),
        }
    }

    /// A setup with its own (released) latch and an empty partner slot.
    pub fn new(
        plans: PlanSlot,
        limits: Arc<SafetyLimits>,
        rate_hz: f64,
        crossfade: Duration,
        soft_start: Duration,
    ) -> Self {
        Self {
            plans,
            limits,
            latch: SafetyLatch::new(),
            partner: Arc::new(Mutex::new(None)),
            rate_hz,
            crossfade,
            soft_start,
        }
    }
}

/// The loop's logic: one call per tick, testable under a fake clock.
pub struct ControlCore {
    pending: Option<Box<dyn JointGroup>>,
    group: Option<SupervisedGroup>,
    retargeter: Retargeter,
    follower: PlanFollower,
    setup: ControlSetup,
    /// qpos index of every group joint.
    qpos_index: Vec<usize>,
    /// The retargeter's last whole pose (base and joints the group does not drive).
    qpos: Vec<f64>,
    period: Duration,
    last: Vec<f64>,
    last_retarget: Option<Duration>,
    partner_seen: Option<Duration>,
    partner: Option<PartnerSnapshot>,
    gain_updates: Option<GainSlot>,
    limit_updates: Option<LimitsSlot>,
    /// `symoflow run --record`: what to record, and what was recorded last.
    recorder: Option<crate::record::Recorder>,
    recorded_plan: Option<u64>,
    recorded_state: Option<(ControlState, bool)>,
    recorded_latch: Option<(bool, u64, Vec<String>)>,
    /// Whether the last tick sent a command (what is recorded, and what replay compares).
    sent_last_tick: bool,
    pub stats: ControlStats,
}

impl std::fmt::Debug for ControlCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlCore")
            .field("joints", &self.stats.joints)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl ControlCore {
    /// Maps the group's joints onto the model; nothing is sent yet.
    pub fn new(
        group: Box<dyn JointGroup>,
        retargeter: Retargeter,
        setup: ControlSetup,
    ) -> Result<Self, ControlError> {
        let model = retargeter.model();
        let mut qpos_index = Vec::new();
        for name in group.joint_names() {
            let id = model
                .joint_id(name)
                .ok_or_else(|| ControlError::UnknownJoint {
                    joint: name.clone(),
                })?;
            qpos_index.push(model.joints()[id].qpos_adr);
        }
        if setup.limits.joints != group.joint_names() {
            return Err(ControlError::Supervisor(SupervisorError::Joints {
                limits: setup.limits.joints.clone(),
                group: group.joint_names().to_vec(),
            }));
        }
        let n = qpos_index.len();
        let stats = ControlStats {
            rate_hz: setup.rate_hz,
            joints: group.joint_names().to_vec(),
            min_rad: vec![f64::INFINITY; n],
            max_rad: vec![f64::NEG_INFINITY; n],
            travel_rad: vec![0.0; n],
            ..Default::default()
        };
        Ok(Self {
            pending: Some(group),
            group: None,
            qpos: model.qpos0().to_vec(),
            follower: PlanFollower::new(setup.crossfade),
            period: Duration::from_secs_f64(1.0 / setup.rate_hz),
            retargeter,
            setup,
            qpos_index,
            last: Vec::new(),
            last_retarget: None,
            partner_seen: None,
            partner: None,
            gain_updates: None,
            limit_updates: None,
            recorder: None,
            recorded_plan: None,
            recorded_state: None,
            recorded_latch: None,
            sent_last_tick: false,
            stats,
        })
    }

    /// Takes gain overrides from `slot` (the daemon's reload puts them there).
    pub fn with_gain_updates(mut self, slot: GainSlot) -> Self {
        self.gain_updates = Some(slot);
        self
    }

    /// Takes new safety limits from `slot` (the daemon's reload puts them there).
    pub fn with_limit_updates(mut self, slot: LimitsSlot) -> Self {
        self.limit_updates = Some(slot);
        self
    }

    /// The supervisor, once started.
    pub fn supervisor(&self) -> Option<&crate::safety::Supervisor> {
        self.group.as_ref().map(|g| g.supervisor())
    }

    /// Pending gain override and limits, applied to the group (never blocks the tick: a slot
    /// being written is looked at again next tick).
    fn apply_updates(&mut self, now: Duration) {
        let Some(group) = self.group.as_mut() else {
            return;
        };
        if let Some(slot) = &self.limit_updates
            && let Some((limits, spec)) = slot.try_lock().ok().and_then(|mut g| g.take())
        {
            if let Some(r) = &self.recorder {
                r.replay(
                    now,
                    crate::record::ReplayInput::Limits {
                        safety: Box::new(spec),
                    },
                );
            }
            match group.set_limits(limits) {
                Ok(()) => tracing::info!("safety limits applied from the next command on"),
                Err(e) => {
                    self.stats.last_error = Some(format!("limits: {e}"));
                    tracing::error!(error = %e, "new safety limits refused: the running ones stay");
                }
            }
        }
        let Some(slot) = &self.gain_updates else {
            return;
        };
        let Some((kp, kd)) = slot.try_lock().ok().and_then(|mut g| g.take()) else {
            return;
        };
        if let Some(r) = &self.recorder {
            r.replay(now, crate::record::ReplayInput::Gains { kp, kd });
        }
        match group.set_gain_override(kp, kd) {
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
        let Some(group) = self.pending.take() else {
            return Ok(());
        };
        let supervised = SupervisedGroup::start(
            group,
            self.setup.limits.clone(),
            self.retargeter.model().clone(),
            self.setup.latch.clone(),
            self.period,
            self.setup.soft_start,
            // Upper-body mode plays on the fixed-base scene (as the retargeter's own
            // self-collision pairs assume).
            self.retargeter.mode() == symoflow_retarget::RetargetMode::UpperBody,
        )?;
        if let Some(r) = &self.recorder {
            r.replay(
                Duration::ZERO,
                crate::record::ReplayInput::Start {
                    state: supervised.measured().clone(),
                },
            );
        }
        let measured = supervised.measured().positions_rad.clone();
        for (k, &adr) in self.qpos_index.iter().enumerate() {
            self.qpos[adr] = measured[k];
        }
        self.group = Some(supervised);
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

    /// Records every command, measured state, plan taken and state change to `recorder`.
    pub fn with_recorder(mut self, recorder: crate::record::Recorder) -> Self {
        self.recorder = Some(recorder);
        self
    }

    /// The target from the plan at `now`, in group order (None: no plan yet).
    fn plan_target(&mut self, now: Duration) -> Option<Vec<f64>> {
        if let Some(p) = self.setup.plans.try_latest() {
            if let Some(r) = &self.recorder
                && self.recorded_plan != Some(p.id)
            {
                self.recorded_plan = Some(p.id);
                r.replay(now, crate::record::ReplayInput::PlanTaken { id: p.id });
            }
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
            Ok(q) => {
                if q.len() == self.qpos.len() {
                    self.qpos.copy_from_slice(&q);
                }
                Some(self.qpos_index.iter().map(|&i| q[i]).collect())
            }
            Err(e) => {
                self.stats.retarget_errors += 1;
                self.stats.last_error = Some(format!("retarget: {e}"));
                None
            }
        }
    }

    /// Takes the newest partner frame, as a body in the robot frame, when a new one came.
    fn update_partner(&mut self, now: Duration) {
        let frame = self.setup.partner.try_lock().ok().and_then(|g| *g);
        if let Some(f) = frame
            && self.partner_seen != Some(f.receive_time)
        {
            self.partner_seen = Some(f.receive_time);
            if let Some(r) = &self.recorder {
                r.replay(
                    now,
                    crate::record::ReplayInput::PartnerTaken {
                        receive_ns: duration_ns(f.receive_time),
                        positions: Box::new(f.positions),
                    },
                );
            }
            let radii = self
                .group
                .as_ref()
                .map(|g| g.supervisor().limits().partner_radii);
            if let Some(body) =
                radii.and_then(|r| crate::safety::PartnerBody::from_model_frame(&f.positions, &r))
            {
                self.partner = Some(PartnerSnapshot {
                    receive_time: f.receive_time,
                    body,
                });
            }
        }
    }

    /// The latch as this tick finds it (a pending SIGUSR1 tripped first), recorded when it
    /// changed: what an e-stop or reset from outside did, for `symoflow replay`.
    fn record_latch(&mut self, now: Duration) {
        let Some(r) = &self.recorder else {
            return;
        };
        let latch = &self.setup.latch;
        latch.poll_signal();
        let s = latch.state();
        let key = (s.latched, latch.generation(), s.present.clone());
        if self.recorded_latch.as_ref() != Some(&key) {
            r.replay(
                now,
                crate::record::ReplayInput::Latch {
                    latched: s.latched,
                    generation: key.1,
                    reasons: s.reasons,
                    present: s.present,
                },
            );
            self.recorded_latch = Some(key);
        }
    }

    /// One tick at `now`.
    pub fn tick(&mut self, now: Duration) -> Result<(), DriverError> {
        self.record_latch(now);
        self.apply_updates(now);
        let target = self.plan_target(now);
        let starved_for = self.follower.starved_for(now);
        self.update_partner(now);
        let Some(group) = self.group.as_mut() else {
            return Err(DriverError::Config {
                key: "control".into(),
                message: "tick before start".into(),
            });
        };
        let sent = group.tick(
            now,
            target.as_deref(),
            &self.qpos,
            self.partner.as_ref(),
            starved_for,
        );
        let sup = group.supervisor();
        self.stats.range_clamps = sup.count(Intervention::RangeClamp).ticks;
        self.stats.step_limits =
            sup.count(Intervention::StepLimit).ticks + sup.count(Intervention::VelocityLimit).ticks;
        self.stats.non_finite_targets = sup.count(Intervention::NonFiniteTarget).ticks;
        self.stats.state = match sup.state() {
            SafetyState::Holding => ControlState::Holding,
            SafetyState::SoftStart => ControlState::SoftStart,
            SafetyState::Following if starved_for.is_some() => ControlState::Starved,
            SafetyState::Following => ControlState::Following,
            SafetyState::PartnerHold => ControlState::PartnerHold,
            SafetyState::OverrunHold => ControlState::OverrunHold,
            SafetyState::Latched => ControlState::Latched,
        };
        let sent = match sent {
            Ok(s) => s,
            Err(e) => {
                self.fault(&e);
                return Err(e);
            }
        };
        let sent_now = sent.is_some();
        self.sent_last_tick = sent_now;
        if let Some(target) = sent {
            for (i, v) in target.iter().enumerate() {
                self.stats.travel_rad[i] += (v - self.last[i]).abs();
                self.stats.min_rad[i] = self.stats.min_rad[i].min(*v);
                self.stats.max_rad[i] = self.stats.max_rad[i].max(*v);
            }
            self.last = target.clone();
            self.stats.commanded_rad = target;
        }
        if let Some(g) = &self.group {
            self.stats.measured_rad = g.measured().positions_rad.clone();
        }
        self.record(now, sent_now);
        self.stats.ticks += 1;
        Ok(())
    }

    /// The command the last tick sent (positions and the velocity feed-forward, group order),
    /// if it sent one.
    pub fn sent_last_tick(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let g = self.group.as_ref()?;
        self.sent_last_tick
            .then(|| (self.last.clone(), g.supervisor().last_velocity().to_vec()))
    }

    /// This tick's command (when one was sent), the measured state, and the control state and
    /// latch when they changed.
    fn record(&mut self, now: Duration, sent: bool) {
        let (Some(r), Some(g)) = (&self.recorder, &self.group) else {
            return;
        };
        if sent {
            r.command(now, &self.last, g.supervisor().last_velocity());
        }
        r.measured(now, g.measured());
        let latched = g.supervisor().latch().is_latched();
        if self.recorded_state != Some((self.stats.state, latched)) {
            self.recorded_state = Some((self.stats.state, latched));
            r.event(
                now,
                "state",
                serde_json::json!({"control": self.stats.state, "latched": latched,
                                   "latch": g.supervisor().latch().state()}),
            );
        }
    }

    fn fault(&mut self, e: &DriverError) {
        self.stats.driver_errors += 1;
        self.stats.last_error = Some(e.to_string());
        self.stats.state = ControlState::Faulted;
        tracing::error!(error = %e, "driver fault: the group is in its stop action");
    }

    /// The stats with the supervisor's counters and the latch filled in: what is published
    /// (a few times a second, not every tick: they hold maps and a lock).
    pub fn snapshot(&self) -> ControlStats {
        let mut s = self.stats.clone();
        if let Some(sup) = self.supervisor() {
            s.safety = sup.stats();
            s.latch = sup.latch().state();
        }
        s
    }

    /// Performs the stop action.
    pub fn stop(&mut self) {
        if self.stats.state == ControlState::Faulted {
            return;
        }
        if let Some(g) = self.group.as_mut()
            && let Err(e) = g.stop()
        {
            self.stats.driver_errors += 1;
            self.stats.last_error = Some(e.to_string());
            tracing::error!(error = %e, "stopping the driver failed");
        }
        self.stats.state = ControlState::Stopped;
    }

    /// Puts the calling thread (the control loop's) under SCHED_FIFO at `priority`; a refusal
    /// is logged and kept in the stats (the loop then runs at normal priority).
    pub fn set_realtime(&mut self, priority: u8) {
        use thread_priority::{
            RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue,
            ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
        };
        let result = ThreadPriorityValue::try_from(priority)
            .map_err(|e| e.to_string())
            .and_then(|v| {
                set_thread_priority_and_policy(
                    thread_native_id(),
                    ThreadPriority::Crossplatform(v),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                )
                .map_err(|e| format!("{e:?}"))
            });
        match result {
            Ok(()) => {
                self.stats.realtime_priority = Some(priority);
                tracing::info!(priority, "control thread under SCHED_FIFO");
            }
            Err(e) => {
                let e = format!(
                    "SCHED_FIFO priority {priority} refused ({e}): needs CAP_SYS_NICE or an \
                     rtprio limit; running at normal priority"
                );
                tracing::warn!("{e}");
                self.stats.realtime_error = Some(e);
            }
        }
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
                *s = self.snapshot();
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
            *s = self.snapshot();
        }
        result
    }
}
