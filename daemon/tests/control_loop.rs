//! The control loop under a fake clock on the mock OP3: it holds the measured pose before the
//! first plan, ramps into it, crossfades between plans without a jump in the joint targets,
//! holds the plan's last frame once a late hop lets it run out, and never sends a non-finite or
//! out-of-range target.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::{Arc, Mutex};
use std::time::Duration;

use glam::Vec3;
use symoflow_daemon::config::DaemonConfig;
use symoflow_daemon::control::{ControlCore, ControlSetup, ControlState};
use symoflow_daemon::plan::{Plan, PlanSlot};
use symoflow_daemon::robot::RobotFiles;
use symoflow_daemon::{hardware, paths};
use symoflow_drivers::{Clock, ManualClock};
use symoflow_motion::Frame;
use symoflow_motion::testing::random_motion;

const RATE_HZ: f64 = 100.0;

fn setup() -> (ControlCore, PlanSlot, ManualClock, Vec<Frame>) {
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    // The random motion is faster than the robot's safety limits allow: this test is about
    // the plan following (the supervisor has its own tests), so only the last-resort step
    // limit stays.
    cfg.safety.velocity_rad_s = Some(50.0);
    cfg.safety.acceleration_rad_s2 = Some(10_000.0);
    let files = RobotFiles::load(&paths::robots_dir(), "op3").unwrap();
    let retargeter = files.retargeter(cfg.robot.mode).unwrap();
    let clock = ManualClock::new();
    let group = hardware::open_group(
        &cfg,
        &files,
        &retargeter,
        Arc::new(clock.clone()),
        &mut Vec::new(),
    )
    .unwrap();
    let plans = PlanSlot::new();
    let limits = files
        .safety_limits(group.joint_names(), &cfg.safety)
        .unwrap();
    let control = ControlCore::new(
        group,
        retargeter,
        ControlSetup::new(
            plans.clone(),
            Arc::new(limits),
            RATE_HZ,
            Duration::from_millis(200),
            Duration::from_millis(500),
        ),
    )
    .unwrap();
    // A person 1.2 m ahead of the robot (model frame: robot +x is +z), moving their arms.
    let motion = random_motion(3, 90);
    let p0 = motion.frames()[0].positions[0];
    let frames = motion
        .frames()
        .iter()
        .map(|f| {
            let mut f = *f;
            for p in &mut f.positions {
                *p += Vec3::new(-p0.x, 0.0, 1.2 - p0.z);
            }
            f
        })
        .collect();
    (control, plans, clock, frames)
}

fn plan(id: u64, start: Duration, frames: Vec<Frame>) -> Plan {
    Plan::whole(id, start, frames)
}

/// Ticks for `s` seconds; the largest per-joint change between two ticks.
fn run_for(control: &mut ControlCore, clock: &ManualClock, s: f64) -> f64 {
    let mut last = control.stats.commanded_rad.clone();
    let mut max_step = 0.0f64;
    for _ in 0..(s * RATE_HZ).round() as usize {
        control.tick(clock.now()).unwrap();
        let now = &control.stats.commanded_rad;
        for (a, b) in now.iter().zip(&last) {
            assert!(a.is_finite());
            max_step = max_step.max((a - b).abs());
        }
        last = now.clone();
        clock.advance(Duration::from_secs_f64(1.0 / RATE_HZ));
    }
    max_step
}

#[test]
fn hold_ramp_crossfade_and_hold_again_without_a_jump() {
    let (mut control, plans, clock, frames) = setup();
    control.start().unwrap();
    let rest = control.stats.commanded_rad.clone();
    // No plan: the measured pose is held.
    run_for(&mut control, &clock, 0.3);
    assert_eq!(control.stats.state, ControlState::Holding);
    assert_eq!(control.stats.commanded_rad, rest);

    // The first plan: a 0.5 s ramp, then following. A jump would hit the last-resort limit
    // of 0.05 rad a tick; neither the ramp nor the crossfade ever needs it.
    plans.publish(plan(1, clock.now(), frames[..45].to_vec()));
    let limited = control.stats.step_limits;
    let ramp_step = run_for(&mut control, &clock, 0.5);
    assert_eq!(
        control.stats.step_limits, limited,
        "ramp {ramp_step} rad a tick"
    );
    run_for(&mut control, &clock, 0.2);
    assert_eq!(control.stats.state, ControlState::Following);

    // A new plan from another part of the motion: crossfaded, no jump at the change.
    plans.publish(plan(2, clock.now(), frames[45..].to_vec()));
    let limited = control.stats.step_limits;
    let change_step = run_for(&mut control, &clock, 0.3);
    assert_eq!(
        control.stats.step_limits, limited,
        "plan change {change_step} rad a tick"
    );
    assert!(change_step > 0.0);
    assert_eq!(control.stats.plans_taken, 2);

    // No further plan (a late hop): past the plan's end the robot holds its last frame. The
    // streaming retargeter's output filter settles onto it: the steps only shrink.
    run_for(&mut control, &clock, 1.5);
    assert_eq!(control.stats.state, ControlState::Starved);
    assert!(control.stats.starved_ticks > 0);
    let settling = run_for(&mut control, &clock, 0.5);
    run_for(&mut control, &clock, 2.0);
    let settled = run_for(&mut control, &clock, 0.5);
    assert!(
        settled < settling && settled < 2e-3,
        "holding moved {settling} then {settled} rad a tick"
    );
    assert_eq!(control.stats.non_finite_targets, 0);
}

#[test]
fn a_non_finite_plan_frame_holds_the_last_command() {
    let (mut control, plans, clock, frames) = setup();
    control.start().unwrap();
    plans.publish(plan(1, clock.now(), frames[..30].to_vec()));
    run_for(&mut control, &clock, 0.2);
    let before = control.stats.commanded_rad.clone();
    let mut bad = frames[30..60].to_vec();
    for f in &mut bad {
        f.positions[20].x = f32::NAN;
    }
    plans.publish(plan(2, clock.now(), bad));
    run_for(&mut control, &clock, 0.2);
    assert!(control.stats.retarget_errors + control.stats.non_finite_targets > 0);
    // Nothing non-finite was sent (run_for asserts it), and the robot stayed near its pose.
    for (a, b) in before.iter().zip(&control.stats.commanded_rad) {
        assert!((a - b).abs() < 0.5);
    }
}

/// Two MIT motors on a fake bus that answer every frame at position 0 (enabled once told).
fn can_group() -> (
    symoflow_drivers::MultiGroup,
    Arc<Mutex<Vec<symoflow_drivers::can::CanFrame>>>,
) {
    use symoflow_drivers::can::mit::{self, MitFeedback, MitModel};
    use symoflow_drivers::can::{
        CanFrame, CanId, FakeCanTransport, MitGroupConfig, MitMotorConfig, MitMotorGroup,
    };
    let limits = MitModel::Dm4310.limits();
    let transport = FakeCanTransport::new(Box::new(move |f: &CanFrame| {
        let raw = f.id().raw() as u16;
        if !(1..=2).contains(&raw) {
            return vec![];
        }
        let fb = MitFeedback {
            motor_id: raw as u8,
            error: 1,
            position_rad: 0.0,
            velocity_rad_s: 0.0,
            torque_nm: 0.0,
            mosfet_temp_c: 30,
            rotor_temp_c: 30,
        };
        vec![CanFrame::new8(
            CanId::Standard(0),
            mit::encode_feedback(&fb, &limits).unwrap(),
        )]
    }));
    let sent = transport.sent_frames();
    let mut a = MitMotorConfig::new("l_sho_pitch", 1, MitModel::Dm4310);
    a.kp = 30.0;
    let b = MitMotorConfig::new("r_sho_pitch", 2, MitModel::Dm4310);
    let g = MitMotorGroup::new(MitGroupConfig::new(vec![a, b]), transport)
        .unwrap()
        .with_clock(Arc::new(ManualClock::new()));
    let names = vec!["l_sho_pitch".to_string(), "r_sho_pitch".to_string()];
    let multi =
        symoflow_drivers::MultiGroup::new(vec![("left".into(), Box::new(g))], names).unwrap();
    (multi, sent)
}

#[test]
fn a_reloaded_gain_reaches_the_can_motors_at_the_next_tick_and_a_bad_one_is_refused() {
    use symoflow_drivers::can::mit::{self, MitModel};
    let files = RobotFiles::load(&paths::robots_dir(), "op3").unwrap();
    let cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    let retargeter = files.retargeter(cfg.robot.mode).unwrap();
    let (group, sent) = can_group();
    let slot: symoflow_daemon::control::GainSlot = Arc::new(Mutex::new(None));
    let limits = files
        .safety_limits(
            symoflow_drivers::JointGroup::joint_names(&group),
            &cfg.safety,
        )
        .unwrap();
    let mut control = ControlCore::new(
        Box::new(group),
        retargeter,
        ControlSetup::new(
            PlanSlot::new(),
            Arc::new(limits),
            RATE_HZ,
            Duration::from_millis(200),
            Duration::ZERO,
        ),
    )
    .unwrap()
    .with_gain_updates(slot.clone());
    control.start().unwrap();
    let clock = ManualClock::new();
    let limits = MitModel::Dm4310.limits();
    // The kp of each motor's last command frame.
    let tick_kp = |control: &mut ControlCore| {
        sent.lock().unwrap().clear();
        control.tick(clock.now()).unwrap();
        clock.advance(Duration::from_millis(10));
        let frames = sent.lock().unwrap().clone();
        let kp: Vec<f64> = frames
            .iter()
            .filter_map(|f| {
                let data: [u8; 8] = f.data().try_into().ok()?;
                let c = mit::decode_command(&data, &limits).ok()?;
                // 12 bits on the wire: steps of 500 / 4095.
                Some((c.kp * 4095.0 / 500.0).round() * 500.0 / 4095.0)
            })
            .collect();
        assert_eq!(kp.len(), 2, "one command frame per motor");
        kp
    };
    let near = |kp: &[f64], want: &[f64]| kp.iter().zip(want).all(|(a, b)| (a - b).abs() < 0.13);
    let file = tick_kp(&mut control);
    assert!(
        near(&file, &[30.0, symoflow_drivers::can::DEFAULT_KP]),
        "{file:?}"
    );
    *slot.lock().unwrap() = Some((Some(12.0), None));
    let over = tick_kp(&mut control);
    assert!(near(&over, &[12.0, 12.0]), "{over:?}");
    assert_eq!(control.stats.gain_updates, 1);
    // Beyond the MIT range: refused, named, the running gains stay.
    *slot.lock().unwrap() = Some((Some(900.0), None));
    assert_eq!(tick_kp(&mut control), over);
    assert_eq!(control.stats.gain_updates_refused, 1);
    let e = control.stats.last_error.clone().unwrap_or_default();
    assert!(e.contains("driver.kp") && e.contains("left"), "{e}");
    // Lifting the override restores each motor's own gain.
    *slot.lock().unwrap() = Some((None, None));
    assert_eq!(tick_kp(&mut control), file);
}

#[test]
fn a_damped_e_stop_keeps_sending_the_damp_command_so_the_motors_own_timeout_never_trips() {
    use symoflow_drivers::can::mit::{self, MitModel};
    let files = RobotFiles::load(&paths::robots_dir(), "op3").unwrap();
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    cfg.safety.estop_action = Some(symoflow_drivers::StopAction::Damp);
    let retargeter = files.retargeter(cfg.robot.mode).unwrap();
    let (group, sent) = can_group();
    let limits = files
        .safety_limits(
            symoflow_drivers::JointGroup::joint_names(&group),
            &cfg.safety,
        )
        .unwrap();
    let setup = ControlSetup::new(
        PlanSlot::new(),
        Arc::new(limits),
        RATE_HZ,
        Duration::from_millis(200),
        Duration::ZERO,
    );
    let latch = setup.latch.clone();
    let mut control = ControlCore::new(Box::new(group), retargeter, setup).unwrap();
    control.start().unwrap();
    let clock = ManualClock::new();
    control.tick(clock.now()).unwrap();
    latch.trip("test");
    let limits = MitModel::Dm4310.limits();
    for k in 0..5 {
        sent.lock().unwrap().clear();
        clock.advance(Duration::from_millis(10));
        control.tick(clock.now()).unwrap();
        assert_eq!(control.stats.state, ControlState::Latched);
        // Every latched tick: one damp command (kp 0, kd > 0) per motor.
        let frames = sent.lock().unwrap().clone();
        assert_eq!(frames.len(), 2, "tick {k}: {frames:?}");
        for f in &frames {
            let data: [u8; 8] = f.data().try_into().unwrap();
            let c = mit::decode_command(&data, &limits).unwrap();
            assert!(c.kp == 0.0 && c.kd > 0.0, "tick {k}: {c:?}");
        }
    }
}
