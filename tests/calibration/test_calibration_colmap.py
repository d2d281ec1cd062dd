"""`calibrate colmap` end to end: SfM on textured scene images with fixed intrinsics, aligned to mrcal."""

import json

import numpy as np
import pytest

from calibration.models import cam_from_world_of, load_model, rotation_angle_deg, save_model
from reflectance6d.cli import main
from rig.sim.board_render import TexturedPlane, noise_texture, render_planes


def _plane(origin, u, v, size_m, texel_m, rng):
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = u, v, np.cross(u, v), origin
    n = int(size_m / texel_m)
    return T, TexturedPlane(noise_texture((n, n), rng=rng), texel_m, (n / 2, n / 2))


@pytest.fixture(scope="module")
def scene(sim):
    rng = np.random.default_rng(0)
    planes = [
        _plane([0, 0, 1.2], [1, 0, 0], [0, 1, 0], 1.6, 0.0015, rng),      # back wall
        _plane([0, 0.3, 0.8], [1, 0, 0], [0, 0, -1], 1.6, 0.0015, rng),   # floor (y down)
        _plane([-0.5, 0, 0.8], [0, 0, 1], [0, 1, 0], 1.6, 0.0015, rng),   # side wall
        _plane([0.15, 0.1, 0.85], [0.8, 0, 0.6], [0, 1, 0], 0.3, 0.001, rng),  # a tilted panel
    ]
    d = sim.root / "colmap"
    truth = {}
    for k in range(4):
        T = sim.look_at([-0.15 + 0.1 * k, -0.04 * (k % 2), 0.0], [0.0, 0.05, 1.0])
        m = sim.make_camera(fx=450 + 4 * k, fy=451 + 4 * k, cx=257.3 - k, cy=190.6 + k, cam_from_world=T)
        truth[f"cam{k}"] = m
        img = render_planes([(T @ Tw, p) for Tw, p in planes], m, settings=sim.render, rng=rng)
        sim.write_png(d / "images" / f"cam{k}.png", img)
        # what `calibrate array` would give: cam0 and cam3 saw the board; cam1 and cam2 did not (identity pose)
        given = m if k in (0, 3) else sim.make_camera(fx=450 + 4 * k, fy=451 + 4 * k, cx=257.3 - k, cy=190.6 + k)
        save_model(d / "models" / f"cam{k}.cameramodel", given)
    return d, truth


def test_colmap_poses_match_the_truth_for_cameras_that_never_saw_the_board(sim, scene, tmp_path):
    d, truth = scene
    out = tmp_path / "c"
    models = sorted(str(p) for p in (d / "models").glob("*.cameramodel"))
    rc = main(["calibrate", "colmap", str(d / "images"), "--models", *models, "--reference", "cam0", "--reference", "cam3",
               "--out-dir", str(out), "--quiet"])
    assert rc == 0
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["registered"] == 4 and rep["mean_reprojection_px"] < 0.5 and rep["points3d"] > 500
    for k in (1, 2):
        est = cam_from_world_of(load_model(out / f"cam{k}.cameramodel"))
        ref = cam_from_world_of(truth[f"cam{k}"])
        assert rotation_angle_deg(est, ref) < 0.05, k
        assert np.linalg.norm(est[:3, 3] - ref[:3, 3]) < 1e-3, k
    for k in (0, 3):  # agreement with the mrcal poses used as references
        assert rep["agreement"][f"cam{k}"]["rotation_deg"] < 0.05 and rep["agreement"][f"cam{k}"]["center_mm"] < 1.0
    assert "cam1" not in rep["agreement"]  # no mrcal pose to agree with
    assert (out / "report" / "agreement.png").is_file()
    assert json.loads((out / "calibration.json").read_text())["source"]["method"] == "colmap"


def test_colmap_needs_two_references(sim, scene, tmp_path, capsys):
    d, _ = scene
    models = sorted(str(p) for p in (d / "models").glob("*.cameramodel"))
    rc = main(["calibrate", "colmap", str(d / "images" / "cam0.png"), str(d / "images" / "cam1.png"), "--models", *models,
               "--reference", "cam0", "--out-dir", str(tmp_path / "c"), "--quiet"])
    assert rc == 2
    assert "at least 2 reference cameras" in capsys.readouterr().err
