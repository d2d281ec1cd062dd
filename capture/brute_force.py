"""Brute-force capture (the seed's Section 2): light one projector square at a time.

With ``square=1`` every frame lights one projector pixel and fills one column of T.
A larger square (e.g. 3×3, as in the seed's card scene) lights a ``square × square``
block and measures the transport at that block resolution (one level whose grid has
square blocks), so a dual image has one pixel per square.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError
from reflectance6d.transport import BlockGrid, SparseTransport, Transport, TransportLevel

from .plan import Method, Plan, register_method

__all__ = ["BruteForce", "BruteForceSettings"]


@dataclass(frozen=True)
class BruteForceSettings:
    """square : side of the lit square in projector pixels (1 = single pixels)
    threshold : entries with every channel at or below this (linear units) are dropped;
        None = 3 × the rig's measured noise sigma, 0 keeps every non-zero value
    threshold_sigmas : multiple of the noise sigma used when threshold is None
    """

    square: int = 1
    threshold: float | None = None
    threshold_sigmas: float = 3.0


class BruteForcePlan(Plan):
    def __init__(self, projector_shape, camera_shapes, channels, settings: BruteForceSettings):
        super().__init__(projector_shape, camera_shapes, channels)
        if settings.square < 1:
            raise ConfigError(f"square={settings.square} must be >= 1")
        self.settings = settings
        self.grid = BlockGrid.uniform(self.projector_shape, settings.square)
        self._next = 0
        self._threshold = float(settings.threshold or 0.0)
        # per camera: lists of (rows, cols, values) chunks
        self._entries = [([], [], []) for _ in self.camera_shapes]

    def next_pattern(self):
        if self._next >= self.grid.n_blocks:
            return None
        return self.grid.block_mask([self._next]).astype(np.float32)

    def observe(self, frames):
        col = self._next
        for k, f in enumerate(frames):
            flat = f.reshape(-1, self.channels)
            rows = np.flatnonzero(np.any(np.abs(flat) > self._threshold, axis=1))
            rows = rows[np.any(flat[rows] != 0, axis=1)]
            r, c, v = self._entries[k]
            r.append(rows)
            c.append(np.full(rows.size, col, np.int64))
            v.append(flat[rows].astype(np.float32))
        self._next += 1
        self.frames_observed += 1

    def result(self):
        out = []
        for (r, c, v), shape in zip(self._entries, self.camera_shapes):
            n_cam = shape[0] * shape[1]
            if r:
                m = SparseTransport.from_coo(np.concatenate(r), np.concatenate(c), np.concatenate(v), (n_cam, self.grid.n_blocks))
            else:
                m = SparseTransport.empty((n_cam, self.grid.n_blocks), self.channels)
            out.append(Transport(shape, self.projector_shape, (TransportLevel(self.grid, m),), {"method": "brute-force"}))
        return out


@register_method
class BruteForce(Method):
    name = "brute-force"
    Settings = BruteForceSettings

    def plan(self, projector_shape, camera_shapes, *, channels=1, settings=None):
        return BruteForcePlan(projector_shape, camera_shapes, channels, settings or BruteForceSettings())
