"""Direct reflection: projector → diffuse surface → camera, with a small blur and shadows.

For camera pixel i seeing diffuse point X (possibly through mirrors and glass, with
throughput τ), the entry for projector pixel j is

    T[i, j] = τ · ρ(X)/π · cos θ_p / d_p² · Ω_i · Ŝ · w_ij

where θ_p is the angle between the surface normal and the direction to the projector,
d_p the distance to it (m), and w_ij a Gaussian footprint (σ = ``blur_px`` projector
pixels) over the 3×3 projector pixels around X's projection, normalised to sum 1.
With shadows on, X must be visible from the projector centre.
"""

from __future__ import annotations

import numpy as np

from reflectance6d.transport import SparseTransport

from ..operators import SparseOperator
from ..tracer import SurfaceHits, Tracer, ViewRays

__all__ = ["operator"]


def operator(tracer: Tracer, view: ViewRays, hits: SurfaceHits, *, shadows: bool) -> SparseOperator:
    scene = tracer.scene
    proj = scene.projector
    hp, wp = proj.shape
    n_cam = view.shape[0] * view.shape[1]
    sel = tracer.kinds[hits.obj] == "diffuse" if hits.obj.size else np.zeros(0, bool)
    X, n, obj, thr, ray = hits.point[sel], hits.normal[sel], hits.obj[sel], hits.throughput[sel], hits.ray[sel]
    cp = proj.center_in_world
    L = cp - X
    dp = np.linalg.norm(L, axis=1)
    cosp = np.einsum("ij,ij->i", n, L) / np.maximum(dp, 1e-300)
    q, front = proj.project_world(X)
    ok = (cosp > 0) & front
    qx, qy = np.where(ok, q[:, 0], -10), np.where(ok, q[:, 1], -10)
    ok &= (qx >= -0.5) & (qx < wp - 0.5) & (qy >= -0.5) & (qy < hp - 0.5)
    if shadows and ok.any():
        idx = np.flatnonzero(ok)
        ok[idx] = tracer.visible(X[idx] + 1e-6 * L[idx] / dp[idx, None], np.broadcast_to(cp, (idx.size, 3)))
    X, obj, thr, ray, cosp, dp, qx, qy = (a[ok] for a in (X, obj, thr, ray, cosp, dp, qx, qy))
    base = thr * tracer.albedo(obj, X) / np.pi * (cosp / dp**2 * view.omega[ray] * view.s_hat)[:, None]
    return SparseOperator(footprint_matrix(ray, qx, qy, base, (n_cam, hp * wp), proj.shape, scene.blur_px))


def footprint_matrix(rows, qx, qy, values, shape, grid_shape, sigma) -> SparseTransport:
    """Spread each (row, point (qx, qy), value (N, C)) over the 3×3 grid pixels around the
    point with normalised Gaussian weights (σ in grid pixels)."""
    h, w = grid_shape
    x0 = np.rint(qx).astype(np.int64)
    y0 = np.rint(qy).astype(np.int64)
    offs = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    wts = np.stack([np.exp(-((x0 + dx - qx) ** 2 + (y0 + dy - qy) ** 2) / (2 * sigma**2)) for dy, dx in offs], axis=1)
    wts /= wts.sum(axis=1, keepdims=True)
    R, C, V = [], [], []
    for k, (dy, dx) in enumerate(offs):
        xs, ys = x0 + dx, y0 + dy
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        R.append(rows[inside])
        C.append(ys[inside] * w + xs[inside])
        V.append(values[inside] * wts[inside, k, None])
    return SparseTransport.from_coo(np.concatenate(R), np.concatenate(C), np.concatenate(V), shape)
