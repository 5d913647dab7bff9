//! The 15 real motion-capture clips (DeepMimic, shipped in pybullet 3.2.7) through the reader and
//! the 262-d codec.
//!
//! The clips live outside the repository: `scripts/fetch-mocap.sh` puts them in
//! `${SYMOFLOW_CACHE:-$HOME/.cache/symoflow}/deepmimic` (or set `SYMOFLOW_DEEPMIMIC_DIR`). When
//! they are missing these tests fail and say so: a skipped check would read as a passing one.
//!
//! `cargo test -p symoflow-motion --test real_mocap -- --nocapture` prints the per-clip table.

#![allow(clippy::unwrap_used, clippy::print_stdout)]

use std::path::PathBuf;

use glam::Vec3;
use symoflow_motion::deepmimic::{DEEPMIMIC_CLIPS, read_deepmimic_file};
use symoflow_motion::features::{decode_positions, encode_person};
use symoflow_motion::skeleton::{JOINT_NAMES, MIRROR, NUM_JOINTS};
use symoflow_motion::{Canonicalisation, Joint, Motion};

/// How a clip begins, read off the data (root height and orientation of frame 0).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Start {
    /// Upright on the feet.
    Standing,
    /// On the floor, then stands up.
    LyingThenStands,
    /// On all fours throughout.
    Crawling,
}

fn start_of(name: &str) -> Start {
    match name {
        "humanoid3d_crawl.txt" => Start::Crawling,
        "humanoid3d_getup_facedown.txt" | "humanoid3d_getup_faceup.txt" => Start::LyingThenStands,
        _ => Start::Standing,
    }
}

fn clip_dir() -> PathBuf {
    symoflow_motion::deepmimic::default_clip_dir()
}

/// All 15 clips, or a failure that says how to get them.
fn load_all() -> Vec<(&'static str, Motion)> {
    let dir = clip_dir();
    let missing: Vec<&str> = DEEPMIMIC_CLIPS
        .iter()
        .copied()
        .filter(|c| !dir.join(c).is_file())
        .collect();
    assert!(
        missing.is_empty(),
        "{} of the {} DeepMimic clips are missing from {} ({}): run scripts/fetch-mocap.sh \
         (or set SYMOFLOW_DEEPMIMIC_DIR to a folder holding them)",
        missing.len(),
        DEEPMIMIC_CLIPS.len(),
        dir.display(),
        missing.join(", ")
    );
    DEEPMIMIC_CLIPS
        .iter()
        .map(|&c| match read_deepmimic_file(&dir.join(c)) {
            Ok(m) => (c, m),
            Err(e) => panic!("{e}"),
        })
        .collect()
}

fn max_error(a: &[[Vec3; NUM_JOINTS]], b: &[[Vec3; NUM_JOINTS]]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (*p - *q).length()))
        .fold(0.0, f32::max)
}

/// Frame 0 of the motion in its own canonical frame.
fn canonical_frame0(m: &Motion) -> [Vec3; NUM_JOINTS] {
    Canonicalisation::of_person(m).apply_motion(m).frames()[0].positions
}

/// Anatomical forward checks at frame 0 in the canonical frame: (hip-derived forward, how far the
/// left and right toes are ahead of their ankles, how far the head is ahead of the neck), z in
/// metres.
fn facing(m: &Motion) -> (Vec3, [f32; 2], f32) {
    let p = canonical_frame0(m);
    let at = |j: Joint| p[j.index()];
    let forward = Vec3::Y
        .cross(at(Joint::RightHip) - at(Joint::LeftHip))
        .normalize();
    let toes = [
        at(Joint::LeftFoot).z - at(Joint::LeftAnkle).z,
        at(Joint::RightFoot).z - at(Joint::RightAnkle).z,
    ];
    (forward, toes, at(Joint::Head).z - at(Joint::Neck).z)
}

/// Feet point forward at frame 0: together, since one may be pushing off or on tiptoe (toes down
/// and a little back: the right foot of `dance_a`, the left of `run`). A left/right swap of the
/// mapping negates both numbers.
fn toes_point_forward(toes: [f32; 2]) -> bool {
    toes[0] + toes[1] > 0.04
}

/// How far the toes are ahead of the ankles along the hips' forward, averaged over both feet and
/// every frame (m): the same handedness check, robust to any one frame's pose.
fn mean_toes_ahead(m: &Motion) -> f32 {
    let mut sum = 0.0;
    for f in m.frames() {
        let p = &f.positions;
        let at = |j: Joint| p[j.index()];
        let forward = Vec3::Y
            .cross(at(Joint::RightHip) - at(Joint::LeftHip))
            .normalize();
        sum += forward.dot(at(Joint::LeftFoot) - at(Joint::LeftAnkle))
            + forward.dot(at(Joint::RightFoot) - at(Joint::RightAnkle));
    }
    sum / (2 * m.len()) as f32
}

#[derive(Debug)]
struct Row {
    name: &'static str,
    frames: usize,
    fps: f32,
    pelvis0_m: f32,
    pelvis_max_m: f32,
    lowest0_m: f32,
    bone_dev_m: f32,
    round_trip_m: f32,
    toes_ahead_m: [f32; 2],
    mean_toes_ahead_m: f32,
    head_ahead_m: f32,
}

fn row(name: &'static str, m: &Motion) -> Row {
    let pelvis: Vec<f32> = m.frames().iter().map(|f| f.positions[0].y).collect();
    let (features, c) = encode_person(m).unwrap();
    let back = decode_positions(&features, &c).unwrap();
    let (_, toes_ahead_m, head_ahead_m) = facing(m);
    Row {
        name,
        frames: m.len(),
        fps: m.fps(),
        pelvis0_m: pelvis[0],
        pelvis_max_m: pelvis.iter().copied().fold(f32::MIN, f32::max),
        lowest0_m: m.frames()[0]
            .positions
            .iter()
            .map(|p| p.y)
            .fold(f32::INFINITY, f32::min),
        bone_dev_m: m.bone_length_stats().max_deviation_m,
        round_trip_m: max_error(&back, &m.positions()),
        toes_ahead_m,
        mean_toes_ahead_m: mean_toes_ahead(m),
        head_ahead_m,
    }
}

/// Every per-clip number in one table (printed with --nocapture), every failure in one message.
#[test]
fn real_clips_are_plausible_humans_and_survive_the_codec() {
    let clips = load_all();
    let mut failures = Vec::new();
    println!(
        "{:<30} {:>6} {:>5} {:>8} {:>8} {:>8} {:>10} {:>10} {:>7} {:>7} {:>7} {:>7}",
        "clip",
        "frames",
        "fps",
        "pelvis0",
        "pel.max",
        "lowest0",
        "bone dev",
        "round trip",
        "Ltoe>",
        "Rtoe>",
        "toes~",
        "head>"
    );
    for (name, m) in &clips {
        let r = row(name, m);
        println!(
            "{:<30} {:>6} {:>5.1} {:>8.3} {:>8.3} {:>8.3} {:>10.2e} {:>10.2e} {:>7.3} {:>7.3} {:>7.3} {:>7.3}",
            r.name,
            r.frames,
            r.fps,
            r.pelvis0_m,
            r.pelvis_max_m,
            r.lowest0_m,
            r.bone_dev_m,
            r.round_trip_m,
            r.toes_ahead_m[0],
            r.toes_ahead_m[1],
            r.mean_toes_ahead_m,
            r.head_ahead_m
        );
        let mut check = |ok: bool, what: String| {
            if !ok {
                failures.push(format!("{name}: {what}"));
            }
        };
        check(r.frames >= 20, format!("only {} frames", r.frames));
        check(
            [16.0, 24.0, 30.0, 60.0].contains(&r.fps),
            format!("fps {} is not one of the clips' rates", r.fps),
        );
        check(
            r.bone_dev_m < 1e-4,
            format!("bone length varies by {:.2e} m", r.bone_dev_m),
        );
        check(
            r.round_trip_m < 1e-5,
            format!("262-d round trip error {:.2e} m", r.round_trip_m),
        );
        // The floor is y = 0; nothing sinks more than a few centimetres into it.
        check(
            r.lowest0_m > -0.05,
            format!("a joint is {:.3} m below the floor", r.lowest0_m),
        );
        match start_of(name) {
            Start::Standing => {
                check(
                    (0.75..1.1).contains(&r.pelvis0_m),
                    format!("standing pelvis at {:.3} m", r.pelvis0_m),
                );
                // Standing on the feet: the toe joints (1.5 cm above the sole) touch down.
                check(
                    (-0.03..0.08).contains(&r.lowest0_m),
                    format!("standing, yet the lowest joint is at {:.3} m", r.lowest0_m),
                );
                // Hip-derived forward is +z by construction; toes and face must agree, or the
                // left/right mapping is mirrored.
                check(
                    toes_point_forward(r.toes_ahead_m),
                    format!(
                        "toes (left, right) {:?} m ahead of the ankles",
                        r.toes_ahead_m
                    ),
                );
                check(
                    r.mean_toes_ahead_m > 0.02,
                    format!(
                        "toes {:.3} m ahead of the ankles over the clip",
                        r.mean_toes_ahead_m
                    ),
                );
                check(
                    r.head_ahead_m > 0.0,
                    format!("head {:.3} m ahead of the neck", r.head_ahead_m),
                );
            }
            Start::LyingThenStands => {
                check(
                    (0.05..0.5).contains(&r.pelvis0_m),
                    format!("lying pelvis at {:.3} m", r.pelvis0_m),
                );
                check(
                    (0.75..1.1).contains(&r.pelvis_max_m),
                    format!("never stands: pelvis peaks at {:.3} m", r.pelvis_max_m),
                );
            }
            Start::Crawling => {
                check(
                    (0.1..0.6).contains(&r.pelvis0_m) && (0.15..0.7).contains(&r.pelvis_max_m),
                    format!(
                        "crawling pelvis at {:.3} m, peak {:.3} m",
                        r.pelvis0_m, r.pelvis_max_m
                    ),
                );
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn canonical_forward_is_z_for_every_clip() {
    for (name, m) in load_all() {
        let (forward, _, _) = facing(&m);
        assert!((forward - Vec3::Z).length() < 1e-4, "{name}: {forward:?}");
        // +x is the body's left after canonicalisation: the left shoulder is there too.
        let p = canonical_frame0(&m);
        let shoulders = p[Joint::LeftShoulder.index()] - p[Joint::RightShoulder.index()];
        assert!(
            shoulders.x > 0.1,
            "{name}: left - right shoulder {shoulders:?}"
        );
    }
}

#[test]
fn mirrored_clips_keep_their_bones_and_still_face_forward() {
    for (name, m) in load_all() {
        let mm = m.mirrored();
        let (stats, mstats) = (m.bone_length_stats(), mm.bone_length_stats());
        assert!(mstats.max_deviation_m < 1e-4, "{name}");
        // A mirror swaps the sides' bones, so each mirrored bone has its twin's length.
        for j in 1..NUM_JOINTS {
            let (a, b) = (mstats.mean_m[j], stats.mean_m[MIRROR[j]]);
            assert!(
                (a - b).abs() < 1e-5,
                "{name}: {} {a} vs {b}",
                JOINT_NAMES[j]
            );
        }
        if start_of(name) == Start::Standing {
            let (forward, toes, head) = facing(&mm);
            assert!((forward - Vec3::Z).length() < 1e-4, "{name}: {forward:?}");
            assert!(
                toes_point_forward(toes) && head > 0.0,
                "{name}: toes {toes:?}, head {head}"
            );
        }
        let (features, c) = encode_person(&mm).unwrap();
        let back = decode_positions(&features, &c).unwrap();
        let err = max_error(&back, &mm.positions());
        assert!(err < 1e-5, "{name}: mirrored round trip {err:.2e} m");
    }
}
