//! ZenohJointGroup and the plain JointState pub/sub between two zenoh sessions in this
//! process, over loopback TCP only (scouting off, a fresh port per test so parallel tests
//! never meet). The robot side is a small fake that echoes the commanded positions.

#![cfg(feature = "zenoh")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use symoflow_drivers::zenoh::{
    JointStateEncoding, JointStateMessage, JointStatePublisher, JointStateSubscriber, Stamp,
    ZenohGroupConfig, ZenohJointConfig, ZenohJointGroup, ZenohPublisher, ZenohSessionConfig,
    ZenohSubscriber, free_loopback_port,
};
use symoflow_drivers::{
    DriverError, GroupState, JointGroup, JointTargets, ManualClock, SoftStart, StopAction,
};

const WAIT: Duration = Duration::from_secs(10);

fn names() -> Vec<String> {
    ["hip", "knee", "ankle"].map(String::from).to_vec()
}

/// Commands the fake robot received, in order.
#[derive(Default)]
struct Seen {
    commands: Vec<JointStateMessage>,
    /// Payloads on `<command key>/validity`.
    validity: Vec<Vec<u8>>,
}

/// A robot on the far side of zenoh: listens on `port`, echoes the last commanded
/// positions as feedback after every command and every 10 ms.
struct FakeRobot {
    seen: Arc<Mutex<Seen>>,
    paused: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FakeRobot {
    fn start(port: u16, encoding: JointStateEncoding, feedback_names: Vec<String>) -> Self {
        let cfg = ZenohGroupConfig {
            encoding,
            ..ZenohGroupConfig::new(vec![], ZenohSessionConfig::default())
        };
        let command_key = cfg.command_key().unwrap();
        let feedback_key = cfg.feedback_key().unwrap();
        let session = ZenohSessionConfig::loopback_listener(port).open().unwrap();
        let seen = Arc::new(Mutex::new(Seen::default()));
        let paused = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, p, st) = (seen.clone(), paused.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let validity =
                ZenohSubscriber::declare(&session, &format!("{command_key}/validity"), 16).unwrap();
            let mut sub = JointStateSubscriber::declare(&session, &command_key, 256).unwrap();
            let mut publ = JointStatePublisher::declare(&session, &feedback_key, encoding).unwrap();
            let n = feedback_names.len();
            let mut q: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
            while !st.load(Ordering::Relaxed) {
                if let Some(m) = sub.recv_timeout(Duration::from_millis(10)).unwrap() {
                    for (name, &v) in m.message.names.iter().zip(&m.message.positions_rad) {
                        if let Some(i) = feedback_names.iter().position(|x| x == name) {
                            q[i] = v;
                        }
                    }
                    s.lock().unwrap().commands.push(m.message);
                }
                while let Some(v) = validity.try_recv().unwrap() {
                    s.lock().unwrap().validity.push(v.payload);
                }
                if !p.load(Ordering::Relaxed) {
                    let fb = JointStateMessage {
                        velocities_rad_s: vec![0.0; n],
                        ..JointStateMessage::positions(
                            Stamp::default(),
                            feedback_names.clone(),
                            q.clone(),
                        )
                    };
                    publ.publish(&fb).unwrap();
                }
            }
            drop(sub);
            drop(validity);
            drop(publ);
            use zenoh::Wait as _;
            session.close().wait().unwrap();
        });
        Self {
            seen,
            paused,
            stop,
            thread: Some(thread),
        }
    }

    fn commands(&self) -> Vec<JointStateMessage> {
        self.seen.lock().unwrap().commands.clone()
    }

    /// Waits until the robot has received `n` commands.
    fn wait_commands(&self, n: usize) -> Vec<JointStateMessage> {
        let deadline = Instant::now() + WAIT;
        loop {
            let c = self.commands();
            if c.len() >= n {
                return c;
            }
            assert!(
                Instant::now() < deadline,
                "{} of {n} commands arrived",
                c.len()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for FakeRobot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn group(port: u16, encoding: JointStateEncoding, stop_action: StopAction) -> ZenohJointGroup {
    let mut cfg = ZenohGroupConfig::new(
        names().into_iter().map(ZenohJointConfig::new).collect(),
        ZenohSessionConfig::loopback_connector(port),
    );
    cfg.encoding = encoding;
    cfg.stop_action = stop_action;
    cfg.feedback_timeout_ms = 2000;
    cfg.connect_timeout_ms = 5000;
    ZenohJointGroup::new(cfg)
        .unwrap()
        .with_clock(Arc::new(ManualClock::new()))
}

/// Reads until the echoed positions satisfy `done` (feedback already in flight when a
/// command went out may describe the one before).
fn read_until(g: &mut ZenohJointGroup, done: impl Fn(&[f64]) -> bool) {
    let mut last = Vec::new();
    for _ in 0..50 {
        last = g.read_state().unwrap().positions_rad;
        if done(&last) {
            return;
        }
    }
    panic!("feedback never reached the target: {last:?}");
}

fn follows_and_refuses_nan(encoding: JointStateEncoding) {
    let port = free_loopback_port().unwrap();
    // The robot lists its joints in another order, with one extra.
    let robot_names = ["ankle", "extra", "hip", "knee"].map(String::from).to_vec();
    let robot = FakeRobot::start(port, encoding, robot_names);
    let mut g = group(port, encoding, StopAction::DisableTorque);
    g.connect().unwrap();
    assert_eq!(g.state(), GroupState::Connected);
    let soft = SoftStart {
        duration_s: 0.1,
        rate_hz: 50.0,
    };
    g.enable(&JointTargets::positions(vec![0.5, -0.25, 0.125]), &soft)
        .unwrap();
    // The robot side was told how long a command stays valid (with the first command).
    robot.wait_commands(1);
    let deadline = Instant::now() + WAIT;
    let v = loop {
        if let Some(v) = robot.seen.lock().unwrap().validity.first().cloned() {
            break v;
        }
        assert!(Instant::now() < deadline, "no validity announced");
        std::thread::sleep(Duration::from_millis(5));
    };
    let v: serde_json::Value = serde_json::from_slice(&v).unwrap();
    assert_eq!(v["valid_for_ms"], 200);
    assert_eq!(v["command_key"], g.command_key());
    // Feedback mapped back into the group's order; the soft start ended on the target.
    let tol = if encoding == JointStateEncoding::Compact {
        1e-6
    } else {
        0.0
    };
    read_until(&mut g, |q| {
        q.iter()
            .zip([0.5, -0.25, 0.125])
            .all(|(q, want)| (q - want).abs() <= tol)
    });
    let sent = g.counters().commands_sent;
    assert_eq!(sent, 5);

    let err = g
        .send_targets(&JointTargets::positions(vec![0.0, f64::NAN, 0.0]))
        .unwrap_err();
    assert!(matches!(err, DriverError::InvalidTarget { ref joint, .. } if joint == "knee"));
    let err = g
        .send_targets(&JointTargets::positions(vec![0.0, 0.0]))
        .unwrap_err();
    assert!(matches!(err, DriverError::TargetCount { .. }));
    assert_eq!(g.counters().commands_sent, sent);
    assert_eq!(g.state(), GroupState::Enabled);
    // Out of range: clamped to pi and counted.
    g.send_targets(&JointTargets::positions(vec![0.0, 4.0, 0.0]))
        .unwrap();
    read_until(&mut g, |q| (q[1] - std::f64::consts::PI).abs() <= 1e-6);
    assert_eq!(g.counters().targets_clamped, 1);
    g.disable().unwrap();
    let cmds = robot.wait_commands(7);
    assert_eq!(cmds.len(), 7, "only valid commands reach the robot");
    assert!(cmds.iter().all(|c| c.names == names()));
    assert!(
        cmds.iter()
            .all(|c| c.positions_rad.iter().all(|v| v.is_finite()))
    );
    // The last one is the names-only torque-off command.
    let off = cmds.last().unwrap();
    assert!(off.positions_rad.is_empty() && off.velocities_rad_s.is_empty());
    assert_eq!(g.state(), GroupState::Connected);
}

#[test]
fn group_follows_a_cdr_robot_and_refuses_nan_before_sending() {
    follows_and_refuses_nan(JointStateEncoding::Cdr);
}

#[test]
fn group_follows_a_compact_robot_and_refuses_nan_before_sending() {
    follows_and_refuses_nan(JointStateEncoding::Compact);
}

#[test]
fn silent_robot_is_a_feedback_timeout_and_the_stop_action() {
    let port = free_loopback_port().unwrap();
    let robot = FakeRobot::start(port, JointStateEncoding::Cdr, names());
    let mut g = group(port, JointStateEncoding::Cdr, StopAction::Damp);
    g.connect().unwrap();
    g.enable(
        &JointTargets::positions(vec![0.1; 3]),
        &SoftStart::IMMEDIATE,
    )
    .unwrap();
    robot.paused.store(true, Ordering::Relaxed);
    // Let feedback already in flight arrive, so the next read has nothing new.
    std::thread::sleep(Duration::from_millis(100));
    g.send_targets(&JointTargets::positions(vec![0.2; 3]))
        .unwrap();
    let err = g.read_state().unwrap_err();
    assert!(
        matches!(err, DriverError::FeedbackTimeout { ref key, timeout_ms: 2000 } if key == "joint_states"),
        "{err}"
    );
    assert_eq!(g.state(), GroupState::Faulted);
    // The stop action (damp: no positions, zero velocities) went out after the fault.
    let cmds = robot.wait_commands(3);
    let last = cmds.last().unwrap();
    assert!(last.positions_rad.is_empty());
    assert_eq!(last.velocities_rad_s, vec![0.0; 3]);
    let err = g
        .send_targets(&JointTargets::positions(vec![0.2; 3]))
        .unwrap_err();
    assert!(matches!(err, DriverError::NotEnabled { .. }));
}

#[test]
fn a_command_while_holding_follows_again() {
    let port = free_loopback_port().unwrap();
    let robot = FakeRobot::start(port, JointStateEncoding::Cdr, names());
    let mut g = group(port, JointStateEncoding::Cdr, StopAction::Hold);
    g.connect().unwrap();
    g.enable(
        &JointTargets::positions(vec![0.1; 3]),
        &SoftStart::IMMEDIATE,
    )
    .unwrap();
    g.hold().unwrap();
    assert_eq!(g.state(), GroupState::Holding);
    // The daemon's latched hold sends the held pose again every tick.
    g.send_targets(&JointTargets::positions(vec![0.2; 3]))
        .unwrap();
    assert_eq!(g.state(), GroupState::Enabled);
    let cmds = robot.wait_commands(3);
    assert_eq!(cmds[2].positions_rad, vec![0.2; 3]);
}

#[test]
fn a_fault_with_torque_off_sends_torque_off_not_the_stop_action() {
    let port = free_loopback_port().unwrap();
    let robot = FakeRobot::start(port, JointStateEncoding::Cdr, names());
    let mut g = group(port, JointStateEncoding::Cdr, StopAction::Damp);
    g.connect().unwrap();
    robot.paused.store(true, Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(100));
    // Feedback already in flight when the robot paused is read first; then nothing comes.
    if g.read_state().is_ok() {
        g.read_state().unwrap_err();
    }
    assert_eq!(g.state(), GroupState::Faulted);
    // Damping would turn torque on; the group was never enabled.
    let cmds = robot.wait_commands(1);
    assert_eq!(cmds.len(), 1);
    assert!(cmds[0].positions_rad.is_empty() && cmds[0].velocities_rad_s.is_empty());
}

#[test]
fn nobody_there_is_a_feedback_timeout_at_connect() {
    let port = free_loopback_port().unwrap();
    let mut cfg = ZenohGroupConfig::new(
        vec![ZenohJointConfig::new("a")],
        ZenohSessionConfig::loopback_connector(port),
    );
    cfg.connect_timeout_ms = 300;
    let mut g = ZenohJointGroup::new(cfg).unwrap();
    let err = g.connect().unwrap_err();
    assert!(
        matches!(
            err,
            DriverError::FeedbackTimeout {
                timeout_ms: 300,
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(g.state(), GroupState::Disconnected);
}

#[test]
fn feedback_without_a_joint_of_the_group_is_refused_at_connect() {
    let port = free_loopback_port().unwrap();
    let _robot = FakeRobot::start(port, JointStateEncoding::Cdr, vec!["hip".into()]);
    let mut g = group(port, JointStateEncoding::Cdr, StopAction::DisableTorque);
    let err = g.connect().unwrap_err();
    assert!(
        matches!(err, DriverError::FeedbackMissingJoint { ref joint, .. } if joint == "knee"),
        "{err}"
    );
}

#[test]
fn plain_pub_sub_carries_bytes_and_both_encodings() {
    let port = free_loopback_port().unwrap();
    let a = ZenohSessionConfig::loopback_listener(port).open().unwrap();
    let b = ZenohSessionConfig::loopback_connector(port).open().unwrap();
    let raw_sub = ZenohSubscriber::declare(&b, "telemetry/**", 8).unwrap();
    let mut js_sub = JointStateSubscriber::declare(&b, "robot/*/joints", 64).unwrap();
    let raw = ZenohPublisher::declare(&a, "telemetry/loop").unwrap();
    let mut cdr =
        JointStatePublisher::declare(&a, "robot/cdr/joints", JointStateEncoding::Cdr).unwrap();
    let mut compact =
        JointStatePublisher::declare(&a, "robot/compact/joints", JointStateEncoding::Compact)
            .unwrap()
            .with_names_every(1000);
    let msg = JointStateMessage {
        frame_id: "base".into(),
        ..JointStateMessage::positions(Stamp { sec: 5, nanosec: 6 }, names(), vec![0.25, -1.5, 3.0])
    };
    // Until the subscriptions have propagated, samples go nowhere: retry, never sleep blindly.
    let deadline = Instant::now() + WAIT;
    let got = loop {
        raw.put(b"{\"tick\":1}").unwrap();
        if let Some(p) = raw_sub.recv_timeout(Duration::from_millis(20)).unwrap() {
            break p;
        }
        assert!(Instant::now() < deadline, "no raw sample");
    };
    assert_eq!(got.key, "telemetry/loop");
    assert_eq!(got.payload, b"{\"tick\":1}");

    let mut by_encoding = std::collections::HashMap::new();
    let deadline = Instant::now() + WAIT;
    while by_encoding.len() < 2 || by_encoding.values().any(|&(n, _)| n < 3) {
        assert!(Instant::now() < deadline, "{by_encoding:?}");
        cdr.publish(&msg).unwrap();
        compact.publish(&msg).unwrap();
        while let Ok(Some(r)) = js_sub.recv_timeout(Duration::from_millis(10)) {
            let e = by_encoding.entry(r.encoding).or_insert((0, r.clone()));
            e.0 += 1;
            e.1 = r;
        }
    }
    let (_, c) = &by_encoding[&JointStateEncoding::Cdr];
    assert_eq!((c.key.as_str(), c.seq), ("robot/cdr/joints", None));
    assert_eq!(c.message, msg);
    let (_, k) = &by_encoding[&JointStateEncoding::Compact];
    assert_eq!(k.key, "robot/compact/joints");
    // Later compact messages carried no names: the subscriber filled them in by id.
    assert!(k.seq.unwrap() >= 2);
    assert_eq!(k.message.names, names());
    assert_eq!(k.message.positions_rad, msg.positions_rad);
    assert_eq!(k.message.frame_id, "");
    // A NaN is refused by the publisher.
    let mut bad = msg.clone();
    bad.positions_rad[2] = f64::INFINITY;
    assert!(cdr.publish(&bad).is_err());
}

#[test]
fn group_config_parses_from_toml_and_names_bad_keys() {
    let text = r#"
        encoding = "compact"
        namespace = "/op3"
        feedback_timeout_ms = 50
        stop_action = "hold"
        [session]
        connect = ["tcp/127.0.0.1:7447"]
        [[joints]]
        name = "l_el"
        min_position_rad = -1.0
        max_position_rad = 1.0
    "#;
    let cfg: ZenohGroupConfig = toml::from_str(text).unwrap();
    cfg.validate().unwrap();
    assert_eq!(cfg.command_key().unwrap(), "symoflow/op3/joint_command");
    assert_eq!(cfg.feedback_key().unwrap(), "symoflow/op3/joint_states");
    assert!(!cfg.session.multicast_scouting && !cfg.session.gossip_scouting);
    assert!(toml::from_str::<ZenohGroupConfig>("joints = []\nbogus = 1").is_err());
    let mut bad = cfg.clone();
    bad.command_topic = "/a//b".into();
    assert!(matches!(bad.validate(), Err(DriverError::Config { .. })));
    let mut bad = cfg.clone();
    bad.session.listen = vec!["127.0.0.1:7447".into()];
    assert!(matches!(bad.validate(), Err(DriverError::Config { ref key, .. }) if key == "session"));
    let mut bad = cfg;
    bad.feedback_topic = bad.command_topic.clone();
    assert!(bad.validate().is_err());
}
