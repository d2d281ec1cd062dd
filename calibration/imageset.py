"""Reading calibration images from files and detecting the board in each.

Errors name the offending file: an unreadable image, an image whose size differs from
the others of the same camera, an image in which no board corners were found (unless
``skip_empty``, which drops it with a warning instead).
"""

from __future__ import annotations

import glob
import os
import sys
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from reflectance6d.errors import CalibrationError, ConfigError
from reflectance6d.progress import Progress

from .boards import BoardSpec
from .detect import DetectSettings, count_corners, detect_corners

__all__ = ["IMAGE_SUFFIXES", "expand_images", "read_gray", "detect_files", "frame_name"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".bmp", ".pgm", ".ppm")


def frame_name(path: str | os.PathLike) -> str:
    """The frame name of an image: its file name without suffix."""
    return Path(path).stem


def expand_images(items: Iterable[str | os.PathLike]) -> list[Path]:
    """Image paths from files, directories (their images, sorted) and glob patterns."""
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise ConfigError(f"directory {str(p)!r} holds no images ({', '.join(IMAGE_SUFFIXES)})")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            g = sorted(Path(x) for x in glob.glob(str(item)))
            if not g:
                raise ConfigError(f"no image matches {str(item)!r}")
            out.extend(g)
    names = [frame_name(p) for p in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"image names must be unique per camera; repeated: {dup[:5]}")
    return out


def read_gray(path: str | os.PathLike) -> np.ndarray:
    """(H, W) float32 in [0, 1] (luminance) from an image file (PNG/JPEG/TIFF/EXR)."""
    from reflectance6d.images import read_image

    img = read_image(path)
    if img.shape[2] == 3:
        img = img @ np.array([0.299, 0.587, 0.114], np.float32)
    else:
        img = img[:, :, 0]
    return np.ascontiguousarray(img, np.float32)


def detect_files(
    paths: Sequence[Path],
    board: BoardSpec,
    *,
    mirrored: bool = False,
    settings: DetectSettings = DetectSettings(),
    skip_empty: bool = False,
    label: str = "detect",
    show_progress: bool = True,
    imagersize: tuple[int, int] | None = None,
) -> tuple[dict[str, np.ndarray], tuple[int, int]]:
    """Board corners in every image: ``{frame name: (H, W, 3) grid}`` and the (W, H) size.

    Raises CalibrationError naming the image when sizes differ or (without
    ``skip_empty``) no corners were found.
    """
    out: dict[str, np.ndarray] = {}
    size = imagersize
    first = None
    with Progress(label, len(paths), enabled=show_progress) as prog:
        for p in paths:
            img = read_gray(p)
            wh = (img.shape[1], img.shape[0])
            if size is None:
                size, first = wh, p
            elif wh != tuple(size):
                ref = f"{str(first)!r}" if first is not None else "the camera model"
                raise CalibrationError(f"image {str(p)!r} is {wh[0]}x{wh[1]} but {ref} is {size[0]}x{size[1]}; all images of one camera must have the same size")
            obs = detect_corners(img, board, mirrored=mirrored, settings=settings)
            if count_corners(obs) == 0:
                msg = f"no board corners found in image {str(p)!r}"
                if not skip_empty:
                    raise CalibrationError(msg + " (check the board spec, focus and exposure, or pass --skip-empty to ignore such images)")
                print(f"warning: {msg}; skipped", file=sys.stderr)
            else:
                out[frame_name(p)] = obs
            prog.update()
    return out, size
