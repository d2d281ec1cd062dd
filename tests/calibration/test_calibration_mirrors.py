"""`calibrate mirrors` end to end: a board seen directly and in two planar mirrors."""

import json

import cv2
import mrcal
import numpy as np
import pytest
import yaml

from calibration.models import cam_from_world_of, load_model
from reflectance6d.cli import main
from rig.sim.board_render import PlanarMirror, render_board


def _mirror_towards(M, B, size=(0.1, 0.1)):
    """A mirror at M (camera frame) that reflects the camera's ray towards B."""
    M, B = np.asarray(M, float), np.asarray(B, float)
    rin = M / np.linalg.norm(M)
    rout = (B - M) / np.linalg.norm(B - M)
    n = rout - rin
    return PlanarMirror(M, n / np.linalg.norm(n), [0, 1, 0], size)


@pytest.fixture(scope="module")
def scene(sim):
    """A wide 640x480 camera (f = 375 px) sees a coarse board in the middle and in mirrors left and right."""
    from calibration.boards import BoardSpec, save_board
    from calibration.models import save_model

    board = BoardSpec(squares_x=6, squares_y=5, square_m=0.04, marker_m=0.03, dictionary="DICT_4X4_50")
    board_file = save_board(sim.root / "coarse_board.yaml", board)
    cam = sim.make_camera(fx=375, fy=375.5, cx=320.8, cy=239.2, dist=(-0.03, 0.01, 0.0004, -0.0003), size=(640, 480))
    cam_file = save_model(sim.root / "wide.cameramodel", cam)
    B = np.array([0.0, 0.0, 0.5])
    mirrors = {"right": _mirror_towards([0.12, 0.0, 0.23], B), "left": _mirror_towards([-0.12, 0.0, 0.23], B)}
    rng = np.random.default_rng(3)
    center = np.array([(board.corners_w - 1) * board.square_m / 2, (board.corners_h - 1) * board.square_m / 2, 0])
    d = sim.root / "mirrors"
    for k in range(6):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(np.radians(rng.uniform(-12, 12, 3)))[0]
        T[:3, 3] = B + rng.uniform(-0.03, 0.03, 3) - T[:3, :3] @ center
        sim.write_png(d / f"i{k}.png", render_board(board, cam, T, mirrors=list(mirrors.values()), settings=sim.render, rng=rng))
    layout = {"direct": [205, 0, 435, 480], "mirrors": {"right": [435, 0, 640, 480], "left": [0, 0, 205, 480]}}
    (d / "layout.yaml").write_text(yaml.safe_dump(layout))
    return d, mirrors, cam, cam_file, board_file


def test_mirror_planes_and_virtual_cameras(sim, scene, tmp_path):
    d, mirrors, cam, cam_file, board_file = scene
    out = tmp_path / "out"
    rc = main(["calibrate", "mirrors", "--board", str(board_file), "--camera", str(cam_file), "--layout", str(d / "layout.yaml"),
               str(d / "i*.png"), "--out-dir", str(out), "--quiet"])
    assert rc == 0
    res = yaml.safe_load((out / "mirrors.yaml").read_text())["mirrors"]
    for name, m in mirrors.items():
        n = np.array(res[name]["normal_in_camera"])
        ang = np.degrees(np.arccos(np.clip(n @ m.normal, -1, 1)))
        assert ang < 0.05, (name, ang)
        assert abs(res[name]["d_m"] - m.d) < 0.5e-3
        assert res[name]["views"] == 6
    # the virtual camera is a proper camera that sees the flipped mirror image
    vm = load_model(out / "right.cameramodel")
    T = cam_from_world_of(vm)
    assert np.linalg.det(T[:3, :3]) > 0.999
    p_world = np.array([[0.01, 0.02, 0.5], [-0.03, 0.0, 0.52]])  # points in the board area (world = camera frame)
    n, dd = mirrors["right"].normal, mirrors["right"].d
    D = np.eye(4)
    D[:3, :3] -= 2 * np.outer(n, n)
    D[:3, 3] = 2 * dd * n
    q_real = mrcal.project(p_world @ D[:3, :3].T + D[:3, 3], *cam.intrinsics())  # seen in the mirror
    q_virtual = mrcal.project(p_world @ T[:3, :3].T + T[:3, 3], *vm.intrinsics())
    assert np.allclose(q_virtual[:, 0], 640 - 1 - q_real[:, 0], atol=0.1)
    assert np.allclose(q_virtual[:, 1], q_real[:, 1], atol=0.1)
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["rms_px"] < 0.3 and rep["direct_views"] == 6 and rep["outliers"] < 20
    assert (out / "report" / "residuals_mirrors.png").stat().st_size > 10_000
    rec = json.loads((out / "calibration.json").read_text())
    assert len(rec["cameras"]) == 3  # the real camera and two virtual ones


def test_mirrors_without_a_direct_view_are_refused(sim, scene, tmp_path, capsys):
    d, _, _, cam_file, board_file = scene
    layout = {"direct": [0, 0, 20, 20], "mirrors": {"right": [435, 0, 640, 480]}}
    (tmp_path / "l.yaml").write_text(yaml.safe_dump(layout))
    rc = main(["calibrate", "mirrors", "--board", str(board_file), "--camera", str(cam_file), "--layout", str(tmp_path / "l.yaml"),
               str(d / "i*.png"), "--out-dir", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    assert "directly" in capsys.readouterr().err
