//! The real Dynamixel driver (over dynamixel2 on a pseudo-terminal) against the emulator:
//! start-up checks, soft start, a full scripted motion, and every fault the driver must turn
//! into a typed error and a safe state.

#![allow(clippy::unwrap_used)]

use std::f64::consts::{PI, TAU};
use std::sync::Arc;
use std::time::Duration;

use serial2::SerialPort;
use symoflow_drivers::dynamixel::{
    DynamixelConfig, DynamixelEmulator, DynamixelJointConfig, DynamixelJointGroup, Misbehaviour,
    encode_instruction, instruction, write_params, x_series,
};
use symoflow_drivers::{
    DriverError, GroupState, JointGroup, JointTargets, LimitPolicy, ManualClock, SoftStart,
    StopAction,
};

const XM430: u16 = x_series::model_number::XM430_W350;

fn setup(
    n: u8,
    tweak: impl FnOnce(&mut DynamixelConfig),
) -> (DynamixelJointGroup, DynamixelEmulator) {
    let (device, host) = SerialPort::pair().unwrap();
    let servos: Vec<(u8, u16)> = (1..=n).map(|id| (id, XM430)).collect();
    let emulator = DynamixelEmulator::spawn(device, &servos).unwrap();
    let joints = (1..=n)
        .map(|id| DynamixelJointConfig::new(format!("joint{id}"), id))
        .collect();
    let mut config = DynamixelConfig::new(joints);
    tweak(&mut config);
    let group = DynamixelJointGroup::new(config, host)
        .unwrap()
        .with_clock(Arc::new(ManualClock::new()));
    (group, emulator)
}

/// Sync writes get no reply, so the emulator may still be applying one: poll (bounded).
fn eventually(what: &str, mut ok: impl FnMut() -> bool) {
    for _ in 0..200 {
        if ok() {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("not reached within 1 s: {what}");
}

fn zeros(n: usize) -> JointTargets {
    JointTargets::positions(vec![0.0; n])
}

fn enabled(
    n: u8,
    tweak: impl FnOnce(&mut DynamixelConfig),
) -> (DynamixelJointGroup, DynamixelEmulator) {
    let (mut g, emu) = setup(n, tweak);
    g.connect().unwrap();
    g.enable(&zeros(n as usize), &SoftStart::IMMEDIATE).unwrap();
    // A read round trip: every earlier (unanswered) sync write has been applied.
    g.read_state().unwrap();
    (g, emu)
}

#[test]
fn start_up_checks_pass_and_leave_torque_off_in_position_mode() {
    let (mut g, emu) = setup(3, |_| {});
    g.connect().unwrap();
    assert_eq!(g.state(), GroupState::Connected);
    for id in 1..=3 {
        assert_eq!(emu.torque_enabled(id), Some(false));
        assert_eq!(
            emu.register(id, x_series::OPERATING_MODE.address, 1),
            Some(u32::from(x_series::operating_mode::POSITION))
        );
        assert_eq!(emu.register(id, x_series::BUS_WATCHDOG.address, 1), Some(0));
    }
}

#[test]
fn wrong_model_number_is_refused() {
    let (mut g, emu) = setup(3, |_| {});
    emu.set_misbehaviour(2, Some(Misbehaviour::WrongModel(1060)));
    match g.connect() {
        Err(DriverError::WrongModel {
            joint,
            servo_id,
            expected,
            found,
        }) => {
            assert_eq!(
                (joint.as_str(), servo_id, expected, found),
                ("joint2", 2, XM430, 1060)
            );
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(g.state(), GroupState::Faulted);
    // After the servo is fixed, connect runs the checks again and passes.
    emu.set_misbehaviour(2, None);
    g.connect().unwrap();
}

#[test]
fn silent_servo_fails_start_up() {
    let (mut g, emu) = setup(3, |_| {});
    emu.set_misbehaviour(3, Some(Misbehaviour::Silent));
    assert!(matches!(
        g.connect(),
        Err(DriverError::ServoNotResponding { servo_id: 3, .. })
    ));
}

#[test]
fn hardware_error_fails_start_up() {
    let (mut g, emu) = setup(2, |_| {});
    emu.set_misbehaviour(
        1,
        Some(Misbehaviour::HardwareError(
            x_series::hardware_error::OVERLOAD,
        )),
    );
    match g.connect() {
        Err(DriverError::HardwareError {
            servo_id, status, ..
        }) => {
            assert_eq!(servo_id, 1);
            assert_eq!(status, x_series::hardware_error::OVERLOAD);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn corrupt_crc_fails_start_up() {
    let (mut g, emu) = setup(2, |_| {});
    emu.set_misbehaviour(2, Some(Misbehaviour::CorruptCrc));
    assert!(matches!(
        g.connect(),
        Err(DriverError::Checksum { servo_id: 2, .. })
    ));
}

#[test]
fn enable_writes_goal_at_present_then_ramps_to_the_target() {
    let (mut g, emu) = setup(4, |c| c.watchdog_ms = 100);
    for id in 1..=4u8 {
        emu.set_present_position(id, 2048 + 200 * i32::from(id));
    }
    g.connect().unwrap();
    let soft = SoftStart {
        duration_s: 0.2,
        rate_hz: 50.0,
    };
    let target = JointTargets::positions(vec![-0.5, 0.0, 0.25, 1.0]);
    g.enable(&target, &soft).unwrap();
    assert_eq!(g.state(), GroupState::Enabled);
    g.read_state().unwrap();
    for id in 1..=4u8 {
        let writes = emu.goal_writes(id);
        // Goal = present before torque on, then 10 waypoints.
        assert_eq!(
            writes[0],
            2048 + 200 * i32::from(id),
            "servo {id}: {writes:?}"
        );
        assert_eq!(writes.len(), 1 + 10);
        let expected_end =
            (2048.0 + target.positions_rad[usize::from(id) - 1] * 4096.0 / TAU).round() as i32;
        assert_eq!(*writes.last().unwrap(), expected_end);
        let up = expected_end > writes[0];
        for w in writes.windows(2) {
            assert!(
                if up { w[1] >= w[0] } else { w[1] <= w[0] },
                "servo {id}: {writes:?}"
            );
        }
        assert_eq!(emu.torque_enabled(id), Some(true));
        assert_eq!(emu.register(id, x_series::BUS_WATCHDOG.address, 1), Some(5));
    }
}

#[test]
fn full_motion_20_servos_200_cycles() {
    let (mut g, emu) = enabled(20, |_| {});
    let joints = g.config().joints.clone();
    for cycle in 0..200 {
        let t = f64::from(cycle) * 0.01;
        let positions: Vec<f64> = (0..20)
            .map(|j| 0.8 * (TAU * 0.5 * t + f64::from(j) * 0.3).sin())
            .collect();
        g.send_targets(&JointTargets::positions(positions.clone()))
            .unwrap();
        let state = g.read_state().unwrap();
        for (j, joint) in joints.iter().enumerate() {
            assert_eq!(
                emu.goal_position(joint.id),
                Some(joint.rad_to_ticks(positions[j])),
                "cycle {cycle} joint {j}"
            );
            assert!((state.positions_rad[j] - positions[j]).abs() <= 0.5 * TAU / 4096.0 + 1e-9);
        }
    }
    let c = emu.counters();
    assert!(c.sync_writes >= 200 && c.sync_reads >= 200, "{c:?}");
    assert_eq!(c.crc_errors, 0);
}

#[test]
fn servo_that_stops_answering_faults_and_torque_goes_off() {
    let (mut g, emu) = enabled(5, |_| {});
    g.read_state().unwrap();
    emu.set_misbehaviour(3, Some(Misbehaviour::Silent));
    match g.read_state() {
        Err(DriverError::ServoNotResponding {
            joint, servo_id, ..
        }) => {
            assert_eq!((joint.as_str(), servo_id), ("joint3", 3));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(g.state(), GroupState::Faulted);
    for id in [1, 2, 4, 5] {
        eventually("torque off", || emu.torque_enabled(id) == Some(false));
    }
    // Faulted: targets are refused until the group is connected and enabled again.
    assert!(matches!(
        g.send_targets(&zeros(5)),
        Err(DriverError::NotEnabled { .. })
    ));
}

#[test]
fn one_lost_reply_is_retried_not_a_fault() {
    let (mut g, emu) = enabled(3, |_| {});
    emu.set_misbehaviour(2, Some(Misbehaviour::DropReplies(1)));
    g.read_state().unwrap();
    assert_eq!(g.state(), GroupState::Enabled);
    // With retries off, the same loss is a fault.
    let (mut g, emu) = enabled(3, |c| c.read_retries = 0);
    emu.set_misbehaviour(2, Some(Misbehaviour::DropReplies(1)));
    assert!(matches!(
        g.read_state(),
        Err(DriverError::ServoNotResponding { servo_id: 2, .. })
    ));
}

#[test]
fn last_servo_silent_is_a_timeout() {
    let (mut g, emu) = enabled(3, |_| {});
    emu.set_misbehaviour(3, Some(Misbehaviour::Silent));
    assert!(matches!(
        g.read_state(),
        Err(DriverError::ServoNotResponding { servo_id: 3, .. })
    ));
}

#[test]
fn hardware_error_bit_during_motion_faults() {
    let (mut g, emu) = enabled(4, |_| {});
    emu.set_misbehaviour(
        2,
        Some(Misbehaviour::HardwareError(
            x_series::hardware_error::OVERHEATING,
        )),
    );
    match g.read_state() {
        Err(DriverError::HardwareError {
            servo_id, status, ..
        }) => {
            assert_eq!(servo_id, 2);
            assert_eq!(status, x_series::hardware_error::OVERHEATING);
        }
        other => panic!("{other:?}"),
    }
    for id in 1..=4 {
        eventually("torque off", || emu.torque_enabled(id) == Some(false));
    }
}

#[test]
fn crc_error_during_motion_faults() {
    let (mut g, emu) = enabled(4, |_| {});
    emu.set_misbehaviour(4, Some(Misbehaviour::CorruptCrc));
    match g.read_state() {
        Err(DriverError::Checksum {
            servo_id,
            received,
            computed,
            ..
        }) => {
            assert_eq!(servo_id, 4);
            assert_ne!(received, computed);
        }
        other => panic!("{other:?}"),
    }
    eventually("torque off", || emu.torque_enabled(1) == Some(false));
}

#[test]
fn impossible_length_field_is_an_error_not_a_panic() {
    let (mut g, emu) = enabled(3, |_| {});
    emu.set_misbehaviour(2, Some(Misbehaviour::ShortLength));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| g.read_state()));
    let Ok(r) = r else {
        panic!("the driver must not panic on a bad length field");
    };
    assert!(
        // The patched dynamixel2 reads the length field checked: a typed error, not a panic
        // caught on the way out (ProtocolPanic).
        matches!(
            r,
            Err(DriverError::MalformedReply { servo_id: 2, .. })
                | Err(DriverError::ServoNotResponding { servo_id: 2, .. })
        ),
        "{r:?}"
    );
    assert_eq!(g.state(), GroupState::Faulted);
    eventually("torque off", || emu.torque_enabled(1) == Some(false));
}

#[test]
fn unplugged_port_is_a_port_error_not_a_panic() {
    let (mut g, emu) = enabled(3, |_| {});
    emu.unplug();
    let send = g.send_targets(&zeros(3));
    let read = g.read_state();
    let is_bus_fault = |e: &DriverError| {
        matches!(
            e,
            DriverError::Port { .. } | DriverError::ServoNotResponding { .. }
        )
    };
    let any_port = send.as_ref().err().is_some_and(is_bus_fault)
        || read.as_ref().err().is_some_and(is_bus_fault);
    assert!(any_port, "{send:?} / {read:?}");
    assert_eq!(g.state(), GroupState::Faulted);
}

#[test]
fn non_finite_targets_send_no_byte() {
    let (mut g, emu) = enabled(3, |_| {});
    let before = emu.counters();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let r = g.send_targets(&JointTargets::positions(vec![0.0, bad, 0.0]));
        assert!(
            matches!(r, Err(DriverError::InvalidTarget { ref joint, .. }) if joint == "joint2")
        );
    }
    std::thread::sleep(Duration::from_millis(10));
    assert_eq!(emu.counters(), before);
    assert_eq!(g.state(), GroupState::Enabled);
    assert!(
        g.enable(
            &JointTargets::positions(vec![f64::NAN; 3]),
            &SoftStart::IMMEDIATE
        )
        .is_err()
    );
}

#[test]
fn goals_never_leave_the_configured_range() {
    let (mut g, emu) = enabled(2, |c| {
        for j in &mut c.joints {
            j.min_position_rad = -0.5;
            j.max_position_rad = 1.0;
        }
    });
    for p in [-3.0, 5.0, 0.2, -0.6, 1e9] {
        g.send_targets(&JointTargets::positions(vec![p, -p]))
            .unwrap();
    }
    g.read_state().unwrap();
    let lo = (2048.0 - 0.5 * 4096.0 / TAU).round() as i32;
    let hi = (2048.0 + 1.0 * 4096.0 / TAU).round() as i32;
    for id in 1..=2 {
        for w in emu.goal_writes(id) {
            assert!(
                (lo..=hi).contains(&w),
                "servo {id} got goal {w} outside [{lo}, {hi}]"
            );
        }
    }
    // (-3, 3), (5, -5), (-0.6 only), (1e9, -1e9)
    assert_eq!(g.clamp_count(), 7);
}

#[test]
fn reject_policy_refuses_out_of_range_goals() {
    let (mut g, emu) = enabled(2, |c| c.limit_policy = LimitPolicy::Reject);
    let before = emu.counters();
    assert!(matches!(
        g.send_targets(&JointTargets::positions(vec![0.0, PI + 0.1])),
        Err(DriverError::TargetOutOfRange { ref joint, .. }) if joint == "joint2"
    ));
    std::thread::sleep(Duration::from_millis(10));
    assert_eq!(emu.counters(), before);
}

#[test]
fn hold_stop_action_keeps_torque_on_after_a_fault() {
    let (mut g, emu) = enabled(3, |c| c.stop_action = StopAction::Hold);
    g.send_targets(&JointTargets::positions(vec![0.3, 0.3, 0.3]))
        .unwrap();
    g.read_state().unwrap();
    emu.set_misbehaviour(2, Some(Misbehaviour::Silent));
    assert!(g.read_state().is_err());
    let goal = DynamixelJointConfig::new("x", 1).rad_to_ticks(0.3);
    eventually("hold goal", || emu.goal_position(1) == Some(goal));
    assert_eq!(emu.torque_enabled(1), Some(true));
}

#[test]
fn damp_switches_to_velocity_zero_and_enable_returns_to_position() {
    let (mut g, emu) = enabled(2, |_| {});
    g.damp().unwrap();
    assert_eq!(g.state(), GroupState::Damping);
    for id in 1..=2 {
        assert_eq!(
            emu.register(id, x_series::OPERATING_MODE.address, 1),
            Some(u32::from(x_series::operating_mode::VELOCITY))
        );
        assert_eq!(
            emu.register(id, x_series::GOAL_VELOCITY.address, 4),
            Some(0)
        );
        assert_eq!(emu.torque_enabled(id), Some(true));
    }
    assert!(matches!(
        g.send_targets(&zeros(2)),
        Err(DriverError::NotEnabled { .. })
    ));
    g.enable(&zeros(2), &SoftStart::IMMEDIATE).unwrap();
    assert_eq!(
        emu.register(1, x_series::OPERATING_MODE.address, 1),
        Some(u32::from(x_series::operating_mode::POSITION))
    );
    g.hold().unwrap();
    assert_eq!(g.state(), GroupState::Holding);
}

#[test]
fn disable_and_drop_turn_torque_off() {
    let (mut g, emu) = enabled(2, |_| {});
    g.disable().unwrap();
    assert_eq!(g.state(), GroupState::Connected);
    eventually("torque off", || emu.torque_enabled(1) == Some(false));
    g.enable(&zeros(2), &SoftStart::IMMEDIATE).unwrap();
    assert_eq!(emu.torque_enabled(2), Some(true));
    drop(g);
    eventually("torque off after drop", || {
        emu.torque_enabled(1) == Some(false) && emu.torque_enabled(2) == Some(false)
    });
}

#[test]
fn bus_watchdog_stops_servos_when_the_host_goes_quiet() {
    let (mut g, emu) = enabled(2, |c| c.watchdog_ms = 40);
    assert_eq!(emu.register(1, x_series::BUS_WATCHDOG.address, 1), Some(2));
    // Nothing on the bus for well over 40 ms.
    let mut tripped = false;
    for _ in 0..50 {
        std::thread::sleep(Duration::from_millis(10));
        if emu.watchdog_tripped(1) == Some(true) && emu.watchdog_tripped(2) == Some(true) {
            tripped = true;
            break;
        }
    }
    assert!(tripped);
    // Re-enabling clears the watchdog (0 first) and goals are accepted again.
    g.enable(
        &JointTargets::positions(vec![0.5, 0.5]),
        &SoftStart::IMMEDIATE,
    )
    .unwrap();
    assert_eq!(emu.watchdog_tripped(1), Some(false));
    let goal = DynamixelJointConfig::new("x", 1).rad_to_ticks(0.5);
    eventually("goal after re-enable", || {
        emu.goal_position(1) == Some(goal)
    });
}

#[test]
fn profile_registers_travel_with_the_goal() {
    let (mut g, emu) = enabled(2, |c| {
        c.profile_velocity_rad_s = Some(2.0);
        c.profile_acceleration_rad_s2 = Some(10.0);
    });
    g.send_targets(&JointTargets::positions(vec![0.1, 0.2]))
        .unwrap();
    g.read_state().unwrap();
    let vel = emu
        .register(1, x_series::PROFILE_VELOCITY.address, 4)
        .unwrap();
    let acc = emu
        .register(1, x_series::PROFILE_ACCELERATION.address, 4)
        .unwrap();
    assert_eq!(vel, (2.0 / x_series::VELOCITY_UNIT_RAD_S).round() as u32);
    assert_eq!(
        acc,
        (10.0 / x_series::ACCELERATION_UNIT_RAD_S2).round() as u32
    );
    assert_eq!(
        emu.goal_position(2),
        Some(DynamixelJointConfig::new("x", 2).rad_to_ticks(0.2))
    );
}

#[test]
fn soft_start_slower_than_the_watchdog_is_a_config_error() {
    let (mut g, _emu) = setup(1, |c| c.watchdog_ms = 40);
    g.connect().unwrap();
    let slow = SoftStart {
        duration_s: 1.0,
        rate_hz: 10.0,
    };
    assert!(matches!(
        g.enable(&zeros(1), &slow),
        Err(DriverError::Config { ref key, .. }) if key == "soft_start.rate_hz"
    ));
}

/// dynamixel2 and this crate's codec put the same bytes on the wire, stuffing included.
#[test]
fn dynamixel2_bytes_match_the_codec() {
    let (a, b) = SerialPort::pair().unwrap();
    let mut bus = dynamixel2::Bus::new(a).unwrap();
    let data = [0xFF, 0xFF, 0xFD, 0x01];
    // Broadcast: no reply expected.
    bus.write(0xFE, 116, &data).unwrap();
    let expected = encode_instruction(0xFE, instruction::WRITE, &write_params(116, &data)).unwrap();
    let mut got = vec![0u8; expected.len()];
    let mut b = b;
    b.set_read_timeout(Duration::from_millis(500)).unwrap();
    b.read_exact(&mut got).unwrap();
    assert_eq!(got, expected);
    assert_eq!(got.len(), 10 + 2 + 4 + 1, "one stuffing byte");
}
