//! ReplaySource: real-time pacing under a ManualClock (times advance by 1 / fps), speed,
//! as-fast-as-possible, looping (seq and source time keep increasing), start offset, every
//! file format through `read_motion_file`, bad options, and a replay through the ingest.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use symoflow_daemon::input::{
    Clock, Ingest, IngestConfig, InputError, PartnerSource, Pulled, RawJoints, RawPartnerFrame,
    ReplayOptions, ReplaySource,
};
use symoflow_drivers::ManualClock;
use symoflow_motion::io::MotionReadOptions;
use symoflow_motion::testing::{mvnx_string, random_motion};
use symoflow_motion::{Motion, interhuman};

fn at(seq: u64, fps: f64) -> Duration {
    Duration::from_nanos((seq as f64 * 1e9 / fps).round() as u64)
}

fn motion(fps: f32, frames: usize) -> Motion {
    Motion::new(fps, random_motion(5, frames).into_frames()).unwrap()
}

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../motion/tests/data")
        .join(rel)
}

fn replay(m: Motion, options: ReplayOptions, clock: &ManualClock) -> ReplaySource {
    let clock: Arc<dyn Clock> = Arc::new(clock.clone());
    ReplaySource::from_motion("test", m, options, clock).unwrap()
}

/// Every frame until the source finishes (or `limit` frames).
fn collect(src: &mut ReplaySource, timeout: Duration, limit: usize) -> Vec<RawPartnerFrame> {
    let mut out = Vec::new();
    let mut calls = 0;
    while !src.finished() && out.len() < limit {
        calls += 1;
        assert!(calls < 100_000, "the replay never finished");
        if let Some(f) = src.next_frame(timeout).unwrap() {
            out.push(f);
        }
    }
    out
}

fn positions(f: &RawPartnerFrame) -> [glam::Vec3; 22] {
    match &f.joints {
        RawJoints::Smpl22 { positions, .. } => *positions,
        other => panic!("{other:?}"),
    }
}

#[test]
fn real_time_replay_advances_by_one_frame_period() {
    let clock = ManualClock::new();
    clock.advance(Duration::from_secs(7));
    let m = motion(24.0, 10);
    let mut src = replay(m.clone(), ReplayOptions::default(), &clock);
    let frames = collect(&mut src, Duration::from_secs(1), usize::MAX);
    assert_eq!(frames.len(), 10);
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.seq, i as u64);
        assert_eq!(f.source_time, at(i as u64, 24.0));
        // Paced from the clock's time at the first call.
        assert_eq!(f.receive_time, Duration::from_secs(7) + at(i as u64, 24.0));
        assert_eq!(positions(f), m.frames()[i].positions);
    }
    assert!(src.finished());
    assert_eq!(src.delivered(), 10);
    // After the end: nothing, and the wait is spent on the clock.
    let before = clock.now();
    assert!(src.next_frame(Duration::from_millis(5)).unwrap().is_none());
    assert_eq!(clock.now() - before, Duration::from_millis(5));
}

#[test]
fn a_short_timeout_returns_nothing_until_the_frame_is_due() {
    let clock = ManualClock::new();
    let mut src = replay(motion(30.0, 3), ReplayOptions::default(), &clock);
    assert_eq!(src.next_frame(Duration::ZERO).unwrap().unwrap().seq, 0);
    // Frame 1 is due at 33.3 ms: three 10 ms waits give nothing, the fourth gets it.
    for _ in 0..3 {
        assert!(src.next_frame(Duration::from_millis(10)).unwrap().is_none());
    }
    let f = src.next_frame(Duration::from_millis(10)).unwrap().unwrap();
    assert_eq!(f.seq, 1);
    assert_eq!(f.receive_time, at(1, 30.0));
}

#[test]
fn speed_scales_the_receive_spacing_not_the_source_times() {
    let clock = ManualClock::new();
    let options = ReplayOptions {
        speed: 2.0,
        ..ReplayOptions::default()
    };
    let mut src = replay(motion(30.0, 7), options, &clock);
    let frames = collect(&mut src, Duration::from_secs(1), usize::MAX);
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.source_time, at(i as u64, 30.0));
        assert_eq!(f.receive_time, at(i as u64, 30.0) / 2);
    }
}

#[test]
fn as_fast_as_possible_never_waits() {
    let clock = ManualClock::new();
    let options = ReplayOptions {
        as_fast_as_possible: true,
        ..ReplayOptions::default()
    };
    let mut src = replay(motion(60.0, 50), options, &clock);
    let frames = collect(&mut src, Duration::from_secs(1), usize::MAX);
    assert_eq!(frames.len(), 50);
    assert_eq!(clock.now(), Duration::ZERO);
    assert_eq!(frames[49].source_time, at(49, 60.0));
}

#[test]
fn a_looped_replay_keeps_counting() {
    let clock = ManualClock::new();
    let options = ReplayOptions {
        looped: true,
        ..ReplayOptions::default()
    };
    let m = motion(30.0, 5);
    let mut src = replay(m.clone(), options, &clock);
    let frames = collect(&mut src, Duration::from_secs(1), 12);
    assert_eq!(frames.len(), 12);
    assert!(!src.finished());
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.seq, i as u64);
        assert_eq!(f.source_time, at(i as u64, 30.0));
        assert_eq!(f.receive_time, at(i as u64, 30.0));
        assert_eq!(positions(f), m.frames()[i % 5].positions);
    }
}

#[test]
fn a_start_offset_skips_the_first_frames() {
    let clock = ManualClock::new();
    let options = ReplayOptions {
        start_offset_s: 0.1,
        ..ReplayOptions::default()
    };
    let m = motion(30.0, 10);
    let mut src = replay(m.clone(), options, &clock);
    let frames = collect(&mut src, Duration::from_secs(1), usize::MAX);
    assert_eq!(frames.len(), 7);
    assert_eq!(frames[0].seq, 3);
    assert_eq!(frames[0].source_time, at(3, 30.0));
    assert_eq!(frames[0].receive_time, Duration::ZERO);
    assert_eq!(frames[1].receive_time, at(1, 30.0));
    assert_eq!(positions(&frames[0]), m.frames()[3].positions);
}

#[test]
fn every_motion_file_format_replays() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("partner.npy");
    let m = random_motion(2, 9);
    interhuman::write_person(&npy, &m).unwrap();
    let mvnx = dir.path().join("partner.mvnx");
    std::fs::write(&mvnx, mvnx_string(&random_motion(3, 4))).unwrap();
    for (path, frames) in [
        (npy, 9),
        (mvnx, 4),
        (fixture("bvh/cmu_bvh_zyx.bvh"), 3),
        (fixture("deepmimic/step.txt"), 0),
    ] {
        let clock: Arc<dyn Clock> = Arc::new(ManualClock::new());
        let options = ReplayOptions {
            as_fast_as_possible: true,
            ..ReplayOptions::default()
        };
        let mut src =
            ReplaySource::open(&path, &MotionReadOptions::default(), options, clock).unwrap();
        let name = format!("replay:{}", path.file_name().unwrap().to_string_lossy());
        assert_eq!(src.name(), name);
        let want = if frames == 0 {
            src.motion().len()
        } else {
            frames
        };
        let got = collect(&mut src, Duration::ZERO, usize::MAX);
        assert_eq!(got.len(), want, "{name}");
        assert!(
            got.iter()
                .all(|f| positions(f).iter().all(|p| p.is_finite()))
        );
    }
}

#[test]
fn bad_files_and_options_are_errors_that_name_them() {
    let clock: Arc<dyn Clock> = Arc::new(ManualClock::new());
    let err = ReplaySource::open(
        &PathBuf::from("/no/such/partner.bvh"),
        &MotionReadOptions::default(),
        ReplayOptions::default(),
        clock.clone(),
    )
    .unwrap_err();
    assert!(matches!(err, InputError::Read(_)));
    assert!(err.to_string().contains("/no/such/partner.bvh"), "{err}");

    for (options, key) in [
        (
            ReplayOptions {
                speed: 0.0,
                ..ReplayOptions::default()
            },
            "speed",
        ),
        (
            ReplayOptions {
                speed: f64::NAN,
                ..ReplayOptions::default()
            },
            "speed",
        ),
        (
            ReplayOptions {
                start_offset_s: 1.0,
                ..ReplayOptions::default()
            },
            "start_offset_s",
        ),
    ] {
        match ReplaySource::from_motion("x", motion(30.0, 30), options, clock.clone()) {
            Err(InputError::BadOption { key: k, .. }) => assert_eq!(k, key),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn a_60_fps_replay_through_the_ingest_is_30_fps() {
    let clock = ManualClock::new();
    let m = motion(60.0, 60);
    let mut src = replay(m.clone(), ReplayOptions::default(), &clock);
    let mut ingest = Ingest::new(IngestConfig::default()).unwrap();
    let mut frames = 0;
    while !src.finished() {
        match ingest.pull(&mut src, Duration::from_millis(50)).unwrap() {
            Pulled::Frames(n) => frames += n,
            Pulled::Nothing => {}
            Pulled::Dropped(reason) => panic!("{reason}"),
        }
    }
    let out = ingest.drain();
    assert_eq!(out.len(), frames);
    assert_eq!(out.len(), 30);
    for f in &out {
        let src_frame = &m.frames()[2 * f.index as usize];
        for j in 0..22 {
            assert!((f.frame.positions[j] - src_frame.positions[j]).length() < 1e-4);
        }
        // Completed by the source frame of the same time, received at its due time.
        assert_eq!(f.receive_time, f.stream_time);
    }
}
