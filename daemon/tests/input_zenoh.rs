//! ZenohPartnerSource over loopback TCP (127.0.0.1 only, scouting off, a fresh port per test):
//! SMPL-22 and named skeleton messages arrive as frames stamped with the message's time and the
//! injected clock's; garbage payloads and sequence gaps are counted as drops through the
//! ingest and never stop the source.

#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use glam::Vec3;
use symoflow_daemon::input::{
    Clock, DEFAULT_PARTNER_KEY, DropReason, Ingest, IngestConfig, PartnerMessage, PartnerSource,
    Pulled, RawJoints, RawPartnerFrame, ZenohPartnerConfig, ZenohPartnerSource,
    encode_partner_message,
};
use symoflow_drivers::ManualClock;
use symoflow_drivers::zenoh::{ZenohPublisher, ZenohSessionConfig, free_loopback_port};
use symoflow_motion::bvh::UpAxis;
use symoflow_motion::skeleton::JOINT_NAMES;
use symoflow_motion::testing::random_motion;

const WAIT: Duration = Duration::from_secs(10);

struct Link {
    source: ZenohPartnerSource,
    publisher: ZenohPublisher,
    clock: ManualClock,
    /// Next seq the test may use (the warm-up used the ones before).
    seq: u64,
    _pub_session: symoflow_drivers::zenoh::Session,
}

fn message(seq: u64, pose: &[Vec3; 22]) -> PartnerMessage {
    PartnerMessage {
        seq,
        stamp_s: stamp_s(seq),
        up: UpAxis::Y,
        names: None,
        joints: pose.iter().map(|p| p.to_array()).collect(),
    }
}

/// 32 Hz stamps: exact in binary, so they cross JSON unchanged.
fn stamp_s(seq: u64) -> f64 {
    100.0 + seq as f64 / 32.0
}

/// The daemon's side listens, a publisher connects; returns once a message got through.
fn link() -> Link {
    let port = free_loopback_port().unwrap();
    let clock = ManualClock::new();
    clock.advance(Duration::from_secs(3));
    let shared: Arc<dyn Clock> = Arc::new(clock.clone());
    let config = ZenohPartnerConfig {
        session: ZenohSessionConfig::loopback_listener(port),
        ..ZenohPartnerConfig::default()
    };
    assert_eq!(config.key, DEFAULT_PARTNER_KEY);
    let mut source = ZenohPartnerSource::open(&config, shared).unwrap();
    let pub_session = ZenohSessionConfig::loopback_connector(port).open().unwrap();
    let publisher = ZenohPublisher::declare(&pub_session, DEFAULT_PARTNER_KEY).unwrap();
    let pose = random_motion(1, 1).frames()[0].positions;
    // Until the link is up, messages go nowhere: send numbered probes until one arrives,
    // then take the ones still in flight (in order, so they precede the test's).
    let deadline = Instant::now() + WAIT;
    let mut seq = 0;
    let last = loop {
        assert!(Instant::now() < deadline, "no message got through the link");
        publisher
            .put(&encode_partner_message(&message(seq, &pose)))
            .unwrap();
        seq += 1;
        if let Some(f) = source.next_frame(Duration::from_millis(50)).unwrap() {
            break f.seq;
        }
    };
    let mut newest = last;
    while newest + 1 < seq {
        let f = source.next_frame(WAIT).unwrap().unwrap();
        newest = f.seq;
    }
    let _ = source.take_drops();
    Link {
        source,
        publisher,
        clock,
        seq,
        _pub_session: pub_session,
    }
}

fn receive(source: &mut ZenohPartnerSource, n: usize) -> Vec<RawPartnerFrame> {
    let deadline = Instant::now() + WAIT;
    let mut out = Vec::new();
    while out.len() < n {
        assert!(
            Instant::now() < deadline,
            "{} of {n} frames arrived",
            out.len()
        );
        if let Some(f) = source.next_frame(Duration::from_millis(100)).unwrap() {
            out.push(f);
        }
    }
    out
}

#[test]
fn smpl_and_named_messages_arrive_and_garbage_is_counted() {
    let mut l = link();
    let decode_before = l.source.decode_errors();
    let m = random_motion(4, 6);
    let s0 = l.seq;
    // Three SMPL-22 messages, garbage, a 21-joint message, a named Z-up message, two more.
    for i in 0..3 {
        let msg = message(s0 + i, &m.frames()[i as usize].positions);
        l.publisher.put(&encode_partner_message(&msg)).unwrap();
    }
    l.publisher.put(b"\xff\xfe not json").unwrap();
    let mut short = message(s0 + 3, &m.frames()[3].positions);
    short.joints.pop();
    l.publisher.put(&encode_partner_message(&short)).unwrap();
    let named = format!(
        r#"{{"seq": {}, "stamp_s": 200.5, "up": "z", "names": {:?}, "joints": {:?}}}"#,
        s0 + 4,
        JOINT_NAMES,
        m.frames()[4]
            .positions
            .map(|p| symoflow_motion::frames::yup_to_zup(p).to_array())
    );
    l.publisher.put(named.as_bytes()).unwrap();
    for i in 5..6 {
        let msg = message(s0 + i, &m.frames()[i as usize].positions);
        l.publisher.put(&encode_partner_message(&msg)).unwrap();
    }

    l.clock.advance(Duration::from_millis(250));
    let frames = receive(&mut l.source, 5);
    let seqs: Vec<u64> = frames.iter().map(|f| f.seq).collect();
    assert_eq!(seqs, [s0, s0 + 1, s0 + 2, s0 + 4, s0 + 5]);
    for (f, i) in frames.iter().zip([0usize, 1, 2, 4, 5]) {
        assert_eq!(f.receive_time, Duration::from_millis(3250));
        let want = &m.frames()[i].positions;
        match &f.joints {
            RawJoints::Smpl22 { positions, .. } => {
                assert_eq!(f.source_time, Duration::from_secs_f64(stamp_s(f.seq)));
                for j in 0..22 {
                    assert!((positions[j] - want[j]).length() < 1e-6);
                }
            }
            RawJoints::Named(named) => {
                assert_eq!(i, 4);
                assert_eq!(f.source_time, Duration::from_millis(200_500));
                assert_eq!(named.len(), 22);
                for (j, (name, p)) in named.iter().enumerate() {
                    assert_eq!(name, JOINT_NAMES[j]);
                    // Sent Z up, delivered Y up.
                    assert!((*p - want[j]).length() < 1e-6);
                }
            }
        }
    }
    assert_eq!(l.source.decode_errors() - decode_before, 2);
    // The 21-joint message's seq never arrived as a frame: one missed.
    assert_eq!(l.source.missed(), 1);
    let drops = l.source.take_drops();
    assert_eq!(drops.len(), 3, "{drops:?}");
    assert!(matches!(drops[0], DropReason::Decode { .. }));
    assert!(matches!(drops[2], DropReason::Missed { frames: 1 }));
    assert!(l.source.take_drops().is_empty());
    assert!(!l.source.finished());
}

#[test]
fn the_ingest_counts_what_the_source_could_not_decode() {
    let mut l = link();
    let m = random_motion(5, 20);
    let mut ingest = Ingest::new(IngestConfig {
        calibration_frames: 2,
        ..IngestConfig::default()
    })
    .unwrap();
    for i in 0..10u64 {
        // Garbage before a good message, so it has been read once that one is.
        if i % 3 == 0 {
            l.publisher.put(b"{\"seq\": 1}").unwrap();
        }
        let msg = message(l.seq + i, &m.frames()[i as usize].positions);
        l.publisher.put(&encode_partner_message(&msg)).unwrap();
    }
    let deadline = Instant::now() + WAIT;
    let mut accepted = 0;
    while accepted < 10 {
        assert!(Instant::now() < deadline, "{accepted} of 10 frames");
        match ingest
            .pull(&mut l.source, Duration::from_millis(100))
            .unwrap()
        {
            Pulled::Frames(_) => accepted += 1,
            Pulled::Nothing => {}
            Pulled::Dropped(r) => panic!("{r}"),
        }
    }
    let c = ingest.ingest_counters();
    assert_eq!(c.drops.decode, 4);
    assert_eq!(c.drops.missed, 0);
    assert_eq!(c.accepted, 10);
    let out = ingest.drain();
    // Stamps over 9/32 s: output frames at 0, 1/30, ..., 8/30 s from the first.
    assert_eq!(out.len(), 9);
    assert_eq!(out[0].stream_time, Duration::from_secs_f64(stamp_s(l.seq)));
}

#[test]
fn a_sequence_gap_counts_the_missing_messages() {
    let mut l = link();
    let pose = random_motion(6, 1).frames()[0].positions;
    for seq in [l.seq + 10, l.seq + 11, l.seq + 15] {
        l.publisher
            .put(&encode_partner_message(&message(seq, &pose)))
            .unwrap();
    }
    receive(&mut l.source, 3);
    // Warm-up seqs run to l.seq - 1: 10 missing before the first, 3 before the last.
    assert_eq!(l.source.missed(), 13);
    assert_eq!(
        l.source.take_drops(),
        vec![DropReason::Missed { frames: 13 }]
    );
}
