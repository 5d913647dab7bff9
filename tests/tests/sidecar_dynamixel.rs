//! End-to-end: the Rust Dynamixel driver drives the OP3 in MuJoCo through the Python sidecar's
//! emulated protocol 2.0 bus on a pseudo-terminal (lock-step physics, fixed base).
//!
//! The sidecar needs the project's venv (`scripts/setup-python.sh`); without it this test
//! fails and says so, it is never skipped.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::f64::consts::TAU;
use std::sync::Arc;
use std::time::Instant;

use symoflow_drivers::dynamixel::{DynamixelConfig, DynamixelJointGroup};
use symoflow_drivers::robot_file::DriverFile;
use symoflow_drivers::{GroupState, JointGroup, JointTargets, ManualClock, SoftStart};

mod sidecar_common;
use sidecar_common::{Sidecar, repo_root};

/// Control rate of the scripted motion; the sidecar's lock-step default (5 steps of 2 ms per
/// sync write) makes one cycle 10 ms of physics.
const RATE_HZ: f64 = 100.0;
const MOTION_S: f64 = 2.0;
const SETTLE_S: f64 = 1.0;
const SINE_HZ: f64 = 0.5;
const SINE_AMPLITUDE_RAD: f64 = 0.5;
/// After 1 s of holding the last goal, every joint is this close to it. Measured with the
/// same script from dynamixel_sdk: 0.0077 rad worst (r_sho_roll against gravity, kp 21.1
/// N m/rad in the MJCF).
const SETTLED_TOLERANCE_RAD: f64 = 0.02;
/// During the sine the present lags the goal; measured peak 0.095 rad, RMS 0.044 rad.
const TRACKING_TOLERANCE_RAD: f64 = 0.15;
const TRACKING_RMS_TOLERANCE_RAD: f64 = 0.07;
const ARM_JOINTS: [&str; 6] = [
    "r_sho_pitch",
    "l_sho_pitch",
    "r_sho_roll",
    "l_sho_roll",
    "r_el",
    "l_el",
];

/// The OP3 bus map from robots/op3/driver.toml. Goal limits +-1 rad for every joint instead of
/// the MJCF's ranges: the knees are one-sided there, and the goals below stay inside +-1.
fn op3_config() -> DynamixelConfig {
    let file = DriverFile::from_file(repo_root().join("robots/op3/driver.toml")).unwrap();
    let ranges: HashMap<String, (f64, f64)> = file
        .joint_names()
        .into_iter()
        .map(|j| (j, (-1.0, 1.0)))
        .collect();
    file.to_dynamixel_config(&ranges).unwrap()
}

fn goal_at(names: &[String], t: f64) -> Vec<f64> {
    names
        .iter()
        .map(|n| match ARM_JOINTS.iter().position(|a| a == n) {
            // Mirrored arms: the left joints move opposite to the right ones.
            Some(k) => {
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                sign * SINE_AMPLITUDE_RAD * (TAU * SINE_HZ * t).sin()
            }
            None => 0.0,
        })
        .collect()
}

#[test]
fn rust_driver_moves_the_op3_in_mujoco_through_the_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let sidecar = Sidecar::start(
        dir.path(),
        "--dynamixel-pty",
        &["--robot", "op3", "--scene", "fixed", "--lock-step"],
    );

    let mut group = DynamixelJointGroup::open(op3_config(), &sidecar.link)
        .unwrap()
        .with_clock(Arc::new(ManualClock::new()));
    group
        .connect()
        .expect("start-up checks against the sidecar");
    assert_eq!(group.state(), GroupState::Connected);
    let names = group.joint_names().to_vec();
    assert_eq!(names.len(), 20);

    // Few waypoints: with the manual clock they go out back to back, and the sidecar steps
    // physics for each before it answers the next read (within dynamixel2's 34 ms timeout).
    let soft = SoftStart {
        duration_s: 0.2,
        rate_hz: 50.0,
    };
    group
        .enable(&JointTargets::positions(goal_at(&names, 0.0)), &soft)
        .expect("enable with soft start");

    let cycles = (MOTION_S * RATE_HZ) as usize;
    let mut worst_tracking = 0.0_f64;
    let mut arm_travel = 0.0_f64;
    let mut first_r_el = None;
    let mut round_trips = Vec::with_capacity(cycles);
    for k in 0..cycles {
        let goal = goal_at(&names, k as f64 / RATE_HZ);
        let t0 = Instant::now();
        group
            .send_targets(&JointTargets::positions(goal.clone()))
            .unwrap_or_else(|e| panic!("cycle {k}: send_targets: {e}"));
        // Fails today at cycle 3 with MalformedReply on l_el: dynamixel2 0.9.1's unstuff misses
        // `FF FF FF FD FD` (a slow negative Present_Velocity, then a position whose low byte is
        // 0xFD), which the sidecar sends stuffed as the protocol says (see sim/README.md).
        let state = group
            .read_state()
            .unwrap_or_else(|e| panic!("cycle {k}: read_state: {e} ({e:?})"));
        round_trips.push(t0.elapsed());
        for (q, g) in state.positions_rad.iter().zip(&goal) {
            worst_tracking = worst_tracking.max((q - g).abs());
        }
        let r_el = names.iter().position(|n| n == "r_el").unwrap();
        let first = *first_r_el.get_or_insert(state.positions_rad[r_el]);
        arm_travel = arm_travel.max((state.positions_rad[r_el] - first).abs());
    }
    let last_goal = goal_at(&names, (cycles - 1) as f64 / RATE_HZ);
    let mut settled = Vec::new();
    for _ in 0..(SETTLE_S * RATE_HZ) as usize {
        group
            .send_targets(&JointTargets::positions(last_goal.clone()))
            .unwrap();
        settled = group.read_state().unwrap().positions_rad;
    }
    let settle_errors: Vec<f64> = settled
        .iter()
        .zip(&last_goal)
        .map(|(q, g)| (q - g).abs())
        .collect();
    let worst_settled = settle_errors.iter().copied().fold(0.0, f64::max);
    round_trips.sort();
    eprintln!(
        "sidecar e2e: worst tracking {worst_tracking:.4} rad, worst settled {worst_settled:.4} rad, \
         r_el travel {arm_travel:.3} rad, write+read round trip median {:?} max {:?}",
        round_trips[round_trips.len() / 2],
        round_trips[round_trips.len() - 1]
    );
    assert!(arm_travel > 0.4, "the elbow swung {arm_travel} rad");
    assert!(worst_tracking < TRACKING_TOLERANCE_RAD, "{worst_tracking}");
    for (name, e) in names.iter().zip(&settle_errors) {
        assert!(
            *e < SETTLED_TOLERANCE_RAD,
            "{name}: {e} rad from its goal after settling"
        );
    }

    group.disable().unwrap();
    assert_eq!(group.state(), GroupState::Connected);
    // A read after disable: the sync write of torque off was handled before the report.
    group.read_state().unwrap();
    drop(group);

    let report = sidecar.stop();
    let joints = report["joints"].as_object().unwrap();
    assert_eq!(joints.len(), 20);
    for (name, j) in joints {
        assert_eq!(
            j["torque_on"], false,
            "{name} still has torque on after disable"
        );
        assert_eq!(j["watchdog_trips"], 0, "{name}");
    }
    assert_eq!(report["limit_violations"], 0);
    assert_eq!(report["packets"]["crc_errors"], 0);
    assert_eq!(report["packets"]["unknown_id"], 0);
    // One goal sync write per soft-start waypoint, per cycle, per settle cycle, plus the
    // goal-at-present of enable.
    let goal_writes = report["packets"]["sync_goal_writes"].as_u64().unwrap();
    let expected = 1
        + (soft.duration_s * soft.rate_hz).round() as u64
        + cycles as u64
        + (SETTLE_S * RATE_HZ) as u64;
    assert_eq!(goal_writes, expected);
    let tracking = report["joints"]["r_el"]["rms_error_rad"].as_f64().unwrap();
    assert!(tracking < TRACKING_RMS_TOLERANCE_RAD, "{tracking}");
    assert!(report["peak_actuator_force_nm"].as_f64().unwrap() <= 5.0 + 1e-9);
}
