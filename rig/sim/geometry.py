"""Analytic scene geometry: rectangles, boxes, spheres and cylinders.

All shapes work on batches of rays in the world frame (metres):

- ``intersect(origins, dirs)`` with origins, dirs (N, 3) (dirs unit length) returns
  ``t`` (N,) float64, the nearest hit distance > ``EPS`` (``inf`` where missed);
- ``normal(points)`` returns outward unit normals (N, 3);
- ``uv(points)`` returns surface coordinates (N, 2) in [0, 1]² (for patch grids and
  checker textures);
- ``patch_grid(size)`` returns patch centres, normals and areas covering the surface
  with patches of about ``size`` metres.

Surfaces are two-sided for intersection; shading flips the normal to the side the
light or the viewer is on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Rectangle", "Box", "Sphere", "Cylinder", "EPS", "rotation_from_euler_deg", "normalize"]

EPS = 1e-7


def normalize(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-300)


def rotation_from_euler_deg(angles_deg) -> np.ndarray:
    """(3, 3) rotation from extrinsic x-y-z angles in degrees (scene files only)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", angles_deg, degrees=True).as_matrix()


@dataclass(frozen=True, eq=False)
class Rectangle:
    """A planar rectangle: centre, unit normal, in-plane u axis, size (su, sv) in metres."""

    center: np.ndarray
    normal_vec: np.ndarray
    u_axis: np.ndarray
    size: tuple[float, float]

    def __post_init__(self):
        n = normalize(self.normal_vec)
        u = np.asarray(self.u_axis, np.float64)
        u = normalize(u - np.dot(u, n) * n)
        object.__setattr__(self, "center", np.asarray(self.center, np.float64))
        object.__setattr__(self, "normal_vec", n)
        object.__setattr__(self, "u_axis", u)
        object.__setattr__(self, "v_axis", np.cross(n, u))

    def intersect(self, o, d):
        denom = d @ self.normal_vec
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = ((self.center - o) @ self.normal_vec) / denom
            t = np.where(np.isfinite(t), t, -1.0)
            p = o + t[:, None] * d
            rel = p - self.center
            a = rel @ self.u_axis
            b = rel @ self.v_axis
        ok = (np.abs(denom) > 1e-12) & (t > EPS) & (np.abs(a) <= self.size[0] / 2) & (np.abs(b) <= self.size[1] / 2)
        return np.where(ok, t, np.inf)

    def normal(self, p):
        return np.broadcast_to(self.normal_vec, np.shape(p)).copy()

    def uv(self, p):
        rel = np.asarray(p) - self.center
        return np.stack([rel @ self.u_axis / self.size[0] + 0.5, rel @ self.v_axis / self.size[1] + 0.5], axis=1)

    def patch_grid(self, size: float):
        nu = max(1, int(round(self.size[0] / size)))
        nv = max(1, int(round(self.size[1] / size)))
        uu, vv = np.meshgrid((np.arange(nu) + 0.5) / nu, (np.arange(nv) + 0.5) / nv, indexing="xy")
        pts = (self.center + (uu.ravel()[:, None] - 0.5) * self.size[0] * self.u_axis
               + (vv.ravel()[:, None] - 0.5) * self.size[1] * self.v_axis)
        area = np.full(pts.shape[0], self.size[0] * self.size[1] / (nu * nv))
        return pts, self.normal(pts), area, (nv, nu)


@dataclass(frozen=True, eq=False)
class Box:
    """An oriented box: centre, full size (sx, sy, sz) in metres, world_from_box rotation."""

    center: np.ndarray
    size: np.ndarray
    rotation: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, np.float64))
        object.__setattr__(self, "size", np.asarray(self.size, np.float64))
        object.__setattr__(self, "rotation", np.asarray(self.rotation, np.float64))

    def _local(self, o, d):
        R = self.rotation
        return (o - self.center) @ R, d @ R

    def intersect(self, o, d):
        lo_, ld = self._local(o, d)
        h = self.size / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(np.abs(ld) < 1e-15, 1e-15, ld)
            t1 = (-h - lo_) * inv
            t2 = (h - lo_) * inv
        tmin = np.max(np.minimum(t1, t2), axis=1)
        tmax = np.min(np.maximum(t1, t2), axis=1)
        hit = tmax >= np.maximum(tmin, EPS)
        t = np.where(tmin > EPS, tmin, tmax)
        return np.where(hit & (t > EPS), t, np.inf)

    def normal(self, p):
        local = (np.asarray(p) - self.center) @ self.rotation
        k = np.argmax(np.abs(local) / (self.size / 2), axis=1)
        n_local = np.zeros_like(local)
        n_local[np.arange(local.shape[0]), k] = np.sign(local[np.arange(local.shape[0]), k])
        return n_local @ self.rotation.T

    def faces(self) -> list[Rectangle]:
        out = []
        R = self.rotation
        h = self.size / 2
        for axis in range(3):
            for sgn in (-1.0, 1.0):
                n = R[:, axis] * sgn
                u_ax = (axis + 1) % 3
                v_ax = (axis + 2) % 3
                out.append(Rectangle(self.center + n * h[axis], n, R[:, u_ax], (self.size[u_ax], self.size[v_ax])))
        return out

    def uv(self, p):
        local = (np.asarray(p) - self.center) @ self.rotation
        k = np.argmax(np.abs(local) / (self.size / 2), axis=1)
        u = np.take_along_axis(local, ((k + 1) % 3)[:, None], 1)[:, 0] / self.size[(k + 1) % 3] + 0.5
        v = np.take_along_axis(local, ((k + 2) % 3)[:, None], 1)[:, 0] / self.size[(k + 2) % 3] + 0.5
        return np.stack([u, v], axis=1)

    def patch_grid(self, size: float):
        parts = [f.patch_grid(size) for f in self.faces()]
        pts = np.concatenate([p[0] for p in parts])
        nrm = np.concatenate([p[1] for p in parts])
        area = np.concatenate([p[2] for p in parts])
        return pts, nrm, area, None


@dataclass(frozen=True, eq=False)
class Sphere:
    center: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, np.float64))

    def intersect(self, o, d):
        oc = o - self.center
        b = np.einsum("ij,ij->i", oc, d)
        c = np.einsum("ij,ij->i", oc, oc) - self.radius**2
        disc = b * b - c
        sq = np.sqrt(np.maximum(disc, 0.0))
        t1 = -b - sq
        t2 = -b + sq
        t = np.where(t1 > EPS, t1, t2)
        return np.where((disc >= 0) & (t > EPS), t, np.inf)

    def normal(self, p):
        return normalize(np.asarray(p) - self.center)

    def uv(self, p):
        q = normalize(np.asarray(p) - self.center)
        return np.stack([(np.arctan2(q[:, 1], q[:, 0]) / (2 * np.pi)) % 1.0, np.arccos(np.clip(q[:, 2], -1, 1)) / np.pi], axis=1)

    def patch_grid(self, size: float):
        nth = max(2, int(round(np.pi * self.radius / size)))
        nph = max(4, int(round(2 * np.pi * self.radius / size)))
        th = (np.arange(nth) + 0.5) / nth * np.pi
        ph = (np.arange(nph) + 0.5) / nph * 2 * np.pi
        TH, PH = np.meshgrid(th, ph, indexing="ij")
        q = np.stack([np.sin(TH) * np.cos(PH), np.sin(TH) * np.sin(PH), np.cos(TH)], axis=-1).reshape(-1, 3)
        area = (self.radius**2 * np.sin(TH) * (np.pi / nth) * (2 * np.pi / nph)).ravel()
        return self.center + self.radius * q, q, area, None


@dataclass(frozen=True, eq=False)
class Cylinder:
    """A finite open cylinder (no caps): centre of the axis segment, unit axis, radius, height."""

    center: np.ndarray
    axis: np.ndarray
    radius: float
    height: float

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, np.float64))
        object.__setattr__(self, "axis", normalize(self.axis))

    def intersect(self, o, d):
        a = self.axis
        oc = o - self.center
        d_perp = d - (d @ a)[:, None] * a
        o_perp = oc - (oc @ a)[:, None] * a
        A = np.einsum("ij,ij->i", d_perp, d_perp)
        B = 2 * np.einsum("ij,ij->i", d_perp, o_perp)
        C = np.einsum("ij,ij->i", o_perp, o_perp) - self.radius**2
        disc = B * B - 4 * A * C
        sq = np.sqrt(np.maximum(disc, 0))
        safeA = np.where(A > 1e-15, A, 1.0)
        best = np.full(o.shape[0], np.inf)
        for t in ((-B - sq) / (2 * safeA), (-B + sq) / (2 * safeA)):
            h = (oc @ a) + t * (d @ a)
            ok = (A > 1e-15) & (disc >= 0) & (t > EPS) & (np.abs(h) <= self.height / 2)
            best = np.where(ok & (t < best), t, best)
        return best

    def normal(self, p):
        rel = np.asarray(p) - self.center
        return normalize(rel - (rel @ self.axis)[:, None] * self.axis)

    def _frame(self):
        ref = np.array([1.0, 0, 0]) if abs(self.axis[0]) < 0.9 else np.array([0, 1.0, 0])
        e1 = normalize(ref - np.dot(ref, self.axis) * self.axis)
        return e1, np.cross(self.axis, e1)

    def uv(self, p):
        rel = np.asarray(p) - self.center
        e1, e2 = self._frame()
        ang = np.arctan2(rel @ e2, rel @ e1)
        return np.stack([(ang / (2 * np.pi)) % 1.0, rel @ self.axis / self.height + 0.5], axis=1)

    def patch_grid(self, size: float):
        nang = max(6, int(round(2 * np.pi * self.radius / size)))
        nh = max(1, int(round(self.height / size)))
        e1, e2 = self._frame()
        ang = (np.arange(nang) + 0.5) / nang * 2 * np.pi
        hh = ((np.arange(nh) + 0.5) / nh - 0.5) * self.height
        A, H = np.meshgrid(ang, hh, indexing="ij")
        radial = np.cos(A).ravel()[:, None] * e1 + np.sin(A).ravel()[:, None] * e2
        pts = self.center + self.radius * radial + H.ravel()[:, None] * self.axis
        area = np.full(pts.shape[0], 2 * np.pi * self.radius * self.height / (nang * nh))
        return pts, radial, area, None
