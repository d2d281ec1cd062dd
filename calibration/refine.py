"""Reprojection refinement with outlier rejection (shared by hand-eye and gantry solves)."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

__all__ = ["refine_reprojection"]


def refine_reprojection(
    project: Callable[[np.ndarray, Sequence[np.ndarray]], list[np.ndarray]],
    x0: np.ndarray,
    masks: Sequence[np.ndarray],
    *,
    outlier_px: float = 1.0,
    k_sigma: float = 4.0,
) -> tuple[np.ndarray, list[np.ndarray], int]:
    """Levenberg–Marquardt on reprojection residuals, then again without the outliers.

    project(x, masks) returns, per view, the (K, 2) pixel residuals of the points its
    boolean mask selects. After the first solve, points whose residual exceeds
    ``max(outlier_px, k_sigma · RMS)`` are dropped (a mis-detected corner would otherwise
    pull the solution). Returns the solution, the inlier masks and the number dropped.
    """
    from scipy.optimize import least_squares

    def solve(x, m):
        return least_squares(lambda v: np.concatenate([r.ravel() for r in project(v, m)]), x, method="lm", xtol=1e-12, ftol=1e-12).x

    masks = [np.asarray(m, bool) for m in masks]
    x = solve(np.asarray(x0, np.float64), masks)
    res = project(x, masks)
    allr = np.concatenate([r.reshape(-1, 2) for r in res])
    rms = float(np.sqrt(np.mean(np.sum(allr**2, -1)))) if allr.size else 0.0
    limit = max(outlier_px, k_sigma * rms)
    kept, dropped = [], 0
    for m, r in zip(masks, res):
        bad = np.linalg.norm(r, axis=-1) > limit
        k = m.copy()
        k[np.flatnonzero(m)[bad]] = False
        dropped += int(bad.sum())
        kept.append(k)
    if dropped:
        x = solve(x, kept)
    return x, kept, dropped
