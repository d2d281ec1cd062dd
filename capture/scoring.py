"""Scoring a captured transport against the ground truth.

Small, dependency-free measures used by the capture tests and benchmark:

- ``primal_error``: relative RMS of primal relighting ``c = T p`` over random test
  illuminations (uniform in [0, 1] per projector pixel),
- ``dual_error``: relative RMS of the floodlit dual image ``p'' = Tᵀ 1`` (box or
  bicubic synthesis of the hierarchical levels),
- ``energy_ratio``: captured energy over true energy per channel.

Relative RMS of an estimate ``x`` against ``x_true`` is ``‖x − x_true‖₂ / ‖x_true‖₂``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from reflectance6d.errors import ShapeError
from reflectance6d.transport import Transport

__all__ = ["relative_rms", "primal_error", "dual_error", "energy_ratio"]


def relative_rms(estimate: np.ndarray, truth: np.ndarray) -> float:
    """‖estimate − truth‖ / ‖truth‖ over all elements (float64); inf if truth is 0."""
    e = np.asarray(estimate, np.float64)
    t = np.asarray(truth, np.float64)
    if e.shape != t.shape:
        raise ShapeError(f"estimate {e.shape} and truth {t.shape} differ in shape")
    den = float(np.sqrt(np.sum(t * t)))
    num = float(np.sqrt(np.sum((e - t) ** 2)))
    return num / den if den > 0 else (0.0 if num == 0 else float("inf"))


def _check(est: Transport, truth: Transport) -> None:
    if est.camera_shape != truth.camera_shape or est.projector_shape != truth.projector_shape:
        raise ShapeError(
            f"captured transport {est.camera_shape}x{est.projector_shape} does not match the truth "
            f"{truth.camera_shape}x{truth.projector_shape}"
        )


def primal_error(est: Transport, truth: Transport, *, n_patterns: int = 8, rng: np.random.Generator | None = None) -> float:
    """Relative RMS of ``T p`` over ``n_patterns`` random patterns (all pooled)."""
    _check(est, truth)
    rng = np.random.default_rng(0) if rng is None else rng
    num = den = 0.0
    for _ in range(n_patterns):
        p = rng.uniform(0.0, 1.0, est.projector_shape)
        a, b = est.primal(p), truth.primal(p)
        num += float(np.sum((a - b) ** 2))
        den += float(np.sum(b * b))
    return float(np.sqrt(num / den)) if den > 0 else float("inf")


def dual_error(est: Transport, truth: Transport, *, upsample: Literal["box", "bicubic"] = "box") -> float:
    """Relative RMS of the floodlit dual image (camera fully lit)."""
    _check(est, truth)
    light = np.ones(est.camera_shape)
    return relative_rms(est.dual(light, upsample=upsample), truth.dual(light, upsample="box"))


def energy_ratio(est: Transport, truth: Transport) -> np.ndarray:
    """(C,) captured energy / true energy."""
    _check(est, truth)
    t = truth.energy()
    return est.energy() / np.where(t != 0, t, np.nan)
