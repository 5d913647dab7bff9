//! The synthetic interaction dataset: validity, determinism, variety, causality and the
//! written layout.

#![allow(clippy::unwrap_used)]
// The validity test prints per-class worst cases for the record (`-- --nocapture`).
#![allow(clippy::print_stdout)]

use std::collections::{BTreeMap, BTreeSet};

use glam::Vec3;
use symoflow_motion::interhuman::{InterHumanDir, Split};
use symoflow_motion::skeleton::Joint;
use symoflow_motion::synth::{
    CLASSES, Hand, InteractionClass, SynthClip, SynthError, SynthOptions, check_clip,
    generate_clip, write_dataset,
};

const SEED: u64 = 7;
/// 25 clips of every class.
const VALIDITY_CLIPS: usize = 300;

fn clips(seed: u64, n: usize) -> Vec<SynthClip> {
    (0..n).map(|i| generate_clip(seed, i)).collect()
}

fn actor_reactor(c: &SynthClip) -> (usize, usize) {
    (c.meta.actor, 1 - c.meta.actor)
}

fn pos(c: &SynthClip, person: usize, frame: usize, j: Joint) -> Vec3 {
    c.clip.persons[person].frames()[frame].positions[j.index()]
}

#[test]
fn clips_are_kinematically_valid() {
    let mut worst = BTreeMap::<&str, (f32, f32, f32, f32)>::new();
    for c in clips(SEED, VALIDITY_CLIPS) {
        let q = check_clip(&c);
        let problems = q.problems();
        assert!(
            problems.is_empty(),
            "clip {} ({}): {problems:?} {q:?}",
            c.meta.id,
            c.meta.class
        );
        assert!(q.all_finite);
        assert_eq!(q.fps, 30.0);
        assert!(q.max_bone_deviation_m < 1e-4);
        assert!(q.min_joint_height_m >= -0.01 && q.max_lowest_joint_m <= 0.03);
        assert!(q.max_penetration_m <= 0.02);
        assert!((150.0..=400.0).contains(&q.onset_delay_ms));
        assert!((90..=240).contains(&c.clip.len()));
        assert_eq!(c.clip.captions.len(), 3);
        let w = worst
            .entry(CLASSES[c.meta.index % CLASSES.len()])
            .or_default();
        w.0 = w.0.max(q.max_penetration_m);
        w.1 = w.1.max(q.max_contact_penetration_m);
        w.2 = w.2.max(q.max_bone_deviation_m);
        w.3 = w.3.max(c.meta.separation_fix_m);
    }
    // Printed for the record (cargo test -- --nocapture).
    for (class, w) in &worst {
        println!(
            "{class:14} penetration {:.4} contact {:.4} bone dev {:.2e} separation fix {:.3}",
            w.0, w.1, w.2, w.3
        );
    }
}

#[test]
fn clips_are_alive_not_frozen() {
    // Idle motion: even the quietest person moves every second.
    for c in clips(3, 24) {
        for m in &c.clip.persons {
            let f = m.frames();
            for w in f.windows(30).step_by(30) {
                let moved = w
                    .iter()
                    .flat_map(|x| {
                        (0..22).map(move |j| (x.positions[j] - w[0].positions[j]).length())
                    })
                    .fold(0.0f32, f32::max);
                assert!(
                    moved > 2e-3,
                    "clip {} frozen for a second: {moved}",
                    c.meta.id
                );
            }
        }
    }
}

#[test]
fn motion_is_smooth() {
    // No joint jumps: frame-to-frame speed stays under 10.5 m/s (0.35 m a frame, a fast
    // punch) and the
    // acceleration under 0.15 m/frame^2 (135 m/s^2, above a fast punch or a slap, far below a
    // pose discontinuity, which moves a joint by a bone length in one frame).
    for c in clips(5, 120) {
        for m in &c.clip.persons {
            let f = m.frames();
            for t in 1..f.len() - 1 {
                for j in 0..22 {
                    let v = f[t].positions[j] - f[t - 1].positions[j];
                    let a = f[t + 1].positions[j] - 2.0 * f[t].positions[j] + f[t - 1].positions[j];
                    assert!(
                        v.length() < 0.35,
                        "clip {} ({}) joint {j} frame {t} v {v}",
                        c.meta.id,
                        c.meta.class
                    );
                    assert!(
                        a.length() < 0.15,
                        "clip {} ({}) joint {j} frame {t} a {a}",
                        c.meta.id,
                        c.meta.class
                    );
                }
            }
        }
    }
}

#[test]
fn generation_is_deterministic_per_seed_and_index() {
    for i in [0, 5, 13, 47] {
        assert_eq!(generate_clip(11, i), generate_clip(11, i));
    }
    assert_ne!(generate_clip(11, 3).clip, generate_clip(12, 3).clip);
    assert_ne!(generate_clip(11, 3).clip, generate_clip(11, 15).clip);
}

#[test]
fn every_class_roles_hands_and_paraphrases_vary() {
    assert!(CLASSES.len() >= 12);
    for class in InteractionClass::ALL {
        assert!(class.caption_templates().len() >= 5, "{}", class.name());
        assert_eq!(InteractionClass::from_name(class.name()), Some(class));
    }
    let cs = clips(SEED, 240);
    let classes: BTreeSet<&str> = cs.iter().map(|c| c.meta.class.as_str()).collect();
    assert_eq!(classes.len(), CLASSES.len());
    let swapped = cs.iter().filter(|c| c.meta.actor == 1).count();
    assert!(
        (60..180).contains(&swapped),
        "actor is person 2 in {swapped} of 240"
    );
    let left = cs
        .iter()
        .filter(|c| c.meta.handedness == Hand::Left)
        .count();
    let right = cs
        .iter()
        .filter(|c| c.meta.handedness == Hand::Right)
        .count();
    assert!(left > 10 && right > 10, "left {left} right {right}");
    // Distances, lengths and body scales vary.
    let lens: BTreeSet<usize> = cs.iter().map(|c| c.clip.len()).collect();
    assert!(lens.len() > 20);
    let scales: Vec<f32> = cs.iter().flat_map(|c| c.meta.body_scale).collect();
    let (lo, hi) = scales
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), s| {
            (a.min(*s), b.max(*s))
        });
    assert!(
        lo < 0.96 && hi > 1.04 && lo >= 0.9 && hi <= 1.1,
        "scales {lo}..{hi}"
    );
    // Several distinct captions per class over the clips.
    let mut lines = BTreeMap::<&str, BTreeSet<String>>::new();
    for c in &cs {
        let distinct: BTreeSet<&String> = c.clip.captions.iter().collect();
        assert_eq!(distinct.len(), 3, "{:?}", c.clip.captions);
        lines
            .entry(c.meta.class.as_str())
            .or_default()
            .extend(c.clip.captions.iter().cloned());
    }
    for (class, l) in &lines {
        assert!(l.len() >= 5, "{class}: {l:?}");
    }
}

#[test]
fn captions_name_the_hand_and_follow_the_role_order() {
    for c in clips(SEED, 240) {
        let text = c.clip.captions.join(" ").to_lowercase();
        assert!(!text.contains('{'), "unfilled template: {text}");
        let (actor_word, reactor_word) = if c.meta.actor == 0 {
            ("the first person", "the second person")
        } else {
            ("the second person", "the first person")
        };
        for line in &c.clip.captions {
            let l = line.to_lowercase();
            // Whoever acts is named first in every line that names persons by order.
            if let (Some(a), Some(b)) = (l.find(actor_word), l.find(reactor_word)) {
                let template_b_first = l.starts_with(reactor_word);
                assert!(a < b || template_b_first, "{line}");
            }
        }
        if c.meta.handedness == Hand::Left && c.meta.class == "handshake" {
            assert!(!text.contains("right hand"), "{text}");
        }
    }
    // The hand is mentioned in some handshake captions.
    let cs = clips(SEED, 120);
    let mention = cs
        .iter()
        .filter(|c| c.meta.class == "handshake")
        .filter(|c| {
            let hand = c.meta.handedness.word();
            c.clip.captions.iter().any(|l| l.contains(hand))
        })
        .count();
    assert!(mention >= 3, "{mention}");
}

#[test]
fn handshake_hands_meet() {
    let mut n = 0;
    for c in clips(21, 360)
        .iter()
        .filter(|c| c.meta.class == "handshake")
    {
        let (a, b) = actor_reactor(c);
        let k = c.meta.key_frame;
        let wa = c.meta.handedness.wrist_joint().unwrap();
        let wb = c.meta.reactor_handedness.wrist_joint().unwrap();
        let pa = c.clip.persons[a].frames()[k].positions[wa];
        let pb = c.clip.persons[b].frames()[k].positions[wb];
        let d = (pa - pb).length();
        assert!(
            d < 0.10,
            "clip {}: wrists {d} m apart at contact",
            c.meta.id
        );
        // Before the onset, B's hand hangs by the hip, far from A's hand.
        let before = c.clip.persons[b].frames()[c.meta.reaction_onset_frame].positions[wb];
        assert!((before - pa).length() > 0.3);
        n += 1;
    }
    assert!(n >= 20);
}

#[test]
fn hand_over_and_high_five_and_clap_hands_meet() {
    for c in clips(22, 360) {
        let (a, b) = actor_reactor(&c);
        let k = c.meta.key_frame;
        let fa = &c.clip.persons[a].frames()[k].positions;
        let fb = &c.clip.persons[b].frames()[k].positions;
        let lw = Joint::LeftWrist.index();
        let rw = Joint::RightWrist.index();
        match c.meta.class.as_str() {
            "hand_over" | "high_five" => {
                let wa = c.meta.handedness.wrist_joint().unwrap();
                let wb = c.meta.reactor_handedness.wrist_joint().unwrap();
                let d = (fa[wa] - fb[wb]).length();
                assert!(d < 0.14, "{} {}: {d}", c.meta.class, c.meta.id);
            }
            "clap_together" => {
                // A's left meets B's right and vice versa.
                assert!((fa[lw] - fb[rw]).length() < 0.14);
                assert!((fa[rw] - fb[lw]).length() < 0.14);
            }
            _ => {}
        }
    }
}

#[test]
fn punch_is_dodged() {
    let mut n = 0;
    for c in clips(23, 360)
        .iter()
        .filter(|c| c.meta.class == "punch_dodge")
    {
        let (a, b) = actor_reactor(c);
        let k = c.meta.key_frame;
        let fist = pos(
            c,
            a,
            k,
            if c.meta.handedness == Hand::Left {
                Joint::LeftWrist
            } else {
                Joint::RightWrist
            },
        );
        let head_then = pos(c, b, k, Joint::Head);
        let head_before = pos(c, b, c.meta.cue_frame, Joint::Head);
        let gained = (head_then - fist).length() - (head_before - fist).length();
        assert!(
            gained > 0.05,
            "clip {}: head moved only {gained} m away from the fist",
            c.meta.id
        );
        // The fist really goes towards the head.
        let fist_start = pos(
            c,
            a,
            c.meta.cue_frame,
            if c.meta.handedness == Hand::Left {
                Joint::LeftWrist
            } else {
                Joint::RightWrist
            },
        );
        assert!((head_before - fist).length() < (head_before - fist_start).length() - 0.2);
        n += 1;
    }
    assert!(n >= 20);
}

#[test]
fn wave_back_follows_the_wave() {
    let mut n = 0;
    for c in clips(24, 360)
        .iter()
        .filter(|c| c.meta.class == "wave_back")
    {
        let (a, b) = actor_reactor(c);
        let raised = |p: usize, hand: Hand| {
            let w = hand.wrist_joint().unwrap();
            c.clip.persons[p]
                .frames()
                .iter()
                .position(|f| f.positions[w].y > f.positions[Joint::Neck.index()].y)
        };
        let ta = raised(a, c.meta.handedness).unwrap();
        let tb = raised(b, c.meta.reactor_handedness).unwrap();
        assert!(tb > ta, "clip {}: B raised at {tb}, A at {ta}", c.meta.id);
        assert!(tb >= c.meta.reaction_onset_frame);
        n += 1;
    }
    assert!(n >= 20);
}

#[test]
fn reactions_follow_the_cue() {
    // Before its onset the reactor only idles: its wrists, head and pelvis stay within a few
    // centimetres of frame 0; after it, the reaction moves something clearly.
    for c in clips(25, 240) {
        let (_, b) = actor_reactor(&c);
        let m = &c.clip.persons[b];
        let f0 = &m.frames()[0].positions;
        let joints = [
            Joint::LeftWrist,
            Joint::RightWrist,
            Joint::Head,
            Joint::Pelvis,
        ];
        let dev = |f: usize| {
            joints
                .iter()
                .map(|j| (m.frames()[f].positions[j.index()] - f0[j.index()]).length())
                .fold(0.0f32, f32::max)
        };
        let before = (0..=c.meta.reaction_onset_frame)
            .map(dev)
            .fold(0.0f32, f32::max);
        let after = (c.meta.reaction_onset_frame..m.len())
            .map(dev)
            .fold(0.0f32, f32::max);
        assert!(
            before < 0.06,
            "clip {} ({}): reactor moved {before} before onset",
            c.meta.id,
            c.meta.class
        );
        assert!(
            after > 0.08,
            "clip {} ({}): reaction too small {after}",
            c.meta.id,
            c.meta.class
        );
    }
}

#[test]
fn push_sends_the_reactor_back_and_steps_are_followed() {
    for c in clips(26, 360) {
        let (a, b) = actor_reactor(&c);
        let last = c.clip.len() - 1;
        let pa0 = pos(&c, a, 0, Joint::Pelvis);
        let pb0 = pos(&c, b, 0, Joint::Pelvis);
        let pa1 = pos(&c, a, last, Joint::Pelvis);
        let pb1 = pos(&c, b, last, Joint::Pelvis);
        match c.meta.class.as_str() {
            "push_stumble" => {
                let away = (pb0 - pa0).normalize();
                assert!((pb1 - pb0).dot(away) > 0.2, "clip {}", c.meta.id);
            }
            "follow_step" => {
                // Both move the same way in the world, by similar amounts.
                let (da, db) = (pa1 - pa0, pb1 - pb0);
                assert!(da.length() > 0.2 && db.length() > 0.2);
                assert!(
                    da.normalize().dot(db.normalize()) > 0.9,
                    "clip {}",
                    c.meta.id
                );
            }
            "approach_stop" => {
                let d_end = Vec3::new(pa1.x - pb1.x, 0.0, pa1.z - pb1.z).length();
                assert!((0.9..1.4).contains(&d_end), "clip {}: {d_end}", c.meta.id);
                assert!(c.meta.distance_m > d_end + 1.0);
            }
            _ => {}
        }
    }
}

#[test]
fn persons_face_each_other_at_class_distances() {
    for c in clips(27, 120) {
        let (a, b) = actor_reactor(&c);
        let fa = &c.clip.persons[a].frames()[0].positions;
        let fb = &c.clip.persons[b].frames()[0].positions;
        let facing = |p: &[Vec3; 22]| {
            let across = p[Joint::RightHip.index()] - p[Joint::LeftHip.index()];
            Vec3::Y.cross(across).normalize()
        };
        let ab = (fb[0] - fa[0]).with_y(0.0).normalize();
        assert!(
            facing(fa).dot(ab) > 0.8,
            "clip {} ({})",
            c.meta.id,
            c.meta.class
        );
        assert!(
            facing(fb).dot(-ab) > 0.8,
            "clip {} ({})",
            c.meta.id,
            c.meta.class
        );
        assert!(
            (0.2..4.5).contains(&c.meta.distance_m),
            "{}",
            c.meta.distance_m
        );
    }
}

#[test]
fn written_dataset_reads_back_with_disjoint_splits() {
    let dir = tempfile::tempdir().unwrap();
    assert!(matches!(
        write_dataset(dir.path(), &SynthOptions { clips: 0, seed: 1 }),
        Err(SynthError::NoClips)
    ));
    let opts = SynthOptions { clips: 36, seed: 9 };
    let report = write_dataset(dir.path(), &opts).unwrap();
    assert_eq!(report.clips, 36);
    assert_eq!(report.per_class.values().sum::<usize>(), 36);
    assert!(report.per_class.values().all(|n| *n == 3));
    let ds = InterHumanDir::new(dir.path());
    let mut all = BTreeSet::new();
    let mut total = 0;
    for split in Split::ALL {
        let ids = ds.split_ids(split).unwrap();
        assert!(!ids.is_empty(), "{split:?} is empty");
        total += ids.len();
        all.extend(ids);
    }
    assert_eq!(total, all.len(), "splits overlap");
    assert_eq!(
        all,
        ds.all_ids().unwrap().into_iter().collect::<BTreeSet<_>>()
    );
    assert_eq!(all.len(), 36);
    let back = ds.read_clip("000005").unwrap();
    let orig = generate_clip(9, 5);
    assert_eq!(back.captions, orig.clip.captions);
    assert_eq!(back.len(), orig.clip.len());
    for (x, y) in back.persons[1]
        .frames()
        .iter()
        .zip(orig.clip.persons[1].frames())
    {
        for j in 0..22 {
            assert!((x.positions[j] - y.positions[j]).length() < 1e-5);
        }
    }
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("synth_meta.json")).unwrap())
            .unwrap();
    assert_eq!(meta["meta"].as_array().unwrap().len(), 36);
    assert_eq!(meta["meta"][5]["class"], orig.meta.class.as_str());
    // Byte-identical on a second write.
    let dir2 = tempfile::tempdir().unwrap();
    write_dataset(dir2.path(), &opts).unwrap();
    for rel in [
        "motions_processed/person1/000007.npy",
        "annots/000011.txt",
        "train.txt",
        "synth_meta.json",
    ] {
        let (x, y) = (
            std::fs::read(dir.path().join(rel)).unwrap(),
            std::fs::read(dir2.path().join(rel)).unwrap(),
        );
        if rel == "synth_meta.json" {
            // The report names the root folder, which differs; compare without it.
            let strip = |b: &[u8]| {
                let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
                v["report"]["root"] = serde_json::Value::Null;
                v
            };
            assert_eq!(strip(&x), strip(&y));
        } else {
            assert_eq!(x, y, "{rel}");
        }
    }
}
