//! Synthetic two-person interactions: the project's training and benchmark data.
//!
//! The real InterHuman dataset cannot be downloaded here, so the model trains and is
//! benchmarked on scripted interactions. Each clip is one of [`CLASSES`]: an action of the
//! actor and a reaction of the reactor that starts 150-400 ms after the actor's cue (the first
//! frame the action departs from idle) and depends on it (B's hand goes where A's hand is, B's
//! head moves away from A's fist, ...).
//!
//! - Poses are local joint rotations on each person's own scaled T-pose (bone scale within
//!   +-10%), positions come from [`crate::motion::forward_kinematics`], so bone lengths are
//!   exactly constant; hands that must meet are placed by analytic two-bone IK, and so are the
//!   legs, which keeps planted feet still and the lowest foot joint at y = 0. Every frame of
//!   every class has at least one planted foot, so every frame counts as standing.
//! - Motion between key poses is minimum-jerk; idle breathing, weight shifts and small head
//!   movements keep the persons alive.
//! - Persons never interpenetrate by more than 2 cm outside the allowed contacts documented
//!   in `contact` (hand to hand, a push's hands on the chest, arms around the partner in a
//!   hug): a clip that would is rebuilt at a larger distance.
//! - Variation: timing, speed, amplitude, distance, handedness, body proportions, idle motion,
//!   role order in the files (the actor is person 1 or person 2), global heading and position;
//!   three of at least five paraphrases per class as captions.
//! - Deterministic: clip `i` of seed `s` depends on `(s, i)` only ([`generate_clip`]).
//!
//! World: Y up, metres, 30 fps, 90-240 frames a clip. [`write_dataset`] writes the InterHuman
//! layout plus `synth_meta.json`; [`check_clip`] measures a clip's validity.

mod captions;
mod contact;
mod rig;
mod scenes;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::error::WriteError;
use crate::interhuman::{InterHumanDir, Split};
use crate::motion::{InteractionClip, Motion};
use crate::rng::Rng;
use crate::skeleton::{self, NUM_JOINTS};

pub use contact::{
    ContactRule, MAX_PENETRATION_M, Part, Penetration, penetration, segment_distance,
};

/// Frame rate of every synthetic clip.
pub const SYNTH_FPS: f32 = scenes::FPS;
/// Shortest and longest clip (frames).
pub const MIN_CLIP_FRAMES: usize = scenes::MIN_FRAMES;
pub const MAX_CLIP_FRAMES: usize = scenes::MAX_FRAMES;
/// Caption lines per clip.
pub const CAPTIONS_PER_CLIP: usize = 3;
/// Name of the per-clip metadata file at the dataset root.
pub const META_FILE: &str = "synth_meta.json";

/// Class names, in class-index order.
pub const CLASSES: &[&str] = &[
    "handshake",
    "high_five",
    "wave_back",
    "bow_back",
    "hug",
    "push_stumble",
    "punch_dodge",
    "hand_over",
    "point_look",
    "follow_step",
    "clap_together",
    "approach_stop",
];

/// An interaction class; `as usize` indexes [`CLASSES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum InteractionClass {
    Handshake,
    HighFive,
    WaveBack,
    BowBack,
    Hug,
    PushStumble,
    PunchDodge,
    HandOver,
    PointLook,
    FollowStep,
    ClapTogether,
    ApproachStop,
}

impl InteractionClass {
    pub const ALL: [InteractionClass; 12] = [
        InteractionClass::Handshake,
        InteractionClass::HighFive,
        InteractionClass::WaveBack,
        InteractionClass::BowBack,
        InteractionClass::Hug,
        InteractionClass::PushStumble,
        InteractionClass::PunchDodge,
        InteractionClass::HandOver,
        InteractionClass::PointLook,
        InteractionClass::FollowStep,
        InteractionClass::ClapTogether,
        InteractionClass::ApproachStop,
    ];
    pub fn name(self) -> &'static str {
        CLASSES[self as usize]
    }
    pub fn from_name(name: &str) -> Option<Self> {
        CLASSES
            .iter()
            .position(|c| *c == name)
            .map(|i| Self::ALL[i])
    }
    /// The class of clip `index` (round robin, so every class is equally common).
    pub fn of_clip(index: usize) -> Self {
        Self::ALL[index % Self::ALL.len()]
    }
    /// Caption templates (placeholders documented in the module `captions`).
    pub fn caption_templates(self) -> &'static [&'static str] {
        captions::templates(self)
    }
}

/// Which hand (or side) an action uses; for the step class, the direction of the step in the
/// actor's own frame; for the point class, the pointing hand (and side).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Hand {
    Left,
    Right,
    Both,
    None,
}

impl Hand {
    /// The word used in captions.
    pub fn word(self) -> &'static str {
        match self {
            Hand::Left => "left",
            Hand::Right => "right",
            Hand::Both => "both",
            Hand::None => "",
        }
    }
    /// Wrist joint index of a one-hand choice.
    pub fn wrist_joint(self) -> Option<usize> {
        match self {
            Hand::Left => Some(skeleton::Joint::LeftWrist.index()),
            Hand::Right => Some(skeleton::Joint::RightWrist.index()),
            _ => None,
        }
    }
}

/// Options of [`write_dataset`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SynthOptions {
    /// Number of clips (at least 1).
    pub clips: usize,
    /// Seed; clip `i` is `generate_clip(seed, i)`.
    pub seed: u64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            clips: 1200,
            seed: 0,
        }
    }
}

/// What a clip is, beyond its motion: for the evaluator, the tests and the curious.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipMeta {
    pub id: String,
    pub seed: u64,
    pub index: usize,
    /// A name of [`CLASSES`].
    pub class: String,
    /// File index (0 = person1, 1 = person2) of the actor; the other person reacts.
    pub actor: usize,
    /// The actor's hand (or side, see [`Hand`]).
    pub handedness: Hand,
    /// The reactor's hand where it uses one.
    pub reactor_handedness: Hand,
    /// Direction in the actor's frame for the point and step classes.
    pub side: Hand,
    /// First frame of the actor's action.
    pub cue_frame: usize,
    /// First frame of the reactor's reaction.
    pub reaction_onset_frame: usize,
    /// `(reaction_onset_frame - cue_frame) / fps` in ms.
    pub onset_delay_ms: f32,
    /// The interaction's moment: hands meet, punch extended, deepest bow, hug closed.
    pub key_frame: usize,
    /// Horizontal pelvis distance at frame 0 (m).
    pub distance_m: f32,
    /// Horizontal pelvis distance at the key frame (m).
    pub key_distance_m: f32,
    pub frames: usize,
    pub fps: f32,
    /// Duration multiplier of the script (> 1 slower).
    pub speed: f32,
    /// Amplitude multiplier of the script.
    pub amplitude: f32,
    /// Mean bone scale of each person, in file order.
    pub body_scale: [f32; 2],
    /// Heading of the scene about +Y (rad).
    pub heading_rad: f32,
    /// Extra distance added to resolve interpenetration (m).
    pub separation_fix_m: f32,
    pub split: Split,
}

/// A generated clip and its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthClip {
    pub clip: InteractionClip,
    pub meta: ClipMeta,
}

/// Measured validity of a clip (see [`check_clip`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClipQuality {
    /// Largest deviation of any bone from its mean length, either person (m).
    pub max_bone_deviation_m: f32,
    /// Lowest joint over all standing frames (every frame), either person (m).
    pub min_joint_height_m: f32,
    /// The highest per-frame lowest joint over standing frames (m): feet never float.
    pub max_lowest_joint_m: f32,
    /// Worst interpenetration outside allowed contacts (m).
    pub max_penetration_m: f32,
    /// Worst interpenetration of allowed contacts (m).
    pub max_contact_penetration_m: f32,
    /// Reaction onset minus cue (ms).
    pub onset_delay_ms: f32,
    pub all_finite: bool,
    pub fps: f32,
    pub frames: usize,
}

/// Thresholds of [`ClipQuality::problems`].
pub const MAX_BONE_DEVIATION_M: f32 = 1e-4;
pub const FLOOR_RANGE_M: (f32, f32) = (-0.01, 0.03);
pub const ONSET_DELAY_RANGE_MS: (f32, f32) = (150.0, 400.0);

impl ClipQuality {
    /// Every violated requirement, in words; empty for a valid clip.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !self.all_finite {
            out.push("non-finite values".to_string());
        }
        if self.max_bone_deviation_m.is_nan() || self.max_bone_deviation_m >= MAX_BONE_DEVIATION_M {
            out.push(format!(
                "bone length deviates by {} m",
                self.max_bone_deviation_m
            ));
        }
        if self.min_joint_height_m.is_nan() || self.min_joint_height_m < FLOOR_RANGE_M.0 {
            out.push(format!(
                "joint below the floor: {} m",
                self.min_joint_height_m
            ));
        }
        if self.max_lowest_joint_m.is_nan() || self.max_lowest_joint_m > FLOOR_RANGE_M.1 {
            out.push(format!(
                "feet above the floor: {} m",
                self.max_lowest_joint_m
            ));
        }
        if self.max_penetration_m.is_nan() || self.max_penetration_m > MAX_PENETRATION_M {
            out.push(format!("interpenetration {} m", self.max_penetration_m));
        }
        let (lo, hi) = ONSET_DELAY_RANGE_MS;
        if !(lo..=hi).contains(&self.onset_delay_ms) {
            out.push(format!("onset delay {} ms", self.onset_delay_ms));
        }
        if (self.fps - SYNTH_FPS).abs() > 1e-3 {
            out.push(format!("fps {}", self.fps));
        }
        if !(MIN_CLIP_FRAMES..=MAX_CLIP_FRAMES).contains(&self.frames) {
            out.push(format!("{} frames", self.frames));
        }
        out
    }
    pub fn is_valid(&self) -> bool {
        self.problems().is_empty()
    }
}

/// Why a dataset could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("asked for 0 clips; a dataset needs at least one")]
    NoClips,
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{}: cannot serialise the metadata: {source}", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
}

/// Summary of a written dataset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthReport {
    pub root: PathBuf,
    pub seed: u64,
    pub clips: usize,
    pub frames: usize,
    pub per_class: BTreeMap<String, usize>,
    pub per_split: BTreeMap<String, usize>,
    /// Clips whose actor is person 2 in the files.
    pub actor_is_person2: usize,
}

/// The split of clip `index`: stratified by class, about 80/10/10, and a function of the
/// index only (so adding clips never moves existing ones).
pub fn split_of(index: usize) -> Split {
    let n = InteractionClass::ALL.len();
    let (class, rank) = (index % n, index / n);
    match (rank + class) % 10 {
        8 => Split::Val,
        9 => Split::Test,
        _ => Split::Train,
    }
}

fn random_body_scale(rng: &mut Rng) -> [f32; NUM_JOINTS] {
    let global = rng.range(0.93, 1.07);
    let mut s = [1.0f32; NUM_JOINTS];
    for j in 1..NUM_JOINTS {
        s[j] = (global * rng.range(0.97, 1.03)).clamp(0.9, 1.1);
    }
    // Left and right bones equal, so that a mirrored clip is the same body.
    for j in 0..NUM_JOINTS {
        let m = skeleton::MIRROR[j];
        if m < j {
            s[j] = s[m];
        }
    }
    s
}

/// How many times a clip is rebuilt further apart before it is accepted as is.
const MAX_SEPARATION_TRIES: usize = 6;

/// Generate clip `index` of dataset `seed`. Depends on `(seed, index)` only.
pub fn generate_clip(seed: u64, index: usize) -> SynthClip {
    let mut rng = Rng::derive(seed, index as u64);
    let class = InteractionClass::of_clip(index);
    let bodies = [
        rig::Body::new(&random_body_scale(&mut rng)),
        rig::Body::new(&random_body_scale(&mut rng)),
    ];
    let idles = [
        scenes::Idle::sample(&mut rng),
        scenes::Idle::sample(&mut rng),
    ];
    let actor = rng.below(2);
    let heading = rng.range(-std::f32::consts::PI, std::f32::consts::PI);
    let offset = Vec3::new(rng.range(-1.5, 1.5), 0.0, rng.range(-1.5, 1.5));
    let mut params = scenes::Params::sample(class, &mut rng);

    let mut scene = scenes::build(&params, &bodies, &idles);
    for _ in 0..MAX_SEPARATION_TRIES {
        let worst = scene_penetration(&scene, &bodies).forbidden_m;
        if worst <= MAX_PENETRATION_M - 0.002 {
            break;
        }
        params.extra_gap += worst + 0.01;
        scene = scenes::build(&params, &bodies, &idles);
    }

    let rot = Quat::from_rotation_y(heading);
    let place = |frames: Vec<crate::motion::Frame>| {
        // Finite by construction (tests check it); a failure here is a generator bug.
        #[allow(clippy::expect_used)]
        Motion::new(SYNTH_FPS, frames)
            .expect("synthetic motion is finite")
            .transformed(rot, offset)
    };
    let frames = scene.a.len();
    let horizontal = |f: usize| {
        let (pa, pb) = (scene.a[f].positions[0], scene.b[f].positions[0]);
        Vec3::new(pa.x - pb.x, 0.0, pa.z - pb.z).length()
    };
    let key_frame = scene.key_frame.min(frames - 1);
    let distance_m = horizontal(0);
    let key_distance_m = horizontal(key_frame);
    let a = place(scene.a);
    let b = place(scene.b);
    let persons = if actor == 0 { [a, b] } else { [b, a] };
    let facts = captions::CaptionFacts {
        class,
        actor,
        hand: params.hand,
        reactor_hand: params.reactor_hand,
        side: params.side,
    };
    let lines = captions::captions(&facts, &mut rng, CAPTIONS_PER_CLIP);
    let id = format!("{index:06}");
    let body_scale = if actor == 0 {
        [bodies[0].scale, bodies[1].scale]
    } else {
        [bodies[1].scale, bodies[0].scale]
    };
    // Same fps and length by construction.
    #[allow(clippy::expect_used)]
    let clip = InteractionClip::new(id.clone(), persons, lines).expect("persons match");
    let onset = params.cue + params.delay;
    SynthClip {
        clip,
        meta: ClipMeta {
            id,
            seed,
            index,
            class: class.name().to_string(),
            actor,
            handedness: params.hand,
            reactor_handedness: params.reactor_hand,
            side: params.side,
            cue_frame: params.cue,
            reaction_onset_frame: onset,
            onset_delay_ms: params.delay as f32 * 1000.0 / SYNTH_FPS,
            key_frame,
            distance_m,
            key_distance_m,
            frames,
            fps: SYNTH_FPS,
            speed: params.speed,
            amplitude: params.amp,
            body_scale,
            heading_rad: heading,
            separation_fix_m: params.extra_gap,
            split: split_of(index),
        },
    }
}

fn scene_penetration(scene: &scenes::Scene, bodies: &[rig::Body; 2]) -> contact::Penetration {
    let mut worst = contact::Penetration::default();
    for (fa, fb) in scene.a.iter().zip(&scene.b) {
        let p = contact::penetration(
            &fa.positions,
            bodies[0].scale,
            &fb.positions,
            bodies[1].scale,
            scene.rule,
            true,
        );
        worst.forbidden_m = worst.forbidden_m.max(p.forbidden_m);
        worst.allowed_m = worst.allowed_m.max(p.allowed_m);
    }
    worst
}

fn contact_rule(class: Option<InteractionClass>) -> contact::ContactRule {
    use InteractionClass as C;
    match class {
        Some(C::Handshake | C::HighFive | C::HandOver | C::ClapTogether) => {
            contact::ContactRule::Hands
        }
        Some(C::Hug) => contact::ContactRule::Hug,
        Some(C::PushStumble) => contact::ContactRule::Push,
        _ => contact::ContactRule::None,
    }
}

/// Measure a clip: bone lengths, floor contact, interpenetration (with the class's allowed
/// contacts), onset delay, finiteness.
///
/// Standing frames: all of them (every class keeps at least one foot planted in every frame,
/// including bows, steps and the push's stumble). Bodies are 18 capsules each (hips, belly,
/// chest, shoulders, head, upper arms, forearms, hands, thighs, shins; radii 4-12 cm scaled by
/// the body). Allowed contacts, excluded from `max_penetration_m` and reported in
/// `max_contact_penetration_m`: hand/forearm against hand/forearm in handshake, high-five,
/// hand-over and clap; the pusher's hand/forearm against the pushed person's chest, belly,
/// shoulders and upper arms in push; in hug, any arm part of either against the other's
/// chest, belly, shoulders and arms, and chest against chest. Heads, hips and legs never.
pub fn check_clip(c: &SynthClip) -> ClipQuality {
    let rule = contact_rule(InteractionClass::from_name(&c.meta.class));
    let [p0, p1] = &c.clip.persons;
    let mut q = ClipQuality {
        max_bone_deviation_m: p0
            .bone_length_stats()
            .max_deviation_m
            .max(p1.bone_length_stats().max_deviation_m),
        min_joint_height_m: f32::INFINITY,
        max_lowest_joint_m: f32::NEG_INFINITY,
        max_penetration_m: 0.0,
        max_contact_penetration_m: 0.0,
        onset_delay_ms: (c.meta.reaction_onset_frame as f32 - c.meta.cue_frame as f32) * 1000.0
            / c.clip.fps(),
        all_finite: true,
        fps: c.clip.fps(),
        frames: c.clip.len(),
    };
    for (f0, f1) in p0.frames().iter().zip(p1.frames()) {
        for f in [f0, f1] {
            q.all_finite &= f.positions.iter().all(|p| p.is_finite())
                && f.rotations.iter().all(|r| r.is_finite());
            let low = f
                .positions
                .iter()
                .map(|p| p.y)
                .fold(f32::INFINITY, f32::min);
            q.min_joint_height_m = q.min_joint_height_m.min(low);
            q.max_lowest_joint_m = q.max_lowest_joint_m.max(low);
        }
        let (actor, reactor) = if c.meta.actor == 0 {
            (f0, f1)
        } else {
            (f1, f0)
        };
        let (sa, sr) = if c.meta.actor == 0 {
            (c.meta.body_scale[0], c.meta.body_scale[1])
        } else {
            (c.meta.body_scale[1], c.meta.body_scale[0])
        };
        let p = contact::penetration(&actor.positions, sa, &reactor.positions, sr, rule, true);
        q.max_penetration_m = q.max_penetration_m.max(p.forbidden_m);
        q.max_contact_penetration_m = q.max_contact_penetration_m.max(p.allowed_m);
    }
    q
}

/// Everything written next to the clips.
#[derive(Debug, Serialize)]
struct MetaFile<'a> {
    seed: u64,
    clips: usize,
    classes: &'a [&'a str],
    /// The report without its root folder, so the same seed gives the same bytes anywhere.
    frames: usize,
    per_class: &'a BTreeMap<String, usize>,
    per_split: &'a BTreeMap<String, usize>,
    actor_is_person2: usize,
    meta: &'a [ClipMeta],
}

/// Write `opts.clips` clips in the InterHuman layout under `out`, with split files and
/// [`META_FILE`]. Refuses 0 clips.
pub fn write_dataset(out: &Path, opts: &SynthOptions) -> Result<SynthReport, SynthError> {
    if opts.clips == 0 {
        return Err(SynthError::NoClips);
    }
    let dir = InterHumanDir::new(out);
    let mut metas = Vec::with_capacity(opts.clips);
    let mut splits: [Vec<String>; 3] = Default::default();
    let mut report = SynthReport {
        root: out.to_path_buf(),
        seed: opts.seed,
        clips: opts.clips,
        frames: 0,
        per_class: CLASSES.iter().map(|c| (c.to_string(), 0)).collect(),
        per_split: Split::ALL
            .iter()
            .map(|s| (s.name().to_string(), 0))
            .collect(),
        actor_is_person2: 0,
    };
    for index in 0..opts.clips {
        let c = generate_clip(opts.seed, index);
        dir.write_clip(&c.clip)?;
        let m = c.meta;
        report.frames += m.frames;
        *report.per_class.entry(m.class.clone()).or_default() += 1;
        *report
            .per_split
            .entry(m.split.name().to_string())
            .or_default() += 1;
        report.actor_is_person2 += usize::from(m.actor == 1);
        let slot = Split::ALL.iter().position(|s| *s == m.split).unwrap_or(0);
        splits[slot].push(m.id.clone());
        metas.push(m);
    }
    dir.write_splits(&splits[0], &splits[1], &splits[2])?;
    let path = out.join(META_FILE);
    let file = MetaFile {
        seed: opts.seed,
        clips: opts.clips,
        classes: CLASSES,
        frames: report.frames,
        per_class: &report.per_class,
        per_split: &report.per_split,
        actor_is_person2: report.actor_is_person2,
        meta: &metas,
    };
    let bytes = serde_json::to_vec_pretty(&file).map_err(|source| SynthError::Json {
        path: path.clone(),
        source,
    })?;
    crate::npy::write_atomic(&path, &bytes)?;
    Ok(report)
}
