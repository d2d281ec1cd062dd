"""Gantry-moved camera: the axis model ``C(p) = C0 + A p`` with constant orientation.

A gantry translates the camera; its reading ``p`` (axis positions, metres, as the
controller reports them) moves the camera centre linearly. In the board frame:

- ``C(p) = C0 + A p``: ``C0`` (3,) the centre at p = 0, ``A`` (3, k) whose columns are
  the axis directions scaled by each axis' true metres per reported metre (their angles
  show the axes' skew);
- ``board_from_cam`` rotation ``R`` constant.

Start: PnP board poses per station, a least-squares fit of the centres and a chordal
mean of the rotations; then a joint refinement of ``(C0, A, R)`` over the reprojection
error of every corner (outliers beyond max(1 px, 4 RMS) dropped after a first solve).
Axes that never move (a constant reading) are left out of ``A``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import CalibrationError

from .models import invert, mean_rotation

__all__ = ["GantryModel", "calibrate_gantry"]


@dataclass
class GantryModel:
    """C0 (3,), A (3, n_axes) (zero columns for unused axes), R (3, 3) board_from_cam
    rotation; used_axes : indices of the axes that moved; residuals : per station (K, 2) px
    center_residuals_m : (N, 3) PnP centres minus the fitted line model
    """

    C0: np.ndarray
    A: np.ndarray
    R: np.ndarray
    used_axes: list[int]
    residuals: list[np.ndarray]
    center_residuals_m: np.ndarray

    def board_from_cam(self, p: np.ndarray) -> np.ndarray:
        """(..., 4, 4) camera pose in the board (world) frame at readings p (..., n_axes)."""
        p = np.asarray(p, np.float64)
        T = np.zeros(p.shape[:-1] + (4, 4))
        T[..., :3, :3] = self.R
        T[..., :3, 3] = self.C0 + p @ self.A.T
        T[..., 3, 3] = 1.0
        return T

    def cam_from_world(self, p: np.ndarray) -> np.ndarray:
        """(..., 4, 4) camera pose (world = board frame) at readings p."""
        return invert(self.board_from_cam(p))

    @property
    def rms_px(self) -> float:
        r = np.concatenate(self.residuals)
        return float(np.sqrt(np.mean(np.sum(r**2, -1) / 2)))

    def axis_scales(self) -> np.ndarray:
        """Metres moved per reported metre, per axis (0 for unused axes)."""
        return np.linalg.norm(self.A, axis=0)

    def axis_angles_deg(self) -> list[float]:
        """Angles between the used axes, pairwise (90 = orthogonal)."""
        out = []
        u = self.used_axes
        for a in range(len(u)):
            for b in range(a + 1, len(u)):
                va, vb = self.A[:, u[a]], self.A[:, u[b]]
                c = va @ vb / (np.linalg.norm(va) * np.linalg.norm(vb))
                out.append(float(np.degrees(np.arccos(np.clip(c, -1, 1)))))
        return out

    def to_dict(self) -> dict:
        return {"C0_m": self.C0.tolist(), "A": self.A.tolist(), "board_from_cam_rotation": self.R.tolist(),
                "used_axes": list(self.used_axes)}


def calibrate_gantry(readings: np.ndarray, observations: np.ndarray, model, object_points: np.ndarray, *, refine: bool = True) -> GantryModel:
    """Fit the gantry model.

    readings : (N, n_axes) axis positions (metres); observations : (N, H, W, 3) grids
    model : camera mrcal.cameramodel (intrinsics fixed); object_points : (H, W, 3)
    """
    import mrcal
    from scipy.spatial.transform import Rotation

    from .refine import refine_reprojection

    from .handeye import board_poses_pnp

    P = np.asarray(readings, np.float64)
    obs = np.asarray(observations, np.float64)
    if P.ndim != 2 or len(P) != len(obs):
        raise CalibrationError(f"readings have shape {P.shape}; expected one row per board view ({len(obs)})")
    used = [k for k in range(P.shape[1]) if np.ptp(P[:, k]) > 1e-6]
    if not used:
        raise CalibrationError("the gantry never moved (all readings equal); add stations along every axis you will use")
    need = len(used) + 2
    if len(P) < need:
        raise CalibrationError(f"{len(P)} stations for {len(used)} moving axes; need at least {need} (more, spread over the travel, are better)")
    Pu = P[:, used]
    design = np.concatenate([np.ones((len(P), 1)), Pu], axis=1)
    if np.linalg.matrix_rank(design) < design.shape[1]:
        raise CalibrationError("the stations' axis readings are collinear/coplanar, so the axes cannot be separated; "
                               "move each axis independently (e.g. a grid of positions)")
    C = board_poses_pnp(model, object_points, obs)
    B = invert(C)  # board_from_cam
    centers = B[:, :3, 3]
    coef, *_ = np.linalg.lstsq(design, centers, rcond=None)
    C0, Au = coef[0], coef[1:].T
    R = mean_rotation(B[:, :3, :3])
    lens, intr = model.intrinsics()
    objs = np.asarray(object_points, np.float64).reshape(-1, 3)
    masks = [o.reshape(-1, 3)[:, 2] > 0 for o in obs]
    qs = [o.reshape(-1, 3)[:, :2] for o in obs]
    k = len(used)

    def unpack(x):
        return x[:3], x[3 : 3 + 3 * k].reshape(3, k), Rotation.from_rotvec(x[3 + 3 * k :]).as_matrix()

    def project_all(x, use):
        c0, a, r = unpack(x)
        out = []
        for i in range(len(P)):
            ctr = c0 + a @ Pu[i]
            # cam_from_board = [Rᵀ, −Rᵀ c]
            p = (objs[use[i]] - ctr) @ r
            out.append(mrcal.project(p, lens, intr) - qs[i][use[i]])
        return out

    x0 = np.concatenate([C0, Au.ravel(), Rotation.from_matrix(R).as_rotvec()])
    if refine:
        x, masks, _ = refine_reprojection(project_all, x0, masks)
    else:
        x = x0
    c0, a, r = unpack(x)
    A = np.zeros((3, P.shape[1]))
    A[:, used] = a
    res = project_all(x, masks)
    center_res = centers - (c0 + Pu @ a.T)
    return GantryModel(c0, A, r, used, res, center_res)
