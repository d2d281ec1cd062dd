"""mrcal camera-array solve at 0.3 px corner noise (mrcal-synthesised observations).

Targets (issue 5): focal within 0.1 %, extrinsic rotation within 0.05°, translation
within 0.5 mm. The data: 3 cameras (LENSMODEL_OPENCV8 truth), a 20 × 14-corner board of
2 cm squares, 50 board poses, Gaussian corner noise σ = 0.3 px, solved with the
default lens model LENSMODEL_OPENCV8.
"""

import mrcal
import numpy as np
import pytest

from calibration.array import calibrate_array
from calibration.boards import BoardSpec
from calibration.intrinsics import IntrinsicsSettings, calibrate_cameras
from calibration.models import cam_from_world_of, make_model, rotation_angle_deg, save_model
from reflectance6d.errors import CalibrationError

W, H = 640, 480


def _truth():
    from scipy.spatial.transform import Rotation

    models = []
    for k in range(3):
        intr = np.array([600 + 20 * k, 601 + 20 * k, 319.5 + 3 * k, 239.5 - 2 * k, -0.1, 0.05, 0.001, -0.0005, 0, 0, 0, 0.0])
        T = np.eye(4)
        T[:3, 3] = [-0.1 * k, 0, 0.005 * k]
        T[:3, :3] = Rotation.from_rotvec([0, 0.05 * k, 0.01 * k]).as_matrix()
        models.append(make_model("LENSMODEL_OPENCV8", intr, (W, H), T))
    return models


def _observations(models, board, nframes, noise_px, seed):
    np.random.seed(seed)  # mrcal.synthesize_board_observations draws from numpy's global generator
    q, _ = mrcal.synthesize_board_observations(
        models, object_width_n=board.corners_w, object_height_n=board.corners_h, object_spacing=board.square_m,
        calobject_warp=None, rt_ref_boardcenter=np.array([0, 0, 0, -0.1, 0, 0.45]),
        rt_ref_boardcenter__noiseradius=np.array([np.radians(45)] * 2 + [np.radians(20)] + [0.15, 0.12, 0.15]),
        Nframes=nframes, which="some-cameras-must-see-half-board",
    )
    rng = np.random.default_rng(seed)
    det = [dict() for _ in models]
    for f in range(q.shape[0]):
        for c in range(q.shape[1]):
            o = np.concatenate([q[f, c] + rng.normal(0, noise_px, q[f, c].shape), np.ones(q.shape[2:4] + (1,))], -1)
            inside = (o[..., 0] >= 0) & (o[..., 0] <= W - 1) & (o[..., 1] >= 0) & (o[..., 1] <= H - 1)
            o[~inside, 2] = -1
            if inside.sum() >= 12:
                det[c][f"f{f:03d}"] = o
    return det


@pytest.fixture(scope="module")
def solved():
    board = BoardSpec(squares_x=21, squares_y=15, square_m=0.02, marker_m=0.015, dictionary="DICT_5X5_250")
    truth = _truth()
    det = _observations(truth, board, 50, 0.3, seed=5)
    cal = calibrate_array(det, [(W, H)] * 3, board, settings=IntrinsicsSettings(outlier_rejection=False), world="cam0")
    return truth, cal


def test_array_meets_the_accuracy_targets_at_03px(solved):
    truth, cal = solved
    assert 0.28 < cal.solve.rms_px < 0.32  # the residual matches the injected noise
    for k in range(3):
        _, intr = cal.model(k).intrinsics()
        _, tin = truth[k].intrinsics()
        focal_err = np.abs(intr[:2] / tin[:2] - 1)
        assert focal_err.max() < 1e-3, (k, focal_err)
        est, ref = cal.cam_from_world(k), cam_from_world_of(truth[k])
        assert rotation_angle_deg(est, ref) < 0.05, (k, rotation_angle_deg(est, ref))
        assert np.linalg.norm(est[:3, 3] - ref[:3, 3]) < 0.5e-3, (k, est[:3, 3] - ref[:3, 3])


def test_saved_model_embeds_the_problem_and_has_uncertainty(solved, tmp_path):
    _, cal = solved
    save_model(tmp_path / "c1.cameramodel", cal.model(1))
    m = mrcal.cameramodel(str(tmp_path / "c1.cameramodel"))
    assert m.optimization_inputs() is not None
    v = mrcal.unproject(np.array([320.0, 240.0]), *m.intrinsics(), normalize=True)
    u = mrcal.projection_uncertainty(v, m, atinfinity=True, what="worstdirection-stdev")
    # 0.3 px noise over ~30k corners: the centre of the image is known to a few hundredths of a pixel
    assert 0.005 < float(u) < 0.1
    # extrinsics are cam_from_world (world = camera 0 here)
    assert np.allclose(cam_from_world_of(m), cal.cam_from_world(1))


def test_too_few_boards_is_refused_naming_the_camera():
    board = BoardSpec(squares_x=11, squares_y=8, square_m=0.03, marker_m=0.022)
    truth = _truth()[:1]
    det = _observations(truth, board, 3, 0.3, seed=1)
    obs = np.array(list(det[0].values()))
    with pytest.raises(CalibrationError, match=r"front has \d usable board views.*at least 5"):
        calibrate_cameras(obs, np.array([(i, 0) for i in range(len(obs))]), [(W, H)], board, names=["front"])
