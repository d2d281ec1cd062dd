"""Subsurface scattering: light entering a translucent object at Y leaves at X nearby.

Diffusion profile ``R(r) = exp(−r/ℓ) / (2π ℓ²)`` (integrates to 1 over the plane),
truncated at r = 5ℓ, ℓ the material's ``mean_free_path`` (m). Projector pixel j's
rays land at Y with flux Φ; camera pixel i sees X on the same object:

    T[i, j] += τ_i · ρ/π · Φ · R(|X − Y|) · Ω_i Ŝ

Every entry within the radius is kept, so rows have many non-zeros.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from reflectance6d.transport import SparseTransport

from ..operators import SparseOperator
from ..tracer import SurfaceHits, Tracer, ViewRays
from .projector_rays import trace_projector

__all__ = ["operators", "CUTOFF"]

CUTOFF = 5.0


def operators(tracer: Tracer, views: list[ViewRays], cam_hits: list[SurfaceHits]) -> list[SparseOperator]:
    scene = tracer.scene
    n_proj = scene.projector.shape[0] * scene.projector.shape[1]
    hits, pixel, flux = trace_projector(tracer, 1)
    out = []
    for v, h in zip(views, cam_hits):
        n_cam = v.shape[0] * v.shape[1]
        R, C, V = [], [], []
        for k, o in enumerate(tracer.objects):
            if o.material.kind != "subsurface":
                continue
            ps = hits.obj == k
            cs = h.obj == k
            if not ps.any() or not cs.any():
                continue
            ell = o.material.mean_free_path
            Y = hits.point[ps]
            X = h.point[cs]
            pairs = cKDTree(X).sparse_distance_matrix(cKDTree(Y), CUTOFF * ell, output_type="ndarray")
            r = pairs["v"]
            xi, yj = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
            prof = np.exp(-r / ell) / (2 * np.pi * ell**2)
            rho = o.material.albedo
            thr_c = h.throughput[cs][xi]
            thr_p = hits.throughput[ps][yj]
            phi = flux[hits.ray[ps]][yj]
            val = thr_c * thr_p * rho / np.pi * (phi * prof * v.omega[h.ray[cs]][xi] * v.s_hat)[:, None]
            R.append(h.ray[cs][xi])
            C.append(pixel[hits.ray[ps]][yj])
            V.append(val)
        if R:
            m = SparseTransport.from_coo(np.concatenate(R), np.concatenate(C), np.concatenate(V), (n_cam, n_proj))
        else:
            m = SparseTransport.empty((n_cam, n_proj), scene.channels)
        out.append(SparseOperator(m))
    return out
