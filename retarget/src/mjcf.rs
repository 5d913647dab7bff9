//! MJCF subset reader: `<mujoco>` -> [`RobotModel`].
//!
//! Read: `<compiler angle eulerseq autolimits>`, `<default>` classes (nested, `class=`,
//! `childclass=`), `<include file>` (relative to the including file; MuJoCo's rule for nested
//! includes in other folders may differ, so a robot's files stay in one folder, where both
//! agree), `<worldbody>` (several are merged in order), `<body pos quat|axisangle|euler|
//! xyaxes|zaxis childclass>`, `<joint type axis pos range limited ref>`, `<freejoint>`,
//! `<site>` and `<geom>` (type, size, pos, orientation, `fromto`, `contype`, `conaffinity`),
//! `<contact>` (`<exclude body1 body2>`, `<pair geom1 geom2>`) and `<option><flag
//! filterparent>` (which geoms may collide, for the IK's self-collision avoidance).
//!
//! Ignored because they do not move frames: `<inertial>`, `<camera>`, `<light>`, `<plugin>`
//! inside bodies, and the other top-level sections (assets, actuators, sensors, ...).
//! Everything else that could change the kinematics (`<frame>`, `<replicate>`, `<attach>`,
//! `<composite>`, `<flexcomp>`, unknown elements or joint types, `fusestatic`, `alignfree`, a
//! free joint below another body) is an error naming the element, never silently wrong
//! kinematics.

use std::collections::HashMap;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3};

use crate::error::MjcfError;
use crate::model::{Body, Geom, GeomType, Joint, JointKind, Pose, RobotModel, Site};
use crate::xml::{self, Element};

/// Top-level sections that hold no frames of the kinematic tree.
const IGNORED_SECTIONS: &[&str] = &[
    "size",
    "visual",
    "statistic",
    "extension",
    "custom",
    "asset",
    "deformable",
    "equality",
    "tendon",
    "actuator",
    "sensor",
    "keyframe",
];
/// Body children that hold no frames of the kinematic tree.
const IGNORED_BODY_CHILDREN: &[&str] = &["inertial", "camera", "light", "plugin"];
/// Body children that would move or add frames and are not implemented.
const UNSUPPORTED_BODY_CHILDREN: &[&str] =
    &["frame", "replicate", "attach", "composite", "flexcomp"];

impl RobotModel {
    /// Reads an MJCF file (and its includes).
    pub fn from_file(path: impl AsRef<Path>) -> Result<RobotModel, MjcfError> {
        let root = xml::load_file(path.as_ref())?;
        Reader::read(&root)
    }

    /// Reads MJCF text as if it were the file `path` (used for error messages and to resolve
    /// `<include>`s; the file itself is not read).
    pub fn from_xml_str(text: &str, path: impl AsRef<Path>) -> Result<RobotModel, MjcfError> {
        let root = xml::load_str(text, path.as_ref())?;
        Reader::read(&root)
    }
}

#[derive(Debug, Clone, Copy)]
struct Compiler {
    degrees: bool,
    /// Three of `xyzXYZ`: lowercase = rotating axes (intrinsic), uppercase = fixed axes.
    eulerseq: [u8; 3],
    autolimits: bool,
}

/// One default class with the attributes of each element kind already merged down its chain.
#[derive(Debug, Clone)]
struct Class {
    name: String,
    /// Element kind ("joint", "geom", "site", ...) -> attributes.
    templates: HashMap<String, Vec<(String, String)>>,
}

struct Reader {
    compiler: Compiler,
    classes: Vec<Class>,
    model: RobotModel,
}

fn invalid(el: &Element, reason: impl Into<String>) -> MjcfError {
    MjcfError::Invalid {
        at: el.at.clone(),
        element: el.name.clone(),
        reason: reason.into(),
    }
}

fn unsupported(el: &Element, reason: impl Into<String>) -> MjcfError {
    MjcfError::Unsupported {
        at: el.at.clone(),
        element: el.name.clone(),
        reason: reason.into(),
    }
}

fn bad_attr(el: &Element, attribute: &str, value: &str, reason: impl Into<String>) -> MjcfError {
    MjcfError::BadAttribute {
        at: el.at.clone(),
        element: el.name.clone(),
        attribute: attribute.to_string(),
        value: value.to_string(),
        reason: reason.into(),
    }
}

/// An element's attributes over its class's defaults.
struct Attrs<'a> {
    el: &'a Element,
    defaults: Option<&'a Vec<(String, String)>>,
}

impl<'a> Attrs<'a> {
    fn own(&self, name: &str) -> Option<&'a str> {
        self.el.attr(name)
    }
    fn get(&self, name: &str) -> Option<&'a str> {
        self.el.attr(name).or_else(|| {
            self.defaults
                .and_then(|d| d.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str()))
        })
    }
    fn numbers(&self, name: &str, value: &str) -> Result<Vec<f64>, MjcfError> {
        value
            .split_ascii_whitespace()
            .map(|t| {
                t.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        bad_attr(
                            self.el,
                            name,
                            value,
                            format!("'{t}' is not a finite number"),
                        )
                    })
            })
            .collect()
    }
    /// Exactly `n` numbers, or `None` when absent.
    fn fixed<const N: usize>(
        &self,
        name: &str,
        value: Option<&str>,
    ) -> Result<Option<[f64; N]>, MjcfError> {
        let Some(value) = value else { return Ok(None) };
        let v = self.numbers(name, value)?;
        <[f64; N]>::try_from(v.as_slice()).map(Some).map_err(|_| {
            bad_attr(
                self.el,
                name,
                value,
                format!("expected {N} numbers, got {}", v.len()),
            )
        })
    }
    fn vec3(&self, name: &str) -> Result<Option<DVec3>, MjcfError> {
        Ok(self
            .fixed::<3>(name, self.get(name))?
            .map(DVec3::from_array))
    }
    fn scalar(&self, name: &str) -> Result<Option<f64>, MjcfError> {
        Ok(self.fixed::<1>(name, self.get(name))?.map(|[v]| v))
    }
}

impl Reader {
    fn read(root: &Element) -> Result<RobotModel, MjcfError> {
        let mut compiler = Compiler {
            degrees: true,
            eulerseq: *b"xyz",
            autolimits: true,
        };
        for el in root.children.iter().filter(|c| c.name == "compiler") {
            read_compiler(el, &mut compiler)?;
        }
        let mut reader = Reader {
            compiler,
            classes: vec![Class {
                name: "main".to_string(),
                templates: HashMap::new(),
            }],
            model: RobotModel {
                name: root.attr("model").unwrap_or("").to_string(),
                bodies: vec![Body {
                    name: "world".to_string(),
                    parent: 0,
                    pos: DVec3::ZERO,
                    quat: DQuat::IDENTITY,
                    joints: Vec::new(),
                }],
                joints: Vec::new(),
                sites: Vec::new(),
                geoms: Vec::new(),
                nq: 0,
                nv: 0,
                dof_joint: Vec::new(),
                qpos0: Vec::new(),
                contact_excludes: Vec::new(),
                explicit_pairs: Vec::new(),
                filter_parent: true,
            },
        };
        for el in root.children.iter().filter(|c| c.name == "default") {
            // A top-level <default> is the "main" class whatever it is called.
            reader.read_default(el, 0, true)?;
        }
        for el in &root.children {
            match el.name.as_str() {
                "compiler" | "default" => {}
                "worldbody" => reader.read_children(el, 0, None)?,
                "option" => reader.read_option(el)?,
                // Read after the bodies and geoms: it names them, and may come first.
                "contact" => {}
                n if IGNORED_SECTIONS.contains(&n) => {}
                _ => return Err(unsupported(el, "unknown top-level element")),
            }
        }
        for el in root.children.iter().filter(|c| c.name == "contact") {
            reader.read_contact(el)?;
        }
        Ok(reader.model)
    }

    /// `<option><flag filterparent>`: the only option that changes which geoms collide.
    fn read_option(&mut self, el: &Element) -> Result<(), MjcfError> {
        for flag in el.children.iter().filter(|c| c.name == "flag") {
            if let Some(v) = flag.attr("filterparent") {
                self.model.filter_parent = match v {
                    "enable" => true,
                    "disable" => false,
                    _ => {
                        return Err(bad_attr(
                            flag,
                            "filterparent",
                            v,
                            "expected enable or disable",
                        ));
                    }
                };
            }
        }
        Ok(())
    }

    /// `<contact>`: `<exclude body1 body2>` and `<pair geom1 geom2>` (self-collision pairs).
    fn read_contact(&mut self, el: &Element) -> Result<(), MjcfError> {
        for child in &el.children {
            let (kind, first, second) = match child.name.as_str() {
                "exclude" => ("body", "body1", "body2"),
                "pair" => ("geom", "geom1", "geom2"),
                _ => return Err(unsupported(child, "unknown element inside <contact>")),
            };
            let resolve = |attribute: &str| -> Result<usize, MjcfError> {
                let Some(name) = child.attr(attribute) else {
                    return Err(invalid(child, format!("missing '{attribute}'")));
                };
                let id = if kind == "body" {
                    self.model.body_id(name)
                } else {
                    self.model.geom_id(name)
                };
                id.ok_or_else(|| bad_attr(child, attribute, name, format!("no such {kind}")))
            };
            let pair = (resolve(first)?, resolve(second)?);
            if kind == "body" {
                self.model.contact_excludes.push(pair);
            } else {
                self.model.explicit_pairs.push(pair);
            }
        }
        Ok(())
    }

    fn read_default(
        &mut self,
        el: &Element,
        parent: usize,
        is_main: bool,
    ) -> Result<(), MjcfError> {
        let index = if is_main {
            0
        } else {
            let Some(name) = el.attr("class") else {
                return Err(invalid(el, "a nested <default> needs a 'class' attribute"));
            };
            if self.classes.iter().any(|c| c.name == name) {
                return Err(invalid(el, format!("default class '{name}' defined twice")));
            }
            let inherited = self.classes[parent].templates.clone();
            self.classes.push(Class {
                name: name.to_string(),
                templates: inherited,
            });
            self.classes.len() - 1
        };
        for child in &el.children {
            if child.name == "default" {
                self.read_default(child, index, false)?;
            } else {
                let t = self.classes[index]
                    .templates
                    .entry(child.name.clone())
                    .or_default();
                for (k, v) in &child.attrs {
                    match t.iter_mut().find(|(tk, _)| tk == k) {
                        Some(slot) => slot.1 = v.clone(),
                        None => t.push((k.clone(), v.clone())),
                    }
                }
            }
        }
        Ok(())
    }

    /// The class an element uses: its own `class`, else the nearest `childclass`, else main.
    fn class_of(&self, el: &Element, childclass: Option<usize>) -> Result<usize, MjcfError> {
        match el.attr("class") {
            Some(name) => self.class_index(el, "class", name),
            None => Ok(childclass.unwrap_or(0)),
        }
    }

    fn class_index(&self, el: &Element, attribute: &str, name: &str) -> Result<usize, MjcfError> {
        self.classes
            .iter()
            .position(|c| c.name == name)
            .ok_or_else(|| bad_attr(el, attribute, name, "no such default class"))
    }

    fn attrs<'a>(&'a self, el: &'a Element, kind: &str, class: usize) -> Attrs<'a> {
        Attrs {
            el,
            defaults: self.classes[class].templates.get(kind),
        }
    }

    fn angle(&self, v: f64) -> f64 {
        if self.compiler.degrees {
            v.to_radians()
        } else {
            v
        }
    }

    fn read_children(
        &mut self,
        el: &Element,
        body: usize,
        childclass: Option<usize>,
    ) -> Result<(), MjcfError> {
        for child in &el.children {
            match child.name.as_str() {
                "body" => self.read_body(child, body, childclass)?,
                "joint" | "freejoint" if body == 0 => {
                    return Err(invalid(child, "a joint cannot be a child of <worldbody>"));
                }
                "joint" => self.read_joint(child, body, childclass)?,
                "freejoint" => self.add_free_joint(child, body)?,
                "geom" => self.read_geom(child, body, childclass)?,
                "site" => self.read_site(child, body, childclass)?,
                n if IGNORED_BODY_CHILDREN.contains(&n) => {}
                n if UNSUPPORTED_BODY_CHILDREN.contains(&n) => {
                    return Err(unsupported(
                        child,
                        "this element is not implemented by the reader",
                    ));
                }
                _ => return Err(unsupported(child, "unknown element inside a body")),
            }
        }
        Ok(())
    }

    fn read_body(
        &mut self,
        el: &Element,
        parent: usize,
        childclass: Option<usize>,
    ) -> Result<(), MjcfError> {
        let childclass = match el.attr("childclass") {
            Some(name) => Some(self.class_index(el, "childclass", name)?),
            None => childclass,
        };
        // Bodies take no defaults: only their own attributes count.
        let a = Attrs { el, defaults: None };
        let pos = a.vec3("pos")?.unwrap_or(DVec3::ZERO);
        let quat = self.orientation(&a)?.unwrap_or(DQuat::IDENTITY);
        let name = el.attr("name").unwrap_or("").to_string();
        if !name.is_empty() && self.model.body_id(&name).is_some() {
            return Err(invalid(el, format!("duplicate body name '{name}'")));
        }
        self.model.bodies.push(Body {
            name,
            parent,
            pos,
            quat,
            joints: Vec::new(),
        });
        let id = self.model.bodies.len() - 1;
        self.read_children(el, id, childclass)
    }

    fn push_joint(&mut self, el: &Element, joint: Joint) -> Result<(), MjcfError> {
        if !joint.name.is_empty() && self.model.joint_id(&joint.name).is_some() {
            return Err(invalid(
                el,
                format!("duplicate joint name '{}'", joint.name),
            ));
        }
        let body = &self.model.bodies[joint.body];
        if let Some(&first) = body.joints.first()
            && (self.model.joints[first].kind == JointKind::Free || joint.kind == JointKind::Free)
        {
            return Err(unsupported(
                el,
                "a free joint must be the only joint of its body",
            ));
        }
        if joint.kind == JointKind::Free && body.parent != 0 {
            return Err(unsupported(
                el,
                "a free joint on a body whose parent is not the world",
            ));
        }
        let id = self.model.joints.len();
        match joint.kind {
            JointKind::Free => {
                let (p, q) = (body.pos, body.quat);
                self.model.qpos0.extend([p.x, p.y, p.z, q.w, q.x, q.y, q.z]);
            }
            JointKind::Ball => self.model.qpos0.extend([1.0, 0.0, 0.0, 0.0]),
            JointKind::Hinge | JointKind::Slide => self.model.qpos0.push(joint.reference),
        }
        self.model
            .dof_joint
            .extend(std::iter::repeat_n(id, joint.kind.nv()));
        self.model.nq += joint.kind.nq();
        self.model.nv += joint.kind.nv();
        self.model.bodies[joint.body].joints.push(id);
        self.model.joints.push(joint);
        Ok(())
    }

    fn add_free_joint(&mut self, el: &Element, body: usize) -> Result<(), MjcfError> {
        if el.attr("align").is_some_and(|v| v == "true") {
            return Err(unsupported(
                el,
                "align=\"true\" moves the body frame to its inertia",
            ));
        }
        let joint = Joint {
            name: el.attr("name").unwrap_or("").to_string(),
            kind: JointKind::Free,
            body,
            axis: DVec3::Z,
            pos: DVec3::ZERO,
            range: None,
            reference: 0.0,
            qpos_adr: self.model.nq,
            dof_adr: self.model.nv,
        };
        self.push_joint(el, joint)
    }

    fn read_joint(
        &mut self,
        el: &Element,
        body: usize,
        childclass: Option<usize>,
    ) -> Result<(), MjcfError> {
        let class = self.class_of(el, childclass)?;
        let a = self.attrs(el, "joint", class);
        let kind = match a.get("type").unwrap_or("hinge") {
            "hinge" => JointKind::Hinge,
            "slide" => JointKind::Slide,
            "ball" => JointKind::Ball,
            "free" => JointKind::Free,
            other => return Err(bad_attr(el, "type", other, "unknown joint type")),
        };
        if kind == JointKind::Free {
            if a.get("align").is_some_and(|v| v == "true") {
                return Err(unsupported(
                    el,
                    "align=\"true\" moves the body frame to its inertia",
                ));
            }
            return self.add_free_joint(el, body);
        }
        let axis = a.vec3("axis")?.unwrap_or(DVec3::Z);
        if axis.length() < 1e-10 {
            return Err(bad_attr(
                el,
                "axis",
                a.get("axis").unwrap_or(""),
                "axis of zero length",
            ));
        }
        let pos = a.vec3("pos")?.unwrap_or(DVec3::ZERO);
        let angular = matches!(kind, JointKind::Hinge | JointKind::Ball);
        let range = a.fixed::<2>("range", a.get("range"))?;
        let limited = match a.get("limited").unwrap_or("auto") {
            "true" => true,
            "false" => false,
            "auto" => {
                if !self.compiler.autolimits && a.get("range").is_some() {
                    return Err(invalid(
                        el,
                        "range without 'limited' needs autolimits=\"true\"",
                    ));
                }
                a.get("range").is_some()
            }
            other => {
                return Err(bad_attr(
                    el,
                    "limited",
                    other,
                    "expected true, false or auto",
                ));
            }
        };
        let range = match (limited, range) {
            (true, Some([lo, hi])) => {
                let (lo, hi) = if angular {
                    (self.angle(lo), self.angle(hi))
                } else {
                    (lo, hi)
                };
                if kind != JointKind::Ball && lo >= hi {
                    return Err(bad_attr(
                        el,
                        "range",
                        a.get("range").unwrap_or(""),
                        "lower >= upper",
                    ));
                }
                Some((lo, hi))
            }
            (true, None) => return Err(invalid(el, "limited=\"true\" without a range")),
            (false, _) => None,
        };
        let reference = a.scalar("ref")?.unwrap_or(0.0);
        let reference = if kind == JointKind::Hinge {
            self.angle(reference)
        } else {
            reference
        };
        let joint = Joint {
            name: el.attr("name").unwrap_or("").to_string(),
            kind,
            body,
            axis: axis.normalize(),
            pos,
            range,
            reference: if kind == JointKind::Ball {
                0.0
            } else {
                reference
            },
            qpos_adr: self.model.nq,
            dof_adr: self.model.nv,
        };
        self.push_joint(el, joint)
    }

    /// Pose of a geom or site: `fromto` (capsule, cylinder, box, ellipsoid) or pos + orientation.
    /// Returns the pose and the size with `fromto`'s half length filled in.
    fn shape_pose(&self, a: &Attrs<'_>, shape: &str) -> Result<(Pose, Vec<f64>), MjcfError> {
        let mut size = match a.get("size") {
            Some(v) => a.numbers("size", v)?,
            None => Vec::new(),
        };
        if let Some(ft) = a.fixed::<6>("fromto", a.get("fromto"))? {
            if !matches!(shape, "capsule" | "cylinder" | "box" | "ellipsoid") {
                return Err(bad_attr(
                    a.el,
                    "fromto",
                    a.get("fromto").unwrap_or(""),
                    format!("not valid for type {shape}"),
                ));
            }
            let from = DVec3::new(ft[0], ft[1], ft[2]);
            let to = DVec3::new(ft[3], ft[4], ft[5]);
            let d = to - from;
            if d.length() < 1e-10 {
                return Err(bad_attr(
                    a.el,
                    "fromto",
                    a.get("fromto").unwrap_or(""),
                    "zero length",
                ));
            }
            let half = d.length() / 2.0;
            match shape {
                "box" | "ellipsoid" => {
                    // Both sizes across the segment are the first size number.
                    let r = size.first().copied().unwrap_or(0.0);
                    size = vec![r, r, half];
                }
                _ => {
                    size.truncate(1);
                    size.push(half);
                }
            }
            return Ok((
                Pose {
                    pos: (from + to) / 2.0,
                    rot: z_to_quat(d / d.length()),
                },
                size,
            ));
        }
        let pos = a.vec3("pos")?.unwrap_or(DVec3::ZERO);
        let rot = self.orientation(a)?.unwrap_or(DQuat::IDENTITY);
        Ok((Pose { pos, rot }, size))
    }

    fn read_geom(
        &mut self,
        el: &Element,
        body: usize,
        childclass: Option<usize>,
    ) -> Result<(), MjcfError> {
        let class = self.class_of(el, childclass)?;
        let a = self.attrs(el, "geom", class);
        let type_name = a.get("type").unwrap_or("sphere");
        let kind = match type_name {
            "plane" => GeomType::Plane,
            "hfield" => GeomType::Hfield,
            "sphere" => GeomType::Sphere,
            "capsule" => GeomType::Capsule,
            "ellipsoid" => GeomType::Ellipsoid,
            "cylinder" => GeomType::Cylinder,
            "box" => GeomType::Box,
            "mesh" => GeomType::Mesh,
            "sdf" => GeomType::Sdf,
            other => return Err(bad_attr(el, "type", other, "unknown geom type")),
        };
        let (local, size) = self.shape_pose(&a, type_name)?;
        let bits = |name: &str| -> Result<u32, MjcfError> {
            match a.get(name) {
                None => Ok(1),
                Some(v) => v
                    .trim()
                    .parse::<u32>()
                    .map_err(|_| bad_attr(el, name, v, "expected an integer")),
            }
        };
        let geom = Geom {
            name: el.attr("name").unwrap_or("").to_string(),
            body,
            kind,
            size,
            local,
            contype: bits("contype")?,
            conaffinity: bits("conaffinity")?,
        };
        self.model.geoms.push(geom);
        Ok(())
    }

    fn read_site(
        &mut self,
        el: &Element,
        body: usize,
        childclass: Option<usize>,
    ) -> Result<(), MjcfError> {
        let class = self.class_of(el, childclass)?;
        let a = self.attrs(el, "site", class);
        let shape = a.get("type").unwrap_or("sphere").to_string();
        let (local, size) = self.shape_pose(&a, &shape)?;
        let name = el.attr("name").unwrap_or("").to_string();
        if !name.is_empty() && self.model.site_id(&name).is_some() {
            return Err(invalid(el, format!("duplicate site name '{name}'")));
        }
        self.model.sites.push(Site {
            name,
            body,
            local,
            shape,
            size,
        });
        Ok(())
    }

    /// The orientation given by one of quat / axisangle / euler / xyaxes / zaxis. An element's own
    /// orientation replaces its class's; two on one element are an error (as in MuJoCo).
    fn orientation(&self, a: &Attrs<'_>) -> Result<Option<DQuat>, MjcfError> {
        const KEYS: [&str; 5] = ["quat", "axisangle", "euler", "xyaxes", "zaxis"];
        let own: Vec<&str> = KEYS
            .iter()
            .copied()
            .filter(|k| a.own(k).is_some())
            .collect();
        if own.len() > 1 {
            return Err(invalid(
                a.el,
                format!("more than one orientation: {}", own.join(", ")),
            ));
        }
        let (key, value) = match own.first() {
            Some(k) => (*k, a.own(k).unwrap_or("")),
            None => {
                let Some(defaults) = a.defaults else {
                    return Ok(None);
                };
                match KEYS.iter().find_map(|k| {
                    defaults
                        .iter()
                        .find(|(dk, _)| dk == k)
                        .map(|(_, v)| (*k, v.as_str()))
                }) {
                    Some(found) => found,
                    None => return Ok(None),
                }
            }
        };
        let q = match key {
            "quat" => {
                let [w, x, y, z] = a
                    .fixed::<4>(key, Some(value))?
                    .unwrap_or([1.0, 0.0, 0.0, 0.0]);
                let q = DQuat::from_xyzw(x, y, z, w);
                if q.length() < 1e-10 {
                    return Err(bad_attr(a.el, key, value, "quaternion of zero norm"));
                }
                q.normalize()
            }
            "axisangle" => {
                let [x, y, z, angle] = a
                    .fixed::<4>(key, Some(value))?
                    .unwrap_or([0.0, 0.0, 1.0, 0.0]);
                let axis = DVec3::new(x, y, z);
                if axis.length() < 1e-10 {
                    return Err(bad_attr(a.el, key, value, "axis of zero length"));
                }
                DQuat::from_axis_angle(axis.normalize(), self.angle(angle))
            }
            "euler" => {
                let e = a.fixed::<3>(key, Some(value))?.unwrap_or([0.0; 3]);
                let mut q = DQuat::IDENTITY;
                for (i, &c) in self.compiler.eulerseq.iter().enumerate() {
                    let axis = match c.to_ascii_lowercase() {
                        b'x' => DVec3::X,
                        b'y' => DVec3::Y,
                        _ => DVec3::Z,
                    };
                    let r = DQuat::from_axis_angle(axis, self.angle(e[i]));
                    // Lowercase: about the rotating (new) axes; uppercase: about the fixed axes.
                    q = if c.is_ascii_lowercase() { q * r } else { r * q };
                }
                q.normalize()
            }
            "xyaxes" => {
                let v = a
                    .fixed::<6>(key, Some(value))?
                    .unwrap_or([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
                let x = DVec3::new(v[0], v[1], v[2]);
                let y = DVec3::new(v[3], v[4], v[5]);
                if x.length() < 1e-10 {
                    return Err(bad_attr(a.el, key, value, "x axis of zero length"));
                }
                let x = x.normalize();
                let y = y - x * x.dot(y);
                if y.length() < 1e-10 {
                    return Err(bad_attr(a.el, key, value, "y axis parallel to x"));
                }
                let y = y.normalize();
                DQuat::from_mat3(&DMat3::from_cols(x, y, x.cross(y))).normalize()
            }
            _ => {
                let z = a
                    .fixed::<3>(key, Some(value))?
                    .map(DVec3::from_array)
                    .unwrap_or(DVec3::Z);
                if z.length() < 1e-10 {
                    return Err(bad_attr(a.el, key, value, "axis of zero length"));
                }
                z_to_quat(z.normalize())
            }
        };
        Ok(Some(q))
    }
}

/// The smallest rotation taking +z to the unit vector `z` (MuJoCo's convention, including a half
/// turn about x for -z).
fn z_to_quat(z: DVec3) -> DQuat {
    let axis = DVec3::Z.cross(z);
    let s = axis.length();
    if s < 1e-10 {
        return if z.z < 0.0 {
            DQuat::from_xyzw(1.0, 0.0, 0.0, 0.0)
        } else {
            DQuat::IDENTITY
        };
    }
    DQuat::from_axis_angle(axis / s, s.atan2(z.z))
}

fn read_compiler(el: &Element, c: &mut Compiler) -> Result<(), MjcfError> {
    for (k, v) in &el.attrs {
        match k.as_str() {
            "angle" => {
                c.degrees = match v.as_str() {
                    "degree" => true,
                    "radian" => false,
                    _ => return Err(bad_attr(el, k, v, "expected degree or radian")),
                }
            }
            "eulerseq" => {
                let b = v.as_bytes();
                if b.len() != 3 || !b.iter().all(|ch| b"xyzXYZ".contains(ch)) {
                    return Err(bad_attr(el, k, v, "expected three of x y z X Y Z"));
                }
                c.eulerseq = [b[0], b[1], b[2]];
            }
            "autolimits" => c.autolimits = v == "true",
            "fusestatic" if v == "true" => {
                return Err(unsupported(el, "fusestatic=\"true\" merges bodies"));
            }
            "alignfree" if v == "true" => {
                return Err(unsupported(
                    el,
                    "alignfree=\"true\" moves free bodies' frames",
                ));
            }
            "coordinate" if v != "local" => {
                return Err(unsupported(el, "coordinate other than local"));
            }
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn read(body: &str) -> Result<RobotModel, MjcfError> {
        let xml = format!(
            "<mujoco><compiler angle=\"radian\"/>\n<worldbody>\n{body}\n</worldbody></mujoco>"
        );
        RobotModel::from_xml_str(&xml, "test.xml")
    }

    #[test]
    fn unsupported_elements_are_errors_naming_the_element_and_line() {
        for (tag, snippet) in [
            (
                "frame",
                "<body><frame pos=\"1 0 0\"><geom size=\"1\"/></frame></body>",
            ),
            ("replicate", "<body><replicate count=\"2\"/></body>"),
            ("attach", "<body><attach model=\"x\"/></body>"),
            ("composite", "<body><composite type=\"grid\"/></body>"),
            ("wobble", "<body><wobble/></body>"),
        ] {
            let err = read(snippet).unwrap_err();
            let msg = err.to_string();
            assert!(matches!(err, MjcfError::Unsupported { .. }), "{msg}");
            assert!(
                msg.contains(&format!("<{tag}>")) && msg.contains("test.xml:3"),
                "{msg}"
            );
        }
        let err = read("<body><joint type=\"twist\"/></body>")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("type=\"twist\"") && err.contains("unknown joint type"),
            "{err}"
        );
        let err = read("<body><body><freejoint/></body></body>")
            .unwrap_err()
            .to_string();
        assert!(err.contains("free joint"), "{err}");
        let err =
            RobotModel::from_xml_str("<mujoco><compiler fusestatic=\"true\"/></mujoco>", "f.xml")
                .unwrap_err();
        assert!(matches!(err, MjcfError::Unsupported { .. }), "{err}");
    }

    #[test]
    fn bad_attributes_and_classes_are_errors() {
        let err = read("<body pos=\"1 2\"/>").unwrap_err().to_string();
        assert!(
            err.contains("pos=\"1 2\"") && err.contains("expected 3 numbers"),
            "{err}"
        );
        let err = read("<body pos=\"1 nan 2\"/>").unwrap_err().to_string();
        assert!(err.contains("not a finite number"), "{err}");
        let err = read("<body><joint class=\"nope\"/></body>")
            .unwrap_err()
            .to_string();
        assert!(err.contains("no such default class"), "{err}");
        let err = read("<body quat=\"1 0 0 0\" euler=\"0 0 1\"/>")
            .unwrap_err()
            .to_string();
        assert!(err.contains("more than one orientation"), "{err}");
        let err = read("<body name=\"a\"/><body name=\"a\"/>")
            .unwrap_err()
            .to_string();
        assert!(err.contains("duplicate body name 'a'"), "{err}");
        let err = RobotModel::from_xml_str("<mujoco><worldbody>", "broken.xml").unwrap_err();
        assert!(matches!(err, MjcfError::Xml { .. }), "{err}");
        let err = RobotModel::from_xml_str(
            "<mujoco><include file=\"missing.xml\"/></mujoco>",
            "/nonexistent/dir/top.xml",
        )
        .unwrap_err();
        assert!(err.to_string().contains("missing.xml"), "{err}");
    }

    #[test]
    fn degrees_are_the_default_angle_unit() {
        let m = RobotModel::from_xml_str(
            "<mujoco><worldbody><body axisangle=\"0 0 1 90\">\
             <joint range=\"-45 90\"/></body></worldbody></mujoco>",
            "deg.xml",
        )
        .unwrap();
        let (lo, hi) = m.joints()[0].range.unwrap();
        assert!((lo + std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!((hi - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let q = m.bodies()[1].quat;
        assert!((q * DVec3::X - DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn euler_sequences_follow_intrinsic_lowercase_extrinsic_uppercase() {
        let body = |seq: &str| {
            let xml = format!(
                "<mujoco><compiler angle=\"radian\" eulerseq=\"{seq}\"/><worldbody>\
                 <body euler=\"0.3 -0.5 1.1\"/></worldbody></mujoco>"
            );
            RobotModel::from_xml_str(&xml, "e.xml").unwrap().bodies()[1].quat
        };
        let (a, b, c) = (0.3, -0.5, 1.1);
        let intrinsic =
            DQuat::from_rotation_x(a) * DQuat::from_rotation_y(b) * DQuat::from_rotation_z(c);
        let extrinsic =
            DQuat::from_rotation_z(c) * DQuat::from_rotation_y(b) * DQuat::from_rotation_x(a);
        assert!(body("xyz").angle_between(intrinsic) < 1e-12);
        assert!(body("XYZ").angle_between(extrinsic) < 1e-12);
    }

    #[test]
    fn fromto_sets_pose_and_half_length() {
        let m =
            read("<body><geom type=\"capsule\" fromto=\"0 0 0 0 0.2 0\" size=\"0.01\"/></body>")
                .unwrap();
        let g = &m.geoms()[0];
        assert_eq!(g.size, vec![0.01, 0.1]);
        assert!((g.local.pos - DVec3::new(0.0, 0.1, 0.0)).length() < 1e-12);
        assert!((g.local.rot * DVec3::Z - DVec3::Y).length() < 1e-12);
    }
}
