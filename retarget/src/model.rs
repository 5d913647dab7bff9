//! The kinematic tree read from MJCF, forward kinematics and Jacobians, all in f64 (MuJoCo's own
//! precision, so the cross-check can hold to 1e-6 m).
//!
//! Conventions are MuJoCo's: body 0 is the world; bodies are in depth-first order of the file;
//! `qpos` holds each joint's coordinates in body order (hinge and slide 1, ball 4 = quaternion
//! w x y z, free 7 = position then quaternion w x y z, world frame); `qvel`-sized Jacobian
//! columns are hinge 1, slide 1, ball 3 (angular velocity in the joint's child frame), free 6
//! (linear velocity of the body origin in the world frame, then angular velocity in the body
//! frame).

use glam::{DQuat, DVec3};

use crate::error::KinematicsError;

/// A rigid transform: `world_point = pos + rot * local_point`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Translation (m).
    pub pos: DVec3,
    /// Rotation (unit quaternion).
    pub rot: DQuat,
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose {
        pos: DVec3::ZERO,
        rot: DQuat::IDENTITY,
    };

    /// `self * other`: `other` expressed in the frame of `self`.
    pub fn mul(&self, other: &Pose) -> Pose {
        Pose {
            pos: self.pos + self.rot * other.pos,
            rot: (self.rot * other.rot).normalize(),
        }
    }

    /// A point given in this frame, in the parent frame.
    pub fn transform_point(&self, p: DVec3) -> DVec3 {
        self.pos + self.rot * p
    }
}

/// Joint types (MuJoCo's `type` attribute).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// 6 DoF: position and orientation in the world frame; only on bodies whose parent is the
    /// world.
    Free,
    /// 3 rotational DoF about the joint's anchor.
    Ball,
    /// Translation along `axis`.
    Slide,
    /// Rotation about `axis` through the anchor.
    Hinge,
}

impl JointKind {
    /// Entries in qpos.
    pub fn nq(self) -> usize {
        match self {
            JointKind::Free => 7,
            JointKind::Ball => 4,
            JointKind::Slide | JointKind::Hinge => 1,
        }
    }
    /// Degrees of freedom (entries in qvel / Jacobian columns).
    pub fn nv(self) -> usize {
        match self {
            JointKind::Free => 6,
            JointKind::Ball => 3,
            JointKind::Slide | JointKind::Hinge => 1,
        }
    }
}

/// A body: its frame relative to the parent's in the reference configuration (`qpos0`).
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Name (empty for unnamed bodies; the world is "world").
    pub name: String,
    /// Parent body index (the world is its own parent).
    pub parent: usize,
    /// Offset in the parent frame (m).
    pub pos: DVec3,
    /// Orientation relative to the parent frame.
    pub quat: DQuat,
    /// The joints of this body, in file order (indices into [`RobotModel::joints`]).
    pub joints: Vec<usize>,
}

/// A joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Name (may be empty).
    pub name: String,
    /// Type.
    pub kind: JointKind,
    /// The body it moves.
    pub body: usize,
    /// Unit axis in the body frame (hinge, slide).
    pub axis: DVec3,
    /// Anchor in the body frame (m).
    pub pos: DVec3,
    /// Limits (rad or m) when the joint is limited (hinge and slide; for a ball the cone angle in
    /// `.1`).
    pub range: Option<(f64, f64)>,
    /// The qpos value of the reference configuration (hinge, slide: MuJoCo's `ref`).
    pub reference: f64,
    /// First index into qpos.
    pub qpos_adr: usize,
    /// First index into qvel (the Jacobian's columns).
    pub dof_adr: usize,
}

/// A site: a named frame attached to a body.
#[derive(Debug, Clone, PartialEq)]
pub struct Site {
    /// Name (may be empty).
    pub name: String,
    /// The body it is attached to.
    pub body: usize,
    /// Pose in the body frame.
    pub local: Pose,
    /// MuJoCo geom type name of its shape (`sphere`, `box`, ...).
    pub shape: String,
    /// Size as written (up to 3 numbers).
    pub size: Vec<f64>,
}

/// Geom types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeomType {
    /// Infinite plane.
    Plane,
    /// Height field (pose as written).
    Hfield,
    /// Sphere (size: radius).
    Sphere,
    /// Capsule (size: radius, half length along z).
    Capsule,
    /// Ellipsoid (size: three radii).
    Ellipsoid,
    /// Cylinder (size: radius, half length along z).
    Cylinder,
    /// Box (size: three half sizes).
    Box,
    /// Mesh. Its pose is the one written in the file: MuJoCo additionally re-centres mesh geoms on
    /// the mesh's inertial frame, which this reader does not do.
    Mesh,
    /// Signed distance field (pose as written).
    Sdf,
}

/// A geom (collision or visual shape).
#[derive(Debug, Clone, PartialEq)]
pub struct Geom {
    /// Name (may be empty).
    pub name: String,
    /// The body it is attached to.
    pub body: usize,
    /// Type.
    pub kind: GeomType,
    /// Size after `fromto` resolution (up to 3 numbers).
    pub size: Vec<f64>,
    /// Pose in the body frame.
    pub local: Pose,
    /// Collision bits.
    pub contype: u32,
    /// Collision bits.
    pub conaffinity: u32,
}

/// The kinematic tree of an MJCF model.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    pub(crate) name: String,
    pub(crate) bodies: Vec<Body>,
    pub(crate) joints: Vec<Joint>,
    pub(crate) sites: Vec<Site>,
    pub(crate) geoms: Vec<Geom>,
    pub(crate) nq: usize,
    pub(crate) nv: usize,
    /// For each dof: the joint it belongs to.
    pub(crate) dof_joint: Vec<usize>,
    pub(crate) qpos0: Vec<f64>,
    /// `<contact><exclude>` body pairs.
    pub(crate) contact_excludes: Vec<(usize, usize)>,
    /// `<contact><pair>` geom pairs.
    pub(crate) explicit_pairs: Vec<(usize, usize)>,
    /// MuJoCo's parent-child contact filter (`<option><flag filterparent>`, on by default).
    pub(crate) filter_parent: bool,
}

/// A frame the retargeter can track: a body's origin frame or a site.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameRef {
    /// A body (index).
    Body(usize),
    /// A site (index).
    Site(usize),
}

/// World poses of every body and site for one joint vector, plus what the Jacobians need.
#[derive(Debug, Clone, PartialEq)]
pub struct ForwardKinematics {
    bodies: Vec<Pose>,
    sites: Vec<Pose>,
    /// Per joint: its anchor in the world frame.
    joint_anchor: Vec<DVec3>,
    /// Per joint: its axis in the world frame (hinge, slide).
    joint_axis: Vec<DVec3>,
    /// Per joint: the body's orientation right after this joint (the frame of ball / free dofs).
    joint_frame: Vec<DQuat>,
}

impl ForwardKinematics {
    /// World pose of body `id`.
    pub fn body(&self, id: usize) -> Option<Pose> {
        self.bodies.get(id).copied()
    }
    /// World pose of site `id`.
    pub fn site(&self, id: usize) -> Option<Pose> {
        self.sites.get(id).copied()
    }
    /// World pose of a body or site.
    pub fn frame(&self, frame: FrameRef) -> Option<Pose> {
        match frame {
            FrameRef::Body(i) => self.body(i),
            FrameRef::Site(i) => self.site(i),
        }
    }
    /// World poses of all bodies (index 0 = world).
    pub fn bodies(&self) -> &[Pose] {
        &self.bodies
    }
    /// World poses of all sites.
    pub fn sites(&self) -> &[Pose] {
        &self.sites
    }
}

/// Position and rotation Jacobians of a point, each 3 x nv, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Jacobian {
    nv: usize,
    /// d(point world position) / d(qvel): 3 rows of nv.
    pub pos: Vec<f64>,
    /// d(frame angular velocity, world) / d(qvel): 3 rows of nv.
    pub rot: Vec<f64>,
}

impl Jacobian {
    fn zeros(nv: usize) -> Self {
        Jacobian {
            nv,
            pos: vec![0.0; 3 * nv],
            rot: vec![0.0; 3 * nv],
        }
    }
    /// Number of columns.
    pub fn nv(&self) -> usize {
        self.nv
    }
    /// Column `dof` of the position Jacobian.
    pub fn pos_column(&self, dof: usize) -> DVec3 {
        DVec3::new(
            self.pos[dof],
            self.pos[self.nv + dof],
            self.pos[2 * self.nv + dof],
        )
    }
    /// Column `dof` of the rotation Jacobian.
    pub fn rot_column(&self, dof: usize) -> DVec3 {
        DVec3::new(
            self.rot[dof],
            self.rot[self.nv + dof],
            self.rot[2 * self.nv + dof],
        )
    }
    fn set_column(&mut self, dof: usize, p: DVec3, r: DVec3) {
        let nv = self.nv;
        for (k, (pv, rv)) in [(p.x, r.x), (p.y, r.y), (p.z, r.z)].into_iter().enumerate() {
            self.pos[k * nv + dof] = pv;
            self.rot[k * nv + dof] = rv;
        }
    }
}

fn quat_wxyz(q: &[f64]) -> DQuat {
    DQuat::from_xyzw(q[1], q[2], q[3], q[0])
}

impl RobotModel {
    /// The `model` attribute of `<mujoco>` (empty when absent).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// All bodies; index 0 is the world.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }
    /// All joints in qpos order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// All sites.
    pub fn sites(&self) -> &[Site] {
        &self.sites
    }
    /// All geoms.
    pub fn geoms(&self) -> &[Geom] {
        &self.geoms
    }
    /// Length of the joint position vector.
    pub fn nq(&self) -> usize {
        self.nq
    }
    /// Degrees of freedom (Jacobian columns).
    pub fn nv(&self) -> usize {
        self.nv
    }
    /// The joint that owns each dof.
    pub fn dof_joint(&self) -> &[usize] {
        &self.dof_joint
    }
    /// The reference configuration: hinge/slide `ref`, identity ball quaternions, free joints at
    /// their body's pose in the file.
    pub fn qpos0(&self) -> &[f64] {
        &self.qpos0
    }
    /// Index of the body named `name`.
    pub fn body_id(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }
    /// Index of the joint named `name`.
    pub fn joint_id(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }
    /// Index of the geom named `name`.
    pub fn geom_id(&self, name: &str) -> Option<usize> {
        self.geoms.iter().position(|g| g.name == name)
    }
    /// Body pairs of `<contact><exclude>`: MuJoCo never collides their geoms.
    pub fn contact_excludes(&self) -> &[(usize, usize)] {
        &self.contact_excludes
    }
    /// Geom pairs of `<contact><pair>`: MuJoCo collides them whatever the filters say.
    pub fn explicit_pairs(&self) -> &[(usize, usize)] {
        &self.explicit_pairs
    }
    /// Whether MuJoCo's parent-child contact filter is on (`<option><flag filterparent>`).
    pub fn filter_parent(&self) -> bool {
        self.filter_parent
    }
    /// Index of the site named `name`.
    pub fn site_id(&self, name: &str) -> Option<usize> {
        self.sites.iter().position(|s| s.name == name)
    }
    /// A body or a site by name (bodies first; MuJoCo keeps separate namespaces, so a name used
    /// for both is resolved to the body).
    pub fn frame(&self, name: &str) -> Option<FrameRef> {
        self.body_id(name)
            .map(FrameRef::Body)
            .or_else(|| self.site_id(name).map(FrameRef::Site))
    }
    /// The body a frame is attached to.
    pub fn frame_body(&self, frame: FrameRef) -> usize {
        match frame {
            FrameRef::Body(i) => i,
            FrameRef::Site(i) => self.sites.get(i).map_or(0, |s| s.body),
        }
    }
    /// The hinge and slide joints, in qpos order (the robot's actuated joints for presets).
    pub fn scalar_joints(&self) -> impl Iterator<Item = (usize, &Joint)> {
        self.joints
            .iter()
            .enumerate()
            .filter(|(_, j)| matches!(j.kind, JointKind::Hinge | JointKind::Slide))
    }
    /// The free joint of the base, if any (the first joint when it is free).
    pub fn free_joint(&self) -> Option<usize> {
        self.joints.iter().position(|j| j.kind == JointKind::Free)
    }

    fn check_qpos(&self, qpos: &[f64]) -> Result<(), KinematicsError> {
        if qpos.len() != self.nq {
            return Err(KinematicsError::QposLength {
                expected: self.nq,
                got: qpos.len(),
            });
        }
        if let Some((index, &value)) = qpos.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(KinematicsError::NotFinite { index, value });
        }
        Ok(())
    }

    /// World poses of all bodies and sites for `qpos` (length nq), as MuJoCo's `mj_kinematics`
    /// computes them.
    pub fn forward(&self, qpos: &[f64]) -> Result<ForwardKinematics, KinematicsError> {
        self.check_qpos(qpos)?;
        let nj = self.joints.len();
        let mut bodies = vec![Pose::IDENTITY; self.bodies.len()];
        let mut joint_anchor = vec![DVec3::ZERO; nj];
        let mut joint_axis = vec![DVec3::ZERO; nj];
        let mut joint_frame = vec![DQuat::IDENTITY; nj];
        for (b, body) in self.bodies.iter().enumerate().skip(1) {
            let first_free = body
                .joints
                .first()
                .is_some_and(|&j| self.joints[j].kind == JointKind::Free);
            let (mut pos, mut rot) = if first_free {
                // A free joint replaces the body's own offset with its qpos (world frame).
                let j = body.joints[0];
                let a = self.joints[j].qpos_adr;
                let q = quat_wxyz(&qpos[a + 3..a + 7]);
                if q.length_squared() < 1e-20 {
                    return Err(KinematicsError::ZeroQuaternion {
                        joint: self.joints[j].name.clone(),
                        index: a + 3,
                    });
                }
                let p = DVec3::new(qpos[a], qpos[a + 1], qpos[a + 2]);
                joint_anchor[j] = p;
                joint_frame[j] = q.normalize();
                (p, q.normalize())
            } else {
                let parent = &bodies[body.parent];
                (
                    parent.pos + parent.rot * body.pos,
                    (parent.rot * body.quat).normalize(),
                )
            };
            for &j in body.joints.iter().skip(usize::from(first_free)) {
                let joint = &self.joints[j];
                let a = joint.qpos_adr;
                let axis = rot * joint.axis;
                let anchor = pos + rot * joint.pos;
                joint_axis[j] = axis;
                joint_anchor[j] = anchor;
                match joint.kind {
                    JointKind::Slide => pos += axis * (qpos[a] - joint.reference),
                    JointKind::Hinge => {
                        let local = DQuat::from_axis_angle(joint.axis, qpos[a] - joint.reference);
                        rot = (rot * local).normalize();
                        pos = anchor - rot * joint.pos;
                    }
                    JointKind::Ball => {
                        let q = quat_wxyz(&qpos[a..a + 4]);
                        if q.length_squared() < 1e-20 {
                            return Err(KinematicsError::ZeroQuaternion {
                                joint: joint.name.clone(),
                                index: a,
                            });
                        }
                        rot = (rot * q.normalize()).normalize();
                        pos = anchor - rot * joint.pos;
                    }
                    // The reader only accepts a free joint as a body's only joint.
                    JointKind::Free => {}
                }
                joint_frame[j] = rot;
            }
            bodies[b] = Pose { pos, rot };
        }
        let sites = self
            .sites
            .iter()
            .map(|s| bodies[s.body].mul(&s.local))
            .collect();
        Ok(ForwardKinematics {
            bodies,
            sites,
            joint_anchor,
            joint_axis,
            joint_frame,
        })
    }

    /// Jacobians of the world point `point` rigidly attached to body `body`, the rotation
    /// Jacobian being that of the body's frame.
    pub fn jacobian_point(
        &self,
        fk: &ForwardKinematics,
        body: usize,
        point: DVec3,
    ) -> Result<Jacobian, KinematicsError> {
        if body >= self.bodies.len() {
            return Err(KinematicsError::BadIndex {
                kind: "body",
                index: body,
                count: self.bodies.len(),
            });
        }
        let mut jac = Jacobian::zeros(self.nv);
        let mut b = body;
        while b != 0 {
            for &j in &self.bodies[b].joints {
                let joint = &self.joints[j];
                let d = joint.dof_adr;
                let anchor = fk.joint_anchor[j];
                match joint.kind {
                    JointKind::Hinge => {
                        let axis = fk.joint_axis[j];
                        jac.set_column(d, axis.cross(point - anchor), axis);
                    }
                    JointKind::Slide => jac.set_column(d, fk.joint_axis[j], DVec3::ZERO),
                    JointKind::Ball => {
                        for k in 0..3 {
                            let axis = fk.joint_frame[j] * DVec3::AXES[k];
                            jac.set_column(d + k, axis.cross(point - anchor), axis);
                        }
                    }
                    JointKind::Free => {
                        for k in 0..3 {
                            jac.set_column(d + k, DVec3::AXES[k], DVec3::ZERO);
                            let axis = fk.joint_frame[j] * DVec3::AXES[k];
                            jac.set_column(d + 3 + k, axis.cross(point - anchor), axis);
                        }
                    }
                }
            }
            b = self.bodies[b].parent;
        }
        Ok(jac)
    }

    /// Adds `scale * dir . J(point)` to `out[dof]` for every dof moving body `body` (`out` has nv
    /// entries): one row of the position Jacobian of a point rigidly attached to the body, seen
    /// along `dir`, without building the whole Jacobian (the IK's collision constraints need
    /// only this row).
    pub(crate) fn add_point_velocity_along(
        &self,
        fk: &ForwardKinematics,
        body: usize,
        point: DVec3,
        dir: DVec3,
        scale: f64,
        out: &mut [f64],
    ) {
        let mut b = body;
        while b != 0 && b < self.bodies.len() {
            for &j in &self.bodies[b].joints {
                let joint = &self.joints[j];
                let d = joint.dof_adr;
                let arm = point - fk.joint_anchor[j];
                match joint.kind {
                    JointKind::Hinge => {
                        out[d] += scale * dir.dot(fk.joint_axis[j].cross(arm));
                    }
                    JointKind::Slide => out[d] += scale * dir.dot(fk.joint_axis[j]),
                    JointKind::Ball => {
                        for k in 0..3 {
                            let axis = fk.joint_frame[j] * DVec3::AXES[k];
                            out[d + k] += scale * dir.dot(axis.cross(arm));
                        }
                    }
                    JointKind::Free => {
                        for k in 0..3 {
                            out[d + k] += scale * dir[k];
                            let axis = fk.joint_frame[j] * DVec3::AXES[k];
                            out[d + 3 + k] += scale * dir.dot(axis.cross(arm));
                        }
                    }
                }
            }
            b = self.bodies[b].parent;
        }
    }

    /// Jacobians of body `body`'s origin.
    pub fn jacobian_body(
        &self,
        fk: &ForwardKinematics,
        body: usize,
    ) -> Result<Jacobian, KinematicsError> {
        let pose = fk.body(body).ok_or(KinematicsError::BadIndex {
            kind: "body",
            index: body,
            count: self.bodies.len(),
        })?;
        self.jacobian_point(fk, body, pose.pos)
    }

    /// Jacobians of site `site`.
    pub fn jacobian_site(
        &self,
        fk: &ForwardKinematics,
        site: usize,
    ) -> Result<Jacobian, KinematicsError> {
        let pose = fk.site(site).ok_or(KinematicsError::BadIndex {
            kind: "site",
            index: site,
            count: self.sites.len(),
        })?;
        self.jacobian_point(fk, self.sites[site].body, pose.pos)
    }

    /// Jacobians of a body or site frame.
    pub fn jacobian_frame(
        &self,
        fk: &ForwardKinematics,
        frame: FrameRef,
    ) -> Result<Jacobian, KinematicsError> {
        match frame {
            FrameRef::Body(b) => self.jacobian_body(fk, b),
            FrameRef::Site(s) => self.jacobian_site(fk, s),
        }
    }

    /// `qpos` advanced by the velocity `qvel` for time `dt` (MuJoCo's `mj_integratePos`): hinge and
    /// slide add, ball and free quaternions turn by the local angular velocity.
    pub fn integrate(
        &self,
        qpos: &mut [f64],
        qvel: &[f64],
        dt: f64,
    ) -> Result<(), KinematicsError> {
        self.check_qpos(qpos)?;
        if qvel.len() != self.nv {
            return Err(KinematicsError::QposLength {
                expected: self.nv,
                got: qvel.len(),
            });
        }
        for joint in &self.joints {
            let (a, d) = (joint.qpos_adr, joint.dof_adr);
            let turn = |q: &mut [f64], w: DVec3| {
                let cur = quat_wxyz(q);
                let speed = w.length();
                let step = if speed > 0.0 {
                    DQuat::from_axis_angle(w / speed, speed * dt)
                } else {
                    DQuat::IDENTITY
                };
                let n = (cur * step).normalize();
                q.copy_from_slice(&[n.w, n.x, n.y, n.z]);
            };
            match joint.kind {
                JointKind::Hinge | JointKind::Slide => qpos[a] += qvel[d] * dt,
                JointKind::Ball => {
                    turn(
                        &mut qpos[a..a + 4],
                        DVec3::new(qvel[d], qvel[d + 1], qvel[d + 2]),
                    );
                }
                JointKind::Free => {
                    for k in 0..3 {
                        qpos[a + k] += qvel[d + k] * dt;
                    }
                    let w = DVec3::new(qvel[d + 3], qvel[d + 4], qvel[d + 5]);
                    turn(&mut qpos[a + 3..a + 7], w);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A chain with every joint type, offsets, refs and a site off the body origin.
    const CHAIN: &str = r#"<mujoco><compiler angle="radian"/><worldbody>
      <body name="base" pos="0 0 1" quat="0.9 0.1 0.2 0.3"><freejoint/>
        <body name="a" pos="0.1 0.2 0" euler="0.1 0.2 0.3">
          <joint name="h1" axis="0.3 1 0" pos="0.05 0 0.02" ref="0.4"/>
          <joint name="s1" type="slide" axis="1 0 1"/>
          <body name="b" pos="0 0 -0.3">
            <joint name="hb" axis="1 0 0" pos="0 0.01 0"/>
            <joint name="ball" type="ball" pos="0.02 0 0"/>
            <site name="tip" pos="0.05 0.1 -0.2"/>
          </body>
        </body>
      </body></worldbody></mujoco>"#;

    fn qpos(m: &RobotModel) -> Vec<f64> {
        let mut q = m.qpos0().to_vec();
        q[0] = 0.2;
        q[3..7].copy_from_slice(&[0.8, 0.3, -0.2, 0.4]);
        q[7] = 0.9;
        q[8] = -0.05;
        q[9] = 0.7;
        q[10..14].copy_from_slice(&[0.7, 0.2, 0.5, -0.1]);
        q
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let m = RobotModel::from_xml_str(CHAIN, "chain.xml").unwrap();
        assert_eq!((m.nq(), m.nv()), (14, 12));
        let q = qpos(&m);
        let fk = m.forward(&q).unwrap();
        let site = m.site_id("tip").unwrap();
        let body = m.body_id("b").unwrap();
        let jac_s = m.jacobian_site(&fk, site).unwrap();
        let jac_b = m.jacobian_body(&fk, body).unwrap();
        let eps = 1e-6;
        for dof in 0..m.nv() {
            let mut dv = vec![0.0; m.nv()];
            dv[dof] = 1.0;
            let (mut qp, mut qm) = (q.clone(), q.clone());
            m.integrate(&mut qp, &dv, eps).unwrap();
            m.integrate(&mut qm, &dv, -eps).unwrap();
            let (fp, fm) = (m.forward(&qp).unwrap(), m.forward(&qm).unwrap());
            let dpos = (fp.site(site).unwrap().pos - fm.site(site).unwrap().pos) / (2.0 * eps);
            assert!(
                (dpos - jac_s.pos_column(dof)).length() < 1e-7,
                "site pos dof {dof}: {dpos} vs {}",
                jac_s.pos_column(dof)
            );
            let dpos = (fp.body(body).unwrap().pos - fm.body(body).unwrap().pos) / (2.0 * eps);
            assert!(
                (dpos - jac_b.pos_column(dof)).length() < 1e-7,
                "body pos dof {dof}"
            );
            // Angular velocity: rot_plus * rot_minus^-1 = exp(w * 2 eps) in the world frame.
            let dr = fp.body(body).unwrap().rot * fm.body(body).unwrap().rot.inverse();
            let w = dr.to_scaled_axis() / (2.0 * eps);
            assert!((w - jac_b.rot_column(dof)).length() < 1e-7, "rot dof {dof}");
            assert!(
                (w - jac_s.rot_column(dof)).length() < 1e-7,
                "site rot dof {dof}"
            );
        }
    }

    #[test]
    fn hinge_ref_is_the_zero_of_the_rotation() {
        let m = RobotModel::from_xml_str(CHAIN, "chain.xml").unwrap();
        let fk0 = m.forward(m.qpos0()).unwrap();
        let a = m.body_id("a").unwrap();
        // At qpos0 (h1 = ref = 0.4) body a sits exactly at its written offset.
        let base = fk0.body(1).unwrap();
        assert!(
            (fk0.body(a).unwrap().pos - base.transform_point(DVec3::new(0.1, 0.2, 0.0))).length()
                < 1e-12
        );
    }

    #[test]
    fn bad_joint_vectors_are_errors() {
        let m = RobotModel::from_xml_str(CHAIN, "chain.xml").unwrap();
        assert!(matches!(
            m.forward(&[0.0; 3]),
            Err(KinematicsError::QposLength {
                expected: 14,
                got: 3
            })
        ));
        let mut q = m.qpos0().to_vec();
        q[8] = f64::NAN;
        assert!(matches!(
            m.forward(&q),
            Err(KinematicsError::NotFinite { index: 8, .. })
        ));
        let mut q = m.qpos0().to_vec();
        q[10..14].copy_from_slice(&[0.0; 4]);
        assert!(matches!(
            m.forward(&q),
            Err(KinematicsError::ZeroQuaternion { index: 10, .. })
        ));
        let fk = m.forward(m.qpos0()).unwrap();
        assert!(m.jacobian_body(&fk, 99).is_err());
    }
}
