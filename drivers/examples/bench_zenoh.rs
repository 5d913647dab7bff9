//! Bench: JointState over zenoh between two peer sessions on loopback TCP (20 joints, with
//! positions, velocities and efforts): round-trip latency (publish, echo by the other
//! session, receive and decode) and one-way messages per second, in CDR and in the compact
//! encoding. Writes medians as JSON to the path given.
//!
//! `cargo run -p symoflow-drivers --example bench_zenoh --release -- out.json`

use std::io::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use symoflow_drivers::zenoh::{
    JointStateEncoding, JointStateMessage, JointStatePublisher, JointStateSubscriber, Stamp,
    ZenohPublisher, ZenohSessionConfig, ZenohSubscriber, encode_cdr, encode_compact,
    free_loopback_port,
};

const JOINTS: usize = 20;
const ROUND_TRIPS: usize = 2000;
const BURST: usize = 20_000;
const REPEATS: usize = 3;

type BenchResult<T> = Result<T, Box<dyn std::error::Error>>;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn message() -> JointStateMessage {
    JointStateMessage {
        stamp: Stamp { sec: 1, nanosec: 0 },
        frame_id: String::new(),
        names: (0..JOINTS).map(|i| format!("joint_{i:02}")).collect(),
        positions_rad: (0..JOINTS).map(|i| i as f64 * 0.01).collect(),
        velocities_rad_s: vec![0.0; JOINTS],
        efforts_nm: vec![0.5; JOINTS],
    }
}

/// Publish until a message comes back decoded. Until the route exists messages are lost, and
/// a compact one that refers to names sent before is `UnknownNames`: both mean "not yet".
fn wait_for_route(
    publ: &mut JointStatePublisher,
    sub: &mut JointStateSubscriber,
    msg: &JointStateMessage,
) -> BenchResult<()> {
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        publ.publish(msg)?;
        if let Ok(Some(_)) = sub.recv_timeout(Duration::from_millis(20)) {
            return Ok(());
        }
    }
    Err("no route between the two sessions within 10 s".into())
}

/// Median and p99 round trip in microseconds.
fn round_trip(encoding: JointStateEncoding) -> BenchResult<(f64, f64)> {
    let port = free_loopback_port()?;
    let a = ZenohSessionConfig::loopback_listener(port).open()?;
    let b = ZenohSessionConfig::loopback_connector(port).open()?;
    let stop = Arc::new(AtomicBool::new(false));
    // The echo forwards raw payloads: the far side of a driver does not re-encode either.
    let echo_in = ZenohSubscriber::declare(&b, "bench/ping", 1024)?;
    let echo_out = ZenohPublisher::declare(&b, "bench/pong")?;
    let s = stop.clone();
    let echo = std::thread::spawn(move || {
        while !s.load(Ordering::Relaxed) {
            if let Ok(Some(p)) = echo_in.recv_timeout(Duration::from_millis(10)) {
                let _ = echo_out.put(&p.payload);
            }
        }
    });
    let mut sub = JointStateSubscriber::declare(&a, "bench/pong", 1024)?;
    let mut publ = JointStatePublisher::declare(&a, "bench/ping", encoding)?;
    let msg = message();
    // Wait for the route in both directions.
    wait_for_route(&mut publ, &mut sub, &msg)?;
    while sub.try_recv()?.is_some() {}
    let mut lat = Vec::with_capacity(ROUND_TRIPS);
    for _ in 0..ROUND_TRIPS {
        let t0 = Instant::now();
        publ.publish(&msg)?;
        if sub.recv_timeout(Duration::from_secs(1))?.is_none() {
            return Err("round trip lost".into());
        }
        lat.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    stop.store(true, Ordering::Relaxed);
    let _ = echo.join();
    lat.sort_by(f64::total_cmp);
    let p99 = lat[lat.len() * 99 / 100];
    Ok((median(&mut lat), p99))
}

/// Messages per second received (and decoded) from a publisher sending as fast as it can.
fn throughput(encoding: JointStateEncoding) -> BenchResult<(f64, f64)> {
    let port = free_loopback_port()?;
    let a = ZenohSessionConfig::loopback_listener(port).open()?;
    let b = ZenohSessionConfig::loopback_connector(port).open()?;
    let mut sub = JointStateSubscriber::declare(&b, "bench/burst", BURST)?;
    let mut publ = JointStatePublisher::declare(&a, "bench/burst", encoding)?;
    let msg = message();
    wait_for_route(&mut publ, &mut sub, &msg)?;
    while sub.try_recv()?.is_some() {}
    let t0 = Instant::now();
    for _ in 0..BURST {
        publ.publish(&msg)?;
    }
    let mut got = 0usize;
    while got < BURST {
        match sub.recv_timeout(Duration::from_millis(200))? {
            Some(_) => got += 1,
            None => break,
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    Ok((got as f64 / secs, got as f64 / BURST as f64))
}

fn main() -> BenchResult<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "bench_zenoh.json".into());
    let msg = message();
    let mut results = Vec::new();
    for (name, encoding, bytes) in [
        ("cdr", JointStateEncoding::Cdr, encode_cdr(&msg)?.len()),
        (
            "compact",
            JointStateEncoding::Compact,
            encode_compact(&msg, 0, false)?.len(),
        ),
    ] {
        let mut p50 = Vec::new();
        let mut p99 = Vec::new();
        let mut rate = Vec::new();
        let mut delivered = Vec::new();
        for _ in 0..REPEATS {
            let (a, b) = round_trip(encoding)?;
            p50.push(a);
            p99.push(b);
            let (r, d) = throughput(encoding)?;
            rate.push(r);
            delivered.push(d);
        }
        results.push(format!(
            "    \"{name}\": {{\"payload_bytes\": {bytes}, \"round_trip_us_p50\": {:.1}, \
             \"round_trip_us_p99\": {:.1}, \"messages_per_s\": {:.0}, \"delivered_fraction\": {:.4}}}",
            median(&mut p50),
            median(&mut p99),
            median(&mut rate),
            median(&mut delivered)
        ));
    }
    let json = format!(
        "{{\n  \"joints\": {JOINTS},\n  \"transport\": \"zenoh 1.10.2 peer-to-peer, tcp/127.0.0.1\",\n  \
         \"round_trips\": {ROUND_TRIPS},\n  \"burst\": {BURST},\n  \"repeats\": {REPEATS},\n  \"encodings\": {{\n{}\n  }}\n}}\n",
        results.join(",\n")
    );
    std::fs::File::create(&out)?.write_all(json.as_bytes())?;
    eprint!("{json}");
    Ok(())
}
