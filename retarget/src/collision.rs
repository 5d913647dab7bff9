//! Self-collision geometry for the IK: the robot's collision geoms from its MJCF as capsules,
//! spheres and boxes, the geom pairs MuJoCo would collide, and signed distances with witness
//! points.
//!
//! Pairs follow MuJoCo's rules (`mj_collision`), so the IK keeps apart exactly what the simulator
//! would report: bodies welded together (no joint between them) never collide; a body and its
//! parent (after welding) do not either, unless one of them is welded to the world; `<contact>
//! <exclude>` body pairs are skipped; `contype` / `conaffinity` must match one way or the other;
//! `<pair>`s are added whatever the filters say. Pairs that no joint of the IK can move relative
//! to each other are left out: nothing the IK does changes their distance.
//!
//! Shapes: spheres, capsules and boxes are exact. A cylinder is the capsule of the same radius
//! and half-length (it contains the cylinder: up to one radius more at each end); an ellipsoid is
//! the sphere of its largest radius (also containing it). Planes, height fields, meshes and SDFs
//! are not modelled ([`SelfCollision::skipped_geoms`] names them). Box against capsule or sphere
//! is exact (the signed distance of a box is convex along a segment, so a golden-section search
//! finds its minimum); of a box-box pair, the smaller box is replaced by a row of capsules along
//! its longest axis, radius its smallest half-size: its edges are rounded off, so the distance
//! can read up to (sqrt(2) - 1) of that half-size too far at an edge and (sqrt(3) - 1) at a
//! corner (g1 hands: 1.5 cm; retarget/tests/mujoco_self_collision.rs measures it against
//! MuJoCo). Never too near: the capsules lie inside the box.

use glam::DVec3;

use crate::model::{ForwardKinematics, GeomType, Pose, RobotModel};

/// Golden-section iterations of the segment-box search: 0.618^16 (5e-4) of the segment
/// length, a tenth of a millimetre on a robot link (the distance's error is at most that, and
/// second order where the minimum is smooth).
const SEGMENT_BOX_ITERATIONS: usize = 16;
/// Most capsules that replace one box in a box-box pair.
const MAX_BOX_CAPSULES: usize = 8;
/// Below this (m) a witness direction is not trusted.
const TINY: f64 = 1e-12;

/// A convex primitive, in its body's frame or (after [`Shape::to_world`]) the world.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    /// Segment `a`-`b` swept by a sphere of `radius` (a sphere when `a == b`).
    Capsule { a: DVec3, b: DVec3, radius: f64 },
    /// A box: its centre and axes, half sizes along them.
    Box { pose: Pose, half: DVec3 },
}

impl Shape {
    fn to_world(self, body: &Pose) -> Shape {
        match self {
            Shape::Capsule { a, b, radius } => Shape::Capsule {
                a: body.transform_point(a),
                b: body.transform_point(b),
                radius,
            },
            Shape::Box { pose, half } => Shape::Box {
                pose: body.mul(&pose),
                half,
            },
        }
    }
}

/// One collision geom of the model.
#[derive(Debug, Clone, PartialEq)]
struct CollisionGeom {
    /// Index into [`RobotModel::geoms`].
    geom: usize,
    body: usize,
    shape: Shape,
    /// For a box: the capsules that stand for it against another box; else the shape itself.
    capsules: Vec<Shape>,
    /// Bounding sphere in the body frame.
    bound_center: DVec3,
    bound_radius: f64,
    volume: f64,
}

/// A pair of geoms that the IK keeps apart.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pair {
    /// Indices into `SelfCollision::geoms`.
    a: usize,
    b: usize,
    /// Use `a`'s capsules instead of its box (box-box pairs: the smaller box).
    a_as_capsules: bool,
}

/// The signed distance of one geom pair and where it is attained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairDistance {
    /// The two geoms (indices into [`RobotModel::geoms`]).
    pub geoms: (usize, usize),
    /// Their bodies.
    pub bodies: (usize, usize),
    /// Signed distance (m): negative when they overlap (the penetration depth).
    pub distance: f64,
    /// Witness point on the first geom's surface (world).
    pub point_a: DVec3,
    /// Witness point on the second geom's surface (world).
    pub point_b: DVec3,
    /// Unit direction from the second geom towards the first: moving `point_a` along it (or
    /// `point_b` against it) increases the distance at unit rate.
    pub normal: DVec3,
}

/// The self-collision model of a robot: collision geoms and the pairs to keep apart.
#[derive(Debug, Clone, PartialEq)]
pub struct SelfCollision {
    geoms: Vec<CollisionGeom>,
    pairs: Vec<Pair>,
    skipped: Vec<String>,
}

/// Closest points of segments `p1`-`q1` and `p2`-`q2`: the parameters `(s, t)` in `[0, 1]` of the
/// points `p1 + s (q1 - p1)` and `p2 + t (q2 - p2)`. Degenerate segments (points) are handled;
/// for parallel segments one of the closest pairs is returned.
pub fn closest_points_segments(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> (f64, f64) {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    if a <= TINY && e <= TINY {
        return (0.0, 0.0);
    }
    if a <= TINY {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(r);
    if e <= TINY {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(d2);
    let denom = a * e - b * b;
    // Parallel segments: any s works; 0, then the clamping below picks a closest pair.
    let mut s = if denom > TINY * a * e {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

/// Signed distance from `p` (in the box's frame) to a box of half sizes `half` centred at the
/// origin, with the closest surface point and the outward unit normal there.
fn point_box_local(p: DVec3, half: DVec3) -> (f64, DVec3, DVec3) {
    let q = p.abs() - half;
    if q.max_element() > 0.0 {
        let surface = p.clamp(-half, half);
        let d = p - surface;
        let len = d.length();
        let normal = if len > TINY { d / len } else { DVec3::Z };
        (len, surface, normal)
    } else {
        // Inside: the nearest face is the one with the largest (least negative) q.
        let k = if q.x >= q.y && q.x >= q.z {
            0
        } else if q.y >= q.z {
            1
        } else {
            2
        };
        let sign = if p[k] >= 0.0 { 1.0 } else { -1.0 };
        let mut surface = p;
        surface[k] = sign * half[k];
        let mut normal = DVec3::ZERO;
        normal[k] = sign;
        (q[k], surface, normal)
    }
}

/// Signed distance between a segment `a`-`b` (world) and a box; returns the distance, the
/// closest point on the segment, the box's surface point and its outward normal (world).
fn segment_box(a: DVec3, b: DVec3, pose: &Pose, half: DVec3) -> (f64, DVec3, DVec3, DVec3) {
    let inv = pose.rot.inverse();
    let la = inv * (a - pose.pos);
    let lb = inv * (b - pose.pos);
    let f = |t: f64| point_box_local(la + (lb - la) * t, half).0;
    let t = if (lb - la).length_squared() <= TINY {
        0.0
    } else {
        // The signed distance of a convex set is convex, so along the segment it is unimodal.
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        let mut x1 = hi - g * (hi - lo);
        let mut x2 = lo + g * (hi - lo);
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..SEGMENT_BOX_ITERATIONS {
            if f1 <= f2 {
                hi = x2;
                x2 = x1;
                f2 = f1;
                x1 = hi - g * (hi - lo);
                f1 = f(x1);
            } else {
                lo = x1;
                x1 = x2;
                f1 = f2;
                x2 = lo + g * (hi - lo);
                f2 = f(x2);
            }
        }
        // The ends are candidates too: the search only narrows towards them.
        let mid = 0.5 * (lo + hi);
        [0.0, mid, 1.0]
            .into_iter()
            .min_by(|x, y| f(*x).total_cmp(&f(*y)))
            .unwrap_or(mid)
    };
    let lp = la + (lb - la) * t;
    let (d, surface, normal) = point_box_local(lp, half);
    (
        d,
        pose.transform_point(lp),
        pose.transform_point(surface),
        pose.rot * normal,
    )
}

/// Signed distance between two world shapes (not both boxes): distance, witness points on the
/// surfaces of `x` and `y`, unit normal from `y` towards `x`. `fallback` is the normal used when
/// the cores touch (no direction is defined there).
fn shape_distance(x: &Shape, y: &Shape, fallback: DVec3) -> Option<(f64, DVec3, DVec3, DVec3)> {
    match (x, y) {
        (
            Shape::Capsule {
                a: a1,
                b: b1,
                radius: r1,
            },
            Shape::Capsule {
                a: a2,
                b: b2,
                radius: r2,
            },
        ) => {
            let (s, t) = closest_points_segments(*a1, *b1, *a2, *b2);
            let c1 = *a1 + (*b1 - *a1) * s;
            let c2 = *a2 + (*b2 - *a2) * t;
            let d = c1 - c2;
            let len = d.length();
            let n = if len > TINY { d / len } else { fallback };
            Some((len - r1 - r2, c1 - n * *r1, c2 + n * *r2, n))
        }
        (Shape::Capsule { a, b, radius }, Shape::Box { pose, half }) => {
            let (d, on_segment, surface, n) = segment_box(*a, *b, pose, *half);
            Some((d - radius, on_segment - n * *radius, surface, n))
        }
        (Shape::Box { .. }, Shape::Capsule { .. }) => {
            shape_distance(y, x, -fallback).map(|(d, pa, pb, n)| (d, pb, pa, -n))
        }
        (Shape::Box { .. }, Shape::Box { .. }) => None,
    }
}

/// Capsules standing for a box (body frame): along its longest axis, radius its smallest half
/// size, spaced at most one radius apart across its middle axis.
fn box_capsules(pose: &Pose, half: DVec3) -> Vec<Shape> {
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&i, &j| half[j].total_cmp(&half[i]));
    let [long, mid, small] = axes;
    let r = half[small];
    let span = (half[mid] - r).max(0.0);
    let count = if r > TINY {
        ((2.0 * span / r).ceil() as usize + 1).clamp(1, MAX_BOX_CAPSULES)
    } else {
        1
    };
    let mut along = DVec3::ZERO;
    along[long] = half[long] - r;
    (0..count)
        .map(|i| {
            let mut offset = DVec3::ZERO;
            offset[mid] = if count == 1 {
                0.0
            } else {
                -span + 2.0 * span * i as f64 / (count - 1) as f64
            };
            Shape::Capsule {
                a: pose.transform_point(offset - along),
                b: pose.transform_point(offset + along),
                radius: r,
            }
        })
        .collect()
}

/// The collision geoms of `model` (contype or conaffinity set, not on the world body) in their
/// bodies' frames, and the names of those whose type is not modelled.
fn collision_geoms(model: &RobotModel) -> (Vec<CollisionGeom>, Vec<String>) {
    let mut geoms = Vec::new();
    let mut skipped = Vec::new();
    for (i, g) in model.geoms().iter().enumerate() {
        if g.body == 0 || (g.contype == 0 && g.conaffinity == 0) {
            continue;
        }
        let size = |k: usize| g.size.get(k).copied().unwrap_or(0.0);
        let shape = match g.kind {
            GeomType::Sphere => Some((g.local.pos, g.local.pos, size(0))),
            GeomType::Ellipsoid => {
                Some((g.local.pos, g.local.pos, size(0).max(size(1)).max(size(2))))
            }
            GeomType::Capsule | GeomType::Cylinder => {
                let half = g.local.rot * DVec3::new(0.0, 0.0, size(1));
                Some((g.local.pos - half, g.local.pos + half, size(0)))
            }
            _ => None,
        };
        let (shape, capsules, bound_center, bound_radius, volume) = match (shape, g.kind) {
            (Some((a, b, radius)), _) => {
                let s = Shape::Capsule { a, b, radius };
                let len = a.distance(b);
                let volume = std::f64::consts::PI * radius * radius * (len + 4.0 / 3.0 * radius);
                (s, vec![s], (a + b) * 0.5, 0.5 * len + radius, volume)
            }
            (None, GeomType::Box) => {
                let half = DVec3::new(size(0), size(1), size(2));
                let s = Shape::Box {
                    pose: g.local,
                    half,
                };
                let volume = 8.0 * half.x * half.y * half.z;
                (
                    s,
                    box_capsules(&g.local, half),
                    g.local.pos,
                    half.length(),
                    volume,
                )
            }
            (None, _) => {
                skipped.push(if g.name.is_empty() {
                    format!("geom {i}")
                } else {
                    g.name.clone()
                });
                continue;
            }
        };
        geoms.push(CollisionGeom {
            geom: i,
            body: g.body,
            shape,
            capsules,
            bound_center,
            bound_radius,
            volume,
        });
    }
    (geoms, skipped)
}

impl SelfCollision {
    /// The collision geoms of `model` and the pairs MuJoCo would collide. `fixed_base`: the base
    /// (the free joint's body) is welded to the world, as in a robot's fixed-base scene.
    /// `moving`: per dof, whether the IK moves it; pairs whose relative pose no moving dof
    /// changes are left out.
    pub fn new(model: &RobotModel, fixed_base: bool, moving: &[bool]) -> SelfCollision {
        let bodies = model.bodies();
        let joints = model.joints();
        // MuJoCo's weld bodies: a body without joints moves with its parent.
        let mut weld = vec![0usize; bodies.len()];
        // Per body: the deepest body at or above it with a moving joint (0: none).
        let mut mover = vec![0usize; bodies.len()];
        for (b, body) in bodies.iter().enumerate().skip(1) {
            let has_joint = body
                .joints
                .iter()
                .any(|&j| !(fixed_base && joints[j].kind == crate::model::JointKind::Free));
            weld[b] = if has_joint { b } else { weld[body.parent] };
            let moves = body.joints.iter().any(|&j| {
                let joint = &joints[j];
                (joint.dof_adr..joint.dof_adr + joint.kind.nv())
                    .any(|d| moving.get(d).copied().unwrap_or(false))
            });
            mover[b] = if moves { b } else { mover[body.parent] };
        }
        let (geoms, skipped) = collision_geoms(model);
        let all = model.geoms();
        let excluded = |b1: usize, b2: usize| {
            model
                .contact_excludes()
                .iter()
                .any(|&(x, y)| (x, y) == (b1, b2) || (y, x) == (b1, b2))
        };
        let mut pairs = Vec::new();
        let push = |pairs: &mut Vec<Pair>, a: usize, b: usize| {
            let (ga, gb) = (&geoms[a], &geoms[b]);
            if mover[ga.body] == mover[gb.body] {
                return;
            }
            let both_boxes =
                matches!(ga.shape, Shape::Box { .. }) && matches!(gb.shape, Shape::Box { .. });
            // The smaller box becomes capsules: its rounded edges matter least.
            let (a, b) = if both_boxes && ga.volume > gb.volume {
                (b, a)
            } else {
                (a, b)
            };
            if !pairs
                .iter()
                .any(|p: &Pair| (p.a, p.b) == (a, b) || (p.a, p.b) == (b, a))
            {
                pairs.push(Pair {
                    a,
                    b,
                    a_as_capsules: both_boxes,
                });
            }
        };
        for a in 0..geoms.len() {
            for b in a + 1..geoms.len() {
                let (ga, gb) = (&all[geoms[a].geom], &all[geoms[b].geom]);
                let (w1, w2) = (weld[ga.body], weld[gb.body]);
                if w1 == w2 {
                    continue;
                }
                if model.filter_parent()
                    && w1 != 0
                    && w2 != 0
                    && (w1 == weld[bodies[w2].parent] || w2 == weld[bodies[w1].parent])
                {
                    continue;
                }
                if excluded(ga.body, gb.body) {
                    continue;
                }
                if ga.contype & gb.conaffinity == 0 && gb.contype & ga.conaffinity == 0 {
                    continue;
                }
                push(&mut pairs, a, b);
            }
        }
        for &(x, y) in model.explicit_pairs() {
            let find = |g: usize| geoms.iter().position(|c| c.geom == g);
            if let (Some(a), Some(b)) = (find(x), find(y))
                && a != b
            {
                push(&mut pairs, a, b);
            }
        }
        SelfCollision {
            geoms,
            pairs,
            skipped,
        }
    }

    /// The geom pairs kept apart (indices into [`RobotModel::geoms`]).
    pub fn pairs(&self) -> Vec<(usize, usize)> {
        self.pairs
            .iter()
            .map(|p| (self.geoms[p.a].geom, self.geoms[p.b].geom))
            .collect()
    }

    /// Collision geoms (contype or conaffinity set) whose type is not modelled.
    pub fn skipped_geoms(&self) -> &[String] {
        &self.skipped
    }

    /// Signed distances of every pair (a box-box pair gives one per capsule of the smaller box;
    /// the pair's distance is their minimum).
    pub fn distances(&self, fk: &ForwardKinematics) -> Vec<PairDistance> {
        let mut out = Vec::with_capacity(self.pairs.len());
        self.near(fk, f64::INFINITY, &mut out);
        out
    }

    /// The smallest signed distance over all pairs (`INFINITY` without pairs).
    pub fn min_distance(&self, fk: &ForwardKinematics) -> f64 {
        let mut out = Vec::new();
        self.near(fk, f64::INFINITY, &mut out);
        out.iter().map(|d| d.distance).fold(f64::INFINITY, f64::min)
    }

    /// Appends to `out` the pairs closer than `within` (m) (box-box pairs: each capsule of the
    /// smaller box that is); pairs whose bounding volumes are farther apart are not measured.
    pub fn near(&self, fk: &ForwardKinematics, within: f64, out: &mut Vec<PairDistance>) {
        let bodies = fk.bodies();
        let centers: Vec<DVec3> = self
            .geoms
            .iter()
            .map(|g| bodies[g.body].transform_point(g.bound_center))
            .collect();
        for p in &self.pairs {
            let (ga, gb) = (&self.geoms[p.a], &self.geoms[p.b]);
            let (ca, cb) = (centers[p.a], centers[p.b]);
            let gap = ca.distance(cb) - ga.bound_radius - gb.bound_radius;
            if gap >= within {
                continue;
            }
            let (pa, pb) = (&bodies[ga.body], &bodies[gb.body]);
            let y = gb.shape.to_world(pb);
            // A box's bounding sphere is loose: the box's own signed distance to the other
            // geom's bounding sphere is a tighter lower bound, and cheap.
            if let Shape::Box { pose, half } = &y {
                let local = pose.rot.inverse() * (ca - pose.pos);
                if point_box_local(local, *half).0 - ga.bound_radius >= within {
                    continue;
                }
            }
            if let Shape::Box { pose, half } = ga.shape.to_world(pa) {
                let local = pose.rot.inverse() * (cb - pose.pos);
                if point_box_local(local, half).0 - gb.bound_radius >= within {
                    continue;
                }
            }
            let fallback = (ca - cb).try_normalize().unwrap_or(DVec3::Z);
            let mut emit = |(distance, point_a, point_b, normal): (f64, DVec3, DVec3, DVec3)| {
                if distance < within {
                    out.push(PairDistance {
                        geoms: (ga.geom, gb.geom),
                        bodies: (ga.body, gb.body),
                        distance,
                        point_a,
                        point_b,
                        normal,
                    });
                }
            };
            if p.a_as_capsules {
                let Shape::Box { pose, half } = &y else {
                    continue;
                };
                let inv = pose.rot.inverse();
                // Every close capsule, not only the closest: pushing one out would push another
                // in, and the IK's step must see them all.
                for s in ga.capsules.iter().map(|s| s.to_world(pa)) {
                    if let Shape::Capsule { a, b, radius } = s {
                        // Each capsule's own bound first: most of them are far.
                        let local = inv * ((a + b) * 0.5 - pose.pos);
                        if point_box_local(local, *half).0 - 0.5 * a.distance(b) - radius >= within
                        {
                            continue;
                        }
                    }
                    if let Some(d) = shape_distance(&s, &y, fallback) {
                        emit(d);
                    }
                }
            } else if let Some(d) = shape_distance(&ga.shape.to_world(pa), &y, fallback) {
                emit(d);
            }
        }
    }
}

/// The robot's collision geoms as seen from outside the robot: every link's shape in the world
/// for one pose, measured against capsules that are not part of the model (a person's bones,
/// say). Same shapes as [`SelfCollision`] (spheres, capsules, boxes exact; cylinders and
/// ellipsoids as the capsules and spheres that contain them).
#[derive(Debug, Clone, PartialEq)]
pub struct LinkShapes {
    geoms: Vec<CollisionGeom>,
    skipped: Vec<String>,
}

/// One collision geom placed in the world by [`LinkShapes::place`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedGeom {
    /// Index into [`RobotModel::geoms`].
    pub geom: usize,
    /// Its body.
    pub body: usize,
    /// Bounding sphere (world): no point of the geom lies farther than `bound_radius` from it.
    pub bound_center: DVec3,
    pub bound_radius: f64,
    shape: Shape,
}

impl PlacedGeom {
    /// Height (world z, m) of the geom's lowest point.
    pub fn lowest_z(&self) -> f64 {
        match self.shape {
            Shape::Capsule { a, b, radius } => a.z.min(b.z) - radius,
            Shape::Box { pose, half } => {
                let m = glam::DMat3::from_quat(pose.rot);
                let reach = (m.x_axis.z * half.x).abs()
                    + (m.y_axis.z * half.y).abs()
                    + (m.z_axis.z * half.z).abs();
                pose.pos.z - reach
            }
        }
    }

    /// Signed distance (m) from this geom to the capsule `a`-`b` of `radius` (world); negative
    /// when they overlap.
    pub fn distance_to_capsule(&self, a: DVec3, b: DVec3, radius: f64) -> f64 {
        let other = Shape::Capsule { a, b, radius };
        let fallback = (self.bound_center - (a + b) * 0.5)
            .try_normalize()
            .unwrap_or(DVec3::Z);
        shape_distance(&self.shape, &other, fallback).map_or(f64::INFINITY, |d| d.0)
    }
}

impl LinkShapes {
    /// The collision geoms of `model`.
    pub fn new(model: &RobotModel) -> LinkShapes {
        let (geoms, skipped) = collision_geoms(model);
        LinkShapes { geoms, skipped }
    }

    /// Number of modelled geoms.
    pub fn len(&self) -> usize {
        self.geoms.len()
    }

    /// No geom is modelled.
    pub fn is_empty(&self) -> bool {
        self.geoms.is_empty()
    }

    /// Collision geoms whose type is not modelled.
    pub fn skipped_geoms(&self) -> &[String] {
        &self.skipped
    }

    /// Every geom in the world for the pose `fk`, appended to `out` (cleared first).
    pub fn place(&self, fk: &ForwardKinematics, out: &mut Vec<PlacedGeom>) {
        out.clear();
        let bodies = fk.bodies();
        out.extend(self.geoms.iter().map(|g| {
            let pose = &bodies[g.body];
            PlacedGeom {
                geom: g.geom,
                body: g.body,
                bound_center: pose.transform_point(g.bound_center),
                bound_radius: g.bound_radius,
                shape: g.shape.to_world(pose),
            }
        }));
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn seg_dist(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> f64 {
        let (s, t) = closest_points_segments(p1, q1, p2, q2);
        (p1 + (q1 - p1) * s).distance(p2 + (q2 - p2) * t)
    }

    fn v(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    #[test]
    fn segment_distances_match_known_answers() {
        // Perpendicular, crossing over each other 1 m apart.
        let (s, t) =
            closest_points_segments(v(-1., 0., 0.), v(1., 0., 0.), v(0., -1., 1.), v(0., 1., 1.));
        assert!((s - 0.5).abs() < 1e-12 && (t - 0.5).abs() < 1e-12);
        assert!(
            (seg_dist(v(-1., 0., 0.), v(1., 0., 0.), v(0., -1., 1.), v(0., 1., 1.)) - 1.0).abs()
                < 1e-12
        );
        // Parallel and overlapping, 0.3 apart.
        assert!(
            (seg_dist(v(0., 0., 0.), v(2., 0., 0.), v(1., 0.3, 0.), v(3., 0.3, 0.)) - 0.3).abs()
                < 1e-12
        );
        // Collinear and disjoint: end to end, 0.5 apart.
        assert!(
            (seg_dist(v(0., 0., 0.), v(1., 0., 0.), v(1.5, 0., 0.), v(3., 0., 0.)) - 0.5).abs()
                < 1e-12
        );
        // Closest points at two ends, (1, 0, 0) and (4, 4, 0): a 3-4-5 triangle.
        let d = seg_dist(v(0., 0., 0.), v(1., 0., 0.), v(4., 4., 0.), v(4., 8., 0.));
        assert!((d - 5.0).abs() < 1e-12, "{d}");
        // A point against a segment, and two points.
        assert!(
            (seg_dist(v(0.5, 2., 0.), v(0.5, 2., 0.), v(0., 0., 0.), v(1., 0., 0.)) - 2.0).abs()
                < 1e-12
        );
        assert!(
            (seg_dist(v(0., 0., 0.), v(0., 0., 0.), v(0., 3., 4.), v(0., 3., 4.)) - 5.0).abs()
                < 1e-12
        );
        // Intersecting segments: distance 0.
        assert!(
            seg_dist(
                v(-1., -1., 0.),
                v(1., 1., 0.),
                v(-1., 1., 0.),
                v(1., -1., 0.)
            ) < 1e-12
        );
        // Skew segments against a brute-force search.
        let (p1, q1, p2, q2) = (
            v(0.1, -0.3, 0.2),
            v(0.7, 0.4, -0.5),
            v(-0.2, 0.5, 0.1),
            v(0.9, -0.1, 0.6),
        );
        let mut best = f64::INFINITY;
        for i in 0..=400 {
            for j in 0..=400 {
                let a = p1 + (q1 - p1) * (i as f64 / 400.0);
                let b = p2 + (q2 - p2) * (j as f64 / 400.0);
                best = best.min(a.distance(b));
            }
        }
        let d = seg_dist(p1, q1, p2, q2);
        assert!(d <= best + 1e-12 && best - d < 1e-3, "{d} vs {best}");
    }

    #[test]
    fn capsule_box_and_sphere_distances() {
        let rot = DQuat::from_rotation_z(0.4) * DQuat::from_rotation_x(-0.3);
        let bx = Shape::Box {
            pose: Pose {
                pos: v(0.2, -0.1, 0.3),
                rot,
            },
            half: v(0.1, 0.2, 0.3),
        };
        // A sphere 0.05 m outside the +x face, in the box frame.
        let centre = v(0.2, -0.1, 0.3) + rot * v(0.1 + 0.05 + 0.02, 0.05, -0.1);
        let sphere = Shape::Capsule {
            a: centre,
            b: centre,
            radius: 0.02,
        };
        let (d, pa, pb, n) = shape_distance(&sphere, &bx, DVec3::Z).unwrap();
        assert!((d - 0.05).abs() < 1e-9, "{d}");
        assert!((n - rot * DVec3::X).length() < 1e-9);
        assert!(((pa - pb).length() - 0.05).abs() < 1e-9);
        // The same the other way round: the normal flips.
        let (d2, pa2, _, n2) = shape_distance(&bx, &sphere, DVec3::Z).unwrap();
        assert!((d2 - d).abs() < 1e-12 && (n2 + n).length() < 1e-12 && (pa2 - pb).length() < 1e-12);
        // A capsule through the box: negative, about the depth of its deepest point.
        let cap = Shape::Capsule {
            a: v(0.2, -0.1, 0.3) + rot * v(-0.5, 0.0, 0.25),
            b: v(0.2, -0.1, 0.3) + rot * v(0.5, 0.0, 0.25),
            radius: 0.01,
        };
        let (d, ..) = shape_distance(&cap, &bx, DVec3::Z).unwrap();
        // The segment runs 0.05 below the +z face: deepest point 0.05 inside, minus the radius.
        assert!((d + 0.06).abs() < 1e-6, "{d}");
        // A slanted capsule against a brute-force search along it.
        let (a, b) = (v(0.6, 0.4, 0.9), v(-0.3, 0.5, 0.7));
        let cap = Shape::Capsule { a, b, radius: 0.03 };
        let (d, ..) = shape_distance(&cap, &bx, DVec3::Z).unwrap();
        let Shape::Box { pose, half } = bx else {
            unreachable!()
        };
        let brute = (0..=10000)
            .map(|i| {
                let p = a + (b - a) * (i as f64 / 10000.0);
                point_box_local(pose.rot.inverse() * (p - pose.pos), half).0
            })
            .fold(f64::INFINITY, f64::min)
            - 0.03;
        assert!((d - brute).abs() < 1e-5, "{d} vs {brute}");
    }

    #[test]
    fn box_capsules_stay_inside_their_box() {
        let pose = Pose {
            pos: v(0.01, 0.02, 0.03),
            rot: DQuat::from_rotation_y(0.3),
        };
        let half = v(0.045, 0.02, 0.04);
        let caps = box_capsules(&pose, half);
        assert_eq!(caps.len(), 3);
        for c in &caps {
            let Shape::Capsule { a, b, radius } = *c else {
                unreachable!()
            };
            assert!((radius - 0.02).abs() < 1e-12);
            for p in [a, b] {
                let local = pose.rot.inverse() * (p - pose.pos);
                let (d, ..) = point_box_local(local, half);
                assert!(
                    d <= -radius + 1e-12,
                    "capsule core {local} too close to the faces"
                );
            }
        }
    }
}
