"""`calibrate projector` end to end: rendered Gray codes on the board, truth compared."""

import json

import mrcal
import numpy as np
import pytest

from calibration.models import cam_from_world_of, load_model, make_model, rotation_angle_deg
from reflectance6d.cli import main
from reflectance6d.images import read_image
from rig.sim.board_render import random_board_poses, render_projected

WP, HP = 400, 300
NPOSES = 10


def _in_view(board, model, T, frac):
    p = board.object_points().reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    if np.any(p[:, 2] <= 0):
        return False
    q = mrcal.project(p, *model.intrinsics())
    w, h = model.imagersize()
    return np.mean((q[:, 0] > 3) & (q[:, 0] < w - 4) & (q[:, 1] > 3) & (q[:, 1] < h - 4)) >= frac


@pytest.fixture(scope="module")
def captured(sim):
    root = sim.root / "projector"
    assert main(["calibrate", "projector", "--projector-size", f"{WP}x{HP}", "--write-patterns", str(root / "patterns")]) == 0
    pats = [read_image(p)[:, :, 0] for p in sorted((root / "patterns").glob("*.png"))]
    assert len(pats) == 2 + 2 * (9 + 9)
    proj = make_model("LENSMODEL_OPENCV8", [520.0, 521.0, 201.3, 270.4, 0.02, -0.01, 0, 0, 0, 0, 0, 0], (WP, HP))
    proj_from_cam = sim.look_at([0.15, -0.03, 0.0], [0.0, 0.06, 0.5])
    rng = np.random.default_rng(7)
    poses = [T for T in random_board_poses(sim.board, sim.camera, 400, rng=rng, distance_m=(0.3, 0.5), tilt_deg=45, min_visible=0.6)
             if _in_view(sim.board, proj, proj_from_cam @ T, 0.6)][:NPOSES]
    assert len(poses) == NPOSES
    for k, T in enumerate(poses):
        imgs = render_projected(sim.board, sim.camera, T, proj, proj_from_cam, pats, settings=sim.render, rng=rng)
        for i, im in enumerate(imgs):
            sim.write_png(root / f"pose{k}" / f"{i:03d}.png", im)
    return root, proj, proj_from_cam


def test_projector_cli_recovers_projector_intrinsics_and_pose(sim, captured, tmp_path):
    root, proj, proj_from_cam = captured
    out = tmp_path / "out"
    poses = sorted(str(p) for p in root.glob("pose*"))
    rc = main(["calibrate", "projector", "--board", str(sim.board_file), "--projector-size", f"{WP}x{HP}", *poses,
               "--out-dir", str(out), "--quiet"])
    assert rc == 0
    pm, cm = load_model(out / "projector.cameramodel"), load_model(out / "camera.cameramodel")
    focal_err = np.abs(pm.intrinsics()[1][:2] / proj.intrinsics()[1][:2] - 1)
    assert focal_err.max() < 2e-3, focal_err
    assert np.abs(cm.intrinsics()[1][:2] / sim.camera.intrinsics()[1][:2] - 1).max() < 2e-3
    # world = camera frame: the projector's extrinsics are proj_from_cam
    est = cam_from_world_of(pm)
    assert rotation_angle_deg(est, proj_from_cam) < 0.2
    assert np.linalg.norm(est[:3, 3] - proj_from_cam[:3, 3]) < 2e-3
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["poses"] == NPOSES and rep["rms_px"]["projector"] < 0.3
    assert all(c["projector_corners"] >= 0.8 * c["camera_corners"] for c in rep["coverage"].values())
    for f in ("residuals_projector.png", "uncertainty_projector.png", "decode_pose0.png"):
        assert (out / "report" / f).stat().st_size > 10_000
    rec = json.loads((out / "calibration.json").read_text())
    assert rec["projector"]["imagersize"] == [WP, HP]


def test_projector_cli_names_a_missing_pattern_image(sim, captured, tmp_path, capsys):
    import shutil

    root, _, _ = captured
    broken = tmp_path / "pose_broken"
    shutil.copytree(root / "pose0", broken)
    (broken / "017.png").unlink()
    rc = main(["calibrate", "projector", "--board", str(sim.board_file), "--projector-size", f"{WP}x{HP}", str(broken),
               "--out-dir", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    assert "lacks pattern image 017" in capsys.readouterr().err
