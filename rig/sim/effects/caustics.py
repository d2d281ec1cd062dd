"""Caustics: projector light that reaches a diffuse surface through mirrors or glass.

Traced from the projector (``samples²`` photons per pixel); only paths with at least
one specular interaction count (purely direct light belongs to the direct effect, so
nothing is counted twice). A photon of flux Φ landing at Y with throughput τ adds to
the camera pixel that sees Y (bilinear splat over 2×2 pixels):

    T[i, j] += τ · ρ(Y)/π · Φ · cos θ_c / d_c² · Ŝ

This maps many projector pixels to one camera pixel where light is focused.
"""

from __future__ import annotations

import numpy as np

from reflectance6d.transport import SparseTransport

from ..operators import SparseOperator
from ..tracer import Tracer, ViewRays
from .projector_rays import trace_projector

__all__ = ["operators"]


def operators(tracer: Tracer, views: list[ViewRays], *, samples: int) -> list[SparseOperator]:
    scene = tracer.scene
    n_proj = scene.projector.shape[0] * scene.projector.shape[1]
    hits, pixel, flux = trace_projector(tracer, samples)
    sel = (hits.specular > 0) & (tracer.kinds[hits.obj] == "diffuse") if hits.obj.size else np.zeros(0, bool)
    Y, n, obj, thr, ray = hits.point[sel], hits.normal[sel], hits.obj[sel], hits.throughput[sel], hits.ray[sel]
    base = thr * tracer.albedo(obj, Y) / np.pi * flux[ray][:, None]
    cols = pixel[ray]
    out = []
    for v in views:
        h, w = v.shape
        q, valid = v.project(Y)
        to_eye = v.eye - Y
        dc = np.linalg.norm(to_eye, axis=1)
        cosc = np.einsum("ij,ij->i", n, to_eye) / np.maximum(dc, 1e-300)
        ok = valid & (cosc > 0)
        if ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = tracer.visible(Y[idx] + 1e-6 * to_eye[idx] / dc[idx, None], v.visibility_target(Y[idx]))
        val = base[ok] * (cosc[ok] / dc[ok] ** 2 * v.s_hat * v.mirror_gain)[:, None]
        out.append(SparseOperator(_bilinear_splat(q[ok], cols[ok], val, (h, w), n_proj)))
    return out


def _bilinear_splat(q, cols, values, shape, n_proj) -> SparseTransport:
    h, w = shape
    x0 = np.floor(q[:, 0]).astype(np.int64)
    y0 = np.floor(q[:, 1]).astype(np.int64)
    fx = q[:, 0] - x0
    fy = q[:, 1] - y0
    R, C, V = [], [], []
    for dy, dx, wt in ((0, 0, (1 - fx) * (1 - fy)), (0, 1, fx * (1 - fy)), (1, 0, (1 - fx) * fy), (1, 1, fx * fy)):
        xs, ys = x0 + dx, y0 + dy
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        R.append(ys[inside] * w + xs[inside])
        C.append(cols[inside])
        V.append(values[inside] * wt[inside, None])
    return SparseTransport.from_coo(np.concatenate(R), np.concatenate(C), np.concatenate(V), (h * w, n_proj))
