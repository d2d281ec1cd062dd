"""Calibrated camera (and projector) models for simulation, projected with mrcal.

A :class:`ViewModel` is an mrcal lens model + intrinsics + ``cam_from_world`` (4, 4);
the projector uses the same class (an inverse camera). Pixel (0, 0) is the centre of
the top-left pixel (mrcal/OpenCV convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import mrcal
import numpy as np

from reflectance6d.errors import ConfigError

from .geometry import normalize

__all__ = ["ViewModel", "look_at_cam_from_world"]


def look_at_cam_from_world(position, look_at, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) cam_from_world for a camera at ``position`` looking at ``look_at``.

    Camera axes: +z forward, +x right, +y down; ``up`` (world) points up in the image.
    """
    c = np.asarray(position, np.float64)
    z = normalize(np.asarray(look_at, np.float64) - c)
    x = np.cross(z, np.asarray(up, np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError(f"look_at direction {z.tolist()} is parallel to up {list(up)}; choose another 'up'")
    x = normalize(x)
    y = np.cross(z, x)
    world_from_cam = np.eye(4)
    world_from_cam[:3, :3] = np.stack([x, y, z], axis=1)
    world_from_cam[:3, 3] = c
    return np.linalg.inv(world_from_cam)


@dataclass(frozen=True, eq=False)
class ViewModel:
    """shape : (H, W) pixels; lensmodel : mrcal name; intrinsics : mrcal vector."""

    shape: tuple[int, int]
    lensmodel: str
    intrinsics: np.ndarray
    cam_from_world: np.ndarray

    @classmethod
    def from_fov(cls, shape, fov_x_deg: float, cam_from_world, *, distortion=None) -> "ViewModel":
        h, w = shape
        f = 0.5 * w / np.tan(np.radians(fov_x_deg) / 2)
        core = [f, f, (w - 1) / 2.0, (h - 1) / 2.0]
        if distortion is None or not np.any(distortion):
            return cls((h, w), "LENSMODEL_PINHOLE", np.array(core, np.float64), np.asarray(cam_from_world, np.float64))
        dist = np.zeros(8)
        dist[: len(distortion)] = distortion
        return cls((h, w), "LENSMODEL_OPENCV8", np.array(core + dist.tolist()), np.asarray(cam_from_world, np.float64))

    @property
    def focal(self) -> float:
        return float(self.intrinsics[0])

    @property
    def world_from_cam(self) -> np.ndarray:
        return np.linalg.inv(self.cam_from_world)

    @property
    def center_in_world(self) -> np.ndarray:
        return self.world_from_cam[:3, 3]

    def pixel_grid(self) -> np.ndarray:
        """(H·W, 2) pixel centres (x, y) in row-major order."""
        h, w = self.shape
        yy, xx = np.mgrid[0:h, 0:w]
        return np.stack([xx.ravel(), yy.ravel()], axis=1).astype(np.float64)

    def rays_in_world(self, pixels: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Unit ray directions (N, 3) in the world through pixels (N, 2) (default: all, row-major)
        and the ray origin (3,)."""
        q = self.pixel_grid() if pixels is None else np.asarray(pixels, np.float64)
        v_cam = mrcal.unproject(np.ascontiguousarray(q), self.lensmodel, self.intrinsics, normalize=True)
        R = self.world_from_cam[:3, :3]
        return normalize(v_cam @ R.T), self.center_in_world

    def pixel_solid_angle(self, pixels: np.ndarray | None = None) -> np.ndarray:
        """(N,) solid angle (sr) of each pixel, from the unprojection Jacobian."""
        q = self.pixel_grid() if pixels is None else np.asarray(pixels, np.float64)
        d = 0.5
        def ray(qq):
            return mrcal.unproject(np.ascontiguousarray(qq), self.lensmodel, self.intrinsics, normalize=True)
        vx = ray(q + [d, 0]) - ray(q - [d, 0])
        vy = ray(q + [0, d]) - ray(q - [0, d])
        return np.linalg.norm(np.cross(vx, vy), axis=1)

    def project_world(self, p_in_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) of world points (N, 3) and a mask of points in front."""
        p = np.asarray(p_in_world, np.float64)
        p_cam = p @ self.cam_from_world[:3, :3].T + self.cam_from_world[:3, 3]
        front = p_cam[:, 2] > 1e-9
        q = np.full((p.shape[0], 2), np.nan)
        if front.any():
            q[front] = mrcal.project(np.ascontiguousarray(p_cam[front]), self.lensmodel, self.intrinsics)
        return q, front

    def with_shape(self, shape) -> "ViewModel":
        """The same view at another resolution (field of view kept)."""
        h0, w0 = self.shape
        h, w = shape
        s = w / w0
        intr = self.intrinsics.copy()
        intr[0] *= s
        intr[1] *= s
        intr[2] = (intr[2] + 0.5) * w / w0 - 0.5
        intr[3] = (intr[3] + 0.5) * h / h0 - 0.5
        return ViewModel((h, w), self.lensmodel, intr, self.cam_from_world)

    def to_dict(self) -> dict:
        return {
            "shape": list(self.shape),
            "lensmodel": self.lensmodel,
            "intrinsics": self.intrinsics.tolist(),
            "cam_from_world": self.cam_from_world.tolist(),
        }
