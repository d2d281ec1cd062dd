"""Corner detection on rendered views against the true projection; mirrored views."""

import mrcal
import numpy as np
import pytest

from calibration.detect import DetectSettings, count_corners, detect_corners
from calibration.models import matrix_from_rt
from reflectance6d.errors import CalibrationError
from rig.sim.board_render import render_board


@pytest.fixture(scope="module")
def view(sim):
    T = matrix_from_rt(np.array([0.25, -0.3, 0.08, -0.1, -0.06, 0.42]))
    img = render_board(sim.board, sim.camera, T, settings=sim.render, rng=np.random.default_rng(1))
    truth = mrcal.project(sim.board.object_points() @ T[:3, :3].T + T[:3, 3], *sim.camera.intrinsics())
    return img, truth


def test_detected_corners_match_the_true_projection(sim, view):
    img, truth = view
    obs = detect_corners(img, sim.board)
    ok = obs[..., 2] > 0
    assert ok.sum() >= 0.9 * ok.size
    err = np.linalg.norm(obs[..., :2][ok] - truth[ok], axis=-1)
    assert np.sqrt(np.mean(err**2)) < 0.18, np.sqrt(np.mean(err**2))
    assert err.max() < 0.5
    assert np.all(obs[~ok][..., 2] == -1)


def test_mirrored_view_is_detected_with_true_identities(sim, view):
    img, truth = view
    flipped = np.ascontiguousarray(img[:, ::-1])  # what a planar mirror shows
    assert count_corners(detect_corners(flipped, sim.board)) == 0  # markers are mirror-reversed
    obs = detect_corners(flipped, sim.board, mirrored=True)
    ok = obs[..., 2] > 0
    assert ok.sum() >= 0.9 * ok.size
    expect = truth.copy()
    expect[..., 0] = (sim.W - 1) - expect[..., 0]
    err = np.linalg.norm(obs[..., :2][ok] - expect[ok], axis=-1)
    assert np.sqrt(np.mean(err**2)) < 0.18


def test_roi_restricts_the_search(sim, view):
    img, truth = view
    # a region away from the board finds nothing
    left = int(truth[..., 0].min()) - 2
    assert left > 40
    assert count_corners(detect_corners(img, sim.board, settings=DetectSettings(roi=(0, 0, left, sim.H)))) == 0
    with pytest.raises(CalibrationError, match="roi"):
        detect_corners(img, sim.board, settings=DetectSettings(roi=(0, 0, sim.W + 5, sim.H)))
