//! Benchmark of the motion-capture inputs (not part of CI's test run), JSON on stdout or
//! `--out FILE`:
//!
//! - decode rate, frames/s: a 2-skeleton NatNet 4.1 frame (`decode_server_message`), the same
//!   frame through the whole NatNet source path (decode, bone composition of local poses,
//!   preset mapping onto SMPL-22), a 23-segment MXTP sample in one datagram and split over
//!   three (decode, reassembly, mapping);
//! - ingest latency p50 / p99, ms: from a datagram's receipt (the source's receive stamp) to
//!   the ingest's output frame (validated, resampled to 30 fps, refitted). The engine's partner
//!   history is one `PartnerHistory::extend` past that output (a mutex and a copy) and is not
//!   reachable from outside a running daemon, so the figure stops at the ingest's output. Both
//!   sources run on loopback against the simulated peers of `daemon/tests/support`.
//!
//! ```sh
//! cargo build --release --workspace --examples
//! target/release/examples/mocap_input_bench --seconds 5 --out mocap-bench.json
//! ```

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/support/mocap_peers.rs"]
mod mocap_peers;

use std::collections::BTreeMap;
use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::json;
use symoflow_daemon::input::ingest::{Ingest, IngestConfig};
use symoflow_daemon::input::mxtp::decode::{
    Reassembler, decode_header, decode_pose_items, encode_pose_sample,
};
use symoflow_daemon::input::mxtp::from_smpl::mvn_sample;
use symoflow_daemon::input::mxtp::{LengthUnit, MxtpConfig, MxtpSource};
use symoflow_daemon::input::natnet::decode::{
    BonePoses, NatNetVersion, ServerInfo, decode_server_message,
};
use symoflow_daemon::input::natnet::encode::{
    encode_frame, encode_model_definitions, encode_server_info,
};
use symoflow_daemon::input::natnet::{NatNetConfig, NatNetSource, NatNetTransport, StreamUpAxis};
use symoflow_daemon::input::{Clock, PartnerSource};
use symoflow_drivers::SystemClock;

use mocap_peers::{FakeMotive, FakeMvn, MotiveScript, motive_frame, motive_models, partner_motion};

/// Seconds of a latency run not measured.
const WARM_UP_S: f64 = 0.5;

/// Calls `f` for about `seconds`; returns calls per second.
fn rate(seconds: f64, mut f: impl FnMut()) -> f64 {
    let t0 = Instant::now();
    let mut n = 0u64;
    while t0.elapsed().as_secs_f64() < seconds {
        for _ in 0..256 {
            f();
        }
        n += 256;
    }
    n as f64 / t0.elapsed().as_secs_f64()
}

fn percentiles(mut v: Vec<f64>) -> serde_json::Value {
    if v.is_empty() {
        return json!(null);
    }
    v.sort_by(f64::total_cmp);
    let pick = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    json!({"p50_ms": pick(0.5), "p99_ms": pick(0.99), "max_ms": v[v.len() - 1], "frames": v.len()})
}

/// Runs `source` through an ingest for `seconds`; latency from receipt to ingest output, ms,
/// after a warm-up of [`WARM_UP_S`] (the calibration frames come out together, late by design).
fn ingest_latency(source: &mut dyn PartnerSource, seconds: f64) -> (Vec<f64>, u64) {
    let clock = SystemClock;
    let mut ingest = Ingest::new(IngestConfig::default()).unwrap();
    let mut out = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        if let Some(f) = source.next_frame(Duration::from_millis(20)).unwrap() {
            let _ = ingest.push(f);
            let now = clock.now();
            for g in ingest.drain() {
                if t0.elapsed().as_secs_f64() > WARM_UP_S {
                    out.push(now.saturating_sub(g.receive_time).as_secs_f64() * 1e3);
                }
            }
        }
        ingest.count_source_drops(source.take_drops());
    }
    (out, ingest.ingest_counters().received)
}

fn main() {
    let mut seconds = 3.0f64;
    let mut out_path = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => seconds = args.next().and_then(|s| s.parse().ok()).unwrap_or(3.0),
            "--out" => out_path = args.next(),
            _ => {
                eprintln!("usage: mocap_input_bench [--seconds S] [--out FILE.json]");
                std::process::exit(2);
            }
        }
    }
    let per = (seconds / 4.0).max(0.2);
    let motion = Arc::new(partner_motion("wave.npy"));

    // Decode rates.
    let v = NatNetVersion::new(4, 1);
    let script = MotiveScript {
        bone_poses: BonePoses::Local,
        ..MotiveScript::default()
    };
    let frame = encode_frame(&motive_frame(&script, &motion, 42), v);
    let natnet_decode = rate(per, || {
        black_box(decode_server_message(black_box(&frame), Some(v)).unwrap());
    });
    let cfg = NatNetConfig {
        server: "127.0.0.1".into(),
        local: "127.0.0.1".into(),
        transport: NatNetTransport::Unicast,
        command_port: 9,
        up_axis: Some(StreamUpAxis::Y),
        bone_poses: Some(BonePoses::Local),
        ..NatNetConfig::default()
    };
    let clock: Arc<dyn Clock> = Arc::new(SystemClock);
    let mut offline = NatNetSource::open(&cfg, &BTreeMap::new(), clock.clone()).unwrap();
    let info = ServerInfo {
        app_name: "Motive".into(),
        app_version: [3, 1, 0, 0],
        natnet_version: v,
        clock_hz: None,
        data_port: None,
        multicast: None,
        multicast_group: None,
    };
    offline.take_datagram(&encode_server_info(&info), Duration::ZERO);
    offline.take_datagram(
        &encode_model_definitions(&motive_models(&script), v),
        Duration::ZERO,
    );
    let mut t = 0u64;
    let natnet_source = rate(per, || {
        t += 1;
        // Same frame, later stamps: the source's timeline does not care.
        black_box(offline.take_datagram(black_box(&frame), Duration::from_nanos(t)));
    });

    let rest = symoflow_motion::skeleton::rest_positions_on_floor();
    let sample = mvn_sample(1, 10, 0, &rest, LengthUnit::Cm);
    let one = encode_pose_sample(&sample, 23);
    let three = encode_pose_sample(&sample, 8);
    let mut reassembler = Reassembler::default();
    let mut mxtp_rate = |datagrams: &[Vec<u8>]| {
        rate(per, || {
            for d in datagrams {
                let (h, p) = decode_header(d).unwrap();
                let items = decode_pose_items(&h, p).unwrap();
                black_box(reassembler.push(h, items).unwrap().sample);
            }
        })
    };
    let mxtp_one = mxtp_rate(&one);
    let mxtp_three = mxtp_rate(&three);

    // Ingest latency over loopback.
    let motive = FakeMotive::start(0, script, motion.clone());
    let mut live_cfg = cfg.clone();
    live_cfg.command_port = motive.command_addr.port();
    let mut live = NatNetSource::open(&live_cfg, &BTreeMap::new(), clock.clone()).unwrap();
    let (natnet_latency, natnet_frames) = ingest_latency(&mut live, seconds / 2.0);
    let natnet_link = live.link_status();
    drop(motive);

    let mxtp_cfg = MxtpConfig {
        listen: "127.0.0.1:0".into(),
        position_unit: Some(LengthUnit::Cm),
        ..MxtpConfig::default()
    };
    let mut mxtp = MxtpSource::open(&mxtp_cfg, &BTreeMap::new(), clock).unwrap();
    let mvn = FakeMvn::start(mxtp.local_addr().unwrap(), 60.0, 8, LengthUnit::Cm, motion);
    let (mxtp_latency, mxtp_frames) = ingest_latency(&mut mxtp, seconds / 2.0);
    let mxtp_link = mxtp.link_status();
    drop(mvn);

    let report = json!({
        "decode_frames_per_s": {
            "natnet_4_1_two_skeletons_decode": natnet_decode,
            "natnet_4_1_two_skeletons_to_smpl22": natnet_source,
            "mxtp_23_segments_one_datagram": mxtp_one,
            "mxtp_23_segments_three_datagrams": mxtp_three,
        },
        "natnet_frame_bytes": frame.len(),
        "ingest_latency_receipt_to_ingest_output": {
            "note": "from the source's receive stamp to the ingest's 30 fps output frame; the engine's history is one mutex-guarded copy further and not reachable outside a running daemon",
            "natnet_120hz_loopback": percentiles(natnet_latency),
            "natnet_frames_received": natnet_frames,
            "mxtp_60hz_three_datagrams_loopback": percentiles(mxtp_latency),
            "mxtp_samples_received": mxtp_frames,
        },
        "link_status": {"natnet": natnet_link, "mxtp": mxtp_link},
        "build": if cfg!(debug_assertions) { "debug" } else { "release" },
    });
    let text = serde_json::to_string_pretty(&report).unwrap();
    match out_path {
        Some(p) => std::fs::write(&p, text + "\n").unwrap(),
        None => {
            use std::io::Write;
            // The report is this program's output.
            let _ = writeln!(std::io::stdout(), "{text}");
        }
    }
}
