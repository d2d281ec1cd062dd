"""Synthetic sparse transports with locality, for store tests and benchmarks.

A synthetic view maps camera pixel ``(x, y)`` to projector pixel
``(u, v) = (sx·x + shift_x, sy·y + shift_y)`` (``s = projector / camera`` size) and gives
each camera pixel

- a *direct* blur: the ``direct × direct`` projector pixels around ``(u, v)``, Gaussian
  weights times the pixel's RGB albedo, and
- an *indirect* tail: the remaining entries at random projector pixels within
  ``indirect_radius`` pixels of ``(u, v)``, small exponentially distributed values times
  the albedo (channels stay correlated, as in real scenes).

Optionally part of the tail is stored at a coarse level of the block hierarchy, so the
result is a two-level hierarchical :class:`~reflectance6d.transport.Transport`. Values
are in linear units with direct entries ≤ 1. Nothing here is physically exact; it only
has the sparsity, locality and value statistics of measured transports.
"""

from __future__ import annotations

import numpy as np

from .errors import ShapeError
from .transport import BlockGrid, SparseTransport, Transport, TransportLevel, block_hierarchy

__all__ = ["synthetic_transport", "synthetic_views"]


def synthetic_transport(
    camera_shape: tuple[int, int],
    projector_shape: tuple[int, int],
    *,
    nnz_per_pixel: int = 50,
    channels: int = 3,
    direct: int = 3,
    indirect_radius: float = 48.0,
    coarse_fraction: float = 0.0,
    coarse_level: int = 3,
    shift: tuple[float, float] = (0.0, 0.0),
    dtype=np.float32,
    rng: np.random.Generator | int | None = None,
) -> Transport:
    """One random view.

    camera_shape, projector_shape : (H, W) pixels
    nnz_per_pixel : target entries per camera pixel (duplicates are merged, so the
        result has slightly fewer)
    direct : side of the direct blur (odd); ``direct**2`` entries per pixel
    indirect_radius : projector pixels; radius of the indirect tail
    coarse_fraction : share of indirect entries moved to level ``coarse_level`` of
        :func:`~reflectance6d.transport.block_hierarchy` (0 = a flat transport)
    shift : (x, y) projector pixels added to the camera→projector mapping
    rng : a Generator or a seed
    """
    rng = np.random.default_rng(rng)
    hc, wc = (int(s) for s in camera_shape)
    hp, wp = (int(s) for s in projector_shape)
    if direct < 1 or direct % 2 == 0:
        raise ShapeError(f"direct={direct} must be an odd positive number")
    n_direct = direct * direct
    n_indirect = max(0, int(nnz_per_pixel) - n_direct)
    n_cam = hc * wc
    ys, xs = np.divmod(np.arange(n_cam, dtype=np.int64), wc)
    u = xs * (wp / wc) + shift[0]
    v = ys * (hp / hc) + shift[1]
    albedo = 0.2 + 0.8 * _smooth_albedo(hc, wc, channels, rng).reshape(n_cam, channels)

    # direct blur
    r = direct // 2
    oy, ox = np.mgrid[-r : r + 1, -r : r + 1]
    oy, ox = oy.ravel(), ox.ravel()
    cu, cv = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    du = np.clip(cu[:, None] + ox[None, :], 0, wp - 1)
    dv = np.clip(cv[:, None] + oy[None, :], 0, hp - 1)
    sigma = max(0.6, r / 1.5)
    w = np.exp(-0.5 * ((du - u[:, None]) ** 2 + (dv - v[:, None]) ** 2) / sigma**2)
    d_rows = np.repeat(np.arange(n_cam, dtype=np.int64), n_direct)
    d_cols = (dv * wp + du).ravel()
    d_vals = (w[:, :, None] * albedo[:, None, :]).reshape(-1, channels)

    # indirect tail
    ang = rng.uniform(0, 2 * np.pi, (n_cam, n_indirect))
    rad = indirect_radius * np.sqrt(rng.uniform(0, 1, (n_cam, n_indirect)))
    iu = np.clip(np.rint(u[:, None] + rad * np.cos(ang)), 0, wp - 1).astype(np.int64)
    iv = np.clip(np.rint(v[:, None] + rad * np.sin(ang)), 0, hp - 1).astype(np.int64)
    i_rows = np.repeat(np.arange(n_cam, dtype=np.int64), n_indirect)
    i_cols = (iv * wp + iu).ravel()
    mag = rng.exponential(0.01, (n_cam, n_indirect))
    i_vals = (mag[:, :, None] * albedo[:, None, :]).reshape(-1, channels)

    n_proj = hp * wp
    if coarse_fraction <= 0:
        m = SparseTransport.from_coo(
            np.concatenate([d_rows, i_rows]), np.concatenate([d_cols, i_cols]),
            np.concatenate([d_vals, i_vals]), (n_cam, n_proj), dtype=dtype,
        )
        return Transport.flat(m, (hc, wc), (hp, wp), meta={"synthetic": True})

    grids = block_hierarchy((hp, wp))
    grid: BlockGrid = grids[min(coarse_level, len(grids) - 2)]
    coarse = rng.uniform(0, 1, i_rows.shape[0]) < coarse_fraction
    block = grid.block_of_pixel()[i_cols[coarse]]
    coarse_m = SparseTransport.from_coo(i_rows[coarse], block, i_vals[coarse], (n_cam, grid.n_blocks), dtype=dtype)
    fine_m = SparseTransport.from_coo(
        np.concatenate([d_rows, i_rows[~coarse]]), np.concatenate([d_cols, i_cols[~coarse]]),
        np.concatenate([d_vals, i_vals[~coarse]]), (n_cam, n_proj), dtype=dtype,
    )
    levels = (TransportLevel(grid, coarse_m), TransportLevel(BlockGrid.pixels((hp, wp)), fine_m))
    return Transport((hc, wc), (hp, wp), levels, meta={"synthetic": True})


def synthetic_views(
    n_views: int,
    camera_shape: tuple[int, int],
    projector_shape: tuple[int, int],
    *,
    rng: np.random.Generator | int | None = None,
    **options,
) -> list[Transport]:
    """``n_views`` synthetic views, each with its own random shift (options as above)."""
    rng = np.random.default_rng(rng)
    hp, wp = projector_shape
    out = []
    for _ in range(int(n_views)):
        shift = (float(rng.uniform(-0.05, 0.05) * wp), float(rng.uniform(-0.05, 0.05) * hp))
        out.append(synthetic_transport(camera_shape, projector_shape, shift=shift, rng=rng, **options))
    return out


def _smooth_albedo(h: int, w: int, channels: int, rng: np.random.Generator) -> np.ndarray:
    """(h, w, channels) in [0, 1]: a few random smooth blobs (bilinear upsampling of noise)."""
    gh, gw = max(2, h // 16), max(2, w // 16)
    coarse = rng.uniform(0, 1, (gh, gw, channels))
    yy = np.linspace(0, gh - 1, h)
    xx = np.linspace(0, gw - 1, w)
    y0 = np.minimum(np.floor(yy).astype(int), gh - 2)
    x0 = np.minimum(np.floor(xx).astype(int), gw - 2)
    fy = (yy - y0)[:, None, None]
    fx = (xx - x0)[None, :, None]
    a = coarse[y0][:, x0]
    b = coarse[y0][:, x0 + 1]
    c = coarse[y0 + 1][:, x0]
    d = coarse[y0 + 1][:, x0 + 1]
    return (1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d)
