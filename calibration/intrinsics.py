"""Camera intrinsics (and, for several cameras, extrinsics) with mrcal.

The solve follows ``mrcal-calibrate-cameras``: a stereographic seed
(``mrcal.seed_stereographic``), a geometry-only and a core-only solve with
``LENSMODEL_STEREOGRAPHIC``, then the chosen lens model with outlier rejection and
regularisation, and finally the board warp (``calobject_warp``) if asked.

Inputs are mrcal's arrays:

- ``observations`` (Nobs, H, W, 3): (x, y, weight) per board corner, weight < 0 = missing
  (see :mod:`calibration.detect`);
- ``indices_frame_camera`` (Nobs, 2) int: (frame, camera) of each observation. A frame is
  one board pose (one instant); cameras seeing the board at the same instant share a
  frame. Camera 0 is mrcal's reference frame.

The result keeps the whole problem (``optimization_inputs``) so the models it makes
embed it, and ``mrcal.projection_uncertainty`` works on the saved ``.cameramodel``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import CalibrationError

from .boards import BoardSpec
from .models import matrix_from_rt

__all__ = ["IntrinsicsSettings", "CalibrationSolve", "calibrate_cameras", "estimate_focal", "expand_intrinsics"]


@dataclass(frozen=True)
class IntrinsicsSettings:
    """lensmodel : mrcal lens model of every camera (LENSMODEL_OPENCV8 suits real lenses)
    focal_estimate_px : seed focal length(s); None = Zhang's closed form per camera
    optimize_warp : also fit the board's warp (``calobject_warp``, 2 parameters)
    outlier_rejection : let mrcal drop outlier corners
    regularization : keep mrcal's distortion regularisation in the final solve (off =
        ``mrcal-calibrate-cameras --skip-regularization``; without it the rational terms of
        LENSMODEL_OPENCV8 can run away to k ~ 1e4 with focal errors of several %)
    min_views : fewest usable board views per camera
    min_corners : fewest corners that make a view usable
    min_tilt_deg : a camera's most tilted board view must turn the board at least this
        far from facing the camera; with every board fronto-parallel the focal length is
        unobservable (a wrong focal fits as well as the right one), so this is refused
    """

    lensmodel: str = "LENSMODEL_OPENCV8"
    focal_estimate_px: float | tuple[float, ...] | None = None
    optimize_warp: bool = True
    outlier_rejection: bool = True
    regularization: bool = True
    min_views: int = 5
    min_corners: int = 12
    min_tilt_deg: float = 10.0


@dataclass
class CalibrationSolve:
    """A solved mrcal problem.

    optimization_inputs : the mrcal problem (dict), solved in place
    rms_px : RMS reprojection error of the inliers (pixels)
    n_outliers : corners mrcal rejected
    residuals : (Nobs, H, W, 2) reprojection residuals (pixels), observed − predicted sign
        as mrcal reports them; NaN where the corner was missing or rejected
    """

    optimization_inputs: dict
    rms_px: float
    n_outliers: int
    residuals: np.ndarray

    @property
    def n_cameras(self) -> int:
        return len(self.optimization_inputs["intrinsics"])

    @property
    def lensmodel(self) -> str:
        return self.optimization_inputs["lensmodel"]

    def model(self, icam: int):
        """mrcal.cameramodel of camera ``icam`` with the problem embedded (extrinsics = cam_from_ref)."""
        import mrcal

        return mrcal.cameramodel(optimization_inputs=self.optimization_inputs, icam_intrinsics=icam)

    def cam_from_ref(self, icam: int) -> np.ndarray:
        """(4, 4) transform from mrcal's reference frame (camera 0) to camera ``icam``."""
        if icam == 0:
            return np.eye(4)
        return matrix_from_rt(self.optimization_inputs["rt_cam_ref"][icam - 1])

    def ref_from_frame(self, iframe: int) -> np.ndarray:
        """(4, 4) pose of board frame ``iframe`` in the reference frame."""
        return matrix_from_rt(self.optimization_inputs["rt_ref_frame"][iframe])


def estimate_focal(observations: np.ndarray, board: BoardSpec, imagersize) -> float:
    """Seed focal length (pixels) from Zhang's closed form (``cv2.initCameraMatrix2D``)."""
    import cv2

    obj = board.object_points().astype(np.float32)
    objs, imgs = [], []
    for o in observations:
        ok = o[..., 2] > 0
        if ok.sum() >= 6:
            objs.append(obj[ok].reshape(-1, 1, 3))
            imgs.append(o[..., :2][ok].astype(np.float32).reshape(-1, 1, 2))
    w, h = (int(v) for v in imagersize)
    if not objs:
        return float(w)
    K = cv2.initCameraMatrix2D(objs, imgs, (w, h))
    f = float(np.sqrt(K[0, 0] * K[1, 1]))
    if not np.isfinite(f) or f <= 0:
        return float(w)
    return f


def expand_intrinsics(lensmodel: str, core: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
    """Intrinsics (Ncam, Nparams) of ``lensmodel`` from cores (Ncam, 4), tiny distortions.

    As mrcal-calibrate-cameras: distortions uniform in ±1e-6, the rational
    denominators of OPENCV8+ another 1e-3 smaller.
    """
    import mrcal

    n = mrcal.lensmodel_num_params(lensmodel) - core.shape[-1]
    extra = (rng.random((core.shape[0], n)) - 0.5) * 2e-6
    m = re.search("OPENCV([0-9]+)", lensmodel)
    if m and int(m.group(1)) >= 8:
        extra[..., 5:8] *= 1e-3
    return np.concatenate([core, extra], axis=-1)


def _check_inputs(observations, indices_frame_camera, imagersizes, settings, names):
    obs = np.asarray(observations, np.float64)
    idx = np.asarray(indices_frame_camera, np.int32)
    if obs.ndim != 4 or obs.shape[-1] != 3:
        raise CalibrationError(f"observations have shape {obs.shape}, expected (Nobs, H, W, 3)")
    if idx.shape != (obs.shape[0], 2):
        raise CalibrationError(f"indices_frame_camera has shape {idx.shape}, expected ({obs.shape[0]}, 2)")
    ncam = len(imagersizes)
    good = np.sum(obs[..., 2] > 0, axis=(1, 2)) >= settings.min_corners
    obs, idx = obs[good], idx[good]
    for k in range(ncam):
        n = int(np.sum(idx[:, 1] == k))
        if n < settings.min_views:
            who = names[k] if names else f"camera {k}"
            raise CalibrationError(
                f"{who} has {n} usable board views (>= {settings.min_corners} corners each); "
                f"need at least {settings.min_views}: add images with the board tilted and in every part of the image"
            )
    # frames in order, renumbered 0..F-1
    order = np.lexsort((idx[:, 1], idx[:, 0]))
    obs, idx = obs[order], idx[order]
    _, idx[:, 0] = np.unique(idx[:, 0], return_inverse=True)
    return np.ascontiguousarray(obs), np.ascontiguousarray(idx), good, order


def _check_board_tilts(idx, rt_cam_ref, rt_ref_frame, min_tilt_deg: float, names) -> None:
    """Refuse a camera whose seeded board poses are all nearly fronto-parallel.

    idx : (Nobs, 2) (frame, camera); rt_cam_ref : (Ncam − 1, 6); rt_ref_frame : (Nframes, 6)
    The tilt of a view is the angle between the board normal and the camera's optical axis.
    """
    import mrcal

    tilts: dict[int, float] = {}
    for frame, cam in idx:
        rt = rt_ref_frame[frame] if cam == 0 else mrcal.compose_rt(rt_cam_ref[cam - 1], rt_ref_frame[frame])
        normal_in_cam = mrcal.R_from_r(rt[:3])[:, 2]
        tilt = float(np.degrees(np.arccos(min(1.0, abs(normal_in_cam[2])))))
        tilts[int(cam)] = max(tilts.get(int(cam), 0.0), tilt)
    for cam, tilt in sorted(tilts.items()):
        if tilt < min_tilt_deg:
            name = names[cam] if names else f"camera {cam}"
            raise CalibrationError(
                f"{name}: every board view is within {tilt:.1f}° of facing the camera (need one tilted at least "
                f"{min_tilt_deg:g}°); the focal length cannot be told from the distance that way. Add views with "
                f"the board turned 20–45° about its horizontal and vertical axes"
            )


def calibrate_cameras(
    observations: np.ndarray,
    indices_frame_camera: np.ndarray,
    imagersizes,
    board: BoardSpec,
    *,
    settings: IntrinsicsSettings = IntrinsicsSettings(),
    names: list[str] | None = None,
    rng: np.random.Generator | None = None,
    progress=None,
) -> tuple[CalibrationSolve, np.ndarray]:
    """Solve intrinsics of every camera and extrinsics relative to camera 0.

    imagersizes : (Ncam, 2) (W, H) per camera
    names : camera names for error messages
    rng : seeds the tiny initial distortions (default: a fixed seed)
    progress : optional callable(step: str) for progress reporting
    Returns the solve and the indices (into the given observations) of the views used,
    in the order of ``solve.optimization_inputs['observations_board']``.
    """
    import mrcal

    rng = np.random.default_rng(0) if rng is None else rng
    imagersizes = np.asarray(imagersizes, np.int32).reshape(-1, 2)
    obs, idx, good, order = _check_inputs(observations, indices_frame_camera, imagersizes, settings, names)
    used = np.flatnonzero(good)[order]
    ncam = len(imagersizes)
    step = progress or (lambda s: None)

    if settings.focal_estimate_px is None:
        focal = [estimate_focal(obs[idx[:, 1] == k], board, imagersizes[k]) for k in range(ncam)]
    else:
        focal = np.broadcast_to(np.asarray(settings.focal_estimate_px, np.float64), (ncam,)).tolist()

    step("seed")
    intrinsics, rt_cam_ref, rt_ref_frame = mrcal.seed_stereographic(
        imagersizes=imagersizes, focal_estimate=focal, indices_frame_camera=idx,
        observations=obs, object_spacing=board.square_m,
    )
    _check_board_tilts(idx, rt_cam_ref, rt_ref_frame, settings.min_tilt_deg, names)
    ifce = np.concatenate([idx, idx[:, (1,)] - 1], axis=1).astype(np.int32)
    common = dict(
        observations_board=obs,
        indices_frame_camintrinsics_camextrinsics=ifce,
        imagersizes=imagersizes,
        calibration_object_spacing=board.square_m,
        do_optimize_calobject_warp=False,
        verbose=False,
    )
    for core in (False, True):
        step("stereographic core" if core else "geometry")
        mrcal.optimize(
            intrinsics=intrinsics, rt_cam_ref=rt_cam_ref, rt_ref_frame=rt_ref_frame,
            lensmodel="LENSMODEL_STEREOGRAPHIC",
            do_optimize_intrinsics_core=core, do_optimize_intrinsics_distortions=False,
            do_apply_outlier_rejection=False, do_apply_regularization=False, **common,
        )
    lensmodel = settings.lensmodel
    try:
        mrcal.lensmodel_num_params(lensmodel)
    except Exception as exc:
        raise CalibrationError(f"unknown lens model {lensmodel!r} (e.g. LENSMODEL_OPENCV8, LENSMODEL_PINHOLE)") from exc
    inputs = dict(
        intrinsics=expand_intrinsics(lensmodel, intrinsics[:, :4], rng=rng),
        rt_cam_ref=rt_cam_ref,
        rt_ref_frame=rt_ref_frame,
        points=None,
        observations_point=None,
        indices_point_camintrinsics_camextrinsics=None,
        lensmodel=lensmodel,
        calobject_warp=None,
        do_optimize_intrinsics_core=not lensmodel.startswith("LENSMODEL_SPLINED"),
        do_optimize_intrinsics_distortions=True,
        do_optimize_extrinsics=True,
        do_optimize_frames=True,
        do_apply_outlier_rejection=settings.outlier_rejection,
        do_apply_regularization=True,
        **common,
    )
    step(lensmodel)
    mrcal.optimize(**inputs)
    if settings.optimize_warp:
        step("board warp")
        inputs["calobject_warp"] = np.zeros(2)
        inputs["do_optimize_calobject_warp"] = True
    if not settings.regularization:
        # regularisation biases the solution by ~its share of the cost: solve once more without it
        mrcal.optimize(**inputs)
        step("no regularisation")
        inputs["do_apply_regularization"] = False
    stats = mrcal.optimize(**inputs)
    solve = _solve_from(inputs, stats)
    if not np.isfinite(solve.rms_px):
        raise CalibrationError("mrcal did not converge (non-finite residuals); check the board spec and the images")
    return solve, used


def _solve_from(inputs: dict, stats: dict) -> CalibrationSolve:
    obs = inputs["observations_board"]
    n = obs.shape[0] * obs.shape[1] * obs.shape[2]
    x = np.asarray(stats["x"][: 2 * n]).reshape(obs.shape[:3] + (2,))
    w = obs[..., 2]
    # mrcal scales each residual by the corner's weight
    with np.errstate(invalid="ignore", divide="ignore"):
        res = np.where((w > 0)[..., None], x / np.where(w > 0, w, 1.0)[..., None], np.nan)
    inl = w > 0
    rms = float(np.sqrt(np.nanmean(np.sum(res[inl] ** 2, axis=-1) / 2.0))) if inl.any() else float("nan")
    return CalibrationSolve(inputs, rms, int(stats.get("Noutliers_board", stats.get("Noutliers", 0))), res)
