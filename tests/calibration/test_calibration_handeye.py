"""Hand-eye: degenerate motion sets are refused; `calibrate handeye` end to end from 15 stations."""

import json

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from calibration.handeye import base_from_tcp_ur, check_motion, ur_from_base_from_tcp
from calibration.models import invert, matrix_from_rt, rotation_angle_deg
from reflectance6d.cli import main
from reflectance6d.errors import CalibrationError
from rig.sim.board_render import random_board_poses, render_board

TCP_FROM_CAM = matrix_from_rt(np.array([0.05, -0.08, 0.12, 0.031, -0.052, 0.094]))
BASE_FROM_BOARD = matrix_from_rt(np.array([3.05, 0.02, -0.1, 0.55, -0.12, 0.01]))


def _poses(rotvecs, translations):
    T = np.tile(np.eye(4), (len(rotvecs), 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(rotvecs).as_matrix()
    T[:, :3, 3] = translations
    return T


def test_ur_pose_conversion_round_trips():
    p = np.array([0.4, -0.2, 0.3, 2.9, -0.4, 0.1])
    T = base_from_tcp_ur(p)
    assert np.allclose(T[:3, 3], p[:3]) and np.allclose(Rotation.from_matrix(T[:3, :3]).as_rotvec(), p[3:])
    assert np.allclose(ur_from_base_from_tcp(T), p)


@pytest.mark.parametrize(
    "case, words",
    [
        ("single_axis", ["about one axis only", "perpendicular"]),
        ("planar", ["planar motion"]),
        ("translation", ["only translated"]),
        ("tiny", ["largest rotation between stations is"]),
        ("few", ["at least 5"]),
    ],
)
def test_degenerate_motion_sets_are_refused_with_what_to_add(case, words):
    rng = np.random.default_rng(0)
    n = 12
    base = Rotation.from_rotvec([0.1, 2.8, 0.2]).as_rotvec()
    if case == "single_axis":
        ang = rng.uniform(-0.6, 0.6, n)
        R = [(Rotation.from_rotvec(base) * Rotation.from_rotvec([0, 0, a])).as_rotvec() for a in ang]
        t = rng.uniform(-0.2, 0.2, (n, 3)) + [0.5, 0, 0.4]
    elif case == "planar":
        ang = rng.uniform(-0.6, 0.6, n)
        R = [(Rotation.from_rotvec(base) * Rotation.from_rotvec([0, 0, a])).as_rotvec() for a in ang]
        # translations in the plane perpendicular to the rotation axis (tool z, in the base frame)
        z = Rotation.from_rotvec(base).as_matrix()[:, 2]
        u = np.cross(z, [1, 0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(z, u)
        t = np.outer(rng.uniform(-0.2, 0.2, n), u) + np.outer(rng.uniform(-0.2, 0.2, n), v) + [0.5, 0, 0.4]
    elif case == "translation":
        R = [base] * n
        t = rng.uniform(-0.2, 0.2, (n, 3))
    elif case == "tiny":
        R = [(Rotation.from_rotvec(base) * Rotation.from_rotvec(rng.uniform(-0.03, 0.03, 3))).as_rotvec() for _ in range(n)]
        t = rng.uniform(-0.2, 0.2, (n, 3))
    else:
        R = [(Rotation.from_rotvec(base) * Rotation.from_rotvec(rng.uniform(-0.5, 0.5, 3))).as_rotvec() for _ in range(4)]
        t = rng.uniform(-0.2, 0.2, (4, 3))
    with pytest.raises(CalibrationError) as e:
        check_motion(_poses(np.array(R), t))
    msg = str(e.value)
    for w in words:
        assert w in msg, msg
    if case == "single_axis":
        import re

        # the axis named is the tool z axis (the rotations were about it)
        axis = np.array([float(v) for v in re.search(r"every rotation is about \[([^\]]+)\]", msg).group(1).split(",")])
        assert abs(abs(axis[2]) - 1.0) < 0.01, axis


def test_well_spread_rotations_pass():
    rng = np.random.default_rng(1)
    R = [(Rotation.from_rotvec([0.1, 2.8, 0.2]) * Rotation.from_rotvec(rng.uniform(-0.5, 0.5, 3))).as_rotvec() for _ in range(15)]
    d = check_motion(_poses(np.array(R), rng.uniform(-0.2, 0.2, (15, 3))))
    assert d["axis_spread"] > 0.3 and d["max_rotation_deg"] > 30


@pytest.fixture(scope="module")
def stations(sim):
    """15 well-spread stations: the board in view, the tool tilted about every axis."""
    rng = np.random.default_rng(4)
    poses = random_board_poses(sim.board, sim.camera, 15, rng=rng, distance_m=(0.3, 0.55), tilt_deg=40, roll_deg=30, min_visible=0.7)
    d = sim.root / "handeye"
    rows = ["# image, x, y, z, rx, ry, rz  (getActualTCPPose)"]
    for k, cam_from_board in enumerate(poses):
        base_from_tcp = BASE_FROM_BOARD @ invert(cam_from_board) @ invert(TCP_FROM_CAM)
        sim.write_png(d / f"s{k:02d}.png", render_board(sim.board, sim.camera, cam_from_board, settings=sim.render, rng=rng))
        rows.append(f"s{k:02d}.png, " + ", ".join(f"{v:.9f}" for v in ur_from_base_from_tcp(base_from_tcp)))
    (d / "tcp.csv").write_text("\n".join(rows) + "\n")
    return d


def test_handeye_cli_from_15_stations(sim, stations, tmp_path):
    out = tmp_path / "he"
    rc = main(["calibrate", "handeye", "--board", str(sim.board_file), "--camera", str(sim.camera_file), str(stations / "s*.png"),
               "--robot-poses", str(stations / "tcp.csv"), "--out-dir", str(out), "--quiet"])
    assert rc == 0
    res = yaml.safe_load((out / "handeye.yaml").read_text())
    X, Y = np.array(res["tcp_from_cam"]), np.array(res["base_from_board"])
    assert rotation_angle_deg(X, TCP_FROM_CAM) < 0.1
    assert np.linalg.norm(X[:3, 3] - TCP_FROM_CAM[:3, 3]) < 1e-3
    assert rotation_angle_deg(Y, BASE_FROM_BOARD) < 0.1
    assert np.linalg.norm(Y[:3, 3] - BASE_FROM_BOARD[:3, 3]) < 1e-3
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["stations"] == 15 and rep["rms_px"] < 0.3
    # every station's camera pose (world = base) follows
    st = json.loads((out / "stations" / "s03.calibration.json").read_text())
    C = np.array(st["cameras"][0]["cam_from_world"])
    tcp = np.loadtxt(stations / "tcp.csv", delimiter=",", usecols=range(1, 7))
    truth = invert(base_from_tcp_ur(tcp[3]) @ TCP_FROM_CAM)
    assert rotation_angle_deg(C, truth) < 0.1 and np.linalg.norm(C[:3, 3] - truth[:3, 3]) < 1e-3


def test_handeye_cli_calibrates_intrinsics_when_no_camera_is_given(sim, stations, tmp_path):
    out = tmp_path / "he2"
    rc = main(["calibrate", "handeye", "--board", str(sim.board_file), str(stations), "--robot-poses", str(stations / "tcp.csv"),
               "--out-dir", str(out), "--quiet", "--method", "TSAI", "--world", "board"])
    assert rc == 0
    res = yaml.safe_load((out / "handeye.yaml").read_text())
    X = np.array(res["tcp_from_cam"])
    assert rotation_angle_deg(X, TCP_FROM_CAM) < 0.2 and np.linalg.norm(X[:3, 3] - TCP_FROM_CAM[:3, 3]) < 3e-3
    assert (out / "camera.cameramodel").is_file() and (out / "report" / "uncertainty_camera.png").is_file()


def test_handeye_cli_refuses_a_degenerate_motion_set(sim, stations, tmp_path, capsys):
    # stations rotated about the tool z axis only
    rows = []
    rng = np.random.default_rng(2)
    base = base_from_tcp_ur(np.loadtxt(stations / "tcp.csv", delimiter=",", usecols=range(1, 7))[0])
    for k in range(15):
        T = base @ matrix_from_rt(np.array([0, 0, rng.uniform(-0.7, 0.7), *rng.uniform(-0.05, 0.05, 3)]))
        rows.append(f"s{k:02d}, " + ", ".join(f"{v:.9f}" for v in ur_from_base_from_tcp(T)))
    (tmp_path / "bad.csv").write_text("\n".join(rows) + "\n")
    rc = main(["calibrate", "handeye", "--board", str(sim.board_file), "--camera", str(sim.camera_file), str(stations / "s*.png"),
               "--robot-poses", str(tmp_path / "bad.csv"), "--out-dir", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "rotations about one axis only" in err and "add stations" in err
