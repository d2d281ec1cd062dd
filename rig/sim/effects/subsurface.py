"""Subsurface scattering: light entering a translucent object at Y leaves at X nearby.

Diffusion profile ``R(r) = exp(−r/ℓ) / (2π ℓ²)`` (integrates to 1 over the plane),
truncated at r = ``CUTOFF``·ℓ, ℓ the material's ``mean_free_path`` (m). The object's
surface is cut into patches of about ℓ (the self term integrates the profile over a patch), and the
transport is kept factored, ``T = S · K · B``:

- ``B`` (k × Hp·Wp): flux Φ of projector pixel j's light entering at patch a;
- ``K`` (k × k, sparse): ``K[b, a] = R(|P_b − P_a|)`` (the self term is R averaged over
  the patch, so energy is kept), the exitant flux density at b per unit flux at a;
- ``S`` (n_cam × k): camera pixel i sees X_i, interpolated from the 4 nearest patches,
  ``S[i, b] = τ_i ρ/π · Ω_i Ŝ · w_ib``.

Materialised, every camera pixel on the object has non-zeros for every projector pixel
lighting the object within the cutoff — a hard case for sparse methods.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from reflectance6d.transport import SparseTransport

from ..operators import FactoredOperator, SparseOperator, SumOperator
from ..tracer import SurfaceHits, Tracer, ViewRays
from .interreflection import Patches
from .projector_rays import trace_projector

__all__ = ["operators", "CUTOFF", "profile"]

CUTOFF = 5.0


def profile(r: np.ndarray, ell: float) -> np.ndarray:
    """Diffusion profile R(r) (1/m²)."""
    return np.exp(-r / ell) / (2 * np.pi * ell**2)


def _object_patches(tracer: Tracer, k: int) -> Patches:
    o = tracer.objects[k]
    pts, nrm, area, _ = o.shape.patch_grid(o.material.mean_free_path)
    albedo = np.broadcast_to(o.material.albedo, (pts.shape[0], o.material.albedo.size))
    return Patches(pts, nrm, area, np.full(pts.shape[0], k), albedo)


def _kernel(p: Patches, ell: float) -> SparseTransport:
    pairs = cKDTree(p.points).sparse_distance_matrix(cKDTree(p.points), CUTOFF * ell, output_type="ndarray")
    i, j, r = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64), pairs["v"]
    off = i != j
    i, j, r = i[off], j[off], r[off]
    vals = profile(r, ell) * p.areas[i]  # flux density at i from a → flux leaving patch i
    # self term: R averaged over a disc of the patch's area
    rho = np.sqrt(p.areas / np.pi)
    self_frac = 1.0 - np.exp(-rho / ell) * (1.0 + rho / ell)
    n = p.k
    rows = np.concatenate([i, np.arange(n)])
    cols = np.concatenate([j, np.arange(n)])
    v = np.concatenate([vals, self_frac])
    # K maps entering flux (a) to leaving flux (b); divide by area for the density
    return SparseTransport.from_coo(rows, cols, v / p.areas[rows], (n, n), dtype=np.float64)


def operators(tracer: Tracer, views: list[ViewRays], cam_hits: list[SurfaceHits]) -> list:
    scene = tracer.scene
    C = scene.channels
    n_proj = scene.projector.shape[0] * scene.projector.shape[1]
    hits, pixel, flux = trace_projector(tracer, 1)
    per_object = []
    for k, o in enumerate(tracer.objects):
        if o.material.kind != "subsurface":
            continue
        patches = _object_patches(tracer, k)
        ps = hits.obj == k
        pidx, _ = patches.nearest(hits.obj[ps], hits.point[ps], 1)
        B = SparseTransport.from_coo(pidx[:, 0], pixel[hits.ray[ps]], hits.throughput[ps] * flux[hits.ray[ps], None], (patches.k, n_proj))
        per_object.append((k, o, patches, B, _kernel(patches, o.material.mean_free_path)))
    out = []
    for v, h in zip(views, cam_hits):
        n_cam = v.shape[0] * v.shape[1]
        terms = []
        for k, o, patches, B, K in per_object:
            cs = h.obj == k
            m = min(4, patches.k)
            idx, dist = patches.nearest(h.obj[cs], h.point[cs], m)
            wts = 1.0 / np.maximum(dist, 1e-3 * o.material.mean_free_path) ** 2
            wts /= wts.sum(axis=1, keepdims=True)
            base = h.throughput[cs] * o.material.albedo / np.pi * (v.omega[h.ray[cs]] * v.s_hat)[:, None]
            S = SparseTransport.from_coo(np.repeat(h.ray[cs], m), idx.ravel(), np.repeat(base, m, axis=0) * wts.ravel()[:, None], (n_cam, patches.k))
            terms.append(FactoredOperator(S, B, K))
        if not terms:
            terms = [SparseOperator(SparseTransport.empty((n_cam, n_proj), C))]
        out.append(terms[0] if len(terms) == 1 else SumOperator(terms, (n_cam, n_proj), C))
    return out
