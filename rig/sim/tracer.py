"""Ray casting against a scene and specular path tracing from a view.

Radiometry used by every effect (see docs/simulation.md): a camera pixel ``i`` reads
``radiance · Ω_i · Ŝ`` where ``Ω_i`` is its solid angle and ``Ŝ = π f² · light_power``
(f the camera focal length in pixels), so a white diffuse plane 1 m from the
projector, facing it, reads ≈ 1 under a full-white pattern whatever the resolution.
The projector has intensity 1 (per steradian) in every direction it covers; a
projector pixel ``j`` carries the fraction of it inside its solid angle ``Ω_pj``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import normalize
from .scene import Scene

__all__ = ["Tracer", "SurfaceHits", "ViewRays", "trace_specular", "MAX_DEPTH"]

MAX_DEPTH = 8
_OFFSET = 1e-6


class Tracer:
    """Nearest-hit ray casting over the scene's objects."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.objects = scene.objects
        self.kinds = np.array([o.material.kind for o in scene.objects])

    def nearest(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """t (N,) nearest distance (inf = miss) and object index (N,) (-1 = miss)."""
        n = dirs.shape[0]
        o = np.broadcast_to(origins, (n, 3))
        best = np.full(n, np.inf)
        idx = np.full(n, -1, np.int64)
        for k, obj in enumerate(self.objects):
            t = obj.shape.intersect(o, dirs)
            closer = t < best
            best = np.where(closer, t, best)
            idx = np.where(closer, k, idx)
        return best, idx

    def visible(self, a: np.ndarray, b: np.ndarray, *, rel_tol: float = 1e-5) -> np.ndarray:
        """(N,) True where the segment from points a to points b is unobstructed."""
        a = np.broadcast_to(a, np.shape(b))
        d = b - a
        dist = np.linalg.norm(d, axis=1)
        t, _ = self.nearest(a + 0 * d, d / np.maximum(dist, 1e-300)[:, None])
        return t >= dist * (1 - rel_tol) - 1e-6

    def albedo(self, obj_idx: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(N, C) albedo of the surface at points on the given objects."""
        out = np.zeros((points.shape[0], self.scene.channels))
        for k in np.unique(obj_idx):
            sel = obj_idx == k
            obj = self.objects[k]
            out[sel] = obj.material.albedo_at(obj.shape.uv(points[sel]), obj.texture_size)
        return out

    def normals(self, obj_idx: np.ndarray, points: np.ndarray) -> np.ndarray:
        out = np.zeros_like(points)
        for k in np.unique(obj_idx):
            sel = obj_idx == k
            out[sel] = self.objects[k].shape.normal(points[sel])
        return out


@dataclass
class SurfaceHits:
    """Diffuse (or subsurface) surface points reached by rays.

    ray : (N,) index of the originating ray (camera pixel or projector sample)
    point, normal : (N, 3) world; normal faces the arriving ray
    obj : (N,) object index; throughput : (N, C) product of specular factors
    path_len : (N,) total path length from the ray origin (metres)
    specular : (N,) number of specular interactions on the way
    """

    ray: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    obj: np.ndarray
    throughput: np.ndarray
    path_len: np.ndarray
    specular: np.ndarray


@dataclass
class ViewRays:
    """The rays of one camera view, ready for tracing.

    shape : (H, W) of the view; origins, dirs : (N, 3) per view pixel (row-major);
    omega : (N,) pixel solid angle; s_hat : Ŝ; throughput : (N, C) from any fixed
    specular prefix (a mirror of a mirror array); prefix_len : (N,) path length before
    the origins; eye : (3,) the (virtual) centre of projection (distances of
    projector-side effects are measured to it); project : callable world points
    (M, 3) → (view pixel xy (M, 2), valid (M,)); visibility_target : callable world
    points (M, 3) → (M, 3) points that must be visible from them for the view to see
    them (the eye, or the point on the view's mirror); mirror_gain : reflectance of
    the view's mirror (1 for a plain camera).
    """

    shape: tuple[int, int]
    origins: np.ndarray
    dirs: np.ndarray
    omega: np.ndarray
    s_hat: float
    throughput: np.ndarray
    prefix_len: np.ndarray
    eye: np.ndarray
    project: object
    visibility_target: object
    mirror_gain: float = 1.0


def trace_specular(tracer: Tracer, origins: np.ndarray, dirs: np.ndarray, throughput: np.ndarray, *, start_len=None) -> SurfaceHits:
    """Follow rays through mirrors and glass (if the scene enables those effects) to the
    first diffuse or subsurface surface. Rays that leave the scene are dropped."""
    scene = tracer.scene
    n = dirs.shape[0]
    ray = np.arange(n)
    o = np.array(np.broadcast_to(origins, (n, 3)), np.float64)
    d = np.array(dirs, np.float64)
    thr = np.array(throughput, np.float64)
    plen = np.zeros(n) if start_len is None else np.array(start_len, np.float64)
    spec = np.zeros(n, np.int64)
    out = []
    for _ in range(MAX_DEPTH):
        if ray.size == 0:
            break
        t, idx = tracer.nearest(o, d)
        hit = idx >= 0
        ray, o, d, thr, plen, spec, t, idx = (a[hit] for a in (ray, o, d, thr, plen, spec, t, idx))
        p = o + t[:, None] * d
        plen = plen + t
        kinds = tracer.kinds[idx] if idx.size else np.array([], str)
        nrm = tracer.normals(idx, p)
        facing = np.where((np.einsum("ij,ij->i", nrm, d) > 0)[:, None], -nrm, nrm)
        final = (kinds == "diffuse") | (kinds == "subsurface")
        if final.any():
            out.append(SurfaceHits(ray[final], p[final], facing[final], idx[final], thr[final], plen[final], spec[final]))
        cont = ~final
        ray, o, d, thr, plen, spec, p, idx, nrm, kinds = (a[cont] for a in (ray, o, d, thr, plen, spec, p, idx, nrm, kinds))
        if ray.size == 0:
            break
        new_d = np.empty_like(d)
        mirror = kinds == "mirror"
        if mirror.any():
            if not scene.has("mirror"):
                raise AssertionError("mirror material without the mirror effect")  # validated at load
            nm = nrm[mirror]
            dm = d[mirror]
            new_d[mirror] = dm - 2 * np.einsum("ij,ij->i", dm, nm)[:, None] * nm
            refl = np.stack([tracer.objects[k].material.reflectance for k in idx[mirror]])
            thr[mirror] *= refl
        glass = kinds == "glass"
        if glass.any():
            ng = nrm[glass]
            dg = d[glass]
            ior = np.array([tracer.objects[k].material.ior for k in idx[glass]])
            entering = np.einsum("ij,ij->i", dg, ng) < 0
            eta = np.where(entering, 1.0 / ior, ior)
            nf = np.where(entering[:, None], ng, -ng)
            cosi = -np.einsum("ij,ij->i", dg, nf)
            k2 = 1.0 - eta**2 * (1.0 - cosi**2)
            tir = k2 < 0
            refr = eta[:, None] * dg + (eta * cosi - np.sqrt(np.maximum(k2, 0)))[:, None] * nf
            refl_d = dg + 2 * cosi[:, None] * nf
            new_d[glass] = normalize(np.where(tir[:, None], refl_d, refr))
            trans = np.stack([tracer.objects[k].material.transmittance for k in idx[glass]])
            thr[glass] *= np.where(tir[:, None], 1.0, np.sqrt(trans))
        d = new_d
        o = p + _OFFSET * d
        spec = spec + 1
    if not out:
        c = tracer.scene.channels
        return SurfaceHits(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, c)), np.zeros(0), np.zeros(0, np.int64))
    return SurfaceHits(*(np.concatenate([getattr(h, f) for h in out]) for f in ("ray", "point", "normal", "obj", "throughput", "path_len", "specular")))
