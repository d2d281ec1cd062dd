"""Errors of a captured field against the ground truth.

All measures are relative RMS, ``‖x̂ − x‖₂ / ‖x‖₂`` over every pixel, channel and view
(float64 sums), of three relit images:

- **primal**: camera images ``c = T p`` under random test illuminations ``p`` (uniform
  in [0, 1] per projector pixel and channel), pooled over the illuminations and views;
- **floodlit dual**: ``p'' = Tᵀ 1`` of every view (each view's camera fully lit),
  pooled over views;
- **area light**: one dual image relit by an area light, computed by
  :func:`reflectance6d.relight.dual`. With one view the area light is a uniform disk of
  camera pixels (centre (0.4 W, 0.45 H), radius 0.3 min(H, W), a one-pixel soft edge);
  with several views (arrays, mirror arrays, moving cameras) it is uniform over every
  camera and weighted over the views: weight 1 for the first half of the views, 0.25
  for the rest (a soft area light over part of the array).

Dual images use box upsampling of coarse levels (exact block energy) for estimate and
truth alike. ``energy`` is the captured total over the true total (all entries,
channels and views): the floodlit image's energy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from reflectance6d.errors import ShapeError
from reflectance6d.transport import Transport

__all__ = [
    "Scores",
    "relative_rms",
    "random_patterns",
    "primal_error",
    "floodlit_dual_error",
    "area_light",
    "area_light_images",
    "energy_ratio",
    "score_field",
]

#: upsampling of coarse levels in every dual image of the report
UPSAMPLE = "box"


@dataclass(eq=False)
class Scores:
    """primal, dual, area : relative RMS errors; energy : captured / true energy;
    area_image, area_truth : (Hp, Wp, C) float64 area-light relit images."""

    primal: float
    dual: float
    area: float
    energy: float
    area_image: np.ndarray = field(repr=False, default=None)
    area_truth: np.ndarray = field(repr=False, default=None)


def relative_rms(estimate: np.ndarray, truth: np.ndarray) -> float:
    """‖estimate − truth‖₂ / ‖truth‖₂ in float64; 0 if both are 0, inf if only truth is."""
    e = np.asarray(estimate, np.float64)
    t = np.asarray(truth, np.float64)
    if e.shape != t.shape:
        raise ShapeError(f"estimate has shape {e.shape}, truth {t.shape}")
    num, den = _sq(e - t), _sq(t)
    return _ratio(num, den)


def _sq(a: np.ndarray) -> float:
    return float(np.sum(np.square(a, dtype=np.float64)))


def _ratio(num: float, den: float) -> float:
    if den > 0:
        return math.sqrt(num / den)
    return 0.0 if num == 0 else math.inf


def _pairs(estimates: Sequence[Transport], truths: Sequence[Transport]) -> list[tuple[Transport, Transport]]:
    if len(estimates) != len(truths):
        raise ShapeError(f"{len(estimates)} captured views for {len(truths)} true views")
    for k, (e, t) in enumerate(zip(estimates, truths)):
        if e.camera_shape != t.camera_shape or e.projector_shape != t.projector_shape or e.channels != t.channels:
            raise ShapeError(
                f"view {k}: captured transport {e.camera_shape}×{e.projector_shape}×{e.channels} does not "
                f"match the truth {t.camera_shape}×{t.projector_shape}×{t.channels}"
            )
    return list(zip(estimates, truths))


def random_patterns(projector_shape: tuple[int, int], channels: int, n: int, *, rng: np.random.Generator) -> np.ndarray:
    """(n, Hp, Wp, C) float64 test illuminations, uniform in [0, 1]."""
    if n < 1:
        raise ShapeError(f"need at least one test illumination, got n={n}")
    return rng.uniform(0.0, 1.0, (int(n), *projector_shape, int(channels)))


def primal_error(estimates: Sequence[Transport], truths: Sequence[Transport], patterns: np.ndarray) -> float:
    """Relative RMS of ``c = T p`` pooled over patterns (n, Hp, Wp, C) and views."""
    num = den = 0.0
    for e, t in _pairs(estimates, truths):
        for p in patterns:
            a, b = e.primal(p), t.primal(p)
            num += _sq(a - b)
            den += _sq(b)
    return _ratio(num, den)


def floodlit_dual_error(estimates: Sequence[Transport], truths: Sequence[Transport]) -> float:
    """Relative RMS of every view's floodlit dual image ``Tᵀ 1``, pooled over views."""
    num = den = 0.0
    for e, t in _pairs(estimates, truths):
        light = np.ones(e.camera_shape)
        a, b = e.dual(light, upsample=UPSAMPLE), t.dual(light, upsample=UPSAMPLE)
        num += _sq(a - b)
        den += _sq(b)
    return _ratio(num, den)


def area_light(camera_shapes: Sequence[tuple[int, int]]) -> list[np.ndarray | float]:
    """The report's area light, one entry per view (see the module text): a disk
    pattern (Hc, Wc) for a single view, else a weight per view."""
    n = len(camera_shapes)
    if n == 0:
        raise ShapeError("an area light needs at least one view")
    if n == 1:
        from reflectance6d.relight import spot_pattern

        h, w = camera_shapes[0]
        return [spot_pattern((h, w), (0.4 * w, 0.45 * h), 0.3 * min(h, w), edge_px=1.0)]
    half = math.ceil(n / 2)
    return [1.0 if k < half else 0.25 for k in range(n)]


def area_light_images(estimates: Sequence[Transport], truths: Sequence[Transport]) -> tuple[np.ndarray, np.ndarray]:
    """(estimate, truth) dual images (Hp, Wp, C) under :func:`area_light`, relit by
    :func:`reflectance6d.relight.dual` over every view (keys ``k:0``)."""
    from reflectance6d.relight import dual

    pairs = _pairs(estimates, truths)
    lights = area_light([e.camera_shape for e, _ in pairs])
    keys = [f"{k}:0" for k in range(len(pairs))]
    lmap = dict(zip(keys, lights))
    est = dual({k: e for k, (e, _) in zip(keys, pairs)}, lmap, upsample=UPSAMPLE)
    tru = dual({k: t for k, (_, t) in zip(keys, pairs)}, lmap, upsample=UPSAMPLE)
    return est, tru


def energy_ratio(estimates: Sequence[Transport], truths: Sequence[Transport]) -> float:
    """Σ captured entries / Σ true entries over all views and channels (nan if the truth is 0)."""
    pairs = _pairs(estimates, truths)
    e = math.fsum(float(x.energy().sum()) for x, _ in pairs)
    t = math.fsum(float(y.energy().sum()) for _, y in pairs)
    return e / t if t != 0 else math.nan


def score_field(estimates: Sequence[Transport], truths: Sequence[Transport], *, test_patterns: int = 8,
                rng: np.random.Generator) -> Scores:
    """All scores of one captured field (views flattened over positions)."""
    pairs = _pairs(estimates, truths)
    t0 = pairs[0][1]
    pats = random_patterns(t0.projector_shape, t0.channels, test_patterns, rng=rng)
    area_est, area_true = area_light_images(estimates, truths)
    return Scores(
        primal=primal_error(estimates, truths, pats),
        dual=floodlit_dual_error(estimates, truths),
        area=relative_rms(area_est, area_true),
        energy=energy_ratio(estimates, truths),
        area_image=area_est,
        area_truth=area_true,
    )
