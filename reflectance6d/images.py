"""Writing and reading images: OpenEXR (linear float) and PNG previews (tone-mapped)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .errors import ShapeError

__all__ = ["write_exr", "read_exr", "write_png_preview", "read_image", "tonemap"]


def _as_hwc(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 3):
        raise ShapeError(f"image has shape {np.shape(image)}, expected (H, W), (H, W, 1) or (H, W, 3)")
    return a


def write_exr(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Linear float32 OpenEXR: channel ``Y`` for one channel, ``R, G, B`` for three."""
    import OpenEXR

    a = _as_hwc(image).astype(np.float32)
    path = Path(path)
    if a.shape[2] == 1:
        channels = {"Y": np.ascontiguousarray(a[:, :, 0])}
    else:
        channels = {"RGB": np.ascontiguousarray(a)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    tmp = path.with_name(path.name + ".partial.exr")
    with OpenEXR.File(header, channels) as f:
        f.write(str(tmp))
    os.replace(tmp, path)
    return path


def read_exr(path: str | os.PathLike) -> np.ndarray:
    """(H, W, C) float32 from an OpenEXR file written by :func:`write_exr` or any RGB/Y EXR."""
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        ch = f.channels()
        if "RGB" in ch:
            return np.asarray(ch["RGB"].pixels, np.float32)
        if "RGBA" in ch:
            return np.asarray(ch["RGBA"].pixels, np.float32)[:, :, :3]
        if "Y" in ch:
            return np.asarray(ch["Y"].pixels, np.float32)[:, :, None]
        if {"R", "G", "B"} <= set(ch):
            return np.stack([np.asarray(ch[c].pixels, np.float32) for c in "RGB"], axis=2)
        raise ShapeError(f"{str(path)!r} has channels {sorted(ch)}; expected Y or R, G, B")


def tonemap(image: np.ndarray, *, percentile: float = 99.5, gamma: float = 2.2) -> np.ndarray:
    """8-bit preview: scale so the given percentile maps to white, then gamma."""
    a = _as_hwc(image).astype(np.float64)
    a = np.where(np.isfinite(a), a, 0.0)
    pos = a[a > 0]
    scale = np.percentile(pos, percentile) if pos.size else 1.0
    scale = scale if scale > 0 else 1.0
    out = np.clip(a / scale, 0, 1) ** (1.0 / gamma)
    return np.rint(out * 255).astype(np.uint8)


def write_png_preview(path: str | os.PathLike, image: np.ndarray, **tonemap_options) -> Path:
    """Tone-mapped 8-bit PNG (RGB order in, written correctly for OpenCV's BGR)."""
    path = Path(path)
    t = tonemap(image, **tonemap_options)
    if t.shape[2] == 3:
        t = t[:, :, ::-1]
    if not cv2.imwrite(str(path), t):
        raise OSError(f"could not write PNG {str(path)!r}")
    return path


def read_image(path: str | os.PathLike) -> np.ndarray:
    """(H, W, C) float32 from EXR (linear) or PNG/TIFF (8/16-bit scaled to [0, 1], RGB order)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image {str(path)!r} does not exist")
    if path.suffix.lower() == ".exr":
        return read_exr(path)
    a = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise ShapeError(f"{str(path)!r} is not a readable image")
    scale = 65535.0 if a.dtype == np.uint16 else 255.0 if a.dtype == np.uint8 else 1.0
    a = a.astype(np.float32) / scale
    if a.ndim == 3:
        a = a[:, :, :3][:, :, ::-1]
    return _as_hwc(np.ascontiguousarray(a))
