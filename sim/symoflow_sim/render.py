"""Offscreen video of a recorded sidecar run: the robot (MuJoCo) and the partner (SMPL-22 stick
figure) side by side, one video frame per 1/fps of sim time.

Entry point: ``python -m symoflow_sim.render --trajectory T.npz --out demo.mp4 [--width 640]
[--height 480] [--fps 30] [--title TEXT]`` (run from ``sim/``), or ``--mcap RUN.mcap`` for a
``symoflow run --record`` recording (``symoflow render RUN.mcap`` runs this): the robot's
measured joint states (``/<robot>/joint_states``) and the partner as the daemon ingested it
(``/symoflow/<robot>/partner``, model frame Y up -> MuJoCo ``(x, y, z) -> (z, x, y)``); the base
stays at the scene's origin (the daemon does not measure it). An ``.gif`` --out writes an
animated GIF through Pillow; anything else goes through imageio-ffmpeg (libx264, yuv420p).
From Python: ``render_trajectory(path_or_dict, out, ...)``.

Headless GL: MuJoCo picks its GL backend from ``MUJOCO_GL`` when it is first imported. Unset,
this module sets it to ``egl`` (Mesa's EGL renders on the CPU without a display: Debian
libegl1 libegl-mesa0 libgbm1 libgl1-mesa-dri; ``MUJOCO_GL=osmesa`` needs libosmesa6). That is
why the assignment below comes before every other import, ``from .robot import ...`` included
(it imports mujoco): import this module before anything else imports mujoco, or set MUJOCO_GL
yourself.

Trajectory ``.npz`` keys:
  robot (0-d str), scene (0-d str, fixed|free), time_s (N,) sim time of each sample,
  qpos (N, nq) the model's qpos, partner (N, 22, 3) SMPL joints in the MuJoCo world frame
  (Z up, metres; all-NaN rows while no partner frame was known), optional
  min_separation_m (N,) (NaN when unknown) and caption (0-d str).
Video frame k shows the latest sample at or before time_s[0] + k / fps.

Exit status 2 on bad input (names the file and key) or when no GL context can be made.
"""

from __future__ import annotations

import os

if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Mapping  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

try:
    import mujoco  # noqa: E402
except Exception as e:  # noqa: BLE001 - e.g. RuntimeError for an invalid MUJOCO_GL
    if __name__ != "__main__":
        raise
    print(f"render: cannot import mujoco with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {e} "
          "(use MUJOCO_GL=egl or MUJOCO_GL=osmesa)", file=sys.stderr)
    sys.exit(2)

from .robot import repo_root, scene_path  # noqa: E402

# SMPL-22 kinematic tree: parent of each joint (0 pelvis, 12 neck, 15 head).
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
# Bones between spine joints (pelvis 0, spine 3, 6, 9, neck 12) and to the hips/collars are torso.
TORSO_JOINTS = {1, 2, 3, 6, 9, 12, 13, 14}
HEAD = 15
LIMB_RADIUS_M = 0.04
TORSO_RADIUS_M = 0.07
HEAD_RADIUS_M = 0.1
PARTNER_RGBA = np.array([0.95, 0.45, 0.1, 1.0], dtype=np.float32)  # orange, unlike both robots
# .gif through Pillow; the others through imageio-ffmpeg (libx264, yuv420p).
VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".gif")
GL_PACKAGES = "libegl1 libegl-mesa0 libgbm1 libgl1-mesa-dri (egl), libosmesa6 (osmesa)"


class BadInput(Exception):
    pass


class RenderError(Exception):
    pass


# Input -------------------------------------------------------------------------------------
def _scalar_str(d: Mapping, key: str, src: str, default: str | None = None) -> str:
    if key not in d:
        if default is not None:
            return default
        raise BadInput(f"{src}: missing key {key!r}")
    v = np.asarray(d[key])
    if v.ndim != 0 and v.size != 1:
        raise BadInput(f"{src}: key {key!r} must be a 0-d string, has shape {v.shape}")
    return str(v.reshape(()).item())


def _array(d: Mapping, key: str, src: str, shape: tuple, optional: bool = False):
    """Float64 array of `key`, checked against `shape` (None = any length)."""
    if key not in d:
        if optional:
            return None
        raise BadInput(f"{src}: missing key {key!r}")
    try:
        a = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise BadInput(f"{src}: key {key!r} is not numeric: {e}") from None
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise BadInput(f"{src}: key {key!r} has shape {a.shape}, want {want}")
    return a


def load_trajectory(path_or_dict) -> tuple[dict, str]:
    """Reads and checks the trajectory (see the module doc); returns (fields, source name)."""
    if isinstance(path_or_dict, Mapping):
        src, raw = "<trajectory dict>", dict(path_or_dict)
    else:
        src = str(path_or_dict)
        if not Path(src).is_file():
            raise BadInput(f"{src}: no such file")
        try:
            with np.load(src, allow_pickle=False) as z:
                raw = {k: z[k] for k in z.files}
        except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
            raise BadInput(f"{src}: not a readable .npz: {e}") from None
    robot = _scalar_str(raw, "robot", src)
    scene = _scalar_str(raw, "scene", src)
    if scene not in ("fixed", "free"):
        raise BadInput(f"{src}: key 'scene' is {scene!r}, want 'fixed' or 'free'")
    robots_dir = repo_root() / "robots"
    known = sorted(p.name for p in robots_dir.iterdir() if (p / "scene.xml").is_file()) if robots_dir.is_dir() else []
    if robot not in known:
        raise BadInput(f"{src}: key 'robot' is {robot!r}, not one of {known} (robots/<robot>/)")
    t = _array(raw, "time_s", src, (None,))
    n = t.shape[0]
    if n == 0:
        raise BadInput(f"{src}: key 'time_s' has no samples (no frames to render)")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise BadInput(f"{src}: key 'time_s' must be finite and non-decreasing")
    qpos = _array(raw, "qpos", src, (n, None))
    if not np.all(np.isfinite(qpos)):
        raise BadInput(f"{src}: key 'qpos' has non-finite values")
    partner = _array(raw, "partner", src, (n, 22, 3))
    sep = _array(raw, "min_separation_m", src, (n,), optional=True)
    caption = _scalar_str(raw, "caption", src, default="")
    return (
        {"robot": robot, "scene": scene, "time_s": t, "qpos": qpos, "partner": partner,
         "min_separation_m": sep, "caption": caption},
        src,
    )


def trajectory_from_mcap(path) -> dict:
    """A `symoflow run --record` recording as trajectory fields (see the module doc). A file
    cut short yields what it holds up to the cut."""
    src = str(path)
    if not Path(src).is_file():
        raise BadInput(f"{src}: no such file")
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    meta = None
    states: list[tuple[float, list[str], list[float]]] = []
    partner: list[tuple[float, np.ndarray]] = []
    raw_states, raw_partner = [], []
    with open(src, "rb") as f:
        try:
            for kind, a, b, c in _records(f):
                if kind == "meta":
                    meta = a
                elif b.endswith("/joint_states"):
                    raw_states.append((a, b, c))
                elif b.endswith("/partner"):
                    raw_partner.append((a, c))
        except BadInput:
            raise
        except Exception as e:  # noqa: BLE001 - a file cut short ends in the reader's error
            if meta is None and not raw_states:
                raise BadInput(f"{src}: not a readable MCAP recording: {e}") from None
    if meta is None:
        raise BadInput(f"{src}: no 'symoflow' metadata (not a `symoflow run --record` file)")
    epoch = int(meta["epoch_ns"])
    robot = meta["robot"]
    scene = "fixed" if meta["config"]["robot"].get("mode", "upper_body") == "upper_body" else "free"
    for log_ns, topic, data in raw_states:
        if topic != f"/{robot}/joint_states":
            continue
        m = store.deserialize_cdr(data, "sensor_msgs/msg/JointState")
        states.append(((log_ns - epoch) / 1e9, list(m.name), [float(x) for x in m.position]))
    for log_ns, data in raw_partner:
        try:
            p = np.asarray(json.loads(data)["positions"], dtype=float)
        except (ValueError, KeyError, TypeError):
            continue
        if p.shape == (22, 3):
            partner.append(((log_ns - epoch) / 1e9, p[:, [2, 0, 1]]))
    if not states:
        raise BadInput(f"{src}: no /{robot}/joint_states messages (nothing to render)")
    try:
        model = mujoco.MjModel.from_xml_path(str(scene_path(robot, scene)))
    except Exception as e:  # noqa: BLE001
        raise BadInput(f"{src}: robot {robot!r} scene {scene!r}: {e}") from None
    adr = {}
    for name in states[0][1]:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            raise BadInput(f"{src}: joint {name!r} of /{robot}/joint_states is not in {robot}'s model")
        adr[name] = int(model.jnt_qposadr[j])
    states.sort(key=lambda s: s[0])
    partner.sort(key=lambda s: s[0])
    t = np.array([s[0] for s in states])
    qpos = np.tile(model.qpos0, (len(states), 1))
    for i, (_, names, pos) in enumerate(states):
        for n, v in zip(names, pos):
            if n in adr and math.isfinite(v):
                qpos[i, adr[n]] = v
    pt = np.array([p[0] for p in partner]) if partner else np.zeros(0)
    people = np.full((len(states), 22, 3), np.nan)
    for i, ti in enumerate(t):
        k = int(np.searchsorted(pt, ti, side="right")) - 1
        if k >= 0:
            people[i] = partner[k][1]
    caption = meta["config"].get("model", {}).get("prompt", "")
    return {"robot": robot, "scene": scene, "time_s": t, "qpos": qpos, "partner": people,
            "caption": caption}


def _records(f):
    """('meta', dict, None, None) for the symoflow metadata, ('msg', log_ns, topic, data) per
    message, in file order (chunks unpacked by the reader)."""
    from mcap.records import Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    channels = {}
    for r in StreamReader(f).records:
        if isinstance(r, Channel):
            channels[r.id] = r.topic
        elif isinstance(r, Metadata) and r.name == "symoflow":
            yield ("meta", json.loads(r.metadata["meta"]), None, None)
        elif isinstance(r, Message):
            yield ("msg", r.log_time, channels.get(r.channel_id, ""), r.data)


# Camera ------------------------------------------------------------------------------------
def _valid_partner(p: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(p[0]))) and int(np.isfinite(p).all(axis=1).sum()) >= 2


def _robot_points(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Corner-ish points of the robot's geoms (every geom not on the world body)."""
    ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    if not ids:
        return data.xpos[1:2].copy() if model.nbody > 1 else np.zeros((1, 3))
    c = data.geom_xpos[ids]
    r = np.minimum(model.geom_rbound[ids], 0.15)[:, None]
    return np.concatenate([c - r, c + r])


def first_partner_frame(traj: dict) -> int:
    """Index of the first sample with the partner's pelvis known (0 if none has)."""
    for i in range(len(traj["time_s"])):
        if _valid_partner(traj["partner"][i]):
            return i
    return 0


def aim_camera(model, data, traj: dict, width: int, height: int) -> mujoco.MjvCamera:
    """Free camera fixed for the whole video, set up from the first frame with a partner."""
    i0 = first_partner_frame(traj)
    valid = _valid_partner(traj["partner"][i0])
    data.qpos[:] = traj["qpos"][i0]
    mujoco.mj_forward(model, data)
    root = data.xpos[1].copy() if model.nbody > 1 else np.zeros(3)
    pts = [_robot_points(model, data)]
    if valid:
        p = traj["partner"][i0]
        pelvis = p[0]
        pts.append(p[np.isfinite(p).all(axis=1)])
        pts.append((p[HEAD] + [0, 0, HEAD_RADIUS_M])[None] if np.all(np.isfinite(p[HEAD])) else pelvis[None])
        across = (pelvis - root)[:2]
    else:
        pelvis = root
        across = np.array([1.0, 0.0])
    pts = np.concatenate(pts)
    if np.linalg.norm(across) < 1e-6:
        across = np.array([1.0, 0.0])
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    mid = 0.5 * (root + pelvis)
    zlo, zhi = float(pts[:, 2].min()), float(pts[:, 2].max())
    # Horizontally the midpoint of robot root and partner pelvis; vertically the middle of what
    # is to be seen (the pelvis-root midpoint would cut the taller one's head off).
    cam.lookat[:] = [mid[0], mid[1], 0.5 * (zlo + zhi)]
    # Look perpendicular to the root->pelvis line, the robot on the left, the partner right.
    az = math.degrees(math.atan2(across[1], across[0])) + 90.0
    cam.azimuth = az
    cam.elevation = -12.0
    # Distance so the bounding box of both fits: half extents along the screen's axes.
    fwd = np.array([math.cos(math.radians(az)), math.sin(math.radians(az))])
    right = np.array([fwd[1], -fwd[0]])
    rel = pts[:, :2] - cam.lookat[:2]
    half_w = float(np.abs(rel @ right).max()) + 0.1
    half_h = 0.5 * (zhi - zlo) + 0.15
    depth = float(np.abs(rel @ fwd).max())
    tan_v = math.tan(math.radians(model.vis.global_.fovy) / 2)
    tan_h = tan_v * width / height
    cam.distance = 1.1 * max(half_w / tan_h, half_h / tan_v) + depth
    return cam


# Drawing -----------------------------------------------------------------------------------
def aim_robot_camera(model, data, traj: dict, width: int, height: int) -> mujoco.MjvCamera:
    """A close-up of the robot alone, from in front of it and 30 degrees to its left (the
    robot faces +x, the partner; the camera stands between them, looking back), fixed for the
    whole video: a small robot's reaction is readable beside a person."""
    i0 = first_partner_frame(traj)
    data.qpos[:] = traj["qpos"][i0]
    mujoco.mj_forward(model, data)
    pts = _robot_points(model, data)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = 0.5 * (lo + hi)
    cam.azimuth = 150.0
    cam.elevation = -10.0
    tan_v = math.tan(math.radians(model.vis.global_.fovy) / 2)
    tan_h = tan_v * width / height
    half = 0.5 * (hi - lo) + 0.05
    cam.distance = 1.15 * max(max(half[0], half[1]) / tan_h, half[2] / tan_v) + float(
        max(half[0], half[1]))
    return cam


def add_partner(scene: mujoco.MjvScene, joints: np.ndarray) -> int:
    """Appends the partner's bones and head as user geoms; returns how many were added."""
    added = 0
    ok = np.isfinite(joints).all(axis=1)
    eye = np.eye(3).flatten()
    for j, par in enumerate(SMPL_PARENTS):
        if par < 0 or not (ok[j] and ok[par]):
            continue
        if np.linalg.norm(joints[j] - joints[par]) < 1e-6:
            continue
        if scene.ngeom >= scene.maxgeom:
            return added
        g = scene.geoms[scene.ngeom]
        radius = TORSO_RADIUS_M if (j in TORSO_JOINTS and par in (0, 3, 6, 9)) else LIMB_RADIUS_M
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), eye, PARTNER_RGBA)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, joints[par], joints[j])
        scene.ngeom += 1
        added += 1
    if ok[HEAD] and scene.ngeom < scene.maxgeom:
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, HEAD_RADIUS_M),
                            joints[HEAD], eye, PARTNER_RGBA)
        scene.ngeom += 1
        added += 1
    return added


def _font(height: int):
    from PIL import ImageFont

    size = max(10, height // 30)
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def overlay(img: np.ndarray, text: str, font) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    dr = ImageDraw.Draw(im)
    x = y = max(4, img.shape[0] // 80)
    box = dr.textbbox((x, y), text, font=font)
    dr.rectangle((box[0] - 3, box[1] - 3, box[2] + 3, box[3] + 3), fill=(0, 0, 0))
    dr.text((x, y), text, fill=(255, 255, 255), font=font)
    return np.asarray(im)


# Output ------------------------------------------------------------------------------------
class _Mp4Writer:
    def __init__(self, out: str, fps: int) -> None:
        import imageio.v2 as iio

        self.w = iio.get_writer(out, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                pixelformat="yuv420p", macro_block_size=2, quality=7,
                                ffmpeg_log_level="error")

    def add(self, frame: np.ndarray) -> None:
        self.w.append_data(frame)

    def close(self) -> None:
        self.w.close()


class _GifWriter:
    def __init__(self, out: str, fps: int) -> None:
        self.out, self.fps, self.frames, self.palette = out, fps, [], None

    def add(self, frame: np.ndarray) -> None:
        from PIL import Image

        im = Image.fromarray(frame)
        if self.palette is None:
            self.palette_from(frame)
        self.frames.append(im.quantize(palette=self.palette, dither=Image.Dither.NONE))

    def palette_from(self, frame: np.ndarray) -> None:
        """One palette for the whole GIF, no dithering: dither noise would change from frame to
        frame and defeat the GIF's LZW compression and frame differencing."""
        from PIL import Image

        self.palette = Image.fromarray(frame).quantize(colors=255, method=Image.Quantize.MEDIANCUT)

    def close(self) -> None:
        if self.frames:
            self.frames[0].save(self.out, save_all=True, append_images=self.frames[1:],
                                duration=round(1000 / self.fps), loop=0)


# Render ------------------------------------------------------------------------------------
def render_trajectory(path_or_dict, out, width: int = 640, height: int = 480, fps: int = 30,
                      title: str | None = None, close_up: bool = False) -> dict:
    """Renders the trajectory (a .npz path or a dict of its keys) to `out` (.mp4 or .gif).
    `close_up`: a second panel to the right, the robot alone from its front (the video is
    then 2 x width wide).

    Returns {"path", "frames", "duration" (s of video), "seconds" (render wall time),
    "fps_render", "width", "height"}. Raises BadInput on bad input, RenderError when no GL
    context can be made.
    """
    traj, src = load_trajectory(path_or_dict)
    if width < 16 or height < 16 or fps < 1:
        raise BadInput(f"width/height must be >= 16 and fps >= 1 (got {width}x{height} at {fps})")
    suffix = Path(out).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise BadInput(f"--out {out}: want one of {', '.join(VIDEO_SUFFIXES)}")
    gif = suffix == ".gif"
    if not gif:  # yuv420p needs even sizes
        width += width % 2
        height += height % 2
    try:
        model = mujoco.MjModel.from_xml_path(str(scene_path(traj["robot"], traj["scene"])))
    except Exception as e:  # noqa: BLE001
        raise BadInput(f"{src}: robot {traj['robot']!r} scene {traj['scene']!r}: {e}") from None
    if traj["qpos"].shape[1] != model.nq:
        raise BadInput(f"{src}: key 'qpos' has shape {traj['qpos'].shape}, want (N, {model.nq}) "
                       f"for {traj['robot']} {traj['scene']}")
    data = mujoco.MjData(model)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as e:  # noqa: BLE001
        raise RenderError(
            f"cannot create an offscreen MuJoCo renderer with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: "
            f"{e}. Install the Debian GL packages {GL_PACKAGES} (scripts/setup-python.sh does), "
            f"or set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        ) from None

    t = traj["time_s"]
    nframes = int(math.floor((t[-1] - t[0]) * fps + 1e-6)) + 1
    cam = aim_camera(model, data, traj, width, height)
    robot_cam = aim_robot_camera(model, data, traj, width, height) if close_up else None
    font = _font(height)
    head = title if title is not None else traj["caption"]
    try:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        writer = _GifWriter(str(out), fps) if gif else _Mp4Writer(str(out), fps)
    except Exception:
        renderer.close()
        raise
    sep = traj["min_separation_m"]

    def frame(i: int) -> np.ndarray:
        data.qpos[:] = traj["qpos"][i]
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, cam)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        add_partner(renderer.scene, traj["partner"][i])
        parts = [f"t = {t[i]:.2f} s"]
        if sep is not None and np.isfinite(sep[i]):
            parts.append(f"separation {sep[i]:.2f} m")
        if head:
            parts.append(head)
        wide = overlay(renderer.render(), "   ".join(parts), font)
        if robot_cam is None:
            return wide
        renderer.update_scene(data, robot_cam)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        near = overlay(renderer.render(), f"{traj['robot']}, close up", font)
        return np.concatenate([wide, near], axis=1)

    t_start = time.monotonic()
    try:
        if gif:  # the GIF's one palette comes from a frame with the partner in it
            writer.palette_from(frame(first_partner_frame(traj)))
        for k in range(nframes):
            i = int(np.searchsorted(t, t[0] + k / fps + 1e-9, side="right")) - 1
            writer.add(frame(i))
    finally:
        writer.close()
        renderer.close()
    seconds = time.monotonic() - t_start
    return {"path": str(out), "frames": nframes, "duration": nframes / fps, "seconds": seconds,
            "fps_render": nframes / seconds if seconds > 0 else float("inf"),
            "width": width * (2 if close_up else 1), "height": height}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m symoflow_sim.render",
                                 description="Offscreen MP4/GIF of a recorded sidecar run.")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--trajectory", help="trajectory .npz (see the module doc)")
    src.add_argument("--mcap", help="a `symoflow run --record` recording")
    ap.add_argument("--out", required=True, help="output .mp4 (libx264) or .gif")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--fps", type=int, default=30)
    ap.add_argument("--title", default=None, help="text on every frame (default: the caption key)")
    ap.add_argument("--close-up", action="store_true",
                    help="a second panel: the robot alone from its front (2 x width wide)")
    a = ap.parse_args(argv)
    try:
        traj = trajectory_from_mcap(a.mcap) if a.mcap else a.trajectory
        r = render_trajectory(traj, a.out, a.width, a.height, a.fps, a.title, a.close_up)
    except BadInput as e:
        print(f"render: {e}", file=sys.stderr)
        return 2
    except RenderError as e:
        print(f"render: {e}", file=sys.stderr)
        return 2
    size = Path(r["path"]).stat().st_size
    print(f"render: wrote {r['path']} ({size / 1e6:.2f} MB): {r['frames']} frames, "
          f"{r['duration']:.2f} s of video at {a.fps} fps, {r['width']}x{r['height']}, "
          f"rendered in {r['seconds']:.1f} s ({r['fps_render']:.1f} frames/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
