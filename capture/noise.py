"""The noise threshold, measured from dark frames rather than guessed (the seed's §3.4).

Two entry points:

- :func:`noise_from_dark_frames` — from repeated raw or linear frames taken with no
  projector light (a black pattern, or the lens capped): the per-pixel temporal standard
  deviation, its robust summary over the sensor, and the black level (the mean frame).
- :func:`measure_rig_noise` — through the rig protocol: acquire the black pattern
  ``n_frames`` times; ``acquire`` already subtracts the black frame, so the spread of the
  results is the noise of one acquired image, in the units the planners threshold.

The threshold is ``sigmas × sigma``; a value at or below it counts as "not measured".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError

__all__ = ["NoiseEstimate", "noise_from_dark_frames", "measure_rig_noise"]


@dataclass(frozen=True, eq=False)
class NoiseEstimate:
    """sigma_map : (H, W, C) per-pixel temporal std (ddof = 1), same units as the frames
    sigma : robust sensor-wide std: the median of sigma_map
    black : (H, W, C) mean frame (the black level to subtract)
    n_frames : number of frames it came from
    """

    sigma_map: np.ndarray
    sigma: float
    black: np.ndarray
    n_frames: int

    def threshold(self, sigmas: float = 3.0) -> float:
        """``sigmas × sigma``."""
        if not sigmas >= 0:
            raise ConfigError(f"sigmas={sigmas} must be >= 0")
        return float(sigmas * self.sigma)

    def hot_pixels(self, factor: float = 5.0) -> np.ndarray:
        """(H, W) bool: pixels whose noise exceeds ``factor × sigma`` in any channel."""
        return np.any(self.sigma_map > factor * self.sigma, axis=-1)


def noise_from_dark_frames(frames) -> NoiseEstimate:
    """frames : sequence of >= 2 images (H, W[, C]) or an array (N, H, W[, C])."""
    a = np.asarray(frames, np.float64) if not isinstance(frames, np.ndarray) else frames.astype(np.float64)
    if a.ndim == 3:
        a = a[..., None]
    if a.ndim != 4:
        raise ShapeError(f"dark frames have shape {np.shape(a)}, expected (N, H, W) or (N, H, W, C)")
    if a.shape[0] < 2:
        raise ShapeError(f"need at least 2 dark frames to measure noise, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise ShapeError("dark frames contain NaN or infinite values")
    sigma_map = a.std(axis=0, ddof=1)
    return NoiseEstimate(sigma_map=sigma_map, sigma=float(np.median(sigma_map)), black=a.mean(axis=0), n_frames=a.shape[0])


def measure_rig_noise(rig, *, n_frames: int = 8) -> list[NoiseEstimate]:
    """Acquire the black pattern ``n_frames`` times; one estimate per camera."""
    if n_frames < 2:
        raise ConfigError(f"n_frames={n_frames} must be >= 2")
    black = np.zeros(tuple(rig.projector_shape), np.float32)
    shots = [rig.acquire(black) for _ in range(n_frames)]
    return [noise_from_dark_frames(np.stack([s[k] for s in shots])) for k in range(len(rig.camera_shapes))]
