//! The supervisor under an injected clock on the g1 and op3 models: every limit, the separation
//! rule, the workspace box, and each transition of the watchdog, overrun and e-stop state
//! machines. The property tests run `PROPTEST_CASES` cases (64 by default here; the documented
//! long run in daemon/README.md uses 1 000 000).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use glam::Vec3;
use proptest::prelude::*;
use symoflow_daemon::paths;
use symoflow_daemon::robot::RobotFiles;
use symoflow_daemon::safety::body::separation;
use symoflow_daemon::safety::limits::DEFAULT_PARTNER_RADII_M;
use symoflow_daemon::safety::{
    GroupAction, Intervention, PartnerBody, PartnerSnapshot, SafetyLatch, SafetyLimits, SafetySpec,
    SafetyState, Supervisor, TickInput,
};
use symoflow_drivers::{JointState, StopAction};
use symoflow_motion::NUM_JOINTS;
use symoflow_retarget::{LinkShapes, RobotModel, SelfCollision};

const PERIOD: Duration = Duration::from_millis(10);

/// A supervisor on `name` at rest with the robot's default limits (or `config`'s), no soft
/// start, and what a tick needs: the rest pose, its model pose and a measured state there.
struct Fixture {
    limits: Arc<SafetyLimits>,
    latch: Arc<SafetyLatch>,
    s: Supervisor,
    rest: Vec<f64>,
    q0: Vec<f64>,
    m: JointState,
}

fn fixture(r: &Robot, config: &str) -> Fixture {
    let limits = r.limits(&toml::from_str(config).unwrap());
    let latch = SafetyLatch::new();
    let s = r.supervisor(&limits, &latch, Duration::ZERO);
    let rest = r.rest(&limits);
    Fixture {
        q0: r.qpos(&rest),
        m: measured(&rest),
        limits,
        latch,
        s,
        rest,
    }
}

struct Robot {
    files: RobotFiles,
    joints: Vec<String>,
    qpos_index: Vec<usize>,
}

fn robot(name: &str) -> Robot {
    let files = RobotFiles::load(&paths::robots_dir(), name).unwrap();
    let joints = files.joint_names();
    let qpos_index = joints
        .iter()
        .map(|j| files.model.joints()[files.model.joint_id(j).unwrap()].qpos_adr)
        .collect();
    Robot {
        files,
        joints,
        qpos_index,
    }
}

impl Robot {
    fn limits(&self, config: &SafetySpec) -> Arc<SafetyLimits> {
        Arc::new(self.files.safety_limits(&self.joints, config).unwrap())
    }

    /// The rest pose (qpos0) of the group joints, clamped into the limits.
    fn rest(&self, l: &SafetyLimits) -> Vec<f64> {
        self.qpos_index
            .iter()
            .zip(&l.per_joint)
            .map(|(&i, j)| self.files.model.qpos0()[i].clamp(j.lo_rad, j.hi_rad))
            .collect()
    }

    fn supervisor(
        &self,
        l: &Arc<SafetyLimits>,
        latch: &Arc<SafetyLatch>,
        soft_start: Duration,
    ) -> Supervisor {
        Supervisor::new(
            l.clone(),
            self.files.model.clone(),
            latch.clone(),
            PERIOD,
            soft_start,
            &self.rest(l),
            true,
        )
        .unwrap()
    }

    fn qpos(&self, q: &[f64]) -> Vec<f64> {
        let mut out = self.files.model.qpos0().to_vec();
        for (k, &i) in self.qpos_index.iter().enumerate() {
            out[i] = q[k];
        }
        out
    }
}

fn measured(q: &[f64]) -> JointState {
    JointState {
        positions_rad: q.to_vec(),
        velocities_rad_s: vec![0.0; q.len()],
        efforts_nm: vec![0.0; q.len()],
    }
}

/// The SMPL-22 rest pose standing on the floor, `x_m` ahead of the robot (robot frame), facing
/// it, shifted sideways by `y_m`.
fn partner_at(x_m: f32, y_m: f32) -> [Vec3; NUM_JOINTS] {
    // Model frame: robot +x is model +z, robot +y is model +x; turned to face the robot.
    symoflow_motion::skeleton::rest_positions_on_floor()
        .map(|p| Vec3::new(-p.x + y_m, p.y, -p.z + x_m))
}

fn snapshot(pos: &[Vec3; NUM_JOINTS], t: Duration) -> PartnerSnapshot {
    PartnerSnapshot {
        receive_time: t,
        body: PartnerBody::from_model_frame(pos, &DEFAULT_PARTNER_RADII_M).unwrap(),
    }
}

/// Separation of the group pose `q` from `partner`, as the supervisor measures it.
fn separation_of(
    r: &Robot,
    shapes: &LinkShapes,
    l: &SafetyLimits,
    q: &[f64],
    p: &PartnerSnapshot,
) -> f64 {
    let fk = r.files.model.forward(&r.qpos(q)).unwrap();
    let mut placed = Vec::new();
    shapes.place(&fk, &mut placed);
    separation(&placed, &p.body, &l.allowed_contacts, f64::INFINITY).min_m
}

/// The robot's self-collision pairs the group moves, as the supervisor keeps them (base fixed,
/// as in upper-body mode).
fn self_pairs(r: &Robot) -> SelfCollision {
    let model = &r.files.model;
    let mut moving = vec![false; model.nv()];
    for j in &r.joints {
        let joint = &model.joints()[model.joint_id(j).unwrap()];
        for d in joint.dof_adr..joint.dof_adr + joint.kind.nv() {
            moving[d] = true;
        }
    }
    SelfCollision::new(model, true, &moving)
}

/// The smallest distance between two of the robot's own geoms at the group pose `q`, m.
fn self_distance(r: &Robot, pairs: &SelfCollision, q: &[f64]) -> f64 {
    pairs.min_distance(&r.files.model.forward(&r.qpos(q)).unwrap())
}

fn workspace_violation(model: &RobotModel, r: &Robot, l: &SafetyLimits, q: &[f64]) -> f64 {
    let Some(ws) = &l.workspace else { return 0.0 };
    let fk = model.forward(&r.qpos(q)).unwrap();
    let mut v = 0.0;
    for f in &ws.frame_refs {
        let p = fk.frame(*f).unwrap().pos;
        for k in 0..3 {
            v += (ws.min_m[k] - p[k]).max(0.0) + (p[k] - ws.max_m[k]).max(0.0);
        }
    }
    v
}

fn input<'a>(
    now: Duration,
    proposed: Option<&'a [f64]>,
    qpos: &'a [f64],
    measured: &'a JointState,
    partner: Option<&'a PartnerSnapshot>,
) -> TickInput<'a> {
    TickInput {
        now,
        proposed,
        qpos,
        measured,
        partner,
        starved_for: None,
    }
}

fn sent(a: &GroupAction) -> Vec<f64> {
    match a {
        GroupAction::Send(q) => q.clone(),
        other => panic!("expected Send, got {other:?}"),
    }
}

#[test]
fn the_robot_files_resolve_and_a_bad_override_names_its_key() {
    let r = robot("g1");
    let l = r.limits(&SafetySpec::default());
    assert_eq!(l.per_joint.len(), r.joints.len());
    let waist = r
        .joints
        .iter()
        .position(|j| j == "waist_yaw_joint")
        .unwrap();
    assert_eq!(
        l.per_joint[waist].velocity_rad_s, 1.5,
        "the robot file's joint value"
    );
    assert_eq!(
        l.per_joint[0].velocity_rad_s, 3.0,
        "the robot file's default"
    );
    assert!(l.workspace.is_some());
    assert_eq!(l.allowed_contacts.len(), 2);
    // The config replaces the defaults, and a joint's own value.
    let cfg: SafetySpec =
        toml::from_str("velocity_rad_s = 1.0\n[joints.waist_yaw_joint]\nvelocity_rad_s = 0.5\n")
            .unwrap();
    let l = r.limits(&cfg);
    assert_eq!(l.per_joint[0].velocity_rad_s, 1.0);
    assert_eq!(l.per_joint[waist].velocity_rad_s, 0.5);
    for (text, key) in [
        ("velocity_rad_s = -1.0", "safety.velocity_rad_s"),
        ("acceleration_rad_s2 = nan", "safety.acceleration_rad_s2"),
        (
            "[joints.elbow]\nvelocity_rad_s = 1.0",
            "safety.joints.elbow",
        ),
        (
            "[joints.waist_yaw_joint]\njerk_rad_s3 = inf",
            "safety.joints.waist_yaw_joint.jerk_rad_s3",
        ),
        (
            "[separation]\nmin_m = 0.5\nslow_m = 0.4",
            "safety.separation.slow_m",
        ),
        (
            "[workspace]\nframes = [\"left_foot_of_nobody\"]\nmin_m = [0,0,0]\nmax_m = [1,1,1]",
            "safety.workspace.frames",
        ),
        (
            "[[separation.allowed_contact]]\nrobot = \"pelvis\"\npartner = \"tail\"",
            "safety.separation.allowed_contact[0].partner",
        ),
        (
            "[watchdog]\nhold_after_ms = 500\ndisable_after_ms = 100",
            "safety.watchdog.disable_after_ms",
        ),
    ] {
        let cfg: SafetySpec = toml::from_str(text).unwrap();
        let e = r.files.safety_limits(&r.joints, &cfg).unwrap_err();
        assert_eq!(e.key, key, "{text}: {e}");
    }
    // Unknown keys are refused by the parser.
    assert!(toml::from_str::<SafetySpec>("velocity = 1.0").is_err());
}

#[test]
fn non_finite_and_out_of_range_targets_never_leave() {
    let r = robot("op3");
    let Fixture {
        limits: l,
        mut s,
        rest,
        q0,
        m,
        ..
    } = fixture(&r, "");
    let mut bad = rest.clone();
    bad[0] = f64::NAN;
    let out = sent(&s.step(&input(PERIOD, Some(&bad), &q0, &m, None)));
    assert_eq!(out, rest, "a NaN target holds the last command");
    assert!(
        s.last_interventions()
            .contains(&Intervention::NonFiniteTarget)
    );
    let far: Vec<f64> = rest.iter().map(|_| 1e9).collect();
    let out = sent(&s.step(&input(PERIOD * 2, Some(&far), &q0, &m, None)));
    for (i, (q, p)) in out.iter().zip(&rest).enumerate() {
        let j = &l.per_joint[i];
        assert!(q <= &j.hi_rad && q >= &j.lo_rad);
        assert!((q - p).abs() <= j.velocity_rad_s * 0.01 + 1e-12);
    }
    let v = s.last_interventions();
    assert!(v.contains(&Intervention::RangeClamp) && v.contains(&Intervention::VelocityLimit));
}

#[test]
fn over_effort_yields_to_the_measured_position() {
    let r = robot("g1");
    let Fixture {
        mut s,
        rest,
        q0,
        mut m,
        ..
    } = fixture(&r, "effort_nm = 5.0");
    m.positions_rad[3] += 0.004;
    m.efforts_nm[3] = 9.0;
    // Slow enough for every limit (0.02 rad/s, 2 rad/s^2).
    let target: Vec<f64> = rest.iter().map(|v| v + 0.0002).collect();
    let out = sent(&s.step(&input(PERIOD, Some(&target), &q0, &m, None)));
    assert_eq!(
        out[3], m.positions_rad[3],
        "the pushed joint goes where it was pushed"
    );
    assert!((out[2] - target[2]).abs() < 1e-12, "the others follow");
    assert!(s.last_interventions().contains(&Intervention::EffortYield));
}

#[test]
fn the_partner_watchdog_holds_then_damps_latched_and_a_reset_needs_the_partner_back() {
    let r = robot("op3");
    let Fixture {
        latch,
        mut s,
        rest,
        q0,
        m,
        ..
    } = fixture(&r, "");
    let partner = partner_at(1.5, 0.0);
    let target: Vec<f64> = rest.iter().map(|v| v + 0.003).collect();
    let mut now = PERIOD;
    let fresh = snapshot(&partner, now);
    sent(&s.step(&input(now, Some(&target), &q0, &m, Some(&fresh))));
    assert_eq!(s.state(), SafetyState::Following);
    // Stale past hold_after_ms (500): hold the last command, however the plan goes on.
    now = Duration::from_millis(520);
    let held = s.last_command().to_vec();
    let moved: Vec<f64> = rest.iter().map(|v| v + 0.2).collect();
    let out = sent(&s.step(&input(now, Some(&moved), &q0, &m, Some(&fresh))));
    assert_eq!(s.state(), SafetyState::PartnerHold);
    assert_eq!(out, held);
    // Past disable_after_ms (3000): the stale action (damp) once, latched, then nothing.
    now = Duration::from_millis(3020);
    let a = s.step(&input(now, Some(&moved), &q0, &m, Some(&fresh)));
    assert_eq!(a, GroupAction::Stop(StopAction::Damp));
    assert_eq!(s.state(), SafetyState::Latched);
    assert!(latch.is_latched());
    now += PERIOD;
    assert_eq!(
        s.step(&input(now, Some(&moved), &q0, &m, Some(&fresh))),
        GroupAction::Nothing
    );
    // A reset while the partner is still gone is refused.
    let e = latch.reset().unwrap_err();
    assert_eq!(e.causes, vec!["partner lost".to_string()]);
    // The partner comes back: the cause clears on the next tick, the reset is accepted, and
    // the group is enabled again at the measured pose, then soft-started.
    now += PERIOD;
    let back = snapshot(&partner, now);
    assert_eq!(
        s.step(&input(now, Some(&moved), &q0, &m, Some(&back))),
        GroupAction::Nothing
    );
    latch.reset().unwrap();
    now += PERIOD;
    let back = snapshot(&partner, now);
    assert_eq!(
        s.step(&input(now, Some(&moved), &q0, &m, Some(&back))),
        GroupAction::Enable(rest.clone())
    );
    now += PERIOD;
    let back = snapshot(&partner, now);
    sent(&s.step(&input(now, Some(&moved), &q0, &m, Some(&back))));
    assert_eq!(s.state(), SafetyState::Following);
    let c = s.count(Intervention::PartnerHold);
    assert_eq!(c.episodes, 1);
    assert!(c.ticks >= 1);
}

#[test]
fn the_e_stop_during_soft_start_holds_and_a_reset_soft_starts_from_the_measured_pose() {
    let r = robot("g1");
    let l = r.limits(&SafetySpec::default());
    let latch = SafetyLatch::new();
    let mut s = r.supervisor(&l, &latch, Duration::from_secs(1));
    let rest = r.rest(&l);
    let q0 = r.qpos(&rest);
    let m = measured(&rest);
    let target: Vec<f64> = rest.iter().map(|v| v + 0.3).collect();
    let mut now = Duration::ZERO;
    for _ in 0..20 {
        now += PERIOD;
        sent(&s.step(&input(now, Some(&target), &q0, &m, None)));
    }
    assert_eq!(s.state(), SafetyState::SoftStart);
    // SIGUSR1 sets the flag; the next tick latches and stops.
    latch
        .signal_flag()
        .store(true, std::sync::atomic::Ordering::SeqCst);
    now += PERIOD;
    let mid = measured(s.last_command());
    assert_eq!(
        s.step(&input(now, Some(&target), &q0, &mid, None)),
        GroupAction::Stop(StopAction::Hold)
    );
    assert_eq!(s.state(), SafetyState::Latched);
    // Latched in hold: the latched pose every tick, whatever the plan says.
    for _ in 0..5 {
        now += PERIOD;
        let out = sent(&s.step(&input(now, Some(&target), &q0, &mid, None)));
        assert_eq!(out, mid.positions_rad);
    }
    // A cause still present (a pressed zenoh e-stop) refuses the reset.
    latch.set_cause("zenoh e-stop pressed", true);
    assert!(latch.reset().is_err());
    now += PERIOD;
    sent(&s.step(&input(now, Some(&target), &q0, &mid, None)));
    assert_eq!(s.state(), SafetyState::Latched);
    latch.set_cause("zenoh e-stop pressed", false);
    latch.reset().unwrap();
    // Hold needs no re-enable: the soft start begins from the measured pose, slowly.
    now += PERIOD;
    let out = sent(&s.step(&input(now, Some(&target), &q0, &mid, None)));
    assert_eq!(s.state(), SafetyState::SoftStart);
    for (a, b) in out.iter().zip(&mid.positions_rad) {
        assert!(
            (a - b).abs() < 1e-3,
            "soft start from the measured pose: {a} vs {b}"
        );
    }
    let st = latch.state();
    assert_eq!((st.trips, st.resets, st.resets_refused), (1, 1, 1));
}

#[test]
fn an_overrun_holds_and_the_next_plan_resumes() {
    let r = robot("op3");
    let Fixture {
        mut s, rest, q0, m, ..
    } = fixture(&r, "");
    let target: Vec<f64> = rest.iter().map(|v| v + 0.01).collect();
    let mut i = input(PERIOD, Some(&target), &q0, &m, None);
    i.starved_for = Some(Duration::from_millis(900));
    sent(&s.step(&i));
    assert_eq!(
        s.state(),
        SafetyState::Following,
        "starved, under the limit"
    );
    let held = s.last_command().to_vec();
    i.now = PERIOD * 2;
    i.starved_for = Some(Duration::from_millis(1100));
    assert_eq!(sent(&s.step(&i)), held);
    assert_eq!(s.state(), SafetyState::OverrunHold);
    i.now = PERIOD * 3;
    i.starved_for = None;
    sent(&s.step(&i));
    assert_eq!(s.state(), SafetyState::Following);
    assert_eq!(s.count(Intervention::OverrunHold).episodes, 1);
}

#[test]
fn a_partner_walking_in_slows_then_stops_the_robot_short_of_the_separation() {
    let r = robot("g1");
    let l = r.limits(&SafetySpec::default());
    let shapes = LinkShapes::new(&r.files.model);
    let latch = SafetyLatch::new();
    let mut s = r.supervisor(&l, &latch, Duration::ZERO);
    let rest = r.rest(&l);
    // The plan reaches both arms forward (shoulder pitch negative on g1 lifts the arm ahead).
    let mut target = rest.clone();
    for (k, j) in r.joints.iter().enumerate() {
        if j.ends_with("shoulder_pitch_joint") {
            target[k] = -1.4;
        }
    }
    let mut now = Duration::ZERO;
    let mut scales = Vec::new();
    let mut last = rest.clone();
    let mut frozen_from = None;
    for k in 0..400 {
        now += PERIOD;
        // From 1.6 m to 0.3 m in 3 s, then standing there.
        let x = (1.6 - 1.3 * (k as f32 / 300.0)).max(0.3);
        let p = snapshot(&partner_at(x, -0.1), now);
        let q = r.qpos(&last);
        let m = measured(&last);
        let out = sent(&s.step(&input(now, Some(&target), &q, &m, Some(&p))));
        let d_prev = separation_of(&r, &shapes, &l, &last, &p);
        let d = separation_of(&r, &shapes, &l, &out, &p);
        assert!(
            d >= l.min_separation_m.min(d_prev) - 1e-9,
            "tick {k}: separation {d} from {d_prev}"
        );
        scales.push(s.stats().speed_scale);
        if out == last && frozen_from.is_none() && s.stats().speed_scale == 0.0 {
            frozen_from = Some(k);
        }
        last = out;
    }
    assert!(scales[0] == 1.0, "full speed while the partner is far");
    assert!(
        scales.iter().any(|&x| x > 0.0 && x < 1.0),
        "slowed down on the way"
    );
    assert!(frozen_from.is_some(), "stopped: {scales:?}");
    assert_eq!(*scales.last().unwrap(), 0.0);
    assert!(s.stats().min_separation_m.unwrap() < l.slow_separation_m);
    assert!(s.count(Intervention::SpeedScaled).ticks > 0);
}

#[test]
fn an_allowed_contact_is_left_out_of_the_separation_but_slows_the_robot() {
    let r = robot("g1");
    let l = r.limits(&SafetySpec::default());
    let none: SafetySpec = toml::from_str("[separation]\nallowed_contact = []\n").unwrap();
    let strict = r.limits(&none);
    assert_eq!(l.allowed_contacts.len(), 2);
    assert!(strict.allowed_contacts.is_empty());
    // The right arm reaches forward; the partner's right hand is 15 cm ahead of the robot's.
    let mut pose = r.rest(&l);
    let sho = r
        .joints
        .iter()
        .position(|j| j == "right_shoulder_pitch_joint")
        .unwrap();
    pose[sho] = -1.4;
    let q0 = r.qpos(&pose);
    let fk = r.files.model.forward(&q0).unwrap();
    let hand = fk
        .frame(r.files.model.frame("right_hand").unwrap())
        .unwrap()
        .pos;
    let mut p = partner_at(2.0, 0.0);
    let wrist = symoflow_motion::skeleton::joint_index("right_wrist").unwrap();
    let elbow = symoflow_motion::skeleton::joint_index("right_elbow").unwrap();
    // Model frame: x = robot y, y = robot z, z = robot x.
    let at = Vec3::new(hand.y as f32, hand.z as f32, hand.x as f32 + 0.15);
    p[wrist] = at;
    p[elbow] = at + Vec3::new(0.0, 0.0, 0.25);
    let snap = snapshot(&p, PERIOD);
    let shapes = LinkShapes::new(&r.files.model);
    let mut placed = Vec::new();
    shapes.place(&fk, &mut placed);
    let with = separation(&placed, &snap.body, &l.allowed_contacts, f64::INFINITY);
    let without = separation(&placed, &snap.body, &strict.allowed_contacts, f64::INFINITY);
    assert!(with.contact_m < l.min_separation_m, "{with:?}");
    assert!(with.min_m > with.contact_m, "{with:?}");
    assert_eq!(without.min_m, with.contact_m, "{without:?}");
    let m = measured(&pose);
    let target: Vec<f64> = pose.iter().map(|v| v + 0.02).collect();
    for (limits, contact) in [(&l, true), (&strict, false)] {
        let latch = SafetyLatch::new();
        let mut s = Supervisor::new(
            limits.clone(),
            r.files.model.clone(),
            latch,
            PERIOD,
            Duration::ZERO,
            &pose,
            true,
        )
        .unwrap();
        let out = sent(&s.step(&input(PERIOD, Some(&target), &q0, &m, Some(&snap))));
        let scale = s.stats().speed_scale;
        if contact {
            assert!(scale <= 0.3 + 1e-12 && scale > 0.0, "{scale}");
            assert!(out != pose, "moves, slowly");
        } else {
            assert_eq!(
                scale, 0.0,
                "the same hand is a separation stop without the rule"
            );
            assert_eq!(out, pose);
        }
        for (k, (a, b)) in out.iter().zip(&pose).enumerate() {
            assert!((a - b).abs() <= limits.per_joint[k].velocity_rad_s * scale * 0.01 + 1e-12);
        }
    }
}

#[test]
fn the_workspace_box_cuts_a_reach_out_of_it() {
    let r = robot("op3");
    let model = r.files.model.clone();
    let plain = r.limits(&SafetySpec::default());
    let rest = r.rest(&plain);
    let hand_at = |q: &[f64]| {
        let fk = model.forward(&r.qpos(q)).unwrap();
        fk.frame(model.frame("r_hand").unwrap()).unwrap().pos
    };
    // Whichever way the shoulder roll lifts the right hand.
    let roll = r.joints.iter().position(|j| j == "r_sho_roll").unwrap();
    let lifted = |sign: f64| {
        let mut q = rest.clone();
        q[roll] += sign * 0.5;
        hand_at(&q).z
    };
    let up = if lifted(1.0) > lifted(-1.0) {
        1.0
    } else {
        -1.0
    };
    // A box around the hand at rest, 5 cm of room above it.
    let h = hand_at(&rest);
    let cfg: SafetySpec = toml::from_str(&format!(
        "velocity_rad_s = 50.0\nacceleration_rad_s2 = 10000.0\nmax_step_rad = 1.0\n\
         [workspace]\nframes = [\"r_hand\"]\nmin_m = [{}, {}, {}]\nmax_m = [{}, {}, {}]\n",
        h.x - 0.3,
        h.y - 0.3,
        h.z - 0.3,
        h.x + 0.3,
        h.y + 0.3,
        h.z + 0.05
    ))
    .unwrap();
    let l = r.limits(&cfg);
    let latch = SafetyLatch::new();
    let mut s = r.supervisor(&l, &latch, Duration::ZERO);
    assert_eq!(workspace_violation(&model, &r, &l, &rest), 0.0);
    // Raise the arm: the hand would leave the box at the top.
    let mut target = rest.clone();
    let mut last = rest.clone();
    let mut cut = false;
    for k in 0..60 {
        target[roll] = rest[roll] + up * 0.03 * (k + 1) as f64;
        let q = r.qpos(&last);
        let m = measured(&last);
        let out = sent(&s.step(&input(PERIOD * (k + 1), Some(&target), &q, &m, None)));
        assert!(
            workspace_violation(&model, &r, &l, &out) <= 1e-9,
            "tick {k}: hand out of the box"
        );
        cut |= s.last_interventions().contains(&Intervention::WorkspaceCut);
        last = out;
    }
    assert!(cut, "the reach was cut back");
    assert!(
        hand_at(&last).z > h.z + 0.03,
        "it still rose to near the top"
    );
}

/// The G1's right arm swung in across its hip: the joint limits let each tick's step through,
/// the self-collision rule cuts it back where the hand would come within `min_m` of the thigh
/// (the pose the end-to-end handshake once commanded), and the arm follows again once the plan
/// turns away. Off, the same plan drives the hand into the thigh.
#[test]
fn a_hand_swung_into_the_hip_is_cut_back_at_the_self_collision_limit() {
    let r = robot("g1");
    let pairs = self_pairs(&r);
    let fast = "velocity_rad_s = 50.0\nacceleration_rad_s2 = 10000.0\nmax_step_rad = 1.0\n\
                [separation]\nenabled = false\n";
    let on = r.limits(&toml::from_str(fast).unwrap());
    let min_m = on.self_collision_min_m.expect("on by default");
    assert_eq!(min_m, 0.01);
    let rest = r.rest(&on);
    // The roll that brings the right hand inwards, towards the right thigh: whichever sign
    // makes the robot's smallest self distance fall.
    let roll = r
        .joints
        .iter()
        .position(|j| j == "right_shoulder_roll_joint")
        .unwrap();
    let at = |a: f64| {
        let mut q = rest.clone();
        q[roll] += a;
        q
    };
    let start = self_distance(&r, &pairs, &rest);
    assert!(start > min_m, "the rest pose is clear: {start}");
    let sign = if self_distance(&r, &pairs, &at(0.6)) < self_distance(&r, &pairs, &at(-0.6)) {
        1.0
    } else {
        -1.0
    };
    let through = at(sign * 0.6);
    assert!(
        self_distance(&r, &pairs, &through) < 0.0,
        "0.6 rad of roll puts the hand into the body: {}",
        self_distance(&r, &pairs, &through)
    );
    let run = |l: &Arc<SafetyLimits>| {
        let latch = SafetyLatch::new();
        let mut s = r.supervisor(l, &latch, Duration::ZERO);
        let mut last = rest.clone();
        let (mut closest, mut cut) = (f64::INFINITY, 0);
        // 40 ticks in, then 40 ticks back out.
        for k in 0..80u32 {
            let a = sign * 0.6 * f64::from(if k < 40 { k + 1 } else { 79 - k }) / 40.0;
            let target = at(a);
            let q = r.qpos(&last);
            let out = sent(&s.step(&input(
                PERIOD * (k + 1),
                Some(&target),
                &q,
                &measured(&last),
                None,
            )));
            closest = closest.min(self_distance(&r, &pairs, &out));
            if s.last_interventions()
                .contains(&Intervention::SelfCollisionCut)
            {
                cut += 1;
            }
            last = out;
        }
        (closest, cut, last, s.stats())
    };
    let (closest, cut, last, stats) = run(&on);
    assert!(
        closest >= min_m - 1e-9,
        "the commanded hand came within {closest} m of the body"
    );
    assert!(cut > 0, "the swing was cut back");
    assert!(
        (last[roll] - rest[roll]).abs() < 1e-6,
        "it followed the plan back out: {} vs {}",
        last[roll],
        rest[roll]
    );
    assert_eq!(stats.interventions["self_collision_cut"].episodes, 1);
    let d = stats.min_self_distance_m.expect("measured");
    assert!((d - closest).abs() < 1e-6, "{d} vs {closest}");
    assert!(
        stats
            .closest_self
            .as_deref()
            .is_some_and(|p| p.contains("right_")),
        "{:?}",
        stats.closest_self
    );
    let off =
        r.limits(&toml::from_str(&format!("{fast}[self_collision]\nenabled = false\n")).unwrap());
    assert_eq!(off.self_collision_min_m, None);
    let (closest_off, cut_off, _, _) = run(&off);
    assert_eq!(cut_off, 0);
    assert!(closest_off < 0.0, "off, the hand went in: {closest_off}");
}

#[test]
fn a_bad_self_collision_limit_names_its_key() {
    let r = robot("g1");
    let bad: SafetySpec = toml::from_str("[self_collision]\nmin_m = 0.5\n").unwrap();
    let e = r
        .files
        .safety_limits(&r.joints, &bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("safety.self_collision.min_m"), "{e}");
    assert!(e.contains("0..=0.2"), "{e}");
    let nan: SafetySpec = toml::from_str("[self_collision]\nmin_m = nan\n").unwrap();
    let e = r
        .files
        .safety_limits(&r.joints, &nan)
        .unwrap_err()
        .to_string();
    assert!(e.contains("safety.self_collision.min_m"), "{e}");
    assert!(toml::from_str::<SafetySpec>("[self_collision]\nmargin = 0.1\n").is_err());
}

/// A target value: ordinary, a jump, out of range, or not finite.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -3.2f64..3.2,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => -1e6f64..1e6,
    ]
}

/// One tick of a case: proposed targets (None: no plan), the partner's place (x, y), and the
/// measured state as the last command plus this offset (None: arbitrary values).
type Tick = (Option<Vec<f64>>, (f32, f32), Option<Vec<f64>>);

#[derive(Debug, Clone)]
struct Case {
    robot: &'static str,
    /// Per tick: proposed targets (None: no plan), partner position (None: no partner),
    /// measured = last command + this offset (Some) or arbitrary values.
    ticks: Vec<Tick>,
    jerk: bool,
    /// A partner in every tick, or none in any (a partner that disappears is the watchdog's
    /// test).
    partner: bool,
}

fn case() -> impl Strategy<Value = Case> {
    (
        prop_oneof![Just("op3"), Just("g1")],
        any::<bool>(),
        proptest::bool::weighted(0.8),
    )
        .prop_flat_map(|(name, jerk, partner)| {
            let n = if name == "op3" { 20 } else { 29 };
            let tick = (
                proptest::option::weighted(0.9, proptest::collection::vec(wild(), n)),
                (0.0f32..1.8, -0.6f32..0.6),
                proptest::option::weighted(0.8, proptest::collection::vec(-0.01f64..0.01, n)),
            );
            proptest::collection::vec(tick, 1..6).prop_map(move |ticks| Case {
                robot: name,
                ticks,
                jerk,
                partner,
            })
        })
}

type Robots = Vec<(&'static str, Robot, LinkShapes, SelfCollision)>;

fn robots() -> &'static Robots {
    use std::sync::OnceLock;
    static R: OnceLock<Robots> = OnceLock::new();
    R.get_or_init(|| {
        ["op3", "g1"]
            .into_iter()
            .map(|n| {
                let r = robot(n);
                let s = LinkShapes::new(&r.files.model);
                let pairs = self_pairs(&r);
                (n, r, s, pairs)
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64),
        ..ProptestConfig::default()
    })]

    /// Whatever the plan and the partner do, no command breaks a configured limit: range
    /// always; the largest step and the (separation-scaled) speed always; the acceleration and
    /// jerk except while braking; the distance from the measured position where the measured
    /// state is consistent; the separation, the workspace and the robot's distance to itself
    /// never made worse past their limits.
    #[test]
    fn no_command_breaks_a_limit(c in case()) {
        let (_, r, shapes, pairs) = robots().iter().find(|(n, _, _, _)| *n == c.robot).unwrap();
        let spec: SafetySpec = if c.jerk {
            toml::from_str("jerk_rad_s3 = 2000.0").unwrap()
        } else {
            SafetySpec::default()
        };
        let l = r.limits(&spec);
        let latch = SafetyLatch::new();
        let mut s = r.supervisor(&l, &latch, Duration::ZERO);
        let dt = PERIOD.as_secs_f64();
        let mut last = r.rest(&l);
        let (mut v_last, mut a_last) = (vec![0.0; last.len()], vec![0.0; last.len()]);
        for (k, (proposed, partner, offset)) in c.ticks.iter().enumerate() {
            let now = PERIOD * (k as u32 + 1);
            let p = c.partner.then(|| snapshot(&partner_at(partner.0, partner.1), now));
            let (m, consistent) = match offset {
                Some(o) => (measured(&last.iter().zip(o).map(|(a, b)| a + b).collect::<Vec<_>>()), true),
                None => (measured(&last.iter().map(|a| a * -1.3 + 0.4).collect::<Vec<_>>()), false),
            };
            let q = r.qpos(&last);
            let out = sent(&s.step(&input(now, proposed.as_deref(), &q, &m, p.as_ref())));
            let flags = s.last_interventions();
            let braking = flags.contains(&Intervention::Braking);
            let scale = s.stats().speed_scale;
            prop_assert_eq!(out.len(), last.len());
            for i in 0..out.len() {
                let j = &l.per_joint[i];
                let (q1, q0) = (out[i], last[i]);
                prop_assert!(q1.is_finite());
                prop_assert!(q1 >= j.lo_rad - 1e-12 && q1 <= j.hi_rad + 1e-12, "range {} {}", i, q1);
                if consistent {
                    prop_assert!((q1 - m.positions_rad[i]).abs() <= j.max_deviation_rad + 1e-9);
                    prop_assert!((q1 - q0).abs() <= j.max_step_rad + 1e-9, "step {}", i);
                    prop_assert!((q1 - q0).abs() <= j.velocity_rad_s * scale * dt + 1e-9,
                        "speed {} {} scale {}", i, (q1 - q0) / dt, scale);
                    let v = (q1 - q0) / dt;
                    let a = (v - v_last[i]) / dt;
                    if !braking {
                        prop_assert!(a.abs() <= j.acceleration_rad_s2 + 1e-6, "acceleration {} {}", i, a);
                        if let Some(jmax) = j.jerk_rad_s3 {
                            prop_assert!(((a - a_last[i]) / dt).abs() <= jmax + 1e-3, "jerk {}", i);
                        }
                    }
                    v_last[i] = v;
                    a_last[i] = a;
                } else {
                    v_last[i] = (q1 - q0) / dt;
                    a_last[i] = 0.0;
                }
            }
            if let Some(p) = &p && consistent {
                let d0 = separation_of(r, shapes, &l, &last, p);
                let d1 = separation_of(r, shapes, &l, &out, p);
                prop_assert!(d1 >= l.min_separation_m.min(d0) - 1e-9, "separation {} from {}", d1, d0);
            }
            if consistent {
                let w0 = workspace_violation(&r.files.model, r, &l, &last);
                let w1 = workspace_violation(&r.files.model, r, &l, &out);
                prop_assert!(w1 <= w0 + 1e-9, "workspace {} from {}", w1, w0);
                let min_m = l.self_collision_min_m.unwrap();
                let s0 = self_distance(r, pairs, &last);
                let s1 = self_distance(r, pairs, &out);
                prop_assert!(s1 >= min_m.min(s0) - 1e-9, "self distance {} from {}", s1, s0);
            }
            last = out;
        }
    }
}
