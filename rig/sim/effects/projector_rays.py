"""Rays leaving the projector, shared by the projector-side effects."""

from __future__ import annotations

import numpy as np

from ..tracer import SurfaceHits, Tracer, trace_specular

__all__ = ["trace_projector"]


def trace_projector(tracer: Tracer, samples: int = 1) -> tuple[SurfaceHits, np.ndarray, np.ndarray]:
    """Trace ``samples²`` rays per projector pixel to the first diffuse/subsurface surface.

    Returns (hits, pixel (R,) projector pixel index of every ray, flux (R,) flux per
    ray = Ω_pj / samples² with unit projector intensity).
    """
    proj = tracer.scene.projector
    grid = proj.pixel_grid()
    omega = proj.pixel_solid_angle(grid)
    s = int(samples)
    offs = (np.arange(s) + 0.5) / s - 0.5
    oy, ox = np.meshgrid(offs, offs, indexing="ij")
    q = (grid[:, None, :] + np.stack([ox.ravel(), oy.ravel()], axis=1)[None]).reshape(-1, 2)
    pixel = np.repeat(np.arange(grid.shape[0]), s * s)
    dirs, origin = proj.rays_in_world(q)
    hits = trace_specular(tracer, origin, dirs, np.ones((dirs.shape[0], tracer.scene.channels)))
    return hits, pixel, np.repeat(omega / (s * s), s * s)
