"""Offscreen rendering of a recorded run (`python -m symoflow_sim.render`).

The renders run in child processes: MuJoCo picks its GL backend when it is first imported, and
other test modules of this session import it before this one (without MUJOCO_GL), so only a
fresh interpreter exercises the module's own `MUJOCO_GL=egl` default. The bad-input cases fail
before any GL context is made and call `main([...])` in process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import imageio.v2 as iio
import mujoco
import numpy as np
import pytest
from PIL import Image

from symoflow_sim import render
from symoflow_sim.robot import scene_path

SIM_DIR = Path(__file__).resolve().parents[1]
N = 36  # samples at 30 Hz: 1.2 s
NAN_ROWS = 6  # no partner frame known yet
W, H = 320, 240
TIMEOUT_S = 60

# A person standing 1.2 m in front of the robot (+x), facing it: SMPL-22 joints, Z up.
STICK = np.array([
    [0.00, 0.00, 0.95],   # 0 pelvis
    [0.00, 0.09, 0.88],   # 1 left hip
    [0.00, -0.09, 0.88],  # 2 right hip
    [0.00, 0.00, 1.05],   # 3 spine1
    [0.00, 0.10, 0.50],   # 4 left knee
    [0.00, -0.10, 0.50],  # 5 right knee
    [0.00, 0.00, 1.18],   # 6 spine2
    [0.00, 0.10, 0.08],   # 7 left ankle
    [0.00, -0.10, 0.08],  # 8 right ankle
    [0.00, 0.00, 1.25],   # 9 spine3
    [-0.12, 0.10, 0.02],  # 10 left foot
    [-0.12, -0.10, 0.02],  # 11 right foot
    [0.00, 0.00, 1.45],   # 12 neck
    [0.00, 0.08, 1.38],   # 13 left collar
    [0.00, -0.08, 1.38],  # 14 right collar
    [0.00, 0.00, 1.58],   # 15 head
    [0.00, 0.18, 1.38],   # 16 left shoulder
    [0.00, -0.18, 1.38],  # 17 right shoulder
    [0.00, 0.22, 1.12],   # 18 left elbow
    [0.00, -0.22, 1.12],  # 19 right elbow
    [0.00, 0.24, 0.88],   # 20 left wrist
    [0.00, -0.24, 0.88],  # 21 right wrist
])


def trajectory() -> dict:
    model = mujoco.MjModel.from_xml_path(str(scene_path("op3", "fixed")))
    t = np.arange(N) / 30.0
    partner = np.repeat(STICK[None], N, axis=0) + [1.2, 0.0, 0.0]
    partner[:, 20] += np.stack([-0.3 * np.sin(3 * t), 0 * t, 0.3 * np.sin(3 * t)], axis=1)
    partner[:NAN_ROWS] = np.nan
    sep = np.linspace(1.0, 0.6, N)
    sep[:NAN_ROWS] = np.nan
    return {
        "robot": np.array("op3"),
        "scene": np.array("fixed"),
        "time_s": t,
        "qpos": np.repeat(model.qpos0[None], N, axis=0),
        "partner": partner,
        "min_separation_m": sep,
        "caption": np.array("test run"),
    }


@pytest.fixture(scope="module")
def traj_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("render") / "traj.npz"
    np.savez(p, **trajectory())
    return p


def run_child(args: list[str]) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, *args], cwd=SIM_DIR, capture_output=True, text=True,
                       timeout=TIMEOUT_S)
    assert r.returncode == 0, f"rc {r.returncode}\nstdout: {r.stdout}\nstderr: {r.stderr}"
    return r


def orange(img: np.ndarray) -> np.ndarray:
    """Mask of the partner's colour (render.PARTNER_RGBA, shaded)."""
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (r > 120) & (r > g + 40) & (g > b + 25)


def grey(img: np.ndarray) -> np.ndarray:
    """Mask of the robot's lit grey."""
    f = img.astype(int)
    mx, mn = f.max(axis=2), f.min(axis=2)
    return (mn > 25) & (mx - mn < 12) & (mx < 140)


def test_mp4_frames_size_and_partner_drawn(traj_file, tmp_path):
    out = tmp_path / "demo.mp4"
    r = run_child(["-m", "symoflow_sim.render", "--trajectory", str(traj_file), "--out", str(out),
                   "--width", str(W), "--height", str(H), "--fps", "30", "--title", "unit test"])
    assert str(out) in r.stdout and f"{N} frames" in r.stdout, r.stdout
    reader = iio.get_reader(str(out), format="FFMPEG")
    frames = [f for f in reader]  # not list(reader): its len() is inf for a stream
    reader.close()
    assert len(frames) == N
    assert frames[0].shape == (H, W, 3)
    # The partner stands right of the robot: the right half, below the text line, changes once
    # the partner is known, and shows its colour only then.
    body = slice(H // 8, H)
    right = slice(W // 2, W)
    no_partner = frames[0][body, right].astype(float)
    for k in (NAN_ROWS + 2, N - 1):
        with_partner = frames[k][body, right].astype(float)
        assert np.abs(with_partner - no_partner).mean() > 3.0, k
        assert orange(frames[k][body, right]).sum() > 300, k
    assert orange(frames[0]).sum() < 20
    # The robot (left half, static qpos) is the same with and without the partner.
    left = slice(0, W // 3)
    assert np.abs(frames[N - 1][body, left].astype(float) - frames[0][body, left]).mean() < 3.0
    # ... and it is in the picture: its grey (the floor is blue, the sky black) left of centre.
    assert grey(frames[0][body, : W // 2]).sum() > 150


def test_close_up_adds_a_panel_with_the_robot_large(traj_file, tmp_path):
    out = tmp_path / "split.mp4"
    r = run_child(["-m", "symoflow_sim.render", "--trajectory", str(traj_file), "--out", str(out),
                   "--width", str(W), "--height", str(H), "--close-up"])
    assert f"{2 * W}x{H}" in r.stdout, r.stdout
    reader = iio.get_reader(str(out), format="FFMPEG")
    frames = [f for f in reader]
    reader.close()
    assert len(frames) == N and frames[0].shape == (H, 2 * W, 3)
    body = slice(H // 8, H)
    wide, near = frames[0][body, :W], frames[0][body, W:]
    # The robot fills far more of the close-up than of the wide shot.
    assert grey(near).sum() > 4 * max(grey(wide).sum(), 1), (grey(near).sum(), grey(wide).sum())


def test_gif_through_render_trajectory(tmp_path):
    """The Python API with a dict, in a fresh interpreter that imports render first."""
    src = tmp_path / "traj.npz"
    np.savez(src, **trajectory())
    out = tmp_path / "demo.gif"
    code = (
        "import json, sys, numpy as np\n"
        "from symoflow_sim.render import render_trajectory\n"
        f"d = dict(np.load({str(src)!r}))\n"
        f"r = render_trajectory(d, {str(out)!r}, width=160, height=120, fps=15)\n"
        "print(json.dumps(r))\n"
    )
    r = run_child(["-c", code])
    res = json.loads(r.stdout.strip().splitlines()[-1])
    want = int(np.floor((N - 1) / 30.0 * 15 + 1e-6)) + 1  # one frame per 1/15 s of sim time
    assert res["frames"] == want and res["duration"] == pytest.approx(want / 15)
    assert res["seconds"] > 0
    im = Image.open(out)
    assert im.format == "GIF" and im.size == (160, 120) and im.n_frames == want
    im.seek(want - 1)
    assert orange(np.asarray(im.convert("RGB"))).sum() > 50


def bad(tmp_path: Path, capsys, **change) -> tuple[int, str, Path]:
    d = trajectory()
    for k, v in change.items():
        if v is None:
            del d[k]
        else:
            d[k] = v
    p = tmp_path / "bad.npz"
    np.savez(p, **d)
    try:
        rc = render.main(["--trajectory", str(p), "--out", str(tmp_path / "x.mp4")])
    except SystemExit as e:  # pragma: no cover - main returns, but accept an exit too
        rc = e.code
    return rc, capsys.readouterr().err, p


@pytest.mark.parametrize(
    "change, key",
    [
        ({"partner": None}, "partner"),
        ({"time_s": None}, "time_s"),
        ({"robot": None}, "robot"),
        ({"partner": np.zeros((N, 21, 3))}, "partner"),
        ({"qpos": np.zeros((N, 3))}, "qpos"),
        ({"min_separation_m": np.zeros(N + 1)}, "min_separation_m"),
        ({"robot": np.array("r2d2")}, "robot"),
        ({"scene": np.array("moon")}, "scene"),
        ({"time_s": np.zeros(0), "qpos": np.zeros((0, 26)), "partner": np.zeros((0, 22, 3)),
          "min_separation_m": np.zeros(0)}, "time_s"),
    ],
)
def test_bad_input_exits_2_naming_file_and_key(tmp_path, capsys, change, key):
    rc, err, p = bad(tmp_path, capsys, **change)
    assert rc == 2, err
    assert str(p) in err and repr(key) in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "x.mp4").exists()


def test_missing_file_exits_2(tmp_path, capsys):
    rc = render.main(["--trajectory", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "x.mp4")])
    assert rc == 2
    assert "nope.npz" in capsys.readouterr().err
