//! Bench: 20-servo sync write + sync read cycles against the emulator over a pty pair, and
//! SLCAN frame round trips over a pty pair. Writes medians as JSON to the path given.
//!
//! `cargo run -p symoflow-drivers --example bench_dynamixel --features emulator -- out.json`

use std::io::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serial2::SerialPort;
use symoflow_drivers::can::{CanFrame, CanId, CanTransport, SlcanTransport};
use symoflow_drivers::dynamixel::{
    DynamixelConfig, DynamixelEmulator, DynamixelJointConfig, DynamixelJointGroup, x_series,
};
use symoflow_drivers::{JointGroup, JointTargets, ManualClock, SoftStart};

const SERVOS: u8 = 20;
const CYCLES: usize = 500;
const REPEATS: usize = 5;
const SLCAN_FRAMES: usize = 2000;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn dynamixel_run() -> Result<(f64, Vec<f64>), Box<dyn std::error::Error>> {
    let (device, host) = SerialPort::pair()?;
    let servos: Vec<(u8, u16)> = (1..=SERVOS)
        .map(|id| (id, x_series::model_number::XM430_W350))
        .collect();
    let _emulator = DynamixelEmulator::spawn(device, &servos)?;
    let joints = (1..=SERVOS)
        .map(|id| DynamixelJointConfig::new(format!("j{id}"), id))
        .collect();
    let mut group = DynamixelJointGroup::new(DynamixelConfig::new(joints), host)?
        .with_clock(Arc::new(ManualClock::new()));
    group.connect()?;
    group.enable(
        &JointTargets::positions(vec![0.0; usize::from(SERVOS)]),
        &SoftStart::IMMEDIATE,
    )?;
    let mut latencies_ms = Vec::with_capacity(CYCLES);
    let start = Instant::now();
    for k in 0..CYCLES {
        let p = 0.5 * (k as f64 * 0.01).sin();
        let t0 = Instant::now();
        group.send_targets(&JointTargets::positions(vec![p; usize::from(SERVOS)]))?;
        group.read_state()?;
        latencies_ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let rate = CYCLES as f64 / start.elapsed().as_secs_f64();
    group.disable()?;
    Ok((rate, latencies_ms))
}

/// An SLCAN adapter that echoes every frame line back, as a loopback bus would.
fn slcan_echo_peer(port: SerialPort, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut port = port;
        let _ = port.set_read_timeout(Duration::from_millis(5));
        let mut buf = Vec::new();
        let mut chunk = [0u8; 4096];
        while !stop.load(Ordering::Relaxed) {
            if let Ok(n) = port.read(&mut chunk) {
                buf.extend_from_slice(&chunk[..n]);
            }
            while let Some(end) = buf.iter().position(|&b| b == b'\r') {
                let line: Vec<u8> = buf.drain(..=end).collect();
                let reply: &[u8] = if line[0] == b't' || line[0] == b'T' {
                    &line
                } else {
                    b"\r"
                };
                let _ = port.write_all(reply);
            }
        }
    })
}

fn slcan_run() -> Result<(f64, Vec<f64>), Box<dyn std::error::Error>> {
    let (adapter, host) = SerialPort::pair()?;
    let stop = Arc::new(AtomicBool::new(false));
    let peer = slcan_echo_peer(adapter, Arc::clone(&stop));
    let mut t = SlcanTransport::from_port(host);
    t.start(1_000_000)?;
    let frame = CanFrame::new8(CanId::Standard(0x141), [1, 2, 3, 4, 5, 6, 7, 8]);
    let mut rtt_ms = Vec::with_capacity(SLCAN_FRAMES);
    let start = Instant::now();
    for _ in 0..SLCAN_FRAMES {
        let t0 = Instant::now();
        t.send(&frame)?;
        match t.receive(Duration::from_millis(100))? {
            Some(f) if f == frame => {}
            other => return Err(format!("echo mismatch: {other:?}").into()),
        }
        rtt_ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let rate = SLCAN_FRAMES as f64 / start.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    let _ = peer.join();
    Ok((rate, rtt_ms))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .ok_or("usage: bench_dynamixel OUT.json")?;
    let mut dxl_rates = Vec::new();
    let mut dxl_lat = Vec::new();
    let mut can_rates = Vec::new();
    let mut can_rtt = Vec::new();
    for _ in 0..REPEATS {
        let (r, mut l) = dynamixel_run()?;
        dxl_rates.push(r);
        dxl_lat.push(median(&mut l));
        let (r, mut l) = slcan_run()?;
        can_rates.push(r);
        can_rtt.push(median(&mut l));
    }
    let report = serde_json::json!({
        "dynamixel": {
            "servos": SERVOS,
            "cycles_per_run": CYCLES,
            "runs": REPEATS,
            "cycle": "one sync write of goals + one sync read of present current/velocity/position",
            "median_cycles_per_s": median(&mut dxl_rates),
            "median_round_trip_ms": median(&mut dxl_lat),
        },
        "slcan": {
            "frames_per_run": SLCAN_FRAMES,
            "runs": REPEATS,
            "measure": "send one 8-byte frame, receive its echo from a pty peer",
            "median_frames_per_s": median(&mut can_rates),
            "median_round_trip_ms": median(&mut can_rtt),
        },
        "transport": "in-process pseudo-terminal pair (no UART baud limit)",
    });
    let mut f = std::fs::File::create(&out)?;
    writeln!(f, "{}", serde_json::to_string_pretty(&report)?)?;
    eprintln!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
