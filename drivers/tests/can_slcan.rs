//! The SLCAN transport and the MIT motor group over a pseudo-terminal, against a tiny SLCAN
//! adapter written here (its own ASCII parsing, independent of the crate's line codec) with
//! ideal MIT motors behind it.

#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicBool, AtomicU16, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use serial2::SerialPort;
use symoflow_drivers::can::mit::{self, MitFeedback, MitModel};
use symoflow_drivers::can::{
    CanFrame, CanId, CanTransport, MitGroupConfig, MitMotorConfig, MitMotorGroup, SlcanTransport,
};
use symoflow_drivers::{
    DriverError, GroupState, JointGroup, JointTargets, ManualClock, SoftStart, TransportError,
};

#[derive(Default)]
struct PeerLog {
    commands: Vec<String>,
    frames: Vec<(u32, Vec<u8>)>,
}

struct Peer {
    log: Arc<Mutex<PeerLog>>,
    /// Motor id that stops answering (0 = none).
    silent: Arc<AtomicU16>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

fn hex(s: &str) -> u32 {
    u32::from_str_radix(s, 16).unwrap()
}

/// `refuse` lists commands answered with BELL; `mute` makes the adapter ignore commands.
fn spawn_peer(port: SerialPort, motors: &[u16], refuse: &[&str], mute: bool) -> Peer {
    let log = Arc::new(Mutex::new(PeerLog::default()));
    let silent = Arc::new(AtomicU16::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let motors = motors.to_vec();
    let refuse: Vec<String> = refuse.iter().map(|s| s.to_string()).collect();
    let thread = {
        let (log, silent, stop) = (Arc::clone(&log), Arc::clone(&silent), Arc::clone(&stop));
        std::thread::spawn(move || {
            let mut port = port;
            port.set_read_timeout(Duration::from_millis(2)).unwrap();
            let limits = MitModel::Dm4340.limits();
            let mut pos = vec![0.2f64; motors.len()];
            let mut on = vec![false; motors.len()];
            let mut buf = Vec::new();
            let mut chunk = [0u8; 1024];
            while !stop.load(Ordering::Relaxed) {
                if let Ok(n) = port.read(&mut chunk) {
                    buf.extend_from_slice(&chunk[..n]);
                }
                while let Some(end) = buf.iter().position(|&b| b == b'\r') {
                    let line = String::from_utf8(buf.drain(..=end).collect()).unwrap();
                    let line = line.trim_end_matches('\r').to_string();
                    if !line.starts_with('t') {
                        log.lock().unwrap().commands.push(line.clone());
                        if mute {
                            continue;
                        }
                        let answer: &[u8] = if refuse.contains(&line) {
                            b"\x07"
                        } else {
                            b"\r"
                        };
                        port.write_all(answer).unwrap();
                        continue;
                    }
                    let id = hex(&line[1..4]);
                    let len: usize = line[4..5].parse().unwrap();
                    let data: Vec<u8> = (0..len)
                        .map(|k| hex(&line[5 + 2 * k..7 + 2 * k]) as u8)
                        .collect();
                    log.lock().unwrap().frames.push((id, data.clone()));
                    // Real adapters acknowledge a transmit with `z\r`.
                    port.write_all(b"z\r").unwrap();
                    let Some(i) = motors.iter().position(|&m| u32::from(m) == id) else {
                        continue;
                    };
                    if silent.load(Ordering::Relaxed) == motors[i] {
                        continue;
                    }
                    let d: [u8; 8] = data.try_into().unwrap();
                    match d {
                        mit::ENABLE => on[i] = true,
                        mit::DISABLE => on[i] = false,
                        mit::SET_ZERO => pos[i] = 0.0,
                        mit::CLEAR_FAULT => {}
                        _ if on[i] => {
                            let c = mit::decode_command(&d, &limits).unwrap();
                            if c.kp > 0.0 {
                                pos[i] = c.position_rad;
                            }
                        }
                        _ => {}
                    }
                    let fb = MitFeedback {
                        motor_id: (motors[i] & 0xF) as u8,
                        error: u8::from(on[i]),
                        position_rad: pos[i],
                        velocity_rad_s: 0.0,
                        torque_nm: 0.0,
                        mosfet_temp_c: 35,
                        rotor_temp_c: 33,
                    };
                    let b = mit::encode_feedback(&fb, &limits).unwrap();
                    let mut reply = String::from("t0008");
                    for x in b {
                        reply.push_str(&format!("{x:02X}"));
                    }
                    reply.push('\r');
                    port.write_all(reply.as_bytes()).unwrap();
                }
            }
        })
    };
    Peer {
        log,
        silent,
        stop,
        thread: Some(thread),
    }
}

#[test]
fn start_sends_close_bitrate_open_and_frames_round_trip() {
    let (adapter, host) = SerialPort::pair().unwrap();
    let peer = spawn_peer(adapter, &[1], &["C"], false);
    let mut t = SlcanTransport::from_port(host);
    // A refused close (already closed) is fine.
    t.start(1_000_000).unwrap();
    assert_eq!(peer.log.lock().unwrap().commands, vec!["C", "S8", "O"]);
    let f = CanFrame::new8(CanId::Standard(1), mit::ENABLE);
    t.send(&f).unwrap();
    let reply = t.receive(Duration::from_millis(500)).unwrap().unwrap();
    assert_eq!(reply.id(), CanId::Standard(0));
    assert_eq!(reply.data()[0] & 0xF, 1);
    // The transmit acks (`z\r`) never surface as frames.
    assert_eq!(t.receive(Duration::from_millis(20)).unwrap(), None);
    let ext = CanFrame::new(CanId::Extended(0x0300_007F), &[]).unwrap();
    t.send(&ext).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    t.stop().unwrap();
    let log = peer.log.lock().unwrap();
    assert_eq!(log.frames[0], (1, mit::ENABLE.to_vec()));
    assert!(log.commands.contains(&"T0300007F0".to_string()));
    assert_eq!(t.malformed_lines(), 0);
}

#[test]
fn refused_bitrate_is_a_typed_error() {
    let (adapter, host) = SerialPort::pair().unwrap();
    let _peer = spawn_peer(adapter, &[], &["S6"], false);
    let mut t = SlcanTransport::from_port(host);
    match t.start(500_000) {
        Err(TransportError::AdapterRefused { command }) => assert_eq!(command, "S6"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn mute_adapter_is_a_timeout() {
    let (adapter, host) = SerialPort::pair().unwrap();
    let _peer = spawn_peer(adapter, &[], &[], true);
    let mut t = SlcanTransport::from_port(host);
    assert!(matches!(
        t.start(1_000_000),
        Err(TransportError::AdapterTimeout { .. })
    ));
}

#[test]
fn closed_adapter_is_an_io_error_not_a_panic() {
    let (adapter, host) = SerialPort::pair().unwrap();
    drop(adapter);
    let mut t = SlcanTransport::from_port(host);
    let f = CanFrame::new8(CanId::Standard(1), mit::ENABLE);
    let send = t.send(&f);
    let recv = t.receive(Duration::from_millis(20));
    assert!(
        send.is_err() || recv.is_err(),
        "send {send:?}, receive {recv:?}"
    );
}

fn group_over_slcan(ids: &[u16]) -> (MitMotorGroup<SlcanTransport>, Peer) {
    let (adapter, host) = SerialPort::pair().unwrap();
    let peer = spawn_peer(adapter, ids, &[], false);
    let mut t = SlcanTransport::from_port(host);
    t.start(1_000_000).unwrap();
    let motors = ids
        .iter()
        .map(|&id| MitMotorConfig::new(format!("m{id}"), id, MitModel::Dm4340))
        .collect();
    let mut cfg = MitGroupConfig::new(motors);
    // Generous: the pty and the peer thread share two busy cores with the build.
    cfg.feedback_timeout_ms = 200;
    let g = MitMotorGroup::new(cfg, t)
        .unwrap()
        .with_clock(Arc::new(ManualClock::new()));
    (g, peer)
}

#[test]
fn motor_group_runs_a_scripted_motion_over_slcan() {
    let (mut g, peer) = group_over_slcan(&[1, 2, 3]);
    g.connect().unwrap();
    let s = g.read_state().unwrap();
    assert!((s.positions_rad[2] - 0.2).abs() < 1e-3);
    let soft = SoftStart {
        duration_s: 0.1,
        rate_hz: 50.0,
    };
    g.enable(&JointTargets::positions(vec![0.5, -0.5, 0.0]), &soft)
        .unwrap();
    for k in 0..50 {
        let p = 0.4 * (f64::from(k) * 0.1).sin();
        g.send_targets(&JointTargets::positions(vec![p, -p, 0.5 * p]))
            .unwrap();
        let s = g.read_state().unwrap();
        assert!(
            (s.positions_rad[0] - p).abs() < 25.0 / 65535.0 + 1e-9,
            "{k}"
        );
        assert!((s.positions_rad[1] + p).abs() < 25.0 / 65535.0 + 1e-9);
    }
    g.disable().unwrap();
    assert_eq!(g.state(), GroupState::Connected);
    let log = peer.log.lock().unwrap();
    let last3: Vec<_> = log.frames[log.frames.len() - 3..]
        .iter()
        .map(|(_, d)| d.clone())
        .collect();
    assert_eq!(last3, vec![mit::DISABLE.to_vec(); 3]);
}

#[test]
fn silent_motor_over_slcan_disables_the_group() {
    let (mut g, peer) = group_over_slcan(&[1, 2]);
    g.connect().unwrap();
    g.enable(
        &JointTargets::positions(vec![0.0, 0.0]),
        &SoftStart::IMMEDIATE,
    )
    .unwrap();
    peer.silent.store(2, Ordering::Relaxed);
    match g.send_targets(&JointTargets::positions(vec![0.1, 0.1])) {
        Err(DriverError::MotorNotResponding {
            joint,
            motor_id,
            timeout_ms,
        }) => {
            assert_eq!((joint.as_str(), motor_id, timeout_ms), ("m2", 2, 200));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(g.state(), GroupState::Faulted);
    let want = [(1, mit::DISABLE.to_vec()), (2, mit::DISABLE.to_vec())];
    // The disable frames get no wait for replies; poll the peer's log (bounded).
    for _ in 0..200 {
        {
            let log = peer.log.lock().unwrap();
            if log.frames.len() >= 2 && log.frames[log.frames.len() - 2..] == want[..] {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!(
        "the group did not disable both motors: {:?}",
        peer.log.lock().unwrap().frames
    );
}
