"""The seed's Bayer renormalisation (§3.4): make the individual images add up to the
floodlit image.

A focused projector beam lights very few sensor pixels, so demosaicing darkens and
desaturates the single-pixel images. The seed's fix: sum all colour values of the
individual contributions per camera pixel, then distribute the floodlit image's colour
energy over the contributions in proportion to their share of that total.

For camera pixel ``k`` with contributions ``T[k, j, c]`` (over every level of a
hierarchical transport) and floodlit value ``F[k, c]``:

- ``mode="seed"``: ``w_kj = Σ_c T[k, j, c] / Σ_j Σ_c T[k, j, c]``, then
  ``T'[k, j, c] = w_kj · F[k, c]`` — the colour comes from the floodlit image;
- ``mode="per-channel"``: ``T'[k, j, c] = T[k, j, c] · F[k, c] / Σ_j T[k, j, c]`` —
  each channel rescaled on its own, keeping each contribution's colour.

Pixels whose total is at or below ``min_total`` (noise) are left as they are.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError
from reflectance6d.transport import SparseTransport, Transport, TransportLevel

__all__ = ["renormalize_to_floodlit"]


def renormalize_to_floodlit(
    transport: Transport,
    floodlit: np.ndarray,
    *,
    mode: Literal["seed", "per-channel"] = "seed",
    min_total: float = 0.0,
) -> Transport:
    """Return a transport whose per-pixel totals equal ``floodlit`` (Hc, Wc[, C])."""
    f = np.asarray(floodlit, np.float64)
    if f.ndim == 2:
        f = f[:, :, None]
    C = transport.channels
    if f.shape != tuple(transport.camera_shape) + (C,):
        raise ShapeError(f"floodlit image has shape {f.shape}, expected {tuple(transport.camera_shape) + (C,)}")
    if not np.all(np.isfinite(f)):
        raise ShapeError("floodlit image contains NaN or infinite values")
    if mode not in ("seed", "per-channel"):
        raise ConfigError(f"mode={mode!r}; expected 'seed' or 'per-channel'")
    f = f.reshape(-1, C)
    n = transport.n_camera
    totals = np.zeros((n, C))
    for lv in transport.levels:
        m = lv.matrix
        np.add.at(totals, m.row_of_entry(), m.data.astype(np.float64))
    levels = []
    if mode == "seed":
        tot = totals.sum(axis=1)
        ok = tot > max(min_total, 0.0)
        scale = np.where(ok[:, None], f / np.where(ok, tot, 1.0)[:, None], 0.0)
        for lv in transport.levels:
            m = lv.matrix
            r = m.row_of_entry()
            share = m.data.astype(np.float64).sum(axis=1, keepdims=True)
            new = np.where(ok[r][:, None], share * scale[r], m.data)
            levels.append(TransportLevel(lv.grid, SparseTransport(m.shape, m.indptr, m.indices, new.astype(m.data.dtype))))
    else:
        ok = totals > max(min_total, 0.0)
        scale = np.where(ok, f / np.where(ok, totals, 1.0), 1.0)
        for lv in transport.levels:
            m = lv.matrix
            r = m.row_of_entry()
            new = m.data.astype(np.float64) * scale[r]
            levels.append(TransportLevel(lv.grid, SparseTransport(m.shape, m.indptr, m.indices, new.astype(m.data.dtype))))
    meta = dict(transport.meta)
    meta["renormalized"] = mode
    return replace(transport, levels=tuple(levels), meta=meta)
