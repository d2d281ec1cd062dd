"""Synthetic sparse transports with known structure (for tests and the seed-scale benchmark).

A *direct-like* transport: camera pixel ``(y, x)`` sees the projector point given by
an affine map of its coordinates; its reflectance function is a ``footprint ×
footprint`` Gaussian spot of projector pixels around that point, scaled by a random
albedo. Options add what makes recovery hard: ``extra`` weak entries at random
projector pixels (inter-reflection-like tails), rows with ``dense_nnz`` non-zeros
(glass edges), and all-zero rows (shadows).
"""

from __future__ import annotations

import numpy as np

from reflectance6d.errors import ConfigError
from reflectance6d.transport import SparseTransport, Transport

__all__ = ["synthetic_transport"]


def synthetic_transport(
    camera_shape: tuple[int, int],
    projector_shape: tuple[int, int],
    *,
    footprint: int = 3,
    sigma: float = 0.8,
    extra: int = 0,
    extra_scale: float = 0.05,
    zero_fraction: float = 0.0,
    dense_fraction: float = 0.0,
    dense_nnz: int = 100,
    channels: int = 1,
    window: tuple[tuple[float, float], tuple[float, float]] | None = None,
    flip: bool = False,
    rng: np.random.Generator | int | None = 0,
) -> Transport:
    """A random direct-like transport (values float32, all ≥ 0).

    camera_shape, projector_shape : (H, W)
    footprint : side of the square spot of each row (projector pixels); sigma its
        Gaussian width in projector pixels
    extra : weak entries per row at random projector pixels, each ``extra_scale ×``
        a uniform [0.5, 1] draw times the row's albedo
    zero_fraction : fraction of rows that are all zero
    dense_fraction, dense_nnz : fraction of rows with ``dense_nnz`` random entries
    channels : 1 or 3 (colour rows share the support, channel gains differ)
    window : ((y0, y1), (x0, x1)) projector region the camera sees (default: all of it)
    flip : the camera sees the projector upside down (as in a mirror view)
    """
    if footprint < 1 or extra < 0 or channels not in (1, 3):
        raise ConfigError(f"footprint={footprint} >= 1, extra={extra} >= 0, channels={channels} in (1, 3) expected")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    hc, wc = camera_shape
    hp, wp = projector_shape
    n_cam, n_proj = hc * wc, hp * wp
    cy, cx = np.divmod(np.arange(n_cam), wc)
    (y0, y1), (x0, x1) = window if window is not None else ((0.0, hp), (0.0, wp))
    sy, sx = (y1 - y0) / hc, (x1 - x0) / wc
    # affine camera → projector map with a small shear, jittered
    py = y0 + (cy + 0.5) * sy - 0.5 + 0.1 * (cx / max(wc - 1, 1) - 0.5) * sy + rng.normal(0, 0.1, n_cam)
    px = x0 + (cx + 0.5) * sx - 0.5 + rng.normal(0, 0.1, n_cam)
    if flip:
        py = (y0 + y1 - 1.0) - py
    offs = np.arange(footprint) - (footprint - 1) / 2.0
    oy, ox = np.meshgrid(offs, offs, indexing="ij")
    ry = np.clip(np.rint(py[:, None] + oy.ravel()[None]), 0, hp - 1).astype(np.int64)
    rx = np.clip(np.rint(px[:, None] + ox.ravel()[None]), 0, wp - 1).astype(np.int64)
    d2 = (ry - py[:, None]) ** 2 + (rx - px[:, None]) ** 2
    w = np.exp(-0.5 * d2 / sigma**2)
    albedo = rng.uniform(0.3, 1.0, n_cam)
    rows = [np.repeat(np.arange(n_cam), footprint * footprint)]
    cols = [(ry * wp + rx).ravel()]
    vals = [(w / w.sum(axis=1, keepdims=True) * albedo[:, None]).ravel()]
    if extra:
        rows.append(np.repeat(np.arange(n_cam), extra))
        cols.append(rng.integers(0, n_proj, n_cam * extra))
        vals.append((extra_scale * rng.uniform(0.5, 1.0, (n_cam, extra)) * albedo[:, None]).ravel())
    kind = rng.random(n_cam)
    dense_rows = np.flatnonzero(kind < dense_fraction)
    zero_rows = np.flatnonzero((kind >= dense_fraction) & (kind < dense_fraction + zero_fraction))
    if dense_rows.size:
        rows.append(np.repeat(dense_rows, dense_nnz))
        cols.append(np.concatenate([rng.choice(n_proj, dense_nnz, replace=False) for _ in dense_rows]))
        vals.append(rng.uniform(0.01, 0.1, dense_rows.size * dense_nnz))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    keep = ~np.isin(r, zero_rows)
    r, c, v = r[keep], c[keep], v[keep]
    if channels == 3:
        gains = rng.uniform(0.6, 1.0, (n_cam, 3))
        v = v[:, None] * gains[r]
    m = SparseTransport.from_coo(r, c, v, (n_cam, n_proj), dtype=np.float32)
    return Transport.flat(m, camera_shape, projector_shape, {"source": "synthetic"})
