//! The supervisor: pure logic between the plan and the driver group. Each tick it takes the
//! proposed targets, the measured state, the partner's body and the time, and returns what the
//! group does (send safe targets, perform a stop action, enable, or nothing), plus counted
//! interventions.
//!
//! Order of the per-joint limits (a later one never undoes an earlier one; where two cannot
//! both hold, the earlier wins and the later is counted as overridden): the position range
//! inside its margin -> yielding on over-effort -> the distance from the measured position ->
//! the largest step a tick -> the speed (scaled by the separation from the partner) -> the
//! acceleration -> the jerk. Then the geometric rules on the whole pose: the end-effector
//! workspace box, the protective separation from the partner's body, and the distance between
//! the robot's own collision geoms (the pairs MuJoCo collides that the group's joints move:
//! the joint limits above move each joint on its own, so the pose they leave can bring a hand
//! into a hip that the retargeter's target kept clear of it). A pose that breaks
//! them is cut back along the step from the last command to the largest fraction that keeps
//! them (bisection); where the last command already broke one (the partner walked in), the new
//! one may not make it worse.
//!
//! Speed and separation monitoring (ISO/TS 15066): the speed limit of every joint is scaled
//! by `(d - min_m) / (slow_m - min_m)` clamped to 0..1, `d` the smallest distance between a
//! robot collision geom and a partner capsule that is not an allowed contact; within
//! `slow_m` of an allowed contact the scale is at most that contact's `speed_scale`. Braking
//! to a lower speed limit may exceed the acceleration limit (a protective stop), and is
//! counted as `braking`.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use symoflow_drivers::{JointState, StopAction};
use symoflow_retarget::{LinkShapes, PairDistance, PlacedGeom, RobotModel, SelfCollision};

use super::body::{PartnerBody, Separation, separation};
use super::latch::SafetyLatch;
use super::limits::SafetyLimits;

/// Bisection steps of the geometric cut-back: 1/256 of the step.
const CUT_BACK_ITERATIONS: usize = 8;
/// Tolerance of the geometric rules, m.
const GEOMETRY_TOLERANCE_M: f64 = 1e-9;
/// Self-collision pairs are measured this far beyond their limit (m); farther ones read as
/// clear.
const SELF_COLLISION_WITHIN_M: f64 = 0.10;

/// The geometric figures of one pose.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    /// How far the workspace frames are outside the box, m (summed).
    outside: f64,
    separation: Separation,
    /// The robot's smallest distance to itself, m (INFINITY: none measured).
    self_min: f64,
    /// Its two bodies.
    self_closest: Option<(usize, usize)>,
}

impl Geometry {
    /// No geometric rule in force.
    const NONE: Geometry = Geometry {
        outside: 0.0,
        separation: Separation::FAR,
        self_min: f64::INFINITY,
        self_closest: None,
    };
}

/// The last command's figures a step is measured against.
#[derive(Debug, Clone, Copy)]
struct Here {
    separation_m: f64,
    outside_m: f64,
    self_m: f64,
}

/// Which geometric rules a pose keeps.
#[derive(Debug, Clone, Copy, Default)]
struct RulesKept {
    workspace: bool,
    separation: bool,
    self_collision: bool,
}

impl RulesKept {
    fn all(self) -> bool {
        self.workspace && self.separation && self.self_collision
    }
}
/// An intervention that stays inactive this long ends its episode (one that flickers on and
/// off from tick to tick is one episode, logged once).
pub const EPISODE_GAP: Duration = Duration::from_secs(1);

/// The newest partner frame the control loop has.
#[derive(Debug, Clone, PartialEq)]
pub struct PartnerSnapshot {
    /// When its source frame arrived (the daemon's clock).
    pub receive_time: Duration,
    pub body: PartnerBody,
}

/// What the group does this tick.
#[derive(Debug, Clone, PartialEq)]
pub enum GroupAction {
    /// Send these targets (group order, rad).
    Send(Vec<f64>),
    /// Perform this stop action.
    Stop(StopAction),
    /// Torque back on at the measured pose (after a reset from damp / disable).
    Enable(Vec<f64>),
    /// Send nothing (latched in damp or disable); the state is still read.
    Nothing,
}

/// Where the supervisor is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyState {
    /// No plan yet: holding the pose.
    #[default]
    Holding,
    /// Ramping from the held pose to the plan.
    SoftStart,
    /// Following the plan.
    Following,
    /// The partner's stream is stale: holding.
    PartnerHold,
    /// The plan has been starved too long (hops overrunning): holding.
    OverrunHold,
    /// Latched (e-stop or partner lost): the stop action; `symoflow reset` releases it.
    Latched,
}

/// One kind of intervention: ticks it was active, episodes (runs of consecutive ticks).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct InterventionCount {
    pub ticks: u64,
    pub episodes: u64,
}

/// How many kinds of intervention there are.
const INTERVENTIONS: usize = 17;

/// Interventions, each a bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Intervention {
    RangeClamp,
    EffortYield,
    DeviationLimit,
    StepLimit,
    VelocityLimit,
    AccelerationLimit,
    JerkLimit,
    Braking,
    NonFiniteTarget,
    SpeedScaled,
    ContactSpeed,
    SeparationCut,
    WorkspaceCut,
    SelfCollisionCut,
    PartnerHold,
    OverrunHold,
    Latched,
}

impl Intervention {
    pub const ALL: [Intervention; INTERVENTIONS] = [
        Self::RangeClamp,
        Self::EffortYield,
        Self::DeviationLimit,
        Self::StepLimit,
        Self::VelocityLimit,
        Self::AccelerationLimit,
        Self::JerkLimit,
        Self::Braking,
        Self::NonFiniteTarget,
        Self::SpeedScaled,
        Self::ContactSpeed,
        Self::SeparationCut,
        Self::WorkspaceCut,
        Self::SelfCollisionCut,
        Self::PartnerHold,
        Self::OverrunHold,
        Self::Latched,
    ];

    /// The counter's name in the status.
    pub fn name(self) -> &'static str {
        match self {
            Self::RangeClamp => "range_clamp",
            Self::EffortYield => "effort_yield",
            Self::DeviationLimit => "deviation_limit",
            Self::StepLimit => "step_limit",
            Self::VelocityLimit => "velocity_limit",
            Self::AccelerationLimit => "acceleration_limit",
            Self::JerkLimit => "jerk_limit",
            Self::Braking => "braking",
            Self::NonFiniteTarget => "non_finite_target",
            Self::SpeedScaled => "speed_scaled",
            Self::ContactSpeed => "contact_speed",
            Self::SeparationCut => "separation_cut",
            Self::WorkspaceCut => "workspace_cut",
            Self::SelfCollisionCut => "self_collision_cut",
            Self::PartnerHold => "partner_hold",
            Self::OverrunHold => "overrun_hold",
            Self::Latched => "latched",
        }
    }

    fn bit(self) -> u32 {
        1 << (self as u8)
    }
}

/// The supervisor's counters and figures, for the status.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SupervisorStats {
    pub state: SafetyState,
    /// By intervention name.
    pub interventions: BTreeMap<String, InterventionCount>,
    /// Speed scale of the last tick (1: full speed).
    pub speed_scale: f64,
    /// Separation of the last command from the partner, m (None: no partner seen, or none
    /// within range).
    pub separation_m: Option<f64>,
    /// Smallest separation over the run, m.
    pub min_separation_m: Option<f64>,
    /// The closest pair of the last tick: `robot body <-> partner joint`.
    pub closest: Option<String>,
    /// Smallest distance between two of the robot's own collision geoms in the last command,
    /// m (None: the check is off, or no pair within 10 cm of its limit).
    pub self_distance_m: Option<f64>,
    /// Smallest over the run, m.
    pub min_self_distance_m: Option<f64>,
    /// The closest pair of the last command: `body <-> body`.
    pub closest_self: Option<String>,
    /// Age of the newest partner frame, ms.
    pub partner_age_ms: Option<f64>,
    /// Last tick's supervisor time, us.
    pub last_cost_us: f64,
}

/// The per-tick input.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    pub now: Duration,
    /// The plan's targets at now (group order, rad), None before the first plan.
    pub proposed: Option<&'a [f64]>,
    /// The whole model pose the targets belong to (the base and the joints the group does not
    /// drive); the group's entries are replaced by the supervisor's candidates.
    pub qpos: &'a [f64],
    pub measured: &'a JointState,
    pub partner: Option<&'a PartnerSnapshot>,
    /// How long the plan has been starved (past its end), None when it is not.
    pub starved_for: Option<Duration>,
}

/// The supervisor of one robot.
#[derive(Debug)]
pub struct Supervisor {
    limits: Arc<SafetyLimits>,
    model: RobotModel,
    shapes: LinkShapes,
    /// qpos address of each group joint.
    qpos_index: Vec<usize>,
    latch: Arc<SafetyLatch>,
    period_s: f64,
    soft_start: Duration,
    state: SafetyState,
    last: Vec<f64>,
    last_vel: Vec<f64>,
    last_acc: Vec<f64>,
    ramp_from: Option<(Vec<f64>, Duration)>,
    latched_action: Option<StopAction>,
    latched_pose: Vec<f64>,
    partner_seen: bool,
    /// Whether the latch holds the `partner lost` cause (changed only on a transition).
    partner_lost: bool,
    active: u32,
    /// Per intervention: the last tick it was active, while its episode lasts.
    episode_last: [Option<Duration>; INTERVENTIONS],
    counts: [InterventionCount; INTERVENTIONS],
    placed: Vec<PlacedGeom>,
    /// The robot's own collision pairs that the group's joints move (checked while the limits
    /// ask for it).
    self_collision: SelfCollision,
    self_pairs: Vec<PairDistance>,
    qpos_buf: Vec<f64>,
    /// The figures of the last tick; the intervention counts are in `counts` (see `stats`).
    figures: SupervisorStats,
}

/// The supervisor could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    #[error("safety limits are for joints {limits:?}, the group drives {group:?}")]
    Joints {
        limits: Vec<String>,
        group: Vec<String>,
    },
    #[error("joint `{0}` is not a joint of the robot model")]
    UnknownJoint(String),
}

impl Supervisor {
    /// A supervisor holding `start_pose` (the measured pose, group order). `fixed_base`: the
    /// robot's base is welded to the world (upper-body mode's scene), which decides MuJoCo's
    /// collision pairs of the base's children.
    pub fn new(
        limits: Arc<SafetyLimits>,
        model: RobotModel,
        latch: Arc<SafetyLatch>,
        period: Duration,
        soft_start: Duration,
        start_pose: &[f64],
        fixed_base: bool,
    ) -> Result<Self, SupervisorError> {
        let mut qpos_index = Vec::new();
        let mut moving = vec![false; model.nv()];
        for name in &limits.joints {
            let id = model
                .joint_id(name)
                .ok_or_else(|| SupervisorError::UnknownJoint(name.clone()))?;
            let joint = &model.joints()[id];
            qpos_index.push(joint.qpos_adr);
            for d in joint.dof_adr..joint.dof_adr + joint.kind.nv() {
                moving[d] = true;
            }
        }
        let self_collision = SelfCollision::new(&model, fixed_base, &moving);
        if start_pose.len() != limits.joints.len() {
            return Err(SupervisorError::Joints {
                limits: limits.joints.clone(),
                group: vec![format!("{} positions", start_pose.len())],
            });
        }
        let n = start_pose.len();
        let shapes = LinkShapes::new(&model);
        Ok(Self {
            limits,
            shapes,
            qpos_buf: model.qpos0().to_vec(),
            model,
            qpos_index,
            latch,
            period_s: period.as_secs_f64(),
            soft_start,
            state: SafetyState::Holding,
            last: start_pose.to_vec(),
            last_vel: vec![0.0; n],
            last_acc: vec![0.0; n],
            ramp_from: None,
            latched_action: None,
            latched_pose: start_pose.to_vec(),
            partner_seen: false,
            partner_lost: false,
            active: 0,
            episode_last: [None; INTERVENTIONS],
            counts: [InterventionCount::default(); INTERVENTIONS],
            placed: Vec::new(),
            self_collision,
            self_pairs: Vec::new(),
            figures: SupervisorStats {
                speed_scale: 1.0,
                ..Default::default()
            },
        })
    }

    /// The limits in force.
    pub fn limits(&self) -> &Arc<SafetyLimits> {
        &self.limits
    }

    /// New limits (a reload); they apply from the next tick.
    pub fn set_limits(&mut self, limits: Arc<SafetyLimits>) -> Result<(), SupervisorError> {
        if limits.joints != self.limits.joints {
            return Err(SupervisorError::Joints {
                limits: limits.joints.clone(),
                group: self.limits.joints.clone(),
            });
        }
        self.limits = limits;
        Ok(())
    }

    /// Where it is.
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// The velocity of the last command (its change over the last tick, rad/s; zero while
    /// holding): sent with the positions as the drivers' velocity feed-forward.
    pub fn last_velocity(&self) -> &[f64] {
        &self.last_vel
    }

    /// The last command (group order).
    pub fn last_command(&self) -> &[f64] {
        &self.last
    }

    /// The latch it obeys.
    pub fn latch(&self) -> &Arc<SafetyLatch> {
        &self.latch
    }

    /// The interventions of the last tick.
    pub fn last_interventions(&self) -> Vec<Intervention> {
        Intervention::ALL
            .into_iter()
            .filter(|k| self.active & k.bit() != 0)
            .collect()
    }

    /// The counters and figures, for the status: every intervention that has occurred, and
    /// the last tick's figures.
    pub fn stats(&self) -> SupervisorStats {
        let mut s = self.figures.clone();
        s.interventions = Intervention::ALL
            .into_iter()
            .map(|k| (k, self.counts[k as usize]))
            .filter(|(_, c)| c.ticks > 0)
            .map(|(k, c)| (k.name().to_string(), c))
            .collect();
        s
    }

    /// Counts of every intervention.
    pub fn count(&self, i: Intervention) -> InterventionCount {
        self.counts[i as usize]
    }

    /// One tick.
    pub fn step(&mut self, input: &TickInput<'_>) -> GroupAction {
        let started = std::time::Instant::now();
        let mut flags = 0u32;
        let action = self.decide(input, &mut flags);
        self.account(flags, input.now);
        self.figures.state = self.state;
        self.figures.last_cost_us = started.elapsed().as_secs_f64() * 1e6;
        action
    }

    fn decide(&mut self, input: &TickInput<'_>, flags: &mut u32) -> GroupAction {
        let lim = self.limits.clone();
        self.latch.poll_signal();
        // The partner watchdog.
        let age = input
            .partner
            .map(|p| input.now.saturating_sub(p.receive_time));
        if input.partner.is_some() {
            self.partner_seen = true;
        }
        self.figures.partner_age_ms = age.map(|a| a.as_secs_f64() * 1e3);
        let stale_ms = if self.partner_seen {
            age.map_or(f64::INFINITY, |a| a.as_secs_f64() * 1e3)
        } else {
            0.0
        };
        let lost = stale_ms > lim.disable_after_ms;
        if lost != self.partner_lost {
            self.partner_lost = lost;
            self.latch.set_cause("partner lost", lost);
        }
        // The latch.
        if self.latch.is_latched() {
            *flags |= Intervention::Latched.bit();
            let first = self.state != SafetyState::Latched;
            let action = if lost && first {
                lim.stale_action
            } else {
                self.latched_action.unwrap_or(lim.estop_action)
            };
            if first {
                self.state = SafetyState::Latched;
                self.latched_action = Some(action);
                self.latched_pose = input.measured.positions_rad.clone();
                if self.latched_pose.len() != self.last.len()
                    || self.latched_pose.iter().any(|v| !v.is_finite())
                {
                    self.latched_pose = self.last.clone();
                }
                self.hold_at(&self.latched_pose.clone());
                return GroupAction::Stop(action);
            }
            return match action {
                StopAction::Hold => GroupAction::Send(self.latched_pose.clone()),
                _ => GroupAction::Nothing,
            };
        }
        if self.state == SafetyState::Latched {
            // Released by a reset: torque back on where needed, then a soft start from the
            // measured pose.
            let pose = if input.measured.positions_rad.len() == self.last.len()
                && input.measured.positions_rad.iter().all(|v| v.is_finite())
            {
                input.measured.positions_rad.clone()
            } else {
                self.latched_pose.clone()
            };
            self.hold_at(&pose);
            self.ramp_from = None;
            self.state = SafetyState::Holding;
            let action = self.latched_action.take();
            if matches!(action, Some(StopAction::Damp | StopAction::DisableTorque)) {
                return GroupAction::Enable(pose);
            }
        }
        if stale_ms > lim.hold_after_ms {
            *flags |= Intervention::PartnerHold.bit();
            self.state = SafetyState::PartnerHold;
            self.ramp_from = None;
            return self.hold_last_flagged(flags);
        }
        if input
            .starved_for
            .is_some_and(|s| s.as_secs_f64() * 1e3 > lim.overrun_hold_after_ms)
        {
            *flags |= Intervention::OverrunHold.bit();
            self.state = SafetyState::OverrunHold;
            self.ramp_from = None;
            return self.hold_last_flagged(flags);
        }
        let Some(proposed) = input.proposed else {
            self.state = SafetyState::Holding;
            self.ramp_from = None;
            return self.hold_last_flagged(flags);
        };
        let n = self.last.len();
        let mut target: Vec<f64> = if proposed.len() != n || proposed.iter().any(|v| !v.is_finite())
        {
            *flags |= Intervention::NonFiniteTarget.bit();
            self.last.clone()
        } else {
            proposed.to_vec()
        };
        // Soft start from wherever the robot was held.
        let (from, since) = self
            .ramp_from
            .get_or_insert_with(|| (self.last.clone(), input.now));
        let e = input.now.saturating_sub(*since);
        if !self.soft_start.is_zero() && e < self.soft_start {
            self.state = SafetyState::SoftStart;
            let s = e.as_secs_f64() / self.soft_start.as_secs_f64();
            let w = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
            for (t, a) in target.iter_mut().zip(from.iter()) {
                *t = a + (*t - a) * w;
            }
        } else {
            self.state = SafetyState::Following;
        }
        // Speed scale from the separation of the present command (and its workspace figure,
        // from the same kinematics).
        let partner = input.partner.filter(|_| lim.separation_enabled);
        let geometric =
            partner.is_some() || lim.workspace.is_some() || lim.self_collision_min_m.is_some();
        let last = self.last.clone();
        let here_geometry = if geometric {
            // Kinematics that fail (not finite) read as touching: no speed.
            self.geometry(input.qpos, &last, partner, lim.slow_separation_m)
                .unwrap_or(Geometry {
                    outside: f64::INFINITY,
                    separation: Separation {
                        min_m: f64::NEG_INFINITY,
                        ..Separation::FAR
                    },
                    self_min: f64::NEG_INFINITY,
                    self_closest: None,
                })
        } else {
            Geometry::NONE
        };
        let (here_ws, here) = (here_geometry.outside, here_geometry.separation);
        self.figures.self_distance_m = here_geometry
            .self_min
            .is_finite()
            .then_some(here_geometry.self_min);
        if let Some(d) = self.figures.self_distance_m {
            let m = self.figures.min_self_distance_m.get_or_insert(d);
            *m = m.min(d);
        }
        self.figures.closest_self = here_geometry.self_closest.map(|(a, b)| {
            let bodies = self.model.bodies();
            format!("{} <-> {}", bodies[a].name, bodies[b].name)
        });
        let mut scale = ((here.min_m - lim.min_separation_m)
            / (lim.slow_separation_m - lim.min_separation_m))
            .clamp(0.0, 1.0);
        if scale < 1.0 {
            *flags |= Intervention::SpeedScaled.bit();
        }
        if here.contact_m < lim.slow_separation_m && here.contact_speed_scale < scale {
            scale = here.contact_speed_scale;
            *flags |= Intervention::ContactSpeed.bit();
        }
        self.figures.speed_scale = scale;
        self.figures.separation_m = here.min_m.is_finite().then_some(here.min_m);
        if let Some(d) = self.figures.separation_m {
            let m = self.figures.min_separation_m.get_or_insert(d);
            *m = m.min(d);
        }
        self.figures.closest = here.closest.map(|(b, j)| {
            format!(
                "{} <-> {}",
                self.model.bodies()[b].name,
                symoflow_motion::skeleton::JOINT_NAMES[j]
            )
        });
        let limited = self.limit_joints(&target, input.measured, scale, flags);
        // The geometric rules, along the step from the last command.
        let safe = if geometric {
            let here = Here {
                separation_m: here.min_m,
                outside_m: here_ws,
                self_m: here_geometry.self_min,
            };
            self.cut_back(input.qpos, &last, &limited, partner, &here, flags)
        } else {
            limited
        };
        self.commit(safe.clone());
        GroupAction::Send(safe)
    }

    /// Holds the last command (velocity 0): a stop at once, counted as braking when the
    /// robot was moving.
    fn hold_last_flagged(&mut self, flags: &mut u32) -> GroupAction {
        if self.last_vel.iter().any(|v| *v != 0.0) {
            *flags |= Intervention::Braking.bit();
        }
        self.hold_last()
    }

    /// Holds the last command (velocity 0).
    fn hold_last(&mut self) -> GroupAction {
        let last = self.last.clone();
        self.hold_at(&last);
        GroupAction::Send(last)
    }

    fn hold_at(&mut self, pose: &[f64]) {
        self.last = pose.to_vec();
        self.last_vel.iter_mut().for_each(|v| *v = 0.0);
        self.last_acc.iter_mut().for_each(|v| *v = 0.0);
    }

    fn commit(&mut self, q: Vec<f64>) {
        let dt = self.period_s;
        for i in 0..q.len() {
            let v = (q[i] - self.last[i]) / dt;
            self.last_acc[i] = (v - self.last_vel[i]) / dt;
            self.last_vel[i] = v;
        }
        self.last = q;
    }

    /// The per-joint limits, in their order of precedence.
    fn limit_joints(
        &self,
        target: &[f64],
        measured: &JointState,
        scale: f64,
        flags: &mut u32,
    ) -> Vec<f64> {
        let dt = self.period_s;
        let lim = &self.limits;
        let mut out = Vec::with_capacity(target.len());
        for i in 0..target.len() {
            let l = &lim.per_joint[i];
            let prev = self.last[i];
            let meas = measured
                .positions_rad
                .get(i)
                .copied()
                .filter(|v| v.is_finite());
            let mut iv = Interval::new(l.lo_rad, l.hi_rad);
            let mut apply = |iv: &mut Interval, other: Interval, kind: Intervention| {
                if !other.contains(target[i]) || !iv.overlaps(&other) {
                    *flags |= kind.bit();
                }
                *iv = iv.restrict(&other);
            };
            if let (Some(e), Some(m)) = (l.effort_nm, meas) {
                let effort = measured.efforts_nm.get(i).copied().unwrap_or(0.0);
                if !effort.is_finite() || effort.abs() > e {
                    apply(&mut iv, Interval::new(m, m), Intervention::EffortYield);
                }
            }
            if let Some(m) = meas {
                apply(
                    &mut iv,
                    Interval::around(m, l.max_deviation_rad),
                    Intervention::DeviationLimit,
                );
            }
            apply(
                &mut iv,
                Interval::around(prev, l.max_step_rad),
                Intervention::StepLimit,
            );
            let vmax = l.velocity_rad_s * scale;
            apply(
                &mut iv,
                Interval::around(prev, vmax * dt),
                Intervention::VelocityLimit,
            );
            // Acceleration: v_new within a * dt of v_prev. Where the speed limit leaves no
            // room (it fell below the present speed), braking takes precedence.
            let v0 = self.last_vel[i];
            let acc = Interval::new(
                prev + (v0 - l.acceleration_rad_s2 * dt) * dt,
                prev + (v0 + l.acceleration_rad_s2 * dt) * dt,
            );
            if iv.overlaps(&acc) {
                apply(&mut iv, acc, Intervention::AccelerationLimit);
                if let Some(j) = l.jerk_rad_s3 {
                    let a0 = self.last_acc[i];
                    let jerk = Interval::new(
                        prev + (v0 + (a0 - j * dt) * dt) * dt,
                        prev + (v0 + (a0 + j * dt) * dt) * dt,
                    );
                    // The speed limit leaves no room for a smooth stop: braking again.
                    let braking = !iv.overlaps(&jerk);
                    apply(&mut iv, jerk, Intervention::JerkLimit);
                    if braking {
                        *flags |= Intervention::Braking.bit();
                    }
                }
            } else {
                *flags |= Intervention::Braking.bit();
                iv = iv.restrict(&acc);
            }
            let q = iv.clamp(target[i]);
            if target[i] < l.lo_rad || target[i] > l.hi_rad {
                *flags |= Intervention::RangeClamp.bit();
            }
            out.push(q);
        }
        out
    }

    /// The geometric figures of the group pose `q` within the model pose `qpos`, from one
    /// forward kinematics: how far the workspace frames are outside the box (m, summed; 0
    /// inside), the separation from `partner` measured within `within` (`FAR` without a
    /// partner), and the robot's smallest distance to itself measured within 10 cm of its
    /// limit (INFINITY beyond, or with the check off). None when the kinematics fail.
    fn geometry(
        &mut self,
        qpos: &[f64],
        q: &[f64],
        partner: Option<&PartnerSnapshot>,
        within: f64,
    ) -> Option<Geometry> {
        if qpos.len() == self.qpos_buf.len() {
            self.qpos_buf.copy_from_slice(qpos);
        }
        for (k, &adr) in self.qpos_index.iter().enumerate() {
            self.qpos_buf[adr] = q[k];
        }
        let fk = self.model.forward(&self.qpos_buf).ok()?;
        let mut outside = 0.0;
        if let Some(ws) = &self.limits.workspace {
            for f in &ws.frame_refs {
                if let Some(p) = fk.frame(*f) {
                    for k in 0..3 {
                        outside +=
                            (ws.min_m[k] - p.pos[k]).max(0.0) + (p.pos[k] - ws.max_m[k]).max(0.0);
                    }
                }
            }
        }
        let separation = match partner {
            Some(p) => {
                self.shapes.place(&fk, &mut self.placed);
                separation(&self.placed, &p.body, &self.limits.allowed_contacts, within)
            }
            None => Separation::FAR,
        };
        let (mut self_min, mut self_closest) = (f64::INFINITY, None);
        if let Some(limit) = self.limits.self_collision_min_m {
            self.self_pairs.clear();
            self.self_collision
                .near(&fk, limit + SELF_COLLISION_WITHIN_M, &mut self.self_pairs);
            for d in &self.self_pairs {
                // A distance that is not a number reads as touching, like failed kinematics.
                let dist = if d.distance.is_nan() {
                    f64::NEG_INFINITY
                } else {
                    d.distance
                };
                if dist < self_min {
                    self_min = dist;
                    self_closest = Some(d.bodies);
                }
            }
        }
        Some(Geometry {
            outside,
            separation,
            self_min,
            self_closest,
        })
    }

    /// Which geometric rules `q` keeps relative to the last command's figures `here` (a rule
    /// the last command broke may not get worse).
    fn geometry_ok(
        &mut self,
        qpos: &[f64],
        q: &[f64],
        partner: Option<&PartnerSnapshot>,
        here: &Here,
    ) -> RulesKept {
        let floor = self.limits.min_separation_m.min(here.separation_m);
        let self_floor = self.limits.self_collision_min_m.map(|m| m.min(here.self_m));
        match self.geometry(qpos, q, partner, floor + 0.01) {
            None => RulesKept::default(),
            Some(g) => RulesKept {
                workspace: g.outside <= here.outside_m + GEOMETRY_TOLERANCE_M,
                separation: partner.is_none() || g.separation.min_m >= floor - GEOMETRY_TOLERANCE_M,
                self_collision: self_floor.is_none_or(|f| g.self_min >= f - GEOMETRY_TOLERANCE_M),
            },
        }
    }

    /// The largest fraction of the step from `last` to `limited` that keeps the geometric
    /// rules (bisection); all of it when the whole step does.
    fn cut_back(
        &mut self,
        qpos: &[f64],
        last: &[f64],
        limited: &[f64],
        partner: Option<&PartnerSnapshot>,
        here: &Here,
        flags: &mut u32,
    ) -> Vec<f64> {
        let kept = self.geometry_ok(qpos, limited, partner, here);
        if kept.all() {
            return limited.to_vec();
        }
        if !kept.workspace {
            *flags |= Intervention::WorkspaceCut.bit();
        }
        if !kept.separation {
            *flags |= Intervention::SeparationCut.bit();
        }
        if !kept.self_collision {
            *flags |= Intervention::SelfCollisionCut.bit();
        }
        let lerp = |a: f64| -> Vec<f64> {
            last.iter()
                .zip(limited)
                .map(|(p, q)| p + (q - p) * a)
                .collect()
        };
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..CUT_BACK_ITERATIONS {
            let mid = 0.5 * (lo + hi);
            if self.geometry_ok(qpos, &lerp(mid), partner, here).all() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        if lo < 1.0 {
            // Cut back along the step: slower than the plan asked, possibly harder than the
            // acceleration limit.
            *flags |= Intervention::Braking.bit();
        }
        lerp(lo)
    }

    /// Episode bookkeeping: a counter per tick, a log line when an episode starts and one
    /// when it ends (after [`EPISODE_GAP`] without the intervention).
    fn account(&mut self, flags: u32, t: Duration) {
        for kind in Intervention::ALL {
            let bit = kind.bit();
            let now = flags & bit != 0;
            let last = &mut self.episode_last[kind as usize];
            let c = &mut self.counts[kind as usize];
            if now {
                c.ticks += 1;
                if last.is_none() {
                    c.episodes += 1;
                    tracing::warn!(
                        intervention = kind.name(),
                        speed_scale = self.figures.speed_scale,
                        separation_m = self.figures.separation_m,
                        closest = self.figures.closest.as_deref(),
                        "safety intervention started"
                    );
                }
                *last = Some(t);
            } else if let Some(l) = *last
                && t.saturating_sub(l) >= EPISODE_GAP
            {
                *last = None;
                tracing::info!(
                    intervention = kind.name(),
                    ticks = c.ticks,
                    "safety intervention ended"
                );
            }
        }
        self.active = flags;
    }
}

/// A closed interval of positions.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Interval {
    lo: f64,
    hi: f64,
}

impl Interval {
    fn new(a: f64, b: f64) -> Self {
        Self {
            lo: a.min(b),
            hi: a.max(b),
        }
    }

    fn around(c: f64, r: f64) -> Self {
        Self::new(c - r.abs(), c + r.abs())
    }

    fn contains(&self, v: f64) -> bool {
        (self.lo..=self.hi).contains(&v)
    }

    fn overlaps(&self, o: &Interval) -> bool {
        self.lo <= o.hi && o.lo <= self.hi
    }

    /// The part of `self` inside `o`; where they do not overlap, the point of `self` nearest
    /// `o` (`self` takes precedence).
    fn restrict(&self, o: &Interval) -> Interval {
        if self.overlaps(o) {
            Interval {
                lo: self.lo.max(o.lo),
                hi: self.hi.min(o.hi),
            }
        } else if o.hi < self.lo {
            Interval {
                lo: self.lo,
                hi: self.lo,
            }
        } else {
            Interval {
                lo: self.hi,
                hi: self.hi,
            }
        }
    }

    fn clamp(&self, v: f64) -> f64 {
        v.clamp(self.lo, self.hi)
    }
}
