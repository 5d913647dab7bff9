//! Rotation conversions: 6D <-> 3x3 matrix <-> quaternion, on glam types.
//!
//! The 6D layout is the one InterHuman stores: the first two **columns** of the rotation matrix,
//! written row-major, `[R00, R01, R10, R11, R20, R21]`. Matrices are recovered by Gram-Schmidt
//! (Zhou et al. 2019), so any non-degenerate 6D vector maps to a proper rotation.

use glam::{Mat3, Quat, Vec3};

/// A 6D rotation in InterHuman's layout `[R00, R01, R10, R11, R20, R21]`.
pub type Rot6 = [f32; 6];

/// The identity rotation in 6D.
pub const ROT6_IDENTITY: Rot6 = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0];

/// Why a 6D vector is not a rotation.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rot6Error {
    #[error("6D rotation has a non-finite value")]
    NonFinite,
    #[error("6D rotation is degenerate (a zero column or two parallel columns)")]
    Degenerate,
}

/// First two columns of `m` in the 6D layout.
pub fn mat3_to_rot6(m: &Mat3) -> Rot6 {
    // glam stores columns: x_axis = column 0.
    [
        m.x_axis.x, m.y_axis.x, m.x_axis.y, m.y_axis.y, m.x_axis.z, m.y_axis.z,
    ]
}

/// Rotation matrix from a 6D vector by Gram-Schmidt.
pub fn rot6_to_mat3(r: &Rot6) -> Result<Mat3, Rot6Error> {
    if r.iter().any(|v| !v.is_finite()) {
        return Err(Rot6Error::NonFinite);
    }
    let c0 = Vec3::new(r[0], r[2], r[4]);
    let c1 = Vec3::new(r[1], r[3], r[5]);
    let n0 = c0.length();
    if n0 < 1e-6 {
        return Err(Rot6Error::Degenerate);
    }
    let b1 = c0 / n0;
    let c1o = c1 - b1 * b1.dot(c1);
    let n1 = c1o.length();
    if n1 < 1e-6 {
        return Err(Rot6Error::Degenerate);
    }
    let b2 = c1o / n1;
    let b3 = b1.cross(b2);
    Ok(Mat3::from_cols(b1, b2, b3))
}

/// Quaternion from a 6D vector.
pub fn rot6_to_quat(r: &Rot6) -> Result<Quat, Rot6Error> {
    rot6_to_mat3(r).map(|m| Quat::from_mat3(&m).normalize())
}

/// 6D vector of a quaternion.
pub fn quat_to_rot6(q: Quat) -> Rot6 {
    mat3_to_rot6(&Mat3::from_quat(q))
}

/// Shortest-arc rotation taking unit direction `from` onto unit direction `to`.
///
/// Unlike a naive half-vector construction it is exact for opposite vectors (a half turn about
/// an axis perpendicular to `from`), which is the case the public InterGen code turns into NaN.
pub fn rotation_between(from: Vec3, to: Vec3) -> Quat {
    let (a, b) = (from.normalize_or_zero(), to.normalize_or_zero());
    if a == Vec3::ZERO || b == Vec3::ZERO {
        return Quat::IDENTITY;
    }
    // Angle by atan2 and axis from the cross product: accurate at every angle, where the
    // half-vector formula loses digits as the vectors approach opposite directions.
    let cross = a.cross(b);
    let angle = cross.length().atan2(a.dot(b));
    let axis = cross
        .try_normalize()
        .unwrap_or_else(|| a.any_orthonormal_vector());
    Quat::from_axis_angle(axis, angle)
}

/// Rotation about +Y (up) by `yaw` radians.
pub fn yaw_quat(yaw_rad: f32) -> Quat {
    Quat::from_rotation_y(yaw_rad)
}

/// Yaw (rotation about +Y) that takes `forward` (projected onto the ground) onto +Z.
///
/// `atan2` keeps this exact at `forward = -Z` (a half turn), where InterGen's quaternion
/// construction divides by zero.
pub fn yaw_to_face_z(forward: Vec3) -> f32 {
    // Heading angle of forward measured from +Z towards +X; rotating by its negative faces +Z.
    -forward.x.atan2(forward.z)
}

/// Mirror a rotation through the body's sagittal plane (x -> -x): `M R M` with `M = diag(-1,1,1)`.
pub fn mirror_quat(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

/// Mirror a 6D rotation through x -> -x (same as [`mirror_quat`] on the matrix).
pub fn mirror_rot6(r: &Rot6) -> Rot6 {
    // M R M negates R01, R02, R10, R20; the 6D holds columns 0 and 1.
    [r[0], -r[1], -r[2], r[3], -r[4], r[5]]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn quat_strategy() -> impl Strategy<Value = Quat> {
        (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)
            .prop_filter("non-zero", |(x, y, z, w)| {
                x * x + y * y + z * z + w * w > 0.05
            })
            .prop_map(|(x, y, z, w)| Quat::from_xyzw(x, y, z, w).normalize())
    }

    fn same_rotation(a: Quat, b: Quat) -> bool {
        a.dot(b).abs() > 1.0 - 1e-5
    }

    proptest! {
        #[test]
        fn quat_rot6_round_trip(q in quat_strategy()) {
            let r = quat_to_rot6(q);
            let back = rot6_to_quat(&r).unwrap();
            prop_assert!(same_rotation(q, back), "{q:?} -> {back:?}");
        }

        #[test]
        fn rot6_layout_is_first_two_columns_row_major(q in quat_strategy()) {
            let m = Mat3::from_quat(q);
            let r = quat_to_rot6(q);
            // Row-major element (i, j) of m is m.col(j)[i].
            let el = |i: usize, j: usize| m.col(j)[i];
            prop_assert_eq!(r, [el(0,0), el(0,1), el(1,0), el(1,1), el(2,0), el(2,1)]);
        }

        #[test]
        fn gram_schmidt_accepts_scaled_and_skewed_input(q in quat_strategy(), s in 0.5f32..3.0, k in -0.5f32..0.5) {
            let m = Mat3::from_quat(q);
            let c0 = m.x_axis * s;
            let c1 = m.y_axis + m.x_axis * k;
            let r = [c0.x, c1.x, c0.y, c1.y, c0.z, c1.z];
            prop_assert!(same_rotation(rot6_to_quat(&r).unwrap(), q));
        }

        #[test]
        fn mirror_matches_matrix_definition(q in quat_strategy(), v in (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)) {
            let v = Vec3::new(v.0, v.1, v.2);
            let flip = |p: Vec3| Vec3::new(-p.x, p.y, p.z);
            let lhs = mirror_quat(q) * v;
            let rhs = flip(q * flip(v));
            prop_assert!((lhs - rhs).length() < 1e-5);
            let r6 = mirror_rot6(&quat_to_rot6(q));
            prop_assert!(same_rotation(rot6_to_quat(&r6).unwrap(), mirror_quat(q)));
        }

        #[test]
        fn rotation_between_maps_from_onto_to(a in (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), b in (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)) {
            let (a, b) = (Vec3::new(a.0, a.1, a.2), Vec3::new(b.0, b.1, b.2));
            prop_assume!(a.length() > 0.1 && b.length() > 0.1);
            let q = rotation_between(a, b);
            prop_assert!((q * a.normalize() - b.normalize()).length() < 1e-4);
        }
    }

    #[test]
    fn degenerate_and_non_finite_6d_are_errors() {
        assert_eq!(rot6_to_mat3(&[0.0; 6]), Err(Rot6Error::Degenerate));
        assert_eq!(
            rot6_to_mat3(&[1.0, 2.0, 0.0, 0.0, 0.0, 0.0]),
            Err(Rot6Error::Degenerate)
        );
        assert_eq!(
            rot6_to_mat3(&[f32::NAN, 0.0, 0.0, 1.0, 0.0, 0.0]),
            Err(Rot6Error::NonFinite)
        );
        assert_eq!(rot6_to_mat3(&ROT6_IDENTITY).unwrap(), Mat3::IDENTITY);
    }

    #[test]
    fn opposite_vectors_are_a_half_turn() {
        let q = rotation_between(Vec3::NEG_Z, Vec3::Z);
        assert!((q * Vec3::NEG_Z - Vec3::Z).length() < 1e-6);
        let yaw = yaw_to_face_z(Vec3::NEG_Z);
        assert!((yaw_quat(yaw) * Vec3::NEG_Z - Vec3::Z).length() < 1e-6);
        let yaw = yaw_to_face_z(Vec3::X);
        assert!((yaw_quat(yaw) * Vec3::X - Vec3::Z).length() < 1e-6);
    }
}
