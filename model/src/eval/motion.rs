//! Motion-space metrics: what a robot executing a generated reaction meets, which the
//! evaluator's embeddings do not see (issue 18).
//!
//! Both persons' joint positions are read from their 262-d features
//! ([`canonical_positions`]: person 1's canonical frame for both, y up, floor at 0), at the
//! clip's frame rate:
//! - **jitter**: each person's mean joint acceleration `|p[t+1] - 2 p[t] + p[t-1]| fps^2`
//!   (m/s^2) and jerk (third difference, m/s^3), over all joints and frames; and the
//!   acceleration at the VQ-VAE's token boundaries (the second differences that span frames
//!   `4k - 1 .. 4k`) over the acceleration inside tokens (1 for motion that ignores them);
//! - **foot skating**: the mean horizontal speed (m/s) of the ankles and feet on frames where
//!   they are on the ground (below InterGen's contact heights, 0.12 m ankle / 0.05 m foot), and
//!   the share of those frames sliding faster than [`SKATE_SPEED_M_S`];
//! - **interpenetration**: per frame the deepest overlap of the two persons' capsule bodies
//!   (`symoflow_motion::synth`'s 18 capsules a person, average adult size) outside the
//!   contacts the caption allows, its mean (m) and the share of frames deeper than
//!   [`MAX_PENETRATION_M`];
//! - **contact**, on clips whose caption asks for touch ([`contact_kind`]: handshake, high
//!   five, clapping hands together: hand to hand; hug: hands to the partner's torso): the
//!   closest distance over the clip between person 2's hands and person 1's contact points,
//!   its excess over the ground truth's closest, and whether the hands touch (closer than
//!   [`TOUCH_M`]) within the ground truth's contact window (the frames its hands touch,
//!   widened by [`CONTACT_TOLERANCE_S`] each side).
//!
//! Each clip is measured, then the set's value is the mean over clips (contact over the
//! contact clips). Ratios to ground truth divide the set means.

use glam::Vec3;
use serde::Serialize;
use symoflow_motion::features::{CONTACT_HEIGHT_M, Feature262, canonical_positions};
use symoflow_motion::skeleton::{LEFT_FOOT_JOINTS, NUM_JOINTS, RIGHT_FOOT_JOINTS};
use symoflow_motion::synth::{ContactRule, MAX_PENETRATION_M, penetration};

use super::error::EvalError;
use super::metrics::Interval;
use crate::config::VqVaeConfig;

/// Hands closer than this touch (m): a handshake's palms meet with their centres ~5-8 cm apart.
pub const TOUCH_M: f32 = 0.10;
/// How far (s) either side of the ground truth's contact window a touch still counts.
pub const CONTACT_TOLERANCE_S: f32 = 0.5;
/// A grounded foot sliding faster than this (m/s) skates.
pub const SKATE_SPEED_M_S: f32 = 0.1;

/// Elbow, wrist of each arm.
const ARMS: [(usize, usize); 2] = [(18, 20), (19, 21)];
/// The torso points a hug's hands reach: spine1, spine2, spine3, neck, collars, shoulders.
const TORSO: [usize; 8] = [3, 6, 9, 12, 13, 14, 16, 17];

/// What touch a caption asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactKind {
    /// Hand to hand: handshake, high five, clapping the partner's hands.
    Hands,
    /// Hands on the partner's torso: a hug.
    Hug,
}

/// The touch `caption` asks for, from its words (any dataset's captions; case ignored), or
/// `None`.
pub fn contact_kind(caption: &str) -> Option<ContactKind> {
    let c = caption.to_lowercase();
    let any = |words: &[&str]| words.iter().any(|w| c.contains(w));
    if any(&["hug", "embrace"]) {
        Some(ContactKind::Hug)
    } else if any(&[
        "handshake",
        "high five",
        "high-five",
        "clap",
        "palms together",
    ]) || (c.contains("shake") && c.contains("hand"))
    {
        Some(ContactKind::Hands)
    } else {
        None
    }
}

/// The contacts the interpenetration measure allows for `caption` (besides those of
/// [`contact_kind`], a push's hands on the chest).
fn allowed_contact(caption: &str) -> ContactRule {
    match contact_kind(caption) {
        Some(ContactKind::Hands) => ContactRule::Hands,
        Some(ContactKind::Hug) => ContactRule::Hug,
        None => {
            let c = caption.to_lowercase();
            if c.contains("push") || c.contains("shove") {
                ContactRule::Push
            } else if c.contains("hand") && (c.contains("object") || c.contains("pass")) {
                ContactRule::Hands
            } else {
                ContactRule::None
            }
        }
    }
}

type Positions = Vec<[Vec3; NUM_JOINTS]>;

fn positions(features: &[Feature262], what: &str) -> Result<Positions, EvalError> {
    canonical_positions(features).map_err(|e| EvalError::InvalidOption {
        field: "motion",
        reason: format!("{what}: {e}"),
    })
}

/// Centre of each hand (past the wrist along the forearm, as the capsule bodies' hands).
fn hands(p: &[Vec3; NUM_JOINTS]) -> [Vec3; 2] {
    ARMS.map(|(e, w)| p[w] + (p[w] - p[e]) * 0.15)
}

/// Per frame, the distance between person 2's hands and person 1's contact points.
fn contact_distances(kind: ContactKind, p1: &Positions, p2: &Positions) -> Vec<f32> {
    p1.iter()
        .zip(p2)
        .map(|(a, b)| {
            let hb = hands(b);
            let targets: Vec<Vec3> = match kind {
                ContactKind::Hands => hands(a).to_vec(),
                ContactKind::Hug => TORSO.iter().map(|&j| a[j]).collect(),
            };
            hb.iter()
                .flat_map(|h| targets.iter().map(move |t| h.distance(*t)))
                .fold(f32::INFINITY, f32::min)
        })
        .collect()
}

/// How well a reaction reaches its partner: the closest distance (m) over the frames between
/// the reaction's hands and the partner's contact points, and the mean over frames of the
/// bodies' deepest forbidden overlap (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reach {
    pub closest_m: f32,
    pub penetration_m: f32,
}

impl Reach {
    /// Reaching within [`REACH_M`] costs nothing; beyond it, the shortfall; overlapping the
    /// partner's body, its depth. Lower is better (the contact guidance's choice).
    pub fn cost(&self) -> f32 {
        (self.closest_m - REACH_M).max(0.0) + self.penetration_m
    }
}

/// Hands this close to the partner's (m) reach it: about the ground truth's closest on the
/// synthetic contact classes (6 cm).
pub const REACH_M: f32 = 0.06;

/// [`Reach`] of `reaction` towards `partner` for a `kind` of touch asked by `caption` (which
/// also says which other contacts are allowed), both persons' features in one frame.
pub fn reach(
    kind: ContactKind,
    caption: &str,
    partner: &[Feature262],
    reaction: &[Feature262],
) -> Result<Reach, EvalError> {
    let p1 = positions(partner, "partner")?;
    let p2 = positions(reaction, "reaction")?;
    let closest_m = contact_distances(kind, &p1, &p2)
        .into_iter()
        .fold(f32::INFINITY, f32::min);
    let rule = allowed_contact(caption);
    let depths: Vec<f32> = p1
        .iter()
        .zip(&p2)
        .map(|(a, b)| frame_penetration(rule, a, b))
        .collect();
    let penetration_m = depths.iter().sum::<f32>() / depths.len().max(1) as f32;
    Ok(Reach {
        closest_m,
        penetration_m,
    })
}

/// The deepest overlap of two bodies in one frame outside the contacts `rule` allows (m).
fn frame_penetration(rule: ContactRule, a: &[Vec3; NUM_JOINTS], b: &[Vec3; NUM_JOINTS]) -> f32 {
    let depth = penetration(a, 1.0, b, 1.0, rule, true).forbidden_m;
    if rule == ContactRule::Push {
        // Either person may be the pusher.
        depth.min(penetration(a, 1.0, b, 1.0, rule, false).forbidden_m)
    } else {
        depth
    }
}

/// Jitter and skating of one person.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct PersonValues {
    acceleration: f64,
    jerk: f64,
    boundary: f64,
    interior: f64,
    skating: f64,
    skating_frames: f64,
}

fn person_values(p: &Positions, fps: f32) -> PersonValues {
    let fps = f64::from(fps);
    let n = p.len();
    let mut v = PersonValues::default();
    let d = VqVaeConfig::TIME_DOWNSAMPLE;
    let (mut acc_sum, mut acc_n, mut jerk_sum, mut jerk_n) = (0.0, 0usize, 0.0, 0usize);
    let (mut b_sum, mut b_n, mut i_sum, mut i_n) = (0.0, 0usize, 0.0, 0usize);
    for t in 1..n.saturating_sub(1) {
        let mut frame = 0.0;
        for j in 0..NUM_JOINTS {
            frame += f64::from((p[t + 1][j] - p[t][j] * 2.0 + p[t - 1][j]).length());
        }
        let frame = frame / NUM_JOINTS as f64 * fps * fps;
        acc_sum += frame;
        acc_n += 1;
        // The stencil t-1, t, t+1 spans a token boundary when t or t + 1 starts a token.
        if t % d == 0 || (t + 1) % d == 0 {
            b_sum += frame;
            b_n += 1;
        } else {
            i_sum += frame;
            i_n += 1;
        }
    }
    for t in 1..n.saturating_sub(2) {
        let mut frame = 0.0;
        for j in 0..NUM_JOINTS {
            let third = p[t + 2][j] - p[t + 1][j] * 3.0 + p[t][j] * 3.0 - p[t - 1][j];
            frame += f64::from(third.length());
        }
        jerk_sum += frame / NUM_JOINTS as f64 * fps * fps * fps;
        jerk_n += 1;
    }
    let mean = |s: f64, n: usize| if n == 0 { 0.0 } else { s / n as f64 };
    v.acceleration = mean(acc_sum, acc_n);
    v.jerk = mean(jerk_sum, jerk_n);
    v.boundary = mean(b_sum, b_n);
    v.interior = mean(i_sum, i_n);
    let feet = [
        (LEFT_FOOT_JOINTS[0], CONTACT_HEIGHT_M[0]),
        (LEFT_FOOT_JOINTS[1], CONTACT_HEIGHT_M[1]),
        (RIGHT_FOOT_JOINTS[0], CONTACT_HEIGHT_M[0]),
        (RIGHT_FOOT_JOINTS[1], CONTACT_HEIGHT_M[1]),
    ];
    let (mut s_sum, mut s_n, mut sliding) = (0.0, 0usize, 0usize);
    for t in 0..n.saturating_sub(1) {
        for &(j, h) in &feet {
            if p[t][j].y < h && p[t + 1][j].y < h {
                let step = p[t + 1][j] - p[t][j];
                let speed = f64::from(Vec3::new(step.x, 0.0, step.z).length()) * fps;
                s_sum += speed;
                s_n += 1;
                if speed > f64::from(SKATE_SPEED_M_S) {
                    sliding += 1;
                }
            }
        }
    }
    v.skating = mean(s_sum, s_n);
    v.skating_frames = if s_n == 0 {
        0.0
    } else {
        sliding as f64 / s_n as f64
    };
    v
}

/// What the ground truth says about one clip, for the contact measures.
#[derive(Debug, Clone, PartialEq)]
pub struct ItemReference {
    pub caption: String,
    pub fps: f32,
    pub contact: Option<ContactKind>,
    /// Ground truth's closest contact distance (m), on contact clips.
    pub closest_m: Option<f32>,
    /// Frames `[start, end)` in which the ground truth touches, widened by the tolerance; empty
    /// when it never does.
    pub window: Option<(usize, usize)>,
}

/// The ground truth's contact facts of every clip, measured once per evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionReference {
    pub items: Vec<ItemReference>,
}

impl MotionReference {
    /// From the clips' captions, frame rates and ground-truth features (both persons, one
    /// frame).
    pub fn new(clips: &[(String, f32, [&[Feature262]; 2])]) -> Result<Self, EvalError> {
        let mut items = Vec::with_capacity(clips.len());
        for (i, (caption, fps, pair)) in clips.iter().enumerate() {
            if !(fps.is_finite() && *fps > 0.0) {
                return Err(EvalError::InvalidOption {
                    field: "fps",
                    reason: format!("clip {i}: {fps}"),
                });
            }
            let contact = contact_kind(caption);
            let (mut closest_m, mut window) = (None, None);
            if let Some(kind) = contact {
                let p1 = positions(pair[0], &format!("ground truth of clip {i}, person 1"))?;
                let p2 = positions(pair[1], &format!("ground truth of clip {i}, person 2"))?;
                let d = contact_distances(kind, &p1, &p2);
                closest_m = Some(d.iter().copied().fold(f32::INFINITY, f32::min));
                let touching: Vec<usize> = (0..d.len()).filter(|&t| d[t] < TOUCH_M).collect();
                if let (Some(&first), Some(&last)) = (touching.first(), touching.last()) {
                    let pad = (CONTACT_TOLERANCE_S * fps).round() as usize;
                    window = Some((first.saturating_sub(pad), (last + 1 + pad).min(d.len())));
                }
            }
            items.push(ItemReference {
                caption: caption.clone(),
                fps: *fps,
                contact,
                closest_m,
                window,
            });
        }
        Ok(Self { items })
    }
}

/// The motion metrics of one set of pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotionValues {
    /// Mean joint acceleration of person 1, person 2 (m/s^2).
    pub acceleration: [f64; 2],
    /// Mean joint jerk (m/s^3).
    pub jerk: [f64; 2],
    /// Acceleration across token boundaries over acceleration inside tokens.
    pub boundary_ratio: [f64; 2],
    /// Mean horizontal speed of grounded feet (m/s).
    pub foot_skating: [f64; 2],
    /// Share of grounded foot frames sliding faster than [`SKATE_SPEED_M_S`].
    pub skating_frames: [f64; 2],
    /// Mean over frames of the deepest forbidden overlap of the two bodies (m).
    pub penetration_m: f64,
    /// Share of frames overlapping deeper than [`MAX_PENETRATION_M`].
    pub penetration_frames: f64,
    /// Clips whose caption asks for touch.
    pub contact_clips: usize,
    /// Mean closest contact distance over the contact clips (m).
    pub closest_m: Option<f64>,
    /// Mean of (closest - ground truth's closest) over the contact clips (m).
    pub closest_excess_m: Option<f64>,
    /// Share of the contact clips (those whose ground truth touches) touching within the
    /// ground truth's contact window.
    pub touch_rate: Option<f64>,
}

/// Measures `pairs` (both persons' features per clip, in `reference`'s order). Contact and
/// interpenetration are measured against `partners` where given (the real partner a reaction
/// meets) instead of each pair's person 1.
pub fn motion_values(
    pairs: &[[Vec<Feature262>; 2]],
    partners: Option<&[&[Feature262]]>,
    reference: &MotionReference,
) -> Result<MotionValues, EvalError> {
    if pairs.len() != reference.items.len() {
        return Err(EvalError::CountMismatch {
            what: "motions measured and their ground-truth references",
            left: pairs.len(),
            right: reference.items.len(),
        });
    }
    if let Some(p) = partners
        && p.len() != pairs.len()
    {
        return Err(EvalError::CountMismatch {
            what: "motions measured and their partners",
            left: pairs.len(),
            right: p.len(),
        });
    }
    let mut per = Vec::with_capacity(pairs.len());
    let (mut pen_frames, mut frames) = (0usize, 0usize);
    let (mut closest, mut excess, mut touch, mut touch_clips) = (Vec::new(), Vec::new(), 0, 0);
    let mut pen_clip = Vec::with_capacity(pairs.len());
    for (i, (pair, r)) in pairs.iter().zip(&reference.items).enumerate() {
        let p1 = positions(&pair[0], &format!("clip {i}, person 1"))?;
        let p2 = positions(&pair[1], &format!("clip {i}, person 2"))?;
        per.push([person_values(&p1, r.fps), person_values(&p2, r.fps)]);
        let partner = match partners {
            Some(p) => positions(p[i], &format!("clip {i}, partner"))?,
            None => p1,
        };
        let rule = allowed_contact(&r.caption);
        let (mut clip_sum, mut clip_n) = (0.0, 0usize);
        for (a, b) in partner.iter().zip(&p2) {
            let depth = frame_penetration(rule, a, b);
            clip_sum += f64::from(depth);
            clip_n += 1;
            if depth > MAX_PENETRATION_M {
                pen_frames += 1;
            }
        }
        frames += clip_n;
        pen_clip.push(if clip_n == 0 {
            0.0
        } else {
            clip_sum / clip_n as f64
        });
        if let Some(kind) = r.contact {
            let d = contact_distances(kind, &partner, &p2);
            let c = d.iter().copied().fold(f32::INFINITY, f32::min);
            closest.push(f64::from(c));
            if let Some(gt) = r.closest_m {
                excess.push(f64::from(c - gt));
            }
            if let Some((s, e)) = r.window {
                touch_clips += 1;
                if d[s.min(d.len())..e.min(d.len())]
                    .iter()
                    .any(|&x| x < TOUCH_M)
                {
                    touch += 1;
                }
            }
        }
    }
    let mean = |v: &[f64]| {
        if v.is_empty() {
            None
        } else {
            Some(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    let col = |k: usize, f: fn(&PersonValues) -> f64| {
        mean(&per.iter().map(|p| f(&p[k])).collect::<Vec<_>>()).unwrap_or(0.0)
    };
    let pair_of = |f: fn(&PersonValues) -> f64| [col(0, f), col(1, f)];
    let boundary = pair_of(|p| p.boundary);
    let interior = pair_of(|p| p.interior);
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
    let values = MotionValues {
        acceleration: pair_of(|p| p.acceleration),
        jerk: pair_of(|p| p.jerk),
        boundary_ratio: [
            ratio(boundary[0], interior[0]),
            ratio(boundary[1], interior[1]),
        ],
        foot_skating: pair_of(|p| p.skating),
        skating_frames: pair_of(|p| p.skating_frames),
        penetration_m: mean(&pen_clip).unwrap_or(0.0),
        penetration_frames: if frames == 0 {
            0.0
        } else {
            pen_frames as f64 / frames as f64
        },
        contact_clips: closest.len(),
        closest_m: mean(&closest),
        closest_excess_m: mean(&excess),
        touch_rate: (touch_clips > 0).then(|| touch as f64 / touch_clips as f64),
    };
    check_finite(&values)?;
    Ok(values)
}

fn check_finite(v: &MotionValues) -> Result<(), EvalError> {
    let all = [
        v.acceleration[0],
        v.acceleration[1],
        v.jerk[0],
        v.jerk[1],
        v.boundary_ratio[0],
        v.boundary_ratio[1],
        v.foot_skating[0],
        v.foot_skating[1],
        v.penetration_m,
        v.closest_m.unwrap_or(0.0),
        v.closest_excess_m.unwrap_or(0.0),
    ];
    if let Some(index) = all.iter().position(|x| !x.is_finite()) {
        return Err(EvalError::NonFinite {
            what: "motion metrics",
            index,
        });
    }
    Ok(())
}

/// A row's motion metrics over its replications, with ratios to the ground truth's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotionSummary {
    pub acceleration: [Interval; 2],
    pub jerk: [Interval; 2],
    pub boundary_ratio: [Interval; 2],
    pub foot_skating: [Interval; 2],
    pub skating_frames: [Interval; 2],
    pub penetration_m: Interval,
    pub penetration_frames: Interval,
    pub contact_clips: usize,
    pub closest_m: Option<Interval>,
    pub closest_excess_m: Option<Interval>,
    pub touch_rate: Option<Interval>,
    /// Mean acceleration of each person over the ground truth's.
    pub acceleration_ratio: [f64; 2],
    /// Mean jerk of each person over the ground truth's.
    pub jerk_ratio: [f64; 2],
}

impl MotionSummary {
    /// Summarises replications (each one set's values), with ratios to `ground_truth`.
    pub fn of(values: &[MotionValues], ground_truth: &MotionValues) -> Result<Self, EvalError> {
        let col = |f: &dyn Fn(&MotionValues) -> f64| -> Result<Interval, EvalError> {
            Interval::of(&values.iter().map(f).collect::<Vec<_>>())
        };
        let pair = |f: &dyn Fn(&MotionValues) -> [f64; 2]| -> Result<[Interval; 2], EvalError> {
            Ok([col(&|v| f(v)[0])?, col(&|v| f(v)[1])?])
        };
        let opt =
            |f: &dyn Fn(&MotionValues) -> Option<f64>| -> Result<Option<Interval>, EvalError> {
                let v: Option<Vec<f64>> = values.iter().map(f).collect();
                match v {
                    Some(v) if !v.is_empty() => Ok(Some(Interval::of(&v)?)),
                    _ => Ok(None),
                }
            };
        let acceleration = pair(&|v| v.acceleration)?;
        let jerk = pair(&|v| v.jerk)?;
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
        Ok(Self {
            acceleration_ratio: [
                ratio(acceleration[0].mean, ground_truth.acceleration[0]),
                ratio(acceleration[1].mean, ground_truth.acceleration[1]),
            ],
            jerk_ratio: [
                ratio(jerk[0].mean, ground_truth.jerk[0]),
                ratio(jerk[1].mean, ground_truth.jerk[1]),
            ],
            acceleration,
            jerk,
            boundary_ratio: pair(&|v| v.boundary_ratio)?,
            foot_skating: pair(&|v| v.foot_skating)?,
            skating_frames: pair(&|v| v.skating_frames)?,
            penetration_m: col(&|v| v.penetration_m)?,
            penetration_frames: col(&|v| v.penetration_frames)?,
            contact_clips: values.first().map_or(0, |v| v.contact_clips),
            closest_m: opt(&|v| v.closest_m)?,
            closest_excess_m: opt(&|v| v.closest_excess_m)?,
            touch_rate: opt(&|v| v.touch_rate)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn captions_that_ask_for_touch() {
        assert_eq!(
            contact_kind("Two people shake hands."),
            Some(ContactKind::Hands)
        );
        assert_eq!(
            contact_kind("The first person extends the left hand and the second person shakes it."),
            Some(ContactKind::Hands)
        );
        assert_eq!(
            contact_kind("Two people give each other a high five."),
            Some(ContactKind::Hands)
        );
        assert_eq!(
            contact_kind("Two people clap their hands together."),
            Some(ContactKind::Hands)
        );
        assert_eq!(
            contact_kind("Two people embrace each other."),
            Some(ContactKind::Hug)
        );
        assert_eq!(contact_kind("Two people wave at each other."), None);
        assert_eq!(contact_kind("Two people bow to each other."), None);
        assert_eq!(
            allowed_contact("one person shoves the other person."),
            ContactRule::Push
        );
    }
}
