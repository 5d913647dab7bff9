"""Reference computation of InterHuman's 262-d two-person features, written from the published
description of InterGen's `process_motion_np` and its two-person relative transform (quaternion
formulation: qbetween / qrot / qmul, as the public code does it), for a parity test of the Rust
codec. Not a copy of the public code.

usage: python intergen_features.py PERSON1.npy PERSON2.npy OUT_PREFIX
writes OUT_PREFIX_1.npy and OUT_PREFIX_2.npy, float64 (T-1, 262).
"""
import sys

import numpy as np

FEET_THRE = 0.001
FID_L, FID_R = [7, 10], [8, 11]
R_HIP, L_HIP = 2, 1


def qmul(q, r):
    w1, x1, y1, z1 = np.moveaxis(q, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(r, -1, 0)
    return np.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ], axis=-1)


def qinv(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def qrot(q, v):
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4), w first."""
    qv = q[..., 1:]
    uv = np.cross(qv, v)
    uuv = np.cross(qv, uv)
    return v + 2.0 * (q[..., :1] * uv + uuv)


def qbetween(a, b):
    """Quaternion rotating unit vector a onto unit vector b, with the opposite case made exact
    (the public code divides by zero there)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    d = float(np.dot(a, b))
    if d < -1.0 + 1e-9:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis = axis / np.linalg.norm(axis)
        return np.array([0.0, *axis])
    q = np.array([1.0 + d, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def process_person(raw):
    positions = raw[:, :66].reshape(-1, 22, 3).astype(np.float64)
    rotations = raw[:, 186:312].astype(np.float64)
    # Z-up -> Y-up: (x, y, z) -> (x, z, -y)
    trans = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    positions = np.einsum("mn,tjn->tjm", trans, positions)
    floor = positions.min(axis=0).min(axis=0)[1]
    positions[:, :, 1] -= floor
    root_xz = positions[0, 0] * np.array([1.0, 0.0, 1.0])
    positions = positions - root_xz
    across = positions[0, R_HIP] - positions[0, L_HIP]
    across = across / np.linalg.norm(across)
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    forward = forward / np.linalg.norm(forward)
    q = qbetween(forward, np.array([0.0, 0.0, 1.0]))
    positions = qrot(np.broadcast_to(q, positions.shape[:-1] + (4,)), positions)

    def contacts(fid, heights):
        d = positions[1:, fid] - positions[:-1, fid]
        sq = (d ** 2).sum(axis=-1)
        h = positions[:-1, fid, 1]
        return ((sq < FEET_THRE) & (h < np.array(heights))).astype(np.float64)

    feet_l = contacts(FID_L, [0.12, 0.05])
    feet_r = contacts(FID_R, [0.12, 0.05])
    vel = (positions[1:] - positions[:-1]).reshape(len(positions) - 1, -1)
    data = np.concatenate([positions[:-1].reshape(len(positions) - 1, -1), vel, rotations[:-1], feet_l, feet_r], axis=-1)
    return data, q, root_xz


def relative_transform(q1, t1, q2, t2, data2):
    r_rel = qmul(q2, qinv(q1))
    angle = np.arctan2(r_rel[2], r_rel[0])
    xz = qrot(q1, t2 - t1)[[0, 2]]
    rot = np.array([np.cos(angle), 0.0, np.sin(angle), 0.0])
    inv = qinv(rot)
    out = data2.copy()
    n = len(out)
    pos = out[:, :66].reshape(n, 22, 3)
    pos = qrot(np.broadcast_to(inv, pos.shape[:-1] + (4,)), pos)
    pos[..., 0] += xz[0]
    pos[..., 2] += xz[1]
    vel = out[:, 66:132].reshape(n, 22, 3)
    vel = qrot(np.broadcast_to(inv, vel.shape[:-1] + (4,)), vel)
    out[:, :66] = pos.reshape(n, -1)
    out[:, 66:132] = vel.reshape(n, -1)
    return out


def main():
    a, b, prefix = sys.argv[1], sys.argv[2], sys.argv[3]
    d1, q1, t1 = process_person(np.load(a))
    d2, q2, t2 = process_person(np.load(b))
    d2 = relative_transform(q1, t1, q2, t2, d2)
    np.save(prefix + "_1.npy", d1)
    np.save(prefix + "_2.npy", d2)


if __name__ == "__main__":
    main()
