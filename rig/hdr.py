"""Merging an exposure bracket of raw frames into one linear radiance image.

Raw frames are linear in exposure × light (after a response curve has been applied
for non-linear cameras). Radiance is in DN per second.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from reflectance6d.errors import ShapeError

__all__ = ["merge_linear_hdr", "saturation_margin"]

#: a raw value at or above ``saturation_margin * saturation_dn`` counts as saturated
saturation_margin = 0.98


def merge_linear_hdr(
    frames: Sequence[np.ndarray],
    exposures_s: Sequence[float],
    *,
    saturation_dn: float,
    dark_dn: float | np.ndarray | Sequence[np.ndarray] = 0.0,
) -> np.ndarray:
    """Weighted merge of a bracket into radiance (DN / s).

    frames : K arrays (H, W, C), raw DN, one per exposure
    exposures_s : K exposure times in seconds
    dark_dn : what a black pattern reads, subtracted from each raw frame before
        scaling: a scalar or image for all exposures, or one image per exposure (the
        black frame of a bracket: dark level, which does not scale with exposure, plus
        projector black level and ambient light, which do)
    Each unsaturated sample ``(raw - dark) / t`` is weighted by ``t`` (the inverse
    variance of a shot-noise-limited estimate); saturated samples get weight 0. A
    pixel saturated at every exposure takes the shortest exposure's (clipped) value,
    a lower bound. Returns (H, W, C) float32.
    """
    if len(frames) != len(exposures_s) or not frames:
        raise ShapeError(f"{len(frames)} frames for {len(exposures_s)} exposures")
    t = np.asarray(exposures_s, np.float64)
    if np.any(t <= 0):
        raise ShapeError(f"exposures must be positive, got {t.tolist()}")
    shape = np.shape(frames[0])
    num = np.zeros(shape)
    den = np.zeros(shape)
    limit = saturation_margin * saturation_dn
    if isinstance(dark_dn, (list, tuple)):
        if len(dark_dn) != len(frames):
            raise ShapeError(f"{len(dark_dn)} dark frames for {len(frames)} exposures")
        darks = list(dark_dn)
    else:
        darks = [dark_dn] * len(frames)
    for f, tk, dk in zip(frames, t, darks):
        f = np.asarray(f, np.float64)
        if f.shape != shape:
            raise ShapeError(f"frame shape {f.shape} differs from {shape}")
        ok = f < limit
        w = np.where(ok, tk, 0.0)
        num += w * (f - dk) / tk
        den += w
    k = int(np.argmin(t))
    fallback = (np.asarray(frames[k], np.float64) - darks[k]) / t[k]
    out = np.where(den > 0, num / np.maximum(den, 1e-300), fallback)
    return out.astype(np.float32)
