//! Motion-space metrics (`eval::motion`) on synthetic clips with known answers: ground truth
//! against itself, jitter, skating, hands held back, bodies pushed into each other.
#![allow(clippy::unwrap_used)]

use symoflow_model::eval::motion::{ContactKind, MotionReference, contact_kind, motion_values};
use symoflow_model::eval::{EvalError, MotionSummary};
use symoflow_motion::features::{Feature262, encode_pair};
use symoflow_motion::synth::{InteractionClass, generate_clip};

/// A clip of `class` (features of both persons), its caption and fps.
fn clip(class: InteractionClass) -> (String, f32, [Vec<Feature262>; 2]) {
    let index = class as usize;
    let c = generate_clip(0, index);
    assert_eq!(c.meta.class, class.name());
    let pf = encode_pair(&c.clip).unwrap();
    (
        c.clip.captions[0].clone(),
        c.clip.fps(),
        [pf.person1, pf.person2],
    )
}

/// Adds `f(frame)` to every joint position of `features` (the stored positions; the last
/// frame, recovered from the last velocity, moves with the one before).
fn shift(features: &mut [Feature262], f: impl Fn(usize) -> [f32; 3]) {
    for (t, row) in features.iter_mut().enumerate() {
        let d = f(t);
        for j in 0..22 {
            for (axis, v) in d.iter().enumerate() {
                row[j * 3 + axis] += v;
            }
        }
    }
}

fn reference(clips: &[(String, f32, [Vec<Feature262>; 2])]) -> MotionReference {
    MotionReference::new(
        &clips
            .iter()
            .map(|(c, fps, p)| (c.clone(), *fps, [p[0].as_slice(), p[1].as_slice()]))
            .collect::<Vec<_>>(),
    )
    .unwrap()
}

#[test]
fn ground_truth_against_itself_and_contact_facts() {
    let clips = vec![
        clip(InteractionClass::Handshake),
        clip(InteractionClass::Hug),
        clip(InteractionClass::WaveBack),
    ];
    assert_eq!(
        contact_kind(&clips[0].0),
        Some(ContactKind::Hands),
        "{}",
        clips[0].0
    );
    assert_eq!(
        contact_kind(&clips[1].0),
        Some(ContactKind::Hug),
        "{}",
        clips[1].0
    );
    assert_eq!(contact_kind(&clips[2].0), None, "{}", clips[2].0);
    let r = reference(&clips);
    // The handshake's hands meet: its ground truth touches, and has a window.
    let hs = &r.items[0];
    assert!(hs.closest_m.unwrap() < 0.10, "{:?}", hs.closest_m);
    assert!(hs.window.is_some());
    assert!(r.items[2].closest_m.is_none());

    let pairs: Vec<[Vec<Feature262>; 2]> = clips.iter().map(|c| c.2.clone()).collect();
    let v = motion_values(&pairs, None, &r).unwrap();
    assert_eq!(v.contact_clips, 2);
    assert_eq!(v.closest_excess_m, Some(0.0));
    assert_eq!(v.touch_rate, Some(1.0));
    for p in 0..2 {
        assert!(v.acceleration[p] > 0.0 && v.acceleration[p] < 5.0, "{v:?}");
        assert!(v.jerk[p] > 0.0);
        assert!((0.5..2.0).contains(&v.boundary_ratio[p]), "{v:?}");
        // Synthetic feet stay planted.
        assert!(v.foot_skating[p] < 0.05, "{v:?}");
    }
    assert!(v.penetration_m < 0.005, "{v:?}");
    let s = MotionSummary::of(&[v], &v).unwrap();
    assert_eq!(s.acceleration_ratio, [1.0, 1.0]);
    assert_eq!(s.jerk_ratio, [1.0, 1.0]);
}

#[test]
fn jitter_skating_and_token_boundaries_are_seen() {
    let clips = vec![clip(InteractionClass::Handshake)];
    let r = reference(&clips);
    let truth = motion_values(&[clips[0].2.clone()], None, &r).unwrap();

    // 1 cm alternating wobble on person 2: acceleration 4 cm / frame^2 more.
    let mut wobble = clips[0].2.clone();
    shift(&mut wobble[1], |t| {
        [if t % 2 == 0 { 0.01 } else { -0.01 }, 0.0, 0.0]
    });
    let v = motion_values(&[wobble], None, &r).unwrap();
    let s = MotionSummary::of(&[v], &truth).unwrap();
    assert!(
        (s.acceleration_ratio[0] - 1.0).abs() < 1e-9,
        "person 1 untouched"
    );
    assert!(s.acceleration_ratio[1] > 10.0, "{s:?}");
    assert!(s.jerk_ratio[1] > s.acceleration_ratio[1], "{s:?}");
    // Sliding 1 cm a frame (0.3 m/s at 30 fps) while grounded skates.
    assert!(v.foot_skating[1] > 0.25, "{v:?}");
    assert!(v.skating_frames[1] > 0.9, "{v:?}");

    // A jump of 2 cm at every token start: the acceleration sits on the boundaries.
    let mut steps = clips[0].2.clone();
    shift(&mut steps[1], |t| {
        [if (t / 4) % 2 == 0 { 0.0 } else { 0.02 }, 0.0, 0.0]
    });
    let v = motion_values(&[steps], None, &r).unwrap();
    assert!(v.boundary_ratio[1] > 3.0, "{v:?}");
    assert!((v.boundary_ratio[0] - truth.boundary_ratio[0]).abs() < 1e-9);
}

#[test]
fn hands_held_back_and_bodies_pushed_together() {
    let clips = vec![clip(InteractionClass::Handshake)];
    let r = reference(&clips);
    let gt = r.items[0].closest_m.unwrap();

    // Person 2 half a metre further away (along the line between the pelvises).
    let mut apart = clips[0].2.clone();
    let (p1, p2) = (&clips[0].2[0][0], &clips[0].2[1][0]);
    let dir = {
        let d = [p2[0] - p1[0], 0.0, p2[2] - p1[2]];
        let n = (d[0] * d[0] + d[2] * d[2]).sqrt();
        [d[0] / n, 0.0, d[2] / n]
    };
    shift(&mut apart[1], |_| dir.map(|x| x * 0.5));
    let v = motion_values(&[apart], None, &r).unwrap();
    assert!(v.closest_m.unwrap() > f64::from(gt) + 0.2, "{v:?}");
    assert!(v.closest_excess_m.unwrap() > 0.2, "{v:?}");
    assert_eq!(v.touch_rate, Some(0.0));
    assert!(v.penetration_m < 1e-6, "{v:?}");

    // Person 2 standing where person 1 stands: the bodies overlap deeply every frame.
    let mut inside = clips[0].2.clone();
    inside[1] = inside[0].clone();
    let v = motion_values(&[inside], None, &r).unwrap();
    assert!(v.penetration_m > 0.1, "{v:?}");
    assert!(v.penetration_frames > 0.99, "{v:?}");

    // Measured against a given partner instead of the pair's person 1.
    let moved: Vec<Feature262> = {
        let mut m = clips[0].2[0].clone();
        shift(&mut m, |_| dir.map(|x| -x * 0.5));
        m
    };
    let v = motion_values(&[clips[0].2.clone()], Some(&[moved.as_slice()]), &r).unwrap();
    assert!(v.closest_excess_m.unwrap() > 0.2, "{v:?}");
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let clips = vec![clip(InteractionClass::HighFive)];
    let r = reference(&clips);
    let mut bad = clips[0].2.clone();
    bad[1][5][7] = f32::NAN;
    let e = motion_values(&[bad], None, &r).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("clip 0, person 2") && msg.contains("column 7"),
        "{msg}"
    );

    let e = motion_values(&[], None, &r).unwrap_err();
    assert!(matches!(e, EvalError::CountMismatch { .. }), "{e}");

    let e = MotionReference::new(&[(
        clips[0].0.clone(),
        f32::INFINITY,
        [clips[0].2[0].as_slice(), clips[0].2[1].as_slice()],
    )])
    .unwrap_err();
    assert!(e.to_string().contains("fps"), "{e}");
}
