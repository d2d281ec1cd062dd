"""Camera-array poses by COLMAP structure from motion, with mrcal intrinsics fixed.

Each camera contributes one image of a textured scene. pycolmap extracts SIFT
features, matches every pair and runs incremental mapping with every camera's
intrinsics held constant (``ba_refine_focal_length/principal_point/extra_params``
off). COLMAP puts pixel (0, 0) at the top-left *corner* of the image, mrcal at the
centre of the top-left pixel, so ``cx, cy`` gain +0.5 at the boundary; then mrcal
``LENSMODEL_OPENCV8`` equals COLMAP ``FULL_OPENCV`` (``OPENCV4`` = ``OPENCV``,
``PINHOLE`` = ``PINHOLE``).

The reconstruction has its own frame and scale. It is aligned to the mrcal world by a
similarity fitted to the reference cameras' mrcal poses: the rotation as the chordal
mean of ``R_colmapᵀ·R_mrcal``, then scale and offset by least squares on the camera
centres (two or more reference cameras; collinear arrays are fine).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reflectance6d.errors import CalibrationError

from .models import camera_center, cam_from_world_of, mean_rotation, rotation_angle_deg

__all__ = ["colmap_camera", "SfMResult", "run_sfm", "align_to_reference", "ColmapAlignment"]

_COLMAP_MODELS = {
    "LENSMODEL_PINHOLE": ("PINHOLE", 4),
    "LENSMODEL_OPENCV4": ("OPENCV", 8),
    "LENSMODEL_OPENCV5": ("FULL_OPENCV", 12),
    "LENSMODEL_OPENCV8": ("FULL_OPENCV", 12),
}


def colmap_camera(model) -> tuple[str, np.ndarray]:
    """COLMAP camera model name and parameters for an mrcal model (+0.5 px on cx, cy)."""
    lens, intr = model.intrinsics()
    if lens not in _COLMAP_MODELS:
        raise CalibrationError(f"lens model {lens} has no COLMAP equivalent; calibrate with one of {sorted(_COLMAP_MODELS)}")
    name, n = _COLMAP_MODELS[lens]
    p = np.zeros(n)
    p[: len(intr)] = intr
    p[2] += 0.5
    p[3] += 0.5
    return name, p


@dataclass
class SfMResult:
    """colmap_cam_from_world : image name → (4, 4) in COLMAP's frame and scale
    points3d : number of triangulated points; mean_reprojection_px : COLMAP's figure
    """

    colmap_cam_from_world: dict[str, np.ndarray]
    points3d: int
    mean_reprojection_px: float
    images: int


def run_sfm(images: dict[str, str | os.PathLike], models: dict[str, object], *, workdir: str | os.PathLike | None = None,
            progress=None, num_threads: int = -1, quiet: bool = True) -> SfMResult:
    """COLMAP SfM on one image per camera with fixed intrinsics.

    images : camera name → image path; models : camera name → mrcal.cameramodel
    """
    import pycolmap

    step = progress or (lambda s: None)
    missing = sorted(set(images) - set(models))
    if missing:
        raise CalibrationError(f"images without a camera model: {missing} (name images like their .cameramodel files)")
    if len(images) < 2:
        raise CalibrationError(f"COLMAP needs at least 2 images, got {len(images)}")
    own = workdir is None
    work = Path(tempfile.mkdtemp(prefix="r6d-colmap-")) if own else Path(workdir)
    old_level = pycolmap.logging.minloglevel
    if quiet:
        pycolmap.logging.minloglevel = 2  # warnings and errors only
    try:
        img_dir = work / "images"
        img_dir.mkdir(parents=True, exist_ok=True)
        names = {}
        for cam, path in images.items():
            path = Path(path)
            if not path.is_file():
                raise CalibrationError(f"image {str(path)!r} does not exist")
            dst = img_dir / f"{cam}{path.suffix.lower()}"
            shutil.copyfile(path, dst)
            names[cam] = dst.name
            w, h = (int(v) for v in models[cam].imagersize())
            import cv2

            im = cv2.imread(str(dst), cv2.IMREAD_UNCHANGED)
            if im is None:
                raise CalibrationError(f"image {str(path)!r} is not readable")
            if (im.shape[1], im.shape[0]) != (w, h):
                raise CalibrationError(f"image {str(path)!r} is {im.shape[1]}x{im.shape[0]} but camera {cam!r} is {w}x{h}")
        db = work / "database.db"
        if db.exists():
            db.unlink()
        step("features")
        ext = pycolmap.FeatureExtractionOptions()
        ext.num_threads = num_threads
        for cam, fname in names.items():
            cname, params = colmap_camera(models[cam])
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = cname
            reader.camera_params = ",".join(repr(float(v)) for v in params)
            pycolmap.extract_features(db, img_dir, image_names=[fname], camera_mode=pycolmap.CameraMode.PER_IMAGE,
                                      reader_options=reader, extraction_options=ext, device=pycolmap.Device.cpu)
        step("matching")
        match = pycolmap.FeatureMatchingOptions()
        match.num_threads = num_threads
        pycolmap.match_exhaustive(db, matching_options=match, device=pycolmap.Device.cpu)
        step("mapping")
        opts = pycolmap.IncrementalPipelineOptions()
        opts.ba_refine_focal_length = False
        opts.ba_refine_principal_point = False
        opts.ba_refine_extra_params = False
        opts.num_threads = num_threads
        opts.multiple_models = False
        opts.min_model_size = 2
        (work / "sparse").mkdir(exist_ok=True)
        recs = pycolmap.incremental_mapping(db, img_dir, work / "sparse", options=opts)
        if not recs:
            raise CalibrationError("COLMAP registered no images: the scene images need overlapping texture (check focus and exposure)")
        rec = max(recs.values(), key=lambda r: r.num_reg_images())
        by_file = {v: k for k, v in names.items()}
        poses = {}
        for img in rec.images.values():
            if not img.has_pose:
                continue
            M = np.eye(4)
            M[:3, :] = img.cam_from_world().matrix()
            poses[by_file[img.name]] = M
        return SfMResult(poses, rec.num_points3D(), float(rec.compute_mean_reprojection_error()), len(images))
    finally:
        pycolmap.logging.minloglevel = old_level
        if own:
            shutil.rmtree(work, ignore_errors=True)


@dataclass
class ColmapAlignment:
    """world_from_colmap similarity: x_world = scale · R · x_colmap + t (R (3, 3), t (3,))
    cam_from_world : camera name → aligned metric pose; agreement : name → {rotation_deg, center_mm}
    for the cameras that have an mrcal pose (the references and any non-identity model)
    """

    scale: float
    R: np.ndarray
    t: np.ndarray
    cam_from_world: dict[str, np.ndarray]
    agreement: dict[str, dict]
    reference: list[str]


def align_to_reference(colmap_cam_from_world: dict[str, np.ndarray], models: dict[str, object], reference: list[str] | None = None) -> ColmapAlignment:
    """Similarity from COLMAP's frame to the mrcal world frame; aligned poses and agreement."""
    ref = sorted(colmap_cam_from_world) if reference is None else list(reference)
    bad = [r for r in ref if r not in colmap_cam_from_world]
    if bad:
        raise CalibrationError(f"reference cameras {bad} were not registered by COLMAP")
    if len(ref) < 2:
        raise CalibrationError(f"alignment needs at least 2 reference cameras with mrcal poses, got {ref}")
    Rm = {n: cam_from_world_of(models[n]) for n in ref}
    # colmap_from_world rotation S: R_mrcal = R_colmap · S
    S = mean_rotation(np.array([colmap_cam_from_world[n][:3, :3].T @ Rm[n][:3, :3] for n in ref]))
    Cm = np.array([camera_center(Rm[n]) for n in ref])
    Cc = np.array([camera_center(colmap_cam_from_world[n]) for n in ref])
    # Cc = s · S · Cm + u  → solve for (s, u) by least squares
    rows = []
    rhs = []
    for cm, cc in zip(Cm, Cc):
        for a in range(3):
            row = np.zeros(4)
            row[0] = (S @ cm)[a]
            row[1 + a] = 1.0
            rows.append(row)
            rhs.append(cc[a])
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    s, u = float(sol[0]), sol[1:]
    if not s > 0:
        raise CalibrationError(f"alignment gave a non-positive scale {s:g}; the reference cameras' centres are too close together")
    aligned, agreement = {}, {}
    for n, M in colmap_cam_from_world.items():
        T = np.eye(4)
        T[:3, :3] = M[:3, :3] @ S
        T[:3, 3] = (M[:3, :3] @ u + M[:3, 3]) / s
        aligned[n] = T
        ref_T = cam_from_world_of(models[n]) if n in models else None
        if ref_T is not None and (n in ref or not np.allclose(ref_T, np.eye(4))):  # cameras with an mrcal pose
            agreement[n] = {"rotation_deg": float(rotation_angle_deg(T, ref_T)),
                            "center_mm": float(np.linalg.norm(camera_center(T) - camera_center(ref_T)) * 1e3),
                            "reference": n in ref}
    # world_from_colmap: x_w = (1/s) Sᵀ (x_c − u)
    return ColmapAlignment(1.0 / s, S.T, -S.T @ u / s, aligned, agreement, ref)
