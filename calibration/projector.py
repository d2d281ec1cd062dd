"""Projector calibration as an inverse camera (Moreno & Taubin 2012) with mrcal.

Per board pose the camera captures the board under white light (corners are detected
there) and under every Gray-code pattern (:mod:`calibration.graycode`). Each camera
pixel decodes to a projector pixel; around every board corner a homography from camera
to projector pixels is fitted to the decoded pixels inside a window, and it maps the
corner's sub-pixel camera position to the projector. The projector then "observes" the
board corners like a camera, and camera (index 0) and projector (index 1) are solved
jointly with mrcal: intrinsics of both and ``proj_from_cam``.

:func:`calibrate_projector_refined` repeats this once more with the homographies fitted in
undistorted coordinates of the first solve's lens models, so lens curvature inside the
window does not bend the fit. The projector corners inherit each camera corner's
detection error (scaled by the camera-to-projector pixel ratio): projector
calibration is only as good as the camera's corners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import CalibrationError

from .boards import BoardSpec
from .intrinsics import CalibrationSolve, IntrinsicsSettings, calibrate_cameras

__all__ = [
    "HomographySettings", "projector_corners", "calibrate_projector", "ProjectorCalibration", "PoseDecode",
    "predicted_camera_corners", "calibrate_projector_refined",
]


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
    camera_lens: tuple[str, np.ndarray] | None = None,
    projector_lens: tuple[str, np.ndarray] | None = None,
    settings: HomographySettings = HomographySettings(),
) -> np.ndarray:
    """Projector observation grid (H, W, 3) from camera corners and decoded pixels.

    camera_observations : (H, W, 3) camera corner grid (weight < 0 = missing)
    proj_xy, valid, block : decoder output for this pose: (Hc, Wc, 2), (Hc, Wc) and the
        decoded block size (the RANSAC threshold grows with it)
    camera_lens, projector_lens : (lensmodel, intrinsics) from a previous solve. With both,
        the homography is fitted between undistorted (normalised) coordinates, where a
        plane maps exactly by a homography, and the corner is re-distorted into the
        projector; without them lens distortion bends the mapping inside the window and
        biases the corner by ~0.1 px.
    """
    import cv2
    import mrcal

    undistort = camera_lens is not None and projector_lens is not None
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
            corner = np.array([x, y])
            scale_c = scale_p = 1.0
            if undistort:
                # normalised pinhole coordinates, scaled back to about pixels for RANSAC
                scale_c, scale_p = float(camera_lens[1][0]), float(projector_lens[1][0])
                src = _normalised(camera_lens, src) * scale_c
                corner = _normalised(camera_lens, corner[None])[0] * scale_c
                dst = _normalised(projector_lens, dst) * scale_p
            # centre the camera coordinates for conditioning
            H, mask = cv2.findHomography(src - corner, dst, cv2.RANSAC, thresh)
            if H is None or mask is None or mask.sum() < settings.min_points:
                continue
            p = H @ np.array([0.0, 0.0, 1.0])
            if abs(p[2]) < 1e-12:
                continue
            q = np.array([p[0] / p[2], p[1] / p[2]])
            if undistort:
                v = np.array([q[0] / scale_p, q[1] / scale_p, 1.0])
                q = mrcal.project(v, projector_lens[0], np.asarray(projector_lens[1], np.float64))
            out[i, j] = (q[0], q[1], 1.0)
    return out


def _normalised(lens, q):
    """(N, 2) undistorted normalised coordinates (x/z, y/z) of pixels (N, 2)."""
    import mrcal

    v = mrcal.unproject(np.ascontiguousarray(q, dtype=np.float64), lens[0], np.asarray(lens[1], np.float64))
    return v[:, :2] / v[:, 2:3]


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


@dataclass
class PoseDecode:
    """One board pose: camera corner grid (H, W, 3) and the decoder output."""

    camera_observations: np.ndarray
    proj_xy: np.ndarray
    valid: np.ndarray
    block: tuple[int, int]


def predicted_camera_corners(pc: ProjectorCalibration, board: BoardSpec) -> dict[str, np.ndarray]:
    """Camera pixel (H, W, 2) of every board corner per pose, from the solved board poses.

    Diagnostic only: mapping these (instead of the detected corners) into the projector
    would make the projector's observations depend on the first solve and lock its
    errors in (simulated: camera focal error 0.05 % → 0.28 %).
    """
    import mrcal

    oi = pc.solve.optimization_inputs
    obj = mrcal.ref_calibration_object(board.corners_w, board.corners_h, board.square_m, calobject_warp=oi.get("calobject_warp"))
    lens, intr = pc.camera_model().intrinsics()
    return {n: mrcal.project(mrcal.transform_point_rt(oi["rt_ref_frame"][f], obj), lens, intr) for f, n in enumerate(pc.pose_names)}


def calibrate_projector_refined(
    poses: dict[str, PoseDecode],
    camera_size,
    projector_size,
    board: BoardSpec,
    *,
    lensmodel: str = "LENSMODEL_OPENCV8",
    camera_seed=None,
    homography: HomographySettings = HomographySettings(),
    passes: int = 2,
    progress=None,
) -> tuple[ProjectorCalibration, dict[str, np.ndarray]]:
    """Projector calibration in ``passes`` rounds.

    Round 1 fits the local homographies in pixel space; every later round fits them in
    undistorted coordinates of the previous round's lens models (only the local
    linearisation uses the models; the corners mapped are always the detected ones).
    Returns the calibration and the projector observation grids of the last round.
    """
    cam_obs = {n: p.camera_observations for n, p in poses.items()}
    lenses = (None, None)
    pc = None
    for _ in range(max(1, passes)):
        proj_obs = {n: projector_corners(p.camera_observations, p.proj_xy, p.valid, block=p.block, camera_lens=lenses[0],
                                         projector_lens=lenses[1], settings=homography) for n, p in poses.items()}
        pc = calibrate_projector(cam_obs, proj_obs, camera_size, projector_size, board, lensmodel=lensmodel,
                                 camera_seed=camera_seed, progress=progress)
        lenses = (pc.camera_model().intrinsics(), pc.projector_model().intrinsics())
    return pc, proj_obs
