//! The daemon in-process on the mock OP3 with a replayed partner and the shipped model: the
//! robot moves, its motion depends on the partner, and the counters add up.
//!
//! Needs the MiniLM text encoder the shipped model was trained with (installed into the
//! project's venv by `scripts/setup-python.sh`); without it this test fails and says so.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use symoflow_daemon::config::DaemonConfig;
use symoflow_daemon::control::ControlState;
use symoflow_daemon::{Daemon, ExitReason, Status, paths};
use symoflow_drivers::SystemClock;

const RUN_S: f64 = 7.0;

fn config(partner: &str) -> DaemonConfig {
    let mut c = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    c.partner.file = Some(format!("partners/{partner}").into());
    c.control.soft_start_s = 0.5;
    c
}

fn run(partner: &str) -> Status {
    let d = Daemon::start(config(partner), Arc::new(SystemClock)).unwrap();
    std::thread::sleep(Duration::from_secs_f64(RUN_S));
    let s = d.status();
    assert_eq!(s.exit, None, "{s:#?}");
    let fin = d.shutdown();
    assert_eq!(fin.exit, Some(ExitReason::Stopped));
    assert_eq!(fin.control.state, ControlState::Stopped);
    fin
}

#[test]
fn the_mock_robot_reacts_to_the_partner_and_the_counters_add_up() {
    let a = run("wave.npy");
    let b = run("handshake.npy");
    for s in [&a, &b] {
        let (c, e, i) = (&s.control, &s.engine, &s.input);
        // 30 fps in, hops every 8 frames after the first hop.
        assert!(i.received >= 150, "{i:?}");
        // A looped clip that ends away from where it starts may drop its seam as jumps.
        let other: u64 = i
            .drops
            .iter()
            .filter(|(k, _)| *k != "jump")
            .map(|(_, v)| v)
            .sum();
        assert_eq!(other, 0, "{i:?}");
        assert!(
            e.partner_frames <= i.ingested && i.ingested <= i.received + 1,
            "{i:?} {e:?}"
        );
        assert!(e.hops >= 10, "{e:?}");
        assert_eq!(e.hops, e.plans_published + e.errors, "{e:?}");
        assert_eq!(e.errors, 0, "{e:?}");
        assert!(
            c.plans_taken >= 5 && c.plans_taken <= e.plans_published,
            "{c:?}"
        );
        // 100 Hz for ~7 s.
        assert!(c.ticks >= 500, "{c:?}");
        assert_eq!(c.non_finite_targets, 0);
        // The arms moved.
        let arm_travel: f64 = c
            .joints
            .iter()
            .zip(&c.travel_rad)
            .filter(|(n, _)| n.contains("sho") || n.contains("el"))
            .map(|(_, t)| t)
            .sum();
        assert!(arm_travel > 0.5, "arm travel {arm_travel} rad: {c:?}");
        // Mock hardware echoes the command.
        for (m, q) in c.measured_rad.iter().zip(&c.commanded_rad) {
            assert!((m - q).abs() < 1e-9);
        }
    }
    // Another partner, another reaction.
    let diff: f64 = a
        .control
        .travel_rad
        .iter()
        .zip(&b.control.travel_rad)
        .map(|(x, y)| (x - y).abs())
        .sum();
    assert!(diff > 0.3, "travel differs by {diff} rad only");
}

#[test]
fn the_pipeline_bench_measures_every_figure() {
    use symoflow_daemon::bench::{PipelineBenchOptions, bench_pipeline};
    let config = DaemonConfig::from_file(&paths::configs_dir().join("g1-mock.toml")).unwrap();
    let opts = PipelineBenchOptions {
        config,
        latency_frames: 50,
        jitter_rate_hz: 200.0,
        jitter_s: 0.5,
        hops: 2,
        paper: false,
    };
    let b = bench_pipeline(&opts).unwrap();
    assert_eq!(b.command_latency_ms.count, 50);
    assert!(b.command_latency_ms.p99.unwrap() > 0.0);
    // 0.5 s at 200 Hz, give or take the ticks a busy machine misses.
    assert!(b.ticks + b.missed_ticks >= 80, "{b:?}");
    assert_eq!(b.hop_shipped.whole_ms.count, 2);
    assert_eq!(b.hop_shipped.infill_ms.count, 2);
    assert!(b.hop_paper.is_none());
    assert!(b.peak_rss_mb.unwrap() > 10.0);
    assert!(b.peak_rss_with_paper_mb.is_none());
    let json = serde_json::to_value(&b).unwrap();
    assert!(json["goals"]["command_latency_p99_ms"][0].as_f64() == Some(2.0));
}

/// `control.realtime_priority`: the control thread runs under SCHED_FIFO, or the status says
/// why not (never silently at normal priority); the robot runs either way.
#[test]
fn a_realtime_control_thread_is_applied_or_its_refusal_reported() {
    let mut c = config("wave.npy");
    c.control.realtime_priority = Some(20);
    let d = Daemon::start(c, Arc::new(SystemClock)).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let s = d.shutdown();
    assert!(s.control.ticks > 50, "{}", s.control.ticks);
    match (s.control.realtime_priority, &s.control.realtime_error) {
        (Some(20), None) => {}
        (None, Some(e)) => assert!(e.contains("SCHED_FIFO priority 20 refused"), "{e}"),
        other => panic!("neither applied nor refused: {other:?}"),
    }
}
