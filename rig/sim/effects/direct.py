"""Direct reflection: projector → diffuse surface → camera, with a small blur and shadows.

For camera pixel i seeing diffuse point X (possibly through mirrors and glass, with
throughput τ), the entry for projector pixel j is

    T[i, j] = τ · ρ(X)/π · cos θ_p / d_p² · Ω_i · Ŝ · w_ij

where θ_p is the angle between the surface normal and the direction to the projector,
d_p the distance to it (m), and w_ij the fraction of the camera pixel's footprint that
falls on projector pixel j. The footprint is a Gaussian in projector coordinates with
covariance ``J Jᵀ / 12 + σ² I``: J (2 × 2) maps camera-pixel steps to projector-pixel
steps on X's tangent plane (found from the neighbouring pixels' rays) and σ =
``blur_px`` is the projector's blur; it is evaluated over the projector pixels within
``FOOTPRINT_RADIUS`` of X's projection and normalised to sum 1. Paths through glass or
scene mirrors use the isotropic blur alone. Matching footprints are what make the
sampled transport reciprocal (the cylinder scene's Appendix A check).
With shadows on, X must be visible from the projector centre.
"""

from __future__ import annotations

import numpy as np

from reflectance6d.transport import SparseTransport

from ..operators import SparseOperator
from ..tracer import SurfaceHits, Tracer, ViewRays

__all__ = ["operator", "footprint_matrix", "FOOTPRINT_RADIUS"]

#: half-size (projector pixels) of the window a camera pixel's footprint may cover
FOOTPRINT_RADIUS = 3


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
    X, n, obj, thr, ray, cosp, dp, qx, qy = (a[ok] for a in (X, n, obj, thr, ray, cosp, dp, qx, qy))
    spec = hits.specular[sel][ok]
    base = thr * tracer.albedo(obj, X) / np.pi * (cosp / dp**2 * view.omega[ray] * view.s_hat)[:, None]
    cov = np.zeros((X.shape[0], 2, 2))
    plain = spec == 0
    if plain.any():
        J = _footprint_jacobian(view, ray[plain], X[plain], n[plain], proj)
        cov[plain] = np.einsum("nij,nkj->nik", J, J) / 12.0
    cov += scene.blur_px**2 * np.eye(2)
    return SparseOperator(footprint_matrix(ray, qx, qy, base, (n_cam, hp * wp), proj.shape, cov))


def _footprint_jacobian(view: ViewRays, ray, X, n, proj) -> np.ndarray:
    """(N, 2, 2) d(projector pixel)/d(camera pixel) on the tangent plane at X."""
    h, w = view.shape
    y, x = np.divmod(ray, w)
    J = np.zeros((ray.size, 2, 2))
    for col, (dy, dx) in enumerate(((0, 1), (1, 0))):
        lo_y, lo_x = np.clip(y - dy, 0, h - 1), np.clip(x - dx, 0, w - 1)
        hi_y, hi_x = np.clip(y + dy, 0, h - 1), np.clip(x + dx, 0, w - 1)
        steps = (hi_y - lo_y) + (hi_x - lo_x)
        pts = []
        for yy, xx in ((lo_y, lo_x), (hi_y, hi_x)):
            r = yy * w + xx
            o, d = view.origins[r], view.dirs[r]
            denom = np.einsum("ij,ij->i", d, n)
            t = np.einsum("ij,ij->i", X - o, n) / np.where(np.abs(denom) > 1e-12, denom, 1e-12)
            q, _ = proj.project_world(o + t[:, None] * d)
            pts.append(q)
        diff = (pts[1] - pts[0]) / np.maximum(steps, 1)[:, None]
        J[:, :, col] = np.where(np.isfinite(diff), diff, 0.0)
    # a grazing view can stretch the footprint beyond the window: cap it
    return np.clip(J, -FOOTPRINT_RADIUS, FOOTPRINT_RADIUS)


def footprint_matrix(rows, qx, qy, values, shape, grid_shape, cov) -> SparseTransport:
    """Spread each (row, point (qx, qy), value (N, C)) over the grid pixels within
    FOOTPRINT_RADIUS of the point with normalised Gaussian weights of covariance cov
    (N, 2, 2) in grid pixels² (x, y order). Weights below 1e-4 of the peak are dropped."""
    h, w = grid_shape
    x0 = np.rint(qx).astype(np.int64)
    y0 = np.rint(qy).astype(np.int64)
    inv = np.linalg.inv(cov)  # 2×2 symmetric positive definite, well conditioned (≥ σ² I)
    rad = FOOTPRINT_RADIUS
    offs = [(dy, dx) for dy in range(-rad, rad + 1) for dx in range(-rad, rad + 1)]
    ex = np.stack([x0 + dx - qx for dy, dx in offs], axis=1)
    ey = np.stack([y0 + dy - qy for dy, dx in offs], axis=1)
    m2 = inv[:, 0, 0, None] * ex**2 + 2 * inv[:, 0, 1, None] * ex * ey + inv[:, 1, 1, None] * ey**2
    wts = np.exp(-0.5 * m2)
    wts[wts < 1e-4 * wts.max(axis=1, keepdims=True)] = 0.0
    wts /= wts.sum(axis=1, keepdims=True)
    R, C, V = [], [], []
    for k, (dy, dx) in enumerate(offs):
        xs, ys = x0 + dx, y0 + dy
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h) & (wts[:, k] > 0)
        R.append(rows[inside])
        C.append(ys[inside] * w + xs[inside])
        V.append(values[inside] * wts[inside, k, None])
    return SparseTransport.from_coo(np.concatenate(R), np.concatenate(C), np.concatenate(V), shape)
