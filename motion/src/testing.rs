//! Random valid motions for property tests here and in the crates that build on this one, and
//! where the tests of every crate find the project's venv.

use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};

use crate::motion::{Frame, Motion};
use crate::rng::Rng;
use crate::skeleton::{self, NUM_JOINTS};

/// A random but kinematically valid motion: forward kinematics of smoothly varying random local
/// rotations (up to about 0.6 rad per joint) on the T-pose with bones scaled by +-10%, at 30 fps.
pub fn random_motion(seed: u64, frames: usize) -> Motion {
    let mut rng = Rng::new(seed);
    let mut scale = [1.0f32; NUM_JOINTS];
    for s in scale.iter_mut() {
        *s = rng.range(0.9, 1.1);
    }
    // Keep left and right bones equal so a mirrored motion stays the same body.
    for j in 0..NUM_JOINTS {
        let m = skeleton::MIRROR[j];
        if m < j {
            scale[j] = scale[m];
        }
    }
    random_motion_with(&mut rng, frames, &skeleton::rest_offsets_scaled(&scale))
}

/// A random motion on given rest offsets.
pub fn random_motion_with(rng: &mut Rng, frames: usize, offsets: &[Vec3; NUM_JOINTS]) -> Motion {
    let axis =
        |rng: &mut Rng| Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize_or(Vec3::Y);
    let base: Vec<(Vec3, f32)> = (0..NUM_JOINTS)
        .map(|_| (axis(rng), rng.range(-0.6, 0.6)))
        .collect();
    let drift: Vec<(Vec3, f32)> = (0..NUM_JOINTS)
        .map(|_| (axis(rng), rng.range(-0.05, 0.05)))
        .collect();
    let yaw0 = rng.range(-std::f32::consts::PI, std::f32::consts::PI);
    let root0 = Vec3::new(
        rng.range(-2.0, 2.0),
        rng.range(0.8, 1.0),
        rng.range(-2.0, 2.0),
    );
    let vel = Vec3::new(rng.range(-0.02, 0.02), 0.0, rng.range(-0.02, 0.02));
    let mut out = Vec::with_capacity(frames.max(1));
    for t in 0..frames.max(1) {
        let tf = t as f32;
        let mut rot = [Quat::IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let (a, ang) = base[j];
            let (b, d) = drift[j];
            rot[j] = Quat::from_axis_angle(a, ang) * Quat::from_axis_angle(b, d * tf);
        }
        // Root: mostly upright, with a heading.
        rot[0] = Quat::from_rotation_y(yaw0 + 0.01 * tf)
            * Quat::from_axis_angle(base[0].0, 0.15 * base[0].1);
        out.push(Frame::from_rotations(root0 + vel * tf, rot, offsets));
    }
    // At least one finite frame by construction, so this cannot fail.
    #[allow(clippy::expect_used)]
    Motion::new(30.0, out).expect("random motion is valid")
}

/// The repository root (the parent of this crate's folder).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The project venv's python: `$SYMOFLOW_VENV` (a relative path is taken from the repository
/// root), default `.venv` (what `scripts/setup-python.sh` creates). Callers assert that it
/// exists, with the set-up command in the message.
pub fn venv_python() -> PathBuf {
    let venv =
        std::env::var_os("SYMOFLOW_VENV").map_or_else(|| PathBuf::from(".venv"), PathBuf::from);
    let venv = if venv.is_absolute() {
        venv
    } else {
        repo_root().join(venv)
    };
    venv.join("bin").join("python")
}
