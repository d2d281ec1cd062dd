"""`calibrate gantry` end to end: the axis model C(p) = C0 + A p from board images."""

import json

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from calibration.models import invert, rotation_angle_deg
from reflectance6d.cli import main
from reflectance6d.errors import CalibrationError
from rig.sim.board_render import render_board

# true gantry: axes scaled by +0.3 %, −0.2 %, +0.1 % and x/y skewed by 0.3°, in the board frame
A_TRUE = Rotation.from_rotvec([0.02, -0.03, 0.01]).as_matrix() @ np.array(
    [[1.003, np.sin(np.radians(0.3)), 0.0], [0.0, 0.998, 0.0], [0.0, 0.0, 1.001]])
R_TRUE = Rotation.from_rotvec([0.05, -0.08, 0.03]).as_matrix()  # board_from_cam rotation


@pytest.fixture(scope="module")
def stations(sim):
    b = sim.board
    center = np.array([(b.corners_w - 1) * b.square_m / 2, (b.corners_h - 1) * b.square_m / 2, 0.0])
    C0 = center + np.array([-0.05, -0.04, -0.45])
    grid = [(x, y, z) for x in (0.0, 0.1) for y in (0.0, 0.08) for z in (0.0, 0.06)] + [(0.05, 0.04, 0.03), (0.1, 0.0, 0.03)]
    rng = np.random.default_rng(8)
    d = sim.root / "gantry"
    rows = ["image,x,y,z"]
    for k, p in enumerate(grid):
        board_from_cam = np.eye(4)
        board_from_cam[:3, :3] = R_TRUE
        board_from_cam[:3, 3] = C0 + A_TRUE @ np.array(p)
        sim.write_png(d / f"g{k:02d}.png", render_board(b, sim.camera, invert(board_from_cam), settings=sim.render, rng=rng))
        rows.append(f"g{k:02d}," + ",".join(f"{v:.6f}" for v in p))
    (d / "axes.csv").write_text("\n".join(rows) + "\n")
    return d, C0, np.array(grid)


def test_gantry_cli_recovers_the_axis_model(sim, stations, tmp_path):
    d, C0, grid = stations
    out = tmp_path / "g"
    rc = main(["calibrate", "gantry", "--board", str(sim.board_file), "--camera", str(sim.camera_file), str(d),
               "--gantry-poses", str(d / "axes.csv"), "--out-dir", str(out), "--quiet"])
    assert rc == 0
    g = yaml.safe_load((out / "gantry.yaml").read_text())
    A, c0, R = np.array(g["A"]), np.array(g["C0_m"]), np.array(g["board_from_cam_rotation"])
    assert np.linalg.norm(c0 - C0) < 1e-3
    assert rotation_angle_deg(R, R_TRUE) < 0.05
    for k in range(3):
        assert abs(np.linalg.norm(A[:, k]) / np.linalg.norm(A_TRUE[:, k]) - 1) < 1e-3  # scale of each axis (truth: 0.1-0.3 % off 1)
        cosang = A[:, k] @ A_TRUE[:, k] / (np.linalg.norm(A[:, k]) * np.linalg.norm(A_TRUE[:, k]))
        assert np.degrees(np.arccos(min(1.0, cosang))) < 0.2
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["rms_px"] < 0.3 and rep["center_fit_rms_mm"] < 1.0
    angles = rep["axis_angles_deg"]  # x-y skew 0.3° is resolved
    assert abs(angles[0] - (90 - 0.3)) < 0.1
    # the pose of every station
    st = json.loads((out / "stations" / "g05.calibration.json").read_text())
    C = np.array(st["cameras"][0]["cam_from_world"])
    truth = np.eye(4)
    truth[:3, :3], truth[:3, 3] = R_TRUE, C0 + A_TRUE @ grid[5]
    truth = invert(truth)
    assert rotation_angle_deg(C, truth) < 0.05 and np.linalg.norm(C[:3, 3] - truth[:3, 3]) < 0.5e-3


def test_gantry_stations_on_a_line_are_refused():
    from calibration.gantry import calibrate_gantry

    P = np.array([[0.0, 0, 0], [0.1, 0.1, 0], [0.2, 0.2, 0], [0.3, 0.3, 0], [0.05, 0.05, 0]])
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate_gantry(P, np.zeros((5, 2, 2, 3)), None, np.zeros((2, 2, 3)))
