"""Hard cases for calibration: near-degenerate inputs must either raise a clear
CalibrationError or give a bounded error.

Synthetic board observations through an ideal pinhole camera (640×480, f = 500 px)
with 0.2 px corner noise; the calibration package's public functions are used as a
user would call them.
"""

import numpy as np
import pytest

from reflectance6d.errors import CalibrationError

mrcal = pytest.importorskip("mrcal")
boards_mod = pytest.importorskip("calibration.boards")
intrinsics = pytest.importorskip("calibration.intrinsics")
models = pytest.importorskip("calibration.models")
mirrors = pytest.importorskip("calibration.mirrors")
handeye = pytest.importorskip("calibration.handeye")

W, H = 640, 480
INTR = np.array([500.0, 500.0, 319.5, 239.5])
OBJ = mrcal.ref_calibration_object(8, 6, 0.03)  # (6, 8, 3) board corners, metres
CTR = OBJ.reshape(-1, 3).mean(axis=0)
BOARD = boards_mod.BoardSpec(kind="chessboard", squares_x=9, squares_y=7, square_m=0.03)
PINHOLE = intrinsics.IntrinsicsSettings(lensmodel="LENSMODEL_PINHOLE", optimize_warp=False)


def observe(cam_from_board, rng, noise_px=0.2):
    """(6, 8, 3) observation grid: projected corners + noise, weight −1 outside the image."""
    p = OBJ.reshape(-1, 3) @ cam_from_board[:3, :3].T + cam_from_board[:3, 3]
    q = mrcal.project(p, "LENSMODEL_PINHOLE", INTR) + rng.normal(0, noise_px, (p.shape[0], 2))
    ok = (p[:, 2] > 0) & (q[:, 0] >= 0) & (q[:, 0] < W) & (q[:, 1] >= 0) & (q[:, 1] < H)
    return np.concatenate([q, np.where(ok, 1.0, -1.0)[:, None]], axis=1).reshape(6, 8, 3)


def pose(rvec, centre):
    """cam_from_board with Rodrigues rotation ``rvec`` and the board centre at ``centre``."""
    T = models.matrix_from_rt(np.array([*rvec, 0.0, 0.0, 0.0]))
    T[:3, 3] = np.asarray(centre, np.float64) - T[:3, :3] @ CTR
    return T


def _cameras(obs, settings=None):
    n = len(obs)
    return intrinsics.calibrate_cameras(np.asarray(obs), np.stack([np.arange(n), np.zeros(n, int)], axis=1),
                                        [(W, H)], BOARD, settings=settings or PINHOLE)


# ----------------------------------------------------------------- few boards


def _tilted_views(n, rng):
    return [observe(pose([0.35 * np.sin(k), 0.35 * np.cos(k), 0.1 * k], [0.02 * k - 0.05, 0.01 * k, 0.55 + 0.05 * k]), rng)
            for k in range(n)]


def test_too_few_boards_raise_a_clear_error():
    rng = np.random.default_rng(0)
    with pytest.raises(CalibrationError, match="3 usable board views.*need at least 5"):
        _cameras(_tilted_views(3, rng))
    # five views, but each shows only 10 corners: none is usable
    views = _tilted_views(5, rng)
    for v in views:
        v[..., 2] = -1.0
        v[0, :5, 2] = v[1, :5, 2] = 1.0
    with pytest.raises(CalibrationError, match="0 usable board views"):
        _cameras(views)


def test_the_fewest_boards_accepted_give_a_bounded_error():
    solve, _ = _cameras(_tilted_views(5, np.random.default_rng(1)))
    fx, fy, cx, cy = solve.optimization_inputs["intrinsics"][0]
    assert solve.rms_px < 0.3  # the corner noise is 0.2 px
    assert abs(fx / 500 - 1) < 0.03 and abs(fy / 500 - 1) < 0.03
    assert abs(cx - 319.5) < 8 and abs(cy - 239.5) < 8


def _fronto_parallel():
    rng = np.random.default_rng(2)
    return [observe(pose([0.0, 0.0, 0.1 * k], [-0.1 + 0.03 * k, -0.08 + 0.01 * k, 0.5 + 0.04 * k]), rng) for k in range(6)]


def test_fronto_parallel_boards_show_their_degeneracy_in_the_uncertainty():
    # boards all parallel to the image plane leave the focal length unobservable; what
    # the user gets must say so: the projection uncertainty the calibration report maps
    report = pytest.importorskip("calibration.report")
    import dataclasses

    solve, _ = _cameras(_fronto_parallel(), dataclasses.replace(PINHOLE, min_tilt_deg=0.0))  # solve it anyway
    _, _, unc = report.uncertainty_grid(solve.model(0))
    tilted, _ = _cameras(_tilted_views(6, np.random.default_rng(2)))
    _, _, unc_ok = report.uncertainty_grid(tilted.model(0))
    assert np.nanmax(unc) > 10 * np.nanmax(unc_ok)


def test_fronto_parallel_boards_are_refused_or_bounded():
    # (six fronto-parallel boards used to be accepted silently: focal 1448 px for 500 px)
    try:
        solve, _ = _cameras(_fronto_parallel())
    except CalibrationError as exc:
        assert "facing the camera" in str(exc) and "20–45°" in str(exc)
        return
    fx = solve.optimization_inputs["intrinsics"][0][0]
    assert abs(fx / 500 - 1) < 0.05


# ----------------------------------------------------------------- grazing mirror view

MIRROR_N, MIRROR_D = np.array([-1.0, 0.0, 0.0]), -0.3  # the plane x = 0.3, normal towards the camera


def _mirror_views(board_yaw_deg, gap_m, rng, n=4):
    D = mirrors.reflection(MIRROR_N, MIRROR_D)
    direct, mirrored = {}, {}
    for k in range(n):
        T = pose([0.1 * k, np.radians(board_yaw_deg) + 0.03 * k, 0.0], [0.3 - gap_m - 0.005 * k, -0.05 + 0.03 * k, 1.5 + 0.05 * k])
        p = OBJ.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
        assert (p[:, 0] < 0.3).all()  # the real board stays on the camera's side of the mirror
        direct[f"img{k}"] = observe(T, rng)
        mirrored[f"img{k}"] = observe(D @ T, rng)
    return direct, mirrored


def test_a_grazing_mirror_view_gives_a_bounded_plane():
    # the mirror is parallel to the optical axis; rays reach the virtual board 16° from
    # the mirror plane, and the board is turned 84° so it is seen almost edge-on
    direct, mirrored = _mirror_views(84.0, 0.015, np.random.default_rng(3))
    vc = mirrors.reflection(MIRROR_N, MIRROR_D) @ np.r_[0.285, -0.05, 1.5, 1.0]
    assert np.degrees(np.arcsin(abs(vc[:3] @ MIRROR_N) / np.linalg.norm(vc[:3]))) < 17
    model = models.make_model("LENSMODEL_PINHOLE", INTR, (W, H))
    cal = mirrors.calibrate_mirrors(model, OBJ, direct, {"m0": mirrored})
    plane = cal.planes["m0"]
    angle = np.degrees(np.arccos(min(1.0, abs(float(plane.normal @ MIRROR_N)))))
    assert np.isfinite(angle) and angle < 0.5
    assert abs(plane.d - MIRROR_D) < 5e-3
    assert cal.rms_px < 0.3


def test_a_mirror_that_barely_shows_the_board_raises():
    direct, mirrored = _mirror_views(50.0, 0.1, np.random.default_rng(4), n=3)
    for name in list(mirrored)[1:]:
        mirrored[name][..., 2] = -1.0  # the board leaves the mirror in all but one image
    model = models.make_model("LENSMODEL_PINHOLE", INTR, (W, H))
    with pytest.raises(CalibrationError, match="mirror 'm0' shows the board .* in 1 images"):
        mirrors.calibrate_mirrors(model, OBJ, direct, {"m0": mirrored})


# ----------------------------------------------------------------- near-planar robot motion

TCP_FROM_CAM = models.matrix_from_rt(np.array([0.02, -0.03, 1.2, 0.03, -0.02, 0.08]))
BASE_FROM_BOARD = models.matrix_from_rt(np.array([0.0, np.pi, 0.0, 0.5, 0.0, 0.0]))


def _stations(tilt_deg, n=8):
    """Tool poses above the board: yaw steps of 40° plus tilts of ``tilt_deg`` about x/y."""
    from scipy.spatial.transform import Rotation

    board_c = (BASE_FROM_BOARD @ np.r_[CTR, 1.0])[:3]
    out = []
    for k in range(n):
        t = np.radians(tilt_deg)
        R = Rotation.from_euler("zyx", [np.radians(40 * k), t * np.sin(1.3 * k), t * np.cos(1.3 * k)]).as_matrix()
        base_from_cam = np.eye(4)
        base_from_cam[:3, :3] = R @ np.diag([1.0, -1.0, -1.0])  # looking down at the board
        base_from_cam[:3, 3] = board_c + [0.03 * np.cos(k), 0.03 * np.sin(k), 0.5]
        out.append(base_from_cam @ models.invert(TCP_FROM_CAM))
    return np.array(out)


def _handeye(tilt_deg, seed):
    rng = np.random.default_rng(seed)
    T = _stations(tilt_deg)
    obs = np.array([observe(models.invert(t @ TCP_FROM_CAM) @ BASE_FROM_BOARD, rng) for t in T])
    model = models.make_model("LENSMODEL_PINHOLE", INTR, (W, H))
    return handeye.calibrate_handeye(T, obs, model, OBJ)


@pytest.mark.parametrize("tilt_deg, kind", [(0.0, "planar motion"), (2.0, "rotations about one axis"),
                                            (10.0, "rotations about one axis")])
def test_planar_and_near_planar_robot_motion_raise_with_advice(tilt_deg, kind):
    with pytest.raises(CalibrationError, match=f"degenerate motion: {kind}.*add stations that tilt"):
        _handeye(tilt_deg, seed=5)


def test_well_spread_robot_motion_gives_a_bounded_hand_eye():
    r = _handeye(25.0, seed=6)
    E = models.invert(TCP_FROM_CAM) @ r.tcp_from_cam
    assert 1000 * np.linalg.norm(E[:3, 3]) < 1.0  # mm
    assert np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1))) < 0.1
    assert r.rms_px < 0.3


def test_too_few_robot_stations_raise():
    T = _stations(25.0)[:3]
    with pytest.raises(CalibrationError, match="3 robot stations; hand-eye needs at least 5"):
        handeye.check_motion(T)
