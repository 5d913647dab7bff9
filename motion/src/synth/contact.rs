//! Capsule bodies for the two-person interpenetration check.
//!
//! Each person is 18 capsules around its bones (radii for an average adult, scaled by the
//! person's bone scale). Every capsule of one person is tested against every capsule of the
//! other, every frame; the penetration depth of a pair is `r1 + r2 - distance` between their
//! segments.
//!
//! Allowed contacts (pairs excluded from the no-interpenetration limit, reported separately):
//! - handshake, high-five, hand-over, clap: a [`Part::Hand`] or [`Part::Forearm`] of one
//!   person against a `Hand` or `Forearm` of the other;
//! - push: the pusher's `Hand` or `Forearm` against the pushed person's `Chest`, `Belly`,
//!   `Shoulder` or `UpperArm`;
//! - hug: any arm part (`UpperArm`, `Forearm`, `Hand`) of either person against the other's
//!   `Chest`, `Belly`, `Shoulder` or arm parts, and `Chest` against `Chest`.
//!
//! Every other pair (heads, pelvis, legs, and all pairs of the other classes) must stay within
//! [`MAX_PENETRATION_M`].

use glam::Vec3;

use crate::skeleton::NUM_JOINTS;

/// The most two persons may interpenetrate outside allowed contacts (m).
pub const MAX_PENETRATION_M: f32 = 0.02;

/// Body part of a capsule, for the allowed-contact rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    Hips,
    Belly,
    Chest,
    Shoulder,
    Head,
    UpperArm,
    Forearm,
    Hand,
    Thigh,
    Shin,
    Foot,
}

impl Part {
    fn is_arm(self) -> bool {
        matches!(self, Part::UpperArm | Part::Forearm | Part::Hand)
    }
    fn is_hand_or_forearm(self) -> bool {
        matches!(self, Part::Forearm | Part::Hand)
    }
    fn is_upper_body(self) -> bool {
        matches!(
            self,
            Part::Chest | Part::Belly | Part::Shoulder | Part::UpperArm
        )
    }
}

/// A capsule around the segment `lerp(p[a], p[b], t0) .. lerp(p[a], p[b], t1)`.
#[derive(Debug, Clone, Copy)]
struct CapsuleDef {
    a: usize,
    b: usize,
    t0: f32,
    t1: f32,
    radius_m: f32,
    part: Part,
}

const fn cap(a: usize, b: usize, t0: f32, t1: f32, radius_m: f32, part: Part) -> CapsuleDef {
    CapsuleDef {
        a,
        b,
        t0,
        t1,
        radius_m,
        part,
    }
}

/// Capsules of one person. The head extends past the head joint (the skull is above it), the
/// hand past the wrist (the palm and fingers, about 0.08 m).
const CAPSULES: [CapsuleDef; 18] = [
    cap(1, 2, 0.0, 1.0, 0.09, Part::Hips),
    cap(0, 3, 0.0, 1.0, 0.11, Part::Belly),
    cap(3, 6, 0.0, 1.0, 0.115, Part::Belly),
    cap(6, 9, 0.0, 1.0, 0.12, Part::Chest),
    cap(9, 12, 0.0, 1.0, 0.10, Part::Chest),
    cap(13, 16, 0.0, 1.0, 0.06, Part::Shoulder),
    cap(14, 17, 0.0, 1.0, 0.06, Part::Shoulder),
    cap(12, 15, 1.0, 2.0, 0.09, Part::Head),
    cap(16, 18, 0.0, 1.0, 0.05, Part::UpperArm),
    cap(17, 19, 0.0, 1.0, 0.05, Part::UpperArm),
    cap(18, 20, 0.0, 1.0, 0.04, Part::Forearm),
    cap(19, 21, 0.0, 1.0, 0.04, Part::Forearm),
    cap(18, 20, 1.0, 1.3, 0.04, Part::Hand),
    cap(19, 21, 1.0, 1.3, 0.04, Part::Hand),
    cap(1, 4, 0.0, 1.0, 0.07, Part::Thigh),
    cap(2, 5, 0.0, 1.0, 0.07, Part::Thigh),
    cap(4, 7, 0.0, 1.0, 0.05, Part::Shin),
    cap(5, 8, 0.0, 1.0, 0.05, Part::Shin),
];

/// Which contacts a class allows (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactRule {
    None,
    Hands,
    Push,
    Hug,
}

impl ContactRule {
    /// Whether `pa` of one person may touch `pb` of the other; `a_is_actor` says whether the
    /// first capsule belongs to the actor (for the directed push rule).
    fn allows(self, pa: Part, pb: Part, a_is_actor: bool) -> bool {
        match self {
            ContactRule::None => false,
            ContactRule::Hands => pa.is_hand_or_forearm() && pb.is_hand_or_forearm(),
            ContactRule::Push => {
                let (pusher, pushed) = if a_is_actor { (pa, pb) } else { (pb, pa) };
                pusher.is_hand_or_forearm() && pushed.is_upper_body()
            }
            ContactRule::Hug => {
                (pa.is_arm() && (pb.is_upper_body() || pb.is_arm()))
                    || (pb.is_arm() && (pa.is_upper_body() || pa.is_arm()))
                    || (pa == Part::Chest && pb == Part::Chest)
            }
        }
    }
}

/// Worst penetration of a frame pair, split into forbidden and allowed contacts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Penetration {
    pub forbidden_m: f32,
    pub allowed_m: f32,
}

struct Seg {
    p: Vec3,
    q: Vec3,
    r: f32,
    part: Part,
}

fn segments(pos: &[Vec3; NUM_JOINTS], scale: f32) -> [Seg; 18] {
    CAPSULES.map(|c| {
        let d = pos[c.b] - pos[c.a];
        Seg {
            p: pos[c.a] + d * c.t0,
            q: pos[c.a] + d * c.t1,
            r: c.radius_m * scale,
            part: c.part,
        }
    })
}

/// Penetration between person `a` (the actor when `a_is_actor`) and person `b` in one frame,
/// each body scaled by its bone scale (1 for an average adult).
pub fn penetration(
    a: &[Vec3; NUM_JOINTS],
    scale_a: f32,
    b: &[Vec3; NUM_JOINTS],
    scale_b: f32,
    rule: ContactRule,
    a_is_actor: bool,
) -> Penetration {
    let sa = segments(a, scale_a);
    let sb = segments(b, scale_b);
    let mut out = Penetration::default();
    // Cheap reject: persons whose joint boxes are far apart cannot touch.
    let (amin, amax) = bounds(a);
    let (bmin, bmax) = bounds(b);
    let margin = 0.5;
    if (amin - bmax).max_element() > margin || (bmin - amax).max_element() > margin {
        return out;
    }
    for x in &sa {
        for y in &sb {
            let depth = x.r + y.r - segment_distance(x.p, x.q, y.p, y.q);
            if depth <= 0.0 {
                continue;
            }
            if rule.allows(x.part, y.part, a_is_actor) {
                out.allowed_m = out.allowed_m.max(depth);
            } else {
                out.forbidden_m = out.forbidden_m.max(depth);
            }
        }
    }
    out
}

fn bounds(p: &[Vec3; NUM_JOINTS]) -> (Vec3, Vec3) {
    p.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), v| (lo.min(*v), hi.max(*v)),
    )
}

/// Shortest distance between segments `p1..q1` and `p2..q2`.
pub fn segment_distance(p1: Vec3, q1: Vec3, p2: Vec3, q2: Vec3) -> f32 {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    let eps = 1e-12;
    let (s, t);
    if a <= eps && e <= eps {
        return r.length();
    }
    if a <= eps {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= eps {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let mut s0 = if denom > eps {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s0;
            t = t0;
        }
    }
    ((p1 + d1 * s) - (p2 + d2 * t)).length()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distance_cases() {
        let d = segment_distance(
            Vec3::ZERO,
            Vec3::X,
            Vec3::new(0.5, 1.0, 0.0),
            Vec3::new(0.5, 2.0, 0.0),
        );
        assert!((d - 1.0).abs() < 1e-6);
        // Crossing segments.
        let d = segment_distance(
            Vec3::new(-1.0, 0.0, 0.0),
            Vec3::X,
            Vec3::new(0.0, -1.0, 0.3),
            Vec3::new(0.0, 1.0, 0.3),
        );
        assert!((d - 0.3).abs() < 1e-6);
        // Parallel, offset past the end.
        let d = segment_distance(
            Vec3::ZERO,
            Vec3::X,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(3.0, 0.0, 0.0),
        );
        assert!((d - 1.0).abs() < 1e-6);
    }

    #[test]
    fn contact_rules_are_as_documented() {
        assert!(ContactRule::Hands.allows(Part::Hand, Part::Forearm, true));
        assert!(!ContactRule::Hands.allows(Part::Hand, Part::Chest, true));
        assert!(ContactRule::Push.allows(Part::Hand, Part::Chest, true));
        assert!(!ContactRule::Push.allows(Part::Hand, Part::Chest, false));
        assert!(ContactRule::Hug.allows(Part::Chest, Part::Chest, false));
        assert!(!ContactRule::Hug.allows(Part::Head, Part::Head, true));
        assert!(!ContactRule::None.allows(Part::Hand, Part::Hand, true));
    }
}
