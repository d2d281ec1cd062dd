"""Hand-eye calibration of a robot-mounted camera (eye in hand).

Inputs per station ``i``: the robot's ``base_from_tcp_i`` (ur-rtde
``getActualTCPPose()`` = ``[x, y, z, rx, ry, rz]``, metres and axis-angle, see
:func:`base_from_tcp_ur`) and the board's corners seen by the camera. Unknowns:
``tcp_from_cam`` (the camera on the flange) and ``base_from_board`` (the static board).

1. :func:`check_motion` refuses motion sets that leave the problem degenerate (too few
   stations, pure translation, tiny rotations, rotations about one axis only or planar
   motion) and says which motions to add.
2. ``cv2.calibrateHandEye`` (TSAI, PARK, HORAUD, ANDREFF or DANIILIDIS) on the board
   poses from PnP gives the start.
3. A joint least-squares refinement of both transforms minimises the reprojection error
   of every corner, ``π(inv(tcp_from_cam) · inv(base_from_tcp_i) · base_from_board · X)``
   with the camera intrinsics held fixed (corners beyond max(1 px, 4 RMS) after a first
   solve are dropped and it is solved again).

Every station's camera pose then follows: ``cam_from_base = inv(base_from_tcp ·
tcp_from_cam)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reflectance6d.errors import CalibrationError

from .models import invert, matrix_from_rt, mean_rotation, rotation_angle_deg, rt_from_matrix

__all__ = [
    "base_from_tcp_ur",
    "ur_from_base_from_tcp",
    "MotionCheck",
    "check_motion",
    "HandEyeResult",
    "calibrate_handeye",
    "board_poses_pnp",
    "METHODS",
]

METHODS = ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS")


def base_from_tcp_ur(pose: np.ndarray) -> np.ndarray:
    """(..., 4, 4) base_from_tcp from UR poses (..., 6) ``[x, y, z, rx, ry, rz]``."""
    p = np.asarray(pose, np.float64)
    if p.shape[-1] != 6:
        raise CalibrationError(f"a UR TCP pose has 6 numbers [x, y, z, rx, ry, rz], got shape {p.shape}")
    return matrix_from_rt(np.concatenate([p[..., 3:], p[..., :3]], axis=-1))


def ur_from_base_from_tcp(base_from_tcp: np.ndarray) -> np.ndarray:
    """UR poses (..., 6) ``[x, y, z, rx, ry, rz]`` from (..., 4, 4) base_from_tcp."""
    rt = rt_from_matrix(base_from_tcp)
    return np.concatenate([rt[..., 3:], rt[..., :3]], axis=-1)


@dataclass(frozen=True)
class MotionCheck:
    """Thresholds for :func:`check_motion`.

    min_stations : fewest stations
    min_rotation_deg : the largest rotation between two stations must reach this
    translation_only_deg : below this the motion counts as pure translation
    min_axis_spread : least ratio of the second to the first singular value of the
        stacked relative rotation vectors (0 = all about one axis)
    """

    min_stations: int = 5
    min_rotation_deg: float = 15.0
    translation_only_deg: float = 1.0
    min_axis_spread: float = 0.15


def _fmt(v):
    return "[" + ", ".join(f"{x:+.2f}" for x in v) + "]"


def check_motion(base_from_tcp: np.ndarray, *, settings: MotionCheck = MotionCheck()) -> dict:
    """Raise CalibrationError for a degenerate motion set; return the diagnostics.

    base_from_tcp : (N, 4, 4). Rotations are analysed as relative motions
    ``tcp_i_from_tcp_j`` of all station pairs, axes expressed in the tool frame.
    """
    from scipy.spatial.transform import Rotation

    T = np.asarray(base_from_tcp, np.float64)
    n = len(T)
    if n < settings.min_stations:
        raise CalibrationError(f"{n} robot stations; hand-eye needs at least {settings.min_stations} "
                               "(15 well-spread ones recommended: tilt the tool 20-40 deg about different axes)")
    rotvecs, trans = [], []
    for i in range(n):
        for j in range(i + 1, n):
            A = invert(T[i]) @ T[j]
            rotvecs.append(Rotation.from_matrix(A[:3, :3]).as_rotvec())
            trans.append(A[:3, 3])
    rv = np.array(rotvecs)
    tr = np.array(trans)
    angles = np.degrees(np.linalg.norm(rv, axis=1))
    biggest = float(angles.max())
    diag = {"stations": n, "max_rotation_deg": biggest}
    if biggest < settings.translation_only_deg:
        raise CalibrationError(
            f"the robot only translated between the {n} stations (largest rotation {biggest:.2f} deg): the camera's rotation on the "
            "tool and its offset are not observable; add stations that tilt the tool by 20-40 deg about at least two different "
            "axes (e.g. about the tool x and y axes)")
    if biggest < settings.min_rotation_deg:
        raise CalibrationError(
            f"the largest rotation between stations is {biggest:.1f} deg (< {settings.min_rotation_deg:g}): such small rotations "
            "make the hand-eye translation ill-conditioned; add stations rotated by 20-40 deg about at least two different axes")
    big = angles >= settings.translation_only_deg
    _, s, Vt = np.linalg.svd(rv[big], full_matrices=False)
    spread = float(s[1] / s[0]) if s[0] > 0 else 0.0
    diag["axis_spread"] = spread
    diag["singular_values_rad"] = s.tolist()
    if spread < settings.min_axis_spread:
        axis = Vt[0]
        p1, p2 = Vt[1], Vt[2]
        along = np.abs(tr[big] @ axis)
        planar = float(np.max(along)) < 1e-3
        kind = "planar motion (rotations about one axis, translations perpendicular to it)" if planar else "rotations about one axis only"
        raise CalibrationError(
            f"degenerate motion: {kind}; every rotation is about {_fmt(axis)} in the tool frame (axis spread {spread:.3f} < "
            f"{settings.min_axis_spread:g}), so the camera offset along that axis cannot be determined; add stations that tilt "
            f"the tool by 20-40 deg about axes perpendicular to it, e.g. about {_fmt(p1)} and {_fmt(p2)}")
    return diag


def board_poses_pnp(model, object_points: np.ndarray, observations: np.ndarray) -> np.ndarray:
    """cam_from_board (N, 4, 4) per observation grid (N, H, W, 3) by PnP on mrcal rays."""
    import mrcal

    from .mirrors import pose_from_rays

    obj = np.asarray(object_points, np.float64).reshape(-1, 3)
    lens, intr = model.intrinsics()
    out = []
    for o in observations:
        o = o.reshape(-1, 3)
        ok = o[:, 2] > 0
        if ok.sum() < 6:
            raise CalibrationError(f"a view has only {int(ok.sum())} corners; PnP needs at least 6")
        out.append(pose_from_rays(obj[ok], mrcal.unproject(np.ascontiguousarray(o[ok, :2]), lens, intr, normalize=True)))
    return np.array(out)


@dataclass
class HandEyeResult:
    """tcp_from_cam, base_from_board : (4, 4); seed_* : OpenCV's solution before refinement
    residuals : (N stations) list of (K, 2) pixel residuals; method : OpenCV method name
    """

    tcp_from_cam: np.ndarray
    base_from_board: np.ndarray
    seed_tcp_from_cam: np.ndarray
    seed_base_from_board: np.ndarray
    residuals: list[np.ndarray]
    method: str
    motion: dict = field(default_factory=dict)

    @property
    def rms_px(self) -> float:
        r = np.concatenate(self.residuals)
        return float(np.sqrt(np.mean(np.sum(r**2, -1) / 2)))

    def cam_from_base(self, base_from_tcp: np.ndarray) -> np.ndarray:
        """(..., 4, 4) camera pose for robot poses (..., 4, 4)."""
        return invert(np.asarray(base_from_tcp) @ self.tcp_from_cam)

    def cam_from_board(self, base_from_tcp: np.ndarray) -> np.ndarray:
        return self.cam_from_base(base_from_tcp) @ self.base_from_board


def calibrate_handeye(
    base_from_tcp: np.ndarray,
    observations: np.ndarray,
    model,
    object_points: np.ndarray,
    *,
    method: str = "PARK",
    motion: MotionCheck = MotionCheck(),
    refine: bool = True,
) -> HandEyeResult:
    """Solve tcp_from_cam and base_from_board.

    base_from_tcp : (N, 4, 4) robot poses; observations : (N, H, W, 3) corner grids
    model : camera mrcal.cameramodel (intrinsics fixed); object_points : (H, W, 3)
    """
    import cv2
    import mrcal

    from .refine import refine_reprojection

    if method not in METHODS:
        raise CalibrationError(f"hand-eye method {method!r}; expected one of {METHODS}")
    T = np.asarray(base_from_tcp, np.float64)
    obs = np.asarray(observations, np.float64)
    if len(T) != len(obs):
        raise CalibrationError(f"{len(T)} robot poses for {len(obs)} board views")
    diag = check_motion(T, settings=motion)
    C = board_poses_pnp(model, object_points, obs)
    R_cam2gripper, t_cam2gripper = cv2.calibrateHandEye(
        [t[:3, :3] for t in T], [t[:3, 3].reshape(3, 1) for t in T],
        [c[:3, :3] for c in C], [c[:3, 3].reshape(3, 1) for c in C],
        method=getattr(cv2, f"CALIB_HAND_EYE_{method}"),
    )
    X = np.eye(4)
    X[:3, :3] = R_cam2gripper
    X[:3, 3] = np.asarray(t_cam2gripper).ravel()
    if not np.all(np.isfinite(X)):
        raise CalibrationError(f"OpenCV's {method} hand-eye method returned no solution; try another --method")
    boards = T @ X @ C
    Y = np.eye(4)
    Y[:3, :3] = mean_rotation(boards)
    Y[:3, 3] = boards[:, :3, 3].mean(axis=0)
    lens, intr = model.intrinsics()
    objs = np.asarray(object_points, np.float64).reshape(-1, 3)
    masks = [o.reshape(-1, 3)[:, 2] > 0 for o in obs]
    qs = [o.reshape(-1, 3)[:, :2] for o in obs]

    def project_all(x, use):
        Xm, Ym = matrix_from_rt(x[:6]), matrix_from_rt(x[6:])
        cam_from_board = invert(T @ Xm) @ Ym
        out = []
        for k in range(len(T)):
            p = objs[use[k]] @ cam_from_board[k][:3, :3].T + cam_from_board[k][:3, 3]
            out.append(mrcal.project(p, lens, intr) - qs[k][use[k]])
        return out

    x0 = np.concatenate([rt_from_matrix(X), rt_from_matrix(Y)])
    dropped = 0
    if refine:
        x, masks, dropped = refine_reprojection(project_all, x0, masks)
    else:
        x = x0
    res = project_all(x, masks)
    diag["outliers"] = dropped
    out = HandEyeResult(matrix_from_rt(x[:6]), matrix_from_rt(x[6:]), X, Y, res, method, diag)
    out.motion["seed_vs_refined_deg"] = float(rotation_angle_deg(X, out.tcp_from_cam))
    out.motion["seed_vs_refined_mm"] = float(np.linalg.norm(X[:3, 3] - out.tcp_from_cam[:3, 3]) * 1e3)
    return out
