"""`calibrate intrinsics` and `calibrate array` end to end on rendered board images."""

import json
import shutil

import cv2
import mrcal
import numpy as np
import pytest

from calibration.models import cam_from_world_of, invert, load_model, rotation_angle_deg
from reflectance6d.cli import main
from rig.sim.board_render import random_board_poses, render_board


def _visible(board, model, T, frac):
    p = board.object_points().reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    if np.any(p[:, 2] <= 0):
        return False
    q = mrcal.project(p, *model.intrinsics())
    w, h = model.imagersize()
    return np.mean((q[:, 0] > 2) & (q[:, 0] < w - 3) & (q[:, 1] > 2) & (q[:, 1] < h - 3)) >= frac


@pytest.fixture(scope="module")
def single(sim):
    rng = np.random.default_rng(11)
    d = sim.root / "intrinsics"
    poses = random_board_poses(sim.board, sim.camera, 18, rng=rng, distance_m=(0.22, 0.45), tilt_deg=45, min_visible=0.5)
    for k, T in enumerate(poses):
        sim.write_png(d / f"v{k:02d}.png", render_board(sim.board, sim.camera, T, settings=sim.render, rng=rng))
    return d


def test_intrinsics_cli_recovers_the_focal_length_and_writes_everything(sim, single, tmp_path):
    out = tmp_path / "out"
    rc = main(["calibrate", "intrinsics", "--board", str(sim.board_file), str(single), "--out-dir", str(out), "--name", "cam0", "--quiet"])
    assert rc == 0
    m = load_model(out / "cam0.cameramodel")
    _, intr = m.intrinsics()
    _, tin = sim.camera.intrinsics()
    assert np.abs(intr[:2] / tin[:2] - 1).max() < 1e-3, intr[:4]
    assert np.abs(intr[2:4] - tin[2:4]).max() < 1.0
    # the problem is embedded: uncertainty works on the file
    v = mrcal.unproject(np.array([256.0, 192.0]), *m.intrinsics(), normalize=True)
    assert float(mrcal.projection_uncertainty(v, m, atinfinity=True, what="worstdirection-stdev")) < 0.2
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["rms_px"] < 0.3
    assert rep["cameras"]["cam0"]["views"] == 18
    for png in ("residuals_cam0.png", "uncertainty_cam0.png"):
        img = cv2.imread(str(out / "report" / png))
        assert img is not None and img.shape[0] > 200
    assert "![uncertainty_cam0]" in (out / "report" / "report.md").read_text()
    rec = json.loads((out / "calibration.json").read_text())
    assert rec["cameras"][0]["lensmodel"] == "LENSMODEL_OPENCV8" and rec["world"] == "cam0"


def test_intrinsics_cli_errors_name_the_offending_image(sim, single, tmp_path, capsys):
    d = tmp_path / "imgs"
    shutil.copytree(single, d)
    sim.write_png(d / "zz_blank.png", np.full((sim.H, sim.W), 0.5))
    argv = ["calibrate", "intrinsics", "--board", str(sim.board_file), str(d), "--out-dir", str(tmp_path / "o"), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "no board corners found in image" in err and "zz_blank.png" in err
    assert main(argv + ["--skip-empty"]) == 0
    (d / "zz_blank.png").unlink()
    small = cv2.resize(cv2.imread(str(d / "v03.png")), (sim.W // 2, sim.H // 2))
    cv2.imwrite(str(d / "v99.png"), small)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "v99.png" in err and "same size" in err
    few = tmp_path / "few"
    few.mkdir()
    for k in range(3):
        shutil.copy(single / f"v{k:02d}.png", few)
    assert main(["calibrate", "intrinsics", "--board", str(sim.board_file), str(few), "--out-dir", str(tmp_path / "o2"), "--quiet"]) == 2
    assert "3 usable board views" in capsys.readouterr().err


@pytest.fixture(scope="module")
def array(sim):
    """Two cameras 0.12 m apart, converging; 14 frames seen by both."""
    rng = np.random.default_rng(21)
    world_from_cam0 = np.eye(4)
    cam1_from_cam0 = sim.look_at([0.12, 0.0, 0.0], [0.0, 0.0, 0.55])
    cams = [sim.camera, sim.make_camera(fx=440, fy=441, cx=250.2, cy=195.1, dist=(-0.06, 0.02, -0.0003, 0.0005))]
    poses = []
    for T in random_board_poses(sim.board, cams[0], 200, rng=rng, distance_m=(0.3, 0.55), tilt_deg=40, min_visible=0.6):
        if _visible(sim.board, cams[1], cam1_from_cam0 @ T, 0.6):
            poses.append(T)
        if len(poses) == 14:
            break
    assert len(poses) == 14
    d = sim.root / "array"
    for k, T in enumerate(poses):
        for name, cam, X in (("left", cams[0], np.eye(4)), ("right", cams[1], cam1_from_cam0)):
            sim.write_png(d / name / f"f{k:02d}.png", render_board(sim.board, cam, X @ T, settings=sim.render, rng=rng))
    return d, cams, cam1_from_cam0, poses, world_from_cam0


def test_array_cli_recovers_extrinsics_in_the_board_world(sim, array, tmp_path):
    d, cams, cam1_from_cam0, poses, _ = array
    out = tmp_path / "arr"
    rc = main(["calibrate", "array", "--board", str(sim.board_file), str(d / "left"), f"right={d / 'right'}", "--out-dir", str(out), "--quiet"])
    assert rc == 0
    left, right = load_model(out / "left.cameramodel"), load_model(out / "right.cameramodel")
    for m, truth in ((left, cams[0]), (right, cams[1])):
        assert np.abs(m.intrinsics()[1][:2] / truth.intrinsics()[1][:2] - 1).max() < 1e-3
    # relative extrinsics
    est = cam_from_world_of(right) @ invert(cam_from_world_of(left))
    assert rotation_angle_deg(est, cam1_from_cam0) < 0.05
    assert np.linalg.norm(est[:3, 3] - cam1_from_cam0[:3, 3]) < 0.5e-3
    # world = the board of the first frame: cam0_from_world is that board pose
    w0 = cam_from_world_of(left)
    assert rotation_angle_deg(w0, poses[0]) < 0.2 and np.linalg.norm(w0[:3, 3] - poses[0][:3, 3]) < 2e-3
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["world"] == "board" and rep["world_frame"] == "f00"
    assert set(rep["cameras"]) == {"left", "right"}
    assert (out / "report" / "uncertainty_right.png").is_file()
    rec = json.loads((out / "calibration.json").read_text())
    assert len(rec["cameras"]) == 2
