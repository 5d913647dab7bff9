//! SMPL-22 [`Motion`] -> BVH text ([`bvh_string`] documents the layout).

use glam::EulerRot;

use crate::motion::{Motion, fit_rotations};
use crate::skeleton::{self, JOINT_NAMES, NUM_JOINTS};

/// Length of the End Site past each leaf joint (m), along the leaf's own bone.
const END_SITE_M: f32 = 0.05;

/// Joints in the order the hierarchy lists them (depth first, children in index order).
fn hierarchy_order() -> Vec<usize> {
    fn visit(j: usize, out: &mut Vec<usize>) {
        out.push(j);
        for c in skeleton::children(j) {
            visit(c, out);
        }
    }
    let mut out = Vec::with_capacity(NUM_JOINTS);
    visit(0, &mut out);
    out
}

/// The motion as BVH text.
///
/// The hierarchy uses the SMPL joint names (so [`super::Preset::Smpl`] and
/// [`super::Preset::Generic`] read it back), OFFSETs are the T-pose directions times the
/// motion's mean bone lengths ([`skeleton::rest_offsets_with_lengths`]), in **metres**, Y up.
/// The root has six channels (`Xposition Yposition Zposition Zrotation Xrotation Yrotation`),
/// every other joint three (`Zrotation Xrotation Yrotation`), each leaf an End Site 5 cm along
/// its bone. Rotations are refitted from the positions with [`fit_rotations`] on that skeleton,
/// so a motion whose bones keep their lengths reads back with the same joint positions (up to
/// the printed 1e-6 m and 1e-6 degrees); a motion whose bones stretch comes back with its mean
/// bone lengths. The stored rotations' twist is not written.
pub fn bvh_string(motion: &Motion) -> String {
    let lengths = motion.bone_length_stats().mean_m;
    let offsets = skeleton::rest_offsets_with_lengths(&lengths);
    let mut out = String::from("HIERARCHY\n");
    write_joint(&mut out, 0, 0, &offsets);
    out.push_str(&format!(
        "MOTION\nFrames: {}\nFrame Time: {:.9}\n",
        motion.len(),
        1.0 / f64::from(motion.fps())
    ));
    let order = hierarchy_order();
    let mut row = Vec::with_capacity(3 + 3 * NUM_JOINTS);
    for frame in motion.frames() {
        let rotations = fit_rotations(&frame.positions, &offsets);
        row.clear();
        let root = frame.positions[0];
        row.extend([root.x, root.y, root.z].map(|v| format!("{v:.6}")));
        for &j in &order {
            // Intrinsic ZXY: R = Rz * Rx * Ry, matching the channel order written above.
            let (z, x, y) = rotations[j].as_dquat().to_euler(EulerRot::ZXY);
            row.extend([z, x, y].map(|a| format!("{:.6}", a.to_degrees())));
        }
        out.push_str(&row.join(" "));
        out.push('\n');
    }
    out
}

fn write_joint(out: &mut String, j: usize, depth: usize, offsets: &[glam::Vec3; NUM_JOINTS]) {
    let pad = "  ".repeat(depth);
    let o = offsets[j];
    if j == 0 {
        out.push_str(&format!("ROOT {}\n{pad}{{\n", JOINT_NAMES[j]));
        out.push_str(&format!("{pad}  OFFSET 0.000000 0.000000 0.000000\n"));
        out.push_str(&format!(
            "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        ));
    } else {
        out.push_str(&format!("{pad}JOINT {}\n{pad}{{\n", JOINT_NAMES[j]));
        out.push_str(&format!("{pad}  OFFSET {:.6} {:.6} {:.6}\n", o.x, o.y, o.z));
        out.push_str(&format!(
            "{pad}  CHANNELS 3 Zrotation Xrotation Yrotation\n"
        ));
    }
    let mut leaf = true;
    for c in skeleton::children(j) {
        leaf = false;
        write_joint(out, c, depth + 1, offsets);
    }
    if leaf {
        let e = o.normalize_or_zero() * END_SITE_M;
        out.push_str(&format!(
            "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {:.6} {:.6} {:.6}\n{pad}  }}\n",
            e.x, e.y, e.z
        ));
    }
    out.push_str(&format!("{pad}}}\n"));
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use glam::{DQuat, DVec3};

    #[test]
    fn glam_zxy_is_intrinsic_z_then_x_then_y() {
        let (a, b, c) = (0.3f64, -1.1, 2.0);
        let q = DQuat::from_euler(EulerRot::ZXY, a, b, c);
        let r = DQuat::from_rotation_z(a) * DQuat::from_rotation_x(b) * DQuat::from_rotation_y(c);
        assert!(q.dot(r).abs() > 1.0 - 1e-12);
        // And the decomposition reproduces the rotation, also close to gimbal lock.
        let near_lock = std::f64::consts::FRAC_PI_2 - 1e-4;
        for b in [0.2, 1.5, near_lock, -near_lock] {
            let q =
                DQuat::from_rotation_z(a) * DQuat::from_rotation_x(b) * DQuat::from_rotation_y(c);
            let (z, x, y) = q.to_euler(EulerRot::ZXY);
            let back =
                DQuat::from_rotation_z(z) * DQuat::from_rotation_x(x) * DQuat::from_rotation_y(y);
            let v = DVec3::new(0.3, 0.5, -0.8);
            assert!((q * v - back * v).length() < 1e-6, "b = {b}");
        }
    }

    #[test]
    fn hierarchy_lists_every_joint_once_parents_first() {
        let order = hierarchy_order();
        assert_eq!(order.len(), NUM_JOINTS);
        for (k, &j) in order.iter().enumerate() {
            if let Some(p) = skeleton::PARENTS[j] {
                assert!(order[..k].contains(&p));
            }
        }
    }
}
