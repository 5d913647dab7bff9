"""The person in the scene (symoflow_sim/partner.py): placement, cue detection, capsules,
broken messages, and a PartnerScene stepped in-process with the op3's MuJoCo model (no zenoh:
fake publisher / session objects stand in where a test needs the messages)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from symoflow_sim import partner as P
from symoflow_sim import partner_pub, sidecar
from symoflow_sim.robot import DynamixelRobot

PARTNERS = Path(__file__).resolve().parents[2] / "daemon" / "configs" / "partners"
HANDSHAKE = PARTNERS / "handshake.npy"
# daemon/configs/partners/SOURCE.txt: each clip's true cue frame.
TRUE_CUES = {"wave": 43, "handshake": 33, "punch": 40}
UP = np.array([0.0, 0.0, 1.0])


def raw(name: str = "handshake") -> np.ndarray:
    return partner_pub.load_positions(PARTNERS / f"{name}.npy")


def facing(p: np.ndarray) -> np.ndarray:
    """Horizontal unit forward of one placed (22, 3) frame: cross(z_up, r_hip - l_hip)."""
    f = np.cross(UP, p[P.R_HIP] - p[P.L_HIP])
    f[2] = 0.0
    return f / np.linalg.norm(f)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, float(np.dot(a, b))))))


# 1. place() ----------------------------------------------------------------------------------

def test_sequence_facing_from_hips_agrees_with_the_feet():
    """The forward convention used below, checked on the raw file independently: the feet
    (10, 11) lie ahead of the ankles (7, 8) along cross(up, r_hip - l_hip)."""
    p = raw()[0]
    f = facing(p)
    for foot, ankle in ((10, 7), (11, 8)):
        d = p[foot] - p[ankle]
        d[2] = 0.0
        assert np.dot(d, f) > 0.03, (foot, np.dot(d, f))


@pytest.mark.parametrize("yaw, want", [(math.pi, (-1.0, 0.0)), (0.0, (1.0, 0.0)),
                                       (math.pi / 2, (0.0, 1.0))])
def test_place_face_robot_puts_the_pelvis_on_the_position_facing_yaw(yaw, want):
    r = raw()
    placed = P.place(r, (1.2, 0.0, 0.0), yaw, True)
    assert placed.shape == r.shape
    p0 = placed[0]
    assert abs(p0[P.PELVIS, 0] - 1.2) < 1e-3 and abs(p0[P.PELVIS, 1]) < 1e-3, p0[P.PELVIS]
    assert 0.8 < p0[P.PELVIS, 2] < 1.1, p0[P.PELVIS]
    assert p0[P.HEAD, 2] > p0[P.PELVIS, 2] + 0.3
    want = np.array([*want, 0.0])
    assert angle_deg(facing(p0), want) < 15.0, (facing(p0), want)
    # The feet are ahead of the ankles along that same direction (an independent check).
    for foot, ankle in ((10, 7), (11, 8)):
        assert np.dot(p0[foot] - p0[ankle], want) > 0.03
    if yaw == math.pi:  # facing the robot at the origin
        to_robot = -p0[P.PELVIS] / np.linalg.norm(p0[P.PELVIS])
        to_robot[2] = 0.0
        assert angle_deg(facing(p0), to_robot / np.linalg.norm(to_robot)) < 15.0


def test_place_is_a_rigid_motion_keeping_heights():
    r = raw()
    placed = P.place(r, (1.2, 0.3, 0.0), math.pi, True)
    # Heights: the raw file is Z up and so is the world; a z offset of 0 keeps them.
    np.testing.assert_allclose(placed[..., 2], r[..., 2], atol=1e-9)
    # Pairwise distances (within and across frames) are kept.
    a, b = r.reshape(-1, 3), placed.reshape(-1, 3)
    idx = np.random.default_rng(0).integers(0, len(a), size=(500, 2))
    da = np.linalg.norm(a[idx[:, 0]] - a[idx[:, 1]], axis=-1)
    db = np.linalg.norm(b[idx[:, 0]] - b[idx[:, 1]], axis=-1)
    np.testing.assert_allclose(db, da, atol=1e-9)
    # A proper rotation (no mirror): the person's left hip stays on its left.
    assert np.dot(np.cross(facing(placed[0]), UP), placed[0][P.R_HIP] - placed[0][P.L_HIP]) > 0


def test_place_without_face_robot_keeps_the_files_own_offsets():
    r = raw()
    pelvis = r[0, P.PELVIS]
    assert np.hypot(pelvis[0], pelvis[1]) > 0.5  # the handshake file is off the origin
    placed = P.place(r, (1.2, 0.0, 0.0), math.pi, False)
    # Z up (x, y, z) -> Y up (x, z, -y) -> robot (z, x, y) is (x, y) -> (-y, x): a quarter
    # turn; yaw pi then gives (y, -x), moved by the position.
    want = np.stack([1.2 + r[..., 1], -r[..., 0], r[..., 2]], axis=-1)
    np.testing.assert_allclose(placed, want, atol=1e-9)
    assert np.hypot(placed[0, P.PELVIS, 0] - 1.2, placed[0, P.PELVIS, 1]) > 0.5
    # And a shift by the position only.
    np.testing.assert_allclose(P.place(r, (0.5, -0.25, 0.1), math.pi, False),
                               want + np.array([-0.7, -0.25, 0.1]), atol=1e-9)


# 2. detect_cue() ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(TRUE_CUES))
def test_detect_cue_is_shortly_after_the_true_cue(name):
    cue = P.detect_cue(raw(name), 0.05)
    assert cue is not None
    # Measured on the bundled files: wave 50 (true 43), handshake 38 (33), punch 43 (40).
    assert 0 <= cue - TRUE_CUES[name] <= 15, (name, cue, TRUE_CUES[name])
    # A larger threshold cannot fire earlier.
    later = P.detect_cue(raw(name), 0.15)
    assert later is None or later >= cue


def test_detect_cue_still_file_and_whole_body_motion_give_none():
    r = raw()
    still = np.repeat(r[:1], 60, axis=0)
    assert P.detect_cue(still, 0.05) is None
    # The whole person walking (every joint shifted alike) is not a cue: relative to the pelvis.
    walk = still + np.linspace(0.0, 2.0, 60)[:, None, None] * np.array([1.0, 0.0, 0.0])
    assert P.detect_cue(walk, 0.05) is None
    # One wrist raised 6 cm at frame 20: the cue is frame 20.
    raised = still.copy()
    raised[20:, P.WRISTS[0], 2] += 0.06
    assert P.detect_cue(raised, 0.05) == 20


# 3. capsules() / segment() --------------------------------------------------------------------

def test_capsules_and_their_segments():
    caps = P.capsules()
    assert len(caps) == 24
    names = [c.name for c in caps]
    assert len(set(names)) == 24
    assert {"left_wrist_hand", "right_wrist_hand", "head", "head_top"} <= set(names)
    p = P.place(raw(), (1.2, 0.0, 0.0), math.pi, True)[0]
    by = {c.name: c for c in caps}
    for w, e in zip(P.WRISTS, P.ELBOWS):
        a, b = P.segment(by[P.JOINT_NAMES[w] + "_hand"], p)
        np.testing.assert_allclose(a, p[w])
        assert abs(np.linalg.norm(b - a) - P.HAND_LENGTH_M) < 1e-9
        forearm = (p[w] - p[e]) / np.linalg.norm(p[w] - p[e])
        np.testing.assert_allclose((b - a) / np.linalg.norm(b - a), forearm, atol=1e-9)
    top, top2 = P.segment(by["head_top"], p)
    np.testing.assert_allclose(top, top2)
    assert top[2] > p[P.HEAD, 2]
    assert abs(np.linalg.norm(top - p[P.HEAD]) - P.HEAD_OFFSET_M) < 1e-9
    # The bones end at their joint and start at its parent.
    a, b = P.segment(by["right_elbow"], p)
    np.testing.assert_allclose(a, p[P.JOINT_NAMES.index("right_shoulder")])
    np.testing.assert_allclose(b, p[P.JOINT_NAMES.index("right_elbow")])


def test_quat_z_to_turns_z_onto_the_direction():
    for d in ([0, 0, 1], [0, 0, -1], [1, 0, 0], [0.3, -0.4, 0.866]):
        d = np.asarray(d, dtype=float) / np.linalg.norm(d)
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, P.quat_z_to(d))
        np.testing.assert_allclose(m.reshape(3, 3)[:, 2], d, atol=1e-9)


# 4. corrupt() ---------------------------------------------------------------------------------

def _strict(_):
    raise ValueError("non-JSON constant")


def test_corrupt_every_kind_is_broken_as_described():
    joints = raw()[10]
    assert P.CORRUPTIONS == ("not_json", "nan_token", "wrong_joint_count", "far_jump")
    bad = P.corrupt("not_json", 7, 12.5, joints)
    with pytest.raises(UnicodeDecodeError):
        bad.decode("utf-8")
    with pytest.raises(ValueError):
        json.loads(bad)

    s = P.corrupt("nan_token", 7, 12.5, joints).decode("utf-8")
    m = json.loads(s)  # Python's json accepts the NaN token
    assert m["seq"] == 7 and m["stamp_s"] == 12.5 and m["up"] == "z"
    assert len(m["joints"]) == 22 and math.isnan(m["joints"][21][0])
    assert sum(math.isnan(v) for j in m["joints"] for v in j) == 1
    with pytest.raises(ValueError):
        json.loads(s, parse_constant=_strict)

    m = json.loads(P.corrupt("wrong_joint_count", 7, 12.5, joints), parse_constant=_strict)
    assert len(m["joints"]) == 21
    np.testing.assert_allclose(m["joints"], joints[:21])

    m = json.loads(P.corrupt("far_jump", 7, 12.5, joints), parse_constant=_strict)
    far = np.asarray(m["joints"])
    assert far.shape == (22, 3)
    np.testing.assert_allclose(far[:21], joints[:21])
    # 5 m along x: an implausible jump of exactly 5 m.
    np.testing.assert_allclose(far[21] - joints[21], [5.0, 0.0, 0.0])
    assert np.linalg.norm(far[21] - joints[21]) >= 5.0
    # The valid message of partner_pub is strict JSON.
    ok = json.loads(partner_pub.message(7, 12.5, "z", joints), parse_constant=_strict)
    assert len(ok["joints"]) == 22


# 5. / 6. A PartnerScene in the op3's scene ------------------------------------------------------

def argv(tmp_path: Path, position: str = "0.35,0,0", *extra: str) -> list[str]:
    return ["--robot", "op3", "--scene", "fixed", "--dynamixel-pty", str(tmp_path / "bus"),
            "--partner-file", str(HANDSHAKE), "--partner-position", position,
            "--trajectory-hz", "30", *extra]


def scene_run(tmp_path: Path, position: str = "0.35,0,0", *extra: str, seconds: float = 3.0,
              gravity: bool = True, before=None):
    args = sidecar.parse_args(argv(tmp_path, position, *extra))
    scene = P.PartnerScene(args)
    robot = DynamixelRobot("op3", "fixed", scene.edit_spec)
    if not gravity:
        robot.model.opt.gravity[:] = 0.0
    scene.bind(robot.model, robot.data)
    robot.stats.observers.append(scene.after_step)
    if before is not None:
        before(scene)
    robot.step(int(round(seconds / robot.model.opt.timestep)))
    return scene, robot, scene.report()


def brute_min_distance(scene, robot) -> float:
    """min over every robot collision geom x every partner geom, with no pre-filter."""
    m, d = robot.model, robot.data
    partner_bodies = {int(m.geom_bodyid[g]) for g in scene.partner_geoms}
    ft = np.zeros(6)
    best = math.inf
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b == 0 or b in partner_bodies or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
            continue
        for pg in scene.partner_geoms:
            best = min(best, mujoco.mj_geomDistance(m, d, g, int(pg), 10.0, ft))
    return best


def test_scene_frames_capsules_separation_and_trajectory(tmp_path):
    scene, robot, rep = scene_run(tmp_path, "0.35,0,0",
                                  "--allowed-contact", "r_el_link:right_wrist", gravity=False)
    t = float(robot.data.time)
    assert abs(t - 3.0) < 1e-6
    # Frames: start 1.0 s, 30 fps -> frames 0..60 shown by t = 3.0.
    assert rep["start_s"] == 1.0 and rep["fps"] == 30.0
    assert rep["frames_shown"] == math.floor((t - 1.0) * 30.0 + 1e-6) + 1 == 61
    assert rep["file_finished"] is False and rep["frames_in_file"] == 133
    assert rep["published"] == 0 and rep["key"] is None  # no publisher
    # The capsules are on the person (frame 60), none parked.
    mocap = robot.data.mocap_pos[scene.mocap]
    assert np.all(mocap[:, 2] > -1.0), mocap[:, 2]
    p = scene.placed[60]
    for c, mid in zip(scene.caps, scene.mocap):
        a, b = P.segment(c, p)
        np.testing.assert_allclose(robot.data.mocap_pos[mid], 0.5 * (a + b), atol=1e-9)
    g = mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_GEOM, "partner/right_elbow")
    a, b = P.segment(scene.caps[[c.name for c in scene.caps].index("right_elbow")], p)
    np.testing.assert_allclose(robot.data.geom_xpos[g], 0.5 * (a + b), atol=1e-6)
    axis = robot.data.geom_xmat[g].reshape(3, 3)[:, 2]
    assert abs(abs(np.dot(axis, (b - a) / np.linalg.norm(b - a))) - 1.0) < 1e-6
    assert abs(robot.model.geom_size[g][1] - 0.5 * np.linalg.norm(b - a)) < 1e-6
    assert robot.model.geom_contype[g] == 0 and robot.model.geom_conaffinity[g] == 0
    # Separation samples at ~30 Hz from the start on.
    sep = rep["separation"]
    series = np.array(sep["series"])
    assert sep["series_hz"] == 30.0
    assert 55 <= len(series) <= 62, len(series)
    assert series[0, 0] >= 1.0 - 1e-9
    dt = np.diff(series[:, 0])
    assert abs(dt.mean() - 1 / 30) < 2e-3 and dt.max() < 1 / 30 + 3e-3, dt
    # Placed at 0.35 m the person is close.
    assert sep["min_m"] is not None and 0.0 < sep["min_m"] < 0.3, sep
    assert sep["min_m"] == pytest.approx(series[:, 1].min(), abs=1e-4)
    assert len(sep["min_pair"]) == 2 and sep["min_pair"][1] in {c.name for c in scene.caps}
    assert sep["allowed_contact"] == ["r_el_link:right_wrist"]
    # The measurement (bounding-sphere pre-filter + exact distances) agrees with a brute force.
    assert scene._measure(t) == pytest.approx(brute_min_distance(scene, robot), abs=1e-9)
    assert rep["contacts"] == [] and rep["disallowed_contacts"] == 0
    # A robot that never moves (no gravity, torque off): no reaction onset.
    assert rep["cue_frame"] == P.detect_cue(scene.raw, 0.05) == 38
    assert rep["cue_s"] == pytest.approx(1.0 + 38 / 30)
    assert rep["reaction_onset_s"] is None
    assert rep["reaction_onset_joint"] is None
    assert rep["reaction_latency_s"] is None
    assert rep["robot_motion_in_second_before_cue_rad"] == 0.0
    assert rep["robot_max_motion_after_cue_rad"] == 0.0
    # The trajectory, as symoflow_sim/render.py reads it.
    out = tmp_path / "traj.npz"
    scene.write_trajectory(out, "op3", "fixed")
    assert not list(tmp_path.glob("*.tmp.npz"))
    with np.load(out, allow_pickle=False) as z:
        n = len(z["time_s"])
        assert 88 <= n <= 92, n
        assert z["time_s"].shape == (n,) and np.all(np.diff(z["time_s"]) > 0)
        assert z["qpos"].shape == (n, robot.model.nq)
        assert z["partner"].shape == (n, 22, 3)
        assert z["min_separation_m"].shape == (n,)
        assert str(z["robot"]) == "op3" and str(z["scene"]) == "fixed"
        before = z["time_s"] < 1.0
        assert before.sum() >= 25
        assert np.all(np.isnan(z["partner"][before])) and np.all(np.isnan(z["min_separation_m"][before]))
        assert np.all(np.isfinite(z["partner"][~before]))
        np.testing.assert_allclose(z["partner"][-1], scene.placed[60])
        np.testing.assert_allclose(np.nanmin(z["min_separation_m"]), sep["min_m"], atol=1e-9)
        assert json.loads(str(z["report"]))["frames_shown"] == 61
    from symoflow_sim import render

    traj, _ = render.load_trajectory(out)  # render's own validation accepts it
    assert traj["partner"].shape == (n, 22, 3) and traj["qpos"].shape == (n, robot.model.nq)
    assert render.first_partner_frame(traj) == int(before.sum())


def test_far_placement_is_far(tmp_path):
    scene, robot, rep = scene_run(tmp_path, "3,0,0", gravity=False)
    assert rep["frames_shown"] == 61
    assert brute_min_distance(scene, robot) > 2.0
    sep = rep["separation"]
    # Beyond measured_within_m nothing is measured exactly: no minimum is reported (None),
    # and no finite separation sample -- never a small one.
    assert sep["measured_within_m"] == 1.0
    assert sep["min_m"] is None or sep["min_m"] > 2.0, sep["min_m"]
    assert all(s > 2.0 for _, s in sep["series"])
    out = tmp_path / "far.npz"
    scene.write_trajectory(out, "op3", "fixed")
    with np.load(out) as z:
        started = z["time_s"] >= 1.0
        # Not measured beyond measured_within_m: unknown (NaN) in the file, never small.
        sep_file = z["min_separation_m"][started]
        assert np.all(np.isnan(sep_file) | (sep_file > 2.0))


def test_reaction_onset_is_measured_when_the_robot_moves(tmp_path):
    """Torque off with gravity: the limbs sag, a joint passes the onset threshold after the cue."""
    scene, robot, rep = scene_run(tmp_path, "1.2,0,0", "--cue-frame", "10", seconds=2.5)
    assert rep["cue_frame"] == 10 and rep["cue_source"] == "given"
    assert rep["cue_s"] == pytest.approx(1.0 + 10 / 30)
    assert rep["reaction_onset_s"] is not None and rep["reaction_onset_s"] >= rep["cue_s"]
    assert rep["reaction_latency_s"] == pytest.approx(rep["reaction_onset_s"] - rep["cue_s"])
    assert rep["reaction_onset_joint"] in scene.joint_names
    assert rep["robot_max_motion_after_cue_rad"] > 0.05
    with pytest.raises(partner_pub.PartnerFileError, match="--cue-frame 133"):
        P.PartnerScene(sidecar.parse_args(argv(tmp_path, "1.2,0,0", "--cue-frame", "133")))


def test_contacts_are_listed_by_pair_and_allowed_ones_marked(tmp_path):
    scene, robot, rep = scene_run(tmp_path, "0.15,0,0")
    contacts = rep["contacts"]
    assert contacts, rep["separation"]
    caps = {c.name: c for c in scene.caps}
    for c in contacts:
        assert c["allowed"] is False
        assert c["robot_body"] in scene.robot_geom_body
        assert c["partner"] in caps
        assert c["samples"] > 0 and c["deepest_m"] <= P.CONTACT_M and c["first_s"] >= 1.0
    assert rep["disallowed_contacts"] == sum(c["samples"] for c in contacts) > 0
    assert rep["separation"]["min_m"] <= P.CONTACT_M
    assert rep["separation"]["min_excluding_allowed_m"] == rep["separation"]["min_m"]
    pairs = {(c["robot_body"], c["partner"]) for c in contacts}
    allow = sorted({f"{b}:{P.JOINT_NAMES[caps[p].joint]}" for b, p in pairs})
    extra = [x for spec in allow for x in ("--allowed-contact", spec)]
    scene2, _, rep2 = scene_run(tmp_path, "0.15,0,0", *extra)
    assert {(c["robot_body"], c["partner"]) for c in rep2["contacts"]} == pairs
    assert all(c["allowed"] for c in rep2["contacts"]), rep2["contacts"]
    assert rep2["disallowed_contacts"] == 0
    assert rep2["separation"]["allowed_contact"] == allow
    other = rep2["separation"]["min_excluding_allowed_m"]
    assert other is None or other > P.CONTACT_M
    assert rep2["separation"]["min_m"] == rep["separation"]["min_m"]


def test_deep_overlap_finds_many_disallowed_pairs(tmp_path):
    _, _, rep = scene_run(tmp_path, "0.05,0,0", seconds=2.0)
    assert len(rep["contacts"]) >= 5 and rep["disallowed_contacts"] > 0
    assert rep["separation"]["min_m"] < 0.0  # penetrating


# Fault injection and publishing, with a fake publisher / session -------------------------------

class FakePublisher:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(bytes(payload))


class FakeSession:
    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def put(self, key: str, payload) -> None:
        self.puts.append((key, bytes(payload)))


def test_publishing_corruption_rotation(tmp_path):
    pub = FakePublisher()

    def attach(s):
        s.publisher = pub

    scene, _, rep = scene_run(tmp_path, "1.2,0,0", "--partner-corrupt-every", "5",
                              gravity=False, before=attach)
    assert len(pub.sent) == 61  # frames 0..60, one message each
    # Every 5th (k = 4, 9, ...) is broken, the kinds in turn: 12 broken, 3 of each kind.
    assert rep["corrupted"] == {k: 3 for k in P.CORRUPTIONS}
    assert rep["published"] == 49
    for k, msg in enumerate(pub.sent):
        if k % 5 == 4:
            kind = P.CORRUPTIONS[(k // 5) % 4]
            if kind == "not_json":
                with pytest.raises(UnicodeDecodeError):
                    msg.decode()
            continue
        m = json.loads(msg, parse_constant=_strict)
        assert m["seq"] == k and m["up"] == "z"
        # The raw Z-up file is published (the daemon places it itself).
        np.testing.assert_allclose(m["joints"], scene.raw[k], atol=1e-6)
        assert m["stamp_s"] == pytest.approx(scene.wall0 + 1.0 + k / 30)


def test_stream_stop_withholds_frames_but_the_person_goes_on(tmp_path):
    pub = FakePublisher()

    def attach(s):
        s.publisher = pub

    scene, robot, rep = scene_run(tmp_path, "1.2,0,0", "--partner-stop-at-s", "2.0",
                                  gravity=False, before=attach)
    assert rep["stream_stopped_at_s"] == pytest.approx(2.0)
    assert rep["published"] == len(pub.sent) == 30 and rep["withheld"] == 31
    assert rep["frames_shown"] == 61
    p = scene.placed[60]
    c = scene.caps[0]
    a, b = P.segment(c, p)
    np.testing.assert_allclose(robot.data.mocap_pos[scene.mocap[0]], 0.5 * (a + b), atol=1e-9)


def test_estop_is_pressed_once_at_its_time(tmp_path):
    sess = FakeSession()

    def attach(s):
        s.session = sess

    _, _, rep = scene_run(tmp_path, "1.2,0,0", "--partner-listen", "tcp/127.0.0.1:1",
                          "--estop-at-s", "2.0", gravity=False, before=attach)
    assert sess.puts == [("symoflow/op3/estop", b"pressed")]
    assert 2.0 <= rep["estop_sent_at_s"] < 2.0 + 0.003


def test_hold_last_pose_or_loop(tmp_path):
    scene, robot, rep = scene_run(tmp_path, "1.2,0,0", "--partner-fps", "100", gravity=False)
    assert rep["file_finished"] is True and rep["frames_shown"] == 201
    a, b = P.segment(scene.caps[0], scene.placed[-1])
    np.testing.assert_allclose(robot.data.mocap_pos[scene.mocap[0]], 0.5 * (a + b), atol=1e-9)
    scene, robot, rep = scene_run(tmp_path, "1.2,0,0", "--partner-fps", "100", "--partner-loop",
                                  gravity=False)
    assert rep["file_finished"] is False and rep["frames_shown"] == 201
    a, b = P.segment(scene.caps[0], scene.placed[200 % 133])
    np.testing.assert_allclose(robot.data.mocap_pos[scene.mocap[0]], 0.5 * (a + b), atol=1e-9)


# 7. Argument errors ----------------------------------------------------------------------------

BASE = ["--robot", "op3", "--scene", "fixed", "--dynamixel-pty", "/nonexistent/bus"]
WITH_FILE = BASE + ["--partner-file", str(HANDSHAKE)]


@pytest.mark.parametrize("extra", [
    ["--allowed-contact", "r_el_link:right_wrist"],  # without --partner-file
    ["--record-trajectory", "x.npz"],  # without --partner-file
    ["--partner-file", str(HANDSHAKE), "--partner-position", "1,2"],
    ["--partner-file", str(HANDSHAKE), "--partner-position", "1,2,nan"],
    ["--partner-file", str(HANDSHAKE), "--partner-corrupt-every", "1"],
    ["--partner-file", str(HANDSHAKE), "--estop-at-s", "3"],  # no zenoh session
    ["--partner-file", str(HANDSHAKE), "--trajectory-hz", "0"],
    ["--partner-file", str(HANDSHAKE), "--partner-fps", "-30"],
], ids=lambda x: " ".join(a for a in x if a != str(HANDSHAKE)))
def test_bad_arguments_exit_2(extra, capsys):
    with pytest.raises(SystemExit) as e:
        sidecar.parse_args(BASE + extra)
    assert e.value.code == 2


@pytest.mark.parametrize("extra", [["--estop-at-s", "3"], ["--partner-corrupt-every", "1"],
                                   ["--partner-stop-at-s", "2"]])
def test_partner_only_flags_without_partner_file_are_refused(extra, capsys):
    """BUG (partner.py check_arguments): it returns early when --partner-file is absent, so these
    flags are accepted and silently do nothing (no PartnerScene: no e-stop is ever sent)."""
    try:
        sidecar.parse_args(BASE + extra)
    except SystemExit as e:
        assert e.code == 2
        return
    pytest.fail(f"{' '.join(extra)} without --partner-file was accepted and is silently ignored "
                "(partner.check_arguments returns before checking it when partner_file is None)")


def test_estop_with_a_zenoh_session_is_accepted():
    a = sidecar.parse_args(WITH_FILE + ["--estop-at-s", "3", "--partner-listen", "tcp/127.0.0.1:1"])
    assert a.estop_at_s == 3.0


def test_allowed_contact_errors_name_the_body_or_joint(tmp_path):
    args = sidecar.parse_args(argv(tmp_path, "1.2,0,0", "--allowed-contact", "no_such_link:right_wrist"))
    scene = P.PartnerScene(args)
    robot = DynamixelRobot("op3", "fixed", scene.edit_spec)
    with pytest.raises(ValueError, match="'no_such_link' is not a robot body") as e:
        scene.bind(robot.model, robot.data)
    assert "r_el_link" in str(e.value)  # it lists the bodies there are
    with pytest.raises(ValueError, match="nose"):
        P.PartnerScene(sidecar.parse_args(argv(tmp_path, "1.2,0,0", "--allowed-contact", "r_el_link:nose")))
