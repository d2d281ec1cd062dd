"""Camera models and transforms: (4, 4) matrices ↔ mrcal ``rt``, model files, flips.

Transforms are ``(4, 4)`` float64 matrices named ``a_from_b`` (``p_in_a = a_from_b @
p_in_b``), or mrcal ``rt`` vectors (Rodrigues rotation (3) + translation (3)) named
``a_from_b_rt``. mrcal calls ``rt_cam_ref`` what we call ``cam_from_ref_rt``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from reflectance6d.errors import CalibrationError, ConfigError

__all__ = [
    "matrix_from_rt",
    "rt_from_matrix",
    "invert",
    "rotation_angle_deg",
    "mean_rotation",
    "camera_center",
    "make_model",
    "load_model",
    "save_model",
    "cam_from_world_of",
    "with_cam_from_world",
    "flip_model_horizontally",
    "FLIPPABLE_LENSMODELS",
]

FLIPPABLE_LENSMODELS = ("LENSMODEL_PINHOLE", "LENSMODEL_OPENCV4", "LENSMODEL_OPENCV5", "LENSMODEL_OPENCV8", "LENSMODEL_OPENCV12")


def matrix_from_rt(rt: np.ndarray) -> np.ndarray:
    """(..., 4, 4) from mrcal rt (..., 6)."""
    import mrcal

    rt = np.asarray(rt, np.float64)
    Rt = mrcal.Rt_from_rt(rt)
    T = np.zeros(rt.shape[:-1] + (4, 4))
    T[..., :3, :3] = Rt[..., :3, :]
    T[..., :3, 3] = Rt[..., 3, :]
    T[..., 3, 3] = 1.0
    return T


def rt_from_matrix(T: np.ndarray) -> np.ndarray:
    """mrcal rt (..., 6) from (..., 4, 4)."""
    import mrcal

    T = np.asarray(T, np.float64)
    Rt = np.concatenate([T[..., :3, :3], T[..., None, :3, 3]], axis=-2)
    return mrcal.rt_from_Rt(Rt)


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid (..., 4, 4) transforms (exact for rotations, no general inverse)."""
    T = np.asarray(T, np.float64)
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray | None = None) -> np.ndarray:
    """Angle (degrees) of the rotation R_a (or of R_aᵀ R_b); accepts (..., 3, 3) or (..., 4, 4)."""
    A = np.asarray(R_a, np.float64)[..., :3, :3]
    if R_b is not None:
        A = np.swapaxes(A, -1, -2) @ np.asarray(R_b, np.float64)[..., :3, :3]
    c = (np.trace(A, axis1=-2, axis2=-1) - 1.0) / 2.0
    # arccos is ill-conditioned near 0: use the skew part as well
    s = 0.5 * np.linalg.norm(np.stack([A[..., 2, 1] - A[..., 1, 2], A[..., 0, 2] - A[..., 2, 0], A[..., 1, 0] - A[..., 0, 1]], -1), axis=-1)
    return np.degrees(np.arctan2(s, np.clip(c, -1, 1)))


def mean_rotation(Rs: np.ndarray) -> np.ndarray:
    """Chordal L2 mean (3, 3) of rotations (N, 3, 3): projection of their sum onto SO(3)."""
    M = np.sum(np.asarray(Rs, np.float64)[..., :3, :3], axis=0)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def camera_center(cam_from_world: np.ndarray) -> np.ndarray:
    """Optical centre in the world frame (..., 3) of cam_from_world (..., 4, 4)."""
    return invert(cam_from_world)[..., :3, 3]


def make_model(lensmodel: str, intrinsics: np.ndarray, imagersize, cam_from_world: np.ndarray | None = None):
    """An ``mrcal.cameramodel`` from parts; imagersize is (W, H)."""
    import mrcal

    T = np.eye(4) if cam_from_world is None else np.asarray(cam_from_world, np.float64)
    return mrcal.cameramodel(
        intrinsics=(lensmodel, np.asarray(intrinsics, np.float64)),
        imagersize=np.asarray(imagersize, np.int32),
        rt_cam_ref=rt_from_matrix(T),
    )


def cam_from_world_of(model) -> np.ndarray:
    """(4, 4) cam_from_world of an mrcal model (its extrinsics ``rt_cam_ref``)."""
    return matrix_from_rt(model.extrinsics_rt_fromref())


def with_cam_from_world(model, cam_from_world: np.ndarray):
    """The model with its extrinsics replaced (optimisation inputs kept). Modifies and returns it."""
    model.extrinsics_rt_fromref(rt_from_matrix(cam_from_world))
    return model


def load_model(path: str | os.PathLike):
    """Read a ``.cameramodel`` file, naming the file in any error."""
    import mrcal

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"camera model {str(path)!r} does not exist")
    try:
        return mrcal.cameramodel(str(path))
    except Exception as exc:  # mrcal raises plain Exceptions for malformed files
        raise ConfigError(f"camera model {str(path)!r} cannot be read: {exc}") from exc


def save_model(path: str | os.PathLike, model, *, note: str | None = None) -> Path:
    """Write a ``.cameramodel`` atomically (temporary name, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    model.write(str(tmp), note=note)
    os.replace(tmp, path)
    return path


def flip_model_horizontally(lensmodel: str, intrinsics: np.ndarray, imagersize) -> np.ndarray:
    """Intrinsics of the camera that sees the horizontally flipped image.

    If camera (lensmodel, intrinsics) projects ``p`` to ``(x, y)``, the returned
    intrinsics project ``diag(−1, 1, 1)·p`` to ``(W − 1 − x, y)``: ``cx' = W − 1 − cx``
    and the odd-in-x distortion terms change sign (OpenCV ``p2``; thin prism ``s1, s2``).
    """
    if lensmodel not in FLIPPABLE_LENSMODELS:
        raise CalibrationError(f"lens model {lensmodel} cannot be mirrored; use one of {FLIPPABLE_LENSMODELS}")
    out = np.array(intrinsics, np.float64)
    W = float(imagersize[0])
    out[2] = W - 1.0 - out[2]
    if lensmodel != "LENSMODEL_PINHOLE":
        out[4 + 3] = -out[4 + 3]  # p2
    if lensmodel == "LENSMODEL_OPENCV12":
        out[4 + 8] = -out[4 + 8]  # s1
        out[4 + 9] = -out[4 + 9]  # s2
    return out
