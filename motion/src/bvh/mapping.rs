//! Name presets that map a BVH hierarchy onto SMPL-22, and the synthesis of the SMPL joints a
//! source skeleton lacks.
//!
//! A BVH joint's position is its origin, so each SMPL joint maps to the source joint that starts
//! at the same place: SMPL `left_hip` is LaFAN1's `LeftUpLeg` (the thigh starts at the hip),
//! `left_collar` is `LeftShoulder` (the clavicle), `left_shoulder` is `LeftArm`.
//!
//! Required SMPL joints (a file without them is [`ReadErrorKind::MissingJoint`]): see
//! [`REQUIRED_JOINTS`]. The others ([`SYNTHESISABLE_JOINTS`]) are placed, when no source joint
//! maps onto them, *rigidly in one source joint's frame*, so their bones keep one length over
//! the clip whenever the source's own bones do:
//! - spine1 / spine2 / spine3 / neck: on the rest-pose line from the nearest mapped joint below
//!   them in the chain pelvis-spine1-spine2-spine3-neck-head to the nearest mapped one above, at
//!   even fractions;
//! - collars: half-way from spine3 to the shoulder in the rest pose;
//!
//!   both carried by the frame of the upper joint's source parent when that parent lies on the
//!   way up from the lower joint (then the upper joint is rigid in the same frame, so both new
//!   bones keep their lengths), else by the lower joint's frame;
//! - feet (SMPL's toe joints): at the ankle joint's End Site (else its first child joint), in
//!   the ankle's frame; with neither, the SMPL rest foot offset turned into the file's rest
//!   facing and scaled by the ratio of the file's shin to SMPL's.
//!
//! A synthesisable joint whose source sits on its SMPL parent in the rest pose (CMU's
//! `LowerBack` has a zero offset from `Hips`) is synthesised instead: a zero-length bone would
//! leave the fitted pelvis orientation undefined.

use std::collections::BTreeMap;
use std::fmt;

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::parse::BvhFile;
use crate::error::ReadErrorKind;
use crate::skeleton::{self, JOINT_NAMES, JOINTS, Joint, NUM_JOINTS, PARENTS};

/// A naming convention of BVH skeletons.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// SMPL-22's own names ([`skeleton::JOINT_NAMES`]); what [`super::bvh_string`] writes.
    Smpl,
    /// Ubisoft LaFAN1: `Hips`, `LeftUpLeg`, `LeftLeg`, `LeftFoot`, `LeftToe`, `Spine`,
    /// `Spine1`, `Spine2`, `Neck`, `Head`, `LeftShoulder`, `LeftArm`, `LeftForeArm`, `LeftHand`.
    Lafan1,
    /// Mixamo: LaFAN1's names with `LeftToeBase`, behind an optional `mixamorig:` (or
    /// `mixamorig1:`, `mixamorig_`) prefix.
    Mixamo,
    /// CMU: the ASF bone names (`root`, `lfemur`, `ltibia`, `lfoot`, `ltoes`, `lowerback`,
    /// `upperback`, `thorax`, `lowerneck`, `head`, `lclavicle`, `lhumerus`, `lradius`, `lwrist`)
    /// and the common BVH conversion's (`Hips`, `LeftUpLeg`, ..., `LeftToeBase`, `LowerBack`,
    /// `Spine`, `Spine1`, `Neck`, `Head`, `LeftShoulder`, `LeftArm`, ...).
    Cmu,
    /// Fuzzy: case-insensitive keywords (thigh, calf, forearm, clavicle, ...), `xxx:` prefixes
    /// stripped, sides from `Left`/`L_`/`l` prefixes or `_L`/`.L` suffixes. Spine joints are
    /// ordered by depth below the neck.
    Generic,
}

impl Preset {
    /// Every preset, in the order that breaks ties when auto-selecting (specific first).
    pub const ALL: [Preset; 5] = [
        Preset::Smpl,
        Preset::Lafan1,
        Preset::Mixamo,
        Preset::Cmu,
        Preset::Generic,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Smpl => "smpl",
            Preset::Lafan1 => "lafan1",
            Preset::Mixamo => "mixamo",
            Preset::Cmu => "cmu",
            Preset::Generic => "generic",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                format!("unknown BVH preset {s:?} (expected smpl, lafan1, mixamo, cmu or generic)")
            })
    }
}

/// SMPL joints a source skeleton must provide (by preset or override).
pub const REQUIRED_JOINTS: [Joint; 14] = [
    Joint::Pelvis,
    Joint::LeftHip,
    Joint::RightHip,
    Joint::LeftKnee,
    Joint::RightKnee,
    Joint::LeftAnkle,
    Joint::RightAnkle,
    Joint::Head,
    Joint::LeftShoulder,
    Joint::RightShoulder,
    Joint::LeftElbow,
    Joint::RightElbow,
    Joint::LeftWrist,
    Joint::RightWrist,
];

/// SMPL joints that are synthesised when absent (see the module documentation for how).
pub const SYNTHESISABLE_JOINTS: [Joint; 8] = [
    Joint::Spine1,
    Joint::Spine2,
    Joint::Spine3,
    Joint::Neck,
    Joint::LeftCollar,
    Joint::RightCollar,
    Joint::LeftFoot,
    Joint::RightFoot,
];

/// Where one SMPL joint's position comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum JointSource {
    /// The source joint the preset named.
    Preset { source: usize, name: String },
    /// The source joint that the caller's `joint_map` named.
    Override { source: usize, name: String },
    /// No source joint: placed rigidly in the frame of source joint `anchor`.
    Synthesised {
        anchor: usize,
        anchor_name: String,
        method: Synthesis,
    },
}

impl JointSource {
    /// The source joint whose position this is, if it is not synthesised.
    pub fn source(&self) -> Option<usize> {
        match self {
            JointSource::Preset { source, .. } | JointSource::Override { source, .. } => {
                Some(*source)
            }
            JointSource::Synthesised { .. } => None,
        }
    }
}

/// How a synthesised joint was placed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Synthesis {
    /// At `fraction` of the rest-pose way from SMPL joint `from` to SMPL joint `to`.
    Between {
        from: Joint,
        to: Joint,
        fraction: f64,
    },
    /// At the anchor's End Site.
    EndSite,
    /// At the anchor's first child joint's rest offset.
    ChildJoint,
    /// SMPL's rest offset, turned to the file's rest facing and scaled to its shin length.
    RestOffset,
}

/// Which source joint (or synthesis) gives each SMPL joint, and which preset chose them.
#[derive(Debug, Clone, PartialEq)]
pub struct JointMapping {
    pub preset: Preset,
    /// Indexed by SMPL joint ([`Joint::index`]).
    pub joints: [JointSource; NUM_JOINTS],
}

impl JointMapping {
    pub fn source_of(&self, joint: Joint) -> &JointSource {
        &self.joints[joint.index()]
    }
    /// Number of SMPL joints backed by a source joint (not synthesised).
    pub fn mapped_count(&self) -> usize {
        self.joints.iter().filter(|s| s.source().is_some()).count()
    }
}

impl fmt::Display for JointMapping {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "preset {}", self.preset)?;
        for (j, source) in self.joints.iter().enumerate() {
            let smpl = JOINT_NAMES[j];
            match source {
                JointSource::Preset { name, .. } => writeln!(f, "  {smpl:<15} <- {name}")?,
                JointSource::Override { name, .. } => {
                    writeln!(f, "  {smpl:<15} <- {name} (joint_map)")?
                }
                JointSource::Synthesised {
                    anchor_name,
                    method,
                    ..
                } => {
                    let how = match method {
                        Synthesis::Between { from, to, fraction } => format!(
                            "{fraction:.2} of the way from {} to {}",
                            from.name(),
                            to.name()
                        ),
                        Synthesis::EndSite => "End Site".to_string(),
                        Synthesis::ChildJoint => "first child's offset".to_string(),
                        Synthesis::RestOffset => "SMPL rest offset".to_string(),
                    };
                    writeln!(
                        f,
                        "  {smpl:<15} <- synthesised: {how}, rigid on {anchor_name}"
                    )?
                }
            }
        }
        Ok(())
    }
}

/// A point fixed in a source joint's frame: `position = pos[anchor] + rot[anchor] * local`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Placement {
    pub anchor: usize,
    pub local: DVec3,
}

type Table = [&'static [&'static str]; NUM_JOINTS];

const LAFAN1: Table = [
    &["Hips"],
    &["LeftUpLeg"],
    &["RightUpLeg"],
    &["Spine"],
    &["LeftLeg"],
    &["RightLeg"],
    &["Spine1"],
    &["LeftFoot"],
    &["RightFoot"],
    &["Spine2"],
    &["LeftToe"],
    &["RightToe"],
    &["Neck"],
    &["LeftShoulder"],
    &["RightShoulder"],
    &["Head"],
    &["LeftArm"],
    &["RightArm"],
    &["LeftForeArm"],
    &["RightForeArm"],
    &["LeftHand"],
    &["RightHand"],
];

const MIXAMO: Table = {
    let mut t = LAFAN1;
    t[10] = &["LeftToeBase"];
    t[11] = &["RightToeBase"];
    t
};

const CMU: Table = [
    &["Hips", "root", "hip"],
    &["LeftUpLeg", "lfemur"],
    &["RightUpLeg", "rfemur"],
    &["LowerBack"],
    &["LeftLeg", "ltibia"],
    &["RightLeg", "rtibia"],
    &["Spine", "upperback"],
    &["LeftFoot", "lfoot"],
    &["RightFoot", "rfoot"],
    &["Spine1", "thorax"],
    &["LeftToeBase", "ltoes"],
    &["RightToeBase", "rtoes"],
    &["Neck", "lowerneck"],
    &["LeftShoulder", "lclavicle"],
    &["RightShoulder", "rclavicle"],
    &["Head"],
    &["LeftArm", "lhumerus"],
    &["RightArm", "rhumerus"],
    &["LeftForeArm", "lradius"],
    &["RightForeArm", "rradius"],
    &["LeftHand", "lwrist"],
    &["RightHand", "rwrist"],
];

const SMPL: Table = {
    let mut t: Table = [&[]; NUM_JOINTS];
    let mut j = 0;
    while j < NUM_JOINTS {
        t[j] = std::slice::from_ref(&JOINT_NAMES[j]);
        j += 1;
    }
    t
};

/// `a:b:Name` -> `Name`.
fn strip_namespace(name: &str) -> &str {
    name.rsplit(':').next().unwrap_or(name).trim()
}

/// `mixamorig:Hips`, `mixamorig1:Hips`, `mixamorig_Hips` -> `Hips`.
fn strip_mixamo(name: &str) -> &str {
    let base = strip_namespace(name);
    match base.get(..9) {
        Some(head) if head.eq_ignore_ascii_case("mixamorig") => {
            let rest = base[9..].trim_start_matches(|c: char| c.is_ascii_digit());
            rest.strip_prefix('_').unwrap_or(rest)
        }
        _ => base,
    }
}

fn table_sources(file: &BvhFile, table: &Table, mixamo: bool) -> [Option<usize>; NUM_JOINTS] {
    let names: Vec<&str> = file
        .joints()
        .iter()
        .map(|j| {
            if mixamo {
                strip_mixamo(&j.name)
            } else {
                strip_namespace(&j.name)
            }
        })
        .collect();
    std::array::from_fn(|j| {
        table[j]
            .iter()
            .find_map(|candidate| names.iter().position(|n| n.eq_ignore_ascii_case(candidate)))
    })
}

/// Source joint of every SMPL joint under one preset (before overrides and synthesis).
pub(crate) fn preset_sources(file: &BvhFile, preset: Preset) -> [Option<usize>; NUM_JOINTS] {
    match preset {
        Preset::Smpl => table_sources(file, &SMPL, false),
        Preset::Lafan1 => table_sources(file, &LAFAN1, false),
        Preset::Mixamo => table_sources(file, &MIXAMO, true),
        Preset::Cmu => table_sources(file, &CMU, false),
        Preset::Generic => generic_sources(file),
    }
}

/// How many SMPL joints each preset maps directly on this file.
pub(crate) fn preset_scores(file: &BvhFile) -> [(Preset, usize); 5] {
    Preset::ALL.map(|p| (p, preset_sources(file, p).iter().flatten().count()))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    UpLeg,
    Leg,
    Ankle,
    Foot,
    Toe,
    Collar,
    Shoulder,
    UpperArm,
    ForeArm,
    Hand,
    /// "hip": the thigh's root when sided, the pelvis when not.
    Hip,
    /// The pelvis; lower ranks are preferred (`hips`/`pelvis` before `hip` before `root`).
    Pelvis(u8),
    Spine,
    Neck,
    Head,
}

impl Part {
    fn is_sided(self) -> bool {
        !matches!(
            self,
            Part::Pelvis(_) | Part::Spine | Part::Neck | Part::Head | Part::Hip
        )
    }
}

/// Parts of names that are never a body joint (fingers, helpers, leaf markers).
const EXCLUDED: [&str; 15] = [
    "thumb", "index", "middle", "ring", "pinky", "finger", "eye", "jaw", "twist", "roll", "end",
    "nub", "site", "top", "hipjoint",
];

/// Keyword rules, first match wins: longer and more specific words come first.
const RULES: [(&[&str], Part); 15] = [
    (&["upleg", "upperleg", "thigh", "femur"], Part::UpLeg),
    (
        &["lowerleg", "shin", "calf", "knee", "tibia", "leg"],
        Part::Leg,
    ),
    (
        &["forearm", "lowerarm", "elbow", "radius", "ulna"],
        Part::ForeArm,
    ),
    (&["upperarm", "uparm", "humerus", "shldr"], Part::UpperArm),
    (&["clavicle", "collar", "scapula"], Part::Collar),
    (&["shoulder"], Part::Shoulder),
    (&["arm"], Part::UpperArm),
    (&["hand", "wrist"], Part::Hand),
    (&["toe", "ball"], Part::Toe),
    (&["ankle"], Part::Ankle),
    (&["foot"], Part::Foot),
    (&["neck"], Part::Neck),
    (&["head"], Part::Head),
    (
        &[
            "spine", "chest", "abdomen", "torso", "back", "thorax", "waist",
        ],
        Part::Spine,
    ),
    (&["pelvis", "hips"], Part::Pelvis(0)),
];

fn part_of(core: &str) -> Option<Part> {
    if core.is_empty() || EXCLUDED.iter().any(|w| core.contains(w)) {
        return None;
    }
    if let Some(&(_, part)) = RULES
        .iter()
        .find(|(words, _)| words.iter().any(|w| core.contains(w)))
    {
        return Some(part);
    }
    if core.contains("hip") {
        Some(Part::Hip)
    } else if core.starts_with("root") {
        Some(Part::Pelvis(2))
    } else {
        None
    }
}

/// Lower-case words of a name: split at non-alphanumerics and camelCase humps
/// (`LHipJoint` -> `l hip joint`, `Bip01 L Thigh` -> `bip01 l thigh`).
fn words(name: &str) -> Vec<String> {
    let mut out = Vec::new();
    for piece in name.split(|c: char| !c.is_alphanumeric()) {
        let chars: Vec<char> = piece.chars().collect();
        let mut word = String::new();
        for (i, &c) in chars.iter().enumerate() {
            let prev = i.checked_sub(1).map(|k| chars[k]);
            let next = chars.get(i + 1).copied();
            let hump = c.is_uppercase()
                && prev.is_some_and(|p| {
                    p.is_lowercase()
                        || p.is_ascii_digit()
                        || (p.is_uppercase() && next.is_some_and(char::is_lowercase))
                });
            if hump && !word.is_empty() {
                out.push(std::mem::take(&mut word));
            }
            word.extend(c.to_lowercase());
        }
        if !word.is_empty() {
            out.push(word);
        }
    }
    out
}

/// Side and body part of a joint name, if it names one.
fn classify(name: &str) -> Option<(Option<Side>, Part)> {
    let mut side = None;
    let mut core = String::new();
    for w in words(strip_namespace(name)) {
        match w.as_str() {
            "l" | "left" if side.is_none() => side = Some(Side::Left),
            "r" | "right" if side.is_none() => side = Some(Side::Right),
            _ => core.push_str(&w),
        }
    }
    if side.is_none() {
        if let Some(rest) = core.strip_prefix("left").filter(|r| !r.is_empty()) {
            side = Some(Side::Left);
            core = rest.to_string();
        } else if let Some(rest) = core.strip_prefix("right").filter(|r| !r.is_empty()) {
            side = Some(Side::Right);
            core = rest.to_string();
        } else if !core.starts_with("lower") && !core.starts_with("upper") {
            // CMU and DAZ glue a one-letter side onto the bone: `lfemur`, `rShldr`.
            let letter = match core.as_bytes().first() {
                Some(b'l') => Some(Side::Left),
                Some(b'r') => Some(Side::Right),
                _ => None,
            };
            let whole = part_of(&core);
            let rest = part_of(core.get(1..).unwrap_or(""));
            if let (Some(s), Some(p)) = (letter, rest)
                && p.is_sided()
                && whole.is_none_or(Part::is_sided)
            {
                side = Some(s);
                core.remove(0);
            }
        }
    }
    let part = part_of(&core)?;
    match (part, side) {
        (Part::Hip, Some(_)) => Some((side, Part::UpLeg)),
        (Part::Hip, None) => Some((None, Part::Pelvis(1))),
        (p, Some(_)) if p.is_sided() => Some((side, p)),
        (p, None) if !p.is_sided() => Some((None, p)),
        _ => None,
    }
}

fn depths(file: &BvhFile) -> Vec<usize> {
    let mut d = vec![0; file.joints().len()];
    for (i, j) in file.joints().iter().enumerate() {
        if let Some(p) = j.parent {
            d[i] = d[p] + 1;
        }
    }
    d
}

fn is_ancestor(file: &BvhFile, ancestor: usize, mut joint: usize) -> bool {
    while let Some(p) = file.joints()[joint].parent {
        if p == ancestor {
            return true;
        }
        joint = p;
    }
    false
}

fn generic_sources(file: &BvhFile) -> [Option<usize>; NUM_JOINTS] {
    let depth = depths(file);
    let classes: Vec<Option<(Option<Side>, Part)>> =
        file.joints().iter().map(|j| classify(&j.name)).collect();
    // Shallowest joint of a class; file order breaks ties.
    let find = |side: Option<Side>, want: &dyn Fn(Part) -> bool| -> Option<usize> {
        (0..classes.len())
            .filter(|&i| classes[i].is_some_and(|(s, p)| s == side && want(p)))
            .min_by_key(|&i| depth[i])
    };
    let mut out = [None; NUM_JOINTS];
    for (side, [hip, knee, ankle, foot, collar, shoulder, elbow, wrist]) in [
        (Side::Left, [1, 4, 7, 10, 13, 16, 18, 20]),
        (Side::Right, [2, 5, 8, 11, 14, 17, 19, 21]),
    ] {
        let s = Some(side);
        let has = |p: Part| find(s, &|q| q == p).is_some();
        out[hip] = find(s, &|p| p == Part::UpLeg);
        out[knee] = find(s, &|p| p == Part::Leg);
        // "Foot" is the ankle unless an "ankle" joint exists, then it is the toe.
        let (has_ankle, has_collar) = (has(Part::Ankle), has(Part::Collar));
        out[ankle] = find(s, &|p| p == Part::Ankle || (!has_ankle && p == Part::Foot));
        out[foot] = find(s, &|p| p == Part::Toe || (has_ankle && p == Part::Foot));
        // "Shoulder" is the clavicle (Mixamo) unless a collar joint exists (SMPL), then it is
        // the upper arm.
        out[collar] = find(s, &|p| {
            p == Part::Collar || (!has_collar && p == Part::Shoulder)
        });
        let has_upper = has(Part::UpperArm);
        out[shoulder] = find(s, &|p| {
            p == Part::UpperArm || (has_collar && !has_upper && p == Part::Shoulder)
        });
        out[elbow] = find(s, &|p| p == Part::ForeArm);
        out[wrist] = find(s, &|p| p == Part::Hand);
    }
    out[0] = (0..classes.len())
        .filter_map(|i| match classes[i] {
            Some((None, Part::Pelvis(rank))) => Some((rank, depth[i], i)),
            _ => None,
        })
        .min()
        .map(|(_, _, i)| i);
    out[12] = find(None, &|p| p == Part::Neck);
    out[15] = find(None, &|p| p == Part::Head);
    let top = out[12].or(out[15]).or(out[13]).or(out[16]);
    let mut spines: Vec<usize> = (0..classes.len())
        .filter(|&i| classes[i] == Some((None, Part::Spine)))
        .filter(|&i| top.is_none_or(|t| is_ancestor(file, i, t)))
        .filter(|&i| out[0].is_none_or(|p| !is_ancestor(file, i, p) && i != p))
        .collect();
    spines.sort_by_key(|&i| (depth[i], i));
    match spines.len() {
        0 => {}
        1 => out[9] = Some(spines[0]),
        2 => {
            out[3] = Some(spines[0]);
            out[9] = Some(spines[1]);
        }
        n => {
            out[3] = Some(spines[0]);
            out[6] = Some(spines[(n - 1) / 2]);
            out[9] = Some(spines[n - 1]);
        }
    }
    out
}

/// The source joint that carries a point between `from` and `to`: `to`'s parent when it lies
/// on the way from `from` (so the point is rigid with `to` and with `from`'s origin, as with
/// CMU's `LowerBack` sitting on `Hips`), else `from` itself.
fn carrier(file: &BvhFile, from: usize, to: usize) -> usize {
    match file.joints()[to].parent {
        Some(p) if p == from || is_ancestor(file, from, p) => p,
        _ => from,
    }
}

/// Largest side of the bounding box of the rest pose, End Sites included (file units).
pub(crate) fn rest_extent(file: &BvhFile) -> f64 {
    let rest = file.rest_pose();
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for (i, joint) in file.joints().iter().enumerate() {
        let p = rest.positions[i];
        for q in std::iter::once(p).chain(joint.end_sites.iter().map(|e| p + *e)) {
            lo = lo.min(q);
            hi = hi.max(q);
        }
    }
    (hi - lo).max_element().max(0.0)
}

/// The mapping of `file` onto SMPL-22 and where each SMPL joint sits. `up` is the file's up
/// direction in its own axes (used only to face a default foot forward).
pub(crate) fn resolve(
    file: &BvhFile,
    preset: Option<Preset>,
    overrides: &BTreeMap<Joint, String>,
    up: DVec3,
) -> Result<(JointMapping, [Placement; NUM_JOINTS]), ReadErrorKind> {
    let (preset, mut sources) = match preset {
        Some(p) => (p, preset_sources(file, p)),
        None => {
            let mut best = (Preset::Generic, [None; NUM_JOINTS], 0);
            for p in Preset::ALL.into_iter().rev() {
                let s = preset_sources(file, p);
                let n = s.iter().flatten().count();
                // `>=` over the reversed list: ties go to the more specific preset.
                if n >= best.2 {
                    best = (p, s, n);
                }
            }
            (best.0, best.1)
        }
    };

    let mut overridden = [false; NUM_JOINTS];
    for (joint, name) in overrides {
        let index = file
            .joint_index(name)
            .or_else(|| {
                let mut it = file
                    .joints()
                    .iter()
                    .enumerate()
                    .filter(|(_, j)| j.name.eq_ignore_ascii_case(name));
                match (it.next(), it.next()) {
                    (Some((i, _)), None) => Some(i),
                    _ => None,
                }
            })
            .ok_or_else(|| ReadErrorKind::UnknownJoint { name: name.clone() })?;
        sources[joint.index()] = Some(index);
        overridden[joint.index()] = true;
    }

    let rest = file.rest_pose().positions;
    let tolerance = 1e-4 * rest_extent(file);
    for joint in SYNTHESISABLE_JOINTS {
        let j = joint.index();
        let parent = PARENTS[j].and_then(|p| sources[p]);
        if let (Some(s), Some(p), false) = (sources[j], parent, overridden[j])
            && (rest[s] - rest[p]).length() <= tolerance
        {
            sources[j] = None;
        }
    }

    for joint in REQUIRED_JOINTS {
        if sources[joint.index()].is_none() {
            return Err(ReadErrorKind::MissingJoint {
                joint: joint.name(),
            });
        }
    }

    let mut place: [Option<Placement>; NUM_JOINTS] = [None; NUM_JOINTS];
    let mut method: [Option<Synthesis>; NUM_JOINTS] = [None; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        if let Some(s) = sources[j] {
            place[j] = Some(Placement {
                anchor: s,
                local: DVec3::ZERO,
            });
        }
    }
    let rest_of = |p: Placement| rest[p.anchor] + p.local;
    let missing = |j: usize| ReadErrorKind::MissingJoint {
        joint: JOINT_NAMES[j],
    };

    // Spine chain: pelvis and head are required, so every gap has mapped ends.
    let chain = skeleton::KINEMATIC_CHAINS[2];
    for k in 1..chain.len() - 1 {
        if place[chain[k]].is_some() {
            continue;
        }
        let below = (0..k).rev().find(|&i| sources[chain[i]].is_some());
        let above = (k + 1..chain.len()).find(|&i| sources[chain[i]].is_some());
        let (Some(a), Some(d)) = (below, above) else {
            return Err(missing(chain[k]));
        };
        let (from, to) = (
            place[chain[a]].ok_or_else(|| missing(chain[a]))?,
            place[chain[d]].ok_or_else(|| missing(chain[d]))?,
        );
        let fraction = (k - a) as f64 / (d - a) as f64;
        let point = rest_of(from) + fraction * (rest_of(to) - rest_of(from));
        let anchor = carrier(file, from.anchor, to.anchor);
        place[chain[k]] = Some(Placement {
            anchor,
            local: point - rest[anchor],
        });
        method[chain[k]] = Some(Synthesis::Between {
            from: JOINTS[chain[a]],
            to: JOINTS[chain[d]],
            fraction,
        });
    }

    for (collar, shoulder) in [(13, 16), (14, 17)] {
        if place[collar].is_some() {
            continue;
        }
        let from = place[9].ok_or_else(|| missing(9))?;
        let to = place[shoulder].ok_or_else(|| missing(shoulder))?;
        let point = rest_of(from) + 0.5 * (rest_of(to) - rest_of(from));
        let anchor = carrier(file, from.anchor, to.anchor);
        place[collar] = Some(Placement {
            anchor,
            local: point - rest[anchor],
        });
        method[collar] = Some(Synthesis::Between {
            from: Joint::Spine3,
            to: JOINTS[shoulder],
            fraction: 0.5,
        });
    }

    for (foot, ankle, knee) in [(10, 7, 4), (11, 8, 5)] {
        if place[foot].is_some() {
            continue;
        }
        let a = sources[ankle].ok_or_else(|| missing(ankle))?;
        let (local, how) = if let Some(site) = file.joints()[a].end_sites.first() {
            (*site, Synthesis::EndSite)
        } else if let Some(child) = file.children(a).next() {
            (file.joints()[child].offset, Synthesis::ChildJoint)
        } else {
            let shin = sources[knee].map_or(0.0, |k| (rest[a] - rest[k]).length());
            let scale = shin / f64::from(skeleton::REST_BONE_LENGTHS_M[ankle]);
            let across = match (sources[1], sources[2]) {
                (Some(l), Some(r)) => rest[l] - rest[r],
                _ => DVec3::ZERO,
            };
            let facing = match (across - up * across.dot(up)).try_normalize() {
                Some(left) => DMat3::from_cols(left, up, left.cross(up)),
                None => DMat3::IDENTITY,
            };
            let smpl = skeleton::rest_offsets()[foot].as_dvec3();
            (facing * smpl * scale, Synthesis::RestOffset)
        };
        place[foot] = Some(Placement { anchor: a, local });
        method[foot] = Some(how);
    }

    let mut placements = [Placement {
        anchor: 0,
        local: DVec3::ZERO,
    }; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        placements[j] = place[j].ok_or_else(|| missing(j))?;
    }
    let name = |i: usize| file.joints()[i].name.clone();
    let joints = std::array::from_fn(|j| match (sources[j], method[j]) {
        (Some(s), _) if overridden[j] => JointSource::Override {
            source: s,
            name: name(s),
        },
        (Some(s), _) => JointSource::Preset {
            source: s,
            name: name(s),
        },
        (None, m) => JointSource::Synthesised {
            anchor: placements[j].anchor,
            anchor_name: name(placements[j].anchor),
            method: m.unwrap_or(Synthesis::RestOffset),
        },
    });
    Ok((JointMapping { preset, joints }, placements))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn words_split_humps_and_separators() {
        assert_eq!(words("LHipJoint"), ["l", "hip", "joint"]);
        assert_eq!(words("LeftUpLeg"), ["left", "up", "leg"]);
        assert_eq!(words("Bip01 L Thigh"), ["bip01", "l", "thigh"]);
        assert_eq!(words("thigh_l"), ["thigh", "l"]);
        assert_eq!(words("lfemur"), ["lfemur"]);
        assert_eq!(words("Spine1"), ["spine1"]);
    }

    #[test]
    fn classify_names_from_many_conventions() {
        let l = Some(Side::Left);
        let r = Some(Side::Right);
        type Case = (&'static str, Option<(Option<Side>, Part)>);
        let cases: &[Case] = &[
            ("mixamorig:LeftUpLeg", Some((l, Part::UpLeg))),
            ("lfemur", Some((l, Part::UpLeg))),
            ("rtibia", Some((r, Part::Leg))),
            ("thigh_r", Some((r, Part::UpLeg))),
            ("calf.L", Some((l, Part::Leg))),
            ("L_Hip", Some((l, Part::UpLeg))),
            ("left_hip", Some((l, Part::UpLeg))),
            ("Hips", Some((None, Part::Pelvis(0)))),
            ("hip", Some((None, Part::Pelvis(1)))),
            ("root", Some((None, Part::Pelvis(2)))),
            ("lowerback", Some((None, Part::Spine))),
            ("Bip01 L Forearm", Some((l, Part::ForeArm))),
            ("rShldr", Some((r, Part::UpperArm))),
            ("lCollar", Some((l, Part::Collar))),
            ("LeftShoulder", Some((l, Part::Shoulder))),
            ("lwrist", Some((l, Part::Hand))),
            ("LeftToeBase", Some((l, Part::Toe))),
            ("LeftToe_End", None),
            ("LHipJoint", None),
            ("LeftHandIndex1", None),
            ("HeadTop_End", None),
            ("LeftForeArmRoll", None),
            ("Reference", None),
            ("radius", None),
            ("Neck1", Some((None, Part::Neck))),
        ];
        for (name, want) in cases {
            assert_eq!(classify(name), *want, "{name}");
        }
    }

    #[test]
    fn mixamo_prefixes() {
        assert_eq!(strip_mixamo("mixamorig:Hips"), "Hips");
        assert_eq!(strip_mixamo("mixamorig1:Hips"), "Hips");
        assert_eq!(strip_mixamo("mixamorig_Hips"), "Hips");
        assert_eq!(strip_mixamo("Hips"), "Hips");
        assert_eq!("mixamo".parse::<Preset>().unwrap(), Preset::Mixamo);
        assert!("fbx".parse::<Preset>().is_err());
    }
}
