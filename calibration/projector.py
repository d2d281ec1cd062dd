"""Projector calibration as an inverse camera (Moreno & Taubin 2012) with mrcal.

Per board pose the camera captures the board under white light (corners are detected
there) and under every Gray-code pattern (:mod:`calibration.graycode`). Each camera
pixel decodes to a projector pixel; around every board corner a homography from camera
to projector pixels is fitted to the decoded pixels inside a window, and it maps the
corner's sub-pixel camera position to the projector. The projector then "observes" the
board corners like a camera, and camera (index 0) and projector (index 1) are solved
jointly with mrcal: intrinsics of both and ``proj_from_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import CalibrationError

from .boards import BoardSpec
from .intrinsics import CalibrationSolve, IntrinsicsSettings, calibrate_cameras

__all__ = ["HomographySettings", "projector_corners", "calibrate_projector", "ProjectorCalibration"]


@dataclass(frozen=True)
class HomographySettings:
    """window_px : half-size of the square window around each corner (camera pixels)
    min_points : fewest decoded pixels in a window
    ransac_px : RANSAC reprojection threshold in projector pixels (decoding errors at
        stripe edges are outliers)
    """

    window_px: int = 25
    min_points: int = 40
    ransac_px: float = 1.5


def projector_corners(
    camera_observations: np.ndarray,
    proj_xy: np.ndarray,
    valid: np.ndarray,
    *,
    block: tuple[int, int] = (1, 1),
    settings: HomographySettings = HomographySettings(),
) -> np.ndarray:
    """Projector observation grid (H, W, 3) from camera corners and decoded pixels.

    camera_observations : (H, W, 3) camera corner grid (weight < 0 = missing)
    proj_xy, valid, block : decoder output for this pose: (Hc, Wc, 2), (Hc, Wc) and the
        decoded block size (the RANSAC threshold grows with it)
    """
    import cv2

    obs = np.asarray(camera_observations, np.float64)
    out = np.zeros_like(obs)
    out[..., 2] = -1.0
    hc, wc = valid.shape
    r = int(settings.window_px)
    thresh = settings.ransac_px + 0.5 * max(block)
    for i in range(obs.shape[0]):
        for j in range(obs.shape[1]):
            x, y, w = obs[i, j]
            if w <= 0:
                continue
            x0, x1 = max(0, int(np.floor(x)) - r), min(wc, int(np.ceil(x)) + r + 1)
            y0, y1 = max(0, int(np.floor(y)) - r), min(hc, int(np.ceil(y)) + r + 1)
            win = valid[y0:y1, x0:x1]
            if win.sum() < settings.min_points:
                continue
            yy, xx = np.nonzero(win)
            src = np.stack([xx + x0, yy + y0], axis=1).astype(np.float64)
            dst = proj_xy[y0:y1, x0:x1][win]
            # centre the camera coordinates for conditioning
            H, mask = cv2.findHomography(src - [x, y], dst, cv2.RANSAC, thresh)
            if H is None or mask is None or mask.sum() < settings.min_points:
                continue
            p = H @ np.array([0.0, 0.0, 1.0])
            if abs(p[2]) < 1e-12:
                continue
            out[i, j] = (p[0] / p[2], p[1] / p[2], 1.0)
    return out


@dataclass
class ProjectorCalibration:
    """solve : mrcal problem with camera 0 = camera, camera 1 = projector
    pose_names : name of each board pose (frame)
    """

    solve: CalibrationSolve
    pose_names: list[str]

    def proj_from_cam(self) -> np.ndarray:
        return self.solve.cam_from_ref(1)

    def camera_model(self):
        return self.solve.model(0)

    def projector_model(self):
        return self.solve.model(1)


def calibrate_projector(
    camera_observations: dict[str, np.ndarray],
    projector_observations: dict[str, np.ndarray],
    camera_size,
    projector_size,
    board: BoardSpec,
    *,
    lensmodel: str = "LENSMODEL_OPENCV8",
    camera_seed=None,
    min_views: int = 4,
    rng: np.random.Generator | None = None,
    progress=None,
) -> ProjectorCalibration:
    """Joint camera + projector solve (mrcal uses one lens model for both).

    camera_observations / projector_observations : ``{pose name: (H, W, 3) grid}``
    camera_size, projector_size : (W, H)
    camera_seed : optional mrcal.cameramodel of the camera: its lens model is used and its
        focal length seeds the camera (the projector's is estimated from its corners)
    """
    from .intrinsics import estimate_focal

    names = sorted(set(camera_observations) & set(projector_observations))
    if len(names) < min_views:
        raise CalibrationError(f"{len(names)} board poses have both camera and projector corners; need at least {min_views}")
    obs, idx = [], []
    for f, n in enumerate(names):
        obs.append(camera_observations[n])
        idx.append((f, 0))
        obs.append(projector_observations[n])
        idx.append((f, 1))
    obs = np.array(obs)
    idx = np.array(idx)
    fest = None
    if camera_seed is not None:
        lensmodel = camera_seed.intrinsics()[0]
        fest = (float(camera_seed.intrinsics()[1][0]), estimate_focal(obs[idx[:, 1] == 1], board, projector_size))
    settings = IntrinsicsSettings(lensmodel=lensmodel, focal_estimate_px=fest, min_views=min_views)
    solve, _ = calibrate_cameras(obs, idx, [tuple(camera_size), tuple(projector_size)], board,
                                 settings=settings, names=["camera", "projector"], rng=rng, progress=progress)
    return ProjectorCalibration(solve, names)
