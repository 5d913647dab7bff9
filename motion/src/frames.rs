//! Conversions between world frames; every axis convention change of the project lives here.
//!
//! - Model / [`crate::Motion`] space: Y up (InterHuman after its first processing step, SMPL,
//!   HumanML3D, BVH, DeepMimic).
//! - Raw InterHuman files, robots and MuJoCo: Z up, x forward.

use glam::{Quat, Vec3};

/// InterHuman's Z-up -> Y-up step: `(x, y, z) -> (x, z, -y)`.
pub fn zup_to_yup(p: Vec3) -> Vec3 {
    Vec3::new(p.x, p.z, -p.y)
}

/// Inverse of [`zup_to_yup`]: `(x, y, z) -> (x, -z, y)`.
pub fn yup_to_zup(p: Vec3) -> Vec3 {
    Vec3::new(p.x, -p.z, p.y)
}

/// The rotation that [`zup_to_yup`] applies (-90 degrees about x).
pub fn zup_to_yup_quat() -> Quat {
    Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2)
}

/// Robot / MuJoCo frame (Z up, x forward, y left) from model frame (Y up, z forward, x left).
pub fn model_to_robot(p: Vec3) -> Vec3 {
    Vec3::new(p.z, p.x, p.y)
}

/// Model frame from robot / MuJoCo frame; inverse of [`model_to_robot`].
pub fn robot_to_model(p: Vec3) -> Vec3 {
    Vec3::new(p.y, p.z, p.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_are_inverse_rotations() {
        let p = Vec3::new(0.3, -1.2, 2.5);
        assert_eq!(yup_to_zup(zup_to_yup(p)), p);
        assert!((zup_to_yup_quat() * p - zup_to_yup(p)).length() < 1e-6);
        assert_eq!(robot_to_model(model_to_robot(p)), p);
        // Z-up's up becomes Y-up's up; robot forward (+x) is model forward (+z).
        assert_eq!(zup_to_yup(Vec3::Z), Vec3::Y);
        assert_eq!(robot_to_model(Vec3::X), Vec3::Z);
        assert_eq!(robot_to_model(Vec3::Y), Vec3::X); // robot's left is the body's left
        // Both are proper rotations (determinant +1): cross products are preserved.
        let (a, b) = (Vec3::new(1.0, 2.0, 3.0), Vec3::new(-2.0, 0.5, 1.0));
        assert!(
            (model_to_robot(a.cross(b)) - model_to_robot(a).cross(model_to_robot(b))).length()
                < 1e-5
        );
        assert!((zup_to_yup(a.cross(b)) - zup_to_yup(a).cross(zup_to_yup(b))).length() < 1e-5);
    }
}
