//! Ingest: resampling to 30 fps (60 and 24 fps sources), named-joint mapping, placement in the
//! robot and model frames, every drop reason counted, causality, calibration (the emitted
//! skeleton is the calibrated one), jump and skeleton recovery, input statistics.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::time::Duration;

use glam::{Quat, Vec3};
use symoflow_daemon::input::{
    DropReason, Ingest, IngestConfig, IngestedFrame, PartnerHistory, PartnerToRobot, RawJoints,
    RawPartnerFrame,
};
use symoflow_motion::bvh::UpAxis;
use symoflow_motion::frames::yup_to_zup;
use symoflow_motion::motion::Frame;
use symoflow_motion::skeleton::{self, JOINT_NAMES, Joint, NUM_JOINTS, PARENTS};
use symoflow_motion::testing::random_motion;

type Pose = [Vec3; NUM_JOINTS];

fn at(seq: u64, fps: f64) -> Duration {
    Duration::from_nanos((seq as f64 * 1e9 / fps).round() as u64)
}

fn raw(seq: u64, source_time: Duration, positions: Pose) -> RawPartnerFrame {
    RawPartnerFrame {
        seq,
        source_time,
        receive_time: source_time,
        joints: RawJoints::Smpl22 {
            positions,
            rotations: None,
        },
    }
}

fn config(calibration_frames: usize) -> IngestConfig {
    IngestConfig {
        calibration_frames,
        ..IngestConfig::default()
    }
}

/// Poses of a random (rigid-bone) motion.
fn poses(seed: u64, n: usize) -> Vec<Pose> {
    random_motion(seed, n).positions()
}

/// A fixed pose translated at `velocity_m_s`, sampled at `fps`.
fn translating(n: usize, fps: f64, velocity_m_s: Vec3) -> Vec<Pose> {
    let base = poses(7, 1)[0];
    (0..n)
        .map(|i| base.map(|p| p + velocity_m_s * (i as f64 / fps) as f32))
        .collect()
}

fn push_all(ingest: &mut Ingest, poses: &[Pose], fps: f64) -> Vec<IngestedFrame> {
    for (i, p) in poses.iter().enumerate() {
        ingest.push(raw(i as u64, at(i as u64, fps), *p)).unwrap();
    }
    ingest.drain()
}

#[track_caller]
fn assert_pose_near(got: &Pose, want: &Pose, tol: f32) {
    for j in 0..NUM_JOINTS {
        let d = (got[j] - want[j]).length();
        assert!(d <= tol, "joint {} off by {d} m", JOINT_NAMES[j]);
    }
}

#[track_caller]
fn assert_consecutive_30fps(out: &[IngestedFrame], t0: Duration) {
    for (k, f) in out.iter().enumerate() {
        assert_eq!(f.index, k as u64);
        assert_eq!(f.stream_time, t0 + at(k as u64, 30.0), "frame {k}");
    }
}

#[test]
fn a_60_fps_source_becomes_30_fps_with_every_other_frame() {
    let src = poses(1, 61);
    let mut ingest = Ingest::new(config(3)).unwrap();
    let out = push_all(&mut ingest, &src, 60.0);
    // Source frames span 0..=1 s: output frames at 0, 1/30, ..., 1 s.
    assert_eq!(out.len(), 31);
    assert_consecutive_30fps(&out, Duration::ZERO);
    for f in &out {
        // Rigid bones: the refit on the calibrated skeleton reproduces the source pose.
        assert_pose_near(&f.frame.positions, &src[2 * f.index as usize], 1e-4);
    }
    let c = ingest.ingest_counters();
    assert_eq!((c.received, c.accepted, c.emitted), (61, 61, 31));
    assert_eq!(c.drops.total(), 0);
}

#[test]
fn a_24_fps_source_is_interpolated_linearly_onto_30_fps() {
    // A translating body: linear interpolation is exact.
    let v = Vec3::new(0.6, 0.0, -0.3);
    let src = translating(25, 24.0, v);
    let mut ingest = Ingest::new(config(3)).unwrap();
    let out = push_all(&mut ingest, &src, 24.0);
    assert_eq!(out.len(), 31);
    assert_consecutive_30fps(&out, Duration::ZERO);
    for f in &out {
        let t = f.index as f32 / 30.0;
        let want = src[0].map(|p| p + v * t);
        assert_pose_near(&f.frame.positions, &want, 1e-4);
    }

    // A moving body: within a few millimetres of the linear interpolation of the source
    // (interpolated poses are refitted onto the calibrated bones).
    let src = poses(2, 49);
    let mut ingest = Ingest::new(config(3)).unwrap();
    let out = push_all(&mut ingest, &src, 24.0);
    assert_eq!(out.len(), 61);
    for f in &out {
        let s = f.index as f64 * 24.0 / 30.0;
        let (i, w) = (s.floor() as usize, (s - s.floor()) as f32);
        let want: Pose = std::array::from_fn(|j| src[i][j].lerp(src[(i + 1).min(48)][j], w));
        assert_pose_near(&f.frame.positions, &want, 5e-3);
    }
}

#[test]
fn the_stream_starts_at_the_first_source_time_not_at_zero() {
    let src = poses(3, 20);
    let mut ingest = Ingest::new(config(2)).unwrap();
    let t0 = Duration::from_millis(1234);
    for (i, p) in src.iter().enumerate() {
        ingest
            .push(raw(i as u64, t0 + at(i as u64, 30.0), *p))
            .unwrap();
    }
    let out = ingest.drain();
    assert_eq!(out.len(), 20);
    assert_consecutive_30fps(&out, t0);
    // A 30 fps source passes through unchanged.
    for f in &out {
        assert_pose_near(&f.frame.positions, &src[f.index as usize], 1e-4);
    }
}

#[test]
fn named_joints_are_mapped_with_the_joint_map() {
    let src = poses(4, 12);
    // The source calls two joints its own way, lists joints out of order and adds a prop.
    let name = |j: usize| match j {
        0 => "Hips".to_string(),
        20 => "LeftHand".to_string(),
        _ => JOINT_NAMES[j].to_ascii_uppercase(),
    };
    let named = |p: &Pose| {
        let mut v: Vec<(String, Vec3)> = (0..NUM_JOINTS).rev().map(|j| (name(j), p[j])).collect();
        v.insert(5, ("Prop".to_string(), Vec3::splat(9.0)));
        RawJoints::Named(v)
    };
    let frame = |i: usize| RawPartnerFrame {
        seq: i as u64,
        source_time: at(i as u64, 30.0),
        receive_time: Duration::ZERO,
        joints: named(&src[i]),
    };

    // Without a map the pelvis has no source.
    let mut unmapped = Ingest::new(config(2)).unwrap();
    assert_eq!(
        unmapped.push(frame(0)),
        Err(DropReason::Unmapped {
            joint: Joint::Pelvis
        })
    );
    assert_eq!(unmapped.counters().unmapped, 1);

    let cfg = IngestConfig {
        joint_map: BTreeMap::from([
            (Joint::Pelvis, "Hips".to_string()),
            (Joint::LeftWrist, "LeftHand".to_string()),
        ]),
        ..config(2)
    };
    let mut ingest = Ingest::new(cfg).unwrap();
    for i in 0..src.len() {
        ingest.push(frame(i)).unwrap();
    }
    let out = ingest.drain();
    assert_eq!(out.len(), src.len());
    for f in &out {
        // SMPL names matched case-insensitively, mapped names exactly, the prop ignored.
        assert_pose_near(&f.frame.positions, &src[f.index as usize], 1e-4);
    }
}

#[test]
fn the_partner_is_placed_in_the_robot_frame_then_the_model_frame() {
    // Source: Z up, pelvis at (0.5, 0, 0.9). Robot: partner origin 1 m ahead, turned 180 deg.
    let base = poses(5, 1)[0];
    let shift = Vec3::new(0.5, 0.9, 0.0) - base[0];
    let yup: Pose = base.map(|p| p + shift);
    let zup: Pose = yup.map(yup_to_zup);
    assert!((zup[0] - Vec3::new(0.5, 0.0, 0.9)).length() < 1e-6);
    let cfg = IngestConfig {
        up_axis: UpAxis::Z,
        partner_to_robot: PartnerToRobot {
            position_m: Vec3::new(1.0, 0.0, 0.0),
            yaw_rad: std::f32::consts::PI,
        },
        ..config(1)
    };
    let mut ingest = Ingest::new(cfg).unwrap();
    ingest.push(raw(0, Duration::ZERO, zup)).unwrap();
    let out = ingest.drain();
    // By hand: Y-up (0.5, 0.9, 0) -> robot axes (0, 0.5, 0.9) -> turned (0, -0.5, 0.9)
    // -> + origin (1, -0.5, 0.9) -> model (y, z, x) = (-0.5, 0.9, 1).
    let pelvis = out[0].frame.positions[0];
    assert!(
        (pelvis - Vec3::new(-0.5, 0.9, 1.0)).length() < 1e-5,
        "{pelvis:?}"
    );
    // The turn is about the vertical: heights are kept, the left side becomes the right.
    let l = Joint::LeftWrist.index();
    let got = out[0].frame.positions[l] - pelvis;
    let want = yup[l] - yup[0];
    assert!((got.y - want.y).abs() < 1e-4);
    assert!((got.x + want.x).abs() < 1e-4 && (got.z + want.z).abs() < 1e-4);
}

#[test]
fn face_robot_places_the_partner_itself_facing_the_robot() {
    // A recording whose partner stands at (3, ., -2) facing 1 rad off its +z.
    let base = poses(5, 1)[0];
    let turn = Quat::from_rotation_y(1.0);
    let pose: Pose = base.map(|p| turn * (p - base[0]) + Vec3::new(3.0, base[0].y, -2.0));
    let cfg = IngestConfig {
        partner_to_robot: PartnerToRobot {
            position_m: Vec3::new(1.2, 0.0, 0.0),
            yaw_rad: std::f32::consts::PI,
        },
        face_robot: true,
        ..config(1)
    };
    let mut ingest = Ingest::new(cfg).unwrap();
    ingest.push(raw(0, Duration::ZERO, pose)).unwrap();
    // A second frame 5 cm further along the recording's x keeps that offset (one anchor).
    let moved: Pose = pose.map(|p| p + Vec3::new(0.05, 0.0, 0.0));
    ingest.push(raw(1, at(1, 30.0), moved)).unwrap();
    let out = ingest.drain();
    let p0 = out[0].frame.positions;
    // Model frame (Y up): robot +x is model +z. The pelvis is 1.2 m ahead of the robot.
    assert!(
        (p0[0].x).abs() < 1e-4 && (p0[0].z - 1.2).abs() < 1e-4,
        "{:?}",
        p0[0]
    );
    // Facing the robot: forward from the hips points back along -z (towards the origin).
    let across = p0[skeleton::FACING_HIPS[0]] - p0[skeleton::FACING_HIPS[1]];
    let forward = Vec3::Y.cross(across).normalize();
    assert!(
        forward.dot(Vec3::new(0.0, 0.0, -1.0)) > 0.999,
        "{forward:?}"
    );
    let step = out[1].frame.positions[0] - p0[0];
    assert!((step.length() - 0.05).abs() < 1e-3, "{step:?}");
}

#[test]
fn every_drop_reason_is_counted_and_nothing_bad_is_passed_on() {
    let src = poses(6, 40);
    let mut ingest = Ingest::new(config(3)).unwrap();
    let mut t = 0u64;
    let mut good = |ingest: &mut Ingest, i: usize| {
        t += 1;
        ingest.push(raw(t, at(t, 30.0), src[i])).unwrap();
        t
    };
    for i in 0..5 {
        good(&mut ingest, i);
    }
    let last_t = at(5, 30.0);

    // NaN position.
    let mut p = src[5];
    p[Joint::RightElbow.index()].y = f32::NAN;
    assert_eq!(
        ingest.push(raw(90, at(6, 30.0), p)),
        Err(DropReason::NonFinite {
            joint: Joint::RightElbow
        })
    );
    // NaN rotation.
    let mut r = raw(91, at(6, 30.0), src[5]);
    let mut rotations = [Quat::IDENTITY; NUM_JOINTS];
    rotations[3] = Quat::from_xyzw(f32::NAN, 0.0, 0.0, 1.0);
    r.joints = RawJoints::Smpl22 {
        positions: src[5],
        rotations: Some(rotations),
    };
    assert_eq!(
        ingest.push(r),
        Err(DropReason::NonFinite {
            joint: Joint::Spine1
        })
    );
    // Same source time as the last accepted frame, then an older one.
    for s in [last_t, at(2, 30.0)] {
        assert!(matches!(
            ingest.push(raw(92, s, src[5])),
            Err(DropReason::TimeNotIncreasing { .. })
        ));
    }
    // A forearm 60% longer than calibrated (the wrist moves ~15 cm: no jump).
    let mut p = src[5];
    let (w, e) = (Joint::LeftWrist.index(), Joint::LeftElbow.index());
    p[w] = p[e] + (p[w] - p[e]) * 1.6;
    match ingest.push(raw(93, at(6, 30.0), p)) {
        Err(DropReason::BoneLength {
            bone,
            length_m,
            calibrated_m,
        }) => {
            assert_eq!(bone, Joint::LeftWrist);
            assert!((length_m / calibrated_m - 1.6).abs() < 1e-3);
        }
        other => panic!("{other:?}"),
    }
    // The whole body 2 m from the last accepted pose in one frame.
    let far = src[4].map(|v| v + Vec3::new(2.0, 0.0, 0.0));
    assert!(matches!(
        ingest.push(raw(94, at(6, 30.0), far)),
        Err(DropReason::Jump { distance_m, .. }) if (distance_m - 2.0).abs() < 1e-4
    ));
    // Named joints without a head.
    let named = RawPartnerFrame {
        seq: 95,
        source_time: at(6, 30.0),
        receive_time: Duration::ZERO,
        joints: RawJoints::Named(
            (0..NUM_JOINTS)
                .filter(|&j| j != Joint::Head.index())
                .map(|j| (JOINT_NAMES[j].to_string(), src[5][j]))
                .collect(),
        ),
    };
    assert_eq!(
        ingest.push(named),
        Err(DropReason::Unmapped { joint: Joint::Head })
    );
    // What a source lost before it had frames.
    ingest.count_source_drops([
        DropReason::Decode {
            error: "not JSON".into(),
        },
        DropReason::Missed { frames: 3 },
    ]);

    for i in 5..10 {
        good(&mut ingest, i);
    }
    let c = ingest.ingest_counters();
    let d = c.drops;
    assert_eq!(
        (d.non_finite, d.time_not_increasing, d.bone_length, d.jump),
        (2, 2, 1, 1)
    );
    assert_eq!((d.unmapped, d.decode, d.missed, d.overflow), (1, 1, 3, 0));
    assert_eq!(d.total(), 11);
    assert_eq!(d.by_reason()["time_not_increasing"], 2);
    assert_eq!(d.by_reason().values().sum::<u64>(), d.total());
    assert_eq!((c.received, c.accepted), (17, 10));
    // Only the ten good frames came out, unchanged.
    let out = ingest.drain();
    assert_eq!(out.len(), 10);
    for (k, f) in out.iter().enumerate() {
        assert!(f.frame.positions.iter().all(|p| p.is_finite()));
        assert_pose_near(&f.frame.positions, &src[k], 1e-4);
    }
    // The counters serialise for the status message.
    let json = serde_json::to_value(d).unwrap();
    assert_eq!(json["bone_length"], 1);
}

#[test]
fn nan_frames_in_a_stream_are_dropped_and_the_stream_goes_on() {
    let src = poses(8, 60);
    let mut ingest = Ingest::new(config(3)).unwrap();
    for (i, p) in src.iter().enumerate() {
        let mut p = *p;
        if i % 7 == 3 {
            p[i % NUM_JOINTS].x = f32::NAN;
        }
        let _ = ingest.push(raw(i as u64, at(i as u64, 60.0), p));
    }
    let out = ingest.drain();
    let dropped = (0..60).filter(|i| i % 7 == 3).count() as u64;
    assert_eq!(ingest.counters().non_finite, dropped);
    assert_eq!(out.len(), 30);
    assert_consecutive_30fps(&out, Duration::ZERO);
    for f in &out {
        assert!(f.frame.positions.iter().all(|p| p.is_finite()));
        assert!(f.frame.rotations.iter().all(|q| q.is_finite()));
    }
}

#[test]
fn the_resampler_never_emits_a_frame_after_the_newest_source_frame() {
    // Irregular source times (8-45 ms apart), random bursts of pushes between drains.
    let src = poses(9, 200);
    let mut ingest = Ingest::new(config(4)).unwrap();
    let mut rng = symoflow_motion::rng::Rng::new(3);
    let mut t = Duration::from_millis(100);
    let mut all = Vec::new();
    for (i, p) in src.iter().enumerate() {
        t += Duration::from_micros(rng.range(8_000.0, 45_000.0) as u64);
        ingest.push(raw(i as u64, t, *p)).unwrap();
        if rng.range(0.0, 1.0) < 0.5 {
            continue;
        }
        let out = ingest.drain();
        for f in &out {
            assert!(
                f.stream_time <= t,
                "frame {} at {:?} > newest {t:?}",
                f.index,
                f.stream_time
            );
        }
        all.extend(out);
        // Complete as well as causal: the next frame's time is after the newest source time.
        if let (Some(first), Some(last)) = (all.first(), all.last()) {
            assert!(first.stream_time + at(last.index + 1, 30.0) > t);
        }
    }
    all.extend(ingest.drain());
    assert_consecutive_30fps(&all, all[0].stream_time);
}

#[test]
fn every_frame_has_the_calibrated_skeleton() {
    // Bones jitter +-8% per frame (within the 25% tolerance); the output's never do.
    let src = poses(10, 40);
    let mut rng = symoflow_motion::rng::Rng::new(1);
    let noisy: Vec<Pose> = src
        .iter()
        .map(|p| {
            let mut q = *p;
            for j in 1..NUM_JOINTS {
                let parent = PARENTS[j].unwrap();
                let s = rng.range(0.92, 1.08);
                let bone = (p[j] - p[parent]) * s;
                // Move the joint's whole subtree with it so only this bone changes.
                let delta = p[parent] + bone - p[j];
                for k in j..NUM_JOINTS {
                    let mut a = Some(k);
                    while let Some(x) = a {
                        if x == j {
                            q[k] += delta;
                            break;
                        }
                        a = PARENTS[x];
                    }
                }
            }
            q
        })
        .collect();
    let mut ingest = Ingest::new(config(9)).unwrap();
    let out = push_all(&mut ingest, &noisy, 30.0);
    assert_eq!(out.len(), 40);
    let lengths = ingest.bone_lengths_m().unwrap();
    let truth = random_motion(10, 1).bone_length_stats().mean_m;
    for j in 1..NUM_JOINTS {
        // The median of 9 noisy frames is near the true length.
        assert!((lengths[j] / truth[j] - 1.0).abs() < 0.06, "bone {j}");
    }
    let offsets = skeleton::rest_offsets_with_lengths(&lengths);
    for f in &out {
        for j in 1..NUM_JOINTS {
            let l = (f.frame.positions[j] - f.frame.positions[PARENTS[j].unwrap()]).length();
            assert!((l - lengths[j]).abs() < 1e-4, "frame {} bone {j}", f.index);
        }
        // Positions are forward kinematics of the rotations on the calibrated skeleton.
        let fk = Frame::from_rotations(f.frame.positions[0], f.frame.rotations, &offsets);
        assert_pose_near(&fk.positions, &f.frame.positions, 1e-5);
    }
}

#[test]
fn a_bad_calibration_frame_is_dropped_and_the_rest_start_the_stream() {
    let src = poses(11, 10);
    let mut frames = src.clone();
    let (w, e) = (Joint::RightWrist.index(), Joint::RightElbow.index());
    frames[2][w] = frames[2][e] + (frames[2][w] - frames[2][e]) * 1.5;
    let mut ingest = Ingest::new(config(5)).unwrap();
    let mut ready = 0;
    for (i, p) in frames.iter().enumerate() {
        let n = ingest.push(raw(i as u64, at(i as u64, 30.0), *p)).unwrap();
        if i < 4 {
            assert_eq!(n, 0, "nothing is emitted before the calibration");
        }
        ready += n;
    }
    assert_eq!(ingest.counters().bone_length, 1);
    let out = ingest.drain();
    assert_eq!(ready, out.len());
    // Frame 2 is missing from the source: output frame 2 is interpolated from 1 and 3.
    assert_eq!(out.len(), 10);
    let mid: Pose = std::array::from_fn(|j| src[1][j].lerp(src[3][j], 0.5));
    assert_pose_near(&out[2].frame.positions, &mid, 0.02);
}

#[test]
fn a_partner_who_really_moved_is_accepted_after_a_few_frames() {
    let src = translating(20, 30.0, Vec3::ZERO);
    let mut ingest = Ingest::new(config(2)).unwrap();
    let away = Vec3::new(0.0, 0.0, 3.0);
    let mut results = Vec::new();
    for (i, p) in src.iter().enumerate() {
        let p = if i >= 10 { p.map(|v| v + away) } else { *p };
        results.push(ingest.push(raw(i as u64, at(i as u64, 30.0), p)));
    }
    let jumps = results
        .iter()
        .filter(|r| matches!(r, Err(DropReason::Jump { .. })))
        .count();
    assert_eq!(jumps, symoflow_daemon::input::JUMP_RESET_FRAMES - 1);
    let c = ingest.ingest_counters();
    assert_eq!((c.jump_resets, c.drops.jump), (1, jumps as u64));
    let out = ingest.drain();
    assert_eq!(out.len(), 20);
    // The output holds the old place until the new one's time, then steps: no sweep.
    for f in &out {
        let z = f.frame.positions[0].z - src[0][0].z;
        let want = if f.index >= 12 { 3.0 } else { 0.0 };
        assert!((z - want).abs() < 1e-4, "frame {}: {z}", f.index);
    }
}

#[test]
fn a_new_partner_with_other_bones_recalibrates() {
    let src = translating(30, 30.0, Vec3::ZERO);
    // Every bone 30% longer, grown about the pelvis (no joint moves more than 0.5 m).
    let big: Vec<Pose> = src
        .iter()
        .map(|p| p.map(|v| p[0] + (v - p[0]) * 1.3))
        .collect();
    let mut ingest = Ingest::new(config(4)).unwrap();
    for i in 0..10 {
        ingest.push(raw(i, at(i, 30.0), src[i as usize])).unwrap();
    }
    let first = ingest.bone_lengths_m().unwrap();
    let mut dropped = 0;
    for i in 10..30 {
        if let Err(DropReason::BoneLength { .. }) =
            ingest.push(raw(i, at(i, 30.0), big[i as usize]))
        {
            dropped += 1;
        }
    }
    assert_eq!(
        dropped, 3,
        "calibration_frames - 1 frames dropped, then recalibrated"
    );
    assert_eq!(ingest.ingest_counters().recalibrations, 1);
    let second = ingest.bone_lengths_m().unwrap();
    for j in 1..NUM_JOINTS {
        assert!((second[j] / first[j] - 1.3).abs() < 1e-3, "bone {j}");
    }
    let last = ingest.drain().pop().unwrap();
    assert_eq!(last.index, 29);
    assert_pose_near(&last.frame.positions, &big[29], 1e-4);
}

#[test]
fn input_stats_measure_rate_and_receive_spacing() {
    let src = poses(12, 1);
    let mut ingest = Ingest::new(config(1)).unwrap();
    let stats = ingest.input_stats(Duration::from_secs(5));
    assert_eq!((stats.rate_hz, stats.since_last_s), (0.0, None));
    for i in 0..200u64 {
        let mut r = raw(i, at(i, 100.0), src[0]);
        // 100 Hz, with one 30 ms stall before frame 149.
        r.receive_time = at(i, 100.0) + Duration::from_millis(if i >= 149 { 20 } else { 0 });
        ingest.push(r).unwrap();
    }
    let s = ingest.input_stats(Duration::from_millis(2010));
    // Receive times in (1.01, 2.01] s: frames 102..=148 and 149..=199.
    assert!((s.rate_hz - 98.0).abs() < 1e-9, "{s:?}");
    assert!((s.spacing_max_s - 0.03).abs() < 1e-6, "{s:?}");
    assert!((s.spacing_mean_s - 0.99 / 97.0).abs() < 1e-6, "{s:?}");
    assert!(s.spacing_std_s > 0.001, "{s:?}");
    assert!(s.since_last_s.unwrap() < 1e-9, "{s:?}");
    // Nothing arrived for 3 s: the rate falls to 0.
    let later = ingest.input_stats(Duration::from_secs(5));
    assert_eq!(later.rate_hz, 0.0);
    assert!((later.since_last_s.unwrap() - 2.99).abs() < 1e-6);
}

#[test]
fn frames_go_into_a_shared_bounded_history() {
    let src = poses(13, 45);
    let history = PartnerHistory::new(16);
    let engine_side = history.clone();
    let mut ingest = Ingest::new(config(3)).unwrap();
    let mut moved = 0;
    for (i, p) in src.iter().enumerate() {
        ingest.push(raw(i as u64, at(i as u64, 30.0), *p)).unwrap();
        moved += ingest.drain_into(&history);
    }
    assert_eq!(moved, 45);
    assert_eq!(engine_side.len(), 16);
    assert_eq!(engine_side.evicted(), 29);
    assert_eq!(engine_side.latest().unwrap().index, 44);
    let tail = engine_side.since(40);
    assert_eq!(
        tail.iter().map(|f| f.index).collect::<Vec<_>>(),
        [40, 41, 42, 43, 44]
    );
    assert_pose_near(&tail[4].frame.positions, &src[44], 1e-4);
}

#[test]
fn undrained_output_is_bounded_and_counted() {
    let src = translating(400, 30.0, Vec3::new(0.1, 0.0, 0.0));
    let mut ingest = Ingest::new(config(1)).unwrap();
    for (i, p) in src.iter().enumerate() {
        ingest.push(raw(i as u64, at(i as u64, 30.0), *p)).unwrap();
    }
    let max = symoflow_daemon::input::MAX_PENDING_FRAMES;
    assert_eq!(ingest.pending(), max);
    assert_eq!(ingest.counters().overflow, (400 - max) as u64);
    let out = ingest.drain();
    assert_eq!(out[0].index, (400 - max) as u64, "the oldest were dropped");
}
