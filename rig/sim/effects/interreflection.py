"""Diffuse inter-reflection by patch radiosity, kept factored: T = S · M · B.

- Every diffuse surface is cut into patches of about ``patch_size`` metres (centre,
  outward normal n_a, area A_a, albedo ρ_a).
- ``B`` (k × Hp·Wp): direct irradiance on patch a from projector pixel j — the flux
  of j's rays landing on a (through any mirrors/glass) divided by A_a.
- ``F`` (C × k × k): ``F[b, a] = ρ_a/π · A_a · cos θ_a cos θ_b / (r² + A_a/π) · V_ab``,
  the irradiance at b per unit irradiance at a (one-sided: light leaves and arrives on
  the outward sides). ``M = (I − F)⁻¹ F`` sums every bounce (solved, never inverted);
  ``bounces = N`` keeps N terms ``F + F² + …``.
- ``S`` (n_cam × k): camera pixel i sees X_i with throughput τ_i; its indirect
  irradiance is interpolated from the 4 nearest patches on the same object (inverse
  distance weights); ``S[i, b] = τ_i ρ_i/π · Ω_i Ŝ · w_ib``.

The product is dense (every lit pixel reaches every camera pixel) but of rank k, so
rendering costs O(nnz(B) + k² + nnz(S)) per frame and never forms T.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from reflectance6d.transport import SparseTransport

from ..operators import FactoredOperator
from ..tracer import SurfaceHits, Tracer, ViewRays
from .projector_rays import trace_projector

__all__ = ["operators", "Patches", "make_patches"]


class Patches:
    def __init__(self, points, normals, areas, obj, albedo):
        self.points, self.normals, self.areas, self.obj, self.albedo = points, normals, areas, obj, albedo
        self.trees = {int(k): (np.flatnonzero(obj == k), cKDTree(points[obj == k])) for k in np.unique(obj)}

    @property
    def k(self) -> int:
        return self.points.shape[0]

    def nearest(self, obj: np.ndarray, x: np.ndarray, n: int = 1):
        """Patch indices (N, n) and distances (N, n) of the n nearest patches on the same object."""
        idx = np.full((x.shape[0], n), -1, np.int64)
        dist = np.full((x.shape[0], n), np.inf)
        for k, (members, tree) in self.trees.items():
            sel = obj == k
            if not sel.any():
                continue
            m = min(n, members.size)
            d, i = tree.query(x[sel], k=m)
            d = d.reshape(-1, m)
            i = i.reshape(-1, m)
            idx[np.flatnonzero(sel)[:, None], np.arange(m)[None]] = members[i]
            dist[np.flatnonzero(sel)[:, None], np.arange(m)[None]] = d
        return idx, dist


def make_patches(tracer: Tracer, patch_size: float) -> Patches:
    P, N, A, O, R = [], [], [], [], []
    for k, o in enumerate(tracer.objects):
        if o.material.kind != "diffuse":
            continue
        pts, nrm, area, _ = o.shape.patch_grid(patch_size)
        P.append(pts)
        N.append(nrm)
        A.append(area)
        O.append(np.full(pts.shape[0], k))
        R.append(o.material.albedo_at(o.shape.uv(pts), o.texture_size))
    if not P:
        c = tracer.scene.channels
        return Patches(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64), np.zeros((0, c)))
    return Patches(np.concatenate(P), np.concatenate(N), np.concatenate(A), np.concatenate(O), np.concatenate(R))


def form_factors(tracer: Tracer, patches: Patches) -> np.ndarray:
    """(C, k, k) float64 patch-to-patch irradiance transfer F[b, a] (see module doc)."""
    k = patches.k
    P, N, A = patches.points, patches.normals, patches.areas
    a_idx, b_idx = np.meshgrid(np.arange(k), np.arange(k), indexing="xy")
    a_idx, b_idx = a_idx.ravel(), b_idx.ravel()
    off = a_idx != b_idx
    a_idx, b_idx = a_idx[off], b_idx[off]
    d = P[b_idx] - P[a_idx]
    r2 = np.einsum("ij,ij->i", d, d)
    r = np.sqrt(r2)
    w = d / r[:, None]
    cos_a = np.einsum("ij,ij->i", N[a_idx], w)
    cos_b = -np.einsum("ij,ij->i", N[b_idx], w)
    ok = (cos_a > 0) & (cos_b > 0)
    a_idx, b_idx, cos_a, cos_b, r2, w, r = (x[ok] for x in (a_idx, b_idx, cos_a, cos_b, r2, w, r))
    start = P[a_idx] + 1e-6 * w
    vis = tracer.visible(start, P[b_idx] - 1e-6 * w)
    a_idx, b_idx, cos_a, cos_b, r2 = (x[vis] for x in (a_idx, b_idx, cos_a, cos_b, r2))
    geom = A[a_idx] * cos_a * cos_b / (r2 + A[a_idx] / np.pi)
    C = patches.albedo.shape[1]
    F = np.zeros((C, k, k))
    for c in range(C):
        F[c, b_idx, a_idx] = patches.albedo[a_idx, c] / np.pi * geom
    return F


def bounce_matrix(F: np.ndarray, bounces: int) -> np.ndarray:
    """Σ_{n=1..bounces} Fⁿ per channel; bounces = 0 → all, (I − F)⁻¹ F by a linear solve."""
    k = F.shape[1]
    out = np.empty_like(F)
    for c in range(F.shape[0]):
        if bounces == 0:
            out[c] = np.linalg.solve(np.eye(k) - F[c], F[c])
        else:
            acc = F[c].copy()
            term = F[c].copy()
            for _ in range(bounces - 1):
                term = F[c] @ term
                acc += term
            out[c] = acc
    return out


def operators(tracer: Tracer, views: list[ViewRays], cam_hits: list[SurfaceHits], *, patch_size: float, bounces: int, samples: int = 1) -> list[FactoredOperator]:
    scene = tracer.scene
    C = scene.channels
    n_proj = scene.projector.shape[0] * scene.projector.shape[1]
    patches = make_patches(tracer, patch_size)
    k = patches.k
    # B: projector → patch irradiance
    hits, pixel, flux = trace_projector(tracer, samples)
    sel = tracer.kinds[hits.obj] == "diffuse" if hits.obj.size else np.zeros(0, bool)
    pidx, _ = patches.nearest(hits.obj[sel], hits.point[sel], 1)
    pidx = pidx[:, 0]
    outward = np.einsum("ij,ij->i", patches.normals[pidx], hits.normal[sel]) > 0
    rows = pidx[outward]
    vals = hits.throughput[sel][outward] * (flux[hits.ray[sel]][outward] / patches.areas[rows])[:, None]
    B = SparseTransport.from_coo(rows, pixel[hits.ray[sel]][outward], vals, (k, n_proj))
    M = bounce_matrix(form_factors(tracer, patches), bounces)
    out = []
    for v, h in zip(views, cam_hits):
        n_cam = v.shape[0] * v.shape[1]
        s = tracer.kinds[h.obj] == "diffuse" if h.obj.size else np.zeros(0, bool)
        X, n, obj, thr, ray = h.point[s], h.normal[s], h.obj[s], h.throughput[s], h.ray[s]
        m = min(4, max(1, k))
        idx, dist = patches.nearest(obj, X, m)
        wts = 1.0 / np.maximum(dist, 1e-4 * patch_size) ** 2
        wts[idx < 0] = 0
        safe = np.maximum(idx, 0)
        facing = np.einsum("ijk,ik->ij", patches.normals[safe], n) > 0
        wts = np.where(facing, wts, 0.0)
        tot = wts.sum(axis=1, keepdims=True)
        wts = np.where(tot > 0, wts / np.maximum(tot, 1e-300), 0.0)
        base = thr * tracer.albedo(obj, X) / np.pi * (v.omega[ray] * v.s_hat)[:, None]
        R = np.repeat(ray, m)
        Cc = safe.ravel()
        V = np.repeat(base, m, axis=0) * wts.ravel()[:, None]
        S = SparseTransport.from_coo(R, Cc, V, (n_cam, k))
        out.append(FactoredOperator(S, B, M if C > 1 else M[0]))
    return out
